"""NSIM checked in 3D (lattice.nsim, lattice.scenes.run_scene) at the quick preset: checks that
would catch wrong physics, each by a route other than the code under test."""

import math

import numpy as np
import pytest

from nsim_theory import as_law
from nsim_theory.errors import DomainError, NsimError
from lattice import SpringEnergy, fcc_sphere
from lattice.nsim import (GEOMETRIES, binned_decay, isotropic_moduli, lame_sphere, log_pearson, log_regression,
                          macro_rheology, max_local_residual, reference_curve, strain_tensor, theory_feff,
                          theory_reference, within_factor)
from lattice.scenes import pinned_sphere, preset_params, run_scene
from lattice.measure.stress import fcc_affine_stress, fcc_elastic_constants, project_strain

EXP = as_law("exponential", mu=50)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One cache folder for the module: reference curves and calibrations computed once."""
    return tmp_path_factory.mktemp("nsim3d-cache")


# ----------------------------------------------------------------------------- Lamé control
def test_lame_solves_linear_elasticity_by_finite_differences():
    """u = αr + β/r² from lame_sphere: boundary values, Hooke's law and radial equilibrium
    dσ_rr/dr + 2(σ_rr − σ_θθ)/r = 0 checked by central differences of u."""
    bulk, shear = 3.0, 1.2
    lam = bulk - 2 * shear / 3
    L = lame_sphere(2.5, 20.0, 0.3, bulk=bulk, shear=shear)
    assert L.displacement(2.5) == pytest.approx(-0.3 * 2.5, rel=1e-12)
    assert abs(L.displacement(20.0)) < 1e-12
    r = np.linspace(3.0, 19.0, 9)
    h = 1e-5
    du = (L.displacement(r + h) - L.displacement(r - h)) / (2 * h)
    srr = (lam + 2 * shear) * du + 2 * lam * L.displacement(r) / r
    stt = lam * du + 2 * (lam + shear) * L.displacement(r) / r
    np.testing.assert_allclose(L.sigma_rr(r), srr, rtol=1e-7)
    np.testing.assert_allclose(L.sigma_tt(r), stt, rtol=1e-7)
    ds = (L.sigma_rr(r + h) - L.sigma_rr(r - h)) / (2 * h)
    np.testing.assert_allclose(ds + 2 * (L.sigma_rr(r) - L.sigma_tt(r)) / r, 0.0, atol=1e-6 * abs(L.B))


def test_lattice_linear_springs_against_lame():
    """Small contraction of a ball in a large clamped undiluted linear-spring sphere: the shell-
    averaged radial displacement has the Lamé shape u = α (r − R_b³/r²) with the clamped radius
    R_b inside the fixed shell layer, and amplitude within the anisotropy of the cubic lattice
    (central-force FCC: 2 C44 / (C11 − C12) = 2, not 1; measured α ratio 0.82 at a = 4.1)."""
    R, a, c = 12.0, 3.6, 0.01
    net = fcc_sphere(R, seed=0)
    sc = pinned_sphere(R, c, cell_radius=a, law=as_law("50*x"), network=net, probes=0, fiber_length=None)
    assert sc.success
    X, x = net.positions, np.asarray(sc.positions)
    r = np.linalg.norm(X, axis=1)
    m = ~net.shell & (r > a + 1.0) & (r < R - 1.5)
    ur = np.einsum("ij,ij->i", x - X, X)[m] / r[m]
    alpha, beta = np.linalg.lstsq(np.column_stack([r[m], r[m] ** -2]), ur, rcond=None)[0]
    lame = lame_sphere(a, R, c, k0=50.0)
    r_b = (-beta / alpha) ** (1 / 3)
    assert R - 1.5 < r_b < R + 0.2
    assert 0.65 < alpha / lame.alpha < 1.0
    # the Lamé stress shape A + B/r^3 is positive and decays towards A (the clamped-shell constant)
    assert lame.A > 0 and lame.B > 0


def test_isotropic_moduli_of_fcc():
    k_bulk, g = isotropic_moduli(1.0)
    c = fcc_elastic_constants(1.0)
    assert k_bulk == pytest.approx(2 * math.sqrt(2) / 3)                    # (C11 + 2 C12) / 3
    assert g == pytest.approx((c["C11"] - c["C12"] + 3 * c["C44"]) / 5)


# ----------------------------------------------------------------------------- macro box
@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_undiluted_box_relaxes_to_the_affine_fcc_stress(geometry):
    """A Bravais lattice under affine strain is in equilibrium: the relaxed box's mean-stress-
    theorem stress equals the closed-form 12-neighbour sum at every strain."""
    g = np.geomspace(1e-5, 0.2, 6)
    mac = macro_rheology(EXP, 2, geometry, strains=g, fiber_length=None)
    assert mac.success
    aff = [project_strain(fcc_affine_stress(EXP, np.eye(3) + strain_tensor(geometry, v)), strain_tensor(geometry))
           for v in g]
    np.testing.assert_allclose(mac.stress, aff, rtol=1e-9)


def test_a_step_that_does_not_relax_is_recorded_with_the_reason_and_the_ramp_goes_on():
    """Springs that cannot stretch by 30 % (a pole at x = 0.3) under 46 % dilation: the last
    step cannot be relaxed; the box says where and why, keeps the strains before, and
    round-trips. (The volume-conserving μ = 50 box relaxes at every strain: test_solver's
    saddle test.)"""
    g = np.array([0.01, 0.1, 0.46])
    mac = macro_rheology("x/(1 - x/0.3)", 3, "isotropic", strains=g, fiber_length=5)
    assert not mac.success and mac.converged[:-1].all() and not mac.converged[-1]
    assert len(mac.failures) == 1 and mac.failures[0].startswith("gamma = 0.46: ")
    assert "outside the spring law's domain" in mac.failures[0]
    assert "not relaxed at gamma = 0.46" in mac.message and np.isnan(mac.stress[-1])
    back = type(mac).from_arrays(mac.arrays(), mac.to_dict())
    assert back.failures == mac.failures and back.message == mac.message


def test_box_linear_modulus_against_elastic_constants():
    """K0 of the isotropic dilation from the log-log spline against √3 (C11 + 2 C12) of the
    Cauchy-relation constants (scalar stress Tr(γ̂σ)/‖γ̂‖ = √3 (C11 + 2 C12) γ); fibre cuts
    (non-affine relaxation) make the box softer, never stiffer."""
    c = fcc_elastic_constants(50.0)
    k_aff = math.sqrt(3) * (c["C11"] + 2 * c["C12"])
    g = np.geomspace(1e-5, 0.46, 16)
    m = macro_rheology(EXP, 2, "isotropic", strains=g, fiber_length=None).to_macro_curve()
    assert m.K_Pa[0] == pytest.approx(k_aff, rel=2e-3)      # the spline's K at γ = 1e-5
    assert m.K0_Pa == pytest.approx(k_aff, rel=2e-2)        # mean σ/γ over the 10 %-linear run
    cut = macro_rheology(EXP, 3, "isotropic", strains=g, fiber_length=5).to_macro_curve()
    assert 0.2 * k_aff < cut.K0_Pa < k_aff


# ----------------------------------------------------------------------------- reference and theory route
def test_reference_curve_starts_at_linear_response():
    ref = reference_curve(EXP, 5.0, 4, [0, 1])
    assert ref.success and ref.k_nl.shape == (22,)
    # k_nl at the smallest force (spline of the curve) against k0 (linear response): different routes
    np.testing.assert_allclose(ref.k_nl_each[:, 0], ref.k0_each, rtol=5e-3)
    assert ref.k_nl[-1] > 50 * ref.k0                     # exponential springs stiffen strongly
    assert np.all(np.diff(ref.k_nl) >= 0)


def test_theory_feff_closed_form_exponential():
    """exp(μx) − 1: f̃ = sinh μx, f̃' = μ cosh μx, so F_eff at stiffening ratio q is √(q² − 1)."""
    q = np.array([1.0001, 1.5, 10.0, 1e3, 1e6])
    feff, status = theory_feff(EXP, q)
    assert np.all(status == 0)
    np.testing.assert_allclose(feff, np.sqrt(q ** 2 - 1), rtol=1e-9)
    f2, s2 = theory_feff(EXP, np.array([0.5, 1.0]))
    assert np.all(np.isnan(f2)) and np.all(s2 != 0)
    ref = theory_reference(EXP, 100.0)
    # k_nl(F) of the two-spring model: 100 sqrt(1 + F^2)
    f = np.array([0.0, 0.3, 3.0, 300.0])
    np.testing.assert_allclose(ref.k_nl(f), 100 * np.sqrt(1 + f ** 2), rtol=2e-3)


# ----------------------------------------------------------------------------- metrics
def test_metrics_against_independent_routes():
    rng = np.random.default_rng(3)
    a = np.exp(rng.normal(size=200))
    b = a ** 1.7 * np.exp(0.3 * rng.normal(size=200))
    c = log_pearson(a, b)
    assert c.rho == pytest.approx(np.corrcoef(np.log(a), np.log(b))[0, 1], rel=1e-12)
    assert c.ci[0] < c.rho < c.ci[1]
    reg = log_regression(a, b)
    slope = np.polyfit(np.log(a), np.log(b), 1)[0]
    assert reg.exponent == pytest.approx(slope, rel=1e-10)
    w = within_factor(np.array([1.0, 1.9, 2.1, 0.4, 0.6]), np.ones(5))
    assert (w.k, w.n) == (3, 5) and w.ci[0] < 0.6 < w.ci[1]


def test_binned_decay_recovers_known_fields():
    rng = np.random.default_rng(0)
    r = np.exp(rng.uniform(np.log(2), np.log(20), 3000))
    d = binned_decay(r, 5.0 * r ** -2.0 * np.exp(0.2 * rng.normal(size=r.size)), n_boot=100)
    assert d.p == pytest.approx(2.0, abs=0.05) and d.p_ci[0] < 2.0 < d.p_ci[1]
    pc = binned_decay(r, 40.0 * r ** -3.0 + 0.05, n_boot=0)
    assert pc.p_pc == pytest.approx(3.0, abs=0.01) and pc.constant_pc == pytest.approx(0.05, rel=0.02)
    assert pc.p < 2.9                          # the constant flattens a pure power fit


def test_max_local_residual_sees_one_bad_node():
    net = fcc_sphere(5.0, seed=0)
    e = SpringEnergy(net, EXP)
    x = np.array(net.positions)
    assert max_local_residual(e, x, net.shell) == 0.0
    free = np.nonzero(~net.shell)[0]
    x[free[0]] += [0.01, 0.0, 0.0]
    assert max_local_residual(e, x, net.shell) > 0.5


# ----------------------------------------------------------------------------- scenes at the quick preset
def test_homogeneous_prestrain_nsim_proportional_at_large_stress(cache):
    run = run_scene("homogeneous-prestrain", "quick", cache_dir=cache)
    d = run.to_dict()
    assert run.success and d["calibration"]["success"]
    big = d["regression_large_stress"]
    # σ_NSIM ∝ σ_true in the strong regime (exponent 1), not merely correlated
    assert abs(big["exponent"] - 1.0) < 0.25, big
    assert 0.1 < d["proportionality_prefactor"] < 10
    assert d["rho_klin_sigma"] > 0.8
    # reused from the cache on a second run
    again = run_scene("homogeneous-prestrain", "quick", cache_dir=cache)
    assert again.timings["reference_cached"] and again.timings["macro_cached"]
    assert again.to_dict()["calibration_a"] == d["calibration_a"]


def test_a_cache_from_older_code_is_recomputed_not_reused(tmp_path, monkeypatch):
    """Results cached by a minimiser that has since changed must not be served to new code."""
    from lattice.scenes import cache as scene_cache
    first = run_scene("homogeneous-prestrain", "quick", cache_dir=tmp_path)
    assert not first.timings["reference_cached"]
    monkeypatch.setattr(scene_cache, "CACHE_EPOCH", scene_cache.CACHE_EPOCH + 1)
    later = run_scene("homogeneous-prestrain", "quick", cache_dir=tmp_path)
    assert not later.timings["reference_cached"] and not later.timings["macro_cached"]


def test_ellipsoid_cell_balances_force_and_torque(cache):
    run = run_scene("ellipsoid-cell", "quick", params={"linear_control": 0}, cache_dir=cache)
    d = run.to_dict()
    assert run.success
    assert d["body_force_residual"] < 1e-6 and d["body_torque_residual"] < 1e-6
    # Fig. 3c: stiffer along the contraction axis than the non-contracting control
    assert d["stiffening_parallel"] > 2 * d["stiffening_parallel_control"]
    for key in ("decay_exponent", "decay_exponent_ci", "regression_exponent", "within_factor_2",
                "outside_nsim", "max_local_residual", "max_bond_force", "calibration_a"):
        assert key in d


def test_presets_and_bad_input():
    p, law = preset_params("pinned-sphere", "paper", {"radius": 20.5, "a": 3.0})
    assert p["radius"] == 20.5 and p["fiber_length"] == 22 and law == {"a": 3.0}
    with pytest.raises(DomainError):
        preset_params("pinned-sphere", "huge")
    with pytest.raises(DomainError):
        run_scene("no-such-scene")
    with pytest.raises(DomainError):
        run_scene("reference-curve", "quick", params={"bogus": 1.0})
    with pytest.raises(DomainError):
        macro_rheology(EXP, 2, "shear")
    with pytest.raises(NsimError):          # mu given with a law that has no mu: refused, not ignored
        run_scene("reference-curve", "quick", law="wlc", params={"mu": 3.0})


def test_a_softening_law_is_refused_before_the_reference_runs(tmp_path):
    # tanh's bonds soften: NSIM reads stress from stiffening, so every probe would be outside it; the
    # refusal comes before the reference, which would spend minutes on failing steps
    for scene in ("pinned-sphere", "reference-curve", "macro-calibration"):
        with pytest.raises(DomainError, match="softens"):
            run_scene(scene, "quick", law="tanh(x)", cache_dir=tmp_path)
    assert not list(tmp_path.glob("reference-*"))
    theory_reference("50*x", 1.0)          # a linear law neither stiffens nor softens: not refused here
