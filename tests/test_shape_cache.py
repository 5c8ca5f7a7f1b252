"""The disk cache of symbolic results per law shape: used across processes, keyed, switchable."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import sympy as sp

from nsim_theory import numeric as N
from nsim_theory import shape_cache
from nsim_theory.laws import X
from nsim_theory.numeric import kernels


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("NSIM_CACHE_DIR", str(tmp_path))
    was = shape_cache.enabled()
    shape_cache.enabled(True)
    yield tmp_path
    shape_cache.enabled(was)


def test_a_step_is_stored_and_then_read_instead_of_computed(cache, monkeypatch):
    mu = sp.Symbol("mu", real=True)
    expr = sp.exp(mu * X) - 1 + X ** 3          # a shape no other test uses
    first = kernels.candidate_forms(expr)
    files = list(cache.rglob("rewrites-*.json"))
    assert len(files) == 1 and json.loads(files[0].read_text())["kind"] == "rewrites"

    def fail(_):
        raise AssertionError("computed again although stored")
    monkeypatch.setattr(kernels, "rewrites", fail)
    assert kernels.candidate_forms(expr) == first
    assert any("expm1" in str(e) for e in first[0])


def test_a_changed_library_or_an_empty_dir_setting_starts_afresh(cache, monkeypatch):
    expr = sp.sinh(sp.Symbol("a", positive=True) * X) + X
    kernels.candidate_forms(expr)
    assert list(cache.rglob("rewrites-*.json"))
    monkeypatch.setattr(shape_cache, "fingerprint", lambda: "another-version")
    calls = []
    real = kernels.rewrites
    monkeypatch.setattr(kernels, "rewrites", lambda e: calls.append(e) or real(e))
    kernels.candidate_forms(expr)
    assert calls == [expr] and (cache / "another-version").is_dir()
    monkeypatch.setenv("NSIM_CACHE_DIR", "")
    assert not shape_cache.enabled() and shape_cache.cache_dir() is None
    kernels.candidate_forms(expr)
    assert len(calls) == 2


def test_an_unreadable_entry_is_recomputed_and_replaced_with_a_warning(cache, caplog):
    expr = sp.cosh(sp.Symbol("b", positive=True) * X) - 1 + X
    first = kernels.candidate_forms(expr)
    (path,) = cache.rglob("rewrites-*.json")
    good = path.read_bytes()
    path.write_bytes(b"not json")
    with caplog.at_level(logging.WARNING, logger="nsim_theory.cache"):
        assert kernels.candidate_forms(expr) == first
    assert [r.getMessage() for r in caplog.records] == [
        f"symbolic cache entry {path}: not JSON (truncated or another format); computed again"]
    assert path.read_bytes() == good


def test_laws_prepared_from_the_disk_cache_give_the_same_values(cache):
    """A cold process state (in-memory caches cleared) served from disk, against the first build."""
    from nsim_theory.bench.laws import clear_shape_caches
    from nsim_theory.strategies import law_from_family
    sigma = np.logspace(-8, 4, 13)
    clear_shape_caches()
    built = N.evaluate(law_from_family("exponential", k0=1.7, mu=13.629), sigma).feff
    assert list(cache.rglob("*.json"))
    clear_shape_caches()
    served = N.evaluate(law_from_family("exponential", k0=1.7, mu=13.629), sigma).feff
    np.testing.assert_array_equal(built, served)
