import numpy as np
import pytest

from nsim_theory import Law
from nsim_theory.errors import DomainError, LawError
from lattice import SpringEnergy, deform_box, fcc_box, fcc_sphere


@pytest.fixture(scope="module")
def disordered():
    net = fcc_sphere(3.5, fiber_length=3, seed=5)
    rng = np.random.default_rng(1)
    x = net.positions * 1.03 + 0.04 * rng.standard_normal(net.positions.shape)
    return net, x


@pytest.mark.parametrize("law", [Law("exponential", mu=10), "exp(3*x) - 1 + x**3", Law("x + x**3")])
def test_gradient_matches_finite_differences(disordered, law):
    net, x = disordered
    energy = SpringEnergy(net, law)
    g = energy.gradient(x)
    rng = np.random.default_rng(2)
    for _ in range(3):
        v = rng.standard_normal(x.shape)
        h = 1e-6
        fd = (energy.energy(x + h * v) - energy.energy(x - h * v)) / (2 * h)
        assert fd == pytest.approx(np.sum(g * v), rel=1e-6, abs=1e-8)


@pytest.mark.parametrize("psd", [False, True])
def test_hessian_matches_finite_differences_of_gradient(disordered, psd):
    net, x = disordered
    x = x.copy()
    x[:] = net.positions * 0.97 + (x - net.positions * 1.03)   # mostly compressed: transverse terms < 0
    energy = SpringEnergy(net, "exponential", mu=10)
    free = ~net.shell
    h = energy.hessian(x, free, psd=psd).toarray()
    assert np.allclose(h, h.T)
    rng = np.random.default_rng(3)
    v = np.zeros_like(x)
    v[free] = rng.standard_normal((free.sum(), 3))
    eps = 1e-6
    fd = ((energy.gradient(x + eps * v) - energy.gradient(x - eps * v)) / (2 * eps))[free].ravel()
    hv = h @ v[free].ravel()
    err = np.abs(fd - hv).max() / np.abs(hv).max()
    tension = energy.tension(x)
    assert (tension < 0).sum() > 10
    if psd:
        assert err > 1e-3                            # the PSD variant is a different matrix ...
        assert np.linalg.eigvalsh(h).min() > -1e-9   # ... and positive semi-definite
    else:
        assert err < 1e-6


def test_hessian_pattern_is_reused(disordered):
    net, x = disordered
    energy = SpringEnergy(net, "exponential", mu=10)
    free = ~net.shell
    p1 = energy.pattern(free)
    energy.hessian(x, free)
    assert energy.pattern(free) is p1


def test_periodic_energy_uses_box_images():
    net = fcc_box(2)
    energy = SpringEnergy(net, "exponential", mu=5)
    assert energy.energy(net.positions) == pytest.approx(0.0, abs=1e-12)
    f = np.diag([1.01, 1.0, 1.0])
    strained = SpringEnergy(net, "exponential", mu=5, box=deform_box(net, f))
    x = net.positions @ f.T
    assert np.allclose(strained.gradient(x), 0.0, atol=1e-12)    # affine is an equilibrium
    assert strained.energy(x) > 0


def test_unstable_law_is_refused():
    bad = Law("x + x**2")     # f' = 1 + 2x < 0 for x < -1/2 (compression)
    assert not bad.validation.stable
    with pytest.raises(LawError):
        SpringEnergy(fcc_sphere(3.0), bad)


def test_outside_domain_is_infinite_energy():
    net = fcc_sphere(3.0)
    energy = SpringEnergy(net, "wlc")
    lo, hi = energy.law.domain
    ev = energy.evaluate(net.positions * (1 + hi + 0.5))
    assert ev.energy == np.inf


def test_bad_box():
    with pytest.raises(DomainError):
        SpringEnergy(fcc_sphere(3.0), box=np.eye(3))
    with pytest.raises(DomainError):
        SpringEnergy(fcc_box(2), box=np.zeros((3, 3)))
