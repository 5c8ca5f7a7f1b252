import numpy as np
import pytest

from lattice.scenes import builders
from lattice import SpringEnergy, fcc_sphere, minimize, prestrain_111
from lattice.solve.paths import affine_step, robust_step
from lattice.solve.newton import minimize as solver_minimize
from nsim_theory.errors import DomainError


@pytest.fixture(scope="module")
def sphere():
    net = fcc_sphere(5.0, fiber_length=4, seed=11)
    return net, SpringEnergy(net, "exponential", mu=20)


def test_affine_step_recovers_a_failed_strain_increment(sphere):
    net, energy = sphere
    strain = 0.12
    bnd_x = net.positions @ prestrain_111(strain).T
    # the premise: with 3 Newton iterations the jump from rest to 12 % fails
    assert not minimize(energy, bnd_x, net.shell, rtol=1e-9, max_iter=3).success
    step = affine_step(energy, net.shell, prestrain_111, strain, rtol=1e-9, max_iter=3)
    assert step.success and step.path == "substeps"
    assert [a["path"] for a in step.attempts] == ["direct", "substeps"]
    # the same minimum by another route: one minimisation with the default budget
    ref = minimize(energy, bnd_x, net.shell, rtol=1e-11)
    assert ref.success
    assert np.max(np.abs(step.positions - ref.positions)) < 1e-7
    # from a converged 6 % state, the increment to 12 % also goes
    half = affine_step(energy, net.shell, prestrain_111, 0.06, rtol=1e-9)
    assert half.path == "direct"
    on = affine_step(energy, net.shell, prestrain_111, strain, start=half.positions, load_from=0.06, rtol=1e-9,
                     max_iter=3)
    assert on.success and np.max(np.abs(on.positions - ref.positions)) < 1e-7


def test_robust_step_input_errors(sphere):
    net, energy = sphere
    with pytest.raises(DomainError):
        robust_step(energy, net.shell, lambda s: (net.positions, None), 1.0, start=net.positions, load_from=0.0,
                    paths=("sideways",))
    with pytest.raises(DomainError):
        robust_step(energy, net.shell, lambda s: (net.positions, None), 1.0, start=net.positions, load_from=0.0,
                    min_fraction=0.0)


def test_prestrain_series_retries_a_failed_strain(sphere, monkeypatch):
    net, _ = sphere

    def few_iterations(*args, **kwargs):        # the scene's own minimisation gets 3 iterations
        return solver_minimize(*args, **{**kwargs, "max_iter": 3})

    monkeypatch.setattr(builders, "minimize", few_iterations)
    out = builders.homogeneous_prestrain_series([0.02, 0.12], radius=5.0, network=net, mu=20, probes=2,
                                              fiber_length=4, rtol=1e-9, margin=1.0)
    assert all(r.success for r in out)
    assert out[1].params.get("path") in ("substeps", "rest")
    assert np.all(np.isfinite(out[1].k_lin))


def test_prestrain_series_goes_on_past_a_strain_no_path_reaches(sphere, monkeypatch):
    """6 Newton iterations reach 2 % from rest (5 needed) and 3 % from 2 % (5), not 12 % from 2 % (7)."""
    net, _ = sphere
    np.random.seed(12345)           # pyamg's start vectors: iteration counts do not vary run to run

    def few_iterations(*args, **kwargs):
        return solver_minimize(*args, **{**kwargs, "max_iter": 6})

    def hopeless_retry(*args, **kwargs):          # every retry gets one Newton iteration per attempt
        return affine_step(*args, **{**kwargs, "max_iter": 1})

    monkeypatch.setattr(builders, "minimize", few_iterations)
    monkeypatch.setattr(builders, "affine_step", hopeless_retry)
    out = builders.homogeneous_prestrain_series([0.02, 0.12, 0.03], radius=5.0, network=net, mu=20, probes=2,
                                              fiber_length=4, rtol=1e-9, margin=1.0)
    assert [r.success for r in out] == [True, False, True]
    assert out[1].params["path"] == "failed"
    assert [a["path"] for a in out[1].params["path_attempts"]] == ["substeps", "rest"]
    assert not any(a["success"] for a in out[1].params["path_attempts"])
    # the 3 % strain went on from the 2 % equilibrium: the same minimum as a solve from rest
    ref = solver_minimize(SpringEnergy(net, "exponential", mu=20), net.positions @ prestrain_111(0.03).T, net.shell,
                          rtol=1e-11)
    assert ref.success and np.max(np.abs(out[2].positions - ref.positions)) < 1e-7
