"""3D networks of nonlinear springs (SI §2-3 of the NSIM paper) and a Newton-Krylov minimiser.

Build a network (:func:`fcc_sphere`, :func:`fcc_box`), its energy (:class:`SpringEnergy`
with any :class:`nsim_theory.Law`), a boundary (:func:`fixed_shell`, :func:`contracted_ball`,
:func:`deform_box`), minimise (:func:`minimize`, :func:`continuation`), then probe
(:func:`linear_stiffness`, :func:`force_displacement_curve`) and measure stress
(:func:`local_stress`, :func:`macroscopic_stress`). A rigid contracting cell with force and
torque balance: :func:`ellipsoid_body`, :class:`BodyEnergy`, :func:`relax_body`.
:mod:`lattice.scenes` runs the paper's experiments end to end.
"""

from .measure import (Coverage, CoveringCurve, FiniteProbe, ForceDisplacementCurve, LinearStiffness,
                      boundary_stress, covering_curve, directions_to_center, fcc_affine_stress,
                      fcc_elastic_constants, finite_displacement_stiffness, force_displacement_curve,
                      linear_stiffness, local_stress, macroscopic_stress, project, project_strain)
from .network import (DIRECTIONS, VOLUME_PER_NODE, BodyEnergy, Boundary, Evaluation, GeometryError,
                      HessianPattern, Network, PruneReport, RigidBody, SpringEnergy, affine, axis_frame,
                      body_guess, contracted_ball, deform_box, ellipsoid_body, fcc_box, fcc_sphere, fixed_shell,
                      one_pinned_node, pinned_ball, prestrain_111, prune, radial_guess, rotation_derivatives,
                      straight_runs)
from .solve import (STATUS_MESSAGES, BodyResult, ContinuationResult, DirectSolveUnavailable, Factorization,
                    IterationInfo, MinimizeResult, PathStep, affine_step, continuation, factorize, minimize,
                    relax_body, robust_step)

__all__ = [
    # geometry
    "Network", "PruneReport", "GeometryError", "fcc_sphere", "fcc_box", "prune", "straight_runs",
    "DIRECTIONS", "VOLUME_PER_NODE",
    # energy
    "SpringEnergy", "Evaluation", "HessianPattern",
    # boundaries
    "Boundary", "affine", "axis_frame", "prestrain_111", "fixed_shell", "pinned_ball", "contracted_ball",
    "radial_guess", "deform_box", "one_pinned_node",
    # solver
    "minimize", "continuation", "MinimizeResult", "ContinuationResult", "IterationInfo", "STATUS_MESSAGES",
    # probes
    "linear_stiffness", "finite_displacement_stiffness", "force_displacement_curve", "LinearStiffness",
    "FiniteProbe", "ForceDisplacementCurve", "directions_to_center", "covering_curve", "CoveringCurve",
    "Coverage", "factorize", "Factorization", "DirectSolveUnavailable", "robust_step", "affine_step", "PathStep",
    # rigid bodies
    "RigidBody", "ellipsoid_body", "BodyEnergy", "BodyResult", "relax_body", "body_guess",
    "rotation_derivatives",
    # stress
    "local_stress", "macroscopic_stress", "boundary_stress", "project", "project_strain",
    "fcc_affine_stress", "fcc_elastic_constants",
]
