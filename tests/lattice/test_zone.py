"""The nonlinear zone around a probe: which bonds an equilibrium stiffens, and how far they reach."""

import math

import numpy as np
import pytest

from lattice.measure import CurveTracer, nonlinear_zone
from lattice.network.boundaries import AXIS_111
from lattice.network.energy import SpringEnergy
from lattice.network.geometry import fcc_sphere
from nsim_theory.errors import DomainError

MU = 50.0


def _ball():
    net = fcc_sphere(6.0)
    r = np.where(net.shell, np.inf, np.linalg.norm(net.positions, axis=1))
    return net, int(np.argmin(r))


def test_one_displaced_node_stiffens_exactly_its_stretched_bonds():
    """A state built by hand: one node moved by 0.05 along x. Its bonds with a neighbour on the
    -x side stretch by about 0.05 |b_x| (exp(50 x) >= 2 needs x >= ln 2 / 50 = 0.0139); no other
    bond changes length."""
    net, node = _ball()
    energy = SpringEnergy(net, "exponential", mu=MU)
    x = net.positions.copy()
    x[node, 0] += 0.05
    zone = nonlinear_zone(energy, x, net.positions[node], level=2.0)
    # the expected bonds, from the geometry alone
    expected = []
    for i, j in net.bonds:
        if node not in (i, j):
            continue
        other = j if i == node else i
        stretched = np.linalg.norm(x[node] - x[other]) - 1.0
        if math.exp(MU * stretched) >= 2.0:
            expected.append(np.linalg.norm(0.5 * (net.positions[node] + net.positions[other]) - net.positions[node]))
    assert zone.count == len(expected) == 4          # the four neighbours with b_x = -1/sqrt(2)
    assert zone.radius(1.0) == pytest.approx(max(expected), rel=1e-12) == pytest.approx(0.5, rel=1e-12)
    assert not zone.reaches_boundary and zone.outer_fraction == 0.0


def test_the_zone_grows_with_the_probe_force_and_linear_springs_have_none():
    net, node = _ball()
    forces = [1.0, 10.0, 100.0]
    radii = []
    for law, params in (("exponential", {"mu": MU}), ("50*x", {})):
        energy = SpringEnergy(net, law, **params)
        tracer = CurveTracer(energy, net.positions, net.shell, node, AXIS_111, rtol=1e-8, retry=True,
                             cross_check=False)
        counts = []
        for f in forces:
            tracer.run([f])
            zone = nonlinear_zone(energy, tracer.state, net.positions[node])
            counts.append(zone.count)
            if law == "exponential":
                radii.append(zone.radius(0.9))
        if law == "50*x":
            assert counts == [0, 0, 0]
        else:
            # F = 1 stretches no bond to twice k0 (its tension would be ~1 per bond, and the force
            # spreads over 12); F = 100 reaches well beyond the probe's own bonds
            assert counts[0] == 0 and counts[0] < counts[1] < counts[2]
            assert radii[0] == 0.0 and radii[1] < radii[2] and radii[2] > 2.0


def test_bad_arguments_are_refused():
    net, node = _ball()
    energy = SpringEnergy(net, "exponential", mu=MU)
    with pytest.raises(DomainError, match="level"):
        nonlinear_zone(energy, net.positions, net.positions[node], level=1.0)
    with pytest.raises(DomainError, match="quantiles"):
        nonlinear_zone(energy, net.positions, net.positions[node], quantiles=(0.0,))
    with pytest.raises(DomainError, match="shape"):
        nonlinear_zone(energy, net.positions[:-1], net.positions[node])
