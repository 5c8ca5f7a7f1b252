"""Every numbered equation and claim of SI §4 (and main-text Eq. 1) as a checkable object.

One module per section of the SI — :mod:`.model` (§4.1), :mod:`.formulation` (§4.2),
:mod:`.conditions` (§4.3), :mod:`.weak` (§4.3.1), :mod:`.strong` (§4.3.2), :mod:`.power`
(§4.3.3, with :mod:`.regular` for the derived 'iff'), :mod:`.main_text` (SI §2 and Eq. 1) —
registers its claims in :data:`REGISTRY`, in the paper's order. Each :class:`Claim`'s
check returns :class:`Check` objects: at least one ``symbolic`` (a sympy derivation)
and one ``numeric`` (an evaluation by another route: ``mpmath.findroot`` and
``mpmath.diff`` in :mod:`._tools` instead of the library's bracketing Newton, finite
differences against symbolic derivatives, fits against series, laws the derivation
never saw). The verdict is computed from them by :func:`verdict_from`:

* ``holds``     — every check of the printed statement passed;
* ``corrected`` — one failed, and a derived correct form (``correct_form``) passed all its checks;
* ``fails``     — one failed and no correct form survived;
* ``undecided`` — no check could run (the evidence says why).

:func:`chain` is that independent route through the NSIM chain at one stress.
"""

from ._core import REGISTRY, VERDICTS, Check, Claim, Outcome, Verdict, claim, verdict_from, verify
from . import model, formulation, conditions, weak, strong, power, main_text  # noqa: E402,F401  (registration order)
from ._tools import chain

__all__ = ["Check", "Claim", "Outcome", "Verdict", "REGISTRY", "VERDICTS", "verify", "verdict_from", "claim", "chain"]

