import json

import numpy as np
import pytest

from nsim_theory.cli import main
from nsim_theory.errors import DomainError, NsimError
from lattice import (BodyEnergy, SpringEnergy, fcc_box, fcc_sphere, linear_stiffness, minimize,
                     ellipsoid_body, relax_body, rotation_derivatives)
from lattice.scenes import ellipsoid_cell

KEYS = ("nodes", "bonds", "wall_s", "success", "status", "message", "iterations", "energy",
        "max_residual", "max_bond_force", "net_force", "net_torque", "body_nodes")


@pytest.fixture(autouse=True)
def _seed_amg():
    # pyamg draws the start vector of its spectral-radius estimate from numpy's global RNG
    np.random.seed(12345)


@pytest.fixture(scope="module")
def cell():
    """A disordered sphere with an off-centre, tilted ellipsoidal body contracted by 30 %."""
    net = fcc_sphere(6.5, fiber_length=4, seed=5)
    energy = SpringEnergy(net, "exponential", mu=20)
    body = ellipsoid_body(net, (2.6, 1.2, 1.2), center=(0.7, 0.0, -0.7), axis=(1.0, 1.0, 1.0), contraction=0.3)
    return net, energy, body


@pytest.fixture(scope="module")
def relaxed(cell):
    net, energy, body = cell
    np.random.seed(1)
    res = relax_body(energy, body, net.shell, rtol=1e-10)
    assert res.success, res.solve
    return res


def test_rotation_derivatives_match_finite_differences():
    theta = np.array([0.4, -0.7, 0.25])
    r, dr, d2r = rotation_derivatives(theta, second=True)
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-14) and np.isclose(np.linalg.det(r), 1.0)
    h = 1e-6
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        rp, drp = rotation_derivatives(theta + e)
        rm, drm = rotation_derivatives(theta - e)
        assert np.allclose((rp - rm) / (2 * h), dr[a], atol=1e-9)
        assert np.allclose((drp - drm) / (2 * h), d2r[a], atol=1e-8)
    assert np.allclose(d2r, np.transpose(d2r, (1, 0, 2, 3)))


def test_reduced_gradient_and_hessian_against_finite_differences():
    net = fcc_sphere(4.5, fiber_length=4, seed=2)
    energy = SpringEnergy(net, "exponential", mu=20)
    body = ellipsoid_body(net, (2.2, 1.2, 1.2), center=(0.3, -0.2, 0.1), axis=(1.0, 2.0, -1.0), contraction=0.35)
    be = BodyEnergy(energy, body)
    rng = np.random.default_rng(0)
    x = net.positions + 0.04 * rng.standard_normal(net.positions.shape)
    y = be.state(x, load=1.0, translation=[0.05, -0.03, 0.02], rotation=[0.15, -0.1, 0.2])
    free = ~be.fixed(net.shell)
    pat = be.pattern(free)
    g = be.evaluate(y).gradient
    h = be.hessian(y, free).toarray()
    h_psd = be.hessian(y, free, psd=True).toarray()
    assert np.abs(h - h.T).max() <= 1e-12 * np.abs(h).max()
    assert np.linalg.eigvalsh(h_psd).min() > -1e-9 * np.abs(h_psd).max()
    near = list(np.nonzero(free[:net.n_nodes])[0][:2]) + [net.n_nodes, net.n_nodes + 1]
    b = be.inner.network.bonds          # and a free node bonded to the body
    touching = b[body.mask[b[:, 0]] ^ body.mask[b[:, 1]]]
    near.append(int(touching[0][~body.mask[touching[0]]][0]))
    eps = 1e-6
    for row in near:
        for a in range(3):
            yp, ym = y.copy(), y.copy()
            yp[row, a] += eps
            ym[row, a] -= eps
            gd = (be.energy(yp) - be.energy(ym)) / (2 * eps)
            assert gd == pytest.approx(g[row, a], rel=1e-6, abs=1e-6 * np.abs(g).max())
            hd = (be.gradient(yp)[free] - be.gradient(ym)[free]).ravel() / (2 * eps)
            col = h[:, 3 * pat.free_index[row] + a]
            assert np.abs(hd - col).max() <= 1e-6 * max(np.abs(col).max(), 1.0)


def test_equilibrium_balances_force_and_torque(cell, relaxed):
    net, energy, body = cell
    be = BodyEnergy(energy, body)
    # the unrelaxed start (nodes at rest, body contracted in place) is far from balance
    start = be.body_forces(be.state(load=1.0))
    assert start["relative_force"] > 1e-3 and start["relative_torque"] > 1e-3
    assert relaxed.relative_force < 1e-9 and relaxed.relative_torque < 1e-9
    assert np.linalg.norm(relaxed.net_force) <= 1e-9 * relaxed.total_force
    s = relaxed.summary()
    assert s["relative_residual"] <= 1e-10 and s["body_nodes"] == len(body.nodes) > 10
    # the body moved and turned to get there (off-centre, disordered surroundings)
    assert np.linalg.norm(relaxed.translation) > 1e-3 and np.linalg.norm(relaxed.rotation) > 1e-4
    # holding the same body nodes fixed (pinned at the relaxed pose shifted back) is NOT balanced
    fixed = net.shell | body.mask
    pinned = np.array(relaxed.positions)
    pinned[body.nodes] = body.center + be.body.offsets(net.positions)
    res = minimize(energy, pinned, fixed, rtol=1e-10)
    assert res.success
    y = be.state(np.array(res.positions))
    assert be.body_forces(y)["relative_force"] > 1e-4


def test_body_nodes_follow_the_rigid_map(cell, relaxed):
    net, energy, body = cell
    x = relaxed.positions
    be = BodyEnergy(energy, body)
    c, theta, r = be.rigid(relaxed.state)
    assert np.allclose(x[body.nodes], c + body.offsets(net.positions) @ r.T, atol=1e-12)
    # pairwise distances inside the body are those of the contracted template
    d0 = np.linalg.norm(body.offsets(net.positions)[:, None] - body.offsets(net.positions)[None], axis=-1)
    d1 = np.linalg.norm(x[body.nodes][:, None] - x[body.nodes][None], axis=-1)
    assert np.allclose(d0, d1, atol=1e-10)


def test_zero_contraction_on_undiluted_lattice_relaxes_to_rest():
    net = fcc_sphere(5.0, seed=0)
    energy = SpringEnergy(net, "exponential", mu=20)
    body = ellipsoid_body(net, (2.5, 1.2, 1.2), contraction=0.0)
    res = relax_body(energy, body)
    assert res.success and res.solve.iterations == 0 and res.solve.result.energy == 0.0
    # perturbed nodes, displaced and rotated body: back to the reference, zero energy
    be = BodyEnergy(energy, body)
    rng = np.random.default_rng(3)
    x = net.positions + 0.05 * rng.standard_normal(net.positions.shape) * ~net.shell[:, None]
    y = be.state(x, translation=[0.1, -0.05, 0.08], rotation=[0.05, 0.02, -0.04])
    assert be.energy(y) > 1.0
    out = minimize(be, y, be.fixed(net.shell), rtol=1e-10, atol=1e-11)
    assert out.success, out
    assert abs(out.energy) < 1e-16
    assert np.allclose(be.positions(out.positions), net.positions, atol=1e-9)


def test_rigid_translation_of_the_whole_problem(cell, relaxed):
    net, energy, body = cell
    be = BodyEnergy(energy, body)
    shift = np.array([3.0, -1.25, 0.5])
    y = np.array(relaxed.state)
    yt = y.copy()
    moving = np.ones(net.n_nodes + 2, dtype=bool)
    moving[body.nodes] = False          # body rows hold body-frame offsets
    moving[-1] = False                  # the rotation row
    yt[moving] += shift
    a, b = be.evaluate(y), be.evaluate(yt)
    assert b.energy == pytest.approx(a.energy, rel=1e-12)
    assert np.allclose(a.gradient, b.gradient, atol=1e-9 * np.abs(a.gradient).max())
    assert np.allclose(be.positions(yt), be.positions(y) + shift, atol=1e-12)
    # relaxing the translated problem (boundary moved too) finds the translated equilibrium
    res = relax_body(energy, body, net.shell, x0=net.positions + shift, rtol=1e-10)
    assert res.success
    assert res.solve.result.energy == pytest.approx(relaxed.solve.result.energy, rel=1e-8)
    assert np.allclose(res.translation, relaxed.translation + shift, atol=1e-6)
    assert np.allclose(res.positions, np.asarray(relaxed.positions) + shift, atol=1e-6)


def test_linear_stiffness_with_a_free_body(cell, relaxed):
    net, energy, body = cell
    be = BodyEnergy(energy, body)
    rfixed = be.fixed(net.shell)
    nodes = np.nonzero(~rfixed[:net.n_nodes])[0][:3]
    k = linear_stiffness(be, relaxed.state, rfixed, nodes).k
    assert np.all(k > 0) and np.all(np.isfinite(k))


def test_bad_input_raises_typed_errors(cell):
    net, energy, body = cell
    with pytest.raises(DomainError):        # empty: a tiny ellipsoid between nodes
        ellipsoid_body(net, (0.2, 0.2, 0.2), center=(0.35, 0.35, 0.0))
    with pytest.raises(DomainError):        # beyond the system
        ellipsoid_body(net, (8.0, 1.0, 1.0))
    with pytest.raises(DomainError):        # reaches the fixed shell
        ellipsoid_body(net, (2.0, 1.0, 1.0), center=(4.5, 0.0, 0.0))
    with pytest.raises(DomainError):        # collinear nodes: rotation about the line undetermined
        ellipsoid_body(net, (1.6, 0.2, 0.2), axis=(1.0, 1.0, 0.0))
    with pytest.raises(DomainError):
        ellipsoid_body(net, (2.0, 1.0, 1.0), contraction=1.2)
    with pytest.raises(DomainError):
        ellipsoid_body(net, (2.0, 1.0, -1.0))
    with pytest.raises(DomainError):
        ellipsoid_body(fcc_box(3), (1.5, 1.0, 1.0))
    with pytest.raises(DomainError):        # body nodes may not be fixed
        BodyEnergy(energy, body).fixed(body.mask)
    with pytest.raises(NsimError):
        ellipsoid_cell(6.0, 0.2, semi_axes=(6.0, 1.4, 1.4))


def test_scene_and_cli_json(capsys, tmp_path):
    res = ellipsoid_cell(8.0, 0.3, semi_axes=(3.5, 1.4, 1.4), mu=20, fiber_length=5, seed=1, probes=2,
                         margin=1.5, baseline=True)
    s = res.summary()
    assert s["success"] and all(k in s for k in KEYS)
    assert s["relative_force"] < 1e-8 and s["relative_torque"] < 1e-8
    assert set(s["k_lin_by_direction"]) == {"along", "perpendicular"}
    assert np.all(res.k_lin > 0) and np.all(res.k_lin_baseline > 0)
    rc = main(["scene", "run", "ellipsoid-cell", "--preset", "quick", "--param", "radius=7", "--param",
               "contraction=0.2", "--param", "semi_axes=3,1.4,1.4", "--param", "mu=20", "--param", "fiber_length=5",
               "--param", "probes=0", "--param", "linear_control=0", "--param", "realisations=2",
               "--param", "reference_radius=5", "--json", "--out", str(tmp_path)])
    obj = json.loads(capsys.readouterr().out)
    assert rc == 0 and obj["success"] is True and obj["nodes"] > 0
    assert obj["body_force_residual"] < 1e-8 and obj["body_torque_residual"] < 1e-8
    full = json.loads((tmp_path / "ellipsoid-cell.json").read_text())
    assert len(full["scene_summary"]["net_force"]) == 3 and full["scene_summary"]["body_nodes"] > 0
    saved = np.load(tmp_path / "ellipsoid-cell.npz")
    assert saved["probe_k_lin"].shape == (0,)
