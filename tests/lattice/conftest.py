import pytest

from lattice import SpringEnergy, fcc_sphere, fixed_shell, minimize, prestrain_111


@pytest.fixture(scope="session")
def small_sphere():
    return fcc_sphere(5.0, fiber_length=4, seed=11)


@pytest.fixture(scope="session")
def prestrained(small_sphere):
    """A small disordered sphere at equilibrium under SI Eq. 2 prestrain (mu = 20)."""
    energy = SpringEnergy(small_sphere, "exponential", mu=20)
    bnd = fixed_shell(small_sphere, prestrain_111(0.05))
    res = minimize(energy, bnd.positions, bnd.fixed, rtol=1e-11)
    assert res.success, res
    return energy, bnd, res
