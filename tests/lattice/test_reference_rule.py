"""The adaptive reference (lattice.nsim.reference.RealisationRule): realisations are added at a force
only while the standard error of ln k_nl is above the target -- it must stop early where the
realisations agree (large forces) and go on where they do not (small forces)."""

import numpy as np
import pytest
from scipy import stats

from nsim_theory.errors import DomainError
from lattice.measure import DEFAULT_FORCES
from lattice.nsim import RealisationRule, reference_realisation
from lattice.scenes import run_scene


def test_stop_reasons_follow_the_standard_error():
    """Synthetic realisations: a tight force stops at the minimum, a scattered one goes on,
    one below the minimum goes on, one nobody reached is 'unreached', one at the maximum
    stops there. The standard error is scipy's, not the rule's own arithmetic."""
    rng = np.random.default_rng(3)
    n = 3
    tight = np.exp(rng.normal(5.0, 0.004, n))
    wide = np.exp(rng.normal(5.0, 0.2, n))
    k = np.column_stack([tight, wide, tight, np.full(n, np.nan), wide])
    attempts = np.array([3, 3, 2, 3, 8])
    rule = RealisationRule(target_sem=0.01, min_realisations=3)
    assert stats.sem(np.log(tight)) <= 0.01 < stats.sem(np.log(wide))
    assert rule.stop_reasons(k, attempts, max_realisations=8) == ["target", None, None, "unreached", "max"]
    # the maximum below the minimum (two seeds given): stop there, do not ask for a third
    assert rule.stop_reasons(k[:2, :2], np.array([2, 2]), max_realisations=2)[1] == "max"


@pytest.mark.parametrize("kw", [dict(target_sem=0.0), dict(target_sem=float("nan")), dict(min_realisations=1),
                                dict(min_realisations=2.5), dict(overlap=-1)])
def test_a_bad_rule_is_refused(kw):
    with pytest.raises(DomainError):
        RealisationRule(**kw)


def test_scene_refuses_a_negative_target():
    with pytest.raises(DomainError, match="reference_target"):
        run_scene("reference-curve", "quick", params={"reference_target": -0.1})


@pytest.fixture(scope="module")
def adaptive(tmp_path_factory):
    """The quick reference (R = 6, L_f = 5, μ = 50) with at most 6 realisations and a 2 %
    target: measured spread of ln k_nl 8-11 % for F <= 10, 1-3 % for F >= 1e3."""
    cache = tmp_path_factory.mktemp("rule-cache")
    run = run_scene("reference-curve", "quick", params={"realisations": 6, "reference_target": 0.02},
                    cache_dir=cache)
    return run, cache


def test_adaptive_reference_stops_early_only_where_the_spread_is_small(adaptive):
    run, _ = adaptive
    ref = run.results["reference"]
    rows = ref["per_force"]
    f = np.array([r["force"] for r in rows])
    n = np.array([r["realisations"] for r in rows])
    stop = [r["stop"] for r in rows]
    k_each = run.arrays["reference_k_nl_each"]
    assert run.success and len(ref["seeds"]) == 6
    assert np.all(n[f >= 1e3] == 3) and all(s == "target" for s, ff in zip(stop, f) if ff >= 1e3)
    assert np.all(n[f <= 10] == 6) and all(s == "max" for s, ff in zip(stop, f) if ff <= 10)
    # each force: stopped at the target with its standard error below it, or used every seed
    for j, (nj, s) in enumerate(zip(n, stop)):
        logk = np.log(k_each[:, j][np.isfinite(k_each[:, j])])
        assert len(logk) == nj
        assert rows[j]["log_sem"] == pytest.approx(stats.sem(logk), rel=1e-9)
        assert rows[j]["geometric_mean"] == pytest.approx(float(np.exp(logk.mean())), rel=1e-12)
        if s == "target":
            assert stats.sem(logk) <= 0.02
        else:
            assert s == "max" and nj == 6 and stats.sem(logk) > 0.02
    # the cost: the first three ran every force, the later ones a prefix (+ 3 support forces)
    runs = np.array(ref["forces_run"])
    assert np.all(runs[:3] == len(DEFAULT_FORCES)) and np.all(runs[3:] < len(DEFAULT_FORCES))
    last_open = int(np.max(np.nonzero(n > 3)[0]))
    assert np.all(runs[3:] <= last_open + 1 + 3 + 3)


def test_a_truncated_realisation_reads_what_the_full_curve_reads(adaptive):
    """k_nl of the last (truncated) realisation against the same seed run over all 22 forces:
    the 3 support forces keep the spline's end effect below 0.2 % (0.6 % with 2, 6 % with 0)."""
    run, _ = adaptive
    ref = run.results["reference"]
    k_trunc = run.arrays["reference_k_nl_each"][-1]
    full = reference_realisation("exponential", 6.0, 5, ref["seeds"][-1], mu=50.0)["k_nl"]
    kept = np.isfinite(k_trunc)
    assert 4 <= kept.sum() < len(DEFAULT_FORCES)
    np.testing.assert_allclose(k_trunc[kept], full[kept], rtol=2e-3)


def test_fixed_count_is_still_the_paper_mode_and_has_its_own_cache(adaptive):
    run, cache = adaptive
    fixed = run_scene("reference-curve", "quick", params={"realisations": 6}, cache_dir=cache)
    assert fixed.timings["reference_cached"] is False          # not the adaptive curve read back
    rows = fixed.results["reference"]["per_force"]
    assert all(r["realisations"] == 6 and r["stop"] == "fixed" for r in rows)
    assert fixed.results["reference"]["forces_run"] == [len(DEFAULT_FORCES)] * 6
    # where the adaptive run used every seed over the same prefix, the two agree
    a = run.results["reference"]["per_force"]
    for ra, rf in zip(a, rows):
        if ra["realisations"] == 6:
            assert ra["geometric_mean"] == pytest.approx(rf["geometric_mean"], rel=2e-3)
    again = run_scene("reference-curve", "quick", params={"realisations": 6, "reference_target": 0.02},
                      cache_dir=cache)
    assert again.timings["reference_cached"] is True
    assert again.results["reference"]["per_force"] == run.results["reference"]["per_force"]


class _Recorder:
    """An executor whose ``map`` is the builtin one, recording how many realisations each call asks."""

    def __init__(self):
        self.sizes = []

    def map(self, fn, jobs):
        jobs = list(jobs)
        self.sizes.append(len(jobs))
        return map(fn, jobs)


def test_batches_keep_every_worker_busy():
    """With 2 workers the rule's minimum of 3 runs as 4 at once (a lone third full curve would
    leave a worker idle), then 2 at a time; serially 3, then 1 at a time."""
    from lattice.nsim import reference_curve
    forces = DEFAULT_FORCES[::6]
    rule = RealisationRule(target_sem=1e-6)           # never met: every seed runs
    sizes = {}
    for batch in (1, 2):
        rec = _Recorder()
        ref = reference_curve("exponential", 3.0, 3, range(6), forces=forces, rule=rule, executor=rec,
                              batch=batch, mu=50.0)
        sizes[batch] = rec.sizes
        assert len(ref.seeds) == 6
    assert sizes[1] == [3, 1, 1, 1]
    assert sizes[2] == [4, 2]


def test_a_realisation_that_raises_is_recorded_and_the_others_kept(monkeypatch, tmp_path):
    """One seed's realisation raising (a solver error hours into a reference at R = 25.5)
    leaves the others: the reference says which seed failed and why, its k0 and
    k_nl come from the rest, and the failure survives the cache round trip."""
    import lattice.nsim.reference as reference     # reference_curve's jobs look the name up there
    real = reference.reference_realisation

    def flaky(law, radius, fiber_length, seed, **kw):
        if seed == 1:
            raise ValueError("the preconditioner is not positive definite")
        return real(law, radius, fiber_length, seed, **kw)
    monkeypatch.setattr(reference, "reference_realisation", flaky)
    forces = DEFAULT_FORCES[:12:2]                    # 1e-2 ... 46: every one reached at R = 3
    ref = reference.reference_curve("exponential", 3.0, 3, [0, 1, 2], forces=forces, mu=50.0)
    assert ref.params["failed_realisations"] == [{"seed": 1, "error": "ValueError: the preconditioner is not "
                                                                       "positive definite"}]
    assert "1 realisation failed (seed 1: ValueError" in ref.message
    assert np.all(np.isnan(ref.k_nl_each[1])) and np.all(ref.n_curves == 2) and ref.success
    assert np.isfinite(ref.k0) and ref.k0 == pytest.approx(np.mean(ref.k0_each[[0, 2]]))
    back = reference.Reference3D.from_arrays(ref.arrays(), {"law": "x"})
    assert back.params["failed_realisations"] == ref.params["failed_realisations"] and back.k0 == ref.k0
