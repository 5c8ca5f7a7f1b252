"""Cache entries on disk as data only, checked before use.

An entry is an npz archive of plain arrays or a JSON document, and carries a header
``{"kind", "schema", "key", "sha256"}``: what it holds, the version of its layout, the key it was
computed for, and the SHA-256 of its payload. In an npz the header is the JSON text of the member
:data:`HEADER` (a 0-d unicode array) and the checksum covers every other member (name, dtype,
shape and bytes, by :func:`arrays_sha256`); a JSON entry is ``{**header, "data": payload}`` and the
checksum covers the payload's canonical JSON text (:func:`json_sha256`).

Readers never unpickle (``np.load(..., allow_pickle=False)``, object arrays refused), bound the bytes
they read and the nesting of JSON, and raise :class:`EntryError` with a one-line reason for any entry
they cannot use: unreadable, truncated, empty, of another kind, schema or key, failing its checksum,
or of the wrong shape (:func:`check_array`). Callers recompute such an entry after one warning
(:func:`warn_unusable`).
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from nsim_theory.atomic import write_atomic

from .progress import log

__all__ = ["HEADER", "MAX_ENTRY_BYTES", "MAX_JSON_DEPTH", "PLAIN_KINDS", "EntryError", "arrays_sha256",
           "json_sha256", "write_npz_entry", "read_npz_entry", "write_json_entry", "read_json_entry",
           "read_json", "check_array", "warn_unusable"]

#: the npz member that holds an entry's header
HEADER = "__entry__"
#: the most bytes read from one entry file, and the most its arrays may decompress to
MAX_ENTRY_BYTES = 256 * 2 ** 20
#: the deepest nesting of lists and objects a JSON entry may have
MAX_JSON_DEPTH = 64
#: dtype kinds an entry's arrays may have: bool, signed and unsigned integers, floats, unicode text
PLAIN_KINDS = "biufU"

_ZIP_MAGIC = b"PK\x03\x04"


class EntryError(ValueError):
    """A cache entry that cannot be used; the message says why, in one line."""


def _canonical_json(doc: Any) -> str:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def arrays_sha256(arrays: Mapping[str, np.ndarray]) -> str:
    """SHA-256 over ``arrays`` in name order: each name, dtype, shape and C-order bytes."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.asarray(arrays[name])
        h.update(_canonical_json([name, a.dtype.str, list(a.shape)]).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def json_sha256(doc: Any) -> str:
    """SHA-256 of ``doc``'s canonical JSON text (sorted keys, no spaces, ASCII)."""
    return hashlib.sha256(_canonical_json(doc).encode()).hexdigest()


def _header(kind: str, schema: int, key: Any, sha256: str) -> dict:
    return {"kind": kind, "schema": int(schema), "key": json.loads(json.dumps(key)), "sha256": sha256}


def write_npz_entry(path: str | Path, kind: str, schema: int, key: Any, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write ``arrays`` (plain dtypes) with their header to ``path``, compressed and atomically."""
    arrays = {name: np.asarray(a) for name, a in arrays.items()}
    for name, a in arrays.items():
        if name == HEADER or a.dtype.kind not in PLAIN_KINDS:
            raise TypeError(f"a cache entry holds plain arrays; {name!r} has dtype {a.dtype}")
    header = np.array(_canonical_json(_header(kind, schema, key, arrays_sha256(arrays))))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays, **{HEADER: header})
    return write_atomic(path, buf.getvalue())


def write_json_entry(path: str | Path, kind: str, schema: int, key: Any, doc: Any) -> Path:
    """Write the JSON-able ``doc`` with its header to ``path`` atomically."""
    doc = json.loads(json.dumps(doc))
    return write_atomic(path, json.dumps({**_header(kind, schema, key, json_sha256(doc)), "data": doc}))


def _read_bytes(path: Path, limit: int) -> bytes:
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise EntryError(f"unreadable: {exc.strerror or exc}") from None
    if not data:
        raise EntryError("empty file")
    if len(data) > limit:
        raise EntryError(f"larger than {limit} bytes")
    return data


def _depth_within(doc: Any, most: int) -> bool:
    stack = [(doc, 1)]
    while stack:
        obj, depth = stack.pop()
        if isinstance(obj, (dict, list)):
            if depth > most:
                return False
            stack.extend((v, depth + 1) for v in (obj.values() if isinstance(obj, dict) else obj))
    return True


def read_json(path: str | Path, limit: int | None = None, max_depth: int | None = None) -> Any:
    """The JSON document in ``path``: at most ``limit`` bytes of UTF-8 (default :data:`MAX_ENTRY_BYTES`),
    nested at most ``max_depth`` deep (default :data:`MAX_JSON_DEPTH`); :class:`EntryError` otherwise."""
    max_depth = MAX_JSON_DEPTH if max_depth is None else max_depth
    data = _read_bytes(Path(path), MAX_ENTRY_BYTES if limit is None else limit)
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise EntryError("not UTF-8 text") from None
    except ValueError as exc:
        raise EntryError(f"not valid JSON: {exc}") from None
    except RecursionError:
        raise EntryError("JSON nested too deeply") from None
    if not _depth_within(doc, max_depth):
        raise EntryError(f"JSON nested more than {max_depth} deep")
    return doc


def _load_npz(path: Path, limit: int) -> dict[str, np.ndarray]:
    """Every member of the npz archive in ``path`` (no pickles, bounded sizes)."""
    data = _read_bytes(path, limit)
    if not data.startswith(_ZIP_MAGIC):
        raise EntryError("a pickle, not an npz archive" if data[:1] == b"\x80" else "not an npz archive")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise EntryError("not an npz archive")
            if sum(info.file_size for info in z.zip.infolist()) > limit:
                raise EntryError(f"its arrays take more than {limit} bytes")
            return {name: z[name] for name in z.files}
    except EntryError:
        raise
    except Exception as exc:        # noqa: BLE001 -- a damaged archive fails in many ways (zip, zlib, npy header)
        raise EntryError(f"not a readable npz archive: {type(exc).__name__}: {exc}") from None


def _check_header(header: Any, kind: str, schema: int, key: Any) -> str:
    """The header's checksum, after checking it belongs to an entry of ``kind``, ``schema`` and ``key``."""
    if not isinstance(header, dict) or not {"kind", "schema", "key", "sha256"} <= set(header):
        raise EntryError("no entry header (written by older code, or not by nsim)")
    if header["kind"] != kind:
        raise EntryError(f"an entry of kind {str(header['kind'])[:40]!r}, not {kind!r}")
    if type(header["schema"]) is not int or header["schema"] != schema:
        raise EntryError(f"schema {repr(header['schema'])[:20]}, not {schema}")
    expected = json.loads(json.dumps(key))
    if header["key"] != expected:
        found = header["key"] if isinstance(header["key"], dict) else {}
        if isinstance(expected, dict):
            fields = sorted(k for k in set(expected) | set(found) if found.get(k) != expected.get(k))
            shown = ", ".join(f"{k} {str(found.get(k))[:30]} (expected {str(expected.get(k))[:30]})"
                              for k in fields[:3])
            raise EntryError(f"computed for another key: {shown}")
        raise EntryError("computed for another key")
    if not isinstance(header["sha256"], str):
        raise EntryError("no checksum")
    return header["sha256"]


def _parse_header(text: np.ndarray | None) -> Any:
    """An npz entry's header member parsed (None where it has none)."""
    if text is None or text.dtype.kind != "U" or text.ndim != 0:
        return None
    try:
        return json.loads(str(text[()]))
    except (ValueError, RecursionError):
        raise EntryError("a header that is not JSON") from None


def read_npz_entry(path: str | Path, kind: str, schema: int, key: Any,
                   limit: int | None = None) -> dict[str, np.ndarray]:
    """The arrays of the npz entry in ``path``, checked against ``kind``, ``schema``, ``key`` and
    their checksum (at most ``limit`` bytes, default :data:`MAX_ENTRY_BYTES`); :class:`EntryError` otherwise."""
    members = _load_npz(Path(path), MAX_ENTRY_BYTES if limit is None else limit)
    text = members.pop(HEADER, None)
    sha = _check_header(_parse_header(text), kind, schema, key)
    for name, a in members.items():
        if a.dtype.kind not in PLAIN_KINDS:
            raise EntryError(f"array {name!r} has dtype {a.dtype}, not a plain number or text type")
    if arrays_sha256(members) != sha:
        raise EntryError("checksum mismatch: its arrays are not the ones written")
    return members


def read_json_entry(path: str | Path, kind: str, schema: int, key: Any, limit: int | None = None) -> Any:
    """The payload of the JSON entry in ``path``, checked against ``kind``, ``schema``, ``key`` and
    its checksum; :class:`EntryError` otherwise."""
    doc = read_json(path, limit)
    sha = _check_header(doc if isinstance(doc, dict) and "data" in doc else None, kind, schema, key)
    if json_sha256(doc["data"]) != sha:
        raise EntryError("checksum mismatch: its data is not the data written")
    return doc["data"]


def check_array(arrays: Mapping[str, np.ndarray], name: str, kinds: str, shape: tuple) -> np.ndarray:
    """``arrays[name]``, checked to have a dtype kind in ``kinds`` and ``shape`` (None: any length)."""
    if name not in arrays:
        raise EntryError(f"no array {name!r}")
    a = arrays[name]
    if a.dtype.kind not in kinds:
        raise EntryError(f"array {name!r} has dtype {a.dtype}")
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise EntryError(f"array {name!r} has shape {a.shape}, not {want}")
    return a


def warn_unusable(path: str | Path, why: object, what: str = "cache entry", then: str = "recomputing it") -> None:
    """The one warning for an entry that cannot be used: its file, why, and what happens instead."""
    log.warning("%s %s unusable (%s): %s", what, path, why, then)
