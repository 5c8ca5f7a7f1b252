"""Bad files give a DataError naming file, column and row; nothing is written half."""

import csv
import io
import json
import math
from pathlib import Path

import pytest

from nsim_theory.errors import DataError
from nsim_theory.inference import (atomic_directory, load_conversion_factors, load_table1, read_locations, read_macro,
                                   read_traces)
from nsim_theory.cli import main


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, column, row", [
    ("strain,stress\n0,0\n", "stress_Pa", None),                                   # missing unit
    ("strain,stress_kPa\n0,0\n", "stress_Pa", None),                               # wrong unit
    ("strain,stress_Pa\n" + "".join(f"{i*0.01},{i}\n" for i in range(8)) + "0.5,nan\n", "stress_Pa", 9),
    ("strain,stress_Pa\n" + "".join(f"{i*0.01},{i}\n" for i in range(8)) + "0.02,3\n", "strain", 9),
    ("strain,stress_Pa\n" + "".join(f"{i*0.01},{i}\n" for i in range(8)) + "0.5,abc\n", "stress_Pa", 9),
])
def test_macro_bad_files(tmp_path, text, column, row):
    f = _write(tmp_path / "macro.csv", text)
    with pytest.raises(DataError) as e:
        read_macro(f)
    assert e.value.file == str(f) and e.value.column == column and e.value.row == row
    assert str(f) in str(e.value) and column in str(e.value)


def test_empty_file(tmp_path):
    f = _write(tmp_path / "macro.csv", "")
    with pytest.raises(DataError, match="empty"):
        read_macro(f)


def test_trace_unsorted_and_units(tmp_path):
    d = tmp_path / "traces"
    d.mkdir()
    _write(d / "a.csv", "time_s,voltage_V\n0,0\n0.2,1\n0.1,2\n")
    with pytest.raises(DataError) as e:
        read_traces(d, ["a"])
    assert (e.value.column, e.value.row) == ("time_s", 3)
    _write(d / "a.csv", "time_ms,voltage_V\n0,0\n")
    with pytest.raises(DataError, match="divide by 1000") as e:
        read_traces(d, ["a"])
    assert e.value.column == "time_s"


def test_locations_checks(tmp_path):
    f = _write(tmp_path / "loc.csv", "location_id,role,trace_id,r_um\na,remote,a,\nb,cell,b,\n")
    with pytest.raises(DataError) as e:
        read_locations(f, defaults={"v_stage_um_per_s": 1, "beta_um_per_V": 1, "k_trap_pN_per_um": 100})
    assert (e.value.column, e.value.row) == ("r_um", 2)


def test_atomic_directory_leaves_nothing_on_error(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with atomic_directory(out) as tmp:
            (tmp / "half.csv").write_text("x\n")
            raise RuntimeError("interrupted")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_bad_macro_writes_nothing(tmp_path, capsys):
    assert main(["infer", "--make-synthetic", str(tmp_path / "syn"), "--law", "cubic"]) == 0
    bad = _write(tmp_path / "macro.csv", "strain,stress_Pa\n0,0\n0.1,nan\n" + "".join(
        f"{0.2 + i},{i + 1}\n" for i in range(8)))
    out = tmp_path / "out"
    rc = main(["infer", "--traces", str(tmp_path / "syn" / "traces"), "--locations",
               str(tmp_path / "syn" / "locations.csv"), "--macro", str(bad), "--out", str(out)])
    assert rc == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "macro.csv" in err and "stress_Pa" in err and "row 2" in err


def _ols_exponent(r, stress) -> float:
    """p of ln stress = ln A - p ln r by the closed-form least-squares slope, in plain Python."""
    x = [math.log(v) for v in r]
    y = [math.log(v) for v in stress]
    xm, ym = math.fsum(x) / len(x), math.fsum(y) / len(y)
    return -math.fsum((a - xm) * (b - ym) for a, b in zip(x, y)) / math.fsum((a - xm) ** 2 for a in x)


def test_cli_table1_json(capsys):
    assert main(["infer", "--example", "table1", "--json", "--n-boot", "500"]) == 0
    data = json.loads(capsys.readouterr().out)
    names = [g["name"] for g in data["gels"]]
    assert names == ["collagen", "fibrin", "matrigel"]
    table, factors = load_table1(), load_conversion_factors()
    for g, paper in zip(data["gels"], (2.30, 2.86, 1.65)):       # the exponents the paper reports
        lo, hi = g["ci"]
        assert lo < g["decay_exponent"] < hi
        cols = table[g["name"]]
        ols = _ols_exponent(cols["r_um"], factors[g["name"]] * cols["F_eff_pN"])
        assert g["decay_exponent"] == pytest.approx(ols, rel=1e-12)
        assert round(g["decay_exponent"], 2) == paper


def test_cli_pipeline_end_to_end(tmp_path, capsys):
    assert main(["infer", "--make-synthetic", str(tmp_path / "syn"), "--law", "cubic"]) == 0
    capsys.readouterr()
    out = tmp_path / "out"
    assert main(["infer", "--traces", str(tmp_path / "syn" / "traces"), "--locations",
                 str(tmp_path / "syn" / "locations.csv"), "--macro", str(tmp_path / "syn" / "macro.csv"),
                 "--out", str(out), "--json", "--n-boot", "300"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert {"stress.csv", "summary.json", "fig4b_stress_vs_r.png", "traces.csv"} <= {p.name for p in out.iterdir()}
    # the two unstressed controls are never given a stress
    stress = (out / "stress.csv").read_text().splitlines()
    assert all(",false," in line for line in stress[-2:])
    assert summary["stress"]["n_applies"] >= 5
    # the decay exponent is the least-squares slope of the stresses written, and near the truth (r^-2)
    rows = list(csv.DictReader(io.StringIO("\n".join(stress))))
    used = [row for row in rows if row["applies"] == "true"]
    assert len(used) == summary["stress"]["n_applies"]
    p = summary["decay"]["decay_exponent"]
    assert p == pytest.approx(_ols_exponent([float(row["r_um"]) for row in used],
                                            [float(row["stress_Pa"]) for row in used]), rel=1e-12)
    truth = list(csv.DictReader((tmp_path / "syn" / "truth.csv").open()))
    assert _ols_exponent([float(t["r_um"]) for t in truth if t["applies_true"] == "true"],
                         [float(t["stress_true_Pa"]) for t in truth if t["applies_true"] == "true"]) == \
        pytest.approx(2.0, rel=1e-9)
    assert p == pytest.approx(2.0, abs=0.1)


def test_cli_coverage_json(capsys):
    rc = main(["infer", "--coverage", "--laws", "cubic", "--noise", "0.002", "--seeds", "1", "--points", "2",
               "--json"])
    out = json.loads(capsys.readouterr().out)
    (cell,) = out["cells"]
    assert cell["law"] == "cubic" and cell["noise"] == 0.002 and cell["n_applicable"] == 2
    # at noise 0.002 both stresses lie in their intervals: the check passes and says so by its status
    assert cell["passes"] is True and rc == 0
    assert cell["n_covered_total"] == 2 and cell["coverage_total"] == 1.0
    assert len(out["runs"]) == 1 and out["settings"]["points"] == 2
    # recounted from the intervals and input stresses the run reports
    (run,) = out["runs"]
    covered = [lo <= s <= hi for lo, s, hi, a in zip(run["stress_low_Pa"], run["input_Pa"], run["stress_high_Pa"],
                                                     run["applies_true"]) if a]
    assert covered == [True, True]
