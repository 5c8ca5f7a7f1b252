"""VTK export: the file reads back with meshio with the network's nodes, bonds and fields, and
each field matches an independent computation from the points and cells read back."""

from __future__ import annotations

import math

import meshio
import numpy as np
import pytest

from lattice.scenes import ellipsoid_cell, pinned_sphere
from lattice.run.vtk import write_scene_vtk, write_vtk
from nsim_theory.errors import DomainError

MU = 50.0
V = 1.0 / math.sqrt(2.0)     # volume per FCC node, nearest-neighbour distance 1

POINT_FIELDS = {"displacement", "k_lin", "probe_direction", "stress", "sigma_rr", "force", "residual",
                "fixed", "shell", "body"}
CELL_FIELDS = {"tension", "extension", "length", "body_bond"}


@pytest.fixture(scope="module")
def sphere():
    res = pinned_sphere(5.0, 0.3, cell_radius=1.6, fiber_length=4, seed=0, probes=3, margin=1.0, mu=MU)
    assert res.success
    return res


@pytest.fixture(scope="module")
def cell():
    res = ellipsoid_cell(6.0, 0.3, semi_axes=(2.5, 1.0, 1.0), fiber_length=4, seed=0, probes=2, margin=1.0, mu=MU)
    assert res.success
    return res


def _independent(points, bonds):
    """Tensions, local stress and net node forces from the points and bonds alone (loops, np.add.at)."""
    d = points[bonds[:, 1]] - points[bonds[:, 0]]
    length = np.sqrt((d * d).sum(axis=1))
    tension = np.expm1(MU * (length - 1.0))           # f(x) = exp(mu x) - 1
    tensor = tension[:, None, None] * np.einsum("bi,bj->bij", d, d) / length[:, None, None]
    stress = np.zeros((len(points), 3, 3))
    np.add.at(stress, bonds[:, 0], tensor / (2 * V))
    np.add.at(stress, bonds[:, 1], tensor / (2 * V))
    pull = tension[:, None] * d / length[:, None]     # the force on end 0 points along d
    force = np.zeros((len(points), 3))
    np.add.at(force, bonds[:, 0], pull)
    np.add.at(force, bonds[:, 1], -pull)
    return length, tension, stress, force


def test_pinned_sphere_reads_back_with_every_field(tmp_path, sphere):
    path = write_scene_vtk(tmp_path / "scene.vtu", sphere)
    mesh = meshio.read(path)
    net = sphere.network
    assert mesh.points.shape == (net.n_nodes, 3)
    assert len(mesh.cells) == 1 and mesh.cells[0].type == "line"
    bonds = mesh.cells[0].data
    assert np.array_equal(bonds, net.bonds)
    assert set(mesh.point_data) == POINT_FIELDS and set(mesh.cell_data) == CELL_FIELDS
    pd = mesh.point_data
    cd = {k: v[0] for k, v in mesh.cell_data.items()}
    x = mesh.points
    np.testing.assert_array_equal(x, sphere.positions)
    np.testing.assert_array_equal(pd["displacement"], sphere.positions - net.positions)
    length, tension, stress, force = _independent(x, bonds)
    np.testing.assert_allclose(cd["length"], length, rtol=1e-13)
    np.testing.assert_allclose(cd["extension"], length - 1.0, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(cd["tension"], tension, rtol=1e-9, atol=1e-12)
    assert not cd["body_bond"].any()
    s = pd["stress"].reshape(-1, 3, 3)
    np.testing.assert_allclose(s, stress, rtol=1e-9, atol=1e-9 * np.abs(stress).max())
    with np.errstate(invalid="ignore"):     # the centre node: no radial direction, NaN in both
        e = x / np.linalg.norm(x, axis=1)[:, None]
    np.testing.assert_allclose(pd["sigma_rr"], np.einsum("ki,kij,kj->k", e, stress, e),
                               rtol=1e-9, atol=1e-9 * np.abs(stress).max())
    np.testing.assert_allclose(pd["force"], force, atol=1e-9 * np.abs(tension).max())
    # the fixed nodes are the shell and the contracted ball; the residual is the solver's own
    r0 = np.linalg.norm(net.positions, axis=1)
    fixed = net.shell | (r0 <= 1.6)
    np.testing.assert_array_equal(pd["fixed"].astype(bool), fixed)
    assert np.isnan(pd["residual"][fixed]).all()
    free_res = np.linalg.norm(force[~fixed], axis=1)
    np.testing.assert_allclose(pd["residual"][~fixed], free_res, atol=1e-9 * np.abs(tension).max())
    assert np.nanmax(pd["residual"]) == pytest.approx(sphere.summary()["max_residual"], rel=1e-6, abs=1e-12)
    # k_lin where probed, NaN elsewhere
    k = pd["k_lin"]
    np.testing.assert_array_equal(k[sphere.probe_nodes], sphere.k_lin)
    assert np.isnan(np.delete(k, sphere.probe_nodes)).all()
    np.testing.assert_array_equal(pd["probe_direction"][sphere.probe_nodes], sphere.probe_directions)
    assert not pd["body"].any()


def test_legacy_vtk_reads_back_too(tmp_path, sphere):
    mesh = meshio.read(write_scene_vtk(tmp_path / "scene.vtk", sphere))
    assert mesh.points.shape[0] == sphere.network.n_nodes
    assert POINT_FIELDS <= set(mesh.point_data) and CELL_FIELDS <= set(mesh.cell_data)


def test_rigid_body_is_marked(tmp_path, cell):
    mesh = meshio.read(write_scene_vtk(tmp_path / "cell.vtu", cell))
    pd = mesh.point_data
    body = np.zeros(cell.network.n_nodes, dtype=bool)
    body[cell.body_index] = True
    np.testing.assert_array_equal(pd["body"].astype(bool), body)
    bonds = mesh.cells[0].data
    inside = body[bonds[:, 0]] & body[bonds[:, 1]]
    assert inside.any()
    cd = {k: v[0] for k, v in mesh.cell_data.items()}
    np.testing.assert_array_equal(cd["body_bond"].astype(bool), inside)
    assert np.isnan(cd["tension"][inside]).all() and np.isfinite(cd["tension"][~inside]).all()
    assert np.isnan(pd["residual"][body]).all()
    # the springs attached to the body hold it: their tensions are the solver's, summed they balance
    length, tension, stress, force = _independent(mesh.points, bonds[~inside])
    np.testing.assert_allclose(pd["stress"].reshape(-1, 3, 3), stress, rtol=1e-9, atol=1e-9 * np.abs(stress).max())
    net = force[body].sum(axis=0)
    assert np.linalg.norm(net) <= 1e-6 * np.abs(force[body]).sum()


def test_bad_input_is_refused(tmp_path, sphere):
    net = sphere.network
    with pytest.raises(DomainError, match="positions"):
        write_vtk(tmp_path / "a.vtu", net, sphere.positions[:-1], sphere.params["law"])
    with pytest.raises(DomainError, match=".vtu or .vtk"):
        write_vtk(tmp_path / "a.obj", net, sphere.positions, sphere.params["law"])
    with pytest.raises(DomainError, match="fixed"):
        write_vtk(tmp_path / "a.vtu", net, sphere.positions, sphere.params["law"], fixed=np.zeros(3, dtype=bool))
    assert not list(tmp_path.iterdir())


def test_explicit_law_and_fixed_mask(tmp_path, sphere):
    """How a scene runner that knows its law and boundary calls it (``nsim scene run --out``)."""
    from nsim_theory import as_law
    net = sphere.network
    fixed = net.shell.copy()                     # deliberately not the scene's own boundary
    mesh = meshio.read(write_scene_vtk(tmp_path / "s.vtu", sphere, energy=as_law("exponential", mu=MU), fixed=fixed))
    np.testing.assert_array_equal(mesh.point_data["fixed"].astype(bool), fixed)
    assert np.isnan(mesh.point_data["residual"][fixed]).all()
    ball = np.linalg.norm(net.positions, axis=1) <= 1.6     # held by the scene: a large reaction, not free
    assert np.nanmax(mesh.point_data["residual"][ball]) > 1e3 * sphere.summary()["max_residual"]
