"""Without MKL PARDISO the probes fall back to AMG-CG: the result says so with a time estimate and
the command that installs the fast solver, a library caller gets one logging warning, and
``nsim scene run`` prints one line on stderr."""

import json
import logging
import subprocess
import sys

import numpy as np

import lattice.measure.stiffness as stiffness
from lattice import linear_stiffness


def _without_pardiso(monkeypatch, announced=None):
    monkeypatch.setattr(stiffness, "backends", lambda: ("splu",))
    monkeypatch.setattr(stiffness, "DIRECT_MAX_DOF", 10)       # the small test sphere counts as large
    monkeypatch.setattr(stiffness, "CG_MAX_PROBES", 0)
    monkeypatch.setattr(stiffness, "_ANNOUNCED", set() if announced is None else announced)


def test_the_fallback_is_noted_in_the_result_and_warned_once(prestrained, monkeypatch, caplog):
    energy, bnd, res = prestrained
    nodes = np.nonzero(~bnd.fixed)[0][:6]
    _without_pardiso(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="lattice.install"):
        first = linear_stiffness(energy, res.positions, bnd.fixed, nodes)
        second = linear_stiffness(energy, res.positions, bnd.fixed, nodes)
    assert first.method == second.method == "amg-cg"
    assert "not installed" in first.fallback and stiffness.PARDISO_INSTALL in first.fallback
    assert f"{len(nodes)} probes" in first.fallback and " s for these probes)" in first.fallback
    warned = [r for r in caplog.records if r.name == "lattice.install"]
    assert len(warned) == 1 and warned[0].levelno == logging.WARNING
    assert warned[0].getMessage() == "lattice: " + first.fallback
    # the same stiffness as the factorisation: the fallback changes the cost, not the answer
    monkeypatch.undo()
    direct = linear_stiffness(energy, res.positions, bnd.fixed, nodes, method="direct")
    assert direct.fallback == "" and np.allclose(first.k, direct.k, rtol=1e-8)


def test_no_notice_where_the_fast_solver_runs(prestrained, caplog):
    energy, bnd, res = prestrained
    nodes = np.nonzero(~bnd.fixed)[0][:6]
    with caplog.at_level(logging.WARNING, logger="lattice.install"):
        lin = linear_stiffness(energy, res.positions, bnd.fixed, nodes)
    assert lin.fallback == "" and not [r for r in caplog.records if r.name == "lattice.install"]


def test_scene_run_prints_one_line_and_records_the_note(tmp_path):
    # pypardiso made unimportable in the child: the plain install on a machine without MKL's wheel
    code = ("import sys; sys.modules['pypardiso'] = None; from nsim_theory.cli import main; "
            "sys.exit(main(sys.argv[1:]))")
    run = subprocess.run([sys.executable, "-c", code, "scene", "run", "pinned-sphere", "--preset", "quick",
                          "--seed", "0", "--cache", str(tmp_path / "cache"), "--json", "--quiet"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    lines = [line for line in run.stderr.splitlines() if "PARDISO" in line]
    assert len(lines) == 1 and lines[0].startswith("lattice: MKL PARDISO (pypardiso) is not installed")
    summary = json.loads(run.stdout)
    assert summary["timings"]["probes_method"] == "amg-cg"
    assert summary["timings"]["probes_fallback"] == lines[0].removeprefix("lattice: ")
