"""k_lin of a probe against a Hessian that shares no code with the one the solvers factorise.

:func:`lattice.linear_stiffness` assembles the true Hessian from each bond's blocks
(``bond_blocks``: f', f/l and the bond's direction) and solves it sparsely. Here the Hessian is
built column by column from central differences of the energy's *gradient*, made dense and
inverted by numpy; ``k = 1 / (e . H^-1 e)`` from it must equal the solvers' k to the accuracy of
the differences. A second check is mechanical: the displacement of the probe node under a small
point force, found by minimising the energy with that force applied, gives ``k = F / (u . e)``.
"""

from __future__ import annotations

import numpy as np
import pytest

from lattice import linear_stiffness, minimize

#: step of the central differences: k from them is within 1e-8 relative of the exact one here
STEP = 1e-5


@pytest.fixture(autouse=True)
def _seed_amg():
    # pyamg draws the start vector of its spectral-radius estimate from numpy's global RNG
    np.random.seed(12345)


def _difference_hessian(energy, x: np.ndarray, fixed: np.ndarray, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The dense Hessian over the free coordinates from central differences of the gradient, and
    the row of each probe node's x coordinate in it."""
    free = np.flatnonzero(~fixed)
    dofs = (3 * free[:, None] + np.arange(3)).ravel()
    h = np.empty((dofs.size, dofs.size))
    flat = x.ravel().copy()
    for col, dof in enumerate(dofs):
        flat[dof] += STEP
        up = energy.gradient(flat.reshape(x.shape)).ravel()[dofs]
        flat[dof] -= 2 * STEP
        down = energy.gradient(flat.reshape(x.shape)).ravel()[dofs]
        flat[dof] += STEP
        h[:, col] = (up - down) / (2 * STEP)
    rows = 3 * np.searchsorted(free, nodes)
    return 0.5 * (h + h.T), rows


@pytest.fixture(scope="module")
def probed(prestrained):
    energy, bnd, res = prestrained
    r = np.linalg.norm(res.positions, axis=1)
    nodes = np.flatnonzero(~bnd.fixed & (r < 3.0))[:5]
    dirs = np.random.default_rng(3).standard_normal((nodes.size, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    h, rows = _difference_hessian(energy, res.positions, bnd.fixed, nodes)
    assert np.all(np.linalg.eigvalsh(h) > 0)
    hinv = np.linalg.inv(h)
    dense = np.array([1.0 / (e @ hinv[i:i + 3, i:i + 3] @ e) for i, e in zip(rows, dirs)])
    return energy, bnd, res, nodes, dirs, dense


@pytest.mark.parametrize("method", ["direct", "amg"])
def test_klin_equals_the_dense_inverse_of_a_difference_hessian(probed, method):
    energy, bnd, res, nodes, dirs, dense = probed
    lin = linear_stiffness(energy, res.positions, bnd.fixed, nodes, dirs, method=method, rtol=1e-13)
    assert lin.k == pytest.approx(dense, rel=1e-7)
    assert np.ptp(dense) > 0.05 * dense.mean()       # the probes differ: a constant would not pass


def test_klin_equals_the_response_to_a_small_point_force(probed):
    """u = F H^-1 e to first order in F, so F / (u . e) -> k_lin; with F = 1e-4 k_lin the
    second-order term is 6e-5 relative here (and 6e-4 at F = 1e-3 k_lin: linear in F)."""
    energy, bnd, res, nodes, dirs, _ = probed
    node, e = int(nodes[0]), dirs[0]
    k = float(linear_stiffness(energy, res.positions, bnd.fixed, nodes[:1], dirs[:1]).k[0])
    force = 1e-4 * k
    external = np.zeros_like(res.positions)
    external[node] = force * e
    pushed = minimize(energy, res.positions, bnd.fixed, external=external, rtol=1e-12)
    assert pushed.success, pushed
    u = float((pushed.positions[node] - res.positions[node]) @ e)
    assert force / u == pytest.approx(k, rel=3e-4)
