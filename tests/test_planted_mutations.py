"""Planted bugs are caught: each mutation below, applied to a copy of the code, makes its tests fail.

Each entry is a bug a user would hit and the test that must catch it. The copy is made in a
temporary folder (``nsim_theory``, ``lattice``, ``tests`` and ``pyproject.toml``), one line is
changed, and the targeted tests run on it in a fresh interpreter that imports the copy (checked),
with the symbolic disk cache off; they must fail on an assertion. A mutation whose text is no
longer in the code fails the test too: the code moved, and the entry must follow it.

The full mutation run over the modules whose numbers users trust is docs/mutation.md's command,
outside the suite.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: what a copy holds
COPIED = ("nsim_theory", "lattice", "tests", "pyproject.toml")


@dataclass(frozen=True)
class Mutation:
    name: str
    path: str            # the file, relative to the repository root
    old: str             # text that occurs in it exactly ``count`` times
    new: str             # what each occurrence becomes
    targets: tuple[str, ...]   # test ids that must fail on the mutant
    count: int = 1


_WEAK_OR_STRONG = "    if est is not None:\n        low = (status == OK)"

MUTATIONS = [
    Mutation("decay fit in log10", "nsim_theory/inference/_stress.py",
             "x, y = np.log(r), np.log(s)", "x, y = np.log(r), np.log10(s)",
             ("tests/test_decay_closed_form.py::test_a_noisy_power_law_gives_the_closed_form_least_squares_fit",)),
    Mutation("no point covered", "nsim_theory/inference/_coverage.py",
             "n_covered_total=int(cov_tot.sum())", "n_covered_total=0",
             ("tests/inference/test_files.py::test_cli_coverage_json",)),
    Mutation("every F_eff x 1.5", "nsim_theory/numeric/evaluator.py",
             "res = FeffArrays(flat.reshape(shape), feff.reshape(shape),",
             "res = FeffArrays(flat.reshape(shape), feff.reshape(shape) * 1.5,",
             ("tests/test_expression_fuzz.py::test_known_hard_expressions_answer",)),
    Mutation("k = 2/(e.H^-1 e)", "lattice/measure/stiffness.py", "1.0 / comp", "2.0 / comp",
             ("tests/lattice/test_klin_dense.py::test_klin_equals_the_dense_inverse_of_a_difference_hessian",),
             count=2),
    Mutation("no law gets a weak series", "nsim_theory/numeric/preparation.py",
             "plan.lazy_series = Deferred(_series_builder(aR, aL, k0))", "plan.lazy_series = None",
             ("tests/test_family_plans.py::test_the_float64_series_bound_is_above_the_radius_of_the_40_digit_series",)),
    Mutation("F_eff x (1 + 5e-5) below sigma = 1e-9", "nsim_theory/numeric/evaluator.py", _WEAK_OR_STRONG,
             "    feff[flat < 1e-9] *= 1 + 5e-5\n" + _WEAK_OR_STRONG,
             ("tests/test_numeric.py::test_weak_regime_is_sqrt_sigma_with_the_derived_prefactor",)),
    Mutation("F_eff x 1.01 above sigma = 1e9", "nsim_theory/numeric/evaluator.py", _WEAK_OR_STRONG,
             "    feff[flat > 1e9] *= 1.01\n" + _WEAK_OR_STRONG,
             ("tests/test_numeric.py::test_strong_limit_matches_the_symbolic_module",)),
    Mutation("one large radius dropped from the full bench", "lattice/bench/suites.py",
             "for r in LARGE_RADII", "for r in LARGE_RADII[:1]",
             ("tests/lattice/test_bench_cases.py::test_large_radii_only_in_the_full_run",)),
]


def _copy(dest: Path) -> None:
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(src, dest / name)


def plant(mutation: Mutation, dest: Path) -> Path:
    """A copy of the code in ``dest`` with ``mutation`` applied; its file's path."""
    _copy(dest)
    target = dest / mutation.path
    text = target.read_text()
    found = text.count(mutation.old)
    assert found == mutation.count, (f"{mutation.name}: {mutation.old!r} occurs {found} times in "
                                     f"{mutation.path}, not {mutation.count}: update the mutation")
    target.write_text(text.replace(mutation.old, mutation.new))
    return target


#: run pytest in the copy, after checking that the copy is what gets imported; hypothesis stops at
#: its first failing example (no shrinking: which example fails does not matter here)
_RUNNER = ("import sys, nsim_theory, lattice, pytest; copy = sys.argv[1]; "
           "assert nsim_theory.__file__.startswith(copy) and lattice.__path__[0].startswith(copy), "
           "(nsim_theory.__file__, lattice.__path__); "
           "from hypothesis import Phase, settings; "
           "settings.register_profile('mutant', deadline=None, derandomize=True, database=None, "
           "phases=[Phase.explicit, Phase.generate]); "
           "sys.exit(pytest.main(['--hypothesis-profile=mutant', *sys.argv[2:]]))")


def run_targets(copy: Path, targets: tuple[str, ...]) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(copy), "NSIM_CACHE_DIR": "", "PYTHONDONTWRITEBYTECODE": "1"}
    env.pop("PYTEST_XDIST_WORKER", None)
    return subprocess.run([sys.executable, "-c", _RUNNER, str(copy), "-x", "-q", "-p", "no:cacheprovider",
                           "-W", "ignore::pytest.PytestAssertRewriteWarning", *targets], cwd=copy, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
@pytest.mark.parametrize("mutation", MUTATIONS, ids=[m.name for m in MUTATIONS])
def test_the_planted_mutation_is_caught(mutation, tmp_path):
    plant(mutation, tmp_path)
    proc = run_targets(tmp_path, mutation.targets)
    tail = (proc.stdout + proc.stderr)[-3000:]
    # exit status 1: tests ran and failed (2 would be an error before any ran), on an assertion
    assert proc.returncode == 1 and " failed" in proc.stdout, f"{mutation.name} was not caught:\n{tail}"
    assert ": AssertionError" in proc.stdout, f"{mutation.name} broke the tests another way:\n{tail}"
