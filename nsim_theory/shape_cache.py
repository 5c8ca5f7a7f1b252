"""Results of the symbolic work on a law's shape, kept on disk between processes, as data.

The symbolic steps done once per shape (kernel rewrites, the closed-form tree inversion,
the proof that f' > 0, antiderivatives, sup f, the Taylor program, the choice among a kernel's
candidate forms) are most of what the first law of a family costs (compiling with lambdify is
most of the rest). Their results are stored under ``$NSIM_CACHE_DIR`` (default
``$XDG_CACHE_HOME/nsim`` or ``~/.cache/nsim``) as ``<fingerprint>/<step>-<key>.json``: the key is
a hash of the step and its arguments, the fingerprint one of the library (the sources of the
package's modules and the sympy version), so any change of either starts afresh in another folder.

What a file holds: one JSON object,

    {"format": "nsim symbolic cache", "schema": 1, "kind": "<step>", "sha256": "<hex>",
     "payload": <the value>}

where ``sha256`` is the checksum of the payload's :func:`canonical` text and the payload is the
value in the data-only format of :mod:`nsim_theory.cache_format`: containers, strings and
numbers as tagged JSON, sympy expressions as their ``srepr`` trees spelled in JSON lists, built
back by a reader that knows a fixed table of sympy classes, never by ``eval`` or pickle. Each
caller of :func:`cached_step` states the shape of its step's value (the kernel rewrites are
``tuple_of(list_of(EXPR, min_len=1), list_of(STR))``, say), and a value is used only if it has
that shape.

Why data only: a pickle runs whatever code its file names, so anyone able to write the cache
folder could run code in every process that reads it. Here reading a file can neither run code
nor hand a caller a value it cannot unpack, which makes a cache folder safe to share between
users, machines and CI runs: a file someone else wrote is data, checked before use. (The
checksum finds damage, not forgery: whoever can write the folder can still store wrong but
well-formed expressions, so share a folder with people whose results you would use.)

A file that is too large, not JSON, missing a field, of another format, schema or kind, fails
its checksum or does not decode to its step's shape is computed again and replaced, with one
warning on the logger ``nsim_theory.cache`` naming the file and what was wrong. Files in other
forms (``.pickle`` files of older versions included) are never read. Only completed steps are
stored (a time-out may finish on a less loaded machine), and only values that read back equal.
Set ``NSIM_CACHE_DIR`` to an empty string to switch the disk cache off.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import stat
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterator

import sympy as sp

from .atomic import write_atomic
from .cache_format import (BOOL, EXPR, FLOAT, INT, STR, ExprReader, FormatError, Shape, dict_of, expr_tree,
                           int_in, list_of, optional, record, tuple_of)

__all__ = ["cache_dir", "cached_step", "enabled", "using", "fingerprint", "entry_path", "entry_text", "read_entry",
           "canonical",
           "FORMAT", "SCHEMA", "MAX_ENTRY_BYTES", "LOG",
           "Shape", "EXPR", "STR", "INT", "FLOAT", "BOOL", "optional", "tuple_of", "list_of", "dict_of", "int_in",
           "record"]

FORMAT = "nsim symbolic cache"
#: the version of the entry layout and payload format; an entry of another is computed again
SCHEMA = 1
#: the largest entry file read or written (the catalog's laws store entries of tens of kB)
MAX_ENTRY_BYTES = 4 * 2 ** 20
LOG = logging.getLogger("nsim_theory.cache")
_FIELDS = frozenset({"format", "schema", "kind", "sha256", "payload"})

_SWITCH = {"on": True}


def enabled(on: bool | None = None) -> bool:
    """Whether the disk cache is used (pass a value to switch it for this process)."""
    if on is not None:
        _SWITCH["on"] = bool(on)
    return _SWITCH["on"] and cache_dir() is not None


@contextmanager
def using(folder: str | os.PathLike | None) -> Iterator[None]:
    """The disk cache in ``folder`` for the block (None: off); the setting before is restored."""
    was, env = _SWITCH["on"], os.environ.get("NSIM_CACHE_DIR")
    _SWITCH["on"] = folder is not None
    if folder is not None:
        os.environ["NSIM_CACHE_DIR"] = os.fspath(folder)
    try:
        yield
    finally:
        _SWITCH["on"] = was
        if env is None:
            os.environ.pop("NSIM_CACHE_DIR", None)
        else:
            os.environ["NSIM_CACHE_DIR"] = env


def cache_dir() -> Path | None:
    """The cache folder, or None when ``NSIM_CACHE_DIR`` is set empty."""
    env = os.environ.get("NSIM_CACHE_DIR")
    if env is not None:
        return Path(env) if env else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "nsim"


@lru_cache(maxsize=1)
def fingerprint() -> str:
    """The library's fingerprint: the name of the folder this code reads and writes."""
    here = Path(__file__).parent
    h = hashlib.sha256(sp.__version__.encode())
    for path in sorted(here.rglob("*.py")):   # every module of the package: any change starts afresh
        h.update(path.relative_to(here).as_posix().encode() + path.read_bytes())
    return h.hexdigest()[:16]


def _key_part(arg: Any) -> Any:
    """An argument as JSON for the key: an expression as its tree (srepr where the tree format
    does not reach), a tuple item by item, anything else by its repr."""
    if isinstance(arg, sp.Basic):
        try:
            return expr_tree(arg)
        except FormatError:
            return {"srepr": sp.srepr(arg)}
    if isinstance(arg, tuple):
        return {"tuple": [_key_part(a) for a in arg]}
    return {"repr": repr(arg)}


def _key(step: str, args: tuple) -> str:
    text = json.dumps([step, *map(_key_part, args)], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256((fingerprint() + text).encode()).hexdigest()


def entry_path(step: str, args: tuple, folder: Path | None = None) -> Path | None:
    """The file of the step's entry in ``folder`` (default: the cache folder); None when the
    cache is off or the arguments cannot be spelled as a key (an integer too long to print)."""
    folder = folder if folder is not None else cache_dir()
    if folder is None:
        return None
    try:
        return folder / fingerprint() / f"{step}-{_key(step, args)}.json"
    except (ValueError, RecursionError):
        return None


def canonical(node: Any) -> str:
    """The text of a payload that its checksum is of: compact JSON, keys sorted, ASCII."""
    return json.dumps(node, separators=(",", ":"), sort_keys=True, allow_nan=False)


def entry_text(step: str, shape: Shape, value: Any) -> str:
    """The file content for ``value`` of ``step``; FormatError if it does not fit ``shape``
    or would not read back exactly (a sympy class outside the reader's whitelist, say)."""
    payload = canonical(shape.encode(value))
    back = shape.decode(json.loads(payload), ExprReader())
    if back != value:
        raise FormatError("the value does not read back equal")
    text = (f'{{"format":{json.dumps(FORMAT)},"schema":{SCHEMA},"kind":{json.dumps(step)},'
            f'"sha256":"{hashlib.sha256(payload.encode()).hexdigest()}","payload":{payload}}}')
    if len(text) > MAX_ENTRY_BYTES:
        raise FormatError(f"an entry of {len(text)} bytes (at most {MAX_ENTRY_BYTES})")
    return text


def read_entry(path: Path, step: str, shape: Shape) -> tuple[Any, str | None]:
    """(value, None) for a sound entry of ``step``; (None, what is wrong) otherwise, "" when
    there is no file. Never raises: a damaged or hostile file is a reason, not an error."""
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            return None, ""
        if info.st_size > MAX_ENTRY_BYTES:
            return None, f"{info.st_size} bytes, more than the {MAX_ENTRY_BYTES} an entry may have"
        with open(path, "rb") as fh:
            data = fh.read(MAX_ENTRY_BYTES + 1)
    except FileNotFoundError:
        return None, ""
    except OSError as exc:
        return None, f"unreadable ({type(exc).__name__})"
    try:
        return _decode_entry(data, step, shape), None
    except FormatError as exc:
        return None, str(exc)
    except Exception as exc:  # whatever a damaged file makes a decoder raise, it is recomputed
        return None, f"undecodable ({type(exc).__name__})"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _decode_entry(data: bytes, step: str, shape: Shape) -> Any:
    if len(data) > MAX_ENTRY_BYTES:
        raise FormatError(f"more than the {MAX_ENTRY_BYTES} bytes an entry may have")
    if not data.strip():
        raise FormatError("empty")
    try:
        entry = json.loads(data)
    except (ValueError, RecursionError):
        raise FormatError("not JSON (truncated or another format)") from None
    if not isinstance(entry, dict) or entry.keys() != _FIELDS:
        got = _short(sorted(entry)) if isinstance(entry, dict) else type(entry).__name__
        raise FormatError(f"not an entry: fields {got}, expected {sorted(_FIELDS)}")
    if entry["format"] != FORMAT or entry["schema"] != SCHEMA:
        raise FormatError(f"format {_short(entry['format'])} schema {_short(entry['schema'])}, "
                          f"not {FORMAT!r} schema {SCHEMA}")
    if entry["kind"] != step:
        raise FormatError(f"an entry of kind {_short(entry['kind'])}, not {step!r}")
    node = entry["payload"]
    try:
        text = canonical(node)
    except (ValueError, RecursionError):      # NaN or a nesting json.dumps refuses
        raise FormatError("its payload is not canonical JSON") from None
    if hashlib.sha256(text.encode()).hexdigest() != entry["sha256"]:
        raise FormatError("its payload fails the sha256 checksum")
    try:
        return shape.decode(node, ExprReader())
    except FormatError as exc:
        raise FormatError(f"not a {step} value ({shape.what}): {exc}") from None


def cached_step(step: str, args: tuple, compute: Callable[[], tuple[Any, bool]], shape: Shape) -> Any:
    """``compute()`` returns (value, complete), value of ``shape``; a complete value is stored, a
    stored one of that shape returned without computing. A bad entry is computed again and
    replaced, with a warning; unwritable folders and values that cannot be stored are skipped."""
    path = entry_path(step, args) if enabled() else None
    problem = ""
    if path is not None:
        value, problem = read_entry(path, step, shape)
        if problem is None:
            return value
        if problem:
            LOG.warning("symbolic cache entry %s: %s; computed again", path, problem)
    value, complete = compute()
    if path is None:
        return value
    try:
        if complete:
            write_atomic(path, entry_text(step, shape, value))
            return value
    except FormatError as exc:
        LOG.debug("symbolic cache: %s value not stored: %s", step, exc)
    except (OSError, RecursionError):
        pass
    if problem:
        try:
            path.unlink(missing_ok=True)    # a bad entry not replaced is not left to warn again
        except OSError:
            pass
    return value
