import numpy as np
import pytest

from nsim_theory.errors import NsimError
from lattice import GeometryError, fcc_box, fcc_sphere, prune, straight_runs
from lattice.network.geometry import Network


def test_fcc_sphere_counts_and_neighbour_distance():
    net = fcc_sphere(4.0)
    d = np.linalg.norm(net.bond_vectors(), axis=1)
    assert np.allclose(d, 1.0)
    # interior nodes have the full FCC coordination of 12
    r = np.linalg.norm(net.positions, axis=1)
    assert np.all(net.degree()[r < 3.0] == 12)
    # density: 4 nodes per cubic cell of side sqrt(2)
    assert abs(net.n_nodes / (4 / 3 * np.pi * 4.0 ** 3) - np.sqrt(2)) < 0.15


def test_fcc_box_is_periodic_and_regular():
    net = fcc_box(3)
    assert net.n_nodes == 4 * 27 and net.n_bonds == 6 * net.n_nodes
    assert np.all(net.degree() == 12)
    assert np.allclose(np.linalg.norm(net.bond_vectors(), axis=1), 1.0)


def test_same_seed_same_bytes_and_different_seed_differs():
    a = fcc_sphere(6.0, fiber_length=5, dilution=0.05, seed=3)
    b = fcc_sphere(6.0, fiber_length=5, dilution=0.05, seed=3)
    c = fcc_sphere(6.0, fiber_length=5, dilution=0.05, seed=4)
    assert a.fingerprint() == b.fingerprint()
    assert a.fingerprint() != c.fingerprint()


@pytest.mark.parametrize("lf", [1, 3, 6, 10])
def test_fiber_length_bounds_straight_runs(lf):
    net = fcc_sphere(9.0, fiber_length=lf, seed=lf)
    runs = straight_runs(net)
    assert runs.max() == lf            # no run longer than L_f, and the bound is attained
    full = straight_runs(fcc_sphere(9.0))
    assert full.max() > lf             # the undisordered sphere has longer lines
    # about one spring in L_f + 1 is cut
    frac = net.cut_fiber / (net.n_bonds + net.cut_fiber)
    assert abs(frac - 1 / (lf + 1)) < 0.2 / (lf + 1) + 0.02


@pytest.mark.parametrize("n,lf", [(3, 2), (4, 5), (4, 3)])
def test_fiber_length_in_periodic_box(n, lf):
    net = fcc_box(n, fiber_length=lf, seed=1, prune_floppy=False)
    assert straight_runs(net).max() <= lf
    assert straight_runs(fcc_box(n)).max() == 2 * n      # uncut lines close on themselves


def test_dilution_and_pruning_leave_no_underconstrained_free_node():
    net = fcc_sphere(7.0, dilution=0.45, seed=2)
    assert net.cut_dilution > 0
    assert net.pruning.nodes_removed > 0
    deg = net.degree()
    assert np.all(deg[~net.shell] >= 3)
    raw = fcc_sphere(7.0, dilution=0.45, seed=2, prune_floppy=False)
    assert raw.n_nodes - net.n_nodes == net.pruning.nodes_removed


def test_prune_removes_dangling_chain():
    base = fcc_sphere(3.0, prune_floppy=False)
    far = np.array([[10.0, 0, 0], [11.0, 0, 0]])
    pos = np.vstack([base.positions, far])
    n = base.n_nodes
    bonds = np.vstack([base.bonds, [[0, n], [n, n + 1]]])
    lat = np.vstack([base.lattice, np.zeros((2, 3), int)])
    shell = np.concatenate([base.shell, [False, False]])
    net = Network(positions=pos, bonds=bonds, lattice=lat, shell=shell, radius=3.0)
    pruned = prune(net, anchored=shell)
    assert pruned.n_nodes == n and pruned.pruning.dangling == 2
    assert pruned.n_bonds == base.n_bonds


@pytest.mark.parametrize("kwargs", [dict(radius=1.0), dict(radius=float("nan")), dict(radius=5, fiber_length=0),
                                    dict(radius=5, fiber_length=2.5), dict(radius=5, dilution=1.0),
                                    dict(radius=5, dilution=-0.1), dict(radius=5, shell_width=6),
                                    dict(radius=5, fiber_length=3, seed=-1), dict(radius=5, fiber_length=3, seed=True),
                                    dict(radius=5, fiber_length=3, seed=2.5)])
def test_bad_sphere_arguments_raise_typed_errors(kwargs):
    with pytest.raises(GeometryError):
        fcc_sphere(**kwargs)
    assert issubclass(GeometryError, NsimError)


def test_numpy_integer_seeds_are_seeds():
    assert fcc_sphere(4.0, fiber_length=3, seed=np.int64(7)).n_bonds == fcc_sphere(4.0, fiber_length=3, seed=7).n_bonds


def test_bad_box_arguments():
    with pytest.raises(GeometryError):
        fcc_box(1)
    with pytest.raises(GeometryError):
        fcc_box(3, fiber_length=-1)


def test_network_arrays_are_read_only():
    net = fcc_sphere(3.0)
    with pytest.raises(ValueError):
        net.positions[0, 0] = 1.0


def test_a_network_too_big_for_memory_is_refused_before_allocating(monkeypatch):
    # radius 1e9 reached np.meshgrid: "broadcast dimensions too large"; 1e4 asked for 165 TiB
    for radius in (1e4, 1e9, 1e300):
        with pytest.raises(GeometryError, match="nodes"):
            fcc_sphere(radius)
    for n in (3000, 10 ** 200):
        with pytest.raises(GeometryError, match="nodes"):
            fcc_box(n)
    import lattice.network.geometry as geometry
    monkeypatch.setattr(geometry, "available_memory", lambda: 10 * 2 ** 20)     # 10 MiB free
    with pytest.raises(GeometryError, match=r"more than the 0.01 GiB free"):
        fcc_sphere(12.0)
    fcc_sphere(6.0)                                                            # 1.3 MB to build: fits


def test_the_build_memory_estimate_bounds_what_the_builders_allocate():
    import math
    import tracemalloc
    from lattice.network.geometry import BUILD_BYTES_PER_NODE, VOLUME_PER_NODE
    for build, nodes in ((lambda: fcc_sphere(14.0, fiber_length=6, seed=1),
                          4 / 3 * math.pi * 14.0 ** 3 / VOLUME_PER_NODE),
                         (lambda: fcc_box(12, fiber_length=6, seed=1), 4 * 12 ** 3)):
        tracemalloc.start()
        try:
            build()
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert 0.5 * nodes * BUILD_BYTES_PER_NODE < peak <= nodes * BUILD_BYTES_PER_NODE
