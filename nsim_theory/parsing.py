"""Safe parsing of law expressions.

``sympy.parse_expr`` evaluates its input with Python's ``eval``; we first check the
string's syntax tree against a whitelist (arithmetic, comparisons, tuples, calls of
whitelisted functions by bare name), so nothing but an expression can run, and its numbers
against what float64 carries (:mod:`nsim_theory.magnitudes`), so sympy never computes a number of
millions of digits (``10**10**8``) or one no law can hold (``1e999999``).
"""

from __future__ import annotations

import ast
import keyword
import re

import sympy as sp
from sympy.parsing.sympy_parser import (convert_xor, parse_expr,
                                        standard_transformations)

from .errors import ParseError
from .magnitudes import MAX_EXPRESSION_CHARS, NumberRefused, check_formed_numbers, check_tree_numbers, short

__all__ = ["ALLOWED_FUNCTIONS", "parse_law_expression", "X"]

#: The extension variable of every law.
X = sp.Symbol("x", real=True)

#: Names a law string may call or mention besides its variable and parameters.
ALLOWED_FUNCTIONS: dict[str, object] = {
    name: getattr(sp, name) for name in (
        "exp", "log", "sqrt", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh",
        "sin", "cos", "tan", "atan", "Abs", "sign", "Piecewise", "Heaviside",
        "Min", "Max", "Rational", "LambertW")
}
_CONSTANTS = {"pi": sp.pi, "E": sp.E, "oo": sp.oo}

_ALLOWED_NODES = (
    ast.Expression, ast.BinOp, ast.UnaryOp, ast.Constant, ast.Name, ast.Load,
    ast.Call, ast.Tuple, ast.Compare, ast.BoolOp,
    ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd, ast.BitXor,
    ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.And, ast.Or, ast.BitAnd, ast.BitOr,
)
_PARAM = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


#: how to call the whitelisted functions that take more than one argument, for error messages
_CALL_EXAMPLES = {"Piecewise": "Piecewise((x, x < 0), (x + x**3, True))", "Min": "Min(x, 2*x)",
                  "Max": "Max(x, 2*x)", "Rational": "x + Rational(1, 3)*x**3"}


def _example(name: str) -> str:
    """A call of the whitelisted function ``name`` that a law could contain."""
    return _CALL_EXAMPLES.get(name, f"{name}(x)")


def _check_tree(text: str) -> set[str]:
    """Return the free names of ``text`` after checking its syntax tree is harmless."""
    source = text.replace("^", "**")
    shown = short(text)
    try:
        tree = ast.parse(source, mode="eval")
    except SyntaxError as exc:
        if "integer string conversion" in exc.msg:    # Python reads no integer of more than 4300 digits
            raise ParseError(f"expression {shown!r}: an integer of more than 4300 digits is beyond float64 "
                             "(largest 1.8e308); a law holds only numbers float64 can carry") from None
        raise ParseError(f"malformed expression {shown!r}: {short(exc.msg, 80)} at column {exc.offset}") from None
    except (RecursionError, MemoryError):
        raise ParseError(f"expression {shown!r} is too long or nested too deeply for Python's parser") from None
    names: set[str] = set()
    callees = {id(node.func) for node in ast.walk(tree) if isinstance(node, ast.Call)}
    for node in ast.walk(tree):
        if not isinstance(node, _ALLOWED_NODES):
            raise ParseError(
                f"expression {shown!r} uses {type(node).__name__}, which a law may not "
                "contain (only arithmetic, comparisons and whitelisted functions)")
        if isinstance(node, ast.Constant) and not isinstance(node.value, (int, float)):
            raise ParseError(f"expression {shown!r} contains the literal {short(repr(node.value), 60)}; "
                             "only numbers are allowed")
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in ALLOWED_FUNCTIONS:
                called = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
                raise ParseError(
                    f"expression {shown!r} calls {short(called, 60)!r}, which is not an allowed function; "
                    f"allowed: {', '.join(sorted(ALLOWED_FUNCTIONS))}")
            if node.keywords:
                raise ParseError(f"expression {shown!r}: keyword arguments are not allowed")
        if isinstance(node, ast.Name):
            if node.id in ALLOWED_FUNCTIONS and id(node) not in callees:
                raise ParseError(f"expression {shown!r} names the function {node.id!r} without calling it; "
                                 f"a law is an expression in x: write it applied, e.g. {_example(node.id)!r}")
            if node.id.startswith("_") or keyword.iskeyword(node.id) or not _PARAM.match(node.id):
                raise ParseError(f"expression {shown!r} names {node.id!r}, which is not a valid parameter name")
            names.add(node.id)
    try:
        check_tree_numbers(tree, source)
    except NumberRefused as exc:
        raise ParseError(f"expression {shown!r}: {exc}; a law holds only numbers float64 can carry") from None
    return names


def _typed_number(literal, *precision) -> sp.Rational:
    """A decimal literal of a law string as the exact number it spells (sympy's parser hands
    it over as text): ``0.7123456`` is 7123456/10**7, ``2.0`` is 2, ``1e-3`` is 1/1000."""
    return sp.Rational(str(literal))


def parse_law_expression(text: str) -> sp.Expr:
    """Parse ``text`` (a formula in ``x`` and parameters) into a sympy expression.

    Unknown names become real symbols (the law's parameters); ``^`` means power.
    A decimal number means the number it spells, exactly, as a parameter value does
    (``0.1`` is 1/10): not its 53-bit float, whose 15–17 digits would put a pole at
    ``x = 1/0.7123456`` off its exact place and leave sup f finite, nor a Float that
    sympy would carry at 15 digits. ``x/sqrt(2.0 - x**2)`` is ``x/sqrt(2 - x**2)``.
    Raises :class:`ParseError` on anything that is not a plain formula, on a string longer than
    :data:`~nsim_theory.magnitudes.MAX_EXPRESSION_CHARS`, and on a number float64 cannot carry
    (``1e400``, ``1e-400``, ``10**10**8``; checked before sympy computes it).
    """
    if not isinstance(text, str) or not text.strip():
        raise ParseError("a law expression must be a non-empty string")
    if len(text) > MAX_EXPRESSION_CHARS:
        raise ParseError(f"expression {short(text)!r} is {len(text)} characters long "
                         f"(at most {MAX_EXPRESSION_CHARS})")
    names = _check_tree(text)
    local = {n: sp.Symbol(n, real=True) for n in names
             if n not in ALLOWED_FUNCTIONS and n not in _CONSTANTS}
    local["x"] = X
    glob = {"__builtins__": {}, **ALLOWED_FUNCTIONS, **_CONSTANTS,
            "Integer": sp.Integer, "Float": _typed_number, "Symbol": sp.Symbol}
    try:
        expr = parse_expr(text, local_dict=local, global_dict=glob,
                          transformations=standard_transformations + (convert_xor,),
                          evaluate=True)
    except Exception as exc:  # sympy raises many types for malformed input
        raise ParseError(f"could not parse {short(text)!r}: {short(str(exc))}") from None
    if not isinstance(expr, sp.Expr):
        raise ParseError(f"{short(text)!r} is not an expression (got {type(expr).__name__})")
    try:
        check_formed_numbers(expr)
    except NumberRefused as exc:
        raise ParseError(f"expression {short(text)!r}: {exc}; a law holds only numbers float64 can carry") from None
    return expr
