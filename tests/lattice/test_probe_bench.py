import numpy as np
import pytest

from lattice.bench.probes import center_probe, curve_suite, probes_suite
from lattice import fcc_sphere


@pytest.mark.slow
def test_probes_suite_small():
    out = probes_suite((12.0,), probes=3, amg_probes=2)
    row = out["rows"][0]
    assert out["suite"] == "probes" and row["success"] and "note" not in row
    assert row["direct"]["method"] in ("pardiso", "splu")
    assert row["amg"]["probes"] == 2 and row["amg"]["extrapolated"]
    assert row["max_rel_diff"] < 1e-10
    assert row["amg"]["all_probes_s"] > 0 and row["direct_over_minimize"] > 0


def test_curve_suite_small():
    out = curve_suite((5.0,), forces=np.logspace(-2, 2, 6))
    row = out["rows"][0]
    assert row["converged"] == 6 and sum(row["paths"].values()) == 6
    net = fcc_sphere(5.0, fiber_length=22, seed=0)
    node = center_probe(net)
    assert row["node"] == node and not net.shell[node]
    assert np.linalg.norm(net.positions[node]) == np.min(np.linalg.norm(net.positions[~net.shell], axis=1))
