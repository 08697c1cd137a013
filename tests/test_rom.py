import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxplate as jp
import jaxplate._models.design as design_mod
from jaxplate._app.run import run_scene


@pytest.fixture(scope="module")
def seed_rom():
    plate = jp.Plate()
    linear = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=8), 2)
    return jp.reduced_model(linear, jp.vonkarman_terms(plate, 2, method="dense"))


def _initial(rom, amplitude_h=1.0):
    n = rom.size
    theta0 = np.zeros(n)
    theta0[0] = amplitude_h * float(rom.length)
    theta0[2] = 0.3 * amplitude_h * float(rom.length)  # mode (2, 1): couples through G
    return theta0, np.zeros(n)


def _period(rom):
    return 2 * np.pi / float(rom.linear.natural_frequencies()[0])


def test_energy_conserved_to_the_integrator_tolerance(seed_rom):
    # Undamped gyroscopic conservative model with quartic potential: H is an
    # invariant. Tsit5's drift is measured at two tolerances and two durations:
    # it scales like rtol (fitted slope) and grows at most linearly in time, below
    # 2 rtol per period.
    v = 250.0
    theta0, dtheta0 = _initial(seed_rom)
    drift = {}
    for rtol in (1e-6, 1e-9):
        sim = jp.simulate(seed_rom, v, theta0, dtheta0, 100 * _period(seed_rom),
                          num_saves=2001, rtol=rtol, atol=1e-2 * rtol,
                          solver=diffrax.Tsit5())
        assert sim.successful
        energy = np.asarray(jax.vmap(lambda z: seed_rom.energy(z, v))(sim.z))
        err = np.abs(energy - energy[0]) / energy[0]
        drift[rtol] = (err[:401].max(), err.max())  # 20 and 100 periods
    slope = np.log10(drift[1e-6][1] / drift[1e-9][1]) / 3
    assert 0.85 < slope < 1.15
    for rtol, (d20, d100) in drift.items():
        assert d20 < 2 * rtol * 20
        assert d100 < 2 * rtol * 100
        assert d100 > d20  # it does accumulate: the check is not vacuous
    # The cubic terms matter at this amplitude: the potential is a sizeable share.
    z0 = sim.z[0]
    u = float(seed_rom.nonlinear_potential(z0[: seed_rom.size]))
    assert u > 0.05 * float(seed_rom.energy(z0, v))


def test_damping_dissipates_energy():
    plate = jp.Plate()
    linear = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=8), 2, damping_ratios=0.02)
    rom = jp.reduced_model(linear, jp.vonkarman_terms(plate, 2))
    theta0, dtheta0 = _initial(rom)
    sim = jp.simulate(rom, 250.0, theta0, dtheta0, 20 * _period(rom), num_saves=401)
    energy = np.asarray(jax.vmap(lambda z: rom.energy(z, 250.0))(sim.z))
    # dH/dt = -p.C.p <= 0 (gyroscopic term does no work); allow integrator noise.
    assert np.all(np.diff(energy) < 1e-8 * energy[0])
    assert energy[-1] < 0.5 * energy[0]


def test_diffrax_agrees_with_scipy_dop853(seed_rom):
    v = 300.0
    rom = seed_rom
    n = rom.size
    # Independent NumPy right-hand side from the same matrices and dense tensor.
    minv = np.linalg.inv(np.asarray(rom.linear.mass))
    c = np.asarray(rom.linear.damping_at(v))
    k = np.asarray(rom.linear.stiffness_at(v))
    t4 = np.asarray(rom.nonlinear.cubic_tensor)

    def rhs(t, y):
        th, dth = y[:n], y[n:]
        r = np.einsum("ijkl,j,k,l->i", t4, th, th, th)
        return np.concatenate([dth, -minv @ (c @ dth + k @ th + r)])

    theta0, dtheta0 = _initial(rom)
    duration = 10 * _period(rom)
    ref = solve_ivp(rhs, (0, duration), np.concatenate([theta0, dtheta0]), method="DOP853",
                    rtol=1e-12, atol=1e-16, t_eval=np.linspace(0, duration, 51))
    sim = jp.simulate(rom, v, theta0, dtheta0, duration, num_saves=51, rtol=1e-12,
                      atol=1e-14)
    scale = np.abs(ref.y[:n]).max()
    np.testing.assert_allclose(np.asarray(sim.ts), ref.t, rtol=1e-12)
    assert np.abs(np.asarray(sim.theta) - ref.y[:n].T).max() < 1e-8 * scale


def test_jacobian_is_exact(seed_rom):
    z = jnp.asarray(np.random.default_rng(0).normal(size=2 * seed_rom.size))
    jac = np.asarray(seed_rom.jacobian(z, 300.0))
    e = 1e-6
    fd = np.stack([
        (np.asarray(seed_rom.vector_field(0.0, z + e * ei, 300.0))
         - np.asarray(seed_rom.vector_field(0.0, z - e * ei, 300.0))) / (2 * e)
        for ei in np.eye(z.size)
    ], axis=1)
    np.testing.assert_allclose(jac, fd, rtol=1e-7, atol=1e-7 * np.abs(jac).max())
    # Linear part of the field is Gamma(V).
    np.testing.assert_allclose(
        np.asarray(seed_rom.jacobian(jnp.zeros_like(z), 300.0)),
        np.asarray(seed_rom.first_order_matrix(300.0)), atol=1e-12)


def test_vmap_over_speeds_matches_single_runs(seed_rom):
    theta0, dtheta0 = _initial(seed_rom, 0.5)
    duration = 3 * _period(seed_rom)
    speeds = jnp.array([100.0, 200.0, 300.0])
    batched = jax.vmap(
        lambda v: jp.simulate(seed_rom, v, theta0, dtheta0, duration, num_saves=5).theta
    )(speeds)
    single = jp.simulate(seed_rom, 200.0, theta0, dtheta0, duration, num_saves=5).theta
    np.testing.assert_allclose(batched[1], single, rtol=1e-10, atol=1e-14)
    assert not np.allclose(batched[0], batched[2])


def test_simulate_bad_inputs(seed_rom):
    n = seed_rom.size
    with pytest.raises(ValueError, match="theta0"):
        jp.simulate(seed_rom, 100.0, np.zeros(n + 1), np.zeros(n), 0.01)
    with pytest.raises(ValueError, match="duration"):
        jp.simulate(seed_rom, 100.0, np.zeros(n), np.zeros(n), -1.0)
    with pytest.raises(ValueError, match="speed"):
        jp.simulate(seed_rom, float("nan"), np.zeros(n), np.zeros(n), 0.01)


def test_linear_scene_never_builds_cubic_terms(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("von Karman terms built for a linear analysis")

    monkeypatch.setattr(design_mod, "vonkarman_terms", forbidden)
    small = dict(fluid={"circulation_modes": 4}, modes=2, speed_range=(0.0, 500.0), samples=11)
    out = run_scene(jp.Scene(analyses=("linear",), **small))
    assert "linear" in out and "equilibria" not in out
    with pytest.raises(AssertionError, match="von Karman terms built"):
        run_scene(jp.Scene(analyses=("equilibria",), **small))


def test_shell_membrane_stiffness_is_counted_once():
    plate = jp.Plate(a=0.4, b=0.8, h=0.003, E=70e9, nu=0.33, rho=2700.0)
    k = (0.3, 0.5)
    water = jp.PotentialFlow(circulation_modes=6)
    terms = jp.vonkarman_terms(plate, 2, curvature=k, method="dense")
    shell = jp.linear_model(plate, water, 2, curvature=k)
    from_shell = jp.reduced_model(shell, terms)
    # A flat linear model with shell terms gets the terms' curvature, once.
    from_flat = jp.reduced_model(jp.linear_model(plate, water, 2), terms)
    np.testing.assert_allclose(from_flat.linear.curvature, k, rtol=0)
    scale = float(from_shell.mass_scale * from_shell.time_scale**2)
    for rom in (from_shell, from_flat):
        np.testing.assert_allclose(rom.stiffness(30.0), shell.stiffness_at(30.0) / scale,
                                   rtol=1e-14, atol=0)
        np.testing.assert_allclose(rom.linear.natural_frequencies(),
                                   shell.natural_frequencies(), rtol=1e-14)
    # The nonlinear force is the quadratic + cubic part only, its potential consistent.
    rom = from_shell
    q = jnp.array([0.7, -0.2, 0.4, 0.1])
    theta = rom.length * q
    expect = (terms(theta) - terms.linear @ theta) / (rom.mass_scale * rom.length
                                                      * rom.time_scale**2)
    np.testing.assert_allclose(rom.nonlinear_force(q), expect, rtol=1e-12)
    np.testing.assert_allclose(jax.grad(rom.nonlinear_potential)(q), rom.nonlinear_force(q),
                               rtol=1e-12)
    # The energy's quadratic part is the (shell) linear stiffness: H of a small
    # displacement at rest is q.Kh.q/2 to leading order.
    z = jnp.concatenate([1e-6 * q, jnp.zeros(4)])
    h_lin = 0.5 * (1e-6 * q) @ (rom.stiffness(0.0) @ (1e-6 * q))
    assert abs(float(rom.energy(z, 0.0)) / float(h_lin) - 1) < 1e-5
    # Curvatures that disagree are refused.
    with pytest.raises(ValueError, match="`curvature`"):
        jp.reduced_model(jp.linear_model(plate, water, 2, curvature=(0.3, 0.4)), terms)
