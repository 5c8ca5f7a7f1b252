"""One sparse factorisation of the true Hessian for many probes.

A probe needs ``c = e . H^-1 e`` (``k = 1/c``). With ``H = P L D L^T P^T`` factorised once, every
probe is a right-hand side of the same triangular solves, and the inertia of ``D`` (Sylvester's
law) says whether ``H`` is positive definite, i.e. whether the configuration is a stable minimum.

Backends (chosen by measurement, docs/lattice.md):

* ``"pardiso"`` (Intel MKL PARDISO through ``pypardiso``): symmetric indefinite LDL^T
  (Bunch-Kaufman, METIS ordering) reports the inertia at no cost; its *partial solve* for sparse
  right-hand sides (``iparm(31)``: only the probe components of ``b`` and ``x`` are non-zero or
  wanted) computes hundreds of compliances for a fraction of the cost of full solves, or of
  forward + diagonal solves (``c = y . D^-1 y``, ``y = L^-1 P^T e``). Its analysis phase reports
  the memory the factorisation will take, checked before factorising.
* ``"splu"`` (scipy's SuperLU, always installed): in symmetric mode with diagonal pivots the
  ``U`` diagonal is ``D`` of ``LDL^T``, so its signs give the inertia too; more fill than a
  Cholesky ordering and no multi-RHS sparse solve: the fallback for small systems.
* Not used: CHOLMOD through ``cholespy`` factorises an order of magnitude slower than PARDISO and
  reports no inertia; scikit-sparse's CHOLMOD has no wheel (it needs SuiteSparse from the
  system) and MUMPS only an old one.

Errors: a Hessian that is not positive definite raises :class:`ConvergenceError`, as
:func:`lattice.measure.linear_stiffness` does by CG; a backend that is not installed or whose
factorisation would not fit in memory raises :class:`DirectSolveUnavailable`, which the probes
catch to fall back to AMG-CG.
"""

from __future__ import annotations

import functools
import os
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps
from scipy.sparse.linalg import splu

from .._lib.memory import available_memory, gib
from nsim_theory.errors import ConvergenceError, DomainError, NsimError

__all__ = ["DirectSolveUnavailable", "Factorization", "FactorizationPreconditioner", "factorize",
           "backends", "available_memory", "Inertia"]

#: right-hand sides of at most this many bytes (b and x together) go to one solve call
_RHS_BYTES = 256 * 2 ** 20
#: the factorisation may use at most this fraction of the available memory
_MEMORY_FRACTION = 0.7


class DirectSolveUnavailable(NsimError, RuntimeError):
    """The direct solver cannot run here: backend not installed, or its fill would not fit."""


#: MKL's conditional numerical reproducibility: without it PARDISO's last bits depend on the MKL
#: thread count (k_lin differed at 1e-16 between 1 and 2 threads, so a sweep's result files
#: depended on its workers' thread pinning); read when MKL loads, a user's own setting wins
_MKL_CBWR = "AUTO,STRICT"


@functools.lru_cache(maxsize=1)
def _pardiso_loads() -> bool:
    os.environ.setdefault("MKL_CBWR", _MKL_CBWR)
    try:
        import pypardiso
        pypardiso.PyPardisoSolver()         # loads MKL's mkl_rt (ImportError/OSError if missing)
    except Exception:
        return False
    return True


def backends() -> tuple[str, ...]:
    """The direct backends installed here, best first."""
    return ("pardiso", "splu") if _pardiso_loads() else ("splu",)


def _not_stable(negative: int, zero: int, n: int) -> ConvergenceError:
    what = (f"{negative} negative" if negative else "") + (" and " if negative and zero else "") + \
           (f"{zero} zero" if zero else "")
    return ConvergenceError(f"the true Hessian ({n} unknowns) has {what} eigenvalue(s): the configuration "
                            "is not a stable minimum (minimise it first)")


@dataclass(frozen=True)
class Inertia:
    """Eigenvalue signs of the factorised matrix (Sylvester: the signs of ``D`` in ``LDL^T``)."""

    positive: int
    negative: int
    zero: int                       # pivots PARDISO had to perturb, or exact zeros of D


class Factorization:
    """A factorised symmetric matrix: compliances ``e . H^-1 e`` and full solves.

    Build it with :func:`factorize`. ``backend`` is ``"pardiso"`` or ``"splu"``; ``inertia``
    the eigenvalue signs; ``timings`` the seconds of each phase; ``memory_bytes`` the
    factorisation's memory (PARDISO's own report, or the factors' size for SuperLU).
    """

    def __init__(self, backend: str, n: int, impl, selected: np.ndarray | None, inertia: Inertia,
                 memory_bytes: int, timings: dict) -> None:
        self.backend, self.n, self._impl = backend, n, impl
        self._selected = selected               # dofs PARDISO's partial solve was analysed for
        self.inertia, self.memory_bytes, self.timings = inertia, memory_bytes, timings

    # ------------------------------------------------------------------ solves
    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``H^-1 rhs`` for ``rhs`` of shape ``(n,)`` or ``(n, k)``."""
        b = np.asarray(rhs, dtype=float)
        if b.shape[0] != self.n:
            raise DomainError(f"right-hand side has {b.shape[0]} rows, the matrix {self.n}")
        t0 = time.perf_counter()
        if self.backend == "splu":
            x = self._impl.solve(b)
        else:
            x = self._impl.call(33, np.asfortranarray(b.reshape(self.n, -1)), partial=False).reshape(b.shape)
        self.timings["solve_s"] = self.timings.get("solve_s", 0.0) + time.perf_counter() - t0
        return x

    def compliance(self, dofs: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """``e_k . H^-1 e_k`` for unit vectors ``e_k`` on the 3 unknowns starting at ``dofs[k]``.

        PARDISO: the partial solve when these unknowns are the ones the factorisation was
        analysed for, forward + diagonal solves otherwise; right-hand sides in blocks.
        """
        dofs = np.asarray(dofs, dtype=np.int64)
        d = np.asarray(directions, dtype=float).reshape(len(dofs), 3)
        t0 = time.perf_counter()
        out = np.empty(len(dofs))
        mine = self._analysed_for(dofs)
        for sl, cols, b in self._rhs_blocks(dofs, d):
            if self.backend == "splu":
                x = self._impl.solve(b)
                out[sl] = np.einsum("ij,ij->j", b, x)
            elif mine:
                x = self._impl.call(33, b, partial=True)
                out[sl] = np.einsum("ij,ij->j", b, x)
            else:
                y = self._impl.call(331, b, partial=False)
                z = self._impl.call(332, np.asfortranarray(y), partial=False)
                out[sl] = np.einsum("ij,ij->j", y, z)
        self.timings["solve_s"] = self.timings.get("solve_s", 0.0) + time.perf_counter() - t0
        return out

    def _analysed_for(self, dofs: np.ndarray) -> bool:
        """Whether PARDISO's partial solve was analysed for every unknown of these probes."""
        return self._selected is not None and bool(np.isin(
            (dofs[:, None] + np.arange(3)).ravel(), self._selected).all())

    def _rhs_blocks(self, dofs: np.ndarray, d: np.ndarray):
        """Right-hand sides ``b_k = d_k`` on the 3 unknowns of ``dofs[k]``, in column blocks that
        fit ``_RHS_BYTES``: yields ``(slice of k, column index, b)``."""
        chunk = max(1, min(len(dofs), _RHS_BYTES // (16 * self.n)))
        for lo in range(0, len(dofs), chunk):
            sl = slice(lo, lo + chunk)
            cols = np.arange(len(dofs[sl]))
            b = np.zeros((self.n, len(cols)), order="F")
            for a in range(3):
                b[dofs[sl] + a, cols] = d[sl, a]
            yield sl, cols, b

    def diagonal_blocks(self, dofs: np.ndarray) -> np.ndarray:
        """The 3x3 blocks of ``H^-1`` on the unknowns ``dofs[k] .. dofs[k] + 2``: ``(m, 3, 3)``.

        Three unit right-hand sides per block through the same (partial) solve; with these a
        probe in any direction costs nothing more (``k = 1 / (e . B e)``). MKL offers no
        selected inversion; this gives the same blocks.
        """
        dofs = np.asarray(dofs, dtype=np.int64)
        out = np.empty((len(dofs), 3, 3))
        for a in range(3):
            e = np.zeros((len(dofs), 3))
            e[:, a] = 1.0
            out[:, :, a] = self._columns(dofs, e)
        return out

    def _columns(self, dofs: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``(H^-1 b_k)`` on the 3 unknowns of ``dofs[k]``, ``b_k = d_k`` on them: ``(m, 3)``."""
        out = np.empty((len(dofs), 3))
        mine = self._analysed_for(dofs)
        for sl, cols, b in self._rhs_blocks(dofs, d):
            if self.backend == "splu":
                x = self._impl.solve(b)
            else:
                x = self._impl.call(33, b, partial=mine)
            out[sl] = x[dofs[sl, None] + np.arange(3), cols[:, None]]
        return out

    def close(self) -> None:
        """Release the backend's memory (PARDISO keeps its factors outside Python)."""
        if self._impl is not None and self.backend == "pardiso":
            self._impl.release()
        self._impl = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return (f"Factorization(backend={self.backend!r}, n={self.n}, inertia={self.inertia}, "
                f"memory={self.memory_bytes / 2 ** 20:.0f} MiB, timings={self.timings})")


class FactorizationPreconditioner:
    """A factorisation of a nearby Hessian as CG preconditioner for :func:`lattice.solve.minimize`
    (``preconditioner=``): exact where the Hessian has not changed; the minimiser replaces it by
    an AMG hierarchy when CG slows down."""

    def __init__(self, factorization: Factorization) -> None:
        self.factorization = factorization
        self.shape = (factorization.n, factorization.n)

    def apply(self, r: np.ndarray) -> np.ndarray:
        return self.factorization.solve(r)


class _Pardiso:
    """The few PARDISO phases this module needs, on one ``pypardiso.PyPardisoSolver``.

    pypardiso's public ``factorize``/``solve`` always run analysis + factorisation together and
    the full solve; the memory check between analysis and factorisation, the partial solve and
    the forward / diagonal phases need its single ctypes entry point ``_call_pardiso`` (pinned
    to pypardiso < 0.5 in pyproject.toml).
    """

    #: iparm (1-based): own values; METIS; 1e-8 pivot perturbation; no scaling / matching
    #: (symmetric); report the factor's non-zeros; Bunch-Kaufman pivoting
    IPARM = {1: 1, 2: 2, 10: 8, 11: 0, 13: 0, 18: -1, 21: 1}

    def __init__(self, upper: sps.csr_matrix, selected: np.ndarray | None) -> None:
        os.environ.setdefault("MKL_CBWR", _MKL_CBWR)
        import pypardiso
        self.solver = pypardiso.PyPardisoSolver(mtype=-2)
        self.a = upper
        self.solver._check_A(upper)                 # CSR, sorted, no empty row, float64
        for k, v in self.IPARM.items():
            self.solver.set_iparm(k, v)
        if selected is not None:
            self.solver.perm = np.zeros(upper.shape[0], dtype=np.int32)
            self.solver.perm[selected] = 1
            self.solver.set_iparm(31, 1)

    def call(self, phase: int, b: np.ndarray, *, partial: bool) -> np.ndarray:
        self.solver.set_iparm(31, 1 if partial else 0)
        self.solver.set_phase(phase)
        return self.solver._call_pardiso(self.a, b)

    def iparm(self, k: int) -> int:
        return int(self.solver.get_iparm(k))

    def release(self) -> None:
        self.solver.set_phase(-1)
        self.solver._call_pardiso(sps.csr_matrix((0, 0)), np.zeros(0))


def factorize(matrix, *, backend: str = "auto", probe_dofs: np.ndarray | None = None,
              memory_limit: int | None = None) -> Factorization:
    """Factorise a symmetric matrix that must be positive definite (a Hessian at a minimum).

    Parameters
    ----------
    matrix
        Sparse symmetric ``(n, n)`` matrix (any scipy format).
    backend
        ``"auto"`` (PARDISO if installed, else SuperLU), ``"pardiso"`` or ``"splu"``.
    probe_dofs
        Unknowns that :meth:`Factorization.compliance` will be asked about (PARDISO analyses its
        partial solve for them); others are still answered, by a slower route.
    memory_limit
        Bytes the factorisation may take (default 70 % of the memory available now); PARDISO's
        analysis estimates it before the numerical factorisation.

    Raises
    ------
    ConvergenceError
        The matrix is not positive definite (negative or zero pivots).
    DirectSolveUnavailable
        The backend is not installed or its factorisation would not fit in ``memory_limit``.
    """
    if backend not in ("auto", "pardiso", "splu"):
        raise DomainError(f"backend must be 'auto', 'pardiso' or 'splu', got {backend!r}")
    have = backends()
    if backend == "auto":
        backend = have[0]
    elif backend not in have:
        raise DirectSolveUnavailable(f"direct backend {backend!r} is not installed "
                                     "(pip install pypardiso, or nsim's test extra)")
    limit = int(_MEMORY_FRACTION * available_memory()) if memory_limit is None else int(memory_limit)
    n = matrix.shape[0]
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if backend == "pardiso":
        upper = sps.triu(sps.csr_matrix(matrix), format="csr")
        upper.sort_indices()
        sel = None if probe_dofs is None else np.unique(np.asarray(probe_dofs, dtype=np.int64))
        impl = _Pardiso(upper, sel)
        zero = np.zeros((n, 1), order="F")
        impl.call(11, zero, partial=sel is not None)
        timings["analyse_s"] = time.perf_counter() - t0
        kib = max(impl.iparm(15), impl.iparm(16) + impl.iparm(17))
        memory = 1024 * kib
        if memory > limit:
            impl.release()
            raise DirectSolveUnavailable(f"PARDISO's factorisation needs {gib(memory)}, more than "
                                         f"the {gib(limit)} allowed")
        t1 = time.perf_counter()
        impl.call(22, zero, partial=sel is not None)
        timings["factor_s"] = time.perf_counter() - t1
        pos, neg = impl.iparm(22), impl.iparm(23)
        inertia = Inertia(pos, neg, impl.iparm(14) + (n - pos - neg))
        if inertia.negative or inertia.zero:
            impl.release()
            raise _not_stable(inertia.negative, inertia.zero, n)
        return Factorization("pardiso", n, impl, sel, inertia, memory, timings)
    # SuperLU: symmetric mode with diagonal pivots keeps P^T H P = L U with U = D L^T
    lu = splu(sps.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
              options={"SymmetricMode": True})
    timings["factor_s"] = time.perf_counter() - t0
    memory = 12 * (lu.L.nnz + lu.U.nnz)
    if memory > limit:
        raise DirectSolveUnavailable(f"SuperLU's factors take {gib(memory)}, more than the "
                                     f"{gib(limit)} allowed")
    diag = lu.U.diagonal()
    if not np.array_equal(lu.perm_r, lu.perm_c):
        raise ConvergenceError("SuperLU left the diagonal (a zero or tiny pivot): the true Hessian is not "
                               "positive definite, the configuration is not a stable minimum")
    neg, zero = int(np.sum(diag < 0)), int(np.sum(diag == 0))
    if neg or zero:
        raise _not_stable(neg, zero, n)
    return Factorization("splu", n, lu, None, Inertia(n - neg - zero, neg, zero), memory, timings)
