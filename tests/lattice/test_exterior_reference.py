"""The remote reference with its shell on an unbounded linear exterior (boundary="exterior")."""

import numpy as np
import pytest

from lattice.measure import nonlinear_zone
from lattice.network import fcc_compliance, fcc_cubic_constants
from lattice.nsim import EXTERIOR_LINEAR_LEVEL, exterior_constants, reference_curve, reference_realisation
from lattice.scenes import preset_params, validate_params
from nsim_theory.errors import DomainError

K = 50.0          # the spring constant of "50*x" and the k0 of exp(50 x) - 1


def test_the_perfect_lattice_constants_are_the_closed_form():
    measured = exterior_constants("50*x", None, 0)
    exact = fcc_cubic_constants(K)
    assert (measured.c11, measured.c12, measured.c44) == pytest.approx((exact.c11, exact.c12, exact.c44), rel=1e-10)


def test_a_perfect_linear_sphere_with_the_exterior_has_the_infinite_lattice_k0():
    """k0 of a node of the unbounded perfect lattice is 1/G(0) (the Brillouin-zone integral);
    a clamped R = 6 sphere is 7 % stiffer, the exterior boundary within 3e-4 of it. Linear springs
    keep k_nl = k0 while the geometry stays linear (F <= 1 here)."""
    remote = 1.0 / fcc_compliance(K)
    forces = np.geomspace(1e-2, 1.0, 5)
    ext = reference_realisation("50*x", 6.0, None, 0, forces=forces, boundary="exterior")
    clamped = reference_realisation("50*x", 6.0, None, 0, forces=forces)
    assert ext["k0"] == pytest.approx(remote, rel=3e-4)
    assert clamped["k0"] / remote - 1 == pytest.approx(0.0745, abs=0.01)
    assert ext["k_nl"] == pytest.approx(np.full(5, ext["k0"]), rel=1e-4)
    assert ext["exterior_linear_to"] == 1.0


def test_the_exterior_curve_stops_where_the_shell_leaves_the_linear_range():
    """Exponential springs: the exterior curve is softer than the clamped one where both run, and
    it stops at the first force whose equilibrium stiffens a bond near the shell by 10 %."""
    ext = reference_realisation("exponential", 6.0, 5, 1000, boundary="exterior", mu=K)
    clamped = reference_realisation("exponential", 6.0, 5, 1000, mu=K)
    kept = np.isfinite(ext["k_nl"])
    n = int(kept.sum())
    assert 4 <= n < len(ext["forces"]) and kept[:n].all()
    assert ext["exterior_linear_to"] == ext["forces"][n - 1]
    assert np.all(ext["k_nl"][:n] < clamped["k_nl"][:n]) and ext["k0"] < clamped["k0"]
    assert EXTERIOR_LINEAR_LEVEL == 1.1


def test_the_stop_rule_reads_the_zone_it_names():
    """The zone at the last kept force does not reach the shell at 1.1 x k0; the same network pushed
    to the next force (clamped, so nothing depends on the exterior's field) stiffens bonds there."""
    from lattice.measure import CurveTracer
    from lattice.network import AXIS_111, SpringEnergy, fcc_sphere
    net = fcc_sphere(6.0, fiber_length=5, seed=1000)
    energy = SpringEnergy(net, "exponential", mu=K)
    r = np.where(net.shell, np.inf, np.linalg.norm(net.positions, axis=1))
    node = int(np.argmin(r))
    tracer = CurveTracer(energy, net.positions, net.shell, node, AXIS_111, rtol=1e-8, retry=True, cross_check=False)
    reached = []
    for f in (1.0, 1e3):
        tracer.run([f])
        reached.append(nonlinear_zone(energy, tracer.state, net.positions[node], level=1.1, softened=True)
                       .reaches_boundary)
    assert reached == [False, True]


def test_a_clamped_reference_keeps_its_params_and_the_boundary_is_validated():
    ref = reference_curve("exponential", 4.0, 5, [1000, 1001], forces=np.geomspace(1e-2, 1.0, 5), mu=K)
    assert "boundary" not in ref.params          # the cache keys of clamped references are unchanged
    ext = reference_curve("exponential", 4.0, 5, [1000, 1001], forces=np.geomspace(1e-2, 1.0, 5), mu=K,
                          boundary="exterior")
    assert ext.params["boundary"] == "exterior" and ext.k0 < ref.k0
    with pytest.raises(DomainError, match="boundary must be one of clamped, exterior"):
        reference_curve("exponential", 4.0, 5, [1000], boundary="open", mu=K)
    p, _ = preset_params("reference-curve", "quick", {"boundary": "exterior"})
    validate_params(p)
    p["boundary"] = "free"
    with pytest.raises(DomainError, match="boundary must be one of"):
        validate_params(p)
