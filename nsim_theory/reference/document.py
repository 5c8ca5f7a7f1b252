"""The reference document: where it is shipped, its JSON Schema, reading and validation."""

from __future__ import annotations

import json
import os
import re
from functools import lru_cache
from importlib import resources
from pathlib import Path

from ..errors import NsimError

__all__ = ["VERSION", "FILE_NAME", "SCHEMA_FILE", "ReferenceFormatError", "data_path", "schema", "validate",
           "read", "load", "dumps"]

VERSION = 1
FILE_NAME = f"nsim-reference-v{VERSION}.json"
SCHEMA_FILE = f"nsim-reference-v{VERSION}.schema.json"


class ReferenceFormatError(NsimError, ValueError):
    """A reference or candidate file that is not valid JSON or breaks the schema (one line says where)."""


def data_path() -> Path:
    """Path of the shipped reference file inside the installed package."""
    return Path(str(resources.files(__package__) / "data" / FILE_NAME))


@lru_cache(maxsize=1)
def schema() -> dict:
    """The JSON Schema (draft 2020-12) every reference and candidate file follows."""
    return json.loads((resources.files(__package__) / SCHEMA_FILE).read_text(encoding="utf-8"))


def _where(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _fields(names: list) -> str:
    quoted = ", ".join(repr(n) for n in names)
    return quoted if len(names) == 1 else f"the fields {quoted}"


def _reason(error) -> str:
    """A schema error as a reason, not a dump of the offending object: a choice between sets of
    fields (a point has ``error`` or its values) says which it has both, or neither, of."""
    choices = error.validator_value if error.validator == "oneOf" else None
    if (isinstance(error.instance, dict) and isinstance(choices, list)
            and all(set(c) == {"required"} for c in choices)):
        sets = [list(c["required"]) for c in choices]
        full = [names for names in sets if all(n in error.instance for n in names)]
        if len(full) > 1:
            return f"carries both {' and '.join(_fields(n) for n in full)}: give one or the other, not both"
        lacking = [n for names in sets if any(m in error.instance for m in names)
                   for n in names if n not in error.instance]
        return (f"carries neither {' nor '.join(_fields(n) for n in sets)}"
                + (f" (it lacks {', '.join(map(repr, lacking))})" if lacking else ""))
    shown = repr(error.instance)
    if len(shown) > 60 and error.message.startswith(shown):
        return f"this {type(error.instance).__name__}" + error.message[len(shown):]
    return error.message


def validate(doc: object, *, source: str = "document") -> dict:
    """Raise :class:`ReferenceFormatError` naming the first problem, else return ``doc``.

    Beyond the schema: case ids are unique, and a case id names its kind (``feff/...``).
    """
    import jsonschema
    validator = jsonschema.Draft202012Validator(schema())
    error = jsonschema.exceptions.best_match(validator.iter_errors(doc))
    if error is not None:
        msg = _reason(error)
        msg = msg if len(msg) <= 160 else msg[:157] + "..."
        raise ReferenceFormatError(f"{source}: {_where(error.absolute_path)}: {msg}")
    seen = set()
    for i, case in enumerate(doc["cases"]):
        if case["id"] in seen:
            raise ReferenceFormatError(f"{source}: cases[{i}].id: duplicate case id {case['id']!r}")
        seen.add(case["id"])
        if case["id"].split("/", 1)[0] != case["kind"]:
            raise ReferenceFormatError(f"{source}: cases[{i}].id: {case['id']!r} does not start with its kind "
                                       f"{case['kind']!r}/")
    return doc


def read(path: str | os.PathLike) -> dict:
    """Read and validate a reference or candidate file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ReferenceFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ReferenceFormatError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ReferenceFormatError(f"{path}: not JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    return validate(doc, source=str(path))


def load() -> dict:
    """The shipped reference document (validated)."""
    return read(data_path())


_FLAT = re.compile(r"\[\s*([^\[\]{}]*?)\s*\]")


def dumps(doc: dict) -> str:
    """The document as stable, diff-friendly JSON text (innermost arrays on one line)."""
    text = json.dumps(doc, indent=1, ensure_ascii=False)
    flat = _FLAT.sub(lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text)
    return (flat if json.loads(flat) == doc else text) + "\n"   # never at the cost of a changed value
