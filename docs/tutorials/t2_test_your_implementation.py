"""
# 2. Property-test your implementation

You wrote your own F_eff — in another language, with another solver, for your lab's analysis
code. How do you know it is right? `nsim` gives two tools: hypothesis *strategies* that draw
valid (and invalid) force laws and stresses for your property tests, and a versioned *reference
file* with `nsim reference check` to compare your numbers case by case.

Here "your implementation" is a short float64 chain of SI Eq. 16 with scipy's `brentq`:
σ → γ = f⁻¹(σ) → k_lin = f'(γ) → x_eff with f̃'(x_eff) = k_lin → F_eff = f̃(x_eff).
"""

# %%
# ## An implementation to test
import numpy as np
from scipy.optimize import brentq


def my_feff(f, df, sigma):
    """F_eff of a law f (tension side increasing) at stress sigma, float64 root finding."""
    def bracket(g, target):
        hi = 1e-3
        while g(hi) < target:
            hi *= 2
        return hi
    gamma = brentq(lambda x: f(x) - sigma, 0.0, bracket(f, sigma), xtol=1e-300, rtol=1e-15)
    k_lin = df(gamma)
    odd = lambda x: (f(x) - f(-x)) / 2          # noqa: E731 - f~, the odd part
    dodd = lambda x: (df(x) + df(-x)) / 2       # noqa: E731 - f~'
    x_eff = brentq(lambda x: dodd(x) - k_lin, 0.0, bracket(dodd, k_lin), xtol=1e-300, rtol=1e-15)
    return odd(x_eff), k_lin, x_eff


# %%
# ## A property test with `nsim_theory.strategies`
# `laws()` draws laws from several families (polynomials, exponentials, worm-like chains,
# buckling laws, ...) with random valid parameters; `stresses(law)` draws stresses where F_eff
# exists for that law. The property: our F_eff agrees with `nsim`'s to 1e-8. Hypothesis
# shrinks any failure to the simplest law and stress that break it; here we catch the failure
# to print it (in a test suite you would let it fail). Any parameter of a family can be fixed
# or given its own strategy; here a2 and a5 of the polynomials take a few round values.
from hypothesis import given, settings, strategies as st

from nsim_theory import effective_force
from nsim_theory.strategies import laws, stresses

failures = []


@settings(max_examples=25, deadline=None, database=None, derandomize=True)
@given(laws(families=["polynomial", "exponential"], a2=st.sampled_from([0.0, 0.5, 2.0]),
            a5=st.sampled_from([0.0, 0.1])), st.data())
def test_my_feff(law, data):
    sigma = data.draw(stresses(law, min_value=1e-6, max_value=1e4))
    ours = my_feff(law.np.f, law.np.df, sigma)[0]
    theirs = float(effective_force(law, sigma))
    if not abs(ours / theirs - 1) < 1e-8:
        failures.append((law.name, sigma, ours, theirs))
    assert abs(ours / theirs - 1) < 1e-8


try:
    test_my_feff()
    print("25 random laws and stresses: our F_eff agrees with nsim's to 1e-8")
except AssertionError:
    name, sigma, mine, exact = failures[-1]      # the last failure is the shrunk one
    print(f"hypothesis found a failure: {name} at sigma = {sigma:g}")
    print(f"  ours {mine!r}\n  nsim {exact!r}\n  relative error {abs(mine / exact - 1):.1e}")

# %%
# ## The reference file and `nsim reference check`
# The shipped reference holds F_eff, k_lin and x_eff at 30 digits for every catalog law (and
# hard cases) at 41 stresses from 1e-12 to 1e8, the weak-regime series and the strong-regime
# limits. We write our values for two laws in the same schema and check them.
import json
import tempfile
from pathlib import Path

from nsim_theory import Law
from nsim_theory.reference.document import load

reference = load()
ours = {"format": reference["format"], "version": reference["version"], "cases": []}
for case in reference["cases"]:
    if case["id"] not in ("feff/cubic", "feff/exponential"):
        continue
    law = Law(case["law"]["expression"])
    points = []
    for p in case["points"]:
        F, k, x = my_feff(law.np.f, law.np.df, float(p["sigma"]))
        points.append({"sigma": p["sigma"], "feff": repr(float(F)), "k_lin": repr(float(k)), "x_eff": repr(float(x))})
    ours["cases"].append({k: case[k] for k in ("id", "kind", "law", "digits", "tolerance")} | {"points": points})

work = Path(tempfile.mkdtemp())
(work / "mine.json").write_text(json.dumps(ours))

# %%
# `nsim_theory.cli.main` is the `nsim` command (it takes the arguments as a list and returns
# the exit status), so this is `nsim reference check mine.json --failures-only`:
from nsim_theory.cli import main as nsim

print("exit status", nsim(["reference", "check", str(work / "mine.json"), "--failures-only"]))

# %%
# Both tools point at the same weakness: at small stress our chain computes k_lin − k0 as a
# difference of nearly equal numbers, so float64 loses digits (nsim never forms that
# difference). The reference asks for 1e-12 relative; loosening it shows how far off we are:
print("exit status", nsim(["reference", "check", str(work / "mine.json"), "--failures-only", "--rtol", "1e-6"]))
