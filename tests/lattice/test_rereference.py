"""The 3D verdicts with another remote reference: NSIM recomputed at stored probes."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lattice.scenes import read_record, read_records
from lattice.verdicts.evaluate import presets_in, verdicts_from_records
from lattice.verdicts.pages import reference_records, reference_section
from lattice.verdicts.rereference import (judge_with_reference, read_reference_record, rereferenced_ids,
                                          with_reference)
from nsim_theory.cli import main
from nsim_theory.errors import DataError

RECORDS = Path(__file__).resolve().parents[2] / "docs" / "records"
PAPER_REFERENCE = RECORDS / "reference-curve" / "paper" / "seed-0.json"
SCENES = ("pinned-sphere", "ellipsoid-cell", "macro-calibration", "reference-curve")


def _default():
    return {s: read_records(RECORDS, s, "default") for s in SCENES}


def test_the_scenes_own_reference_gives_back_the_stored_nsim_stress():
    """Re-inferred from the record's reference and the preset's box arrays, by the route of
    rereference, against what each scene run stored from its own cached reference and box."""
    records = _default()
    own = read_record(RECORDS, "reference-curve", "default", 0)
    moved = with_reference(records, own)
    for scene in ("pinned-sphere", "ellipsoid-cell"):
        assert len(moved[scene]) == len(records[scene]) == 5
        for old, new in zip(records[scene], moved[scene]):
            a, b = old.arrays, new.arrays
            assert np.array_equal(a["probe_sigma_nsim"], b["probe_sigma_nsim"], equal_nan=True)
            assert np.array_equal(a["probe_flag"].astype(str), b["probe_flag"])
            assert new.summary["calibration_a"] == old.summary["calibration_a"]


def test_stretching_the_reference_force_axis_leaves_the_stress_unchanged():
    """F -> c F at every k_nl multiplies each F_eff by c and the factor a by 1/c (Eq. 1): sigma_NSIM
    = a F_eff must not move, while F_eff does."""
    records = _default()
    own = read_record(RECORDS, "reference-curve", "default", 0)
    c = 3.0
    stretched = replace(own, arrays=dict(own.arrays, reference_forces=c * own.arrays["reference_forces"]))
    base, moved = with_reference(records, own), with_reference(records, stretched)
    for old, new in zip(base["ellipsoid-cell"], moved["ellipsoid-cell"]):
        ok = np.isfinite(old.arrays["probe_sigma_nsim"])
        assert ok.sum() > 100
        assert new.arrays["probe_feff"][ok] == pytest.approx(c * old.arrays["probe_feff"][ok], rel=1e-9)
        assert new.arrays["probe_sigma_nsim"][ok] == pytest.approx(old.arrays["probe_sigma_nsim"][ok], rel=1e-6)
        assert new.summary["calibration_a"] == pytest.approx(old.summary["calibration_a"] / c, rel=1e-6)


def test_a_larger_reference_moves_the_pinned_sphere_verdict():
    """The paper's R = 25.5 reference under the default preset's R = 12 scenes: Fig. 7c's fraction
    within x2 falls from 0.99 to 0.79 (docs/verdicts-3d.md), and the claims that do not use NSIM's
    stress (Fig. 3c's ratio of k_lin) stay where they were."""
    records = _default()
    paper = read_reference_record(PAPER_REFERENCE)
    ids = rereferenced_ids()
    assert "si.fig7c" in ids and "fig3e" in ids and "si.fig8.isotropic" not in ids
    assert not any(i.startswith("si.3.1") or i.startswith("si.fig6") for i in ids)
    verdicts = {v.id: v for v in judge_with_reference(records, "default", paper)}
    assert verdicts["si.fig7c"].verdict == "deviates"
    assert verdicts["si.fig7c"].outcome.ours.value == pytest.approx(0.794, abs=5e-4)
    assert verdicts["fig3c.along_vs_across"].outcome.ours.value == pytest.approx(387, rel=2e-3)
    assert all(v.reference == "R = 25.5, 20 realisations, clamped shell" for v in verdicts.values())


def test_a_reference_of_another_law_or_without_a_box_is_refused():
    records = _default()
    own = read_record(RECORDS, "reference-curve", "default", 0)
    other = replace(own, summary=dict(own.summary, params=dict(own.summary["params"], fiber_length=22)))
    with pytest.raises(DataError, match="fiber_length = 10, the reference R = 12.*fiber_length = 22"):
        with_reference(records, other)
    with pytest.raises(DataError, match="macro-calibration record of seed 0"):
        with_reference({k: v for k, v in records.items() if k != "macro-calibration"}, own)
    with pytest.raises(DataError, match="reference-curve record"):
        with_reference(records, records["pinned-sphere"][0])


def test_cli_prints_both_tables_and_the_json_names_the_reference(capsys):
    rc = main(["verify", "--scenes-only", "--records", str(RECORDS), "--preset", "default",
               "--reference-record", str(PAPER_REFERENCE), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    own = [v for v in out if v["reference"] is None]
    other = [v for v in out if v["reference"] is not None]
    assert len(own) == 18 and {v["id"] for v in other} == set(rereferenced_ids())
    fig7c = {v["reference"]: v for v in out if v["id"] == "si.fig7c"}
    assert fig7c[None]["verdict"] == "holds"
    assert fig7c["R = 25.5, 20 realisations, clamped shell"]["verdict"] == "deviates"


@pytest.mark.parametrize("args, message", [
    (["--reference-record", "x.json"], "add --scenes"),
    (["--scenes-only", "--reference-record", str(PAPER_REFERENCE)], "add --records"),
    (["--scenes-only", "--records", str(RECORDS), "--reference-record", "nowhere.json"], "no such file"),
])
def test_cli_refuses_a_reference_record_it_cannot_use(args, message, capsys):
    assert main(["verify", *args]) == 2
    assert message in capsys.readouterr().err


def test_the_page_section_compares_the_stored_references():
    """docs/verdicts-3d.md's section: the default preset's claims under every stored reference of
    its law, by radius; the paper preset has no macro box among the records, so no table."""
    refs = [float(r.summary["params"]["radius"]) for _, r in reference_records(RECORDS)]
    assert refs == sorted(refs) and {12.0, 16.0, 20.5, 25.5} <= set(refs)
    judged = {preset: verdicts_from_records(RECORDS, [preset]) for preset in presets_in(RECORDS)}
    lines = reference_section(RECORDS, judged)
    text = "\n".join(lines)
    assert "### Preset `default`" in text and "### Preset `paper`" not in text
    head = next(line for line in lines if line.startswith("| claim |"))
    columns = [c.strip() for c in head.strip("|").split("|")]
    assert columns[1] == "own: R = 12" and "R = 25.5" in columns
    row = next(line for line in lines if line.startswith("| `si.fig7c` |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "**holds** 0.986" and cells[columns.index("R = 25.5")] == "**deviates** 0.794"
