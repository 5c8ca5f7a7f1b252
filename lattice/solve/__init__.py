"""Solution: Newton-Krylov minimisation, load continuation, robust paths, linear algebra
(AMG-preconditioned CG, Steihaug truncation), the direct factorisation and a rigid body's relaxation.
"""

from .linalg import (AMGPreconditioner, CGInfo, pcg, TrustRegionStep, steihaug, rigid_body_modes,
                     cholmod_available, greedy_colors, MulticolorGS)
from .direct import (DirectSolveUnavailable, Factorization, FactorizationPreconditioner, factorize, backends,
                     available_memory, Inertia)
from .results import (CONVERGED, MAX_ITER, NO_STEP, STALLED, INVALID_START, CONTINUATION_FAILED,
                      STATUS_MESSAGES, IterationInfo, MinimizeResult, ContinuationResult)
from .steps import (RESOLVABLE_FACTOR, row_norm_max, dot_flat, energy_noise, forcing_term, LineSearchFailed,
                    line_search, TrustOutcome, trust_region_step, relax_nodes)
from .newton import minimize
from .loadsteps import continuation
from .paths import PathStep, robust_step, affine_step, PATHS
from .relax import BodyResult, relax_body

__all__ = ["AMGPreconditioner", "CGInfo", "pcg", "TrustRegionStep", "steihaug", "rigid_body_modes",
           "cholmod_available", "greedy_colors", "MulticolorGS", "DirectSolveUnavailable", "Factorization",
           "FactorizationPreconditioner", "factorize", "backends", "available_memory", "Inertia",
           "CONVERGED", "MAX_ITER", "NO_STEP", "STALLED", "INVALID_START", "CONTINUATION_FAILED",
           "STATUS_MESSAGES", "IterationInfo", "MinimizeResult", "ContinuationResult",
           "RESOLVABLE_FACTOR", "row_norm_max", "dot_flat", "energy_noise", "forcing_term", "LineSearchFailed",
           "line_search", "TrustOutcome", "trust_region_step", "relax_nodes", "minimize", "continuation",
           "PathStep", "robust_step", "affine_step", "PATHS", "BodyResult", "relax_body"]
