import json
import os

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


def test_cli_list(capsys):
    assert main(["scene", "list"]) == 0
    out = capsys.readouterr().out
    for name in ("homogeneous-prestrain", "pinned-sphere", "ellipsoid-cell", "reference-curve", "macro-calibration"):
        assert name in out
    assert main(["scene", "list", "--json"]) == 0
    assert "paper" in json.loads(capsys.readouterr().out)["pinned-sphere"]["presets"]


RUN_KEYS = ("success", "message", "decay_exponent", "decay_exponent_ci", "decay_exponent_lame",
            "decay_exponent_power_plus_constant", "regression_exponent", "regression_prefactor", "rho_klin_r",
            "rho_sigma_r", "rho_klin_sigma", "within_factor_2", "calibration_a", "outside_nsim",
            "max_local_residual", "max_bond_force", "wall_s", "timings")


def test_cli_pinned_sphere_json_and_results_file(capsys, tmp_path):
    rc = main(["scene", "run", "pinned-sphere", "--preset", "quick", "--param", "linear_control=0",
               "--param", "probes=20", "--json", "--out", str(tmp_path)])
    obj = json.loads(capsys.readouterr().out)
    assert rc == 0 and all(k in obj for k in RUN_KEYS) and obj["success"] is True
    full = json.loads((tmp_path / "pinned-sphere.json").read_text())
    assert full["params"]["probes"] == 20 and full["library_version"] and full["seed"] == 0
    assert full["command"].startswith("nsim scene run pinned-sphere --preset quick")   # not pytest's argv
    assert "ci" in full["metrics"]["within_factor_2"] and full["calibration"]["a_err"] > 0
    saved = np.load(tmp_path / "pinned-sphere.npz")
    assert saved["probe_k_lin"].shape == (20,)
    umask = os.umask(0)
    os.umask(umask)
    for name in ("pinned-sphere.json", "pinned-sphere.npz"):     # results are for others to read too
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~umask
    assert any((tmp_path / "cache").iterdir())          # reference and calibration cached
    assert (tmp_path / "pinned-sphere.vtu").exists() and obj["vtk"].endswith("pinned-sphere.vtu")
    t = obj["timings"]                                  # the probes timed beside the minimisation
    assert t["minimize_s"] > 0 and t["probes_s"] > 0 and t["probes_method"] in ("pardiso", "splu", "amg-cg")


def test_cli_bad_input(capsys):
    assert main(["scene", "run"]) == 2
    assert main(["scene", "run", "no-such-scene"]) == 2
    assert main(["scene", "run", "pinned-sphere", "--preset", "quick", "--param", "radius"]) == 2
    assert main(["scene", "run", "pinned-sphere", "--preset", "quick", "--param", "contraction=1.5",
                 "--no-cache"]) == 2
    assert main(["scene", "run", "pinned-sphere", "--preset", "quick", "--figures"]) == 2
    assert main(["scene", "run", "pinned-sphere", "--preset", "quick", "--no-cache", "--cache", "x"]) == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err


def test_a_nan_or_infinite_count_is_refused_in_one_line(capsys):
    # int(nan) and int(inf) raised ValueError / OverflowError with a traceback
    for value in ("nan", "inf"):
        assert main(["scene", "run", "macro-calibration", "--preset", "quick", "--param", f"realisations={value}",
                     "--no-cache"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "realisations must be an integer" in err


def test_a_scene_too_big_for_memory_is_refused_in_one_line_before_its_reference(capsys, tmp_path):
    # a network too big for memory: one line naming the limit, not a numpy traceback after the reference
    for name, param in (("pinned-sphere", "radius=1e9"), ("macro-calibration", "box=1e200"),
                        ("reference-curve", "radius=1e5")):
        assert main(["scene", "run", name, "--preset", "quick", "--param", param, "--cache", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 3 and err.count("nodes") == 3 and "Traceback" not in err
    assert not list(tmp_path.iterdir())        # no reference was computed first


def test_a_negative_seed_is_refused_in_one_line(capsys, tmp_path):
    # numpy's SeedSequence raised a bare ValueError with a traceback for both
    assert main(["scene", "run", "pinned-sphere", "--preset", "quick", "--seed", "-3", "--no-cache"]) == 2
    assert main(["scene", "sweep", "pinned-sphere", "--seeds", "1", "-2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and err.count("seed is an integer >= 0") == 2
    assert not list(tmp_path.iterdir())        # refused before any task ran


def test_domain_reaches_the_scene_law_and_a_bad_one_is_refused(capsys):
    from lattice.scenes.registry import _scene_law
    law = _scene_law("wlc", 50.0, {}, (-np.inf, 0.9))
    assert law.domain == (-np.inf, 0.9)
    assert _scene_law(None, 20.0, {}, (-1.0, 2.0)).domain == (-1.0, 2.0)
    assert main(["scene", "run", "pinned-sphere", "--preset", "quick", "--domain", "0.5,1", "--no-cache"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "domain" in err


def test_cli_scene_options_as_flags_at_small_radius(capsys, tmp_path):
    # `nsim scene run pinned-sphere --radius 40 --contraction 0.55 --probes 0 --json`, at R = 8
    rc = main(["scene", "run", "pinned-sphere", "--preset", "quick", "--radius", "8.5", "--contraction", "0.25",
               "--probes", "0", "--no-linear-control", "--json", "--out", str(tmp_path)])
    obj = json.loads(capsys.readouterr().out)
    assert rc == 0 and obj["success"] is True and obj["relative_residual"] <= 1e-8
    assert obj["max_local_residual"] <= 1e-6 and obj["wall_s"] > 0 and obj["peak_memory_mb"] > 0
    full = json.loads((tmp_path / "pinned-sphere.json").read_text())
    p = full["params"]
    assert p["radius"] == 8.5 and p["contraction"] == 0.25 and p["probes"] == 0 and p["linear_control"] is False


def test_cli_flags_and_param_are_one_route(capsys):
    from lattice.run.cli import preset_options
    from lattice.scenes import PRESETS
    for scene, presets in PRESETS.items():      # every preset key of every scene is a flag
        assert set(preset_options(scene)) == {k for v in presets.values() for k in v}
    assert preset_options("pinned-sphere")["probes"].kind is int
    assert preset_options("pinned-sphere")["linear_control"].kind is bool
    for extra, words in ((["--radius", "9", "--param", "radius=9"], "both"),
                         (["--radius", "abc"], "expects float"),
                         (["--probes", "1.5"], "expects int"),
                         (["--semi-axes", "1"], "unrecognized"),
                         (["--bogus"], "unrecognized")):
        assert main(["scene", "run", "pinned-sphere", "--preset", "quick", "--no-cache", *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err and "Traceback" not in err, (extra, err)
    assert main(["scene", "run", "ellipsoid-cell", "--semi-axes", "1", "2", "--no-cache"]) == 2   # needs three
    assert "expected 3" in capsys.readouterr().err
    assert main(["scene", "run", "pinned-sphere", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--radius" in out and "--no-linear-control" in out and "--no-keep-freed-memory" in out


def test_cli_reference_on_two_workers_matches_a_serial_realisation_and_shows_progress(capsys, tmp_path):
    """``--workers 2`` spreads the realisations over a spawn pool: each realisation equals the one
    computed here in-process (the same seed, serially); progress lines go to stderr, not into
    the JSON, and ``--quiet`` silences them."""
    from lattice.nsim import reference_realisation
    args = ["scene", "run", "reference-curve", "--preset", "quick", "--radius", "4", "--realisations", "2",
            "--no-cache", "--json", "--out", str(tmp_path)]
    assert main(args + ["--workers", "2"]) == 0
    captured = capsys.readouterr()
    obj = json.loads(captured.out)
    assert obj["timings"]["reference_workers"] == 2 and obj["realisations_used"] == 2
    assert "realisation 2 of at most 2 (seed 1001) done" in captured.err
    full = json.loads((tmp_path / "reference-curve.json").read_text())
    saved = np.load(tmp_path / "reference-curve.npz")
    serial = reference_realisation(full["params"]["law"], 4.0, full["params"]["fiber_length"], 1001)
    np.testing.assert_allclose(saved["reference_k_nl_each"][1], serial["k_nl"], rtol=1e-12)
    assert main(["scene", "run", "reference-curve", "--preset", "quick", "--radius", "4", "--realisations", "2",
                 "--quiet", "--no-cache"]) == 0
    assert capsys.readouterr().err == ""
    assert main(args + ["--workers", "0"]) == 2
