import numpy as np
import pytest

from nsim_theory import Law
from nsim_theory.errors import DomainError
from lattice import (SpringEnergy, affine, boundary_stress, deform_box, fcc_affine_stress,
                     fcc_elastic_constants, fcc_box, local_stress, macroscopic_stress, minimize,
                     one_pinned_node, project, project_strain)

LAW = Law("exponential", mu=20)


def _periodic_equilibrium(f, n=2, law=LAW):
    net = fcc_box(n)
    energy = SpringEnergy(net, law, box=deform_box(net, f))
    # start away from affine; the minimiser must find the affine state (inversion symmetry)
    rng = np.random.default_rng(0)
    x0 = affine(net, f) + 0.01 * rng.standard_normal((net.n_nodes, 3))
    fixed = one_pinned_node(net)
    x0[0] = affine(net, f)[0]
    res = minimize(energy, x0, fixed, rtol=1e-12, atol=1e-12)
    assert res.success, res
    return net, energy, res


def _stress_from_energy(f, n=2, law=LAW, h=1e-4):
    """Cauchy stress sigma = (1/det F) dW/dF F^T, W(F) the energy of the affinely deformed periodic
    box per reference volume, dW/dF by 4th-order central differences: a route through the energy
    (E = integral of f), never through the bond tensors that macroscopic_stress sums."""
    net = fcc_box(n)
    v0 = abs(np.linalg.det(net.box))

    def w(g):
        return SpringEnergy(net, law, box=deform_box(net, g)).energy(affine(net, g)) / v0

    piola = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            e = np.zeros((3, 3))
            e[i, j] = h
            piola[i, j] = (-w(f + 2 * e) + 8 * w(f + e) - 8 * w(f - e) + w(f - 2 * e)) / (12 * h)
    return piola @ f.T / np.linalg.det(f)


@pytest.mark.parametrize("f", [
    np.diag([1.08, 0.97, 0.97]),
    np.array([[1.0, 0.12, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),        # simple shear (Lees-Edwards)
    np.eye(3) * 1.05,
    np.array([[1.04, 0.05, -0.02], [0.01, 0.98, 0.07], [0.03, 0.0, 1.02]]),  # a general F (not symmetric)
])
def test_periodic_lattice_reproduces_analytic_nonlinear_stress(f):
    net, energy, res = _periodic_equilibrium(f)
    assert np.allclose(res.positions - res.positions[0], affine(net, f) - affine(net, f)[0], atol=1e-8)
    sigma = macroscopic_stress(energy, res.positions)
    exact = _stress_from_energy(f)
    scale = np.abs(exact).max()
    assert np.allclose(sigma, exact, rtol=1e-9, atol=1e-9 * scale)
    assert np.allclose(fcc_affine_stress(LAW, f), exact, rtol=1e-9, atol=1e-9 * scale)
    # the local stress (reference volume) averages to the Cauchy stress times det F
    loc = local_stress(energy, res.positions).mean(axis=0)
    assert np.allclose(loc, exact * np.linalg.det(f), rtol=1e-9, atol=1e-9 * scale)


def test_hand_derivation_of_the_affine_sum():
    # uniaxial stretch along x by s: only the 8 neighbours with an x component are stretched;
    # their length is sqrt((s^2 + 1)/2), and sigma_xx = (1/2v detF) * 8 * f(l-1) (s/sqrt2)^2 / l
    s = 1.03
    f = np.diag([s, 1.0, 1.0])
    length = np.sqrt((s * s + 1) / 2)
    v = 1 / np.sqrt(2)
    tension = np.exp(20 * (length - 1)) - 1
    sxx = 8 * tension * (s * s / 2) / length / (2 * v * s)
    syy = 4 * tension * 0.5 / length / (2 * v * s)      # the 4 xy-plane neighbours that are stretched
    got = fcc_affine_stress(LAW, f)
    assert got[0, 0] == pytest.approx(sxx, rel=1e-12)
    assert got[1, 1] == pytest.approx(syy, rel=1e-12)
    assert got[0, 1] == pytest.approx(0.0, abs=1e-12)


def test_linear_elastic_constants_obey_cauchy_relation_and_match_lattice():
    k0 = LAW.k0
    c = fcc_elastic_constants(k0)
    assert c["C11"] == pytest.approx(np.sqrt(2) * k0)
    assert c["C12"] == pytest.approx(k0 / np.sqrt(2))
    assert c["C11"] == pytest.approx(2 * c["C12"]) and c["C12"] == pytest.approx(c["C44"])
    eps = 1e-6
    # C11, C12 from uniaxial strain; C44 from engineering shear 2*eps_xy
    for f, (i, j), expected in [(np.diag([1 + eps, 1, 1]), (0, 0), c["C11"] * eps),
                                (np.diag([1 + eps, 1, 1]), (1, 1), c["C12"] * eps),
                                (np.eye(3) + eps * (np.eye(3)[:, [1]] @ np.eye(3)[[0]] + np.eye(3)[:, [0]] @ np.eye(3)[[1]]),
                                 (0, 1), c["C44"] * 2 * eps)]:
        net, energy, res = _periodic_equilibrium(f)
        sigma = macroscopic_stress(energy, res.positions)
        assert sigma[i, j] == pytest.approx(expected, rel=1e-4)


def test_boundary_virial_equals_bond_sum_at_equilibrium(prestrained):
    energy, bnd, res = prestrained
    vol = 1.0   # any volume: both sides scale alike
    a = macroscopic_stress(energy, res.positions, volume=vol)
    b = boundary_stress(energy, res.positions, bnd.fixed, vol)
    assert np.allclose(a, b, rtol=1e-7, atol=1e-7 * np.abs(a).max())
    assert project(a, [1, 1, 1]) > 0        # stretched along (111): tension positive


def test_projections():
    sigma = np.diag([3.0, 1.0, 1.0])
    assert project(sigma, [2, 0, 0]) == pytest.approx(3.0)
    g = np.diag([1.0, -0.5, -0.5])
    assert project_strain(sigma, g) == pytest.approx((3 - 0.5 - 0.5) / np.linalg.norm(g))
    with pytest.raises(DomainError):
        project_strain(sigma, np.zeros((3, 3)))
    with pytest.raises(DomainError):
        macroscopic_stress(SpringEnergy(__import__("lattice").fcc_sphere(3.0)), np.zeros((1, 3)))
