"""The data-only format of the symbolic disk cache: tagged JSON values, sympy trees as JSON.

:mod:`nsim_theory.shape_cache` stores the value of each symbolic step as JSON in which every
node says what it is: ``{"expr": TREE}``, ``{"tuple": [...]}``, ``{"list": [...]}``,
``{"dict": {...}}``, ``{"record": "Bounded", "fields": {...}}``, ``{"float": "0.5"}``, and strings,
integers, booleans and null as themselves.

A sympy expression is its ``srepr`` tree spelled in JSON, arguments in their stored order:
``Add(Integer(-1), exp(Mul(Symbol('mu', real=True), Symbol('x', real=True))))`` is
``["Add", ["Integer", -1], ["exp", ["Mul", ["Symbol", "mu", {"real": true}], ["Symbol", "x",
{"real": true}]]]]``: the file is parsed by :func:`json.loads`, which makes only lists, dicts,
strings and numbers, and does so in C, several times faster than srepr text is parsed into a
Python syntax tree. :class:`ExprReader` builds the expression by walking the lists, where a node may only be

* ``[NAME, node, ...]`` with NAME a sympy class of :data:`CLASSES`;
* an atom: ``["Symbol", name, {assumption: bool}]``, ``["Dummy", name, dummy_index,
  {assumption: bool}]``, ``["Integer", n]``, ``["Rational", p, q]``, ``["Float", digits, precision]``;
* the name of a constant of :data:`CONSTANTS` (``"oo"``, ``"-oo"``, ``"pi"``, ``"true"``, ...).

So nothing read from a file can name a callable outside that table, and reading runs no code of
the file's choosing. Compound nodes are built with ``evaluate=False`` (a stored tree is already
sympy's canonical one), so an entry cannot make sympy compute either (a power ``2**(10**12)`` stays
a tree). The number and depth of its nodes and the size of its literals are bounded (``MAX_*``).
Within one entry a Symbol or Dummy is one object (a Dummy of one ``dummy_index`` is one Dummy, as
when it was written).

Each step states the :class:`Shape` of its value (:data:`EXPR`, :func:`tuple_of`, :func:`record`,
...): writing checks the value against it, reading builds nothing but a value of that shape.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import sympy as sp
from mpmath.libmp import repr_dps
from mpmath.libmp import to_str as mpf_to_str
from sympy.codegen.cfunctions import expm1, log1p
from sympy.core import relational
from sympy.core.assumptions_generated import defined_facts
from sympy.functions.elementary.piecewise import ExprCondPair

__all__ = ["FormatError", "Shape", "EXPR", "STR", "INT", "FLOAT", "BOOL", "optional", "tuple_of", "list_of",
           "dict_of", "record", "int_in", "CLASSES", "CONSTANTS", "ExprReader", "expr_tree",
           "MAX_NODES", "MAX_DEPTH", "MAX_LITERAL_CHARS", "MAX_INT_DIGITS", "MAX_PRECISION"]

#: bounds on what one entry may hold (a larger value is not stored, a larger entry not read)
MAX_NODES = 200_000             # sympy nodes built for one entry, all its expressions together
MAX_DEPTH = 200                 # nesting of one expression
MAX_LITERAL_CHARS = 4_000       # a symbol's name, a Float's digits
MAX_INT_DIGITS = 1_000          # an Integer's or a Rational's digits
MAX_PRECISION = 10_000          # a Float's precision in bits


class FormatError(ValueError):
    """A value that does not fit its shape, or JSON that is not a whitelisted sympy tree."""


#: the compound sympy classes an expression may contain, built with ``evaluate=False``: the
#: arithmetic, the functions of law strings and of their derivatives, rewrites (expm1, log1p)
#: and closed forms, Piecewise with its conditions, and the unevaluated limit of a failed sup
_EVALUATED = (sp.Add, sp.Mul, sp.Pow, sp.exp, sp.log, expm1, log1p, sp.Abs, sp.sign, sp.Heaviside,
              sp.DiracDelta, sp.Min, sp.Max, sp.LambertW,
              sp.sinh, sp.cosh, sp.tanh, sp.coth, sp.asinh, sp.acosh, sp.atanh,
              sp.sin, sp.cos, sp.tan, sp.cot, sp.asin, sp.acos, sp.atan, sp.acot,
              sp.Piecewise, sp.And, sp.Or, sp.Not, relational.Equality, relational.Unequality,
              relational.StrictLessThan, relational.LessThan, relational.StrictGreaterThan,
              relational.GreaterThan)
_PLAIN = (ExprCondPair, sp.Tuple, sp.Limit)      # these take no ``evaluate`` and compute nothing
CLASSES: dict[str, type] = {c.__name__: c for c in _EVALUATED + _PLAIN}

#: the sympy singletons an expression may name (the names srepr prints them by)
CONSTANTS: dict[str, sp.Basic] = {"oo": sp.oo, "-oo": sp.S.NegativeInfinity, "zoo": sp.zoo, "nan": sp.nan,
                                  "pi": sp.pi, "E": sp.E, "I": sp.I, "EulerGamma": sp.EulerGamma,
                                  "Catalan": sp.Catalan, "GoldenRatio": sp.GoldenRatio, "true": sp.true,
                                  "false": sp.false}

_ASSUMPTIONS = frozenset(defined_facts)
_INT_BOUND = 10 ** MAX_INT_DIGITS
_CONSTANT_NAMES = {type(v): k for k, v in CONSTANTS.items()}


def expr_tree(expr: sp.Basic) -> Any:
    """``expr`` as its JSON tree (lists, strings, numbers); FormatError for a class outside
    :data:`CLASSES` or an atom the reader would refuse (such a value is simply not stored)."""
    memo: dict[int, Any] = {}

    def tree(e: sp.Basic) -> Any:
        got = memo.get(id(e))
        if got is not None:
            return got
        cls = type(e)
        if e.args:
            if CLASSES.get(cls.__name__) is not cls:
                raise FormatError(f"{cls.__name__} is not a storable sympy class")
            out = [cls.__name__, *map(tree, e.args)]
        elif cls in _CONSTANT_NAMES:
            out = _CONSTANT_NAMES[cls]
        elif cls is sp.Dummy:
            out = ["Dummy", e.name, e.dummy_index, dict(e._assumptions_orig)]
        elif cls is sp.Symbol:
            out = ["Symbol", e.name, dict(e._assumptions_orig)]
        elif isinstance(e, sp.Integer):
            out = ["Integer", int(e)]
        elif isinstance(e, sp.Rational):
            out = ["Rational", int(e.p), int(e.q)]
        elif isinstance(e, sp.Float):
            out = ["Float", mpf_to_str(e._mpf_, repr_dps(e._prec)), int(e._prec)]
        else:
            raise FormatError(f"{cls.__name__} is not a storable atom")
        memo[id(e)] = out
        return out
    if not isinstance(expr, sp.Basic):
        raise FormatError(f"expected a sympy expression, got {type(expr).__name__}")
    return tree(expr)


class ExprReader:
    """Builds expressions from :func:`expr_tree` trees, for one entry: a budget of nodes shared by
    its expressions, and one object per Symbol or Dummy (name, assumptions, dummy_index)."""

    def __init__(self) -> None:
        self.nodes = 0
        self.atoms: dict[tuple, sp.Basic] = {}

    def read(self, node: Any, depth: int = 0) -> sp.Basic:
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise FormatError(f"more than {MAX_NODES} sympy nodes")
        if depth > MAX_DEPTH:
            raise FormatError(f"nested deeper than {MAX_DEPTH}")
        if type(node) is str:
            got = CONSTANTS.get(node)
            if got is None:
                raise FormatError(f"{node[:60]!r} is not a sympy constant the cache stores")
            return got
        if type(node) is not list or not node or type(node[0]) is not str:
            raise FormatError(f"{type(node).__name__} where a sympy node [name, ...] belongs")
        name = node[0]
        cls = CLASSES.get(name)
        if cls is not None:
            return _construct(cls, [self.read(a, depth + 1) for a in node[1:]])
        if name == "Integer" and len(node) == 2 and type(node[1]) is int and -_INT_BOUND < node[1] < _INT_BOUND:
            return sp.Integer(node[1])      # the commonest atom, checked here in one line
        atom = _ATOM_BUILDERS.get(name)
        if atom is None:
            raise FormatError(f"{name[:60]!r} is not a whitelisted sympy class")
        return atom(self, node)


def _construct(cls: type, args: list) -> sp.Basic:
    try:
        if cls is ExprCondPair:
            if len(args) != 2 or not isinstance(args[1], sp.logic.boolalg.Boolean) or args[1].has(sp.Piecewise):
                raise FormatError("ExprCondPair of an expression and a condition without Piecewise expected")
            return cls(*args)
        if cls is sp.Piecewise and not all(type(a) is ExprCondPair for a in args):
            raise FormatError("Piecewise of ExprCondPairs expected")
        if cls in _PLAIN:
            return cls(*args)
        return cls(*args, evaluate=False)
    except FormatError:
        raise
    except Exception as exc:  # sympy refuses these arguments (wrong count or kind)
        raise FormatError(f"{cls.__name__} of these arguments: {type(exc).__name__}") from None


def _literals(node: list, types: tuple) -> list:
    """The literal arguments of an atom's node, of exactly these types, bounded in size."""
    args = node[1:]
    if len(args) != len(types) or not all(type(a) is t for a, t in zip(args, types)):
        raise FormatError(f"{node[0]} takes {len(types)} arguments of type {', '.join(t.__name__ for t in types)}")
    for a in args:
        if type(a) is str and len(a) > MAX_LITERAL_CHARS:
            raise FormatError(f"a string of {len(a)} characters")
        if type(a) is int and not -_INT_BOUND < a < _INT_BOUND:
            raise FormatError(f"an integer of more than {MAX_INT_DIGITS} digits")
    return args


def _short_keys(given: dict) -> str:
    keys = ", ".join(repr(k)[:40] for k in list(given)[:4])
    return "{" + keys + (", ..." if len(given) > 4 else "") + "}"


def _assumptions(given: dict) -> dict:
    if not all(k in _ASSUMPTIONS and type(v) is bool for k, v in given.items()):
        raise FormatError(f"assumptions {_short_keys(given)}: sympy assumption names with bool values expected")
    return given


def _symbol(reader: ExprReader, node: list) -> sp.Basic:
    name, given = _literals(node, (str, dict))
    key = ("Symbol", name, tuple(_assumptions(given).items()))
    got = reader.atoms.get(key)
    if got is None:
        try:
            got = reader.atoms[key] = sp.Symbol(name, **given)
        except (ValueError, TypeError) as exc:  # inconsistent assumptions
            raise FormatError(f"Symbol({name[:40]!r}) with these assumptions: {type(exc).__name__}") from None
    return got


def _dummy(reader: ExprReader, node: list) -> sp.Basic:
    name, index, given = _literals(node, (str, int, dict))
    key = ("Dummy", name, index, tuple(_assumptions(given).items()))
    got = reader.atoms.get(key)
    if got is None:
        try:
            got = reader.atoms[key] = sp.Dummy(name, dummy_index=index, **given)
        except (ValueError, TypeError) as exc:  # inconsistent assumptions
            raise FormatError(f"Dummy({name[:40]!r}) with these assumptions: {type(exc).__name__}") from None
    return got


def _integer(reader: ExprReader, node: list) -> sp.Basic:
    (n,) = _literals(node, (int,))
    return sp.Integer(n)


def _rational(reader: ExprReader, node: list) -> sp.Basic:
    p, q = _literals(node, (int, int))
    if q <= 0:
        raise FormatError("a Rational with a denominator <= 0")
    return sp.Rational(p, q)


def _float(reader: ExprReader, node: list) -> sp.Basic:
    digits, precision = _literals(node, (str, int))
    if not 1 <= precision <= MAX_PRECISION:
        raise FormatError(f"a Float of precision {precision} (1 to {MAX_PRECISION} bits)")
    try:
        return sp.Float(digits, precision=precision)
    except (ValueError, TypeError):
        raise FormatError(f"a Float of the digits {digits[:40]!r}") from None


_ATOM_BUILDERS: dict[str, Callable[[ExprReader, list], sp.Basic]] = {
    "Symbol": _symbol, "Dummy": _dummy, "Integer": _integer, "Rational": _rational, "Float": _float}


# ---------------------------------------------------------------------------- shapes
class Shape:
    """What a step's value is: ``encode`` gives its tagged JSON (FormatError if the value does
    not fit), ``decode`` builds the value from such JSON (FormatError if the JSON does not fit)."""

    what = "value"

    def encode(self, value: Any) -> Any:
        raise NotImplementedError

    def decode(self, node: Any, reader: ExprReader) -> Any:
        raise NotImplementedError

    def __repr__(self) -> str:
        return self.what


def _mismatch(shape: Shape, got: Any) -> FormatError:
    return FormatError(f"{shape.what} expected, got {type(got).__name__}")


class _Expr(Shape):
    what = "expr"

    def encode(self, value):
        return {"expr": expr_tree(value)}

    def decode(self, node, reader):
        if not (isinstance(node, dict) and node.keys() == {"expr"}):
            raise _mismatch(self, node)
        return reader.read(node["expr"])


class _Plain(Shape):
    """A str, int or bool, stored as itself."""

    def __init__(self, kind: type) -> None:
        self.kind, self.what = kind, kind.__name__

    def encode(self, value):
        if type(value) is not self.kind:
            raise _mismatch(self, value)
        return value

    def decode(self, node, reader):
        if type(node) is not self.kind:
            raise _mismatch(self, node)
        return node


class _Float(Shape):
    what = "float"

    def encode(self, value):
        if type(value) is not float:
            raise _mismatch(self, value)
        return {"float": repr(value)}

    def decode(self, node, reader):
        if not (isinstance(node, dict) and node.keys() == {"float"} and isinstance(node["float"], str)
                and len(node["float"]) <= 40):
            raise _mismatch(self, node)
        try:
            return float(node["float"])
        except ValueError:
            raise _mismatch(self, node) from None


class _IntIn(Shape):
    def __init__(self, lo: int, hi: int) -> None:
        self.lo, self.hi, self.what = lo, hi, f"int in [{lo}, {hi}]"

    def encode(self, value):
        if type(value) is not int or not self.lo <= value <= self.hi:
            raise FormatError(f"{self.what} expected, got {value!r}")
        return value

    def decode(self, node, reader):
        return self.encode(node)


class _Optional(Shape):
    def __init__(self, inner: Shape) -> None:
        self.inner, self.what = inner, f"{inner.what} or None"

    def encode(self, value):
        return None if value is None else self.inner.encode(value)

    def decode(self, node, reader):
        return None if node is None else self.inner.decode(node, reader)


class _Tuple(Shape):
    def __init__(self, items: tuple[Shape, ...]) -> None:
        self.items, self.what = items, f"tuple of ({', '.join(s.what for s in items)})"

    def encode(self, value):
        if type(value) is not tuple or len(value) != len(self.items):
            raise _mismatch(self, value)
        return {"tuple": [s.encode(v) for s, v in zip(self.items, value)]}

    def decode(self, node, reader):
        if not (isinstance(node, dict) and node.keys() == {"tuple"} and isinstance(node["tuple"], list)
                and len(node["tuple"]) == len(self.items)):
            raise _mismatch(self, node)
        return tuple(s.decode(v, reader) for s, v in zip(self.items, node["tuple"]))


class _List(Shape):
    def __init__(self, item: Shape, min_len: int, max_len: int | None) -> None:
        self.item, self.min_len, self.max_len = item, min_len, max_len
        count = (f"{min_len} " if max_len == min_len else "" if not min_len and max_len is None
                 else f"at least {min_len} " if max_len is None else f"{min_len} to {max_len} ")
        self.what = f"list of {count}{item.what}"

    def fits(self, items: Any) -> bool:
        return isinstance(items, list) and self.min_len <= len(items) <= (self.max_len or math.inf)

    def encode(self, value):
        if type(value) is not list or not self.fits(value):
            raise _mismatch(self, value)
        return {"list": [self.item.encode(v) for v in value]}

    def decode(self, node, reader):
        if not (isinstance(node, dict) and node.keys() == {"list"} and self.fits(node["list"])):
            raise _mismatch(self, node)
        return [self.item.decode(v, reader) for v in node["list"]]


class _Dict(Shape):
    def __init__(self, value: Shape, keys: tuple[str, ...]) -> None:
        self.value, self.keys = value, keys
        self.what = f"dict of {{{', '.join(keys)}}} to {value.what}"

    def encode(self, value):
        if type(value) is not dict or set(value) != set(self.keys):
            raise _mismatch(self, value)
        return {"dict": {k: self.value.encode(v) for k, v in value.items()}}

    def decode(self, node, reader):
        if not (isinstance(node, dict) and node.keys() == {"dict"} and isinstance(node["dict"], dict)
                and set(node["dict"]) == set(self.keys)):
            raise _mismatch(self, node)
        return {k: self.value.decode(v, reader) for k, v in node["dict"].items()}


class _Record(Shape):
    def __init__(self, cls: type, fields: dict[str, Shape]) -> None:
        names = {f.name for f in dataclasses.fields(cls)}
        if set(fields) != names:
            raise TypeError(f"record({cls.__name__}) needs a shape for each field: {sorted(names)}")
        self.cls, self.fields = cls, fields
        self.what = f"{cls.__name__}({', '.join(f'{k}={s.what}' for k, s in fields.items())})"

    def encode(self, value):
        if type(value) is not self.cls:
            raise _mismatch(self, value)
        return {"record": self.cls.__name__,
                "fields": {k: s.encode(getattr(value, k)) for k, s in self.fields.items()}}

    def decode(self, node, reader):
        if not (isinstance(node, dict) and node.keys() == {"record", "fields"} and node["record"] == self.cls.__name__
                and isinstance(node["fields"], dict) and node["fields"].keys() == self.fields.keys()):
            raise _mismatch(self, node)
        return self.cls(**{k: s.decode(node["fields"][k], reader) for k, s in self.fields.items()})


EXPR: Shape = _Expr()
STR: Shape = _Plain(str)
INT: Shape = _Plain(int)
BOOL: Shape = _Plain(bool)
FLOAT: Shape = _Float()


def optional(shape: Shape) -> Shape:
    """``shape`` or None."""
    return _Optional(shape)


def tuple_of(*items: Shape) -> Shape:
    """A tuple of exactly these shapes."""
    return _Tuple(items)


def list_of(item: Shape, *, min_len: int = 0, max_len: int | None = None) -> Shape:
    """A list of ``item``, of ``min_len`` to ``max_len`` items."""
    return _List(item, min_len, max_len)


def dict_of(value: Shape, keys: tuple[str, ...]) -> Shape:
    """A dict with exactly these string keys, each to a ``value``."""
    return _Dict(value, tuple(keys))


def int_in(lo: int, hi: int) -> Shape:
    """An int from ``lo`` to ``hi`` (an index into the caller's list, say)."""
    return _IntIn(lo, hi)


def record(cls: type, **fields: Shape) -> Shape:
    """An instance of the dataclass ``cls`` (given by the caller, never named by a file), a
    shape for each of its fields."""
    return _Record(cls, fields)
