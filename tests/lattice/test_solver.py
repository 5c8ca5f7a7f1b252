import dataclasses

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
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.success = False
    assert res.success
    with pytest.raises(ValueError, match="read-only"):
        res.positions[0, 0] = 0.0
    s = res.summary()
    for key in ("success", "status", "message", "iterations", "energy", "max_residual", "max_bond_force",
                "max_local_residual"):
        assert key in s
    import resource
    assert 0 < s["timings"]["peak_memory_mb"] <= resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 + 1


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


@pytest.mark.parametrize("kwargs", [dict(hessian="newton"), dict(rtol=-1.0), dict(rtol=0, atol=0),
                                    dict(amg_refresh="sometimes")])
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


def _local_residual_by_loops(energy, x, free):
    """max over free nodes of |force| / largest |tension| among the node's bonds, node by node
    (a plain loop over an adjacency list: another route than the solver's sorted reduceat)."""
    ev = energy.evaluate(x)
    scale = {}
    for (i, j), t in zip(energy.network.bonds.tolist(), np.abs(ev.tension).tolist()):
        scale[i] = max(scale.get(i, 0.0), t)
        scale[j] = max(scale.get(j, 0.0), t)
    return max(float(np.linalg.norm(ev.gradient[i])) / max(scale[i], 1e-12 / 1e-6) for i in scale if free[i])


def test_max_local_residual_is_reported_and_reached():
    """Success means every free node is in equilibrium against its own bonds' force scale,
    not only the largest force against the largest tension."""
    net = fcc_sphere(9.0, fiber_length=10, seed=2)
    energy = SpringEnergy(net, "exponential", mu=50)
    bnd = contracted_ball(net, 3.1, 0.4)
    loose = minimize(energy, bnd.positions, bnd.fixed, rtol=1e-6, local_rtol=np.inf)
    assert loose.success
    assert loose.max_local_residual == pytest.approx(_local_residual_by_loops(energy, loose.positions, ~bnd.fixed),
                                                      rel=1e-12)
    # the global test alone leaves some node far from its own equilibrium ...
    assert loose.max_local_residual > 1e-5
    tight = minimize(energy, loose.positions, bnd.fixed, rtol=1e-6, local_rtol=1e-6)
    assert tight.success and tight.local_rtol == 1e-6
    # ... the local test drives every node there (checked node by node)
    assert _local_residual_by_loops(energy, tight.positions, ~bnd.fixed) <= 1e-6
    # the default: 100 rtol, i.e. 1e-6 at the default rtol = 1e-8 (a loose rtol stays loose)
    default = minimize(energy, loose.positions, bnd.fixed)
    assert default.success and default.local_rtol == pytest.approx(1e-6)
    assert _local_residual_by_loops(energy, default.positions, ~bnd.fixed) <= 1e-6
    assert minimize(energy, loose.positions, bnd.fixed, rtol=1e-3).local_rtol == pytest.approx(0.1)
    assert tight.summary()["max_local_residual"] == tight.max_local_residual
    strict = minimize(energy, loose.positions, bnd.fixed, rtol=1e-6, local_rtol=1e-300, max_iter=3)
    assert not strict.success and "local residual" in strict.message


def test_linear_springs_buckle_and_snap_through():
    """Linear springs keep their full compressive force: a strongly contracted cell buckles the
    network around it. PSD-Newton with step halving stalled here (load 0.974 at R = 12.5,
    85 %); the trust-region Newton on the true Hessian follows the negative curvature."""
    from nsim_theory import Law
    net = fcc_sphere(12.5, fiber_length=22, seed=0)
    energy = SpringEnergy(net, Law("50*x"))
    bnd = contracted_ball(net, 5.1, 0.85)
    res = continuation(energy, lambda s: radial_guess(net, 5.1, 0.85 * s), bnd.fixed, steps=6)
    assert res.success, res
    out = res.result
    assert out.relative_residual <= 1e-8 and out.max_local_residual <= 1e-6
    assert out.true_hessian_steps > 0
    # an equilibrium, checked without the solver: forces on free nodes from a fresh evaluation
    g = energy.gradient(res.positions)[~bnd.fixed]
    assert np.linalg.norm(g, axis=1).max() <= 1e-8 * np.abs(energy.tension(res.positions)).max()
    # buckled: some springs are compressed far beyond the contraction's affine strain
    assert energy.tension(res.positions).min() < -1.0


def _spd_system(n: int, seed: int, shift: float):
    """A random symmetric positive definite matrix (eigenvalues >= ``shift``), a right-hand side
    and the matrix's diagonal (the Jacobi preconditioner)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, n))
    a = q @ q.T / n + shift * np.eye(n)
    return a, rng.normal(size=n), np.diag(a).copy()


def test_steihaug_against_dense_linear_algebra():
    """Steihaug-CG: the interior step is the Newton step; the boundary steps have exactly the
    trust radius in the preconditioner norm (computed densely here, not by CG's recurrences);
    negative curvature gives a step of lower model value than the radius-limited SPD case."""
    import scipy.sparse as sps
    from lattice.solve.linalg import steihaug
    n = 40
    a, b, d = _spd_system(n, seed=3, shift=0.05)
    mnorm = lambda v: float(np.sqrt(v @ (d * v)))            # M = diag(a); precondition = M^-1
    model = lambda m, v: float(-b @ v + 0.5 * v @ m @ v)
    x, info = steihaug(sps.csr_matrix(a), b, lambda r: r / d, np.inf, rtol=1e-12, maxiter=400)
    assert info.status == "converged" and np.allclose(x, np.linalg.solve(a, b), rtol=1e-8, atol=1e-10)
    for radius in (0.1, 1.0):
        x, info = steihaug(sps.csr_matrix(a), b, lambda r: r / d, radius, rtol=1e-12, maxiter=400)
        assert info.status == "boundary" and mnorm(x) == pytest.approx(radius, rel=1e-10)
        assert model(a, x) < 0
    indefinite = a - 0.5 * np.eye(n)
    assert np.linalg.eigvalsh(indefinite).min() < 0
    for radius in (1.0, 1e3, np.inf):
        x, info = steihaug(sps.csr_matrix(indefinite), b, lambda r: r / d, radius, rtol=1e-12, maxiter=400)
        assert info.status == ("boundary" if radius == 1.0 else "negative_curvature")
        assert mnorm(x) == pytest.approx(info.radius, rel=1e-10) and np.isfinite(info.radius)
        assert model(indefinite, x) < 0


def test_steihaug_returns_its_iterate_when_the_preconditioner_loses_definiteness():
    """A preconditioner positive on the first residual and not on a later one (rounding in a
    nearly singular PSD Hessian; it crashed the paper preset's R = 25.5 reference at F >= 4.6e4
    with "the preconditioner is not positive definite"): the step reached so far -- the first
    CG step, computed densely here -- comes back as "breakdown", a descent step of the model;
    indefinite on the very first residual it still raises (there is no step)."""
    import scipy.sparse as sps
    from lattice.solve.linalg import steihaug
    a, b, d = _spd_system(12, seed=5, shift=0.1)
    calls = []

    def turning(r):
        calls.append(1)
        return r / d if len(calls) == 1 else -r / d
    x, info = steihaug(sps.csr_matrix(a), b, turning, np.inf, rtol=1e-12, maxiter=50)
    p0 = b / d
    first = (b @ p0) / (p0 @ a @ p0) * p0
    assert info.status == "breakdown" and info.iterations == 1
    np.testing.assert_allclose(x, first, rtol=1e-12)
    assert -b @ x + 0.5 * x @ a @ x < 0
    with pytest.raises(ValueError, match="not positive definite"):
        steihaug(sps.csr_matrix(a), b, lambda r: -r, np.inf, rtol=1e-12, maxiter=50)


def test_minimize_returns_a_typed_failure_when_no_trust_region_step_can_be_formed(monkeypatch):
    """Where even the PSD matrix's hierarchy is not positive definite, minimize reports status
    NO_STEP with the reason instead of raising ValueError."""
    from lattice.solve import NO_STEP, newton
    net = fcc_sphere(4.0, fiber_length=3, seed=1)
    energy = SpringEnergy(net, "exponential", mu=20)
    bnd = fixed_shell(net, prestrain_111(0.05))

    def indefinite(*args, **kwargs):
        raise ValueError("the preconditioner is not positive definite (r.M^-1 r <= 0)")
    monkeypatch.setattr(newton, "trust_region_step", indefinite)       # where minimize looks it up
    res = minimize(energy, bnd.positions, bnd.fixed, hessian="true")
    assert not res.success and res.status == NO_STEP == 2 and "not positive definite" in res.message


def test_node_energy_against_the_network_and_finite_differences():
    """``SpringEnergy.node_energy``: its gradient is the node's row of the network's gradient
    (another route: the incidence matrix), its Hessian the finite differences of that
    gradient, its energy change the network's energy change -- in a sheared periodic box."""
    from lattice.network.boundaries import deform_box
    from lattice.network.geometry import fcc_box
    from lattice.nsim.macro import strain_tensor
    net = fcc_box(3, fiber_length=3, seed=4)
    energy = SpringEnergy(net, "exp(20*x) - 1", box=deform_box(net, np.eye(3) + 0.05 * strain_tensor("uniaxial")))
    rng = np.random.default_rng(0)
    x = net.positions @ (np.eye(3) + 0.05 * strain_tensor("uniaxial")).T + rng.normal(0, 0.02, net.positions.shape)
    load = rng.normal(0, 0.3, x.shape)
    for node in (0, 17, net.n_nodes - 1):
        local = energy.node_energy(x, node, load)
        e, g, h = local(x[node])
        np.testing.assert_allclose(g, energy.evaluate(x, load).gradient[node], rtol=1e-12, atol=1e-12)
        step = 1e-6
        fd = np.array([(local(x[node] + step * u)[1] - local(x[node] - step * u)[1]) / (2 * step) for u in np.eye(3)])
        np.testing.assert_allclose(h, fd, rtol=1e-6, atol=1e-6)
        y = x.copy()
        y[node] += np.array([0.01, -0.02, 0.015])
        assert local(y[node])[0] - e == pytest.approx(energy.evaluate(y, load).energy - energy.evaluate(x, load).energy,
                                                     rel=1e-9)


def test_a_node_on_a_saddle_of_slack_bonds_is_relaxed_not_left_stalled():
    """The volume-conserving box's last strain (gamma = 0.46, mu = 50): bond tensions span
    1e6 to slack compressed bonds at -1, and a node held only by those sits on a saddle the
    global trust region cannot leave (it ends "the trust region shrank to nothing") until the
    node is relaxed alone. Every strain relaxes, each node against its own bonds to 1e-6."""
    from lattice.nsim.macro import macro_rheology
    m = macro_rheology("exp(50*x) - 1", 6, "volume-conserving", fiber_length=10, seed=2)
    assert m.success and m.converged.all() and not m.failures, m.message
    assert m.max_local_residual <= 1e-6


def _probe_ramp(net, energy, forces, **options):
    """Walk the node nearest the centre up ``forces`` along (111); per force (result, displacement)."""
    free = ~net.shell
    node = int(np.argmin(np.where(free, np.linalg.norm(net.positions, axis=1), np.inf)))
    e = np.ones(3) / np.sqrt(3.0)
    state, prec, out = np.array(net.positions), None, []
    for f in forces:
        ext = np.zeros_like(state)
        ext[node] = f * e
        kw = dict(options, preconditioner=prec) if options else {}
        res = minimize(energy, state, net.shell, external=ext, rtol=1e-10, atol=1e-10 * f, max_iter=400, **kw)
        assert res.success, res
        state = np.array(res.positions)
        prec = res.preconditioner if options else None
        out.append((res, float((state[node] - net.positions[node]) @ e)))
    return out


def test_on_growth_hands_one_hierarchy_up_a_force_ramp_to_the_same_minima():
    net = fcc_sphere(9.0, fiber_length=6, seed=3)
    energy = SpringEnergy(net, "exponential", mu=50)
    forces = [0.01, 0.1, 1.0, 10.0, 100.0, 1000.0]
    fresh = _probe_ramp(net, energy, forces)
    handed = _probe_ramp(net, energy, forces, amg_refresh="on-growth")
    assert [r.amg_setups for r, _ in fresh] == [1] * len(forces)
    # the weak forces' matrices hardly differ: no setup after the first
    assert [r.amg_setups for r, _ in handed[:3]] == [1, 0, 0]
    for (_, u0), (_, u1) in zip(fresh, handed):
        assert u1 == pytest.approx(u0, rel=1e-7)


def test_on_growth_refreshes_a_handed_hierarchy_once_cg_slows():
    net = fcc_sphere(7.0, fiber_length=5, seed=2)
    energy = SpringEnergy(net, "exponential", mu=50)
    (first, _), = _probe_ramp(net, energy, [0.01], amg_refresh="on-growth")
    prec = first.preconditioner
    assert prec.cg_fresh is not None and prec.cg_fresh >= 1      # the fresh hierarchy's CG count
    refreshes = prec.refreshes
    prec.cg_fresh = 1            # pretend CG once needed a single iteration: every solve is "slow"
    ext = np.zeros_like(net.positions)
    node = int(np.argmin(np.where(~net.shell, np.linalg.norm(net.positions, axis=1), np.inf)))
    ext[node] = 30.0 * np.ones(3) / np.sqrt(3.0)
    seen = []
    res = minimize(energy, first.positions, net.shell, external=ext, rtol=1e-10, preconditioner=prec,
                   amg_refresh="on-growth", callback=seen.append)
    assert res.success and max(i.cg_iterations for i in seen) > 2 * 1 + 4      # a solve the rule calls slow
    assert res.preconditioner.refreshes > refreshes or res.amg_setups > 0


def test_cg_with_a_preconditioner_that_is_not_positive_definite_ends_in_breakdown():
    """z = M r with r.z <= 0 (M zero, or negative on r) cannot drive CG: the solve stops with its
    iterate and the status ``breakdown`` instead of dividing by r.z = 0."""
    import scipy.sparse as sps
    from lattice.solve.linalg import pcg
    a = sps.diags(np.arange(1.0, 11.0)).tocsr()
    b = np.ones(10)
    for name, m in (("zero", lambda r: np.zeros_like(r)), ("negative", lambda r: -r)):
        x, info = pcg(a, b, m, rtol=1e-10)
        assert info.status == "breakdown" and info.iterations == 0 and not x.any(), name
    # a preconditioner that loses positivity after the first step: the first step is kept
    calls = []

    def late(r):
        calls.append(1)
        return r if len(calls) == 1 else np.zeros_like(r)
    x, info = pcg(a, b, late, rtol=1e-10)
    assert info.status == "breakdown" and info.iterations == 1 and np.all(x > 0)
    x, info = pcg(a, b, None, rtol=1e-12)
    assert info.status == "converged" and np.allclose(x, 1.0 / np.arange(1.0, 11.0))
