"""Fitted parameter values (every float digit) never hang the library or exhaust memory.

Issue 16: ``Law("exp(mu*x) - 1", mu=13.629)`` used to exhaust 24 GB inside a sympy
rewrite, ``powerlaw_buckling`` with fb = 1.2345678 to integrate symbolically for minutes.
Each check here runs in a subprocess under an address-space limit (resource.setrlimit),
so a memory blow-up fails the test instead of the machine, and under a wall-clock limit.
The property test is derandomized under CI like every other (the profile is loaded in
the subprocess from the same environment variable).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("resource")

MEMORY_LIMIT = 2 * 2**30    # bytes of address space for the whole interpreter (numpy, sympy included)
WALL_LIMIT = 900            # seconds for one subprocess (a hang fails, it does not block the suite)

_PRELUDE = textwrap.dedent(f"""
    import math, os, resource
    resource.setrlimit(resource.RLIMIT_AS, ({MEMORY_LIMIT}, {MEMORY_LIMIT}))
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import numpy as np
    from hypothesis import HealthCheck, given, settings, strategies as st
    settings.register_profile("ci", deadline=None, derandomize=True, print_blob=True)
    settings.register_profile("dev", deadline=None)
    settings.load_profile("ci" if os.environ.get("CI") else "dev")
""")


def _run(body: str) -> str:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", _PRELUDE + textwrap.dedent(body)], capture_output=True,
                          text=True, timeout=WALL_LIMIT, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


def test_the_reported_cases_return_the_right_value_under_a_memory_limit():
    out = _run("""
        from nsim_theory import Law, effective_force
        from nsim_theory.strategies import law_from_family
        from nsim_theory.exact import feff_exact
        for mu in (13.629, 49.87, 13.629477828493332):
            got = effective_force(Law("exp(mu*x) - 1", mu=mu), 1.0)
            assert abs(got - math.sqrt(3)) <= 4e-16 * math.sqrt(3), (mu, got)
        law = law_from_family("powerlaw_buckling", n=3, fb=1.2345678, k0=1.0)
        ref = float(feff_exact(law, 1.0, digits=30).feff)
        assert abs(effective_force(law, 1.0) - ref) <= 1e-14 * ref
        wlc = law_from_family("wlc", L=0.7123456, k0=1.0)
        ref = float(feff_exact(wlc, 10.0, digits=30).feff)
        assert abs(effective_force(wlc, 10.0) - ref) <= 1e-14 * ref
        print("peak MB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    """)
    assert "peak MB" in out


def test_lattice_and_synthetic_data_take_a_fitted_law():
    """SpringEnergy (energy, its gradient) and the synthetic-data generator with mu = 13.629."""
    _run("""
        import scipy.integrate as si
        from nsim_theory import Law
        from nsim_theory.inference import make_synthetic
        from lattice import SpringEnergy, fcc_sphere
        law = Law("exponential", mu=13.629)
        for x in (-0.3, 0.05, 0.2):   # E = integral of f (a different route: adaptive quadrature)
            ref = si.quad(law.np.f, 0, x, epsabs=0, epsrel=1e-13)[0]
            assert abs(law.np.energy(np.array([x]))[0] - ref) <= 1e-13 * abs(ref)
        net = fcc_sphere(2.5, fiber_length=2, seed=1)
        energy = SpringEnergy(net, law)
        rng = np.random.default_rng(1)
        x = net.positions * 1.01 + 0.01 * rng.standard_normal(net.positions.shape)
        g, v, h = energy.gradient(x), rng.standard_normal(x.shape), 1e-6
        fd = (energy.energy(x + h * v) - energy.energy(x - h * v)) / (2 * h)
        assert abs(fd - np.sum(g * v)) <= 1e-6 * abs(fd)
        data = make_synthetic(law, [5.0, 10.0], [2.0, 1.0], n_remote=3, samples=500, rng=0)
        assert data is not None
    """)


def test_cli_feff_with_a_fitted_mu():
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    code = _PRELUDE + textwrap.dedent("""
        import sys
        from nsim_theory.cli import main
        sys.exit(main(["feff", "exp(mu*x) - 1", "--param", "mu=13.629", "--sigma", "1"]))
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=WALL_LIMIT, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    row = proc.stdout.strip().splitlines()[-1].split()
    assert float(row[1]) == pytest.approx(3 ** 0.5, rel=4e-16)


def test_every_family_with_full_precision_parameters_matches_the_exact_route():
    """float64 F_eff against 30-digit mpmath, for parameters drawn with every float digit."""
    out = _run("""
        from nsim_theory.exact import feff_exact
        from nsim_theory.numeric import LOW_ACCURACY, OK, evaluate
        from nsim_theory.strategies import FAMILIES, laws, stresses
        fitted = {}   # family -> draws with a parameter that is not a short decimal

        def check(family):
            # every example full precision (a filter, not luck: 5 random draws once missed a family;
            # a strategy that never drew such values would now fail as Unsatisfiable)
            full = laws(families=[family]).filter(lambda law: any(len(repr(v)) > 8 for v in law.params.values()))

            @settings(max_examples=5, suppress_health_check=list(HealthCheck))
            @given(full, st.data())
            def one(law, data):
                sigma = np.array(data.draw(st.lists(stresses(law, min_value=1e-9, max_value=1e6),
                                                    min_size=1, max_size=3)))
                res = evaluate(law, sigma, errors="flag", estimate_error=True)
                assert np.all((res.status == OK) | (res.status == LOW_ACCURACY)), res.message
                for s, f, e in zip(sigma, res.feff, res.error_estimate):
                    ref = float(feff_exact(law, float(s), digits=30).feff)
                    assert abs(f - ref) <= max(2 * e, 1e-12) * ref, (law, s, f, ref, e)
                fitted[family] = fitted.get(family, 0) + 1
            one()

        for family in sorted(FAMILIES):
            check(family)
        print("fitted", sorted(fitted))
        print("peak MB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    """)
    drawn = out.split("fitted")[1].splitlines()[0]
    from nsim_theory.strategies import FAMILIES
    for family in FAMILIES:   # each family was exercised with full-precision values
        assert repr(family) in drawn, out
