"""A law NSIM cannot read in a scene is refused in one line naming the scene, before the scene runs:
a linear odd part (k_nl constant) in every scene that calibrates NSIM, a softening law in every scene."""

import dataclasses

import pytest

from nsim_theory import Law
from nsim_theory.cli import main
from nsim_theory.errors import DomainError
from lattice.scenes import registry

#: the scenes that calibrate NSIM on the law and infer stress with it (all but the reference curve)
CALIBRATING = ["homogeneous-prestrain", "pinned-sphere", "ellipsoid-cell", "macro-calibration"]


@pytest.fixture()
def no_runs(monkeypatch):
    """Every scene's runner replaced by one that fails the test: the refusal must come first."""
    def ran(*args, **kwargs):
        raise AssertionError("the scene ran")
    table = {name: dataclasses.replace(entry, runner=ran) for name, entry in registry.REGISTRY.items()}
    monkeypatch.setattr(registry, "REGISTRY", table)


def test_the_scenes_that_calibrate_are_the_ones_that_infer():
    assert [name for name, entry in registry.REGISTRY.items() if entry.calibrates] == CALIBRATING


@pytest.mark.parametrize("scene", CALIBRATING)
@pytest.mark.parametrize("law", ["linear", "3*x", "x + x**2"])
def test_a_law_with_a_linear_odd_part_is_refused_naming_the_scene(no_runs, tmp_path, scene, law):
    with pytest.raises(DomainError, match=f"^scene '{scene}': NSIM does not apply to f\\(x\\) = .*: its odd part "
                                          "is linear"):
        registry.run_scene(scene, "quick", law=law, cache_dir=tmp_path)
    assert not list(tmp_path.iterdir())


def test_the_cli_refuses_a_linear_law_in_one_line_without_naming_a_data_column(no_runs, capsys):
    code = main(["scene", "run", "pinned-sphere", "--preset", "default", "--law", "linear"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("nsim scene: error: scene 'pinned-sphere': NSIM does not apply to f(x) = x: ") and \
        "column" not in err, err


def test_a_softening_law_names_the_scene_and_the_reference_curve_takes_a_linear_law(no_runs):
    with pytest.raises(DomainError, match="^scene 'reference-curve': tanh\\(x\\) softens"):
        registry.run_scene("reference-curve", "quick", law="tanh(x)")
    registry.refuse_law_nsim_cannot_use("reference-curve", Law("linear"))     # measured, not calibrated
    registry.refuse_law_nsim_cannot_use("pinned-sphere", Law("exponential", mu=50))
