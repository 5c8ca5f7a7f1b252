"""NSIM in 3D: the remote reference curve, the macro-rheology box, NSIM applied to simulated probes,
the metrics that compare it with the true stress, and the Lame solution of a contracting sphere.
"""

from .reference import (Reference3D, reference_curve, reference_params, reference_realisation, RealisationRule,
                        BOUNDARIES, EXTERIOR_LINEAR_LEVEL, exterior_constants)
from .theory import theory_reference, theory_feff
from .macro import MacroRheology, macro_rheology, GEOMETRIES, strain_tensor, calibrate_3d
from .inference import NsimProbes, infer_probes
from .metrics import (Correlation, log_pearson, Regression, log_regression, Fraction, within_factor, Decay,
                      binned_decay, nsim_metrics, max_local_residual)
from .lame import LameSphere, lame_sphere, isotropic_moduli

__all__ = ["Reference3D", "reference_curve", "reference_params", "reference_realisation", "RealisationRule",
           "BOUNDARIES", "EXTERIOR_LINEAR_LEVEL", "exterior_constants",
           "theory_reference", "theory_feff", "MacroRheology", "macro_rheology", "GEOMETRIES",
           "strain_tensor", "calibrate_3d", "NsimProbes", "infer_probes", "Correlation", "log_pearson",
           "Regression", "log_regression", "Fraction", "within_factor", "Decay", "binned_decay",
           "nsim_metrics", "max_local_residual", "LameSphere", "lame_sphere", "isotropic_moduli"]
