"""The decay-against-R study at a small size: records, the table, the figure."""

import json

import pytest

from nsim_theory.errors import DomainError
from lattice.bench import decay as ds


@pytest.fixture(scope="module")
def records():
    return [ds.decay_record(12.0, law, contraction=0.3, cell_radius=2.4, fiber_length=10, margin=2.4, n_boot=40)
            for law in ("linear", "exponential")]


def test_record_converges_and_fits(records):
    lin, exp = records
    for rec in records:
        assert rec["success"] and rec["relative_residual"] <= 1e-8
        assert rec["max_local_residual"] <= 1e-6
        assert rec["nodes_used"] > 500 and rec["free_nodes"] < rec["nodes"]
        lo, hi = rec["decay"]["p_ci"]
        assert lo <= rec["decay"]["p"] <= hi
    # the Lamé field is exactly A + B/r^3: its power + constant fit must find 3 (up to the bin means;
    # lattice), while the pure power over the same bins is below 3 (the clamped shell bends it)
    assert lin["lame"]["p_power_plus_constant"] == pytest.approx(3.0, abs=2e-2)   # bin means, not point values
    assert 1.5 < lin["lame"]["p"] < 3.0
    assert lin["lame"]["p"] == exp["lame"]["p"]          # same geometry, same k0 = 50
    # linear springs near the Lamé shape; the exponential network decays more slowly
    assert 2.0 < lin["decay"]["p"] < 3.6
    assert exp["decay"]["p"] < lin["decay"]["p"]


def test_table_figure_and_doc_from_stored_records(records, tmp_path):
    for rec in records:
        ds.save_record(rec, tmp_path / "runs")
    back = ds.load_records(tmp_path / "runs")
    assert [r["law"] for r in back] == ["exponential", "linear"]
    table = ds.decay_table(back)
    lin = records[0]
    assert f"{lin['decay']['p']:.2f} [{lin['decay']['p_ci'][0]:.2f}, {lin['decay']['p_ci'][1]:.2f}]" in table
    assert f"{lin['lame']['p']:.2f}" in table and "| 12 |" in table
    png = ds.decay_figure(back, tmp_path / "fig.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = tmp_path / "doc.md"
    doc.write_text(f"intro\n{ds.TABLE_START}\nold\n{ds.TABLE_END}\noutro\n")
    assert ds.update_doc(back, doc)
    text = doc.read_text()
    assert "old" not in text and table in text and text.startswith("intro") and text.endswith("outro\n")
    assert not ds.update_doc(back, doc)                   # unchanged the second time
    (tmp_path / "plain.md").write_text("no markers\n")
    with pytest.raises(DomainError):
        ds.update_doc(back, tmp_path / "plain.md")


def test_failed_and_missing_runs_are_said(records):
    bad = json.loads(json.dumps(records[1]))
    bad.update(radius=55.0, success=False, message="step size fell below its minimum")
    bad.pop("decay")
    table = ds.decay_table([records[0], bad])
    assert "failed (step size fell below its minimum)" in table and "not run" in table


def test_bad_input():
    with pytest.raises(DomainError):
        ds.decay_record(10.0, "cubic")
    assert ds.main(["render", "/nonexistent-folder"]) == 2


def test_sweep_records_give_the_spread_over_seeds(records, tmp_path):
    """Records of a sweep through the executor (one task file per seed, in a subfolder) are read
    beside the folder's own, and the table gives the exponent over seeds."""
    from lattice.run.sweep import run_sweep
    res = run_sweep("lattice.bench.decay:decay_record", seeds=[0, 1], workers=1, out=tmp_path / "sweep",
                    params={"radius": 12.0, "law": "linear", "contraction": 0.3, "cell_radius": 2.4,
                            "fiber_length": 10, "margin": 2.4, "n_boot": 20}, keep_freed_memory=True)
    assert res.success and res.counts["computed"] == 2
    ds.save_record(records[0], tmp_path)            # the folder's own seed-0 run
    back = ds.load_records(tmp_path)
    assert [(r["seed"], "source" in r) for r in back] == [(0, False), (0, True), (1, True)]
    assert all(r["malloc"] == "heap, freed memory kept" for r in back if "source" in r)   # set in each worker
    # seed 0 through the pool is the same run as the folder's own (same network, same solver)
    assert back[1]["decay"]["p"] == pytest.approx(back[0]["decay"]["p"], rel=1e-6)
    g = ds.realisations(back)[(12.0, "linear")]
    p1 = back[2]["decay"]["p"]
    assert g["n"] == 2 and g["seeds"] == [0, 1] and g["p"][1] == p1 and p1 != g["p"][0]
    table = ds.decay_table(back)
    assert f"{g['mean']:.3f} ({g['min']:.3f}–{g['max']:.3f}, 2 seeds)" in table
    assert "(sweep)" in ds.benchmark_page(back)
