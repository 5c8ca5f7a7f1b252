"""The model: FCC networks of nonlinear springs, their boundaries, energy, equilibrium and rigid bodies.

Nothing here solves anything: a :class:`Network` is geometry, a :class:`SpringEnergy` evaluates energy,
gradient and Hessian for all bonds at once, a boundary says which nodes are held where.
"""

from .geometry import (DIRECTIONS, LATTICE_CONSTANT, VOLUME_PER_NODE, Network, PruneReport, GeometryError,
                       fcc_sphere, fcc_box, prune, straight_runs, check_seed, check_radius,
                       check_sphere_fits, check_box_fits)
from .boundaries import (AXIS_111, Boundary, axis_frame, prestrain_111, affine, fixed_shell, pinned_ball,
                         contracted_ball, deform_box, one_pinned_node, radial_guess)
from .energy import SpringEnergy, Evaluation, HessianPattern, cached_by_mask
from .equilibrium import local_residual_function, local_residuals_function, max_local_residual, DEFAULT_FLOOR
from .bodies import RigidBody, ellipsoid_body, BodyEnergy, body_guess, rotation_derivatives, skew
from .green import CubicConstants, cubic_green, fcc_compliance, fcc_cubic_constants, fcc_green

__all__ = ["DIRECTIONS", "LATTICE_CONSTANT", "VOLUME_PER_NODE", "Network", "PruneReport", "GeometryError",
           "fcc_sphere", "fcc_box", "prune", "straight_runs", "check_seed", "check_radius",
           "check_sphere_fits", "check_box_fits", "AXIS_111", "Boundary", "axis_frame", "prestrain_111",
           "affine", "fixed_shell", "pinned_ball", "contracted_ball", "deform_box", "one_pinned_node",
           "radial_guess", "SpringEnergy", "Evaluation", "HessianPattern", "cached_by_mask",
           "local_residual_function", "local_residuals_function", "max_local_residual", "DEFAULT_FLOOR",
           "RigidBody", "ellipsoid_body", "BodyEnergy", "body_guess", "rotation_derivatives", "skew",
           "CubicConstants", "cubic_green", "fcc_compliance", "fcc_cubic_constants", "fcc_green"]
