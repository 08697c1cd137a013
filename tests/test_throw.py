"""`throw=` on the public solvers, with optimistix's meaning: False (default) returns
a failed result with its code, True raises the code's message."""

import inspect

import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._solution import result_name


def _van_der_pol(t, z, args):
    del t, args
    x, v = z[0], z[1]
    return jnp.stack([v, (1 - x**2) * v - x])


def test_every_public_solver_takes_throw():
    for fn in (jp.solve_critical_point, jp.simulate, jp.periodic_orbit, jp.limit_cycle,
               jp.equilibrium_branch, jp.continuation, jp.critical_curve):
        param = inspect.signature(fn).parameters["throw"]
        assert param.default is False and param.kind is param.KEYWORD_ONLY, fn.__name__


def test_a_failed_periodic_orbit_raises_only_when_asked():
    z0, period = jnp.array([2.0, 0.0]), 6.6
    failed = jp.periodic_orbit(_van_der_pol, z0, period, section=1, max_steps=1)
    assert result_name(failed.result) == "max_steps_reached"
    with pytest.raises(Exception, match="maximum number of steps"):
        jp.periodic_orbit(_van_der_pol, z0, period, section=1, max_steps=1, throw=True)
    good = jp.periodic_orbit(_van_der_pol, z0, period, section=1, throw=True)
    assert result_name(good.result) == "successful"
    # van der Pol's period (mu = 1), 6.6633 to four digits.
    np.testing.assert_allclose(float(good.period), 6.6633, atol=1e-4)


def test_a_failed_integration_raises_only_when_asked():
    plate = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    rom = jp.reduced_model(jp.linear_model(plate, None, 2), jp.vonkarman_terms(plate, 2))
    th0 = jnp.zeros(4).at[0].set(0.5e-3)
    sim = jp.simulate(rom, 0.0, th0, 0 * th0, 0.05, max_steps=4)
    assert result_name(sim.result) == "integration_failed"
    with pytest.raises(Exception, match="time integration failed"):
        jp.simulate(rom, 0.0, th0, 0 * th0, 0.05, max_steps=4, throw=True)
