"""A cell that does not fit its sphere is refused; a non-physical relaxed scene never reports success;
one definition of the local residual."""

import math

import numpy as np
import pytest

from nsim_theory.cli import main
from nsim_theory.errors import DomainError
from lattice.scenes import checks as scene_checks
from lattice.network.energy import SpringEnergy
from lattice.network.geometry import GeometryError, fcc_sphere
from lattice.scenes import SceneGeometryError, cell_strain, check_scene, physical_flags
from lattice.scenes import PRESETS, ellipsoid_cell, homogeneous_prestrain, pinned_sphere, run_scene


# ----------------------------------------------------------------------------- refusals
@pytest.mark.parametrize("call", [
    lambda: pinned_sphere(8.0),                                    # the lead's case: 5.1 cell in R = 8
    lambda: pinned_sphere(12.0, 0.55, cell_radius=6.5),            # cell strain 0.65
    lambda: pinned_sphere(8.0, 0.05, cell_radius=5.6),             # sane strain, 1.4 spacings to the shell
    lambda: pinned_sphere(8.0, 0.3, cell_radius=0.8),              # the centre node alone: nothing contracts
    lambda: pinned_sphere(8.0, 0.0, cell_radius=2.0),              # no contraction
    lambda: pinned_sphere(8.0, 1.0, cell_radius=2.0),
    lambda: pinned_sphere(8.0, 0.3, cell_radius=2.0, probes=5, margin=5.5),   # no room for a probe
    lambda: ellipsoid_cell(10.0),                                  # the paper's 14.2-long cell in R = 10
    lambda: ellipsoid_cell(8.0, 0.0, semi_axes=(3.0, 1.2, 1.2)),
    lambda: ellipsoid_cell(8.0, -0.2, semi_axes=(3.0, 1.2, 1.2)),
    lambda: homogeneous_prestrain(8.0, 0.0),
    lambda: homogeneous_prestrain(8.0, 0.9),                       # bonds stretched by 0.58
    lambda: homogeneous_prestrain(8.0, 0.1, probes=4, margin=8.0),
])
def test_library_scenes_refuse_a_geometry_that_cannot_work(call):
    with pytest.raises(SceneGeometryError) as info:
        call()
    assert isinstance(info.value, DomainError) and isinstance(info.value, GeometryError)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("call", [
    lambda: pinned_sphere(-3.0, 0.55, cell_radius=2.0),            # the sphere's own radius check, first
    lambda: ellipsoid_cell(float("nan"), 0.5, semi_axes=(3.0, 1.2, 1.2)),
    lambda: homogeneous_prestrain(1.0, 0.1),
])
def test_a_radius_no_sphere_can_have_is_refused_as_such(call):
    with pytest.raises(SceneGeometryError, match="radius must be a finite number >= 2 lattice units"):
        call()


def test_the_rule_in_numbers():
    # c a / (R - a): the paper's geometry 0.1375; the lead's R = 8 case 0.98
    assert cell_strain(0.55, 5.1, 25.5) == pytest.approx(0.1375)
    assert cell_strain(0.55, 5.1, 8.0) == pytest.approx(0.967, abs=1e-3)
    # every preset fits (their scenes must run)
    for scene, presets in PRESETS.items():
        for name, p in presets.items():
            run_scene_params = dict(p)
            if "cell_radius" in p:
                scene_checks.check_pinned_sphere(p["radius"], p["contraction"], p["cell_radius"], margin=p["margin"],
                                                 probes=p["probes"])
            elif "semi_axes" in p:
                scene_checks.check_ellipsoid_cell(p["radius"], p["contraction"], p["semi_axes"], margin=p["margin"],
                                                  probes=p["probes"])
            for g in run_scene_params.get("prestrains", ()):
                scene_checks.check_prestrain(p["radius"], g, margin=p["margin"], probes=p["probes"])


def test_check_scene_uses_the_signature_defaults():
    with pytest.raises(SceneGeometryError, match="does not fit"):
        check_scene(pinned_sphere, {"radius": 8.0})                # default cell 5.1, contraction 0.55
    check_scene(pinned_sphere, {"radius": 8.0, "cell_radius": 1.6, "margin": 1.0})
    check_scene(lambda **kw: None, {"radius": -1})                 # not a scene of SCENES: unchecked


def test_sweep_refuses_before_running(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["scene", "sweep", "lattice.scenes.builders:pinned_sphere", "--radius", "8", "--seeds", "0",
                 "--jobs", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "does not fit" in err and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("args, words", [
    (["--param", "radius=8", "--param", "cell_radius=5.1"], "does not fit"),
    (["--param", "contraction=0"], "(0, 1)"),
    (["--param", "cell_radius=0.5"], "centre node"),
    (["--param", "margin=9"], "no probe node"),
])
def test_scene_run_refuses_with_one_line(args, words, capsys, tmp_path):
    assert main(["scene", "run", "pinned-sphere", *args, "--cache", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err
    assert not any(tmp_path.iterdir())          # refused before the reference or calibration ran


def test_run_scene_refuses_an_ellipsoid_that_does_not_fit(tmp_path):
    with pytest.raises(SceneGeometryError):
        run_scene("ellipsoid-cell", "quick", params={"semi_axes": (5.8, 1.2, 1.2)}, cache_dir=tmp_path)
    with pytest.raises(SceneGeometryError):
        run_scene("homogeneous-prestrain", "quick", params={"prestrains": (0.01, 0.0)}, cache_dir=tmp_path)


# ----------------------------------------------------------------------------- flags after the run
def test_the_leads_case_is_flagged_when_the_refusal_is_bypassed(monkeypatch):
    """R = 8 with the default 5.1 cell: the minimiser 'converges' with bond forces ~1e30; without
    the geometry check the result must still not report success."""
    monkeypatch.setattr("lattice.scenes.builders.check_pinned_sphere", lambda *a, **k: None)
    res = pinned_sphere(8.0, probes=0)
    s = res.summary()
    assert s["max_bond_force"] > 1e20 and res.max_bond_strain > 1.0
    assert not res.success and s["success"] is False
    assert any("non-physical" in f for f in res.flags) and "non-physical" in s["message"]


def test_physical_flags_by_hand():
    net = fcc_sphere(5.0, fiber_length=4, seed=0)
    fixed = net.shell

    class Solve:                                  # a converged solve, as the minimiser reports it
        success = True
        max_bond_force = 10.0
        relative_residual = 1e-10

    stretched = net.positions * 1.6               # every bond 60 % longer
    assert any("stretched by 0.6" in f for f in physical_flags(net, stretched, fixed, Solve()))
    assert physical_flags(net, net.positions * 1.2, fixed, Solve()) == ()
    Solve.relative_residual = 3.3                 # "converged" by the absolute tolerance at rest
    assert any("no stress" in f for f in physical_flags(net, net.positions, fixed, Solve()))
    Solve.relative_residual, Solve.max_bond_force = 1e-10, math.inf
    assert physical_flags(net, net.positions, fixed, Solve())[0].startswith("non-finite")


def test_linear_springs_stretched_past_the_limit_are_the_controls_answer_not_a_flag():
    """The paper's linear control keeps the force k0 * strain at any strain: bonds next to a 55 %
    cell reach 0.65 at R = 10 (0.95 at R = 55) with forces of k0 * strain, a valid minimum. The
    strain flag is for stiffening laws (7e10 at strain 0.5 for mu = 50)."""
    from nsim_theory import Law
    res = pinned_sphere(10.0, 0.55, cell_radius=2.0, fiber_length=22, seed=0, probes=0, law=Law("50*x"))
    assert res.max_bond_strain > 0.5 and res.success and res.flags == ()
    net = fcc_sphere(5.0, fiber_length=4, seed=0)

    class Solve:
        success, max_bond_force, relative_residual = True, 30.0, 1e-10
    stretched = net.positions * 1.6
    assert physical_flags(net, stretched, net.shell, Solve(), Law("50*x")) == ()
    assert physical_flags(net, stretched, net.shell, Solve(), Law("exp(50*x) - 1"))


def test_a_fitting_scene_reports_its_bond_strain_and_succeeds():
    res = pinned_sphere(8.0, 0.3, cell_radius=2.6, fiber_length=6, seed=0, probes=0)
    assert res.success and res.flags == ()
    # the measured rule: the largest bond strain is about c a / (R - a) (0.144 here)
    assert 0.8 * cell_strain(0.3, 2.6, 8.0) < res.max_bond_strain < 1.5 * cell_strain(0.3, 2.6, 8.0)
    assert res.summary()["max_bond_strain"] == res.max_bond_strain


def test_most_probes_beyond_the_reference_is_no_success():
    from lattice.scenes.runners import _coverage_flag
    assert _coverage_flag(np.array(["ok"] * 6 + ["beyond_reference"] * 4)) is None
    msg = _coverage_flag(np.array(["ok"] * 4 + ["beyond_reference"] * 6))
    assert msg and "6 of 10" in msg


# ----------------------------------------------------------------------------- one local residual
def _local_by_loops(energy, x, free, floor=0.0):
    """Node by node over an adjacency dict (another route than the sorted reduceat)."""
    ev = energy.evaluate(x)
    scale: dict[int, float] = {}
    for (i, j), t in zip(energy.network.bonds.tolist(), np.abs(ev.tension).tolist()):
        scale[i] = max(scale.get(i, 0.0), t)
        scale[j] = max(scale.get(j, 0.0), t)
    worst = 0.0
    for i, s in scale.items():
        if free[i]:
            g = float(np.linalg.norm(ev.gradient[i]))
            s = max(s, floor)
            worst = max(worst, g / s if s > 0 else (math.inf if g > 0 else 0.0))
    return worst


def test_one_local_residual_for_the_minimiser_and_the_scenes():
    from lattice.network import equilibrium
    from lattice.nsim import metrics
    from lattice.solve import newton as solver
    assert not hasattr(solver, "_local_residual_function")          # the copy is gone
    res = pinned_sphere(8.0, 0.3, cell_radius=2.6, fiber_length=6, seed=1, probes=0, rtol=1e-6)
    net = res.network
    energy = SpringEnergy(net, "exponential", mu=50.0)
    from lattice.network.boundaries import contracted_ball
    fixed = contracted_ball(net, 2.6, 0.3).fixed
    x = np.asarray(res.positions)
    out = res.solve.result
    # the minimiser's number is the shared definition with its floor atol / local_rtol ...
    assert out.max_local_residual == pytest.approx(_local_by_loops(energy, x, ~fixed, 1e-12 / out.local_rtol),
                                                   rel=1e-12)
    # ... and the scenes' is the same function at the minimiser's default floor (1e-12 / 1e-6)
    assert metrics.max_local_residual(energy, x, fixed) == pytest.approx(_local_by_loops(energy, x, ~fixed, 1e-6),
                                                                         rel=1e-12)
    assert equilibrium.max_local_residual(energy, x, fixed) == metrics.max_local_residual(energy, x, fixed)
    # a node whose bonds carry (next to) no force but which feels a net force is far from equilibrium
    ext = np.zeros_like(x)
    free = np.nonzero(~fixed)[0]
    ext[free[0]] = [1.0, 0.0, 0.0]
    rest = np.asarray(net.positions)
    assert equilibrium.max_local_residual(energy, rest, fixed, external=ext) == pytest.approx(1e6)   # 1 / floor
    # at rest: rounding noise under the floor (without a floor, noise over noise reads O(1))
    assert equilibrium.max_local_residual(energy, rest, fixed) < 1e-6
    assert equilibrium.max_local_residual(energy, rest, fixed, floor=0.0) > 1e-3


# ----------------------------------------------------------------------------- Fig. 3c's classes
def test_along_the_axis_means_past_the_tip():
    """Fig. 3c's stiffening along the axis is read past the cell's tips. A 30-degree cone from the
    centre also held the body's flanks, and its nearest probes read no stiffening at all (R = 15.5,
    the default preset: k_lin/k0 = 0.94 against 1.25 without contraction; past the tips 1e4-5e4)."""
    ax = (4.6, 0.92, 0.92)
    res = ellipsoid_cell(10.0, 0.5, semi_axes=ax, fiber_length=10, seed=0, probes=-1, margin=2.0,
                         whole_plane=True, baseline=True)
    assert res.success
    axis = np.ones(3) / np.sqrt(3.0)
    z = np.abs(res.network.positions[res.probe_nodes] @ axis)
    along = res.probe_class == "along"
    assert along.sum() >= 6 and np.all(z[along] > ax[0])
    near = np.nonzero(along)[0][np.argsort(res.distance[along])[:3]]
    assert np.median(res.k_lin[near]) > 10 * np.median(res.k_lin_baseline[near])
