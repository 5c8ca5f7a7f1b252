"""Which numbers a law may spell: what float64 can carry, checked before sympy computes anything.

A law is evaluated by float64 kernels and by mpmath from the same expression, so every number it
holds must be one float64 can carry: at most :data:`FLOAT_MAX` in magnitude and, unless zero, at
least :data:`FLOAT_TINY` (the smallest normal float64; below it a coefficient turns into 0 or a
subnormal of a few bits, and the two routes would evaluate different laws). A number of more
digits than :data:`MAX_DIGITS` is refused as well: Python will not print an integer of more than
4300 digits, and sympy prints a law's numbers in every message and cache key.

The checks run on the syntax tree, before sympy evaluates the string: ``10**10**8`` would make
sympy compute an integer of 10^8 digits, ``9**9**9**9`` one that never ends. Each constant part
is evaluated here in mpmath with its magnitude checked before each power, and each node carries a
bound on the digits of the numbers sympy may form from it (an integer power multiplies them:
``(2*x)**5000`` becomes ``2**5000*x**5000``), refused beyond :data:`MAX_FORMED_DIGITS`. After
sympy has evaluated the string, :func:`check_formed_numbers` checks the numbers it formed.
"""

from __future__ import annotations

import ast
import math
import re
import sys
from decimal import Decimal
from fractions import Fraction

import mpmath
import sympy as sp

from .errors import abbreviate_numbers

__all__ = ["FLOAT_MAX", "FLOAT_TINY", "MAX_DIGITS", "MAX_FORMED_DIGITS", "MAX_EXPRESSION_CHARS",
           "NumberRefused", "decimal_parts", "number_text_problem", "check_tree_numbers", "check_formed_numbers",
           "number_problem", "power_problem", "short", "len_digits"]

#: the largest finite float64 and the smallest normal one
FLOAT_MAX, FLOAT_TINY = sys.float_info.max, sys.float_info.min
#: the most digits a number of a law may have (numerator or denominator)
MAX_DIGITS = 1000
#: the most digits of any number sympy may form while it evaluates a law string
MAX_FORMED_DIGITS = 20000
#: the longest law string read (Python's parser gives up on a sum of about 3000 terms, 15000 characters)
MAX_EXPRESSION_CHARS = 20000

_LOG10_MAX, _LOG10_TINY = math.log10(FLOAT_MAX), math.log10(FLOAT_TINY)
_EXACT_MAX, _EXACT_TINY = Fraction(FLOAT_MAX), Fraction(FLOAT_TINY)
_DEC_MAX, _DEC_TINY = Decimal(FLOAT_MAX), Decimal(FLOAT_TINY)
_BEYOND = "beyond float64 (largest 1.8e308)"
_BELOW = "below float64's smallest normal number 2.225e-308 (float64 would carry it as 0 or with a few bits)"


class NumberRefused(ValueError):
    """A number a law may not hold; the message says which and why (callers wrap it in their error type)."""


def short(text: str, limit: int = 120) -> str:
    """``text`` for a message: runs of many digits abbreviated, and cut to about ``limit`` characters."""
    text = abbreviate_numbers(text)
    return text if len(text) <= limit else f"{text[:limit - 20]}... ({len(text)} characters)"


_DECIMAL = re.compile(r"([+-]?)(\d*)(?:\.(\d*))?(?:[eE]([+-]?\d+))?")


def decimal_parts(text: str) -> tuple[int, int] | None:
    """``(significant digits, decimal exponent of the leading digit)`` of a decimal ``text``
    (``(0, 0)`` for zero; None: not a decimal), read from the text, so ``1e999999999`` costs nothing."""
    m = _DECIMAL.fullmatch(text.strip().replace("_", ""))
    if m is None or not (m[2] or m[3]):
        return None
    digits = (m[2] or "") + (m[3] or "")
    stripped = digits.lstrip("0")
    if not stripped:
        return 0, 0
    exp_text = (m[4] or "0").lstrip("+")
    magnitude = exp_text.lstrip("-").lstrip("0")
    exponent = int(exp_text) if len(magnitude) <= 18 else (-1 if exp_text.startswith("-") else 1) * 10**18
    return len(stripped.rstrip("0")), len(m[2] or "") - (len(digits) - len(stripped)) - 1 + exponent


def number_text_problem(text: str) -> str | None:
    """Why the decimal ``text`` is not a number float64 carries (None: it is one, or it is not a number).

    ``"1e400"`` is beyond float64, ``"1e-400"`` below its normal range (``float`` would make it 0),
    a literal of more than :data:`MAX_DIGITS` significant digits too long."""
    parts = decimal_parts(text)
    if parts is None or parts[0] == 0:
        return None
    sig, top = parts
    shown = short(text.strip(), 40)
    if sig > MAX_DIGITS:
        return f"{shown} has {sig} significant digits (at most {MAX_DIGITS})"
    near = abs(top) in (307, 308, 309)
    if top > 309 or (near and top > 0 and Decimal(text.strip().replace("_", "")).copy_abs() > _DEC_MAX):
        return f"{shown} is {_BEYOND}"
    if top < -309 or (near and top < 0 and Decimal(text.strip().replace("_", "")).copy_abs() < _DEC_TINY):
        return f"{shown} is {_BELOW}"
    return None


# ---------------------------------------------------------------------------- the syntax tree
#: mpmath functions for whitelisted calls of constants, each with an argument beyond which its value
#: is far outside float64 (refused before the call, so exp(exp(exp(10))) computes nothing huge)
_FUNCTIONS = {"exp": (mpmath.exp, 1e4), "sinh": (mpmath.sinh, 1e4), "cosh": (mpmath.cosh, 1e4),
              "log": (mpmath.log, None), "sqrt": (mpmath.sqrt, None), "tanh": (mpmath.tanh, None),
              "asinh": (mpmath.asinh, None), "acosh": (mpmath.acosh, None), "atanh": (mpmath.atanh, None),
              "sin": (mpmath.sin, None), "cos": (mpmath.cos, None), "tan": (mpmath.tan, None),
              "atan": (mpmath.atan, None), "Abs": (abs, None), "LambertW": (mpmath.lambertw, None)}


def _operands(node: ast.AST) -> list[ast.AST]:
    """The sub-expressions of ``node`` that :class:`_Walk` combines (operators and contexts dropped)."""
    if isinstance(node, ast.BinOp):
        return [node.left, node.right]
    if isinstance(node, ast.UnaryOp):
        return [node.operand]
    if isinstance(node, ast.Call):
        return list(node.args)
    return [c for c in ast.iter_child_nodes(node) if isinstance(c, ast.expr)]


class _Walk:
    """Evaluates the constant parts of one syntax tree and bounds the numbers sympy may form, node
    by node from the leaves up (no recursion: a sum of thousands of terms is a tree that deep)."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.done: dict[int, tuple[object, float]] = {}

    def run(self, root: ast.AST) -> None:
        stack = [(root, False)]
        while stack:
            node, ready = stack.pop()
            if ready:
                self.done[id(node)] = self.visit(node)
            else:
                stack.append((node, True))
                stack.extend((child, False) for child in _operands(node))

    def of(self, node: ast.AST) -> tuple[object, float]:
        return self.done[id(node)]

    def refuse(self, node: ast.AST, why: str) -> None:
        part = ast.get_source_segment(self.source, node) or ast.unparse(node)
        raise NumberRefused(f"{short(part, 60)} {why}")

    def check_range(self, node: ast.AST, value) -> None:
        if value is None or not isinstance(value, mpmath.mpf) or not mpmath.isfinite(value) or value == 0:
            return
        if abs(value) > FLOAT_MAX:
            self.refuse(node, f"is {_BEYOND}")
        if abs(value) < FLOAT_TINY:
            self.refuse(node, f"is {_BELOW}")

    def visit(self, node: ast.AST) -> tuple[object, float]:
        """``(value, digits)``: the node's value when it is a constant (else None) and a bound on
        the digits of the numbers sympy may form from it; its operands are done."""
        value, digits = self.evaluate(node)
        if digits > MAX_FORMED_DIGITS:
            self.refuse(node, f"makes sympy form numbers of up to about {digits:.3g} digits (at most "
                              f"{MAX_FORMED_DIGITS})")
        if not isinstance(value, mpmath.mpf):
            value = None
        self.check_range(node, value)
        return value, digits

    def evaluate(self, node: ast.AST) -> tuple[object, float]:
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            known = {"pi": mpmath.pi, "E": mpmath.e}.get(node.id)
            return (None if known is None else +known), 0.0
        if isinstance(node, ast.UnaryOp):
            value, digits = self.of(node.operand)
            return (-value if isinstance(node.op, ast.USub) and value is not None else value), digits
        if isinstance(node, ast.BinOp):
            (a, da), (b, db) = self.of(node.left), self.of(node.right)
            if isinstance(node.op, ast.Pow):
                return self.power(node, a, b), (da * abs(float(b)) if b is not None else da) + db
            return self.arithmetic(node.op, a, b), da + db
        parts = [self.of(child) for child in _operands(node)]
        digits = sum(d for _, d in parts)
        if isinstance(node, ast.Call) and parts and all(v is not None for v, _ in parts):
            name = node.func.id if isinstance(node.func, ast.Name) else ""
            return self.call(node, name, [v for v, _ in parts]), digits
        return None, digits

    def constant(self, node: ast.Constant) -> tuple[object, float]:
        v = node.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return None, 0.0
        if isinstance(v, int):
            text = str(v)
        else:
            text = ast.get_source_segment(self.source, node) or repr(v)
        problem = number_text_problem(text)
        if problem:
            raise NumberRefused(problem)
        parts = decimal_parts(text)
        if parts is None:                   # 0x1f, 0o17, 0b101: an integer, exact as it stands
            return mpmath.mpf(v), float(len(str(abs(v))))
        sig, top = parts
        if sig == 0:
            return mpmath.mpf(0), 1.0
        return mpmath.mpf(text.replace("_", "")), float(sig + abs(top))

    def power(self, node: ast.BinOp, base, exponent):
        if base is None or exponent is None:
            return None
        if base == 0:
            return mpmath.mpf(0) if exponent > 0 else None
        if base < 0 and exponent != mpmath.floor(exponent):
            return None                     # not real: sympy keeps it, the law's checks refuse it
        size = exponent * mpmath.log10(abs(base))
        if size > _LOG10_MAX + 0.01:
            self.refuse(node, f"is {_BEYOND}")
        if size < _LOG10_TINY - 0.01:
            self.refuse(node, f"is {_BELOW}")
        return mpmath.power(base, exponent)

    @staticmethod
    def arithmetic(op: ast.operator, a, b):
        if a is None or b is None:
            return None
        if isinstance(op, ast.Add):
            return a + b
        if isinstance(op, ast.Sub):
            return a - b
        if isinstance(op, ast.Mult):
            return a * b
        if isinstance(op, ast.Div):
            return a / b if b != 0 else None
        return None

    def call(self, node: ast.Call, name: str, args: list):
        fn, largest = _FUNCTIONS.get(name, (None, None))
        if fn is None or len(args) != 1:
            return None
        if largest is not None and abs(args[0]) > largest:
            self.refuse(node, f"is {_BELOW}" if name == "exp" and args[0] < 0 else f"is {_BEYOND}")
        try:
            return fn(args[0])
        except (ValueError, ZeroDivisionError, OverflowError):
            return None


def check_tree_numbers(tree: ast.AST, source: str) -> None:
    """Raise :class:`NumberRefused` if the parsed law ``tree`` (of the text ``source``) spells a number
    float64 cannot carry, or one whose evaluation by sympy would form numbers beyond it."""
    with mpmath.workdps(30):
        _Walk(source).run(tree.body if isinstance(tree, ast.Expression) else tree)


def number_problem(num: sp.Number) -> str | None:
    """Why the sympy number ``num`` is not one float64 carries, read without printing it (None: it
    is one): ``"the number 1000...000 (401 digits), beyond float64 ..."``, or ``"a number of about
    5001 digits (at most 1000)"``."""
    if num.is_zero or not num.is_finite:
        return None
    if num.is_Rational:
        p, q = abs(int(num.p)), int(num.q)
        value = Fraction(p, q)
        if value > _EXACT_MAX:
            return f"the number {_shown(num, p, q)}, {_BEYOND}"
        if value < _EXACT_TINY:
            return f"the number {_shown(num, p, q)}, {_BELOW}"
        if max(p.bit_length(), q.bit_length()) > MAX_DIGITS * 3.33:
            return f"a number of about {max(len_digits(p), len_digits(q))} digits (at most {MAX_DIGITS})"
    elif num.is_Float:
        value = abs(mpmath.mpf(num._mpf_))
        if value > FLOAT_MAX or value < FLOAT_TINY:
            return f"the number {mpmath.nstr(value, 5)}, {_BEYOND if value > 1 else _BELOW}"
    return None


def _shown(num: sp.Rational, p: int, q: int) -> str:
    """``num`` for a message; one whose integers Python will not print is given by its size."""
    if max(len_digits(p), len_digits(q)) < 4000:
        return short(str(num), 40)
    return f"~10^{round(math.log10(p) - math.log10(q))}"


def power_problem(power: sp.Pow) -> str | None:
    """Why the power ``power`` of two numbers, left unevaluated, would be a number float64 does not
    carry once sympy evaluates it (``Pow(10, 10**8, evaluate=False)``: 10^8 digits), or None."""
    base, exponent = power.args
    if not (base.is_Number and exponent.is_Number and base.is_finite and exponent.is_finite) or base.is_zero:
        return None
    if number_problem(base) or number_problem(exponent):
        return None                          # the numbers themselves are refused
    size = float(exponent) * math.log10(abs(float(base)))
    if size > _LOG10_MAX + 0.01:
        return f"the power {short(str(power), 40)}, {_BEYOND}"
    if size < _LOG10_TINY - 0.01:
        return f"the power {short(str(power), 40)}, {_BELOW}"
    return None


def check_formed_numbers(expr: sp.Basic, holder: str = "sympy makes it hold") -> None:
    """Raise :class:`NumberRefused` if ``expr`` (a law string as sympy evaluated it, or an expression
    handed over as such) holds a number float64 cannot carry (``1e300*x*1e300*x`` is ``1e600*x**2``),
    one of more than :data:`MAX_DIGITS` digits, or an unevaluated power of numbers that would be
    one; checked on the expression's atoms and powers, without printing or evaluating them. The
    message begins with ``holder``."""
    for num in expr.atoms(sp.Number):
        problem = number_problem(num)
        if problem:
            raise NumberRefused(f"{holder} {problem}")
    for power in expr.atoms(sp.Pow):
        problem = power_problem(power)
        if problem:
            raise NumberRefused(f"{holder} {problem}")


def len_digits(n: int) -> int:
    """About how many decimal digits the integer ``n`` has (without printing it)."""
    return max(1, int(n.bit_length() * 0.30103) + 1)
