"""Sparse direct solvers for the lattice probes: factorise the true Hessian once, 400 compliances.

The quantity per probe is ``c = e . H^-1 e`` (``k_lin = 1/c``) on the 3 unknowns of a free node,
``e`` the unit vector towards the centre. Results and setup: docs/benchmarks/direct-solvers.md.

``python docs/benchmarks/direct_solvers.py export [--radius 16] [--out /tmp/hess_R16.npz]``
    in the project's venv: builds the pinned-sphere equilibrium (the convergence study's geometry:
    cell and margin 0.2 R, L_f = 10, mu = 50, 55 %, 400 probes log-uniform in r, seed 0) and saves
    the true Hessian H (CSR, free unknowns), its positive semidefinite part (the AMG-CG
    preconditioner's matrix), the probe unknowns and directions, the free nodes' positions and the
    scene's k_lin.

``python docs/benchmarks/direct_solvers.py measure --npz /tmp/hess_R16.npz --python PY [--python PY2 ...]``
    runs each solver ``--repeats`` times, interleaved (each round runs every solver once), each run
    a fresh process with 1 BLAS/OpenMP thread, in the first ``--python`` that imports it (the
    project's venv for ``pardiso``, ``splu*`` and ``amg``; scratch venvs for the third-party
    libraries). Prints, and writes to ``--json``, the medians of factorise / probes / total seconds
    and peak RSS, and the largest relative difference of ``c`` from ``--reference`` (pardiso).

``python docs/benchmarks/direct_solvers.py inertia --npz /tmp/hess_R8.npz --python PY ...``
    factorises ``H - s I`` with exactly 2 negative eigenvalues: a negative-pivot count, a refusal,
    or nothing?

``python docs/benchmarks/direct_solvers.py one --npz ... --solver NAME`` is one run (JSON on stdout).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
               "NUMEXPR_NUM_THREADS")
SOLVERS = ("pardiso", "mumps", "mumps-inv", "cvxopt", "cvxopt-nd", "cvxopt-last", "cholespy", "qdldl", "splu", "splu-last", "amg")
#: columns per multi-RHS solve call (b and x of 8 bytes each, as lattice.solve.direct does: 256 MiB)
RHS_BYTES = 256 * 2 ** 20


# ----------------------------------------------------------------------------- export
def export(args) -> None:
    from lattice.scenes import pinned_sphere
    from lattice.network import SpringEnergy, contracted_ball

    r = float(args.radius)
    t0 = time.perf_counter()
    sc = pinned_sphere(r, 0.55, cell_radius=0.2 * r, margin=0.2 * r, mu=50.0, fiber_length=10, seed=args.seed,
                       probes=args.probes, probe_spacing="log")
    wall = time.perf_counter() - t0
    if not sc.success:
        raise SystemExit(f"scene did not converge: {sc.message}")
    net, x = sc.network, np.asarray(sc.positions)
    fixed = contracted_ball(net, 0.2 * r, 0.55).fixed
    energy = SpringEnergy(net, "exponential", mu=50.0)
    pattern = energy.pattern(~fixed)
    h = pattern.fill(energy.bond_blocks(x)).tocsr()
    hpsd = pattern.fill(energy.bond_blocks(x, psd=True)).tocsr()
    h.sort_indices()
    hpsd.sort_indices()
    fidx = pattern.free_index[np.asarray(sc.probe_nodes)]
    np.savez(args.out, data=h.data, indices=h.indices, indptr=h.indptr, shape=h.shape,
             psd_data=hpsd.data, psd_indices=hpsd.indices, psd_indptr=hpsd.indptr,
             dofs=3 * fidx, dirs=np.asarray(sc.probe_directions), k_scene=np.asarray(sc.k_lin),
             points=x[np.nonzero(~fixed)[0]],
             meta=json.dumps({"radius": r, "seed": args.seed, "nodes": int(net.n_nodes), "bonds": int(net.n_bonds),
                              "unknowns": int(h.shape[0]), "nnz": int(h.nnz), "probes": int(len(fidx)),
                              "scene_wall_s": round(wall, 1), "probes_method": sc.timings.get("probes_method"),
                              "scene_probes_s": sc.timings.get("probes_s")}))
    print(json.dumps({"out": args.out, "unknowns": int(h.shape[0]), "nnz": int(h.nnz), "probes": int(len(fidx)),
                      "scene_wall_s": round(wall, 1), "timings": sc.timings}, default=str))


# ----------------------------------------------------------------------------- one run
def _load(path):
    import scipy.sparse as sps
    z = np.load(path)
    n = int(z["shape"][0])
    h = sps.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=(n, n))
    hpsd = sps.csr_matrix((z["psd_data"], z["psd_indices"], z["psd_indptr"]), shape=(n, n))
    _load.points = z["points"] if "points" in z.files else None
    return h, hpsd, z["dofs"].astype(np.int64), z["dirs"].astype(float)


def _rhs_blocks(n, dofs, dirs):
    """Right-hand sides b_k = d_k on the 3 unknowns of probe k, in column blocks of <= RHS_BYTES."""
    chunk = max(1, min(len(dofs), RHS_BYTES // (16 * n)))
    for lo in range(0, len(dofs), chunk):
        d, e = dofs[lo:lo + chunk], dirs[lo:lo + chunk]
        b = np.zeros((n, len(d)), order="F")
        for a in range(3):
            b[d + a, np.arange(len(d))] = e[:, a]
        yield slice(lo, lo + len(d)), b


class Solver:
    """factorise(H) -> negative pivot count (or None: no count; a non-PD matrix raises instead);
    compliance(dofs, dirs) -> c."""

    name = ""
    inertia = "none"        # "count": number of negative pivots; "pd-test": fails on a non-PD H; "none"

    def compliance_by_blocks(self, n, dofs, dirs, solve):
        out = np.empty(len(dofs))
        for sl, b in _rhs_blocks(n, dofs, dirs):
            x = solve(b)
            out[sl] = np.einsum("ij,ij->j", b, x)
        return out


class Pardiso(Solver):
    """MKL PARDISO exactly as lattice.solve.direct uses it (LDL^T Bunch-Kaufman, METIS, partial solve)."""

    name, inertia = "pardiso", "count"

    def factorise(self, h, dofs):
        from lattice.solve.direct import factorize
        from nsim_theory.errors import ConvergenceError
        try:
            self.f = factorize(h, backend="pardiso", probe_dofs=(dofs[:, None] + np.arange(3)).ravel())
        except ConvergenceError as exc:
            raise NotPositiveDefinite(str(exc)) from exc
        return self.f.inertia.negative

    def compliance(self, dofs, dirs):
        return self.f.compliance(dofs, dirs)


class Splu(Solver):
    """scipy's SuperLU as lattice.solve.direct's fallback calls it (symmetric mode, diagonal pivots)."""

    name, inertia = "splu", "count"

    def factorise(self, h, dofs):
        import scipy.sparse as sps
        from scipy.sparse.linalg import splu
        self.n = h.shape[0]
        self.lu = splu(sps.csc_matrix(h), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        if not np.array_equal(self.lu.perm_r, self.lu.perm_c):
            raise NotPositiveDefinite("SuperLU left the diagonal")
        return int(np.sum(self.lu.U.diagonal() <= 0))

    def compliance(self, dofs, dirs):
        return self.compliance_by_blocks(self.n, dofs, dirs, self.lu.solve)


class SpluLast(Splu):
    """scipy's SuperLU on ``P H P^T`` (no ordering of its own: ``NATURAL``), ``P`` the geometric nested
    dissection with the probes' unknowns last. Symmetric mode, diagonal pivots: ``L U`` with
    ``U = D L^T``, so U's diagonal gives the inertia; the probes' block of ``H^-1`` is
    ``(L22 U22)^-1`` from the trailing blocks: two dense triangular solves for all probes."""

    name = "splu-last"

    def factorise(self, h, dofs):
        import scipy.sparse as sps
        from scipy.sparse.linalg import splu
        n = self.n = h.shape[0]
        pts = _load.points
        nd = nested_dissection(h, pts) if pts is not None and 3 * len(pts) == n else np.arange(n)
        self.probe = (np.asarray(dofs)[:, None] + np.arange(3)).ravel()
        last = np.zeros(n, dtype=bool)
        last[self.probe] = True
        p = np.concatenate([nd[~last[nd]], self.probe])
        self.lu = splu(sps.csc_matrix(h[p][:, p]), permc_spec="NATURAL", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        if not (np.array_equal(self.lu.perm_r, np.arange(n)) and np.array_equal(self.lu.perm_c, np.arange(n))):
            raise NotPositiveDefinite("SuperLU left the diagonal or reordered")
        return int(np.sum(self.lu.U.diagonal() <= 0))

    def compliance(self, dofs, dirs):
        import scipy.linalg as sla
        n, m = self.n, len(self.probe)
        if not np.array_equal((np.asarray(dofs)[:, None] + np.arange(3)).ravel(), self.probe):
            raise ValueError("splu-last answers the probes it was factorised for")
        l22 = self.lu.L[n - m:, n - m:].toarray()
        u22 = self.lu.U[n - m:, n - m:].toarray()
        e = np.zeros((m, len(dofs)))
        e[np.arange(m), np.repeat(np.arange(len(dofs)), 3)] = np.asarray(dirs).ravel()
        y = sla.solve_triangular(l22, e, lower=True, unit_diagonal=True, check_finite=False)
        x = sla.solve_triangular(u22, y, lower=False, check_finite=False)
        return np.einsum("ij,ij->j", e, x)


class AmgCg(Solver):
    """The project's AMG-CG fallback: one smoothed-aggregation hierarchy of H's PSD part, one CG per probe."""

    name, inertia = "amg", "none"

    def factorise(self, h, dofs, hpsd=None):
        import scipy.sparse as sps
        from lattice.solve.linalg import AMGPreconditioner
        self.h = sps.bsr_matrix(h, blocksize=(3, 3))
        self.prec = AMGPreconditioner(sps.bsr_matrix(hpsd, blocksize=(3, 3)))
        return None

    def compliance(self, dofs, dirs):
        from lattice.solve.linalg import pcg
        out = np.empty(len(dofs))
        self.iterations = 0
        for k, (d, e) in enumerate(zip(dofs, dirs)):
            rhs = np.zeros(self.h.shape[0])
            rhs[d:d + 3] = e
            x, info = pcg(self.h, rhs, self.prec.apply, rtol=1e-10, maxiter=2000)
            if info.status != "converged":
                raise NotPositiveDefinite(f"CG: {info.status} at probe {k}")
            self.iterations += info.iterations
            out[k] = e @ x[d:d + 3]
        return out


class Mumps(Solver):
    """MUMPS through python-mumps (symmetric indefinite, SYM=2); INFOG(12) = negative pivots.
    Probes: one sparse right-hand side per probe (``Context.solve`` of a CSC matrix, ICNTL(20)=1)."""

    name, inertia = "mumps", "count"

    def factorise(self, h, dofs):
        import mumps
        self.ctx = mumps.Context()
        self.ctx.set_matrix(h, symmetric=True)
        self.ctx.analyze(ordering=os.environ.get("BENCH_MUMPS_ORDERING", "auto"))
        self.ctx.factor(reuse_analysis=True)
        self.ordering = str(self.ctx.analysis_stats.ordering)
        return int(self.ctx.mumps_instance.infog[12])

    def compliance(self, dofs, dirs):
        import scipy.sparse as sps
        n, out = self.ctx.n, np.empty(len(dofs))
        chunk = max(1, min(len(dofs), RHS_BYTES // (8 * n)))
        for lo in range(0, len(dofs), chunk):
            d, e = dofs[lo:lo + chunk], dirs[lo:lo + chunk]
            b = sps.csc_matrix((e.ravel(), ((d[:, None] + np.arange(3)).ravel(), np.repeat(np.arange(len(d)), 3))),
                               shape=(n, len(d)))
            x = self.ctx.solve(b)
            out[lo:lo + len(d)] = np.einsum("kj,kj->k", e, x[d[:, None] + np.arange(3), np.arange(len(d))[:, None]])
        return out


class MumpsInverse(Mumps):
    """MUMPS's selected entries of H^-1 (ICNTL(30)=1): the 3x3 diagonal block at every probe node,
    c = e.B.e. python-mumps has no call for it: set through its ``mumps_instance``."""

    name = "mumps-inv"

    def compliance(self, dofs, dirs):
        import scipy.sparse as sps
        from mumps.mumps import _make_sparse_rhs_from_csc
        n, inst = self.ctx.n, self.ctx.mumps_instance
        rows = np.repeat(dofs, 9) + np.tile(np.arange(3), 3 * len(dofs))
        cols = np.repeat((dofs[:, None] + np.arange(3)).ravel(), 3)
        want = sps.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
        want.sort_indices()
        _, col_ptr, row_ind, data = _make_sparse_rhs_from_csc(want, np.float64)
        inst.icntl[30] = 1
        inst.set_dense_rhs(np.zeros((n, 1), order="F"))     # then the sparse pattern: NRHS = N
        inst.set_sparse_rhs(col_ptr, row_ind, data)
        inst.job = 3
        self.ctx.call()
        inst.icntl[30] = 0
        inv = sps.csc_matrix((data, row_ind - 1, col_ptr - 1), shape=(n, n))
        out = np.empty(len(dofs))
        for k, (d, e) in enumerate(zip(dofs, dirs)):
            out[k] = e @ inv[d:d + 3, d:d + 3].toarray() @ e
        return out


class Cholespy(Solver):
    """CHOLMOD (bundled) through cholespy: LL^T, multi-RHS solve; raises on a non-PD matrix."""

    name, inertia = "cholespy", "pd-test"

    def factorise(self, h, dofs):
        import scipy.sparse as sps
        from cholespy import CholeskySolverD, MatrixType
        c = sps.csc_matrix(h)
        c.sort_indices()
        self.n = h.shape[0]
        try:
            self.s = CholeskySolverD(self.n, c.indptr.astype(np.int32), c.indices.astype(np.int32),
                                     c.data.astype(np.float64), MatrixType.CSC)
        except Exception as exc:
            raise NotPositiveDefinite(f"{type(exc).__name__}: {exc}") from exc
        return None

    def compliance(self, dofs, dirs):
        def solve(b):
            b = np.ascontiguousarray(b)
            x = np.empty_like(b)
            self.s.solve(b, x)
            return x
        return self.compliance_by_blocks(self.n, dofs, dirs, solve)


class Cvxopt(Solver):
    """CHOLMOD (supernodal LL^T, bundled with OpenBLAS) through cvxopt.cholmod, its own ordering
    (AMD); ArithmeticError on a non-PD matrix. Probes: c = |L^-1 P^T e|^2 (forward solves only)."""

    name, inertia = "cvxopt", "pd-test"

    def ordering(self, h, dofs):
        return None

    #: CHOLMOD's Common->nmethods: 0 tries a given permutation and AMD (and keeps the better), 1 takes it
    nmethods = 0

    def factorise(self, h, dofs):
        import scipy.sparse as sps
        from cvxopt import cholmod, matrix, spmatrix
        lo = sps.tril(h, format="coo")
        self.a = spmatrix(lo.data, lo.row.astype(int), lo.col.astype(int), size=h.shape)
        self.n = h.shape[0]
        p = self.ordering(h, dofs)
        cholmod.options.update(nmethods=self.nmethods, postorder=self.nmethods == 0)
        self.F = cholmod.symbolic(self.a) if p is None else cholmod.symbolic(self.a, p=matrix(p.astype(int)))
        try:
            cholmod.numeric(self.a, self.F)
        except ArithmeticError as exc:
            raise NotPositiveDefinite(f"ArithmeticError: {exc}") from exc
        return None

    def compliance(self, dofs, dirs):
        from cvxopt import cholmod, matrix
        out = np.empty(len(dofs))
        for sl, b in _rhs_blocks(self.n, dofs, dirs):
            m = matrix(b)
            cholmod.solve(self.F, m, sys=7)         # P b
            cholmod.solve(self.F, m, sys=4)         # L^-1 P b
            y = np.array(m)
            out[sl] = np.einsum("ij,ij->j", y, y)
        return out


class CvxoptND(Cvxopt):
    """As ``cvxopt``, with a geometric nested-dissection ordering of the nodes (:func:`nested_dissection`)
    handed to CHOLMOD's symbolic analysis (which keeps it where it fills less than AMD)."""

    name = "cvxopt-nd"

    def ordering(self, h, dofs):
        pts = _load.points
        return nested_dissection(h, pts) if pts is not None and 3 * len(pts) == h.shape[0] else None


class CvxoptLast(CvxoptND):
    """As ``cvxopt-nd``, with the probes' unknowns numbered last (CHOLMOD told to keep the order:
    nmethods = 1, no postordering). Then ``H^-1`` on the probe unknowns is ``(L22 L22^T)^-1`` with
    ``L22`` the trailing dense block of ``L``: every compliance is ``|L22^-1 e|^2``, one dense
    triangular solve for all probes, no pass over the whole factor."""

    name, nmethods = "cvxopt-last", 1

    def ordering(self, h, dofs):
        nd = super().ordering(h, dofs)
        nd = np.arange(h.shape[0]) if nd is None else nd
        self.probe = (np.asarray(dofs)[:, None] + np.arange(3)).ravel()
        last = np.zeros(h.shape[0], dtype=bool)
        last[self.probe] = True
        return np.concatenate([nd[~last[nd]], self.probe])

    def compliance(self, dofs, dirs):
        import scipy.linalg as sla
        import scipy.sparse as sps
        from cvxopt import cholmod
        n, m = self.n, len(self.probe)
        if not np.array_equal((np.asarray(dofs)[:, None] + np.arange(3)).ravel(), self.probe):
            raise ValueError("cvxopt-last answers the probes it was factorised for")
        colptr, rowind, val = cholmod.getfactor(self.F)[n - m:, n - m:].CCS   # L of P H P^T = L L^T
        l22 = sps.csc_matrix((np.array(val).ravel(), np.array(rowind, dtype=np.int64).ravel(),
                              np.array(colptr, dtype=np.int64).ravel()), shape=(m, m)).toarray()
        e = np.zeros((m, len(dofs)))
        e[np.arange(m), np.repeat(np.arange(len(dofs)), 3)] = np.asarray(dirs).ravel()
        y = sla.solve_triangular(l22, e, lower=True, check_finite=False)
        return np.einsum("ij,ij->j", y, y)


class CvxoptAmdLast(CvxoptLast):
    """As ``cvxopt-last`` without node positions: the AMD ordering of cvxopt.amd, probes moved last.
    Not in the default list: the fill is catastrophic (R = 8, 6222 unknowns: 9 s + 11 s against
    0.2 s + 0.2 s for ``cvxopt-last``), i.e. the probes-last trick needs a nested-dissection order."""

    name = "cvxopt-amd-last"

    def ordering(self, h, dofs):
        import scipy.sparse as sps
        from cvxopt import amd, spmatrix
        lo = sps.tril(h, format="coo")
        amd_p = np.array(amd.order(spmatrix(lo.data, lo.row.astype(int), lo.col.astype(int), size=h.shape)),
                         dtype=np.int64).ravel()
        self.probe = (np.asarray(dofs)[:, None] + np.arange(3)).ravel()
        last = np.zeros(h.shape[0], dtype=bool)
        last[self.probe] = True
        return np.concatenate([amd_p[~last[amd_p]], self.probe])


def nested_dissection(h, points, leaf: int = 32) -> np.ndarray:
    """A fill-reducing dof permutation (3 unknowns per node, kept together) from node positions:
    split a node set at the median of its widest coordinate; the lower side's nodes with a neighbour
    on the upper side are the separator, numbered after both halves; recurse down to ``leaf`` nodes."""
    import scipy.sparse as sps
    n = points.shape[0]
    rows = np.repeat(np.arange(h.shape[0]) // 3, np.diff(h.indptr))
    g = sps.csr_matrix((np.ones(h.nnz, dtype=np.int8), (rows, h.indices // 3)), shape=(n, n))
    out, pos = np.empty(n, dtype=np.int64), n                  # filled from the back
    stack = [np.arange(n)]
    while stack:
        nodes = stack.pop()
        if len(nodes) <= leaf:
            out[pos - len(nodes):pos] = nodes
            pos -= len(nodes)
            continue
        p = points[nodes]
        ax = int(np.argmax(p.max(0) - p.min(0)))
        lower = p[:, ax] <= np.median(p[:, ax])
        upper = np.zeros(n, dtype=np.int8)
        upper[nodes[~lower]] = 1
        low = nodes[lower]
        touches = (g[low] @ upper) > 0
        sep = low[touches]
        out[pos - len(sep):pos] = sep
        pos -= len(sep)
        stack += [low[~touches], nodes[~lower]]
    return (3 * out[:, None] + np.arange(3)).ravel()


class Qdldl(Solver):
    """QDLDL (AMD ordering, up-looking LDL^T without pivoting); D is returned by factors()."""

    name, inertia = "qdldl", "count"

    def factorise(self, h, dofs):
        import scipy.sparse as sps
        import qdldl
        self.n = h.shape[0]
        self.s = qdldl.Solver(sps.csc_matrix(h))
        d = self.s.factors()[1]
        return int(np.sum(d <= 0))

    def compliance(self, dofs, dirs):
        out = np.empty(len(dofs))
        for k, (d, e) in enumerate(zip(dofs, dirs)):
            rhs = np.zeros(self.n)
            rhs[d:d + 3] = e
            out[k] = e @ self.s.solve(rhs)[d:d + 3]
        return out


class NotPositiveDefinite(RuntimeError):
    pass


CLASSES = {c.name: c for c in (Pardiso, Splu, SpluLast, AmgCg, Mumps, MumpsInverse, Cholespy, Cvxopt, CvxoptND, CvxoptLast,
                               CvxoptAmdLast, Qdldl)}
IMPORTS = {"pardiso": "lattice.solve.direct,pypardiso", "splu": "scipy.sparse.linalg", "splu-last": "scipy.sparse.linalg", "amg": "lattice.solve.linalg",
           "mumps": "mumps", "mumps-inv": "mumps", "cholespy": "cholespy", "cvxopt": "cvxopt.cholmod",
           "cvxopt-nd": "cvxopt.cholmod", "cvxopt-last": "cvxopt.cholmod", "cvxopt-amd-last": "cvxopt.cholmod", "qdldl": "qdldl"}


def _warm_matrix():
    """A small SPD matrix (3D grid Laplacian x I_3, shifted) and 5 probe dofs, for a warm-up run."""
    import scipy.sparse as sps
    t = sps.diags([-np.ones(7), 2 * np.ones(8), -np.ones(7)], [-1, 0, 1])
    i = sps.identity(8)
    lap = sps.kron(sps.kron(t, i), i) + sps.kron(sps.kron(i, t), i) + sps.kron(sps.kron(i, i), t)
    w = sps.kron(lap, sps.identity(3)) + 0.1 * sps.identity(3 * 512)
    return sps.csr_matrix(w), 3 * np.arange(5)


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0     # Linux: KiB


def one(args) -> None:
    solver = CLASSES[args.solver]()
    h, hpsd, dofs, dirs = _load(args.npz)
    if args.probes:
        dofs, dirs = dofs[:args.probes], dirs[:args.probes]
    base = _rss_mib()
    out = {"solver": args.solver, "n": h.shape[0], "probes": len(dofs), "rss_loaded_mib": round(base, 1)}
    kw = {"hpsd": hpsd} if args.solver == "amg" else {}
    import importlib                   # load the libraries (MKL, OpenBLAS) before the clock starts
    for mod in IMPORTS[args.solver].split(","):
        importlib.import_module(mod)
    w, wd = _warm_matrix()              # and run each solver once on a small matrix (MKL's first call: ~1 s)
    CLASSES[args.solver]().factorise(w, wd, **({"hpsd": w} if args.solver == "amg" else {}))
    if args.shift is not None:      # the inertia test: factorise H - s I
        import scipy.sparse as sps
        t0 = time.perf_counter()
        try:
            neg = solver.factorise(h - args.shift * sps.identity(h.shape[0], format="csr"), dofs, **kw)
            if args.solver == "amg":
                solver.compliance(dofs, dirs)
                verdict = f"not detected: CG converged on {len(dofs)} probes"
            else:
                verdict = f"negative pivots: {neg}" if neg is not None else "factorised without error"
        except NotPositiveDefinite as exc:
            verdict = f"refused: {str(exc)[:160]}"
        except Exception as exc:
            verdict = f"error {type(exc).__name__}: {str(exc)[:160]}"
        out.update(shift=args.shift, verdict=verdict, seconds=round(time.perf_counter() - t0, 2))
        print(json.dumps(out))
        return
    t0 = time.perf_counter()
    neg = solver.factorise(h, dofs, **kw)
    t1 = time.perf_counter()
    c = solver.compliance(dofs, dirs)
    t2 = time.perf_counter()
    if args.save:
        np.save(args.save, c)
    out.update(factorise_s=round(t1 - t0, 3), probes_s=round(t2 - t1, 3), total_s=round(t2 - t0, 3),
               negative_pivots=neg, rss_peak_mib=round(_rss_mib(), 1),
               iterations=getattr(solver, "iterations", None), ordering=getattr(solver, "ordering", None)
               if isinstance(getattr(solver, "ordering", None), str) else None)
    print(json.dumps(out))


def inertia(args) -> None:
    """Factorise ``H - s I`` with ``s`` midway between the 2nd and 3rd smallest eigenvalues of H (so
    exactly 2 are negative) by every solver: does it report 2 negative pivots, refuse, or go on?"""
    import scipy.sparse as sps
    from scipy.sparse.linalg import eigsh
    h = _load(args.npz)[0]
    lam = np.sort(eigsh(sps.csc_matrix(h), k=3, sigma=0, which="LM", return_eigenvectors=False))
    shift = 0.5 * (lam[1] + lam[2])
    pythons = args.python or [sys.executable]
    rows = {"npz": args.npz, "n": h.shape[0], "smallest_eigenvalues": lam.tolist(), "shift": shift,
            "expected_negative": 2, "solvers": {}}
    for s in (args.solvers.split(",") if args.solvers else SOLVERS):
        py = _interpreter(s, pythons)
        rows["solvers"][s] = _run(py, args, s, ["--shift", repr(float(shift)), "--probes", "20"]) if py else \
            {"error": "not importable"}
        print(json.dumps(rows["solvers"][s]), file=sys.stderr, flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    print(json.dumps(rows, indent=1))


# ----------------------------------------------------------------------------- measure
def _env() -> dict:
    env = dict(os.environ)
    for v in THREAD_VARS:
        env[v] = "1"
    env.setdefault("MKL_CBWR", "AUTO,STRICT")
    return env


def _interpreter(solver: str, pythons: list[str]) -> str | None:
    for py in pythons:
        code = "import importlib; [importlib.import_module(m) for m in %r.split(',')]" % IMPORTS[solver]
        if subprocess.run([py, "-c", code], capture_output=True, env=_env()).returncode == 0:
            return py
    return None


def _run(py, args, solver, extra=()):
    cmd = [py, os.path.abspath(__file__), "one", "--npz", args.npz, "--solver", solver, *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=args.timeout)
    if p.returncode != 0:
        return {"solver": solver, "error": (p.stderr.strip().splitlines() or ["?"])[-1][:300]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def measure(args) -> None:
    pythons = args.python or [sys.executable]
    solvers = args.solvers.split(",") if args.solvers else list(SOLVERS)
    where = {s: _interpreter(s, pythons) for s in solvers}
    runs: dict[str, list] = {s: [] for s in solvers}
    tmp = tempfile.mkdtemp(prefix="direct_solvers_")
    load = {"before": os.getloadavg()}
    for rep in range(args.repeats):
        for s in solvers:
            if where[s] is None:
                continue
            res = _run(where[s], args, s, ["--save", os.path.join(tmp, f"{s}_{rep}.npy"),
                                            "--probes", str(args.probes)])
            print(json.dumps(res), file=sys.stderr, flush=True)
            runs[s].append(res)
    load["after"] = os.getloadavg()
    ref_path = os.path.join(tmp, f"{args.reference}_0.npy")
    ref = np.load(ref_path) if os.path.exists(ref_path) else None
    table = {}
    for s in solvers:
        ok = [r for r in runs[s] if "error" not in r]
        row = {"python": where[s], "runs": len(ok)}
        if where[s] is None:
            row["error"] = "not importable in any --python"
        elif not ok:
            row["error"] = runs[s][0]["error"] if runs[s] else "no run"
        else:
            for key in ("factorise_s", "probes_s", "total_s", "rss_peak_mib", "rss_loaded_mib"):
                row[key] = statistics.median(r[key] for r in ok)
            row["all_total_s"] = [r["total_s"] for r in ok]
            row["negative_pivots"] = ok[0]["negative_pivots"]
            row["iterations"] = ok[0].get("iterations")
            row["ordering"] = ok[0].get("ordering")
            if ref is not None:
                c = np.load(os.path.join(tmp, f"{s}_0.npy"))
                row["max_rel_diff"] = float(np.max(np.abs(c - ref) / np.abs(ref)))
        table[s] = row
    with np.load(args.npz) as z:
        meta = json.loads(str(z["meta"]))
    result = {"npz": args.npz, "meta": meta, "repeats": args.repeats, "threads": 1, "reference": args.reference,
              "loadavg": load, "date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(), "solvers": table}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=1)
    print(json.dumps(result, indent=1))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export")
    e.add_argument("--radius", type=float, default=16.0)
    e.add_argument("--probes", type=int, default=400)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", default="/tmp/hess_R16.npz")
    m = sub.add_parser("measure")
    m.add_argument("--npz", default="/tmp/hess_R16.npz")
    m.add_argument("--python", action="append", help="interpreters to try, in order (default: this one)")
    m.add_argument("--solvers", default="")
    m.add_argument("--repeats", type=int, default=3)
    m.add_argument("--reference", default="pardiso")
    m.add_argument("--probes", type=int, default=0, help="the first N probes only (0: all)")
    m.add_argument("--timeout", type=float, default=3600)
    m.add_argument("--json", default="")
    i = sub.add_parser("inertia")
    i.add_argument("--npz", default="/tmp/hess_R8.npz")
    i.add_argument("--python", action="append")
    i.add_argument("--solvers", default="")
    i.add_argument("--timeout", type=float, default=3600)
    i.add_argument("--json", default="")
    o = sub.add_parser("one")
    o.add_argument("--npz", required=True)
    o.add_argument("--solver", required=True, choices=sorted(CLASSES))
    o.add_argument("--save", default="")
    o.add_argument("--probes", type=int, default=0)
    o.add_argument("--shift", type=float, default=None)
    args = p.parse_args()
    {"export": export, "measure": measure, "one": one, "inertia": inertia}[args.cmd](args)


if __name__ == "__main__":
    main()
