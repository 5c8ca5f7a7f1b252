import json

import numpy as np
import pytest

from nsim_theory.cli import main
from nsim_theory.errors import DomainError
from lattice.scenes import homogeneous_prestrain, homogeneous_prestrain_series, pinned_sphere

KEYS = ("nodes", "bonds", "wall_s", "success", "status", "message", "iterations", "energy",
        "max_residual", "max_bond_force")


def test_homogeneous_scene_end_to_end():
    res = homogeneous_prestrain(6.0, 0.05, mu=50, fiber_length=5, seed=1, probes=4, margin=2.0)
    s = res.summary()
    assert s["success"] and all(k in s for k in KEYS)
    assert len(res.k_lin) == 4 and np.all(res.k_lin > 0)
    # stretched along (111): interior local stress along (111) is tensile on average
    assert np.mean(res.stress) > 0
    assert s["max_residual"] <= 1e-8 * s["max_bond_force"]


def test_prestrain_series_stiffens():
    out = homogeneous_prestrain_series([0.02, 0.05], radius=6.0, mu=50, fiber_length=5, seed=1, probes=3,
                                       margin=2.0)
    assert all(r.success for r in out)
    assert np.median(out[1].k_lin) > np.median(out[0].k_lin)
    assert np.median(out[1].stress) > np.median(out[0].stress)


def test_pinned_sphere_scene_small():
    res = pinned_sphere(8.0, 0.2, cell_radius=3.1, fiber_length=6, seed=2, probes=3, margin=1.0)
    assert res.success, res.solve
    assert res.summary()["load_steps"][-1] == 1.0
    assert np.all(res.k_lin > 0)


def test_scene_bad_input():
    with pytest.raises(DomainError):
        pinned_sphere(8.0, 1.2)
    with pytest.raises(DomainError):
        homogeneous_prestrain(6.0, 0.05, mu=-1)


def test_cli_json_prints_one_object(capsys, tmp_path):
    rc = main(["scene", "run", "homogeneous-prestrain", "--radius", "5", "--strain", "0.03", "--mu", "50",
               "--fiber-length", "4", "--seed", "3", "--probes", "2", "--json", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    obj = json.loads(out)
    assert rc == 0 and all(k in obj for k in KEYS) and obj["success"] is True
    assert (tmp_path / "scene.json").exists() and (tmp_path / "scene.npz").exists()
    saved = np.load(tmp_path / "scene.npz")
    assert saved["positions"].shape == (obj["nodes"], 3)


def test_cli_pinned_and_bad_input(capsys):
    rc = main(["scene", "run", "pinned-sphere", "--radius", "7", "--contraction", "0.1", "--cell-radius", "2.5",
               "--probes", "0", "--json"])
    obj = json.loads(capsys.readouterr().out)
    assert rc == 0 and obj["success"] and obj["scene"] == "pinned-sphere"
    assert main(["scene", "run", "pinned-sphere", "--radius", "1"]) == 2
    assert main(["scene", "run", "pinned-sphere", "--radius", "8", "--contraction", "1.5"]) == 2
    assert "error" in capsys.readouterr().err
