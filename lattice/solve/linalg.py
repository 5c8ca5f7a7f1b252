"""Linear solves for Newton steps and probes: AMG-preconditioned CG, optional CHOLMOD.

The conjugate-gradient loop is written out here (instead of ``scipy.sparse.linalg.cg``)
because a Newton step on the *true* Hessian must notice negative curvature and stop
(Steihaug truncation), which scipy's ``cg`` cannot report. The preconditioner is a
pyamg smoothed-aggregation hierarchy applied as one V-cycle; the cycle is run here from
``ml.levels`` rather than through ``ml.aspreconditioner()``, whose convergence
bookkeeping (a BLAS norm per call) costs more than the cycle itself on a loaded
machine. Inner products use numpy reductions, not BLAS, for the same reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyamg
import scipy.sparse as sps
import scipy.sparse.linalg as spla

__all__ = ["AMGPreconditioner", "CGInfo", "pcg", "TrustRegionStep", "steihaug", "rigid_body_modes",
           "cholmod_available", "greedy_colors", "MulticolorGS"]

def _dot(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.multiply(a, b).sum())


def rigid_body_modes(points: np.ndarray) -> np.ndarray:
    """The six rigid-body modes (3 translations, 3 rotations) of ``points`` as columns,
    node-major DOF order: the near-null space smoothed aggregation should preserve."""
    n = len(points)
    c = points - points.mean(axis=0)
    b = np.zeros((3 * n, 6))
    for k in range(3):
        b[k::3, k] = 1.0
    x, y, z = c[:, 0], c[:, 1], c[:, 2]
    b[0::3, 3], b[1::3, 3] = -y, x
    b[1::3, 4], b[2::3, 4] = -z, y
    b[0::3, 5], b[2::3, 5] = z, -x
    return b


def greedy_colors(indptr: np.ndarray, indices: np.ndarray, seed: int = 0) -> np.ndarray:
    """A distance-1 colouring of a symmetric sparsity graph (rows ``indptr``/``indices``),
    vectorised Jones-Plassmann: in each round the uncoloured rows whose random priority beats
    every uncoloured neighbour take the smallest colour none of their neighbours has; each
    round only visits the rows still uncoloured. (An FCC nearest-neighbour graph gets ~9.)"""
    n = len(indptr) - 1
    rows = np.repeat(np.arange(n), np.diff(indptr))
    off = indices != rows
    rows, cols = rows[off], np.asarray(indices[off], dtype=np.int64)
    deg = np.bincount(rows, minlength=n)
    ptr = np.concatenate([[0], np.cumsum(deg)])
    prio = np.random.default_rng(seed).permutation(n).astype(np.int64)
    color = np.full(n, -1, dtype=np.int64)
    act = np.arange(n)
    one = np.int64(1)
    while act.size:
        lens = deg[act]
        total = int(lens.sum())
        if total == 0:
            color[act] = 0
            break
        first = np.concatenate([[0], np.cumsum(lens)[:-1]])
        nb = cols[np.repeat(ptr[act] - first, lens) + np.arange(total)]
        has = lens > 0
        cnb = color[nb]
        w = np.where(cnb < 0, prio[nb], -1)
        nbmax = np.full(len(act), -1, dtype=np.int64)
        nbmax[has] = np.maximum.reduceat(w, first[has])
        pick = prio[act] > nbmax
        used = np.where(cnb >= 0, np.left_shift(one, np.maximum(cnb, 0)), 0)
        mask = np.zeros(len(act), dtype=np.int64)
        mask[has] = np.bitwise_or.reduceat(used, first[has])
        free_bit = (~mask & (mask + 1))[pick]
        color[act[pick]] = np.log2(free_bit.astype(np.float64)).astype(np.int64)
        act = act[~pick]
    return color


def _block_diag_inverse(a: sps.bsr_matrix) -> np.ndarray:
    """Inverses of the diagonal blocks of a square BSR matrix (singular blocks: pseudo-inverse)."""
    nb = a.shape[0] // a.blocksize[0]
    rows = np.repeat(np.arange(nb), np.diff(a.indptr))
    pos = np.flatnonzero(a.indices == rows)
    diag = np.zeros((nb,) + a.blocksize)
    diag[rows[pos]] = a.data[pos]
    try:
        return np.linalg.inv(diag)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(diag)


class MulticolorGS:
    """Block Gauss-Seidel on a 3x3-block BSR matrix, one colour of rows at a time.

    Rows of one colour are not coupled to each other, so updating a colour at once is
    exact block Gauss-Seidel in the colour-major order; each colour update is one BSR
    mat-vec of its rows (vectorised) instead of pyamg's row-by-row loop, a cheaper
    sweep. Colours in order (forward) before and in reverse order
    (backward) after the coarse correction keep the V-cycle symmetric.
    """

    def __init__(self, a: sps.bsr_matrix) -> None:
        bs = a.blocksize[0]
        self.bs = bs
        self.indptr = a.indptr.copy()
        self.indices = a.indices.copy()
        self.shape = a.shape
        color = greedy_colors(a.indptr, a.indices)
        self.parts = []
        for c in range(int(color.max()) + 1):
            brows = np.flatnonzero(color == c)
            lens = a.indptr[brows + 1] - a.indptr[brows]
            # block positions of these rows in a.data, row after row
            first = np.concatenate([[0], np.cumsum(lens)[:-1]])
            bidx = np.repeat(a.indptr[brows] - first, lens) + np.arange(int(lens.sum()))
            ptr = np.concatenate([[0], np.cumsum(lens)]).astype(a.indptr.dtype)
            dofs = (bs * brows[:, None] + np.arange(bs)).ravel()
            self.parts.append({"brows": brows, "bidx": bidx, "ptr": ptr, "ind": a.indices[bidx], "dofs": dofs})
        self.n_colors = len(self.parts)
        self.set_values(a)

    def matches(self, a: sps.bsr_matrix) -> bool:
        return (a.shape == self.shape and a.blocksize[0] == self.bs and len(a.indices) == len(self.indices)
                and (a.indices is self.indices or np.array_equal(a.indices, self.indices))
                and np.array_equal(a.indptr, self.indptr))

    def set_values(self, a: sps.bsr_matrix) -> None:
        dinv = _block_diag_inverse(a)
        dtype = a.dtype
        for part in self.parts:
            part["mat"] = sps.bsr_matrix((a.data[part["bidx"]], part["ind"], part["ptr"]),
                                         shape=(self.bs * len(part["brows"]), self.shape[1]),
                                         blocksize=a.blocksize)
            part["dinv"] = dinv[part["brows"]].astype(dtype, copy=False)

    def _update(self, part, x: np.ndarray, b: np.ndarray, zero: bool) -> None:
        dofs = part["dofs"]
        r = b[dofs] if zero else b[dofs] - part["mat"] @ x
        x[dofs] += np.einsum("nij,nj->ni", part["dinv"], r.reshape(-1, self.bs)).ravel()

    def forward(self, x: np.ndarray, b: np.ndarray, x_is_zero: bool = False) -> None:
        for k, part in enumerate(self.parts):
            self._update(part, x, b, x_is_zero and k == 0)

    def backward(self, x: np.ndarray, b: np.ndarray) -> None:
        for part in reversed(self.parts):
            self._update(part, x, b, False)


#: pyamg setup options: no candidate improvement (4 symmetric GS sweeps on B) and a local
#: (row-sum) bound instead of an Arnoldi estimate of rho(D^-1 A) for the prolongator smoother:
#: a cheaper setup for the same CG iteration counts.
_SETUP_OPTIONS: dict = {"improve_candidates": None,
                        "smooth": ("jacobi", {"omega": 4.0 / 3.0, "weighting": "local"})}


class AMGPreconditioner:
    """One smoothed-aggregation V-cycle as an approximate inverse of an SPD matrix.

    Build once (the expensive part: strength, aggregation, prolongator smoothing) and apply
    to many right-hand sides. When the matrix changes (the next Newton step), :meth:`refresh`
    keeps the prolongators and recomputes the Galerkin coarse operators, smoothers and the
    coarse factorisation for the new matrix: a few times cheaper than a new setup, and CG
    with a hierarchy built for an old Hessian needs several times the iterations.

    The finest level is smoothed by multicolour block Gauss-Seidel (:class:`MulticolorGS`)
    for 3x3-block BSR input; coarser levels by pyamg's block Gauss-Seidel.
    """

    def __init__(self, matrix: sps.spmatrix, points: np.ndarray | None = None, *,
                 max_coarse: int = 500, multicolor: bool = True) -> None:
        a = matrix.tocsr() if not sps.isspmatrix_bsr(matrix) else matrix
        kwargs = {}
        if points is not None:
            kwargs["B"] = rigid_body_modes(points)
        bsr = sps.isspmatrix_bsr(a)
        # forward Gauss-Seidel before, backward after: a symmetric cycle at half the cost
        # of pyamg's default symmetric sweeps
        self._pre = ("block_gauss_seidel", {"sweep": "forward"}) if bsr else ("gauss_seidel", {"sweep": "forward"})
        self._post = ("block_gauss_seidel", {"sweep": "backward"}) if bsr else ("gauss_seidel", {"sweep": "backward"})
        # sparse LU on the coarsest level: pyamg's default dense pinv (an SVD) costs seconds
        # when stiffness contrasts of 1e6 stall the aggregation at a few thousand unknowns
        kwargs.update(_SETUP_OPTIONS)
        self.ml = pyamg.smoothed_aggregation_solver(a, max_coarse=max_coarse, presmoother=self._pre,
                                                    postsmoother=self._post, coarse_solver="splu", **kwargs)
        self.levels = self.ml.levels
        self.shape = matrix.shape
        self.refreshes = 0
        #: CG iterations of the first solve with this hierarchy fresh (set by minimize's
        #: "on-growth" refresh rule, which judges a handed-on hierarchy against it)
        self.cg_fresh: int | None = None
        self._fine = None
        if multicolor and bsr and len(self.levels) > 1 and a.blocksize == (3, 3):
            self._fine = MulticolorGS(a)
        self._factor_coarse()

    def _factor_coarse(self) -> None:
        ac = self.levels[-1].A
        try:
            lu = spla.splu(sps.csc_matrix(ac))
            self._coarse = lu.solve
        except RuntimeError:        # singular coarse matrix: dense pseudo-inverse
            pinv = np.linalg.pinv(ac.toarray())
            self._coarse = lambda rhs: pinv @ rhs

    def refresh(self, matrix: sps.spmatrix) -> None:
        """Re-target the hierarchy to ``matrix`` (same sparsity pattern and size as the one
        it was built for): Galerkin coarse operators ``R A P``, smoothers, coarse LU."""
        if matrix.shape != self.shape:
            raise ValueError(f"refresh needs a {self.shape} matrix, got {matrix.shape}")
        a = matrix.tocsr() if not sps.isspmatrix_bsr(matrix) else matrix
        levels = self.levels
        levels[0].A = a
        for i in range(len(levels) - 1):
            lv = levels[i]
            coarse = lv.R @ (lv.A @ lv.P)
            if sps.isspmatrix_bsr(levels[i + 1].A) or sps.issparse(levels[i + 1].A) and levels[i + 1].A.format == "bsr":
                coarse = sps.bsr_matrix(coarse, blocksize=levels[i + 1].A.blocksize)
            else:
                coarse = sps.csr_matrix(coarse)
            levels[i + 1].A = coarse
        for i in range(len(levels) - 1):
            lv = levels[i]
            if i == 0 and self._fine is not None:
                if self._fine.matches(a):
                    self._fine.set_values(a)
                else:
                    self._fine = MulticolorGS(a)
                continue
            lv.presmoother = _setup_smoother(lv, self._pre)
            lv.postsmoother = _setup_smoother(lv, self._post)
        self._factor_coarse()
        self.refreshes += 1

    def apply(self, r: np.ndarray) -> np.ndarray:
        if len(self.levels) == 1:   # small enough for the coarse (direct) solver alone
            return np.asarray(self._coarse(r)).ravel()
        x = np.zeros_like(r)
        self._cycle(0, x, r)
        return x

    def _cycle(self, lvl: int, x: np.ndarray, b: np.ndarray) -> None:
        level = self.levels[lvl]
        a = level.A
        fine = self._fine if lvl == 0 else None
        if fine is not None:
            fine.forward(x, b, x_is_zero=True)
        else:
            level.presmoother(a, x, b)
        coarse_b = level.R @ (b - a @ x)
        if lvl == len(self.levels) - 2:
            coarse_x = np.asarray(self._coarse(coarse_b)).ravel()
        else:
            coarse_x = np.zeros_like(coarse_b)
            self._cycle(lvl + 1, coarse_x, coarse_b)
        x += level.P @ coarse_x
        if fine is not None:
            fine.backward(x, b)
        else:
            level.postsmoother(a, x, b)


def _setup_smoother(level, spec):
    from pyamg.relaxation import smoothing
    name, opts = spec
    return getattr(smoothing, f"setup_{name}")(level, **opts)


@dataclass(frozen=True)
class CGInfo:
    """How a CG solve ended: ``converged``, ``maxiter`` or ``negative_curvature``."""

    status: str
    iterations: int
    relative_residual: float


def pcg(a: sps.spmatrix, b: np.ndarray, precondition=None, *, rtol: float = 1e-6,
        maxiter: int = 500, stop_on_negative_curvature: bool = True) -> tuple[np.ndarray, CGInfo]:
    """Preconditioned CG for ``a x = b`` from ``x = 0``.

    With ``stop_on_negative_curvature`` the loop returns the current iterate as soon as a
    search direction ``p`` has ``p.a.p <= 0`` (the iterate so far is still a descent
    direction for the quadratic model), with status ``negative_curvature``. A preconditioned
    residual with ``r.z <= 0`` (or not finite: a preconditioner that is not positive definite on
    ``r``) ends the solve with status ``breakdown`` and the iterate so far.
    """
    x = np.zeros_like(b)
    r = b.copy()
    bnorm = np.sqrt(_dot(b, b))
    if bnorm == 0.0:
        return x, CGInfo("converged", 0, 0.0)
    z = precondition(r) if precondition is not None else r.copy()
    p = z.copy()
    rz = _dot(r, z)
    if not (rz > 0.0 and np.isfinite(rz)):
        return x, CGInfo("breakdown", 0, 1.0)
    target = rtol * bnorm
    rnorm = bnorm
    for k in range(1, maxiter + 1):
        ap = a @ p
        curv = _dot(p, ap)
        if curv <= 0.0 or not np.isfinite(curv):
            if stop_on_negative_curvature:
                return x, CGInfo("negative_curvature", k - 1, rnorm / bnorm)
            return x, CGInfo("breakdown", k - 1, rnorm / bnorm)
        alpha = rz / curv
        x += alpha * p
        r -= alpha * ap
        rnorm = np.sqrt(_dot(r, r))
        if rnorm <= target:
            return x, CGInfo("converged", k, rnorm / bnorm)
        z = precondition(r) if precondition is not None else r
        rz_new = _dot(r, z)
        if not (rz_new > 0.0 and np.isfinite(rz_new)):
            return x, CGInfo("breakdown", k, rnorm / bnorm)
        p *= rz_new / rz
        p += z
        rz = rz_new
    return x, CGInfo("maxiter", maxiter, rnorm / bnorm)


@dataclass(frozen=True)
class TrustRegionStep:
    """How a :func:`steihaug` solve ended.

    ``status``: ``converged`` (interior Newton step to ``rtol``), ``boundary`` (CG reached the
    trust radius), ``negative_curvature`` (a direction of negative curvature followed to the
    trust radius) or ``maxiter``. ``norm`` is the step's length in the preconditioner norm,
    ``radius`` the trust radius used (finite even when ``inf`` was asked for and negative
    curvature forced one).
    """

    status: str
    iterations: int
    relative_residual: float
    norm: float
    radius: float


def steihaug(a: sps.spmatrix, b: np.ndarray, precondition, radius: float, *, rtol: float = 1e-6,
             maxiter: int = 500) -> tuple[np.ndarray, TrustRegionStep]:
    """Steihaug-Toint truncated CG: approximately minimise ``q(s) = -b.s + s.a.s / 2`` over
    ``||s||_M <= radius`` for a symmetric, possibly indefinite ``a``.

    ``precondition(r)`` applies ``M^-1`` (symmetric positive definite); the trust region is
    measured in the ``M`` norm, whose lengths follow from CG's own scalars (Conn, Gould &
    Toint, *Trust-Region Methods*, §7.5), so no product with ``M`` is formed. On negative
    curvature the current direction is followed to the boundary; with ``radius = inf`` the
    boundary is put at the larger of the current step's norm and the preconditioned
    gradient's, so the step stays a finite descent step. A preconditioner found not positive
    definite (``r.M^-1 r <= 0``) at the start raises ``ValueError``: the region's norm would be
    meaningless. Found later (rounding in a nearly singular PSD Hessian: floppy nodes held by
    slack bonds), the iterate reached so far -- inside the region, in a norm that was still
    positive -- is returned with status ``"breakdown"``.
    """
    x = np.zeros_like(b)
    r = b.copy()
    bnorm = np.sqrt(_dot(b, b))
    if bnorm == 0.0:
        return x, TrustRegionStep("converged", 0, 0.0, 0.0, radius)
    z = precondition(r) if precondition is not None else r.copy()
    p = z.copy()
    rz = _dot(r, z)
    if not rz > 0:
        raise ValueError("the preconditioner is not positive definite (r.M^-1 r <= 0)")
    xx, xp, pp = 0.0, 0.0, rz           # ||x||_M^2, <x, p>_M, ||p||_M^2
    target = rtol * bnorm
    rnorm = bnorm

    def to_boundary(status, k, delta):
        tau = (-xp + np.sqrt(max(xp * xp + pp * (delta * delta - xx), 0.0))) / pp
        return x + tau * p, TrustRegionStep(status, k, rnorm / bnorm, float(delta), float(delta))

    for k in range(1, maxiter + 1):
        ap = a @ p
        curv = _dot(p, ap)
        if curv <= 0.0 or not np.isfinite(curv):
            delta = radius if np.isfinite(radius) else max(np.sqrt(xx), np.sqrt(rz))
            return to_boundary("negative_curvature", k - 1, delta)
        alpha = rz / curv
        xx_new = xx + 2.0 * alpha * xp + alpha * alpha * pp
        if not xx_new >= 0:
            if k > 1:
                return x, TrustRegionStep("breakdown", k - 1, rnorm / bnorm, float(np.sqrt(xx)), radius)
            raise ValueError("the preconditioner is not positive definite (negative M-norm)")
        if xx_new >= radius * radius:
            return to_boundary("boundary", k, radius)
        x += alpha * p
        r -= alpha * ap
        xx, xp = xx_new, xp + alpha * pp
        rnorm = np.sqrt(_dot(r, r))
        if rnorm <= target:
            return x, TrustRegionStep("converged", k, rnorm / bnorm, float(np.sqrt(xx)), radius)
        z = precondition(r) if precondition is not None else r
        rz_new = _dot(r, z)
        if not rz_new > 0:
            return x, TrustRegionStep("breakdown", k, rnorm / bnorm, float(np.sqrt(xx)), radius)
        beta = rz_new / rz
        p *= beta
        p += z
        xp *= beta
        pp = rz_new + beta * beta * pp
        rz = rz_new
    return x, TrustRegionStep("maxiter", maxiter, rnorm / bnorm, float(np.sqrt(xx)), radius)


def cholmod_available() -> bool:
    """Whether scikit-sparse's CHOLMOD can be imported (an optional accelerator)."""
    try:
        import sksparse.cholmod  # noqa: F401
    except Exception:
        return False
    return True
