"""When a scene can work: the cell must fit its sphere, and a relaxed scene must be physical.

Measured rule (docs/nsim3d.md, "When a cell fits its sphere"): a cell of extent ``a`` (the
pinned ball's radius; the ellipsoid's long semi-axis) contracted by ``c`` inside a clamped
sphere of radius ``R`` moves its surface by ``c a`` against a gap of ``R - a``. The largest bond
strain of the relaxed network is (0.92-1.14) x ``c a / (R - a)`` for the pinned ball (1.2-1.45
below 0.1) and (0.45-0.72) x for the 5:1 ellipsoid, over R = 8-16, c = 0.05-0.55, a/R = 0.1-0.8
(exponential law, mu = 50, L_f = 10). So the geometry says how far bonds will be stretched before
anything is computed, and a scene refuses (:class:`SceneGeometryError`) when

* the contraction is not a fraction in (0, 1) (a homogeneous prestrain: zero);
* the pinned ball is smaller than the first neighbour shell (``a < 1``: the centre node alone,
  shrinking it moves nothing, and the solve "converges" only by the absolute tolerance);
* the predicted largest bond strain (``c a / (R - a)`` x :data:`BALL_SHAPE` or
  :data:`ELLIPSOID_SHAPE`; the exact affine bond strain of a prestrain) exceeds
  :data:`MAX_BOND_STRAIN`;
* fewer than :data:`MIN_GAP` lattice spacings of free network lie between the cell and the shell;
* probes are asked but none can lie between the cell and ``margin`` from the shell.

After the run, :func:`physical_flags` refuses success to a relaxed network whose bonds are
stretched beyond :data:`MAX_BOND_STRAIN` (the exponential law at mu = 50 gives 7e10 there), whose
forces are not finite, or whose "convergence" is an absolute tolerance met by a network that
carries no stress.
"""

from __future__ import annotations

import math

import numpy as np

from nsim_theory.errors import DomainError

from ..network import DIRECTIONS, GeometryError, check_radius, prestrain_111

__all__ = ["SceneGeometryError", "MAX_BOND_STRAIN", "BALL_SHAPE", "ELLIPSOID_SHAPE", "MIN_GAP", "MIN_CELL_RADIUS",
           "cell_strain", "check_pinned_sphere", "check_ellipsoid_cell", "check_prestrain", "physical_flags",
           "max_bond_strain"]

#: largest bond strain (l / l0 - 1): a scene predicted to exceed it is refused, a relaxed scene
#: that exceeds it is flagged
MAX_BOND_STRAIN = 0.5
#: measured largest bond strain / (c a / (R - a)): pinned ball 0.92-1.14 (1.2-1.45 below 0.1),
#: 5:1 ellipsoid along its long semi-axis 0.48-0.72 (docs/nsim3d.md)
BALL_SHAPE = 1.0
ELLIPSOID_SHAPE = 0.72
#: fewest lattice spacings of free network between the cell surface and the fixed shell
MIN_GAP = 2.0
#: smallest pinned-ball radius (the first neighbour shell, at distance 1)
MIN_CELL_RADIUS = 1.0


class SceneGeometryError(GeometryError, DomainError):
    """A scene's geometry cannot work: the cell does not fit its sphere (too large, too close
    to the shell, too strained), leaves no probe nodes, or its contraction is not in (0, 1)."""


def cell_strain(contraction: float, extent: float, radius: float) -> float:
    """``c a / (R - a)``: the cell surface's displacement over the gap to the clamped shell,
    the measured estimate of the largest bond strain."""
    return contraction * extent / (radius - extent) if radius > extent else math.inf


def _radius(radius: float) -> None:
    """The sphere's own check (:func:`lattice.network.check_radius`), as a scene refusal."""
    try:
        check_radius(float(radius))
    except GeometryError as exc:
        raise SceneGeometryError(str(exc)) from None


def _fraction(contraction: float) -> None:
    if not (isinstance(contraction, (int, float)) and 0.0 < contraction < 1.0):
        raise SceneGeometryError(f"contraction is a fraction in (0, 1), got {contraction!r}")


def _fits(name: str, extent: float, radius: float, contraction: float, shell_width: float, shape: float) -> None:
    eps = shape * cell_strain(contraction, extent, radius)
    if not eps <= MAX_BOND_STRAIN:
        limit = MAX_BOND_STRAIN / shape
        raise SceneGeometryError(
            f"the cell ({name} {extent:g}, contraction {contraction:g}) does not fit the R = {radius:g} sphere: it "
            f"would stretch bonds by about {eps:.3g} > {MAX_BOND_STRAIN:g} (cell strain c a / (R - a) = "
            f"{eps / shape:.3g}); keep a / R <= {limit / (contraction + limit):.3g}, e.g. {name} "
            f"{limit * radius / (contraction + limit):.3g} (the paper's a / R is 0.2 for the sphere, 0.28 for the "
            f"ellipsoid)")
    gap = radius - shell_width - extent
    if not gap >= MIN_GAP:
        raise SceneGeometryError(
            f"the cell ({name} {extent:g}) leaves {gap:.2f} lattice spacings of free network before the fixed "
            f"shell of the R = {radius:g} sphere; at least {MIN_GAP:g} are needed (shrink the cell or raise R)")


def _probe_room(inner: float, radius: float, margin: float, probes: int) -> None:
    if probes and not radius - margin > inner:
        raise SceneGeometryError(
            f"no probe node can lie between the cell ({inner:g}) and margin {margin:g} from the shell of the "
            f"R = {radius:g} sphere; lower the margin, the cell, or ask for probes=0")


def check_pinned_sphere(radius: float, contraction: float, cell_radius: float, *, margin: float = 0.0,
                        probes: int = 0, shell_width: float = 1.0) -> None:
    """Refuse a pinned-sphere geometry that cannot work (module docstring); returns None if it can."""
    _radius(radius)
    _fraction(contraction)
    if not (isinstance(cell_radius, (int, float)) and cell_radius >= MIN_CELL_RADIUS):
        raise SceneGeometryError(f"cell_radius must be >= {MIN_CELL_RADIUS:g} (a smaller ball is the centre node "
                                 f"alone and nothing contracts), got {cell_radius!r}")
    _fits("radius", float(cell_radius), float(radius), float(contraction), shell_width, BALL_SHAPE)
    _probe_room(float(cell_radius) + 1.0, float(radius), float(margin), int(probes))


def check_ellipsoid_cell(radius: float, contraction: float, semi_axes, *, margin: float = 0.0,
                         probes: int = 0, shell_width: float = 1.0) -> None:
    """Refuse an ellipsoid-cell geometry that cannot work: the long semi-axis is the extent
    that the contraction moves (module docstring)."""
    _radius(radius)
    _fraction(contraction)
    ax = np.asarray(semi_axes, dtype=float)
    if ax.shape != (3,) or not np.all(np.isfinite(ax)) or not np.all(ax > 0):
        raise SceneGeometryError(f"semi_axes must be three positive numbers, got {semi_axes!r}")
    _fits("long semi-axis", float(ax[0]), float(radius), float(contraction), shell_width, ELLIPSOID_SHAPE)
    _probe_room(float(np.min(ax[1:])), float(radius), float(margin), int(probes))


def check_prestrain(radius: float, strain: float, *, margin: float = 0.0, probes: int = 0) -> None:
    """Refuse a homogeneous prestrain that cannot work: no strain (no stress to infer), or a
    shell strain whose affine image stretches a lattice bond beyond :data:`MAX_BOND_STRAIN`
    (exact for the affine map; the relaxed interior stays near it)."""
    _radius(radius)
    if not (isinstance(strain, (int, float)) and math.isfinite(strain) and strain != 0.0 and abs(strain) < 1.0):
        raise SceneGeometryError(f"strain must be a nonzero number with |strain| < 1, got {strain!r}")
    d = DIRECTIONS / np.linalg.norm(DIRECTIONS, axis=1, keepdims=True)
    eps = float(np.max(np.linalg.norm(d @ prestrain_111(float(strain)).T, axis=1)) - 1.0)
    if not eps <= MAX_BOND_STRAIN:
        raise SceneGeometryError(f"strain {strain:g} stretches lattice bonds by {eps:.3g} > {MAX_BOND_STRAIN:g}")
    _probe_room(0.0, float(radius), float(margin), int(probes))


def max_bond_strain(network, positions: np.ndarray, fixed: np.ndarray | None = None) -> float:
    """Largest l / l0 - 1 (rest length 1) over the bonds with at least one end not in ``fixed``
    (bonds between two prescribed nodes are the boundary's, not the relaxation's)."""
    x = np.asarray(positions, dtype=float)[: network.n_nodes]
    b = network.bonds
    keep = np.ones(len(b), dtype=bool) if fixed is None else ~(fixed[b[:, 0]] & fixed[b[:, 1]])
    if not keep.any():
        return 0.0
    lengths = np.linalg.norm(x[b[keep, 0]] - x[b[keep, 1]], axis=1)
    return float(np.max(lengths) - 1.0)


def _is_linear(law) -> bool:
    """Whether the spring law is linear (f'' = 0 identically): a Hookean spring keeps its force
    k0 * strain at any strain, so a long bond is that model's answer, not a failure."""
    if law is None:
        return False
    import sympy as sp
    from nsim_theory.parsing import X
    return sp.simplify(sp.diff(law.f, X, 2)) == 0


def physical_flags(network, positions: np.ndarray, fixed: np.ndarray, solve, law=None) -> tuple[str, ...]:
    """Why a relaxed scene is not physical (empty when it is): bonds stretched beyond
    :data:`MAX_BOND_STRAIN` (by a stiffening ``law``: a linear one, the paper's control, keeps
    the force k0 * strain there, e.g. 0.95 * k0 next to the 55 % cell at R = 55, and is not
    flagged), non-finite forces, or success met only by the absolute tolerance in a network
    that carries no stress (relative residual > 1e-2)."""
    res = getattr(solve, "result", solve)
    flags = []
    if not np.all(np.isfinite(np.asarray(positions))) or not math.isfinite(float(res.max_bond_force)):
        flags.append("non-finite positions or bond forces")
        return tuple(flags)
    eps = max_bond_strain(network, positions, fixed)
    if eps > MAX_BOND_STRAIN and not _is_linear(law):
        flags.append(f"non-physical: a bond is stretched by {eps:.3g} > {MAX_BOND_STRAIN:g} of its length "
                     f"(bond force {float(res.max_bond_force):.3g}); the cell does not fit the sphere")
    rel = getattr(res, "relative_residual", math.nan)
    if bool(solve.success) and math.isfinite(rel) and rel > 1e-2:
        flags.append(f"no stress: converged only by the absolute tolerance (relative residual {rel:.3g}, largest "
                     f"bond force {float(res.max_bond_force):.3g})")
    return tuple(flags)
