"""The lattice reference cases are reproduced by the project's own solver from the file alone."""

import copy

import numpy as np
import pytest

from lattice import SpringEnergy, linear_stiffness, local_stress, minimize
from lattice.run.provider import CASES, generate, network_from_case
from nsim_theory.reference import check, load
from nsim_theory.reference.theory import law_from_spec


def _lattice_cases():
    return [c for c in load()["cases"] if c["kind"] == "lattice"]


@pytest.mark.parametrize("case", _lattice_cases(), ids=lambda c: c["id"])
def test_reproduced_from_the_file_with_default_solver_settings(case):
    """Rebuild from nodes/bonds/boundary (not the seed), solve at the default rtol, probe by AMG-CG."""
    net = network_from_case(case)
    energy = SpringEnergy(net, law_from_spec(case["law"]))
    fixed = np.zeros(net.n_nodes, bool)
    fixed[case["boundary"]["fixed"]] = True
    x0 = np.array(case["boundary"]["initial_positions"], float)
    x0[fixed] = case["boundary"]["fixed_positions"]
    res = minimize(energy, x0, fixed)                      # rtol 1e-8, as another implementation might
    assert res.success, res
    nodes = np.array([k["node"] for k in case["outputs"]["k_lin"]])
    dirs = np.array([k["direction"] for k in case["outputs"]["k_lin"]])
    k = linear_stiffness(energy, res.positions, fixed, nodes, dirs, method="amg").k
    snodes = [s["node"] for s in case["outputs"]["local_stress"]]
    sig = local_stress(energy, res.positions)[snodes]
    mine = copy.deepcopy(case)
    mine["outputs"] = {"energy": res.energy,
                       "k_lin": [{"node": int(n), "direction": d.tolist(), "k": float(v)} for n, d, v in zip(nodes, dirs, k)],
                       "local_stress": [{"node": n, "stress": s.tolist()} for n, s in zip(snodes, sig)]}
    doc = lambda c: {"format": "nsim-reference", "version": 1, "cases": [c]}  # noqa: E731
    report = check(doc(mine), doc(case))
    assert report.success, report.results[0].line()
    assert report.results[0].compared == 1 + len(nodes) + 9 * len(snodes)


def test_the_seeded_construction_regenerates_the_shipped_cases():
    shipped = {c["id"]: c for c in _lattice_cases()}
    assert len(shipped) == len(CASES)
    for fresh in generate():
        old = shipped[fresh["id"]]
        assert fresh["network"]["bonds"] == old["network"]["bonds"]
        assert np.array_equal(fresh["network"]["nodes"], old["network"]["nodes"])
        assert fresh["boundary"]["fixed"] == old["boundary"]["fixed"]
        rep = check({"format": "nsim-reference", "version": 1, "cases": [{**fresh, "provider": "lattice"}]},
                    {"format": "nsim-reference", "version": 1, "cases": [old]}, rtol=1e-9, atol=1e-10)
        assert rep.success, rep.results[0].line()


def test_an_equilibrium_that_is_off_fails_the_check():
    case = _lattice_cases()[0]
    net = network_from_case(case)
    energy = SpringEnergy(net, law_from_spec(case["law"]))
    fixed = np.zeros(net.n_nodes, bool)
    fixed[case["boundary"]["fixed"]] = True
    x0 = np.array(case["boundary"]["initial_positions"], float)
    x0[fixed] = case["boundary"]["fixed_positions"]
    res = minimize(energy, x0, fixed, rtol=1e-3)           # stopped far too early
    mine = copy.deepcopy(case)
    mine["outputs"]["energy"] = res.energy
    snodes = [s["node"] for s in case["outputs"]["local_stress"]]
    mine["outputs"]["local_stress"] = [{"node": n, "stress": s.tolist()}
                                       for n, s in zip(snodes, local_stress(energy, res.positions)[snodes])]
    doc = lambda c: {"format": "nsim-reference", "version": 1, "cases": [c]}  # noqa: E731
    assert not check(doc(mine), doc(case)).success


def _equilibrium_and_energy_at_40_digits(case):
    """The case's equilibrium (re-solved from the file at the generator's tolerance) and its energy
    at 40 digits by a route of its own: each bond's E(l - 1) as mpmath's quadrature of f, no antiderivative."""
    import mpmath
    net = network_from_case(case)
    energy = SpringEnergy(net, law_from_spec(case["law"]))
    fixed = np.zeros(net.n_nodes, bool)
    fixed[case["boundary"]["fixed"]] = True
    x0 = np.array(case["boundary"]["initial_positions"], float)
    x0[fixed] = case["boundary"]["fixed_positions"]
    res = minimize(energy, x0, fixed, rtol=1e-13, atol=1e-14, max_iter=200)
    assert res.success, res
    x = res.positions
    with mpmath.workdps(40):
        f = energy.law.mp.f
        total = mpmath.mpf(0)
        for i, j in net.bonds:
            d = [mpmath.mpf(float(x[j, c])) - mpmath.mpf(float(x[i, c])) for c in range(3)]
            total += mpmath.quad(f, [0, mpmath.sqrt(sum(v * v for v in d)) - 1])
    return energy, x, total


@pytest.mark.parametrize("case", _lattice_cases(), ids=lambda c: c["id"])
def test_shipped_energies_hold_every_printed_digit(case):
    """The shipped energy is the 40-digit energy at the equilibrium rounded once to float64 (a float64
    sum of E, -x - log1p(-x) on the buckling branch, was 1.9e-14 off); the provider computes it so."""
    import math
    import mpmath
    energy, x, exact = _equilibrium_and_energy_at_40_digits(case)
    shipped = case["outputs"]["energy"]
    with mpmath.workdps(40):
        assert abs(mpmath.mpf(shipped) - exact) <= mpmath.mpf(math.ulp(shipped)) / 2, (shipped, exact)
    from lattice.run.provider import exact_energy
    assert exact_energy(energy, x) == float(exact)
