"""The solver's speed paths give the same answers as the plain ones.

* multicolour block Gauss-Seidel: a valid colouring, a symmetric positive preconditioner;
* AMG refresh: re-targeting a hierarchy to a new matrix equals a rebuild of its coarse levels
  and restores the CG counts of a fresh hierarchy;
* the one-gather Hessian fill equals a plain scatter assembly;
* ``minimize`` with and without refresh reaches the same equilibrium.
"""

import numpy as np
import pytest
import scipy.sparse as sps

from lattice.network.boundaries import fixed_shell, prestrain_111
from lattice.network.energy import SpringEnergy
from lattice.network.geometry import fcc_sphere
from lattice.solve.linalg import AMGPreconditioner, MulticolorGS, greedy_colors, pcg
from lattice.solve.newton import minimize


@pytest.fixture(scope="module")
def system():
    net = fcc_sphere(5.5, fiber_length=6, seed=3)
    energy = SpringEnergy(net, "exponential", mu=50.0)
    bnd = fixed_shell(net, prestrain_111(0.08))
    free = ~bnd.fixed
    pattern = energy.pattern(free)
    h_affine = pattern.fill(energy.bond_blocks(bnd.positions, psd=True))
    res = minimize(energy, bnd.positions, bnd.fixed)
    assert res.success
    h_eq = pattern.fill(energy.bond_blocks(np.asarray(res.positions), psd=True))
    return energy, bnd, pattern, h_affine, h_eq, res


def test_greedy_colors_is_a_colouring(system):
    *_, h, _ = system
    color = greedy_colors(h.indptr, h.indices)
    rows = np.repeat(np.arange(len(h.indptr) - 1), np.diff(h.indptr))
    off = rows != h.indices
    assert np.all(color >= 0)
    assert np.all(color[rows[off]] != color[h.indices[off]])
    assert color.max() + 1 <= 16


def test_multicolor_sweep_is_block_gauss_seidel(system):
    # a forward colour sweep equals lexicographic block GS on the colour-permuted matrix
    *_, h, _ = system
    mc = MulticolorGS(h)
    b = np.random.default_rng(0).standard_normal(h.shape[0])
    x = np.zeros_like(b)
    mc.forward(x, b, x_is_zero=True)
    dense = h.toarray()
    order = np.concatenate([p["dofs"] for p in mc.parts])
    a = dense[np.ix_(order, order)]
    lower = np.tril(a)
    # block lower triangle: add the strictly-upper parts of the 3x3 diagonal blocks
    for k in range(0, len(order), 3):
        lower[k:k + 3, k:k + 3] = a[k:k + 3, k:k + 3]
    expect = np.linalg.solve(lower, b[order])
    assert np.allclose(x[order], expect, rtol=1e-10, atol=1e-12 * np.abs(expect).max())


@pytest.mark.parametrize("multicolor", [False, True])
def test_vcycle_symmetric_positive(system, multicolor):
    *_, h, _ = system
    prec = AMGPreconditioner(h, multicolor=multicolor)
    rng = np.random.default_rng(1)
    u, v = rng.standard_normal((2, h.shape[0]))
    mu, mv = prec.apply(u), prec.apply(v)
    assert abs(u @ mv - v @ mu) <= 1e-10 * abs(u @ mv) + 1e-12
    assert u @ mu > 0 and v @ mv > 0


def test_refresh_equals_rebuilt_coarse_levels(system):
    _, _, _, h_affine, h_eq, _ = system
    prec = AMGPreconditioner(h_eq)
    r = np.random.default_rng(2).standard_normal(h_eq.shape[0])
    before = prec.apply(r)
    prec.refresh(h_eq)                     # same matrix: same operator
    assert np.allclose(prec.apply(r), before, rtol=1e-9, atol=1e-12 * np.abs(before).max())
    # a hierarchy built for the affine start, refreshed to the equilibrium Hessian
    stale = AMGPreconditioner(h_affine)
    _, info_stale = pcg(h_eq, r, stale.apply, rtol=1e-8, maxiter=500)
    stale.refresh(h_eq)
    _, info_ref = pcg(h_eq, r, stale.apply, rtol=1e-8, maxiter=500)
    _, info_fresh = pcg(h_eq, r, AMGPreconditioner(h_eq).apply, rtol=1e-8, maxiter=500)
    assert info_ref.status == info_fresh.status == "converged"
    assert info_ref.iterations <= 1.5 * info_fresh.iterations + 2
    assert info_ref.iterations <= info_stale.iterations
    with pytest.raises(ValueError):
        stale.refresh(sps.identity(9, format="csr"))


def test_fill_equals_scatter_assembly(system):
    energy, bnd, pattern, *_ = system
    rng = np.random.default_rng(4)
    x = bnd.positions + 0.01 * rng.standard_normal(bnd.positions.shape)
    blocks = energy.bond_blocks(x)
    h = pattern.fill(blocks).toarray()
    n = energy.n_nodes
    bi, bj = energy.network.bonds[:, 0], energy.network.bonds[:, 1]
    rows, cols, vals = [], [], []
    for a, b, s in ((bi, bi, 1.0), (bj, bj, 1.0), (bi, bj, -1.0), (bj, bi, -1.0)):
        rows.append((3 * a[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2).ravel())
        cols.append((3 * b[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1).ravel())
        vals.append((s * blocks).ravel())
    full = sps.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(3 * n, 3 * n)).tocsr()
    dofs = (3 * np.flatnonzero(~bnd.fixed)[:, None] + np.arange(3)).ravel()
    assert np.allclose(h, full[dofs][:, dofs].toarray(), rtol=1e-13, atol=1e-12)


def test_minimize_same_equilibrium_with_and_without_refresh(system):
    energy, bnd, _, _, _, res = system
    plain = minimize(energy, bnd.positions, bnd.fixed, amg_refresh=False)
    assert plain.success and res.success
    assert res.max_residual <= res.tolerance
    assert abs(plain.energy - res.energy) <= 1e-10 * abs(res.energy)
    assert np.max(np.abs(np.asarray(plain.positions) - np.asarray(res.positions))) < 1e-6
    assert res.timings["amg_refresh"] >= 0.0
