"""The 3D claims: the machinery (intervals over seeds, checks that decide or stay open), each
claim's number recomputed from the stored records by a route of its own (numpy on the npz files),
the Lamé control against its closed form, and a quick-preset run made now against the stored
records, with tolerances from the spread between the stored seeds.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from lattice.nsim import binned_decay, isotropic_moduli
from lattice.scenes import read_records
from lattice.verdicts import (REGISTRY, Estimate, at_least, judge, load_records, over_seeds, scenes_needed,
                              verdict_from, verdicts_from_records, within)
from nsim_theory.cli import main
from nsim_theory.errors import DataError

RECORDS = Path(__file__).resolve().parents[2] / "docs" / "records"
QUICK = "quick"


def _npz(scene: str, seed: int) -> dict:
    with np.load(RECORDS / scene / QUICK / f"seed-{seed}.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _summary(scene: str, seed: int) -> dict:
    return json.loads((RECORDS / scene / QUICK / f"seed-{seed}.json").read_text())["data"]


def _seeds(scene: str) -> list[int]:
    return sorted(int(p.stem.split("-")[1]) for p in (RECORDS / scene / QUICK).glob("seed-*.json"))


@pytest.fixture(scope="module")
def stored():
    return {v.id: v for v in verdicts_from_records(RECORDS, [QUICK])}


# ----------------------------------------------------------------------------- the machinery
def test_an_interval_over_seeds_is_students_t():
    est = over_seeds([1.0, 2.0, 3.0, math.nan], [0, 1, 2, 3])
    t = 0.95 * math.sqrt(2 / (1 - 0.95 ** 2))     # Student t, 2 dof: F(t) = 1/2 + t / (2 sqrt(2 + t²)) = 0.975
    half = t / math.sqrt(3)                      # t · s / sqrt(n), s = 1
    assert est.seeds == (0, 1, 2) and est.value == 2.0
    assert est.interval == pytest.approx((2.0 - half, 2.0 + half), rel=1e-12)


def test_a_lone_seed_uses_its_own_interval_or_its_value():
    assert over_seeds([0.8], [4], own_interval=(0.7, 0.9)).interval == (0.7, 0.9)
    lone = over_seeds([0.8], [4])
    assert at_least(lone, 0.5, "x").passed is True and at_least(lone, 0.9, "x").passed is False


def test_a_check_passes_fails_or_stays_open_by_the_whole_interval():
    def est(lo, hi):
        return Estimate((lo + hi) / 2, (lo, hi), (), (0, 1), "t")
    assert at_least(est(0.91, 0.95), 0.9, "f").passed is True
    assert at_least(est(0.5, 0.89), 0.9, "f").passed is False
    assert at_least(est(0.85, 0.95), 0.9, "f").passed is None
    assert within(est(1.6, 2.4), 1.5, 2.5, "p").passed is True
    assert within(est(2.6, 3.0), 1.5, 2.5, "p").passed is False
    assert within(est(2.2, 2.8), 1.5, 2.5, "p").passed is None
    checks = [at_least(est(0.91, 0.95), 0.9, "a"), at_least(est(0.85, 0.95), 0.9, "b")]
    assert verdict_from(checks) == "undecided"
    assert verdict_from(checks + [at_least(est(0.5, 0.6), 0.9, "c")]) == "deviates"
    assert verdict_from(checks[:1]) == "holds" and verdict_from([]) == "undecided"


# ----------------------------------------------------------------------------- numbers by another route
def _fig3e_fraction(a: dict, k0: float) -> float:
    m = (a["probe_class"] == "along") & (a["probe_flag"] == "ok") & (a["probe_k_lin"] >= 2 * k0)
    q = a["probe_sigma_nsim"][m] / a["probe_sigma_true"][m]
    q = q[np.isfinite(q) & (q > 0)]
    return float(np.mean(np.abs(np.log(q)) <= math.log(2)))


def test_fig3e_is_the_along_probes_in_the_nonlinear_regime(stored):
    seeds = _seeds("ellipsoid-cell")
    fr = [_fig3e_fraction(_npz("ellipsoid-cell", s), _summary("ellipsoid-cell", s)["k0"]) for s in seeds]
    v = stored["fig3e"].outcome
    assert v.ours.value == pytest.approx(np.mean(fr), abs=1e-12)
    assert v.ours.seeds == tuple(seeds)


def test_fig3c_ratio_is_along_over_across_nearest_the_cell(stored):
    def near(a, cls, k0):
        idx = np.nonzero((a["probe_class"] == cls) & np.isfinite(a["probe_k_lin"]))[0]
        idx = idx[np.argsort(a["probe_r"][idx])[:3]]
        return float(np.median(a["probe_k_lin"][idx])) / k0
    ratios = []
    for s in _seeds("ellipsoid-cell"):
        a, k0 = _npz("ellipsoid-cell", s), _summary("ellipsoid-cell", s)["k0"]
        ratios.append(near(a, "along", k0) / near(a, "perpendicular", k0))
    # ratios of seeds differ by factors: their geometric mean, and the t interval of the logs
    est = stored["fig3c.along_vs_across"].outcome.ours
    assert est.value == pytest.approx(np.exp(np.mean(np.log(ratios))), rel=1e-12)
    half = stats.t.ppf(0.975, len(ratios) - 1) * np.std(np.log(ratios), ddof=1) / np.sqrt(len(ratios))
    assert est.interval == pytest.approx((est.value * np.exp(-half), est.value * np.exp(half)), rel=1e-12)


def test_si33_correlations_and_regression_by_numpy(stored):
    rho_kr, rho_ks, slope = [], [], []
    for s in _seeds("pinned-sphere"):
        a = _npz("pinned-sphere", s)
        k, r, st = a["probe_k_lin"], a["probe_r"], a["probe_sigma_true"]
        good = (k > 0) & (r > 0) & np.isfinite(k)
        rho_kr.append(np.corrcoef(np.log(k[good]), np.log(r[good]))[0, 1])
        good = (k > 0) & (st > 0) & np.isfinite(k)
        rho_ks.append(np.corrcoef(np.log(k[good]), np.log(st[good]))[0, 1])
        ok = (a["probe_flag"] == "ok") & (st > 0) & (a["probe_sigma_nsim"] > 0)
        slope.append(np.polyfit(np.log(a["probe_sigma_nsim"][ok]), np.log(st[ok]), 1)[0])
    assert stored["si.3.3.rho_klin_r"].outcome.ours.value == pytest.approx(np.mean(rho_kr), rel=1e-9)
    assert stored["si.3.3.rho_klin_sigma"].outcome.ours.value == pytest.approx(np.mean(rho_ks), rel=1e-9)
    assert stored["si.3.3.regression_exponent"].outcome.ours.value == pytest.approx(np.mean(slope), rel=1e-9)


def test_si31_factor_is_the_geometric_mean_at_large_stress(stored):
    vals = []
    for s in _seeds("homogeneous-prestrain"):
        a = _npz("homogeneous-prestrain", s)
        ok = (a["probe_flag"] == "ok") & (a["probe_sigma_true"] > 0)
        big = ok & (a["probe_sigma_true"] >= np.median(a["probe_sigma_true"][ok]))
        vals.append(stats.gmean(a["probe_sigma_nsim"][big] / a["probe_sigma_true"][big]))
    assert stored["si.3.1.factor"].outcome.ours.value == pytest.approx(np.mean(vals), rel=1e-9)


def test_the_lame_control_is_the_closed_form_of_the_clamped_shell(stored):
    """σ_rr = 3Kα − 4Gβ/r³ with u(r) = αr + β/r², u(R) = 0 and u(a) = −c·a, written here anew."""
    ps = []
    for s in _seeds("pinned-sphere"):
        a, summ = _npz("pinned-sphere", s), _summary("pinned-sphere", s)
        par = summ["params"]
        cell, big, c = par["cell_radius"], par["radius"], par["contraction"]
        alpha = c * cell ** 3 / (big ** 3 - cell ** 3)
        beta = -alpha * big ** 3
        K, G = isotropic_moduli(summ["k0"])
        r = a["probe_r"]
        sigma = 3 * K * alpha - 4 * G * beta / r ** 3
        edges = np.geomspace(r.min(), r.max() * (1 + 1e-9), 9)
        ps.append(binned_decay(r, sigma, bins=edges, n_boot=0).p)
    lame = stored["si.fig7e"].outcome.controls["Lamé"]
    assert lame.value == pytest.approx(np.mean(ps), rel=1e-9)
    assert 2.0 < lame.value < 3.5          # A + B/r^3 over these bins: between flat and r^-3


# ----------------------------------------------------------------------------- a run made now
def _claim_values(verdicts) -> dict[str, float]:
    return {v.id: v.outcome.ours.per_seed[0] for v in verdicts if v.outcome.ours is not None and v.outcome.ours.n}


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """`nsim verify --scenes-only --preset quick --seeds 0` from an empty cache, its records kept."""
    out = tmp_path_factory.mktemp("fresh-records")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["verify", "--scenes-only", "--preset", QUICK, "--seeds", "0", "--write-records", str(out),
                     "--json"]) == 0
    return out, json.loads(buf.getvalue())


_ARRAYS = ("probe_r", "probe_k_lin", "probe_sigma_true", "probe_sigma_nsim", "probe_flag", "probe_class",
           "probe_k_lin_baseline", "linear_stress", "reference_k_nl")


def test_a_quick_run_now_reproduces_the_stored_seed(fresh):
    fresh, _ = fresh
    for scene in scenes_needed():
        new, old = read_records(fresh, scene, QUICK)[0], read_records(RECORDS, scene, QUICK)[0]
        if "k0" in old.summary:
            assert new.summary["k0"] == pytest.approx(old.summary["k0"], rel=1e-6), scene
        for name in _ARRAYS:
            if name not in old.arrays:
                continue
            a, b = new.arrays[name], old.arrays[name]
            if a.dtype.kind == "U":
                assert (a == b).all(), (scene, name)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-12, err_msg=f"{scene} {name}")


def test_a_quick_run_now_gives_each_claim_within_the_seeds_spread(fresh, stored):
    folder, printed = fresh
    again = verdicts_from_records(folder, [QUICK])
    assert [d["verdict"] for d in printed] == [v.verdict for v in again]      # the kept records judge alike
    new = _claim_values(again)
    for cid, v in stored.items():
        ours = v.outcome.ours
        if ours is None or ours.n < 2 or cid not in new:
            continue
        spread = float(np.std(ours.per_seed, ddof=1))
        tol = max(0.2 * spread, 1e-9 * abs(ours.per_seed[0]))
        assert abs(new[cid] - ours.per_seed[0]) <= tol, (cid, new[cid], ours.per_seed[0], tol)


# ----------------------------------------------------------------------------- records and the command line
def test_a_damaged_record_is_refused_naming_its_file(tmp_path):
    shutil.copytree(RECORDS / "pinned-sphere" / QUICK, tmp_path / "pinned-sphere" / QUICK)
    target = tmp_path / "pinned-sphere" / QUICK / "seed-0.npz"
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0xFF
    target.write_bytes(bytes(data))
    with pytest.raises(DataError, match="seed-0.npz"):
        load_records(tmp_path, QUICK, ["pinned-sphere"])


def test_a_claim_without_its_scene_is_undecided_and_says_why(tmp_path):
    shutil.copytree(RECORDS / "pinned-sphere" / QUICK, tmp_path / "pinned-sphere" / QUICK)
    v = {x.id: x for x in judge(load_records(tmp_path, QUICK, scenes_needed()), QUICK)}
    assert v["fig3e"].verdict == "undecided" and "ellipsoid-cell" in v["fig3e"].evidence
    assert v["si.fig7c"].verdict in ("holds", "deviates", "undecided") and v["si.fig7c"].outcome.ours is not None


def test_verify_scenes_json_from_records(capsys):
    assert main(["verify", "--scenes-only", "--records", str(RECORDS), "--preset", QUICK, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [d["id"] for d in out] == list(REGISTRY)
    for d in out:
        assert {"id", "source", "statement", "paper", "ours", "verdict", "checks", "controls", "preset",
                "selection"} <= set(d)
        assert d["verdict"] in ("holds", "deviates", "undecided")
        assert d["preset"] == QUICK
    fig = next(d for d in out if d["id"] == "fig3e")
    assert set(fig["ours"]) >= {"value", "interval", "seeds"} and fig["checks"][0]["kind"] == "numeric"


def test_verify_scenes_refuses_what_it_cannot_use(tmp_path, capsys):
    assert main(["verify", "--scenes-only", "--records", str(tmp_path / "none")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["verify", "--scenes-only", "--records", str(tmp_path)]) == 2
    assert "no scene records" in capsys.readouterr().err
    assert main(["verify", "--records", str(tmp_path)]) == 2
    assert "--scenes" in capsys.readouterr().err
    assert main(["verify", "--scenes-only", "--records", str(RECORDS), "--id", "fig9z"]) == 2
    assert "fig9z" in capsys.readouterr().err


def test_stored_records_carry_their_provenance():
    for scene in scenes_needed():
        for rec in read_records(RECORDS, scene, QUICK):
            s = rec.summary
            assert s["library_version"] and s["cache_epoch"] >= 6 and s["command"].startswith("nsim ")


def test_the_page_and_its_figures_come_from_the_records(tmp_path):
    from lattice.verdicts import PROVIDER, result_pages
    from lattice.verdicts.figures import figure_names
    page = result_pages(RECORDS)["verdicts-3d.md"]
    presets = [p for p in ("paper", "default", "quick")
               if any((RECORDS / scene / p).is_dir() for scene in ("ellipsoid-cell", "pinned-sphere"))]
    for preset in presets:
        table = page.split(f"## Preset `{preset}`")[1].split("## ")[0]
        rows = [line for line in table.splitlines() if line.startswith("| `")]
        assert [r.split("`")[1] for r in rows] == list(REGISTRY)
        for name in figure_names(preset).values():
            assert f"]({name})" in table
    docs = tmp_path / "docs"
    shutil.copytree(RECORDS, docs / "records")
    written = PROVIDER.figures(docs)
    assert sorted(p.relative_to(docs).as_posix() for p in written) == sorted(
        n for preset in presets for n in figure_names(preset).values())
    assert all(p.stat().st_size > 10_000 for p in written)
