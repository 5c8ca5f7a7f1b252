import numpy as np
import pytest

from nsim_theory.errors import ConvergenceError, DomainError
from lattice import (BodyEnergy, SpringEnergy, ellipsoid_body, fcc_sphere, finite_displacement_stiffness,
                     force_displacement_curve, linear_stiffness, minimize, relax_body)
from lattice.solve import direct
from lattice.solve.direct import DirectSolveUnavailable, factorize
from lattice.measure import covering_curve

HAVE_PARDISO = "pardiso" in direct.backends()
BACKENDS = ["splu"] + (["pardiso"] if HAVE_PARDISO else [])


@pytest.fixture(autouse=True)
def _seed_amg():
    # pyamg draws the start vector of its spectral-radius estimate from numpy's global RNG
    np.random.seed(12345)


def _interior(bnd, positions, rmax=2.5):
    r = np.linalg.norm(positions, axis=1)
    return np.nonzero((~bnd.fixed) & (r < rmax))[0][:4]


def _dense_k(energy, x, fixed, nodes, dirs):
    """k = 1/(e.H^-1.e) from numpy's dense inverse: a route that shares no code with lattice.solve.direct."""
    pattern = energy.pattern(~np.asarray(fixed))
    hinv = np.linalg.inv(pattern.fill(energy.bond_blocks(x)).toarray())
    f = pattern.free_index[nodes]
    return np.array([1.0 / (e @ hinv[3 * i:3 * i + 3, 3 * i:3 * i + 3] @ e) for i, e in zip(f, dirs)])


def test_linear_response_matches_finite_displacement_probe(prestrained):
    energy, bnd, res = prestrained
    nodes = _interior(bnd, res.positions)
    lin = linear_stiffness(energy, res.positions, bnd.fixed, nodes, [1, 1, 1])
    assert lin.method in ("pardiso", "splu") and lin.note == ""
    for node, k in zip(nodes, lin.k):
        probe = finite_displacement_stiffness(energy, res.positions, bnd.fixed, int(node), [1, 1, 1],
                                              k_guess=k)
        assert probe.result.success and probe.path == "direct" and not probe.predicted
        assert probe.displacement == pytest.approx(1e-3, rel=0.05)
        # a 1e-3 displacement is linear to about mu * 1e-3 (here 2 %)
        assert probe.k == pytest.approx(k, rel=0.03)
        assert probe.k != pytest.approx(k, rel=1e-9)         # it is a real re-minimisation
    # the prestress stiffens the network: k_lin above the unstressed value at the same nodes
    rest = linear_stiffness(energy, energy.network.positions, bnd.fixed, nodes, [1, 1, 1])
    assert np.all(lin.k > rest.k)


def test_direct_and_amg_probes_agree_to_1e10(prestrained):
    energy, bnd, res = prestrained
    free = np.nonzero(~bnd.fixed)[0]
    nodes = free[np.random.default_rng(0).choice(len(free), 25, replace=False)]
    amg = linear_stiffness(energy, res.positions, bnd.fixed, nodes, method="amg", rtol=1e-14)
    dense = _dense_k(energy, res.positions, bnd.fixed, nodes, amg.directions)
    assert amg.method == "amg-cg" and amg.cg_iterations > 0 and amg.factorization is None
    assert np.allclose(amg.k, dense, rtol=1e-10, atol=0)
    for backend in BACKENDS:
        fac = factorize(energy.hessian(res.positions, ~bnd.fixed), backend=backend)
        f = energy.pattern(~bnd.fixed).free_index[nodes]
        k = 1.0 / fac.compliance(3 * f, amg.directions)
        assert np.allclose(k, amg.k, rtol=1e-10, atol=0), backend
        assert fac.inertia.negative == 0 and fac.inertia.positive == fac.n
    d = linear_stiffness(energy, res.positions, bnd.fixed, nodes, method="direct")
    assert np.allclose(d.k, amg.k, rtol=1e-10, atol=0)
    # default directions point at the centre
    assert np.allclose(d.directions, -res.positions[nodes] / np.linalg.norm(res.positions[nodes], axis=1)[:, None])


@pytest.mark.skipif(not HAVE_PARDISO, reason="pypardiso not installed")
def test_pardiso_routes_agree(prestrained):
    """Partial solve (the unknowns analysed for), forward + diagonal solves (any others) and full solves."""
    energy, bnd, res = prestrained
    h = energy.hessian(res.positions, ~bnd.fixed)
    f = energy.pattern(~bnd.fixed).free_index[_interior(bnd, res.positions)]
    dirs = np.random.default_rng(1).standard_normal((len(f), 3))
    fac = factorize(h, backend="pardiso", probe_dofs=(3 * f[:, None] + np.arange(3)).ravel())
    other = factorize(h, backend="pardiso")             # analysed for no particular unknowns
    b = np.zeros((h.shape[0], len(f)))
    for k, (i, e) in enumerate(zip(f, dirs)):
        b[3 * i:3 * i + 3, k] = e
    full = np.einsum("ij,ij->j", b, fac.solve(b))
    assert np.allclose(fac.compliance(3 * f, dirs), full, rtol=1e-12)
    assert np.allclose(other.compliance(3 * f, dirs), full, rtol=1e-12)
    assert np.allclose(h @ fac.solve(b[:, 0]), b[:, 0], atol=1e-12)
    assert fac.memory_bytes > 0 and fac.timings["factor_s"] >= 0


def test_body_scene_direct_and_amg_agree():
    net = fcc_sphere(6.5, fiber_length=4, seed=5)
    energy = SpringEnergy(net, "exponential", mu=20)
    body = ellipsoid_body(net, (2.6, 1.2, 1.2), center=(0.7, 0.0, -0.7), axis=(1.0, 1.0, 1.0), contraction=0.3)
    res = relax_body(energy, body, net.shell, rtol=1e-10)
    assert res.success
    be = BodyEnergy(energy, body)
    rfixed = be.fixed(net.shell)
    free = np.nonzero(~rfixed[:net.n_nodes])[0]
    nodes = free[np.random.default_rng(2).choice(len(free), 12, replace=False)]
    amg = linear_stiffness(be, res.state, rfixed, nodes, method="amg", rtol=1e-14)
    d = linear_stiffness(be, res.state, rfixed, nodes, method="direct")
    dense = _dense_k(be, res.state, rfixed, nodes, amg.directions)
    assert d.method in ("pardiso", "splu")
    assert np.allclose(d.k, amg.k, rtol=1e-10, atol=0)
    assert np.allclose(d.k, dense, rtol=1e-10, atol=0)
    # the body's six dofs are in the matrix: freezing them (a clamped body) stiffens every probe
    clamped = linear_stiffness(energy, res.positions, net.shell | body.mask, nodes, amg.directions,
                               method="direct")
    assert np.all(clamped.k >= d.k * (1 - 1e-12)) and np.any(clamped.k > d.k * (1 + 1e-6))


def _buckled():
    # a compressed lattice with the true Hessian: buckled, not a minimum
    net = fcc_sphere(4.0)
    energy = SpringEnergy(net, "exponential", mu=5)
    x = net.positions * 0.6
    nodes = np.nonzero(~net.shell)[0][:2]
    return energy, x, net.shell, nodes


@pytest.mark.parametrize("method", ["amg", "direct"] + [f"factorize-{b}" for b in BACKENDS])
def test_unstable_configuration_is_refused(method):
    energy, x, fixed, nodes = _buckled()
    h = energy.hessian(x, ~fixed)
    assert np.linalg.eigvalsh(h.toarray())[0] < 0           # the premise, by another route
    with pytest.raises(ConvergenceError, match="stable minimum"):
        if method.startswith("factorize-"):
            factorize(h, backend=method.split("-")[1])
        else:
            linear_stiffness(energy, x, fixed, nodes, method=method)


def test_indefinite_body_hessian_is_refused():
    net = fcc_sphere(6.5, fiber_length=4, seed=5)
    energy = SpringEnergy(net, "exponential", mu=5)
    body = ellipsoid_body(net, (2.6, 1.2, 1.2), contraction=0.0)
    be = BodyEnergy(energy, body)
    rfixed = be.fixed(net.shell)
    y = be.state(net.positions * 0.6)                  # compressed, unrelaxed: not a minimum
    nodes = np.nonzero(~rfixed[:net.n_nodes])[0][:2]
    assert np.linalg.eigvalsh(be.hessian(y, ~rfixed).toarray())[0] < 0
    for method in ("direct", "amg"):
        with pytest.raises(ConvergenceError):
            linear_stiffness(be, y, rfixed, nodes, method=method)


def test_direct_solver_falls_back_to_amg_when_it_would_not_fit(prestrained, monkeypatch):
    energy, bnd, res = prestrained
    nodes = _interior(bnd, res.positions)
    ref = linear_stiffness(energy, res.positions, bnd.fixed, nodes, method="direct")
    monkeypatch.setattr(direct, "available_memory", lambda: 1000)
    with pytest.raises(DirectSolveUnavailable, match="GiB"):
        factorize(energy.hessian(res.positions, ~bnd.fixed))
    with pytest.raises(DirectSolveUnavailable):
        linear_stiffness(energy, res.positions, bnd.fixed, nodes, method="direct")
    import lattice.measure.stiffness as probes
    monkeypatch.setattr(probes, "CG_MAX_PROBES", 0)      # the rule for many probes
    auto = linear_stiffness(energy, res.positions, bnd.fixed, nodes, method="auto")
    assert auto.method == "amg-cg" and auto.note.startswith("AMG-CG:") and "GiB" in auto.note
    assert np.allclose(auto.k, ref.k, rtol=1e-8)


def test_direct_backend_not_installed(prestrained, monkeypatch):
    energy, bnd, res = prestrained
    monkeypatch.setattr(direct, "backends", lambda: ("splu",))
    with pytest.raises(DirectSolveUnavailable, match="not installed"):
        factorize(energy.hessian(res.positions, ~bnd.fixed), backend="pardiso")
    with pytest.raises(DomainError):
        factorize(energy.hessian(res.positions, ~bnd.fixed), backend="cholesky")
    # without PARDISO, auto keeps SuperLU to small systems and says why it ran AMG-CG
    import lattice.measure.stiffness as probes
    monkeypatch.setattr(probes, "backends", lambda: ("splu",))
    monkeypatch.setattr(probes, "DIRECT_MAX_DOF", 10)
    monkeypatch.setattr(probes, "CG_MAX_PROBES", 0)
    nodes = _interior(bnd, res.positions)
    auto = linear_stiffness(energy, res.positions, bnd.fixed, nodes)
    assert auto.method == "amg-cg" and "not installed" in auto.note


def test_auto_solves_a_few_probes_of_a_large_system_by_cg_and_falls_back_to_a_factorisation(
        prestrained, monkeypatch):
    # a few probes of a large system cost less by CG than by a factorisation (docs/lattice.md)
    import lattice.measure.stiffness as probes
    energy, bnd, res = prestrained
    nodes = _interior(bnd, res.positions)
    monkeypatch.setattr(probes, "DIRECT_MAX_DOF", 10)
    d = linear_stiffness(energy, res.positions, bnd.fixed, nodes, method="direct")
    few = linear_stiffness(energy, res.positions, bnd.fixed, nodes[:2])
    assert few.method == "amg-cg" and "CG_MAX_PROBES" in few.note and few.cg_iterations > 0
    assert np.allclose(few.k, d.k[:2], rtol=1e-8)
    many = linear_stiffness(energy, res.positions, bnd.fixed, nodes, keep_factorization=True)
    assert many.method == d.method and many.factorization is not None
    many.factorization.close()
    # CG that cannot converge hands over to the factorisation, which says why in the note
    failed = linear_stiffness(energy, res.positions, bnd.fixed, nodes[:2], maxiter=1)
    assert failed.method == d.method and failed.note.startswith("factorisation after AMG-CG failed")
    assert np.allclose(failed.k, d.k[:2], rtol=1e-12)
    # ... and without one the CG error itself is raised, typed
    monkeypatch.setattr(probes, "backends", lambda: ("splu",))
    with pytest.raises(ConvergenceError, match="CG did not reach"):
        linear_stiffness(energy, res.positions, bnd.fixed, nodes[:2], maxiter=1)


def test_finite_displacement_reuses_the_factorisation(prestrained):
    energy, bnd, res = prestrained
    nodes = _interior(bnd, res.positions)
    lin = linear_stiffness(energy, res.positions, bnd.fixed, nodes, [1, 1, 1], method="direct",
                           keep_factorization=True)
    assert lin.factorization is not None
    for node, k in zip(nodes, lin.k):
        plain = finite_displacement_stiffness(energy, res.positions, bnd.fixed, int(node), [1, 1, 1], k_guess=k)
        fast = finite_displacement_stiffness(energy, res.positions, bnd.fixed, int(node), [1, 1, 1],
                                             factorization=lin.factorization)
        assert fast.predicted and fast.result.success
        assert fast.force == pytest.approx(plain.force, rel=1e-12)
        assert fast.k == pytest.approx(plain.k, rel=1e-7)
        assert fast.result.iterations < plain.result.iterations
    other = SpringEnergy(fcc_sphere(3.0), "exponential", mu=5)
    with pytest.raises(DomainError, match="unknowns"):
        finite_displacement_stiffness(energy, res.positions, bnd.fixed, int(nodes[0]),
                                      factorization=factorize(other.hessian(other.network.positions,
                                                                            ~other.network.shell)))


@pytest.fixture(scope="module")
def small_curve_setup():
    net = fcc_sphere(4.5, fiber_length=4, seed=3)
    energy = SpringEnergy(net, "exponential", mu=20)
    node = int(np.argmin(np.linalg.norm(net.positions, axis=1)))
    return energy, net.positions, net.shell, node


def test_force_displacement_curve_stiffens_and_starts_linear(small_curve_setup):
    energy, x, fixed, node = small_curve_setup
    curve = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=np.logspace(-3, 1.5, 12))
    assert curve.success.all() and curve.path == ("direct",) * 12
    assert np.all(np.diff(curve.displacements) > 0)
    k_lin = linear_stiffness(energy, x, fixed, [node], [1, 1, 1]).k[0]
    assert curve.k_nl[0] == pytest.approx(k_lin, rel=0.02)
    assert curve.k_nl[-1] > 2 * curve.k_nl[0]           # exponential springs stiffen under load
    assert curve.stiffness(curve.forces[3]) == pytest.approx(curve.k_nl[3], rel=1e-2)
    assert curve.energies.shape == (12,) and np.all(np.isfinite(curve.energies))


def test_failed_step_is_retried_and_recovered(small_curve_setup):
    """A large first increment with few Newton iterations allowed fails; halving recovers it."""
    energy, x, fixed, node = small_curve_setup
    forces = [1e-3, 1e-2, 0.1, 30.0, 40.0]
    plain = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces, max_iter=6, retry=False)
    assert list(plain.success) == [True, True, True, False, False]      # the premise: the step fails
    assert plain.path[3] == "failed" and np.isnan(plain.displacements[3])
    robust = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces, max_iter=6)
    assert robust.success.all()
    assert robust.path[3] == "substeps" and robust.path[4] == "direct"
    first = robust.attempts[3]
    assert first[0]["path"] == "direct" and not first[0]["success"] and first[1]["success"]
    # the same minimum by another route: a curve with small force steps and the default budget
    fine = force_displacement_curve(energy, x, fixed, node, [1, 1, 1],
                                    forces=np.concatenate([[1e-3, 1e-2], np.linspace(0.1, 30.0, 25), [40.0]]))
    assert robust.displacements[3] == pytest.approx(fine.displacements[-2], rel=1e-7)
    assert robust.displacements[4] == pytest.approx(fine.displacements[-1], rel=1e-7)
    # the cross-check ran the path from rest too: same minimum here (no path dependence)
    assert robust.alternate_displacements[3] == pytest.approx(robust.displacements[3], rel=1e-6)
    assert not robust.path_dependent.any()


def test_a_force_that_cannot_converge_is_skipped_not_the_rest(small_curve_setup):
    """With one Newton iteration no path converges at a large force; the next forces still run."""
    energy, x, fixed, node = small_curve_setup
    forces = [1e-3, 2e-3, 4e-3, 1e3, 8e-3 + 1e3]
    curve = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces, max_iter=1)
    assert curve.path[3] == "failed" and not curve.success[3]
    assert [a["path"] for a in curve.attempts[3]] == ["direct", "substeps", "rest"]
    assert len(curve.path) == 5                      # it went on to the last force


def test_finite_displacement_probe_retries_a_failed_minimisation(small_curve_setup):
    """A 0.1 push (100x the SI's) with 4 Newton iterations fails in one go; halved force increments
    recover it, to the minimum one minimisation with the default budget reaches."""
    energy, x, fixed, node = small_curve_setup
    k = linear_stiffness(energy, x, fixed, [node], [1, 1, 1]).k[0]
    force = 0.1 * k
    e = np.ones(3) / np.sqrt(3.0)
    ext = np.zeros_like(x)
    ext[node] = force * e
    # the premise: the direct minimisation with 4 iterations fails
    assert not minimize(energy, x, fixed, external=ext, rtol=1e-10, atol=1e-10 * force, max_iter=4).success
    probe = finite_displacement_stiffness(energy, x, fixed, node, [1, 1, 1], displacement=0.1, k_guess=k, max_iter=4)
    assert probe.success and probe.path == "substeps"
    assert [(a["path"], a["success"]) for a in probe.attempts] == [("direct", False), ("substeps", True)]
    ref = minimize(energy, x, fixed, external=ext, rtol=1e-12, atol=1e-12 * force)
    assert ref.success
    u_ref = float((ref.positions[node] - x[node]) @ e)
    assert probe.displacement == pytest.approx(u_ref, rel=1e-7)
    assert probe.k == pytest.approx(force / u_ref, rel=1e-7)
    # a push no path reaches is reported as failed, with no stiffness
    stuck = finite_displacement_stiffness(energy, x, fixed, node, [1, 1, 1], displacement=0.3, k_guess=k, max_iter=2)
    assert not stuck.success and stuck.path == "failed"
    assert np.isnan(stuck.k) and np.isnan(stuck.displacement)


def test_cross_check_all_runs_the_ramp_from_rest_after_direct_steps(small_curve_setup):
    energy, x, fixed, node = small_curve_setup
    forces = np.logspace(-3, 1.5, 5)
    curve = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces, cross_check="all")
    assert curve.path == ("direct",) * 5
    # a second path (the ramp from rest) converged at every force after the first (whose start is rest)
    assert np.isnan(curve.alternate_displacements[0])
    assert np.all(np.isfinite(curve.alternate_displacements[1:]))
    assert np.allclose(curve.alternate_displacements[1:], curve.displacements[1:], rtol=1e-6)
    assert np.allclose(curve.alternate_energies[1:], curve.energies[1:], rtol=1e-9)
    assert not curve.path_dependent.any()
    default = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces)
    assert np.all(np.isnan(default.alternate_displacements))       # no retry: nothing to cross-check
    with pytest.raises(DomainError):
        force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces, cross_check="some")


def test_reference_curve_extends_to_cover_and_reports_coverage(small_curve_setup):
    energy, x, fixed, node = small_curve_setup
    probes = np.array([1.0, 40.0, 80.0, 150.0, 300.0])
    ref = covering_curve(energy, x, fixed, node, [1, 1, 1], cover=probes, forces=np.logspace(-3, 0, 6))
    assert ref.reached and ref.extensions > 0 and ref.curve.forces[-1] > 1.0
    lo, hi = ref.curve.k_range
    assert hi >= 300.0 and ref.target == 300.0
    inside = np.sum((probes >= lo) & (probes <= hi))
    assert ref.coverage.inside == inside and ref.coverage.below == np.sum(probes < lo)
    assert ref.coverage.fraction == pytest.approx(inside / len(probes))
    assert ref.coverage.fraction < 1.0                  # k = 1 is below k0: outside
    # the log spacing of the forces continues
    assert np.allclose(np.diff(np.log(ref.curve.forces)), np.log(10) * 3 / 5)
    short = covering_curve(energy, x, fixed, node, [1, 1, 1], cover=300.0, forces=np.logspace(-3, 0, 6),
                            max_force=10.0)
    assert not short.reached and "cannot reach" in short.message and short.curve.forces[-1] <= 10.0
    assert short.coverage is None
    with pytest.raises(DomainError):
        covering_curve(energy, x, fixed, node, cover=[np.nan])


def test_probe_input_errors(prestrained):
    energy, bnd, res = prestrained
    shell_node = int(np.nonzero(bnd.fixed)[0][0])
    with pytest.raises(DomainError):
        linear_stiffness(energy, res.positions, bnd.fixed, [shell_node])
    with pytest.raises(DomainError):
        linear_stiffness(energy, res.positions, bnd.fixed, [10 ** 6])
    with pytest.raises(DomainError):
        linear_stiffness(energy, res.positions, bnd.fixed, [0], [0, 0, 0])
    with pytest.raises(DomainError):
        linear_stiffness(energy, res.positions, bnd.fixed, [0], method="cholesky")
    with pytest.raises(DomainError):
        force_displacement_curve(energy, res.positions, bnd.fixed, 0, forces=[1.0, 0.5, 2.0, 3.0])


def test_curve_preconditioned_by_the_rest_factorisation_reaches_the_same_minima(small_curve_setup):
    energy, x, fixed, node = small_curve_setup
    forces = np.logspace(-3, 1.5, 6)
    amg = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces)
    fac = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces, precondition="factorization")
    assert fac.success.all()
    assert np.allclose(fac.displacements, amg.displacements, rtol=1e-7)
    with pytest.raises(DomainError):
        force_displacement_curve(energy, x, fixed, node, forces=forces, precondition="ilu")


def test_factorisation_preconditioned_retries_run(small_curve_setup):
    # three Newton iterations per attempt send the larger forces to the halved-increment and
    # from-rest retries, which run lattice.solve.continuation with the rest factorisation as its
    # first preconditioner: the option must reach the first load step once, not twice
    energy, x, fixed, node = small_curve_setup
    forces = np.logspace(-3, 1.5, 6)
    fac = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces, max_iter=3,
                                   precondition="factorization")
    amg = force_displacement_curve(energy, x, fixed, node, [1, 1, 1], forces=forces, max_iter=3)
    assert "substeps" in fac.path and fac.path == amg.path
    assert np.allclose(fac.displacements, amg.displacements, rtol=1e-7)


@pytest.mark.parametrize("backend", BACKENDS)
def test_diagonal_blocks_of_the_inverse(prestrained, backend):
    energy, bnd, res = prestrained
    h = energy.hessian(res.positions, ~bnd.fixed)
    f = energy.pattern(~bnd.fixed).free_index[_interior(bnd, res.positions)]
    fac = factorize(h, backend=backend, probe_dofs=(3 * f[:, None] + np.arange(3)).ravel())
    hinv = np.linalg.inv(h.toarray())
    blocks = fac.diagonal_blocks(3 * f)
    want = np.array([hinv[3 * i:3 * i + 3, 3 * i:3 * i + 3] for i in f])
    assert np.allclose(blocks, want, rtol=1e-10, atol=1e-14 * np.abs(want).max())
    e = np.random.default_rng(3).standard_normal((len(f), 3))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    assert np.allclose(np.einsum("ka,kab,kb->k", e, blocks, e), fac.compliance(3 * f, e), rtol=1e-10)


def test_coverage_counts():
    from lattice.measure import coverage
    c = coverage([3.0, np.nan, 1.0, 10.0], [0.5, 1.0, 5.0, 10.0, 11.0, np.nan])
    assert (c.k_min, c.k_max, c.probes, c.inside, c.below, c.above) == (1.0, 10.0, 5, 3, 1, 1)
    assert c.fraction == pytest.approx(0.6)
    empty = coverage([np.nan], [1.0, 2.0])
    assert empty.inside == 0 and empty.above == 2 and empty.fraction == 0.0


def test_forces_beyond_what_a_bounded_law_can_hold_are_skipped_at_once():
    # tanh bonds hold at most 1 each: a node of z bonds cannot balance F > z, so there is no minimum to
    # look for, and a retry would only burn its iteration budget on each such force
    net = fcc_sphere(4.5, fiber_length=4, seed=3)
    energy = SpringEnergy(net, "tanh(x)")
    node = int(np.argmin(np.linalg.norm(net.positions, axis=1)))
    z = int(np.sum((net.bonds[:, 0] == node) | (net.bonds[:, 1] == node)))
    forces = np.array([0.01, 0.05, 0.1, 0.2, z + 0.5, 10.0 * z, 1e5])
    curve = force_displacement_curve(energy, net.positions, net.shell, node, [1, 1, 1], forces=forces)
    assert curve.success[:4].all()
    assert not curve.success[4:].any() and (curve.iterations[4:] == 0).all()
    for attempts in curve.attempts[4:]:
        assert attempts[0]["path"] == "skipped" and "no equilibrium" in attempts[0]["message"]
    # the exponential law's tension is unbounded: nothing is skipped
    big = force_displacement_curve(SpringEnergy(net, "exponential", mu=5), net.positions, net.shell, node,
                                   [1, 1, 1], forces=forces[:5])
    assert big.iterations[4] > 0
