"""Static equilibria (buckled states) of the reduced model (moved from test_rom.py)."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp


@pytest.fixture(scope="module")
def seed_rom():
    plate = jp.Plate()
    linear = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=8), 2)
    return jp.reduced_model(linear, jp.vonkarman_terms(plate, 2, method="dense"))


def _period(rom):
    return 2 * np.pi / float(rom.linear.natural_frequencies()[0])


def test_buckled_states_pitchfork(seed_rom):
    vd = float(seed_rom.linear.divergence_speeds()[0])
    speeds = vd * (1 + np.array([1e-5, 2e-5, 4e-5, 8e-5, 0.05, 0.2]))
    up = jp.equilibrium_branch(seed_rom, speeds, sign=1)
    down = jp.equilibrium_branch(seed_rom, speeds, sign=-1)
    assert up.converged.all() and down.converged.all()
    # A symmetric pair: R is odd for a flat plate.
    np.testing.assert_allclose(down.theta, -up.theta, rtol=1e-9, atol=1e-15)
    # They are equilibria: residual at round-off relative to the stiffness force.
    for v, th in zip(speeds, up.theta):
        q = jnp.asarray(th) / seed_rom.length
        res = np.asarray(seed_rom.static_residual(q, v))
        ref = np.abs(np.asarray(seed_rom.stiffness(0.0) @ q)).max()
        assert np.abs(res).max() < 1e-10 * ref
    # Amplitude ~ (V - V_d)^(1/2) near onset (fitted exponent).
    slope = np.polyfit(np.log(speeds[:4] - vd), np.log(up.max_deflection[:4]), 1)[0]
    assert abs(slope - 0.5) < 0.01
    # Supercritical (cubic stiffening): the buckled states are stable, the flat state is not.
    assert up.stable.all()
    flat = jp.stability_map(seed_rom.linear, vd * 1.2, v_min=vd * 1.0001, num=5)
    assert not flat.intervals[0].stable


def test_damped_motion_settles_on_a_buckled_state():
    # Direct integration as an independent check of the equilibrium and its
    # stability: from a small disturbance past divergence, damped motion ends on
    # one of the Newton states.
    plate = jp.Plate()
    linear = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=8), 2, damping_ratios=0.05)
    rom = jp.reduced_model(linear, jp.vonkarman_terms(plate, 2))
    vd = float(linear.divergence_speeds()[0])
    v = 1.1 * vd
    branch = jp.equilibrium_branch(rom, [v])
    theta0 = 0.01 * branch.theta[0]
    sim = jp.simulate(rom, v, theta0, np.zeros(rom.size), 200 * _period(rom), num_saves=3)
    np.testing.assert_allclose(np.asarray(sim.theta[-1]), branch.theta[0], rtol=1e-5,
                               atol=1e-8 * float(plate.h))
