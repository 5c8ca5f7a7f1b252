"""The lattice half of the reference data: small seeded networks solved to equilibrium.

Each case stores everything another implementation needs (nodes, bonds, the law, which
nodes are fixed and where, the initial positions) and our outputs: the equilibrium
energy, k_lin at listed nodes and the local stress there. The energy is evaluated at the
equilibrium in mpmath (:func:`exact_energy`), so every digit it prints is exact: float64 loses
digits to cancellation in E (``-x - log1p(-x)`` on a buckling branch, ``expm1(mu x)/mu - x``). Registered in the
``nsim.reference_providers`` group, so nsim_theory finds it without importing lattice.
"""

from __future__ import annotations

import math
from typing import Callable

import mpmath
import numpy as np

from nsim_theory.errors import ConvergenceError
from nsim_theory.reference.providers import Provider
from nsim_theory.reference.theory import law_from_spec, law_spec

from ..measure import directions_to_center, linear_stiffness, local_stress
from ..network import Network, SpringEnergy, contracted_ball, fcc_sphere, fixed_shell, prestrain_111
from ..solve import minimize

__all__ = ["PROVIDER", "CASES", "ENERGY_DIGITS", "generate", "compute", "network_from_case", "exact_energy"]

#: the solver tolerance of the reference (far below the tolerances a candidate must meet)
_RTOL, _ATOL = 1e-13, 1e-14
TOLERANCE = {"energy": {"rel": 1e-8}, "k_lin": {"rel": 1e-6}}
STRESS_TOLERANCE = 1e-6      # times the largest listed stress component: the absolute tolerance
#: digits at which the equilibrium energy is evaluated before it is rounded once to float64
ENERGY_DIGITS = 40

#: (case name, description, law, law params, network args, boundary)
CASES = (
    ("homogeneous-exponential",
     "SI §3.1 in miniature: the shell of a radius-3.5 ball fixed at the (111) prestrain of SI Eq. 2 "
     "(gamma = 0.1), springs exp(10 x) - 1, fibre length 4, seed 3",
     "exponential", {"mu": 10.0}, {"radius": 3.5, "fiber_length": 4, "seed": 3},
     ("prestrain", 0.1)),
    ("contracted-buckling",
     "SI §3.2 in miniature: nodes within 1.5 of the centre shrunk by 30 %, the shell fixed, power-law "
     "stiffening springs that buckle in compression, fibre length 5, seed 7",
     "powerlaw_buckling", {"n": 3.0, "fb": 1.0}, {"radius": 4.0, "fiber_length": 5, "seed": 7},
     ("contract", 1.5, 0.3)),
)


def network_from_case(case: dict) -> Network:
    """The network of a case, from its stored nodes and bonds (not from the seed)."""
    nodes = np.asarray(case["network"]["nodes"], dtype=float)
    if case["network"]["rest_length"] != 1:
        raise ValueError("the lattice solver's springs have rest length 1")
    return Network(positions=nodes, bonds=np.asarray(case["network"]["bonds"], dtype=np.int64),
                   lattice=np.rint(nodes * math.sqrt(2.0)).astype(np.int64))


def _solve(energy: SpringEnergy, x0: np.ndarray, fixed: np.ndarray, probe: list[int], stress_nodes: list[int]):
    res = minimize(energy, x0, fixed, rtol=_RTOL, atol=_ATOL, max_iter=200)
    if not res.success:
        raise ConvergenceError(f"reference lattice case did not converge: {res.message}")
    x = res.positions
    dirs = directions_to_center(x, np.asarray(probe))
    k = linear_stiffness(energy, x, fixed, np.asarray(probe), dirs, method="direct").k
    sig = local_stress(energy, x)[stress_nodes]
    return res, x, dirs, k, sig


def exact_energy(energy: SpringEnergy, x: np.ndarray, digits: int = ENERGY_DIGITS) -> float:
    """The network's energy sum E(l - 1) at the positions ``x`` (taken as exact), bond vectors,
    lengths and the law's energy E evaluated in mpmath at ``digits`` digits, rounded once to float64."""
    x = np.asarray(x, dtype=float)
    offset = None if energy.box is None else energy.network.shifts @ energy.box
    with mpmath.workdps(digits):
        e = energy.law.mp.energy
        total = mpmath.mpf(0)
        for b, (i, j) in enumerate(energy.network.bonds):
            d = [mpmath.mpf(float(x[j, c])) - mpmath.mpf(float(x[i, c]))
                 + (0 if offset is None else mpmath.mpf(float(offset[b, c]))) for c in range(3)]
            total += e(mpmath.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) - 1)
        return float(total)


def _outputs(energy: SpringEnergy, res, dirs, k, sig, probe, stress_nodes) -> dict:
    return {"energy": exact_energy(energy, res.positions),
            "k_lin": [{"node": int(n), "direction": [float(v) for v in d], "k": float(kk)}
                      for n, d, kk in zip(probe, dirs, k)],
            "local_stress": [{"node": int(n), "stress": s.tolist()} for n, s in zip(stress_nodes, sig)],
            "max_residual": float(res.max_residual)}


def _case(name, description, law_name, params, net_args, boundary) -> dict:
    net = fcc_sphere(net_args["radius"], fiber_length=net_args["fiber_length"], seed=net_args["seed"])
    energy = SpringEnergy(net, law_name, **params)
    if boundary[0] == "prestrain":
        bnd = fixed_shell(net, prestrain_111(boundary[1]))
        how = f"shell fixed at x = F X, F = I + Q diag(g, -g/2, -g/2) Q^T along (111), g = {boundary[1]}"
    else:
        bnd = contracted_ball(net, boundary[1], boundary[2])
        how = (f"shell fixed at rest; nodes within {boundary[1]} of the origin fixed at (1 - {boundary[2]}) X; "
               "free nodes start from the linear-elastic radial guess")
    fixed = bnd.fixed
    rng = np.random.default_rng(net_args["seed"])
    free = np.flatnonzero(~fixed)
    inner = free[np.argsort(np.linalg.norm(net.positions[free], axis=1), kind="stable")]
    probe = sorted(int(i) for i in rng.choice(inner[: max(4, len(inner) // 2)], 4, replace=False))
    stress_nodes = sorted(set(probe) | {int(i) for i in rng.choice(free, 4, replace=False)})
    res, x, dirs, k, sig = _solve(energy, np.array(bnd.positions), fixed, probe, stress_nodes)
    tol = dict(TOLERANCE, local_stress={"abs": float(f"{STRESS_TOLERANCE * np.abs(sig).max():.3g}")})
    return {"id": f"lattice/{name}", "kind": "lattice", "description": description,
            "law": law_spec(energy.law, law_name), "tolerance": tol,
            "network": {"nodes": net.positions.tolist(), "bonds": net.bonds.tolist(), "rest_length": 1,
                        "seed": net_args["seed"],
                        "construction": {"builder": "lattice.fcc_sphere", **net_args}},
            "boundary": {"fixed": [int(i) for i in np.flatnonzero(fixed)],
                         "fixed_positions": bnd.positions[fixed].tolist(),
                         "initial_positions": bnd.positions.tolist(), "description": how},
            "outputs": _outputs(energy, res, dirs, k, sig, probe, stress_nodes)}


def generate(quick: bool = False, progress: Callable[[str], None] | None = None) -> list[dict]:
    """Every lattice case (``quick`` makes no difference: they are small)."""
    out = []
    for spec in CASES:
        if progress:
            progress(f"lattice/{spec[0]}")
        out.append(_case(*spec))
    return out


def compute(case: dict) -> dict:
    """Solve the case again from its stored inputs with this package's solver."""
    net = network_from_case(case)
    energy = SpringEnergy(net, law_from_spec(case["law"]))
    fixed = np.zeros(net.n_nodes, dtype=bool)
    fixed[case["boundary"]["fixed"]] = True
    x0 = np.asarray(case["boundary"]["initial_positions"], dtype=float).copy()
    x0[fixed] = np.asarray(case["boundary"]["fixed_positions"], dtype=float)
    probe = [k["node"] for k in case["outputs"]["k_lin"]]
    stress_nodes = [s["node"] for s in case["outputs"]["local_stress"]]
    res = minimize(energy, x0, fixed, rtol=_RTOL, atol=_ATOL, max_iter=200)
    if not res.success:
        raise ConvergenceError(f"{case['id']}: the solver did not converge: {res.message}")
    dirs = np.asarray([k["direction"] for k in case["outputs"]["k_lin"]], dtype=float)
    k = linear_stiffness(energy, res.positions, fixed, np.asarray(probe), dirs, method="direct").k
    sig = local_stress(energy, res.positions)[stress_nodes]
    return {**case, "outputs": _outputs(energy, res, dirs, k, sig, probe, stress_nodes)}


PROVIDER = Provider("lattice", ("lattice",), generate, compute)
