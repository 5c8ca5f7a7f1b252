"""
# 1. Your own force law: F_eff, series, strong regime, stability map

NSIM turns a measured stiffness into a stress through the *effective force* F_eff(σ) of the
fibres' force-extension law f (SI Eq. 15). Here we type a law of our own — a spring that
stiffens as a cubic under tension and buckles (softens) under compression — and ask `nsim`
everything the paper's theory says about it.
"""

# %%
# ## The law
# A law is any sympy expression in `x` (extension), with parameters and `Piecewise` allowed.
# `nsim` finds its natural domain, checks that it is monotonic and that it is a stable
# network spring.
from nsim_theory import Law, effective_force

law = Law("Piecewise((x + x**2 + x**3, x >= 0), (x/(1 - x), True))", name="stiff-then-buckle")
print(law.name, "domain", law.domain, "k0 =", law.k0)
print("monotonic:", law.validation.monotonic, " stable network spring:", law.validation.stable)

# %%
# ## F_eff at a few stresses
# `effective_force` is vectorised float64; `digits=` switches to mpmath at that precision.
sigma = [1e-4, 1e-2, 1.0, 1e2, 1e4]
for s, F in zip(sigma, effective_force(law, sigma)):
    print(f"sigma = {s:8.0e}   F_eff = {F:.10g}   F_eff/sigma = {F / s:.6g}")
import mpmath

print("30 digits at sigma = 1:", mpmath.nstr(effective_force(law, "1", digits=30), 30))

# %%
# ## The weak regime: a Puiseux series in σ
# At small stress F_eff grows like √σ (SI Eq. 23: both sides of f share x + x² + x³ here, so the
# series exists); its terms are computed, not assumed.
from nsim_theory.symbolic import strong_regime, weak_series

for term in weak_series(law, "5/2"):
    print(f"sigma^{term.power}:  {term.coefficient}")

# %%
# ## The strong regime: F_eff ∝ σ
# SI §4.3.2: with c from lim f(−x)/f(x) = −c, q = (1 + c)/2 and α = lim f'²/(f f''),
# F_eff/σ tends to b = q^(1−α). Our buckling side makes c = 0.
st = strong_regime(law)
print(f"c = {st.c}, q = {st.q}, alpha = {st.alpha}, b = {st.b} = {float(st.b):.6f}")

# %%
# ## F_eff/σ from weak to strong, with both asymptotes
import matplotlib.pyplot as plt
import numpy as np

s = np.logspace(-6, 6, 121)
ratio = effective_force(law, s) / s
lead = weak_series(law, "1/2")[0]
fig, ax = plt.subplots(figsize=(6, 3.6))
ax.loglog(s, ratio, lw=2, label="F_eff / σ (float64)")
ax.loglog(s, float(lead.coefficient) * s ** (float(lead.power) - 1), ":", label="weak series, leading term")
ax.axhline(float(st.b), ls="--", color="0.4", label=f"strong regime b = {float(st.b):.4f}")
ax.set(xlabel="σ", ylabel="F_eff / σ", title=law.name)
ax.legend()
fig.tight_layout()

# %%
# ## Where each numeric method can be trusted
# `stability_map` compares float64 methods (the weak series of two orders, the naive root,
# `nsim`'s evaluator) with 50-digit mpmath and reports the σ-intervals where each stays within
# 1e-12. A few points keep this tutorial fast; `nsim stability` draws the full map of a
# catalog law, with sympy's closed forms and mpmath at lower precision beside them.
from nsim_theory.stability import default_methods, stability_map

methods = {k: m for k, m in default_methods(series_orders=(1, 4), mp_dps=()).items() if not k.startswith("closed")}
smap = stability_map(law, sigma=np.logspace(-10, 6, 9), methods=methods, timing_points=200)
for name, r in smap.methods.items():
    spans = ", ".join(f"[{a:.0e}, {b:.0e}]" for a, b in r.trusted) or "nowhere"
    print(f"{name:>14}: trusted on {spans}")
