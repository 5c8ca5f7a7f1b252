"""The numbers the paper reports on NSIM against the true stress (:func:`nsim_metrics`): log-log
regression of σ_NSIM on σ_true, Pearson log-log correlations, the fraction within a factor 2, the
binned stress decay fitted as a pure power and as power plus constant, each with its uncertainty.
Also :func:`max_local_residual`, equilibrium node by node relative to the node's own bonds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.optimize import least_squares

from ..network import SpringEnergy, equilibrium
from .inference import NsimProbes
from .records import json_floats

__all__ = ["Correlation", "log_pearson", "Regression", "log_regression", "Fraction", "within_factor",
           "Decay", "binned_decay", "nsim_metrics", "max_local_residual"]


@dataclass(frozen=True)
class Correlation:
    """Pearson correlation of ln a with ln b, with a Fisher-z interval."""

    rho: float
    ci: tuple[float, float]
    n: int

    def to_dict(self) -> dict:
        return {"rho": self.rho, "ci": list(self.ci), "n": self.n}


def log_pearson(a, b, confidence: float = 0.95) -> Correlation:
    """Pearson ρ(ln a, ln b) over the points where both are positive and finite."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    n = int(ok.sum())
    if n < 4:
        return Correlation(math.nan, (math.nan, math.nan), n)
    rho = float(stats.pearsonr(np.log(a[ok]), np.log(b[ok])).statistic)
    z = math.atanh(max(min(rho, 1 - 1e-15), -1 + 1e-15))
    h = stats.norm.ppf(0.5 + confidence / 2) / math.sqrt(n - 3)
    return Correlation(rho, (math.tanh(z - h), math.tanh(z + h)), n)


@dataclass(frozen=True)
class Regression:
    """ln y = ln prefactor + exponent · ln x (least squares), with standard errors."""

    exponent: float
    exponent_err: float
    prefactor: float
    prefactor_log_err: float
    n: int

    def to_dict(self) -> dict:
        return {"exponent": self.exponent, "exponent_err": self.exponent_err, "prefactor": self.prefactor,
                "prefactor_log_err": self.prefactor_log_err, "n": self.n}


def log_regression(x, y) -> Regression:
    """The paper's "log-log linear regression" of y on x (positive, finite points)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    n = int(ok.sum())
    if n < 3 or np.ptp(np.log(x[ok])) == 0:
        return Regression(math.nan, math.nan, math.nan, math.nan, n)
    res = stats.linregress(np.log(x[ok]), np.log(y[ok]))
    return Regression(float(res.slope), float(res.stderr), float(math.exp(res.intercept)),
                      float(res.intercept_stderr), n)


@dataclass(frozen=True)
class Fraction:
    """A fraction k / n with its Wilson score interval."""

    value: float
    ci: tuple[float, float]
    k: int
    n: int

    def to_dict(self) -> dict:
        return {"value": self.value, "ci": list(self.ci), "k": self.k, "n": self.n}


def within_factor(estimate, truth, factor: float = 2.0, confidence: float = 0.95) -> Fraction:
    """Fraction of points with truth/factor <= estimate <= truth·factor (Fig. 3e)."""
    e, t = np.asarray(estimate, dtype=float), np.asarray(truth, dtype=float)
    ok = np.isfinite(e) & np.isfinite(t) & (t > 0) & (e > 0)
    n = int(ok.sum())
    if n == 0:
        return Fraction(math.nan, (math.nan, math.nan), 0, 0)
    q = e[ok] / t[ok]
    k = int(np.sum((q >= 1 / factor) & (q <= factor)))
    z = stats.norm.ppf(0.5 + confidence / 2)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return Fraction(p, (max(0.0, c - h), min(1.0, c + h)), k, n)


@dataclass(frozen=True, repr=False)
class Decay:
    """Binned stress decay: bins in log r, the mean stress per bin, fitted as σ = A r^-p
    (pure power, log-log least squares over bins) and σ = A r^-p + C (power plus constant,
    least squares in log σ); intervals by resampling the probes and re-binning."""

    p: float
    p_ci: tuple[float, float]
    prefactor: float
    p_pc: float                      # power + constant
    p_pc_ci: tuple[float, float]
    constant_pc: float
    r_bins: np.ndarray
    mean: np.ndarray
    sem: np.ndarray
    count: np.ndarray
    n_boot: int

    def to_dict(self) -> dict:
        return {"p": self.p, "p_ci": list(self.p_ci), "prefactor": self.prefactor, "p_power_plus_constant": self.p_pc,
                "p_power_plus_constant_ci": list(self.p_pc_ci), "constant": self.constant_pc,
                "r_bins": json_floats(self.r_bins), "mean": json_floats(self.mean), "sem": json_floats(self.sem),
                "count": self.count.tolist(), "n_boot": self.n_boot}


def _bin_means(r, s, edges):
    idx = np.digitize(r, edges) - 1
    nb = len(edges) - 1
    ok = (idx >= 0) & (idx < nb)
    cnt = np.bincount(idx[ok], minlength=nb)
    tot = np.bincount(idx[ok], weights=s[ok], minlength=nb)
    sq = np.bincount(idx[ok], weights=s[ok] ** 2, minlength=nb)
    rr = np.bincount(idx[ok], weights=np.log(r[ok]), minlength=nb)
    with np.errstate(all="ignore"):
        mean = tot / cnt
        var = np.maximum(sq / cnt - mean ** 2, 0.0) * cnt / np.maximum(cnt - 1, 1)
        rc = np.exp(rr / cnt)
    return rc, mean, np.sqrt(var / np.maximum(cnt, 1)), cnt


def _fit_power(rc, m) -> tuple[float, float]:
    ok = np.isfinite(m) & (m > 0)
    if ok.sum() < 3:
        return math.nan, math.nan
    res = stats.linregress(np.log(rc[ok]), np.log(m[ok]))
    return -float(res.slope), float(math.exp(res.intercept))


def _fit_power_constant(rc, m, p0: float) -> tuple[float, float]:
    ok = np.isfinite(m) & (m > 0)
    if ok.sum() < 4:
        return math.nan, math.nan
    x, y = rc[ok], m[ok]
    x0 = float(np.exp(np.mean(np.log(x))))

    def resid(th):
        la, p, c = th
        return np.log(np.exp(la) * (x / x0) ** (-p) + np.exp(c) * y.min()) - np.log(y)

    best = None
    for c_start in (-6.0, -2.0, 0.0):
        start = [float(np.log(np.interp(x0, x, y))), float(np.clip(p0, -1.9, 11.9)) if math.isfinite(p0) else 2.0,
                 c_start]
        sol = least_squares(resid, start, bounds=([-np.inf, -2.0, -40.0], [np.inf, 12.0, 5.0]))
        if best is None or sol.cost < best.cost:
            best = sol
    return float(best.x[1]), float(np.exp(best.x[2]) * y.min())


def binned_decay(r, sigma, *, bins: int | np.ndarray = 8, r_range: tuple[float, float] | None = None,
                 n_boot: int = 400, confidence: float = 0.95,
                 rng: np.random.Generator | int | None = 0) -> Decay:
    """Fig. 3f / SI Fig. 7e: mean σ in ``bins`` logarithmic bins of r, fitted as a pure power
    and as power plus constant; ``n_boot`` resamplings of the points give the intervals."""
    r, s = np.asarray(r, dtype=float), np.asarray(sigma, dtype=float)
    ok = np.isfinite(r) & np.isfinite(s) & (r > 0)
    r, s = r[ok], s[ok]
    if len(r) < 6:
        nan2 = (math.nan, math.nan)
        return Decay(math.nan, nan2, math.nan, math.nan, nan2, math.nan, np.zeros(0), np.zeros(0), np.zeros(0),
                     np.zeros(0, dtype=int), 0)
    lo, hi = (r.min(), r.max() * (1 + 1e-9)) if r_range is None else r_range
    edges = np.geomspace(lo, hi, bins + 1) if np.ndim(bins) == 0 else np.asarray(bins, dtype=float)
    rc, m, se, cnt = _bin_means(r, s, edges)
    p, a = _fit_power(rc, m)
    p_pc, c_pc = _fit_power_constant(rc, m, p)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    bp, bpc = [], []
    for _ in range(n_boot):
        idx = gen.integers(0, len(r), len(r))
        rcb, mb, _, _ = _bin_means(r[idx], s[idx], edges)
        q, _ = _fit_power(rcb, mb)
        if math.isfinite(q):
            bp.append(q)
        if n_boot and len(bpc) < max(50, n_boot // 4):       # the 3-parameter fit is slower
            q2, _ = _fit_power_constant(rcb, mb, p)
            if math.isfinite(q2):
                bpc.append(q2)
    al = (1 - confidence) / 2
    ci = tuple(float(v) for v in np.quantile(bp, [al, 1 - al])) if len(bp) > 10 else (math.nan, math.nan)
    ci2 = tuple(float(v) for v in np.quantile(bpc, [al, 1 - al])) if len(bpc) > 10 else (math.nan, math.nan)
    return Decay(p, ci, a, p_pc, ci2, c_pc, rc, m, se, cnt, n_boot)


def nsim_metrics(probes: NsimProbes, *, r_eq: np.ndarray | None = None, bins: int = 8, n_boot: int = 400,
                 rng: int = 0, decay: bool = True) -> dict:
    """The paper's numbers for one scene's probes (see the module docstring); ``r_eq``: the
    distances in the equilibrium frame (``probes.r`` is the reference frame); ``decay=False``
    skips the decay fits (a homogeneous field has none)."""
    ok = probes.flag == "ok"
    st, sn = probes.sigma_true, probes.sigma_nsim
    reg = log_regression(st[ok], sn[ok])
    reg_t = log_regression(st, probes.sigma_theory)
    w2 = within_factor(sn[ok], st[ok], 2.0)
    w2t = within_factor(probes.sigma_theory, st, 2.0)
    # SI §3.3 regresses the other way: σ_loc (true) on σ_NSIM
    reg_inv = log_regression(sn[ok], st[ok])
    out = {"regression": reg.to_dict(), "regression_theory": reg_t.to_dict(),
           "regression_true_on_nsim": reg_inv.to_dict(),
           "rho_klin_r": log_pearson(probes.k_lin, probes.r).to_dict(),
           "rho_sigma_r": log_pearson(st, probes.r).to_dict(),
           "rho_klin_sigma": log_pearson(probes.k_lin, st).to_dict(),
           "within_factor_2": w2.to_dict(), "within_factor_2_theory": w2t.to_dict(),
           "outside_nsim": int(probes.outside.sum()), "no_k_lin": int(np.sum(~np.isfinite(probes.k_lin))),
           "flags": probes.flag_counts(),
           "probes": int(len(probes.k_lin)), "negative_true_stress": int(np.sum(st <= 0))}
    if not decay:
        return out
    if np.sum(np.isfinite(probes.r) & (probes.r > 0)) < 6:      # too few probes for a decay
        empty = binned_decay(np.zeros(0), np.zeros(0)).to_dict()
        out.update(decay_true=empty, decay_nsim=empty, decay_true_equilibrium=empty)
        return out
    lo, hi = float(np.nanmin(probes.r)), float(np.nanmax(probes.r)) * (1 + 1e-9)
    edges = np.geomspace(lo, hi, bins + 1)
    out["decay_true"] = binned_decay(probes.r, st, bins=edges, n_boot=n_boot, rng=rng).to_dict()
    nsim_r, nsim_s = probes.r[ok], sn[ok]
    out["decay_nsim"] = binned_decay(nsim_r, nsim_s, bins=edges, n_boot=n_boot, rng=rng).to_dict()
    if r_eq is not None:
        r_eq = np.asarray(r_eq, dtype=float)
        e2 = np.geomspace(float(np.nanmin(r_eq)), float(np.nanmax(r_eq)) * (1 + 1e-9), bins + 1)
        out["decay_true_equilibrium"] = binned_decay(r_eq, st, bins=e2, n_boot=n_boot, rng=rng).to_dict()
    return out


# ============================================================================ equilibrium node by node
def max_local_residual(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, *,
                       external: np.ndarray | None = None) -> float:
    """Largest, over free nodes, of |net force on the node| / max(largest |tension| among the
    node's own bonds, 1e-6): the one definition of :mod:`lattice.network.equilibrium`, the number the
    minimiser tests at its defaults."""
    return equilibrium.max_local_residual(energy, x, fixed, external=external)
