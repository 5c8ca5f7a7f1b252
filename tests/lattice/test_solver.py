import numpy as np
import pytest

from nsim_theory.errors import DomainError
from lattice import (SpringEnergy, continuation, contracted_ball, fcc_sphere, fixed_shell, minimize,
                     prestrain_111, radial_guess)


def test_equilibrium_has_force_balance_on_free_nodes(prestrained):
    energy, bnd, res = prestrained
    g = energy.gradient(res.positions)
    free = ~bnd.fixed
    assert res.success and res.status == 0
    assert np.linalg.norm(g[free], axis=1).max() == pytest.approx(res.max_residual)
    assert res.max_residual <= 1e-11 * res.max_bond_force
    # the fixed shell was not moved, the interior was (non-affine relaxation of the disorder)
    assert np.array_equal(res.positions[bnd.fixed], bnd.positions[bnd.fixed])
    assert np.abs(res.positions[free] - bnd.positions[free]).max() > 1e-3
    # total force on the network (interior forces cancel) is what the shell holds
    assert np.allclose(g.sum(axis=0), g[bnd.fixed].sum(axis=0), atol=1e-8)


def test_result_is_frozen_and_reports():
    net = fcc_sphere(4.0, fiber_length=3, seed=1)
    energy = SpringEnergy(net, "exponential", mu=20)
    bnd = fixed_shell(net, prestrain_111(0.05))
    seen = []
    res = minimize(energy, bnd.positions, bnd.fixed, callback=seen.append)
    assert res.success and len(seen) == res.iterations
    assert seen[-1].max_residual == pytest.approx(res.max_residual)
    assert repr(res).startswith("MinimizeResult(message=")
    with pytest.raises(Exception):
        res.success = False
    with pytest.raises(ValueError):
        res.positions[0, 0] = 0.0
    s = res.summary()
    for key in ("success", "status", "message", "iterations", "energy", "max_residual", "max_bond_force"):
        assert key in s


def test_non_convergence_is_reported_not_raised():
    net = fcc_sphere(4.0, fiber_length=3, seed=1)
    energy = SpringEnergy(net, "exponential", mu=20)
    bnd = fixed_shell(net, prestrain_111(0.08))
    res = minimize(energy, bnd.positions, bnd.fixed, max_iter=2)
    assert not res.success and res.status == 1
    assert "maximum" in res.message and res.max_residual > res.tolerance


def test_start_outside_domain_is_status_4():
    net = fcc_sphere(3.0)
    energy = SpringEnergy(net, "wlc")
    x = net.positions * 3.0
    res = minimize(energy, x, net.shell)
    assert not res.success and res.status == 4


def test_true_and_psd_newton_reach_the_same_minimum(prestrained):
    energy, bnd, ref = prestrained
    for mode in ("psd", "true"):
        res = minimize(energy, bnd.positions, bnd.fixed, hessian=mode, rtol=1e-10, max_iter=200)
        assert res.success, (mode, res)
        assert np.abs(res.positions - ref.positions).max() < 1e-7


def test_pinned_sphere_continuation_converges():
    net = fcc_sphere(8.0, fiber_length=6, seed=2)
    energy = SpringEnergy(net, "exponential", mu=50)
    bnd = contracted_ball(net, 3.1, 0.35)
    out = continuation(energy, lambda s: radial_guess(net, 3.1, 0.35 * s), bnd.fixed, steps=3, rtol=1e-8)
    assert out.success, out
    assert out.loads[-1] == 1.0 and len(out.loads) >= 2
    res = out.result
    assert res.max_residual <= 1e-8 * res.max_bond_force
    cell = np.linalg.norm(net.positions, axis=1) <= 3.1
    assert np.allclose(res.positions[cell], 0.65 * net.positions[cell])
    assert res.max_bond_force > 100       # springs at the cell are deep in the exponential regime


@pytest.mark.parametrize("kwargs", [dict(hessian="newton"), dict(rtol=-1.0), dict(rtol=0, atol=0)])
def test_bad_options_raise(kwargs):
    net = fcc_sphere(3.0)
    energy = SpringEnergy(net, "exponential", mu=5)
    with pytest.raises(DomainError):
        minimize(energy, net.positions, net.shell, **kwargs)


def test_bad_shapes_raise():
    net = fcc_sphere(3.0)
    energy = SpringEnergy(net, "exponential", mu=5)
    with pytest.raises(DomainError):
        minimize(energy, net.positions[:-1], net.shell)
    with pytest.raises(DomainError):
        minimize(energy, net.positions, np.ones(net.n_nodes, bool))
    x = net.positions.copy(); x[0, 0] = np.nan
    with pytest.raises(DomainError):
        minimize(energy, x, net.shell)


def test_continuation_counts_work_over_all_steps():
    net = fcc_sphere(6.0, fiber_length=5, seed=4)
    energy = SpringEnergy(net, "exponential", mu=30)
    bnd = contracted_ball(net, 2.6, 0.2)
    out = continuation(energy, lambda s: radial_guess(net, 2.6, 0.2 * s), bnd.fixed, steps=2)
    assert out.success
    assert out.cg_iterations >= out.result.cg_iterations and out.summary()["cg_iterations"] == out.cg_iterations
    assert out.iterations == sum(out.step_iterations)
