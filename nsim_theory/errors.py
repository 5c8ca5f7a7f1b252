"""One exception hierarchy for the whole project.

Bad input is an exception; a computation that ran but did not converge is data
(``success=False`` on a result) unless the caller asked for an exception.
"""

from __future__ import annotations

import re

__all__ = [
    "abbreviate_numbers",
    "NsimError",
    "LawError",
    "ParseError",
    "NotMonotonicError",
    "DomainError",
    "NotInvertibleError",
    "ConvergenceError",
    "DataError",
]


#: a run of digits too long to read in a message (a 30-digit reference value is not one)
_LONG_DIGITS = re.compile(r"\d{40,}")


def abbreviate_numbers(text: str) -> str:
    """``text`` with every run of 40 or more digits shortened to its first and last digits and its
    length: ``1000...000 (401 digits)``."""
    return _LONG_DIGITS.sub(lambda m: f"{m[0][:4]}...{m[0][-3:]} ({len(m[0])} digits)", text)


class NsimError(Exception):
    """Base class of every error raised on purpose by nsim. A message's long runs of digits are
    abbreviated (:func:`abbreviate_numbers`): a law's numbers may have hundreds of digits."""

    def __init__(self, *args: object) -> None:
        if len(args) == 1 and isinstance(args[0], str):
            args = (abbreviate_numbers(args[0]),)
        super().__init__(*args)


class LawError(NsimError, ValueError):
    """A force-extension law is not acceptable (f(0) != 0, f'(0) <= 0, ...)."""


class ParseError(LawError):
    """A law expression could not be parsed, or names something not allowed."""


class NotMonotonicError(LawError):
    """f is not strictly increasing on its domain, so f^-1 does not exist."""


class NotInvertibleError(NsimError, ValueError):
    """A map of the NSIM chain cannot be inverted (e.g. the odd part of f is linear,
    so k_nl is constant and no effective force exists)."""


class DomainError(NsimError, ValueError):
    """An argument lies outside where the quantity is defined (sigma < 0,
    sigma beyond the range of f, k_lin < k0 where NSIM has no answer)."""


class ConvergenceError(NsimError, RuntimeError):
    """An iterative method stopped before reaching its tolerance."""


class DataError(NsimError, ValueError):
    """Measured data that cannot be used; names the file, column and row."""

    def __init__(self, message: str, *, file: str | None = None,
                 column: str | None = None, row: int | None = None) -> None:
        where = ", ".join(p for p in (
            f"file {file!r}" if file else "",
            f"column {column!r}" if column else "",
            f"row {row}" if row is not None else "") if p)
        super().__init__(f"{where}: {message}" if where else message)
        self.file, self.column, self.row = file, column, row
