import numpy as np
import pytest

from nsim_theory.errors import ConvergenceError, DomainError
from lattice import (SpringEnergy, fcc_sphere, finite_displacement_stiffness, force_displacement_curve,
                     linear_stiffness)


def _interior(bnd, positions, rmax=2.5):
    r = np.linalg.norm(positions, axis=1)
    return np.nonzero((~bnd.fixed) & (r < rmax))[0][:4]


def test_linear_response_matches_finite_displacement_probe(prestrained):
    energy, bnd, res = prestrained
    nodes = _interior(bnd, res.positions)
    lin = linear_stiffness(energy, res.positions, bnd.fixed, nodes, [1, 1, 1])
    assert lin.method == "direct"
    for node, k in zip(nodes, lin.k):
        probe = finite_displacement_stiffness(energy, res.positions, bnd.fixed, int(node), [1, 1, 1],
                                              k_guess=k)
        assert probe.result.success
        assert probe.displacement == pytest.approx(1e-3, rel=0.05)
        # a 1e-3 displacement is linear to about mu * 1e-3 (here 2 %)
        assert probe.k == pytest.approx(k, rel=0.03)
        assert probe.k != pytest.approx(k, rel=1e-9)         # it is a real re-minimisation
    # the prestress stiffens the network: k_lin above the unstressed value at the same nodes
    rest = linear_stiffness(energy, energy.network.positions, bnd.fixed, nodes, [1, 1, 1])
    assert np.all(lin.k > rest.k)


def test_amg_and_direct_linear_response_agree(prestrained):
    energy, bnd, res = prestrained
    nodes = _interior(bnd, res.positions)
    a = linear_stiffness(energy, res.positions, bnd.fixed, nodes, method="direct")
    b = linear_stiffness(energy, res.positions, bnd.fixed, nodes, method="amg")
    assert np.allclose(a.k, b.k, rtol=1e-7)
    assert b.cg_iterations > 0
    # default directions point at the centre
    assert np.allclose(a.directions, -res.positions[nodes] / np.linalg.norm(res.positions[nodes], axis=1)[:, None])


def test_force_displacement_curve_stiffens_and_starts_linear():
    net = fcc_sphere(4.5, fiber_length=4, seed=3)
    energy = SpringEnergy(net, "exponential", mu=20)
    fixed = net.shell
    node = int(np.argmin(np.linalg.norm(net.positions, axis=1)))
    curve = force_displacement_curve(energy, net.positions, fixed, node, [1, 1, 1],
                                     forces=np.logspace(-3, 1.5, 12))
    assert curve.success.all()
    assert np.all(np.diff(curve.displacements) > 0)
    k_lin = linear_stiffness(energy, net.positions, fixed, [node], [1, 1, 1]).k[0]
    assert curve.k_nl[0] == pytest.approx(k_lin, rel=0.02)
    assert curve.k_nl[-1] > 2 * curve.k_nl[0]           # exponential springs stiffen under load
    assert curve.stiffness(curve.forces[3]) == pytest.approx(curve.k_nl[3], rel=1e-2)


def test_probe_input_errors(prestrained):
    energy, bnd, res = prestrained
    shell_node = int(np.nonzero(bnd.fixed)[0][0])
    with pytest.raises(DomainError):
        linear_stiffness(energy, res.positions, bnd.fixed, [shell_node])
    with pytest.raises(DomainError):
        linear_stiffness(energy, res.positions, bnd.fixed, [10 ** 6])
    with pytest.raises(DomainError):
        linear_stiffness(energy, res.positions, bnd.fixed, [0], [0, 0, 0])
    with pytest.raises(DomainError):
        force_displacement_curve(energy, res.positions, bnd.fixed, 0, forces=[1.0, 0.5, 2.0, 3.0])


def test_unstable_configuration_is_refused():
    # a compressed lattice with the true Hessian: buckled, not a minimum
    net = fcc_sphere(4.0)
    energy = SpringEnergy(net, "exponential", mu=5)
    x = net.positions * 0.6
    x[net.shell] = net.positions[net.shell] * 0.6
    nodes = np.nonzero(~net.shell)[0][:2]
    with pytest.raises(ConvergenceError):
        linear_stiffness(energy, x, net.shell, nodes, method="amg")
