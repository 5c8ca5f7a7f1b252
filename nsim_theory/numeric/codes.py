"""The codes of a float64 evaluation: per-point status and route, and the accuracy promised."""

from __future__ import annotations

import numpy as np

from ..errors import ConvergenceError, DomainError, NotInvertibleError, NsimError

__all__ = ["EPS", "TARGET_RTOL", "OK", "NEGATIVE", "BEYOND_RANGE", "SOFTENED", "BEYOND_KNL", "NOT_INVERTIBLE",
           "NOT_CONVERGED", "NOT_A_NUMBER", "OVERFLOW", "LOW_ACCURACY", "IN_JUMP", "STATUS_MESSAGES", "STATUS_ERRORS",
           "NONE", "ZERO", "SERIES", "CLOSED", "ROOT", "EDGE", "EXTENDED", "ROUTE_NAMES", "METHODS"]

EPS = float(np.finfo(float).eps)
TARGET_RTOL = 1e-12          # the accuracy the auto route promises (flagged LOW_ACCURACY above)

# ---------------------------------------------------------------------------- status
OK, NEGATIVE, BEYOND_RANGE, SOFTENED, BEYOND_KNL = 0, 1, 2, 3, 4
NOT_INVERTIBLE, NOT_CONVERGED, NOT_A_NUMBER, OVERFLOW, LOW_ACCURACY = 5, 6, 7, 8, 9
IN_JUMP = 10

STATUS_MESSAGES: dict[int, str] = {
    OK: "ok",
    NEGATIVE: "sigma < 0: NSIM infers tensile stress only",
    BEYOND_RANGE: "sigma at or beyond sup f: no prestrain gives this stress",
    SOFTENED: "k_lin <= k0: the spring softens (or stays linear) under this stress, so no probe "
              "force reproduces its stiffness and NSIM has no answer",
    BEYOND_KNL: "k_lin beyond sup f~': no probe displacement reaches this stiffness",
    NOT_INVERTIBLE: "k_lin is reached by k_nl = f~' at more than one displacement (or k_nl is constant: "
                    "the odd part of f is linear), so (f~')^-1 is not unique and F_eff does not exist",
    NOT_CONVERGED: "an inversion did not converge (nsim_theory.exact.feff_exact may reach this point)",
    NOT_A_NUMBER: "sigma is NaN",
    OVERFLOW: "sigma, k_lin, x_eff or the distance to the domain end is beyond the float64 range, "
              "even in extended precision (nsim_theory.exact.feff_exact, nsim feff --digits, reaches it)",
    LOW_ACCURACY: "value returned, but its estimated relative error exceeds TARGET_RTOL "
                  "(use nsim_theory.exact.feff_exact for this point)",
    IN_JUMP: "k_lin is inside a jump of k_nl = f~' at a kink of f and reached nowhere else: no probe "
             "displacement has this stiffness, so F_eff does not exist",
}
#: the exception an invalid point of each status raises under errors="raise"
STATUS_ERRORS: dict[int, type[NsimError]] = {
    NEGATIVE: DomainError, BEYOND_RANGE: DomainError, SOFTENED: DomainError, BEYOND_KNL: DomainError,
    NOT_INVERTIBLE: NotInvertibleError, NOT_CONVERGED: ConvergenceError, NOT_A_NUMBER: DomainError,
    OVERFLOW: DomainError, IN_JUMP: DomainError,
}

# ---------------------------------------------------------------------------- route
NONE, ZERO, SERIES, CLOSED, ROOT, EDGE, EXTENDED = -1, 0, 1, 2, 3, 4, 5
ROUTE_NAMES: dict[int, str] = {
    NONE: "none (invalid point)", ZERO: "sigma = 0 (exact)", SERIES: "weak-regime series",
    CLOSED: "closed form", ROOT: "root finding", EDGE: "root finding near the domain edge",
    EXTENDED: "root finding in extended range (long double)",
}
METHODS = ("auto", "series", "closed", "root")
