"""Reading measured-data CSV files strictly, and writing results atomically.

Every column name carries its unit (``time_s``, ``voltage_V``, ``force_pN``, ...).
A file that cannot be used raises :class:`~nsim_theory.errors.DataError` naming the
file, the column and the (1-based data) row; nothing is ever written half.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..atomic import write_atomic
from ..jsonable import jsonable
from ..errors import DataError

__all__ = ["Column", "Table", "read_table", "atomic_write_text", "atomic_directory", "write_csv"]

# Units a quantity may be written in, and the factor to the unit this package uses.
_UNIT_HINTS: dict[str, dict[str, str]] = {
    "time": {"ms": "divide by 1000", "us": "divide by 1e6", "min": "multiply by 60"},
    "voltage": {"mV": "divide by 1000", "uV": "divide by 1e6"},
    "force": {"N": "multiply by 1e12", "nN": "multiply by 1000", "fN": "divide by 1000"},
    "displacement": {"m": "multiply by 1e6", "nm": "divide by 1000", "mm": "multiply by 1000"},
    "r": {"m": "multiply by 1e6", "nm": "divide by 1000", "mm": "multiply by 1000"},
    "stress": {"kPa": "multiply by 1000", "mPa": "divide by 1000", "MPa": "multiply by 1e6"},
    "strain": {"percent": "divide by 100", "pct": "divide by 100"},
}


@dataclass(frozen=True)
class Column:
    """A column a file must (or may) have.

    ``kind`` is ``"float"`` (finite unless ``allow_nan``), ``"str"``; ``positive`` /
    ``nonnegative`` bound floats; ``sorted`` requires strictly increasing values
    (NaN rows skipped); ``required=False`` lets the column be absent; ``blank_ok``
    lets single cells be empty (read as NaN / "").
    """

    name: str
    kind: str = "float"
    required: bool = True
    allow_nan: bool = False
    blank_ok: bool = False
    positive: bool = False
    nonnegative: bool = False
    sorted: bool = False


@dataclass(frozen=True)
class Table:
    """Columns of a CSV file as arrays, with where they came from."""

    path: str
    columns: dict[str, np.ndarray]
    lines: np.ndarray = field(repr=False)  # file line number of each data row

    def __len__(self) -> int:
        return len(self.lines)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: object) -> bool:
        return name in self.columns


def _unit_message(wanted: str, header: Sequence[str]) -> str | None:
    """If the header has the wanted quantity in other units (or none), say how to fix it."""
    stem, _, unit = wanted.partition("_")
    for name in header:
        if name == stem:
            return f"column {name!r} carries no unit; name it {wanted!r} (values in {unit})"
        if name.startswith(stem + "_") and name != wanted:
            other = name[len(stem) + 1:]
            hint = _UNIT_HINTS.get(stem, {}).get(other)
            fix = f" ({hint} and rename it)" if hint else " (convert and rename it)"
            return f"column {name!r} is in {other!r} but {wanted!r} is expected{fix}"
    return None


def read_table(path: str | os.PathLike, columns: Sequence[Column], *,
               min_rows: int = 1) -> Table:
    """Read a CSV file with a header row, checking every cell of the named columns.

    Lines starting with ``#`` are comments. Extra columns are kept as strings.

    Raises
    ------
    DataError
        The file is missing, empty, lacks a required column (or has it in other units),
        has a non-numeric, NaN, infinite, out-of-range or unsorted value; the error names
        file, column and row (1-based data row; the file line is in the message).
    """
    p = Path(path)
    fname = str(p)
    if not p.is_file():
        raise DataError("no such file", file=fname)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot be read as UTF-8 text ({exc})", file=fname) from None
    rows: list[tuple[int, list[str]]] = []
    for lineno, rec in enumerate(csv.reader(text.splitlines()), start=1):
        if not rec or all(not c.strip() for c in rec) or rec[0].lstrip().startswith("#"):
            continue
        rows.append((lineno, [c.strip() for c in rec]))
    if not rows:
        raise DataError("the file is empty (no header row)", file=fname)
    header = rows[0][1]
    body = rows[1:]
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise DataError("the header names this column more than once", file=fname, column=dup[0])
    for col in columns:
        if col.required and col.name not in header:
            hint = _unit_message(col.name, header)
            raise DataError(hint or f"required column is missing (the header has {', '.join(header)})",
                            file=fname, column=col.name)
    if len(body) < min_rows:
        raise DataError(f"the file has {len(body)} data row(s); at least {min_rows} needed", file=fname)
    out: dict[str, np.ndarray] = {}
    for j, (lineno, rec) in enumerate(body, start=1):
        if len(rec) != len(header):
            raise DataError(f"has {len(rec)} fields but the header has {len(header)} (line {lineno})",
                            file=fname, row=j)
    lines = np.array([ln for ln, _ in body], dtype=int)
    spec = {c.name: c for c in columns}
    for k, name in enumerate(header):
        cells = [rec[k] for _, rec in body]
        col = spec.get(name)
        if col is None or col.kind == "str":
            if col is not None and not col.blank_ok:
                for j, c in enumerate(cells, start=1):
                    if not c:
                        raise DataError(f"empty cell (line {lines[j - 1]})", file=fname, column=name, row=j)
            out[name] = np.array(cells, dtype=object)
            continue
        values = np.empty(len(cells))
        for j, c in enumerate(cells, start=1):
            where = dict(file=fname, column=name, row=j)
            if not c:
                if col.blank_ok:
                    values[j - 1] = math.nan
                    continue
                raise DataError(f"empty cell (line {lines[j - 1]})", **where)
            try:
                v = float(c)
            except ValueError:
                raise DataError(f"{c!r} is not a number (line {lines[j - 1]})", **where) from None
            if math.isnan(v) and not (col.allow_nan or col.blank_ok):
                raise DataError(f"value is NaN (line {lines[j - 1]})", **where)
            if math.isinf(v):
                raise DataError(f"value is infinite (line {lines[j - 1]})", **where)
            if col.positive and not v > 0:
                raise DataError(f"value {c} must be > 0 (line {lines[j - 1]})", **where)
            if col.nonnegative and v < 0:
                raise DataError(f"value {c} must be >= 0 (line {lines[j - 1]})", **where)
            values[j - 1] = v
        if col.sorted:
            ok = np.flatnonzero(np.isfinite(values))
            bad = np.flatnonzero(np.diff(values[ok]) <= 0)
            if bad.size:
                j = int(ok[bad[0] + 1]) + 1
                raise DataError(f"values must increase strictly, but {values[j - 1]:g} follows "
                                f"{values[ok[bad[0]]]:g} (line {lines[j - 1]}); sort the file",
                                file=fname, column=name, row=j)
        out[name] = values
    return Table(fname, out, lines)


# ----------------------------------------------------------------------------- writing
def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(float(v)) else repr(float(v))
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    return str(v)


def write_csv(path: str | os.PathLike, columns: Mapping[str, Iterable[Any]]) -> None:
    """Write equal-length columns as CSV (atomically; NaN as an empty cell)."""
    names = list(columns)
    data = [list(columns[n]) for n in names]
    n = {len(d) for d in data}
    if len(n) > 1:
        raise ValueError(f"columns of unequal length: {dict(zip(names, map(len, data)))}")
    lines = [",".join(names)]
    lines += [",".join(_fmt(d[i]) for d in data) for i in range(n.pop() if n else 0)]
    atomic_write_text(path, "\n".join(lines) + "\n")


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    write_atomic(path, text)


def json_text(obj: Any) -> str:
    """JSON with NaN/inf turned into null (valid JSON for every reader)."""
    return json.dumps(jsonable(obj), indent=2) + "\n"


class atomic_directory:
    """Context manager: build an output folder in a temporary sibling, then move it in place.

    On an exception the temporary folder is removed and ``path`` is left as it was.
    An existing ``path`` is replaced only after the new one is complete.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        parent = self.path.resolve().parent
        parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{self.path.name}.tmp-"))
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> bool:
        assert self.tmp is not None
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        old = None
        if self.path.exists():
            old = self.path.with_name(f".{self.path.name}.old-{os.getpid()}")
            os.replace(self.path, old)
        os.replace(self.tmp, self.path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return False
