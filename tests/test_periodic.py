"""Periodic orbits by shooting (Newton through diffrax, monodromy by forward-mode
autodiff) against closed forms and published constants."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import AIR, ALU, piston_panel
from scipy.special import ellipk

import jaxplate as jp
from jaxplate._analyses import periodic
from jaxplate._analyses.periodic import (
    _continues,
    _shoot,
    dominant_mode,
    settle,
    system_periodic_orbit,
)
from jaxplate._analyses.shooting import (
    Flow,
    Frozen,
    Shooting,
    floquet_tolerance,
    tangent_prediction,
)
from jaxplate._custom_types import as_real
from jaxplate._physics.basis import max_deflection
from jaxplate._solution import RESULTS, result_name

pytestmark = pytest.mark.default_compilation


def hopf(t, z, mu):
    # Hopf normal form: r' = mu r - r^3, theta' = 1: the cycle r = sqrt(mu), T = 2 pi,
    # non-trivial Floquet multiplier exp(-2 mu T).
    x, y = z
    r2 = x * x + y * y
    return jnp.stack([mu * x - y - x * r2, x + mu * y - y * r2])


def van_der_pol(t, z, mu):
    x, y = z
    return jnp.stack([y, mu * (1 - x * x) * y - x])


def test_hopf_normal_form_cycle_period_and_multipliers():
    mu = 0.09
    o = jp.periodic_orbit(hopf, [0.4, 0.05], 6.0, mu, section=1)
    assert result_name(o.result) == "successful"
    np.testing.assert_allclose(float(o.period), 2 * np.pi, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(o.states), axis=1), np.sqrt(mu),
                               rtol=1e-8)
    mult = np.sort(np.abs(np.asarray(o.floquet_multipliers)))
    np.testing.assert_allclose(mult, [np.exp(-2 * mu * 2 * np.pi), 1.0], rtol=1e-7)
    assert float(o.trivial_multiplier_error) < 1e-8 and bool(o.stable)
    assert o.to_dict()["result"] == "successful"


def test_an_integration_that_cannot_start_fails_at_once_and_says_so():
    # A field or a start that is not finite has every step refused. The flow fails
    # with `dt_min_reached` (not after `max_steps` refused steps, where it had once
    # spent seconds), and the shooting residual, its parameter derivative and the
    # Floquet multipliers are NaN there, never the zero of a state that never moved.
    import diffrax

    flow = Flow(hopf, 1e-10, 1e-12)
    z0, nan = jnp.array([0.4, 0.05]), float("nan")
    healthy = flow(z0, 2 * np.pi, jnp.asarray(0.09))
    assert healthy[1] == diffrax.RESULTS.successful
    for z, mu in ((z0, nan), (z0 * nan, 0.09)):
        _, result = flow(z, 2 * np.pi, jnp.asarray(mu))
        assert result == diffrax.RESULTS.dt_min_reached
        _, _, result = flow.linearised(z, 2 * np.pi, jnp.asarray(mu), parameter=True)
        assert result == diffrax.RESULTS.dt_min_reached
    shooting = Shooting(flow, (1,), 2)
    x = shooting.unknowns(np.asarray(z0), 2 * np.pi)
    fixed = jnp.array([0.05])
    assert np.all(np.isfinite(np.asarray(shooting(x, (fixed, jnp.asarray(0.09))))))
    assert np.all(np.isnan(np.asarray(shooting(x, (fixed, jnp.asarray(nan))))))
    assert np.all(np.isnan(np.asarray(shooting.parameter_derivative(x, fixed, jnp.asarray(nan)))))
    jac, fl = shooting.linearise(x, fixed, jnp.asarray(nan), tol=1e-6)
    assert np.all(np.isnan(np.asarray(jac))) and not bool(fl.stable)


def test_the_monodromy_of_a_stiff_mode_the_orbit_does_not_move_is_accurate():
    # A slow oscillation (omega = 1) beside a fast damped mode it does not excite
    # (omega = 60, damping ratio 0.005). An error norm of the orbit alone sets the
    # steps from the slow motion; at rtol 1e-8 those steps are long for the fast
    # mode's tangent, whose multiplier came out as 1.0000 (neutral) instead of its
    # exact exp(-zeta omega T) = 0.1518.
    import scipy.linalg

    w, zeta = 60.0, 0.005
    a = jnp.array([[0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0],
                   [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -w * w, -2.0 * zeta * w]])
    flow = Flow(lambda t, z, args: a @ z, 1e-8, 1e-10)
    period = 2 * np.pi
    _, phi, result = flow.linearised(jnp.array([1.0, 0.0, 0.0, 0.0]), period, None)
    exact = scipy.linalg.expm(np.asarray(a) * period)
    mult = np.sort(np.abs(np.linalg.eigvals(np.asarray(phi)[:, :4])))
    assert result_name(result) == "successful"
    np.testing.assert_allclose(mult[:2], np.exp(-zeta * w * period), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(phi)[:2, :2], exact[:2, :2], atol=1e-8)


def test_van_der_pol_period_matches_the_published_constant():
    # T(mu = 1) = 6.663286859323130... and the maximum amplitude 2.00861986...
    # (e.g. Grasman, *Asymptotic Methods for Relaxation Oscillations*, 1987, table 1.1).
    o = jp.periodic_orbit(van_der_pol, [2.0, 0.0], 6.5, 1.0, section=1)
    assert result_name(o.result) == "successful"
    np.testing.assert_allclose(float(o.period), 6.663286859323130, rtol=1e-10)
    np.testing.assert_allclose(float(o.initial_state[0]), 2.0086198608, rtol=1e-9)
    assert bool(o.stable) and float(o.trivial_multiplier_error) < 1e-8
    # In reversed time the same cycle repels (from a nearby start the flow runs away,
    # so start from the forward orbit): same period, unstable.
    back = jp.periodic_orbit(lambda t, z, mu: -van_der_pol(t, z, mu),
                             np.asarray(o.initial_state) * (1 + 1e-6),
                             float(o.period) * (1 + 1e-6),
                             1.0, section=1)
    assert result_name(back.result) == "successful"
    np.testing.assert_allclose(float(back.period), 6.663286859323130, rtol=1e-10)
    assert not bool(back.stable)
    np.testing.assert_allclose(np.prod(np.abs(np.asarray(back.floquet_multipliers))),
                               1.0 / np.prod(np.abs(np.asarray(o.floquet_multipliers))),
                               rtol=1e-6)


def test_a_multiple_of_the_period_is_reduced_to_the_minimal_one():
    # From a guess of twice (three times) the period Newton converges onto the cycle
    # run twice (three times), which solves the shooting equations too: the orbit
    # returns to its start at T / k, so it is reported with the minimal period and
    # the minimal period's multipliers.
    for guess in (13.3, 20.0):
        o = jp.periodic_orbit(van_der_pol, jnp.array([2.0, 0.0]), guess, 1.0, section=1)
        assert result_name(o.result) == "successful"
        np.testing.assert_allclose(float(o.period), 6.663286859323130, rtol=1e-10)
        np.testing.assert_allclose(np.asarray(o.states)[-1], np.asarray(o.states)[0],
                                   atol=1e-8)
        mult = np.sort(np.abs(np.asarray(o.floquet_multipliers)))
        np.testing.assert_allclose(mult[0], 8.59695e-4, rtol=1e-4)  # exp(-1.061 T)
        assert float(o.residual) < 1e-8


def rossler(t, z, c):
    x, y, w = z
    return jnp.stack([-y - w, x + 0.2 * y, 0.2 + w * (x - c)])


def test_a_period_doubled_orbit_is_not_a_multiple():
    # Roessler (a = b = 0.2), return times of y = 0 (y' > 0) on the attractor from an
    # independent integration (scipy, rtol 1e-10): 5.749 at c = 2.5; past the first
    # period doubling, at c = 3.5, they alternate 5.3635, 6.1815: the attracting cycle
    # closes after two turns, 11.545, and is no multiple of a shorter one.
    o = jp.periodic_orbit(rossler, [6.614, 0.0, 3.949], 11.5, 3.5, section=1)
    assert result_name(o.result) == "successful" and bool(o.stable)
    np.testing.assert_allclose(float(o.period), 5.3635 + 6.1815, atol=1e-3)
    # Below it, a guess of two turns converges onto the cycle run twice: reduced.
    o = jp.periodic_orbit(rossler, [4.581, 0.0, 1.527], 11.5, 2.5, section=1)
    assert result_name(o.result) == "successful" and bool(o.stable)
    np.testing.assert_allclose(float(o.period), 5.749, atol=1e-3)


def test_failure_is_an_outcome():
    o = jp.periodic_orbit(van_der_pol, [1.0, 0.0], 3.0, 1.0, section=1, max_steps=1)
    assert result_name(o.result) == "max_steps_reached"
    # The equilibrium solves the shooting equations for any period: not an orbit.
    eq = jp.periodic_orbit(van_der_pol, [1e-12, 0.0], 6.0, 1.0, section=1)
    assert result_name(eq.result) == "spurious_root"
    with pytest.raises(ValueError, match="section"):
        jp.periodic_orbit(van_der_pol, [1.0, 0.0], 3.0, 1.0, section=2)
    with pytest.raises(ValueError, match="period"):
        jp.periodic_orbit(van_der_pol, [1.0, 0.0], -3.0, 1.0, section=1)


def test_single_mode_backbone_is_the_exact_duffing_period():
    # One mode in vacuo: q'' + q + g q^3 = 0 (tau = omega_11 t, q = theta / h) with
    # g = E pi^4 h^2 (1/a^4 + 1/b^4) / (16 rho omega_11^2) (DESIGN.md section 4);
    # period 4 K(m) / sqrt(1 + g A^2), m = g A^2 / (2 (1 + g A^2)) (section 5).
    plate = jp.Plate(a=0.6, b=0.4)
    rom = jp.reduced_model(jp.linear_model(plate, None, 1), jp.vonkarman_terms(plate, 1))
    amps = np.array([0.5, 1.5])
    bb = jp.backbone(rom, 0.0, amps * float(plate.h))
    assert result_name(bb.result) == "successful"
    E, h, rho, a, b = (float(getattr(plate, k)) for k in ("E", "h", "rho", "a", "b"))
    w = float(rom.time_scale)
    g = E * np.pi**4 * h**2 * (1 / a**4 + 1 / b**4) / (16 * rho * w**2)
    m = g * amps**2 / (2 * (1 + g * amps**2))
    period = 4 * ellipk(m) / np.sqrt(1 + g * amps**2) / w
    np.testing.assert_allclose(bb.periods, period, rtol=1e-9)
    np.testing.assert_allclose(bb.frequencies, 2 * np.pi / period, rtol=1e-9)
    assert bb.to_dict()["master"] == 0


@pytest.fixture(scope="module")
def panel():
    return piston_panel()


def test_piston_panel_limit_cycles_grow_like_the_square_root_past_the_hopf_point(panel):
    # Supersonic square panel, piston theory with aerodynamic damping (mass ratio
    # 0.1, M = 2): von Karman stretching makes the Hopf point supercritical, so past
    # it a stable cycle grows like sqrt(lambda - lambda_cr) (DESIGN.md section 6).
    alu, air = ALU, AIR
    lin, rom, hopf = panel
    vh = float(hopf.speed)
    lam_c = float(air.dynamic_pressure_parameter(alu, vh))
    cycles, guess = [], None
    for f in (1.01, 1.02, 1.04):
        c = jp.limit_cycle(rom, f * vh, guess=guess)
        assert result_name(c.result) == "successful" and bool(c.stable)
        mult = np.sort(np.abs(np.asarray(c.floquet_multipliers)))
        assert float(c.orbit.trivial_multiplier_error) < 1e-8 and mult[-2] < 1.0
        cycles.append(c)
        guess = c
    # The first cycle was found from a short direct integration; integrating until
    # the amplitude settles to 1e-4 (the seed's rhombs) lands on the shooting solution.
    first = cycles[0]
    assert abs(first.settled_max_deflection / float(first.max_deflection) - 1) < 0.1
    zs, _, _, settled = settle(rom, first.speed)
    amp = max_deflection(zs[-zs.shape[0] // 10:, :rom.size] * float(rom.length),
                         rom.linear.modes).max()
    assert settled and abs(amp / float(first.max_deflection) - 1) < 5e-3
    lam = np.array([float(air.dynamic_pressure_parameter(alu, c.speed)) for c in cycles])
    amp = np.array([float(c.max_deflection) for c in cycles])
    exponent = np.polyfit(np.log(lam - lam_c), np.log(amp), 1)[0]
    assert abs(exponent - 0.5) < 0.03
    with pytest.raises(ValueError, match="stable"):
        jp.limit_cycle(rom, 0.9 * vh)
    # The Hopf normal form: supercritical, and its law W = K sqrt(lambda - lambda_cr)
    # meets the exact branch with an error that vanishes linearly at the onset.
    verdict = jp.hopf_verdict(rom, hopf)
    assert verdict.supercritical and verdict.normal_form.lyapunov < 0
    err = verdict.max_deflection(lam) / amp - 1
    assert abs(err[0]) < 5e-3
    np.testing.assert_allclose(err[1] / err[0], (lam[1] - lam_c) / (lam[0] - lam_c), rtol=0.2)


def test_a_limit_cycle_from_a_multiple_period_guess_has_the_minimal_period(panel):
    # A guess of twice the period converges onto the cycle run twice; the result is
    # the cycle itself, with its period and amplitude.
    lin, rom, hopf = panel
    c = jp.limit_cycle(rom, 1.02 * float(hopf.speed))
    assert result_name(c.result) == "successful" and bool(c.stable)
    for k in (2, 3):
        twice = jp.limit_cycle(rom, c.speed, guess=(np.asarray(c.orbit.states),
                                                    k * float(c.orbit.period)))
        assert result_name(twice.result) == "successful" and bool(twice.stable)
        np.testing.assert_allclose(float(twice.period), float(c.period), rtol=1e-9)
        np.testing.assert_allclose(float(twice.max_deflection), float(c.max_deflection),
                                   rtol=1e-6)
        np.testing.assert_allclose(np.sort(np.abs(np.asarray(twice.floquet_multipliers))),
                                   np.sort(np.abs(np.asarray(c.floquet_multipliers))),
                                   rtol=1e-6, atol=1e-12)


def test_the_verdict_needs_nonlinear_terms(panel):
    # Without von Karman terms the cubic normal-form coefficient is 0: no verdict.
    lin, _, hopf = panel
    with pytest.raises(ValueError, match="von Karman"):
        jp.hopf_verdict(lin.system(), hopf)


def test_damped_piston_cycles_are_the_ones_direct_integration_settles_on():
    # Modal structural damping 0.005 on the (6, 1) strip model: from just past the
    # Hopf point to twice its dynamic pressure, the cycle found by a short
    # integration and shooting is the one a long direct integration (peak amplitude
    # settled to 1e-4) lands on, and it is stable.
    design = jp.Design(plate=ALU, fluid=AIR, damping_ratio=0.005)
    rom = jp.build(design, (6, 1), nonlinear=True)
    cps = jp.critical_points(rom.linear, float(AIR.speed_for_lambda(ALU, 900.0)), num=41)
    vh = float([p for _, p in cps if p is not None and p.kind == "hopf"][0].speed)
    for ratio in (1.1, 2.0):
        speed = vh * np.sqrt(ratio)
        c = jp.limit_cycle(rom, speed)
        assert result_name(c.result) == "successful" and bool(c.stable)
        zs, _, _, settled = settle(rom, speed)
        amp = max_deflection(zs[-zs.shape[0] // 10:, :rom.size] * float(rom.length),
                             rom.linear.modes).max()
        assert settled
        np.testing.assert_allclose(float(c.max_deflection), amp, rtol=5e-4)


def test_chord_steps_find_the_cycle_of_newton_steps(panel):
    # `shoot` with chord steps (the default from CHORD_SIZE states) and with a Newton
    # matrix at every step, from the cycle at a 1% lower speed (a continuation step):
    # the same cycle to 1e-8, the same multipliers (both the monodromy at the flow's
    # tolerances), Newton steps on one side and chord steps on the other.
    _, rom, hopf = panel
    speed = 1.02 * float(hopf.speed)
    c = jp.limit_cycle(rom, speed)
    n = rom.size
    k = dominant_mode(c.orbit.states, n)
    shooting = Shooting(Flow(Frozen(rom), 1e-10, 1e-12), (n + k,), 2 * n)
    x0 = shooting.unknowns(c.orbit.initial_state, c.orbit.period)
    kw = dict(family=False, rtol=1e-9, atol=1e-9, max_steps=40, tol=floquet_tolerance(1e-10))
    args = (x0, np.zeros(1), jnp.asarray(1.01 * speed), np.linspace(0.0, 1.0, 65))
    dense = _shoot(shooting, *args, chord=False, **kw)
    chord = _shoot(shooting, *args, chord=True, **kw)
    for orbit in (dense, chord):
        assert result_name(orbit.result) == "successful" and bool(orbit.stable)
    assert int(chord.num_steps) > int(dense.num_steps)  # chord steps: more, cheaper
    scale = np.max(np.abs(np.asarray(dense.initial_state)))
    np.testing.assert_allclose(np.asarray(chord.initial_state), np.asarray(dense.initial_state),
                               rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(float(chord.period), float(dense.period), rtol=1e-8)
    got, want = (np.asarray(o.floquet_multipliers) for o in (chord, dense))
    assert np.max(np.min(np.abs(got[:, None] - want[None, :]), axis=1)) < 1e-7


def test_a_continuation_step_too_long_for_newton_settles_from_its_guess(panel):
    # Steps too long for Newton, to 1.2 Hopf speeds. From the stable cycle at 1.02
    # the iterates diverge, and say so (`diverged`, within a few steps). From the
    # one at 1.01 the path depends on round-off: diverging, or converging after some
    # 20 steps onto this cycle or onto a far larger unstable orbit. From either guess
    # `limit_cycle` ends on the cycle found without a guess (settling from the
    # guess's state where shooting did not continue the branch).
    _, rom, hopf = panel
    vh, n = float(hopf.speed), rom.size
    fresh = jp.limit_cycle(rom, 1.2 * vh)
    assert result_name(fresh.result) == "successful" and bool(fresh.stable)
    for start in (1.02, 1.01):
        c0 = jp.limit_cycle(rom, start * vh)
        assert result_name(c0.result) == "successful" and bool(c0.stable)
        if start == 1.02:
            k = dominant_mode(c0.orbit.states, n)
            shot = system_periodic_orbit(rom, 1.2 * vh, np.asarray(c0.orbit.initial_state),
                                         float(c0.orbit.period), section=n + k)
            assert result_name(shot.result) == "diverged" and int(shot.num_steps) < 10
        step = jp.limit_cycle(rom, 1.2 * vh, guess=c0)
        assert result_name(step.result) == "successful" and bool(step.stable)
        np.testing.assert_allclose(float(step.max_deflection), float(fresh.max_deflection),
                                   rtol=1e-8)
        np.testing.assert_allclose(float(step.period), float(fresh.period), rtol=1e-8)
        if start == 1.02:
            assert np.isfinite(step.settling_time) and step.settling_time > 0
    # A step Newton takes (1.1 to 1.2) is the shooting solution, with no settling.
    near = jp.limit_cycle(rom, 1.2 * vh, guess=jp.limit_cycle(rom, 1.1 * vh))
    assert np.isnan(near.settling_time)
    np.testing.assert_allclose(float(near.max_deflection), float(fresh.max_deflection),
                               rtol=1e-8)
    # Below the (supercritical) onset the cycle has shrunk away: the shot ends on the
    # flat state, and is returned as it is, with no settling.
    below = jp.limit_cycle(rom, 0.95 * vh, guess=fresh)
    assert result_name(below.result) == "spurious_root" and np.isnan(below.settling_time)
    # A guess whose stability is unknown (states and a period) is not second-guessed.
    tuple_step = jp.limit_cycle(rom, 1.2 * vh, guess=(np.asarray(c0.orbit.states),
                                                      float(c0.orbit.period)))
    assert np.isnan(tuple_step.settling_time)


def test_newton_that_runs_off_to_ever_longer_periods_stops_at_once(panel):
    # From the cycle at 1.5 Hopf speeds (unstable: a real multiplier near 1.22 that
    # a symmetric motion does not see) to 2: Newton's periods grew two- to threefold
    # at every step (2.2, 4.3, 8.3, 19.6, 61, 163, ... until an integration failed,
    # after 4.9 s, as measured before this rule). It stops once the next period would
    # leave a factor 4 of the guess's, and `limit_cycle` returns that outcome: from
    # an unstable guess it does not settle. The guess is the orbit alone (no speed,
    # so no tangent prediction at any size): Newton starts from the cycle at 1.5.
    _, rom, hopf = panel
    vh = float(hopf.speed)
    c0 = jp.limit_cycle(rom, 1.5 * vh)
    assert result_name(c0.result) == "successful" and not bool(c0.stable)
    step = jp.limit_cycle(rom, 2.0 * vh, guess=c0.orbit)
    assert result_name(step.result) == "diverged" and int(step.orbit.num_steps) <= 3
    assert 1.0 < float(step.orbit.period) / float(c0.orbit.period) <= 4.0
    assert np.isnan(step.settling_time)


def test_a_continuation_step_starts_from_the_tangent_prediction(panel, monkeypatch):
    # `limit_cycle(rom, speed, guess=cycle)` starts Newton from the tangent prediction
    # `x - (dr/dx)^{-1} dr/dp dp`, from the guess's monodromy and one tangent in the
    # speed. It is first order: its error falls as dp^2 (the guess's own, dp).
    # `limit_cycle` predicts from `_PREDICT_SIZE` states on (chord steps); here it
    # is lowered to reach the 2 x 2 panel.
    monkeypatch.setattr(periodic, "_PREDICT_SIZE", 0)
    _, rom, hopf = panel
    vh, n = float(hopf.speed), rom.size
    c0 = jp.limit_cycle(rom, 1.1 * vh)
    k = dominant_mode(c0.orbit.states, n)
    shooting = Shooting(Flow(Frozen(rom), 1e-10, 1e-12), (n + k,), 2 * n)
    x0 = shooting.unknowns(c0.orbit.initial_state, c0.orbit.period)
    errors, raw = [], []
    for h in (0.02, 0.01):
        c1 = jp.limit_cycle(rom, (1.1 + h) * vh, guess=c0)
        assert result_name(c1.result) == "successful"
        x1 = shooting.unknowns(c1.orbit.initial_state, c1.orbit.period)
        x = tangent_prediction(shooting, jnp.asarray(x0), np.zeros(1), c0.orbit.monodromy,
                               as_real(1.1 * vh), as_real((1.1 + h) * vh))
        errors.append(np.linalg.norm(np.asarray(x) - x1))
        raw.append(np.linalg.norm(x0 - x1))
    assert 3.0 < errors[0] / errors[1] < 5.0 and 1.5 < raw[0] / raw[1] < 2.5
    assert errors[1] < 0.05 * raw[1]
    # The step ends on the cycle found without a guess, in fewer Newton steps than
    # from the guess's orbit alone (no speed: no prediction).
    fresh = jp.limit_cycle(rom, 1.12 * vh)
    step = jp.limit_cycle(rom, 1.12 * vh, guess=c0)
    unpredicted = jp.limit_cycle(rom, 1.12 * vh, guess=c0.orbit)
    np.testing.assert_allclose(float(step.max_deflection), float(fresh.max_deflection),
                               rtol=1e-8)
    np.testing.assert_allclose(float(step.period), float(fresh.period), rtol=1e-8)
    assert int(step.orbit.num_steps) < int(unpredicted.orbit.num_steps)
    # Where Newton from the orbit alone runs off (the test above: 1.5 to 2 Hopf
    # speeds), the prediction converges on the cycle found without a guess.
    c15 = jp.limit_cycle(rom, 1.5 * vh)
    far = jp.limit_cycle(rom, 2.0 * vh, guess=c15)
    np.testing.assert_allclose(float(far.max_deflection),
                               float(jp.limit_cycle(rom, 2.0 * vh).max_deflection), rtol=1e-8)
    # A prediction that is not finite, or changes the state by more than twice the
    # orbit's size (a step far too long, or near a fold), is not taken.
    for monodromy, p1 in ((np.full((2 * n, 2 * n), np.nan), 1.12), (c0.orbit.monodromy, 3.0)):
        x = tangent_prediction(shooting, jnp.asarray(x0), np.zeros(1), monodromy,
                               as_real(1.1 * vh), as_real(p1 * vh))
        np.testing.assert_array_equal(np.asarray(x), x0)
    # Where a non-trivial multiplier lies within 0.1 of 1 (a fold or a branch point
    # near: the Newton matrix nearly singular) no prediction is made.
    assert periodic._regular(c0.orbit)
    near = eqx.tree_at(lambda o: o.floquet_multipliers, c0.orbit,
                       jnp.asarray([1.0, 0.95, 0.5, 0.5j], complex))
    assert not periodic._regular(near)
    # A predicted shot that fails is followed by one from the guess as it is. (From
    # 1e150 times the cycle the cubic force overflows and the first integration fails;
    # from 100 times it, Newton diverges or lands on a far orbit depending on
    # round-off.)
    monkeypatch.setattr(periodic, "_predicted", lambda rom, cycle, speed, section, kw: (
        1e150 * np.asarray(cycle.orbit.initial_state), float(cycle.orbit.period)))
    rescued = jp.limit_cycle(rom, 1.12 * vh, guess=c0)
    assert int(rescued.orbit.num_steps) == int(unpredicted.orbit.num_steps)
    np.testing.assert_allclose(float(rescued.max_deflection),
                               float(unpredicted.max_deflection), rtol=1e-12)
    # Below the size threshold (its default) a step is not predicted: as from the orbit.
    monkeypatch.undo()
    plain = jp.limit_cycle(rom, 1.12 * vh, guess=c0)
    assert int(plain.orbit.num_steps) == int(unpredicted.orbit.num_steps)
    # A guess of another model's size is refused, naming the argument.
    short = eqx.tree_at(lambda c: c.orbit.initial_state, c0, c0.orbit.initial_state[:-2])
    with pytest.raises(ValueError, match="`guess` is an orbit of 6 states; this model has 8"):
        jp.limit_cycle(rom, 1.12 * vh, guess=short)


def test_a_step_onto_an_unstable_orbit_continues_the_branch_only_near_its_guess(panel):
    # The rule behind `limit_cycle`'s settling after a step from a stable guess: an
    # unstable result continues the branch when its amplitude is within a factor 2
    # of the guess's (a branch loses stability continuously), not when it is farther
    # (another orbit); a stable one always does, a failed one never.
    _, rom, hopf = panel
    n = rom.size
    guess = jp.limit_cycle(rom, 1.02 * float(hopf.speed)).orbit

    def variant(scale, stable, result="successful"):
        return eqx.tree_at(lambda o: (o.states, o.stable, o.result), guess,
                           (guess.states * scale, jnp.asarray(stable), getattr(RESULTS, result)))

    assert _continues(variant(1.5, False), guess, n)
    assert _continues(variant(0.6, False), guess, n)
    assert not _continues(variant(3.0, False), guess, n)
    assert not _continues(variant(0.3, False), guess, n)
    assert _continues(variant(3.0, True), guess, n)
    assert not _continues(variant(1.0, True, "max_steps_reached"), guess, n)
