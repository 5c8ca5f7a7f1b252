"""Results of the symbolic work on a law's shape, kept on disk between processes.

The symbolic steps done once per shape (kernel rewrites, the closed-form tree inversion,
the proof that f' > 0, antiderivatives, sup f, the Taylor program) are most of what the
first law of a family costs (compiling with lambdify is most of the rest). Their results are sympy expressions, so they are pickled to
``$NSIM_CACHE_DIR`` (default ``$XDG_CACHE_HOME/nsim`` or ``~/.cache/nsim``) under a key made
of the step, its arguments (``srepr``) and a fingerprint of the library: the sources of
the package's modules and the sympy version, so any change of either starts afresh.
Only completed steps are stored (a time-out may finish on a less loaded machine).
Set ``NSIM_CACHE_DIR`` to an empty string to switch the disk cache off.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterator

import sympy as sp

from .atomic import write_atomic

__all__ = ["cache_dir", "cached_step", "enabled", "using"]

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
def _fingerprint() -> str:
    here = Path(__file__).parent
    h = hashlib.sha256(sp.__version__.encode())
    for path in sorted(here.rglob("*.py")):   # every module of the package: any change starts afresh
        h.update(path.relative_to(here).as_posix().encode() + path.read_bytes())
    return h.hexdigest()[:16]


def _key(step: str, args: tuple) -> str:
    text = repr((step, tuple(sp.srepr(a) if isinstance(a, sp.Basic) else repr(a) for a in args)))
    return hashlib.sha256((_fingerprint() + text).encode()).hexdigest()


def cached_step(step: str, args: tuple, compute: Callable[[], tuple[Any, bool]]) -> Any:
    """``compute()`` returns (value, complete); a complete value is stored, a stored one
    returned without computing. Unreadable entries are recomputed, unwritable folders ignored."""
    folder = cache_dir() if enabled() else None
    path = None if folder is None else folder / _fingerprint() / f"{step}-{_key(step, args)}.pickle"
    if path is not None and path.is_file():
        try:
            return pickle.loads(path.read_bytes())
        except Exception:  # a truncated or foreign file: compute again
            pass
    value, complete = compute()
    if path is not None and complete:
        try:
            write_atomic(path, pickle.dumps(value))
        except (OSError, pickle.PicklingError, TypeError, AttributeError):
            pass
    return value
