"""Stress suite (issue 8): extreme parameters, bad inputs and faults, fast cases.

Each case asserts what it checks against a closed form, an exact scaling law or an
independent computation; no case may return a plausible wrong answer. The longer
cases (`Ns` to 10, `N1` to 40, long integrations, the full 21-start experiment)
are in `benchmarks/stress/run_stress.py`, which writes `benchmarks/stress/results.md`.
"""

import numpy as np
import pytest

import jaxplate as jp
from jaxplate._analyses.critical import solve_critical_point
from jaxplate._solution import result_name

SEED = jp.Plate()
ALU = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)


@pytest.fixture(scope="module")
def seed4():
    """The seed plate with the issue's settings: 4 x 4 modes, N1 = 16."""
    return jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=16), 4)


@pytest.fixture(scope="module")
def seed3():
    """A cheaper seed model (3 x 3 modes, N1 = 8) and its exact map."""
    model = jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=8), 3)
    return model, jp.stability_map(model, 1400.0, num=41)


# ------------------------------------------------------------- Newton verdicts


def _onset_speeds(smap):
    return np.array([t.speed for t in smap.transitions
                     if t.kind in ("coupled_mode_flutter", "flutter_end")])


def test_flutter_newton_from_spread_starts_never_reports_a_wrong_point(seed3):
    # Starts at 535 and 970 m/s with the right frequency and half of it: every
    # point reported converged is a coupled-mode-flutter onset or end of the map
    # (bisection on the counts, independent of Newton) to 1e-8. (The 21 starts of
    # issue 8 on the 4 x 4 model are in benchmarks/stress/run_stress.py.)
    model, smap = seed3
    wf = next(t.frequency for t in smap.transitions if t.kind == "coupled_mode_flutter")
    exact = _onset_speeds(smap)
    converged = 0
    for w in (wf, 0.5 * wf):
        for v in (535.0, 970.0):
            p = solve_critical_point(model, "coupled_mode_flutter", v, w)
            assert float(p.frequency) >= 0 or not bool(p.converged)
            if bool(p.converged):
                converged += 1
                assert np.min(np.abs(exact / float(p.speed) - 1)) < 1e-8, p.to_dict()
            else:
                assert result_name(p.result) != "successful"
    assert converged >= 2  # the check does not refuse everything


def test_hopf_newton_far_starts_report_no_wrong_point():
    # Damped piston theory: far starts land on roots of the Hopf system at negative
    # speeds (Hopf points of the reversed flow). Before issue 8 the first start was
    # reported converged at 6.97 m/s (the onset is 203.87 m/s); now a converged
    # point has an eigenvalue on the axis at i w.
    model = jp.linear_model(ALU, jp.PistonTheory(mach=2.0), 3, damping_ratios=0.005)
    outcomes = []
    for v, w in [(20.39, 82.1), (200.0, 270.0)]:
        p = solve_critical_point(model, "hopf", v, w)
        outcomes.append(result_name(p.result))
        if bool(p.converged):
            eigs = np.asarray(model.eigenvalues(float(p.speed)))
            gap = np.min(np.abs(eigs - 1j * float(p.frequency)))
            assert gap < 1e-9 * float(p.frequency)
    assert outcomes == ["spurious_root", "successful"]


def test_divergence_newton_from_one_metre_per_second(seed4):
    model = seed4
    p = solve_critical_point(model, "divergence", 1.0)
    assert bool(p.converged) and int(p.index) == 2
    np.testing.assert_allclose(float(p.speed), float(model.divergence_speeds()[2]), rtol=1e-12)


# ------------------------------------------------------------ extreme parameters


def _first_divergence(plate, fluid=None, ns=2):
    fluid = jp.PotentialFlow(circulation_modes=6) if fluid is None else fluid
    return float(jp.linear_model(plate, fluid, ns).divergence_speeds()[0])


def test_thin_and_thick_plates_follow_the_divergence_scaling():
    # K_s scales as D ~ h^3 and the fluid stiffness does not depend on h:
    # V_d ~ h^(3/2) exactly, from h = 0.1 mm to h = 10 cm (h/a = 0.2).
    ref = _first_divergence(SEED)
    h0 = float(SEED.h)
    for h in (1e-4, 1e-1):
        vd = _first_divergence(jp.Plate(h=h))
        np.testing.assert_allclose(vd, ref * (h / h0) ** 1.5, rtol=1e-10)


def test_air_to_water_density_scaling():
    # V_d ~ 1/sqrt(rho_fluid) (the fluid stiffness is rho V^2 times a kernel).
    water = _first_divergence(SEED, jp.PotentialFlow(rho=1000.0, circulation_modes=6))
    air = _first_divergence(SEED, jp.PotentialFlow(rho=1.2, circulation_modes=6))
    np.testing.assert_allclose(air, water * np.sqrt(1000.0 / 1.2), rtol=1e-10)


@pytest.mark.parametrize("beta", [1 / 30, 30.0])
def test_extreme_aspect_ratios(beta):
    a = 0.5
    plate = jp.Plate(a=a, b=beta * a)
    fluid = jp.PotentialFlow(circulation_modes=6)
    model = jp.linear_model(plate, fluid, 3)
    # In vacuo the modes are exact; the wet frequencies are below the dry ones
    # (added mass), and the kernel stays negative definite.
    wet = np.asarray(model.natural_frequencies())
    dry = np.asarray(model.dry_frequencies())
    assert np.all(np.isfinite(wet)) and np.all(wet < dry)
    A = np.asarray(jp.hypersingular_matrix(a, beta * a, 6))
    assert np.linalg.eigvalsh(A).max() < 0
    vd = np.asarray(model.divergence_speeds())
    assert np.all(vd > 0) and np.all(np.diff(vd) >= 0)
    # The map locates the first divergence at the exact speed.
    smap = jp.stability_map(model, 1.5 * vd[0], num=21)
    assert smap.transitions[0].kind == "divergence"
    np.testing.assert_allclose(smap.transitions[0].speed, vd[0], rtol=1e-12)


def test_speeds_far_past_flutter(seed3):
    model, smap = seed3
    vf = smap.flutter_speed
    for factor in (10.0, 100.0):
        eigs = np.asarray(model.eigenvalues(factor * vf))
        assert np.all(np.isfinite(eigs))
        # Conservative gyroscopic: the spectrum is symmetric about the imaginary
        # axis, and far past flutter it is unstable.
        np.testing.assert_allclose(np.sort(eigs.real), np.sort(-eigs.real),
                                   atol=1e-8 * np.abs(eigs).max())
        assert eigs.real.max() > 0


def test_more_plate_modes_converge():
    # The first divergence speed converges with Ns (5 -> 6 changes it < 1 %, less
    # than 4 -> 5).
    fluid = jp.PotentialFlow(circulation_modes=8)
    vd = [_first_divergence(SEED, fluid, ns) for ns in (4, 5, 6)]
    assert abs(vd[2] / vd[1] - 1) < 1e-2
    assert abs(vd[2] / vd[1] - 1) <= abs(vd[1] / vd[0] - 1)


def test_kernel_at_24_circulation_modes():
    A = np.asarray(jp.hypersingular_matrix(1.0, 1.0, 24))
    assert np.linalg.eigvalsh(A).max() < 0
    np.testing.assert_allclose(A, A.T, atol=1e-13 * np.abs(A).max())


# ----------------------------------------------------------------- bad inputs


def _bad_inputs():
    model = jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=4), 2)
    rom = jp.reduced_model(jp.linear_model(SEED, None, 2), jp.vonkarman_terms(SEED, 2))
    th = np.zeros(4)
    th[0] = 1e-3
    nan = th.copy()
    nan[0] = np.nan
    sim = jp.simulate
    return [
        ("speed_guess", lambda: solve_critical_point(model, "divergence", np.ones(3))),
        ("speed_guess", lambda: solve_critical_point(model, "divergence", -5.0)),
        ("frequency_guess", lambda: solve_critical_point(model, "hopf", 300.0, np.nan)),
        ("kind", lambda: solve_critical_point(model, "hopf", 300.0, 100.0)),
        ("theta", lambda: jp.vonkarman_force(SEED, nan)),
        ("theta", lambda: jp.vonkarman_force(SEED, th + 1j)),
        ("rtol", lambda: sim(rom, 0.0, th, 0 * th, 1e-3, rtol=-1.0)),
        ("atol", lambda: sim(rom, 0.0, th, 0 * th, 1e-3, atol=0.0)),
        ("max_steps", lambda: sim(rom, 0.0, th, 0 * th, 1e-3, max_steps=0)),
        ("theta0", lambda: sim(rom, 0.0, np.stack([th, th]), 0 * th, 1e-3)),
        ("order", lambda: jp.hypersingular_matrix(1.0, 1.0, 32, order=20)),
        ("aspect ratio", lambda: jp.hypersingular_matrix(1e-300, 1.0, 2)),
        ("v_max", lambda: jp.stability_map(model, -1.0)),
        ("h", lambda: jp.Plate(h=-1e-3)),
    ]


def test_bad_inputs_raise_value_errors_naming_the_argument():
    cases = _bad_inputs()
    assert len(cases) == 14
    for name, call in cases:
        with pytest.raises(ValueError, match=name):
            call()


# -------------------------------------------------------------- faults survived


def test_faults_are_outcomes_not_crashes():
    # A start from which Newton's iterates run off to NaN.
    coal = jp.linear_model(ALU, jp.PistonTheory(mach=2.0, aerodynamic_damping=False), 3)
    p = solve_critical_point(coal, "coalescence_flutter", 19.98, 81.67)
    assert result_name(p.result) == "diverged" and not bool(p.converged)
    # A sweep that overflows: marked, not stable.
    model = jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=4), 2)
    with pytest.warns(UserWarning):
        smap = jp.stability_map(model, 1e300, num=5)
    assert result_name(smap.result) == "nonfinite"
    assert not any(iv.stable for iv in smap.intervals if not iv.finite)
