"""Checks that hold where values are traced (jit, grad, vmap), and outcome codes.

`Plate.__check_init__` sees concrete values only; under a transform the same
conditions are enforced with `eqx.error_if` at run time. Each outcome code of
`jaxplate.RESULTS` that these analyses return is provoked here (the continuation
codes in `test_continuation.py`).
"""

import jax
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._solution import result_name

WATER = jp.PotentialFlow(circulation_modes=4)


def _frequencies(h):
    return jp.linear_model(jp.Plate(h=h), None, 2).natural_frequencies()[0]


def test_concrete_bad_thickness_is_a_value_error():
    with pytest.raises(ValueError, match="`h` must be positive"):
        jp.Plate(h=-0.01)


def test_traced_bad_thickness_raises_under_jit_grad_and_vmap():
    good = float(jax.jit(_frequencies)(0.02))
    assert good > 0
    with pytest.raises(Exception, match="Plate `h` must be positive"):
        jax.block_until_ready(jax.jit(_frequencies)(-0.01))
    with pytest.raises(Exception, match="Plate `h` must be positive"):
        jax.block_until_ready(jax.grad(_frequencies)(-0.01))
    with pytest.raises(Exception, match="Plate `h` must be positive"):
        jax.block_until_ready(jax.vmap(_frequencies)(np.array([0.02, 0.0])))
    # The same batch without the bad member goes through.
    out = jax.vmap(_frequencies)(np.array([0.02, 0.01]))
    np.testing.assert_allclose(np.asarray(out)[0], good, rtol=1e-12)


def test_traced_poisson_ratio_out_of_range_raises():
    def f(nu):
        return jp.linear_model(jp.Plate(nu=nu), WATER, 2).divergence_speeds()[0]

    assert np.isfinite(float(jax.jit(f)(0.3)))
    with pytest.raises(Exception, match="nu"):
        jax.block_until_ready(jax.jit(f)(0.7))


def test_nan_speed_raises_in_eigenvalues_under_vmap():
    model = jp.linear_model(jp.Plate(), WATER, 2)
    eig = jax.vmap(model.eigenvalues)
    assert np.all(np.isfinite(np.asarray(eig(np.array([0.0, 300.0])))))
    with pytest.raises(Exception, match="flow speed must be finite"):
        jax.block_until_ready(eig(np.array([300.0, np.nan])))


def test_nan_speed_raises_in_simulate_under_vmap():
    plate = jp.Plate()
    rom = jp.reduced_model(jp.linear_model(plate, None, 2), jp.vonkarman_terms(plate, 2))
    th0 = np.zeros(4)
    th0[0] = 0.1 * float(plate.h)

    def amplitude(v):
        sim = jp.simulate(rom, v, th0, 0 * th0, 1e-3, num_saves=3)
        return sim.theta[-1, 0]

    with pytest.raises(Exception, match="`speed` must be finite"):
        jax.block_until_ready(jax.vmap(amplitude)(np.array([0.0, np.nan])))


def test_integration_failed_is_an_outcome_not_a_crash():
    plate = jp.Plate()
    rom = jp.reduced_model(jp.linear_model(plate, None, 2), jp.vonkarman_terms(plate, 2))
    th0 = np.zeros(4)
    th0[0] = 0.5 * float(plate.h)
    sim = jp.simulate(rom, 0.0, th0, 0 * th0, 0.05, max_steps=5)
    assert not bool(sim.successful)
    assert result_name(sim.result) == "integration_failed"
    assert sim.to_dict()["result"] == "integration_failed"
    ok = jp.simulate(rom, 0.0, th0, 0 * th0, 1e-3)
    assert bool(ok.successful) and result_name(ok.result) == "successful"


def test_stability_map_reports_nonfinite_spectra():
    model = jp.linear_model(jp.Plate(), WATER, 2)
    good = jp.stability_map(model, 800.0, num=21)
    assert result_name(good.result) == "successful"
    # V^2 overflows: the eigenvalues are not finite, and the map says so.
    with pytest.warns(UserWarning, match="first sampling step"):
        bad = jp.stability_map(model, 1e300, num=5)
    assert result_name(bad.result) == "nonfinite"
    assert bad.to_dict()["result"] == "nonfinite"


# Issue 8, item 6-7: NaN, complex and malformed inputs name the argument.


def test_nan_or_complex_theta_in_vonkarman_terms():
    plate = jp.Plate()
    th = np.zeros(4)
    th[0] = 0.01
    good = np.asarray(jp.vonkarman_force(plate, th))
    assert np.all(np.isfinite(good)) and good[0] > 0
    bad = th.copy()
    bad[1] = np.nan
    with pytest.raises(ValueError, match="`theta` must be finite"):
        jp.vonkarman_force(plate, bad)
    with pytest.raises(ValueError, match="`theta` must be real"):
        jp.vonkarman_force(plate, th + 0j)
    terms = jp.vonkarman_terms(plate, 2)
    with pytest.raises(ValueError, match="`q` must be real"):
        terms(th + 1j)
    # Traced (the methods are jitted; and under vmap): a run-time error naming theta.
    with pytest.raises(Exception, match="theta"):
        jax.block_until_ready(terms(bad))
    with pytest.raises(Exception, match="theta"):
        jax.block_until_ready(jax.vmap(terms)(np.stack([th, bad])))
    with pytest.raises(Exception, match="theta"):
        jax.block_until_ready(jax.jit(lambda t: jp.vonkarman_force(plate, t))(bad))
    np.testing.assert_allclose(np.asarray(terms(th)), good, rtol=1e-12, atol=1e-12 * good[0])


def test_simulate_settings_are_checked():
    plate = jp.Plate()
    rom = jp.reduced_model(jp.linear_model(plate, None, 2), jp.vonkarman_terms(plate, 2))
    th0 = np.zeros(4)
    th0[0] = 0.1 * float(plate.h)
    for kwargs, name in (({"rtol": -1.0}, "rtol"), ({"atol": 0.0}, "atol"),
                         ({"atol": -1e-10}, "atol"), ({"max_steps": 0}, "max_steps")):
        with pytest.raises(ValueError, match=f"`{name}`"):
            jp.simulate(rom, 0.0, th0, 0 * th0, 1e-3, **kwargs)
    batch = np.stack([th0, 2 * th0])
    with pytest.raises(ValueError, match="`theta0`.*jax.vmap"):
        jp.simulate(rom, 0.0, batch, 0 * batch, 1e-3)
    # The batch goes through under vmap.
    sims = jax.vmap(lambda t: jp.simulate(rom, 0.0, t, 0 * t, 1e-3, num_saves=3).theta)(batch)
    assert sims.shape == (2, 3, 4) and np.all(np.isfinite(np.asarray(sims)))


def test_nonfinite_sweep_does_not_label_intervals_stable():
    model = jp.linear_model(jp.Plate(), WATER, 2)
    with pytest.warns(UserWarning, match="first sampling step"):
        bad = jp.stability_map(model, 1e300, num=5)
    assert result_name(bad.result) == "nonfinite"
    unknown = [iv for iv in bad.intervals if not iv.finite]
    assert unknown and all(not iv.stable for iv in unknown)
    assert all(iv.to_dict()["finite"] is False for iv in unknown)
    # The finite part of the range keeps its labels: stable below divergence.
    assert bad.intervals[0].finite and bad.intervals[0].stable
    good = jp.stability_map(model, 800.0, num=21)
    assert all(iv.finite for iv in good.intervals)
    assert good.intervals[0].stable


def _divergence(rho):
    return jp.linear_model(jp.Plate(), jp.PotentialFlow(rho=rho, circulation_modes=4),
                           2).divergence_speeds()


@pytest.mark.parametrize("bad", [-1000.0, 0.0, np.nan])
def test_traced_bad_fluid_density_raises_under_jit(bad):
    # Before: [inf inf inf inf] for each of these (eager use refused them).
    assert np.all(np.isfinite(np.asarray(jax.jit(_divergence)(1000.0))))
    with pytest.raises(Exception, match="fluid density"):
        jax.block_until_ready(jax.jit(_divergence)(bad))


def test_traced_fluid_checks_under_vmap_and_grad():
    with pytest.raises(Exception, match="fluid density"):
        jax.block_until_ready(jax.vmap(_divergence)(np.array([1000.0, -1.0])))
    with pytest.raises(Exception, match="fluid density"):
        jax.block_until_ready(jax.grad(lambda r: _divergence(r)[0])(-1.0))

    def sound(c):
        fluid = jp.PotentialFlow(circulation_modes=4, sound_speed=c)
        return jp.linear_model(jp.Plate(), fluid, 2).fluid.sound_speed

    with pytest.raises(Exception, match="sound_speed"):
        jax.block_until_ready(jax.jit(sound)(-1.0))


def test_traced_piston_mach_and_density_are_checked():
    def stiffness(mach, rho):
        return jp.linear_model(jp.Plate(), jp.PistonTheory(mach=mach, rho=rho),
                               (3, 1)).speed_stiffness

    assert np.all(np.isfinite(np.asarray(jax.jit(stiffness)(2.0, 1.2))))
    with pytest.raises(Exception, match="`mach` must be finite and exceed 1"):
        jax.block_until_ready(jax.jit(stiffness)(0.5, 1.2))
    with pytest.raises(Exception, match="gas density"):
        jax.block_until_ready(jax.jit(stiffness)(2.0, 0.0))


def test_traced_damping_ratio_and_loads_are_checked():
    # Before: damping_ratio = -0.5 gave a negative damping matrix under jit.
    def damping(zeta):
        return jp.build(jp.Design(plate=jp.Plate(), damping_ratio=zeta), 2).damping

    assert np.all(np.diag(np.asarray(jax.jit(damping)(0.02))) > 0)
    with pytest.raises(Exception, match="`damping_ratios` must be finite and >= 0"):
        jax.block_until_ready(jax.jit(damping)(-0.5))

    def stiffness(nx):
        return jp.linear_model(jp.Plate(), None, 2, inplane_loads=(nx, 0.0)).stiffness

    with pytest.raises(Exception, match="Nx must be finite"):
        jax.block_until_ready(jax.jit(stiffness)(np.inf))


@pytest.mark.parametrize("make", [
    lambda: jp.Plate(h=True),
    lambda: jp.PotentialFlow(rho=True),
    lambda: jp.PotentialFlow(sound_speed=False),
    lambda: jp.PistonTheory(mach=True),
    lambda: jp.Design(plate=jp.Plate(), damping_ratio=True),
    lambda: jp.linear_model(jp.Plate(), None, 2, damping_ratios=True),
])
def test_booleans_are_not_numbers(make):
    # Before: `Plate(h=True)` was a 1 m plate.
    with pytest.raises(ValueError, match="must be a real number, got (True|False)|scalar"):
        make()


@pytest.mark.parametrize("make, name", [
    (lambda: jp.Plate(h=None), "h"),
    (lambda: jp.PotentialFlow(rho=None), "rho"),
    (lambda: jp.PistonTheory(mach=2.0, rho={}), "rho"),
    (lambda: jp.linear_model(jp.Plate(), None, 2, inplane_loads=(None, 1.0)), "Nx"),
])
def test_null_and_wrong_types_name_the_field(make, name):
    # Before: "None is not a valid value for jnp.array", a TypeError for a dict,
    # "`Nx` must be finite, got nan".
    with pytest.raises(ValueError, match=f"`{name}` must be a real number, got"):
        make()
