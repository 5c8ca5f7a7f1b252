"""Measurement on an equilibrium: probe stiffness (linear response and force-displacement curves) and
the local stress tensor.
"""

from .stiffness import (LinearStiffness, linear_stiffness, FiniteProbe, finite_displacement_stiffness,
                        directions_to_center, unit_directions, check_nodes, DIRECT_MAX_DOF, CG_MAX_PROBES)
from .curves import (DEFAULT_FORCES, ForceDisplacementCurve, force_displacement_curve, CoveringCurve,
                     covering_curve, Coverage, coverage, CURVE_MAX_ITER, CurveTracer)
from .stress import (bond_tensors, local_stress, macroscopic_stress, boundary_stress, project,
                     project_strain, fcc_affine_stress, fcc_elastic_constants, scalar_stress)
from .zone import NonlinearZone, nonlinear_zone
from .exterior import ExteriorProbe, exterior_probe, unit_force_field
from .elastic_constants import MeasuredConstants, network_elastic_constants

__all__ = ["LinearStiffness", "linear_stiffness", "FiniteProbe", "finite_displacement_stiffness",
           "directions_to_center", "unit_directions", "check_nodes", "DIRECT_MAX_DOF", "CG_MAX_PROBES",
           "DEFAULT_FORCES", "ForceDisplacementCurve", "force_displacement_curve", "CoveringCurve",
           "covering_curve", "Coverage", "coverage", "CURVE_MAX_ITER", "CurveTracer", "bond_tensors",
           "local_stress", "macroscopic_stress", "boundary_stress", "project", "project_strain",
           "fcc_affine_stress", "fcc_elastic_constants", "scalar_stress", "NonlinearZone", "nonlinear_zone",
           "ExteriorProbe", "exterior_probe", "unit_force_field", "MeasuredConstants", "network_elastic_constants"]
