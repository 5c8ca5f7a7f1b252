"""The FCC lattice Green's function, the cubic continuum one, and the exterior boundary they give.

Each number is checked against a route that does not share its code: the Brillouin-zone
quadrature's G(0) against direct solves of clamped balls extrapolated in 1/R, the lattice G(x)
against the continuum cubic Green's function far away, the closed-form elastic constants against
the small-q limit of D(q) and the affine bond sum of lattice.measure.stress, the measured constants
of a disordered box against finite strains relaxed by the minimiser, and the exterior boundary's
linear compliance against G(0) and against the curve tracer's k_nl.
"""

import math
from functools import partial

import numpy as np
import pytest

from nsim_theory.errors import DomainError
from lattice import (SpringEnergy, affine, deform_box, fcc_box, fcc_elastic_constants, fcc_sphere,
                     force_displacement_curve, linear_stiffness, macroscopic_stress, minimize, one_pinned_node)
from lattice.network import AXIS_111
from lattice.measure.elastic_constants import VOIGT_PAIRS, network_elastic_constants
from lattice.measure.exterior import exterior_probe, unit_force_field
from lattice.network.green import (RECIPROCAL_PRIMITIVE, CubicConstants, brillouin_rule, cubic_green,
                                   dynamical_matrix, fcc_compliance, fcc_cubic_constants, fcc_green)

A = math.sqrt(2.0)
VOLUME_PER_NODE = A ** 3 / 4.0


def _central_probe(radius: float, law: str = "x", **net_options):
    net = fcc_sphere(radius, **net_options)
    node = int(np.argmin(np.where(net.shell, np.inf, np.linalg.norm(net.positions, axis=1))))
    return net, SpringEnergy(net, law), node


@pytest.fixture(scope="module")
def g0():
    return fcc_compliance()


# ------------------------------------------------------------------ the quadrature's domain
def test_the_rule_integrates_over_one_period_cell_of_the_reciprocal_lattice():
    """The weights sum to the cell (normalised to 1) and cos(q.x) averages to 0 for every lattice
    vector x != 0 (true only over a whole period cell); D(q) is periodic with the cell's vectors,
    which are reciprocal to the FCC primitive vectors."""
    q, w = brillouin_rule(32)
    assert w.sum() == pytest.approx(1.0, rel=1e-13)
    p = np.array([[1, 1, 0], [2, 0, 0], [3, 1, 2], [4, 4, 0], [5, 3, 0]])
    for x in p / A:
        assert abs(w @ np.cos(q @ x)) < 1e-12
    primitive = np.array([[0, 1, 1], [1, 0, 1], [1, 1, 0]]) * (A / 2.0)       # rows a_j
    assert np.allclose(primitive @ RECIPROCAL_PRIMITIVE, 2.0 * np.pi * np.eye(3), atol=1e-13)
    qs = np.random.default_rng(1).normal(size=(5, 3))
    for b in RECIPROCAL_PRIMITIVE.T:
        assert np.allclose(dynamical_matrix(qs + b), dynamical_matrix(qs), atol=1e-12)
    # the cell's volume is one Brillouin zone, (2 pi)^3 / v: half the cube of side 4 pi / a
    assert abs(np.linalg.det(RECIPROCAL_PRIMITIVE)) == pytest.approx((2 * np.pi) ** 3 / VOLUME_PER_NODE, rel=1e-13)
    assert abs(np.linalg.det(RECIPROCAL_PRIMITIVE)) == pytest.approx(0.5 * (4 * np.pi / A) ** 3, rel=1e-13)


def test_g0_converges_and_is_isotropic(g0):
    """G(0) = g I to 1e-10 (cubic symmetry); order 24 and the default agree to 1e-10."""
    assert fcc_compliance(order=24) == pytest.approx(g0, rel=1e-10)
    assert fcc_compliance(k=50.0) == pytest.approx(g0 / 50.0, rel=1e-14)


def test_g_solves_the_lattice_equation(g0):
    """The real-space spring sum on G: sum_b k b b^T (G(0) - G(b)) = I at the origin and
    sum_b k b b^T (G(x) - G(x + b)) = 0 elsewhere (the force balance of every node)."""
    lines = np.array([[1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1]]) / A
    neighbours = np.concatenate([lines, -lines])
    proj = neighbours[:, :, None] * neighbours[:, None, :]
    for x, rhs in ((np.zeros(3), np.eye(3)), (np.array([3, 1, 2]) / A, np.zeros((3, 3))),
                   (np.array([6, 6, 0]) / A, np.zeros((3, 3)))):
        g = fcc_green(np.vstack([x, x + neighbours]))
        total = np.einsum("bij,bjk->ik", proj, g[0] - g[1:])
        assert np.allclose(total, rhs, atol=1e-12)


# ------------------------------------------------------------------ G(0) against clamped balls
def test_g0_against_clamped_balls_extrapolated_in_one_over_r(g0):
    """Compliance of the central node of clamped perfect linear balls, R = 6 .. 14 (direct
    solves by lattice.measure.linear_stiffness), fitted as c(R) = g - b/R + c/R^2: the fitted g
    equals the quadrature's G(0) to 4.3e-4 (the shell's lattice roughness scatters c(R) by
    ~1e-4 about the fit); asserted at 2e-3."""
    radii = np.arange(6.0, 15.0)
    comp = []
    for r in radii:
        net, energy, node = _central_probe(r)
        comp.append(1.0 / linear_stiffness(energy, net.positions, net.shell, [node], AXIS_111).k[0])
    comp = np.array(comp)
    assert np.all(comp < g0) and np.all(np.diff(comp) > 0)          # a clamp stiffens, less so far away
    design = np.column_stack([np.ones_like(radii), 1.0 / radii, 1.0 / radii ** 2])
    coef = np.linalg.lstsq(design, comp, rcond=None)[0]
    assert abs(coef[0] - g0) / g0 < 2e-3
    assert np.abs(design @ coef - comp).max() < 5e-4


# ------------------------------------------------------------------ the exterior boundary
@pytest.mark.parametrize("radius", [6.0, 8.0, 10.0])
def test_exterior_boundary_reproduces_g0(radius, g0):
    """Shell held at F G_far(x_shell) e: with the lattice G the ball's compliance is G(0) to
    rounding (the infinite lattice's field solves the interior equations); with the continuum
    cubic G of the closed-form constants the error is 1.6e-4, 4.6e-5, 1.9e-5 at R = 6, 8, 10
    (asserted: < 3e-4 and < 1/100 of the clamped ball's 6.9 %, 5.1 %, 4.0 %)."""
    net, energy, node = _central_probe(radius)
    clamped = exterior_probe(energy, net.positions, net.shell, node, AXIS_111, np.zeros_like(net.positions))
    lattice_u = unit_force_field(net.positions, node, AXIS_111, fcc_green, rows=net.shell)
    on_lattice = exterior_probe(energy, net.positions, net.shell, node, AXIS_111, lattice_u)
    constants = fcc_cubic_constants()
    cont_u = unit_force_field(net.positions, node, AXIS_111, lambda d: cubic_green(d, constants), rows=net.shell)
    continuum = exterior_probe(energy, net.positions, net.shell, node, AXIS_111, cont_u)
    err_clamped = abs(clamped.compliance - g0) / g0
    err_continuum = abs(continuum.compliance - g0) / g0
    assert abs(on_lattice.compliance - g0) / g0 < 1e-10
    assert err_continuum < 3e-4
    assert err_continuum < err_clamped / 100.0
    # the clamped route is linear_stiffness's compliance
    k = linear_stiffness(energy, net.positions, net.shell, [node], AXIS_111).k[0]
    assert clamped.k0 == pytest.approx(k, rel=1e-8)
    # the free rows of the field are the infinite lattice's response
    inside = ~net.shell
    assert np.allclose(on_lattice.field[inside], unit_force_field(net.positions, node, AXIS_111, fcc_green)[inside],
                       atol=1e-12)


def test_exterior_probe_by_amg_cg_where_no_factorisation_fits(monkeypatch, g0):
    """The fallback of solve_spd (AMG-preconditioned CG per right-hand side) gives the compliance
    of the factorisation."""
    from lattice.measure import exterior
    from lattice.solve import DirectSolveUnavailable

    net, energy, node = _central_probe(6.0)
    u = unit_force_field(net.positions, node, AXIS_111, fcc_green, rows=net.shell)
    direct = exterior_probe(energy, net.positions, net.shell, node, AXIS_111, u)

    def unavailable(*args, **kwargs):
        raise DirectSolveUnavailable("planted: no factorisation fits")

    monkeypatch.setattr(exterior, "factorize", unavailable)
    by_cg = exterior_probe(energy, net.positions, net.shell, node, AXIS_111, u)
    assert by_cg.backend == "amg-cg" and direct.backend != "amg-cg"
    assert by_cg.compliance == pytest.approx(direct.compliance, rel=1e-9)
    assert by_cg.compliance == pytest.approx(g0, rel=1e-9)


def test_unit_force_field_refuses_what_it_cannot_use():
    net, _, node = _central_probe(4.0)
    constants = fcc_cubic_constants()
    with pytest.raises(DomainError):            # the continuum G is singular at the probe itself
        unit_force_field(net.positions, node, AXIS_111, lambda d: cubic_green(d, constants))
    with pytest.raises(DomainError):
        fcc_green(np.array([[0.5, 0.0, 0.0]]))  # not a lattice vector


def test_curve_tracer_with_the_exterior_boundary():
    """A linear law in the perfect ball R = 6: with the boundary field the curve's k_nl equals
    the exterior k0 = k / G(0) at every force (2e-7, the geometric nonlinearity of the largest
    force); without it, the clamped k0 of linear_stiffness, and an all-zero field gives the
    clamped curve bit for bit."""
    net, _, node = _central_probe(6.0)
    energy = SpringEnergy(net, "50*x")
    u = unit_force_field(net.positions, node, AXIS_111, partial(fcc_green, k=50.0), rows=net.shell)
    probe = exterior_probe(energy, net.positions, net.shell, node, AXIS_111, u)
    assert probe.k0 == pytest.approx(50.0 / fcc_compliance(), rel=1e-10)
    forces = np.geomspace(1e-3, 1e-1, 5)
    run = partial(force_displacement_curve, energy, net.positions, net.shell, node, AXIS_111, forces=forces)
    for field in (probe.field, u):               # the linear predictor, or U alone on every row
        curve = run(boundary_field=field)
        assert curve.k_nl_valid.all()
        assert np.allclose(curve.k_nl, probe.k0, rtol=1e-6)
    shifted = run(boundary_field=probe.field, retry=False)
    assert np.allclose(shifted.k_nl, probe.k0, rtol=1e-6)
    clamped = run()
    k_clamped = linear_stiffness(energy, net.positions, net.shell, [node], AXIS_111).k[0]
    assert np.allclose(clamped.k_nl, k_clamped, rtol=1e-6)
    assert k_clamped / probe.k0 - 1 > 0.06
    zero = run(boundary_field=np.zeros_like(net.positions))
    assert np.array_equal(zero.displacements, clamped.displacements)
    assert np.array_equal(zero.k_nl, clamped.k_nl)
    with pytest.raises(DomainError):
        run(boundary_field=np.zeros((3, 3)))


# ------------------------------------------------------------------ far field and elastic constants
#: along [100], [110], [111] and a general direction, signs and order mixed so that the cubic
#: symmetry map of fcc_green is used: |x| = 9.9, 10, 9.8, 9.6
OFFSETS = np.array([[0, -14, 0], [10, 0, -10], [-8, 8, 8], [2, -12, 6]])


def test_lattice_green_tends_to_the_continuum_cubic_green():
    """Lattice G(x) against the continuum cubic G of the closed-form constants: <= 3.3e-3 of |G|
    at |x| ~ 10 and four times closer at twice the distance (the 1/|x|^2 relative correction of
    the lattice's dispersion); asserted < 5e-3 and a ratio in [3, 5.5]."""
    constants = fcc_cubic_constants(2.0)

    def rel(points):
        x = points / A
        lat, cont = fcc_green(x, k=2.0), cubic_green(x, constants)
        return np.abs(lat - cont).max(axis=(1, 2)) / np.abs(cont).max(axis=(1, 2))

    near, far = rel(OFFSETS), rel(2 * OFFSETS)
    assert np.all(near < 5e-3)
    assert np.all((near / far > 3.0) & (near / far < 5.5))


def test_continuum_green_is_kelvins_solution_for_an_isotropic_medium():
    lam, mu = 1.3, 0.7
    nu = lam / (2.0 * (lam + mu))
    iso = CubicConstants(lam + 2.0 * mu, lam, mu)
    x = np.random.default_rng(2).normal(size=(6, 3)) * 3.0
    r = np.linalg.norm(x, axis=1)
    n = x / r[:, None]
    kelvin = ((3.0 - 4.0 * nu) * np.eye(3) + n[:, :, None] * n[:, None, :]) / (16 * np.pi * mu * (1 - nu) * r[:, None, None])
    assert np.allclose(cubic_green(x, iso), kelvin, rtol=1e-12, atol=1e-14)


def test_elastic_constants_are_the_long_wave_limit_of_d():
    """D(eps q) / eps^2 -> v Gamma(q) with Gamma the acoustic tensor of C11 = 2k/a, C12 = C44 = k/a
    (relative error eps^2); the same constants as lattice.measure.stress's affine bond sum."""
    k = 3.0
    c = fcc_cubic_constants(k)
    assert (c.c11, c.c12, c.c44) == pytest.approx((2 * k / A, k / A, k / A), rel=1e-14)
    born = fcc_elastic_constants(k)
    assert (c.c11, c.c12, c.c44) == pytest.approx((born["C11"], born["C12"], born["C44"]), rel=1e-13)
    q = np.random.default_rng(3).normal(size=(8, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    gamma = c.acoustic_tensor(q)
    assert np.allclose(gamma, np.einsum("ijkl,nj,nl->nik", c.tensor(), q, q), rtol=1e-14)
    for eps in (1e-2, 1e-3):
        limit = dynamical_matrix(eps * q, k) / (eps ** 2 * VOLUME_PER_NODE)
        assert np.abs(limit - gamma).max() / np.abs(gamma).max() < 0.1 * eps


def test_network_elastic_constants_perfect_box_is_the_closed_form():
    m = network_elastic_constants(SpringEnergy(fcc_box(3), "50*x"))
    c = fcc_cubic_constants(50.0)
    assert np.allclose(m.voigt[:3, :3], [[c.c11, c.c12, c.c12], [c.c12, c.c11, c.c12], [c.c12, c.c12, c.c11]],
                       rtol=1e-12)
    assert np.allclose(np.diag(m.voigt)[3:], c.c44, rtol=1e-12)
    assert m.cubic_residual < 1e-12


def test_network_elastic_constants_match_relaxed_finite_strains():
    """A disordered box (n = 4, fibre length 3, 'linear' springs): each Voigt column of the
    linear-response constants against the relaxed stress at strains of +-1e-4 (central
    difference; agreement 2e-8 of the largest constant, asserted 1e-6). Disorder makes it
    softer than its affine (Born) part."""
    net = fcc_box(4, fiber_length=3, seed=3)
    m = network_elastic_constants(SpringEnergy(net, "50*x"))
    assert m.voigt[0, 0] < 0.7 * m.affine[0, 0]
    eps, fixed = 1e-4, one_pinned_node(net)
    for a, (i, j) in enumerate(VOIGT_PAIRS):
        sigma = []
        for sign in (1.0, -1.0):
            strain = np.zeros((3, 3))
            strain[i, j] = strain[j, i] = sign * eps if i == j else sign * eps / 2.0
            f = np.eye(3) + strain
            energy = SpringEnergy(net, "50*x", box=deform_box(net, f))
            res = minimize(energy, affine(net, f), fixed, rtol=1e-10, atol=1e-12)
            assert res.success, res
            s = macroscopic_stress(energy, res.positions)
            sigma.append(np.array([s[p, q] for p, q in VOIGT_PAIRS]))
        column = (sigma[0] - sigma[1]) / (2.0 * eps)
        assert np.abs(column - m.voigt[:, a]).max() < 1e-6 * np.abs(m.voigt).max()


def test_network_elastic_constants_refuse_open_or_stressed_networks():
    with pytest.raises(DomainError):
        network_elastic_constants(SpringEnergy(fcc_sphere(3.0), "x"))
    net = fcc_box(2)
    with pytest.raises(DomainError):
        network_elastic_constants(SpringEnergy(net, "x", box=deform_box(net, np.eye(3) * 1.01)),
                                  affine(net, np.eye(3) * 1.01))
