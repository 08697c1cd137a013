"""Static equilibria (buckled states) of the reduced model (moved from test_rom.py)."""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._solution import result_name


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


def test_the_mirrored_branch_is_the_other_continuation(seed_rom):
    # The flat plate's -theta partner, built without a continuation, against the
    # continuation of the other root: states, speeds, tangents, stability, events
    # and Newton steps (a flat plate's branch has no folds, so its events list is
    # compared but the states and stability carry the check).
    vd = float(seed_rom.linear.divergence_speeds()[0])
    speeds = vd * (1 + np.array([0.01, 0.1, 0.3, 0.8]))
    up = jp.equilibrium_branch(seed_rom, speeds, sign=1, v_min=0.5 * vd)
    down = jp.equilibrium_branch(seed_rom, speeds, sign=-1, v_min=0.5 * vd)
    mirror = jp.mirrored_branch(seed_rom, up)
    assert mirror.sign == down.sign == -1
    scale = np.nanmax(np.abs(up.theta))
    np.testing.assert_allclose(mirror.theta, down.theta, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(mirror.branch.states, down.branch.states, rtol=0,
                               atol=1e-12 * np.abs(up.branch.states).max())
    np.testing.assert_allclose(mirror.branch.tangents, down.branch.tangents, rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(mirror.branch.parameter, down.branch.parameter, rtol=1e-14)
    for name in ("speeds", "max_deflection", "stable", "real_unstable", "complex_unstable",
                 "newton_steps", "converged"):
        np.testing.assert_allclose(getattr(mirror, name), getattr(down, name), rtol=1e-12)
    assert [(e.name, e.index) for e in mirror.branch.events] == [
        (e.name, e.index) for e in down.branch.events]
    assert mirror.to_dict().keys() == down.to_dict().keys()
    assert np.all(np.abs(mirror.theta[mirror.converged]).max(axis=1) > 0)  # not flat
    # The mirrored states are equilibria.
    for v, th in zip(mirror.speeds, mirror.theta):
        q = jnp.asarray(th) / seed_rom.length
        res = np.asarray(seed_rom.static_residual(q, v))
        assert np.abs(res).max() < 1e-10 * np.abs(np.asarray(seed_rom.stiffness(0.0) @ q)).max()
    # A shell has no such symmetry (quadratic terms), and a linear model no branches.
    shell = _shell()
    with pytest.raises(ValueError, match="shell .* sign=-1"):
        jp.mirrored_branch(shell, up)
    with pytest.raises(ValueError, match="no von Karman terms"):
        jp.mirrored_branch(seed_rom.linear.system(), up)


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


def test_equilibrium_branch_result_and_failures(seed_rom):
    vd = float(seed_rom.linear.divergence_speeds()[0])
    branch = jp.equilibrium_branch(seed_rom)  # the continuation points themselves
    assert isinstance(branch, eqx.Module) and isinstance(branch.branch, jp.Branch)
    assert result_name(branch.result) == "left_parameter_range"
    assert branch.divergence_speed == pytest.approx(vd, rel=1e-12)
    np.testing.assert_allclose(branch.speeds[[0, -1]], vd * np.array([1.0001, 1.5]),
                               rtol=1e-12)
    assert np.all(np.diff(branch.speeds) > 0) and branch.converged.all()
    assert branch.branch.events == ()  # supercritical: no fold, no bifurcation
    json.dumps(branch.to_dict())
    # A continuation stopped early (max_points): the speeds it did not reach are
    # failures, not states.
    speeds = vd * np.array([1.01, 1.1, 1.4])
    short = jp.equilibrium_branch(seed_rom, speeds, max_points=3)
    assert result_name(short.result) == "max_steps_reached"
    assert short.converged.tolist() == [True, False, False]
    assert np.isnan(short.theta[1:]).all() and not short.stable[1:].any()
    full = jp.equilibrium_branch(seed_rom, speeds)
    np.testing.assert_allclose(short.theta[0], full.theta[0], rtol=1e-10)


def _shell():
    plate = jp.Plate(a=0.4, b=0.8, h=0.003, E=70e9, nu=0.33, rho=2700.0)
    linear = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=6), 2)
    return jp.reduced_model(linear, jp.vonkarman_terms(plate, 2, curvature=(0.0, 0.5)))


def test_shell_snap_through_folds():
    # Aluminium shallow shell (ky = 0.5 1/m) in water: the buckled branch born at
    # divergence turns back at a fold, runs down to a second fold below V_d and
    # climbs again on the large-deflection (snap-through) state: an S-curve.
    rom = _shell()
    flat = jp.linear_model(rom.linear.plate, rom.linear.fluid, rom.linear.modes)
    vd_flat = float(flat.divergence_speeds()[0])
    speeds = np.array([48.70, 50.0, 55.0])
    up = jp.equilibrium_branch(rom, speeds, v_min=40.0)
    vd = up.divergence_speed
    # The shell's membrane stiffness raises divergence far above the flat plate's;
    # there Kh(V) is singular, and the linear model (which carries the curvature)
    # gives the same speed.
    assert vd > 3 * vd_flat
    assert vd == pytest.approx(float(rom.linear.divergence_speeds()[0]), rel=1e-9)
    k = np.linalg.eigvalsh(np.asarray(rom.stiffness(vd)))
    assert np.abs(k).min() < 1e-10 * np.abs(k).max()

    assert result_name(up.result) == "left_parameter_range"
    br = up.branch
    assert br.parameter[-1] == pytest.approx(55.0, rel=1e-12)
    # Every point is an equilibrium.
    for q, v in zip(br.states, br.parameter):
        res = np.asarray(rom.static_residual(jnp.asarray(q), v))
        assert np.abs(res).max() < 1e-10 * np.abs(np.asarray(rom.stiffness(0.0)) @ q).max()

    folds = up.folds
    assert len(folds) == 2
    upper, lower = folds
    assert lower.parameter < vd < upper.parameter < speeds[0] + 0.1
    for fold, extremum in ((upper, np.max), (lower, np.min)):
        q, v = jnp.asarray(fold.state), fold.parameter
        res = np.asarray(rom.static_residual(q, v))
        assert np.abs(res).max() < 1e-10 * np.abs(np.asarray(rom.stiffness(0.0) @ q)).max()
        # A fold: the static Jacobian Kh(V) + dNh/dq is singular there...
        jac = np.asarray(jax.jacfwd(lambda x: rom.static_residual(x, v))(q))
        sv = np.linalg.svd(jac, compute_uv=False)
        assert sv[-1] < 1e-7 * sv[0]
        # ... the speed turns (an extremum among the neighbouring points) ...
        i = fold.index
        near = br.parameter[max(i - 3, 0): i + 4]
        assert v == pytest.approx(extremum(np.append(near, v)), abs=1e-12)
        # ... and one real eigenvalue of the linearisation passes through zero.
        assert abs(int(br.real_unstable[i + 1]) - int(br.real_unstable[i])) == 1

    # Samples: 48.70 m/s lies inside the hysteresis interval (lower, upper): three
    # states (small, middle, snapped-through), in arclength order.
    np.testing.assert_allclose(up.speeds, [48.70, 48.70, 48.70, 50.0, 55.0])
    assert up.converged.all()
    assert np.all(np.diff(up.max_deflection[:3]) > 0)
    assert up.max_deflection[2] > 5 * up.max_deflection[0]
    assert up.stable[2:].all() and not up.stable[1]  # the middle state is unstable
    for v, th in zip(up.speeds, up.theta):
        q = jnp.asarray(th) / rom.length
        res = np.asarray(rom.static_residual(q, v))
        assert np.abs(res).max() < 1e-10 * np.abs(np.asarray(rom.stiffness(0.0) @ q)).max()

    # The other root is the mirror image under x -> a - x (theta_ij -> (-1)^(i+1)
    # theta_ij; the static problem is symmetric): same folds, mirrored states.
    down = jp.equilibrium_branch(rom, speeds, v_min=40.0, sign=-1)
    mirror = np.array([(-1.0) ** (m // 2) for m in range(4)])  # i = m // 2 + 1
    np.testing.assert_allclose(down.theta, up.theta * mirror, rtol=1e-9, atol=1e-15)
    for a, b in zip(down.folds, up.folds):
        assert a.parameter == pytest.approx(b.parameter, rel=1e-10)


def test_app_reports_folds_and_failures(tmp_path, seed_rom):
    from jaxplate._app.jobs import equilibria
    from jaxplate._app.plotting import plot_equilibria
    from jaxplate._app.run import equilibria_summary
    from jaxplate._app.scene import Workspace

    shell = jp.Scene(
        plate=dict(a=0.4, b=0.8, h=0.003, E=70e9, nu=0.33, rho=2700.0),
        fluid={"circulation_modes": 6}, modes=2, nonlinear={"curvature": (0.0, 0.5)},
        analyses=("equilibria",),
    )
    res, branches = equilibria(Workspace(shell), v_max=55.0, num=8)
    json.dumps(res)
    assert res["failed_samples"] == [0, 0]
    for b in res["branches"]:
        assert b["result"] == "left_parameter_range"
        assert [e["kind"] for e in b["events"]].count("fold") == 2
    assert equilibria_summary(res).count("fold at") == 2
    assert plot_equilibria(branches, None, 0.003, tmp_path).exists()
    # Samples without a state are reported as such and left out of the summary's
    # states.
    vd = float(seed_rom.linear.divergence_speeds()[0])
    short = jp.equilibrium_branch(seed_rom, vd * np.array([1.01, 1.1, 1.4]), max_points=3)
    res = {"divergence_speed": vd, "thickness": 0.02, "amplitude_exponent_near_onset": None,
           "branches": [short.to_dict()], "failed_samples": [2]}
    text = equilibria_summary(res)
    assert text.count("no state") == 2 and "max_steps_reached" in text


def test_a_shells_branch_is_followed_from_its_divergence_through_its_fold():
    # The aluminium shell of issue 9 (ky = 0.5 1/m, 3 x 3 modes). From its
    # transcritical divergence the buckled branch rises to a fold, stable up to it and
    # unstable past it, and turns back below the first speed. Each sample is an
    # equilibrium (its static residual vanishes) off the flat state.
    plate = jp.Plate(a=0.4, b=0.8, h=0.003, E=7e10, nu=0.33, rho=2700.0)
    design = jp.Design(plate, jp.PotentialFlow(circulation_modes=8), curvature=(0.0, 0.5))
    rom = jp.build(design, 3, nonlinear=True)
    branch = jp.equilibrium_branch(rom)
    assert result_name(branch.result) == "left_parameter_range"
    assert np.asarray(branch.converged).all()
    theta = np.asarray(branch.theta)
    assert np.all(np.max(np.abs(theta), axis=1) > 1e-4 * 0.003)
    for v, th in zip(branch.speeds, theta):
        q = jnp.asarray(th) / rom.length
        res = np.asarray(rom.static_residual(q, v))
        assert np.abs(res).max() < 1e-10 * np.abs(np.asarray(rom.stiffness(0.0) @ q)).max()
    folds = [e for e in branch.to_dict()["events"] if e["kind"] == "fold"]
    assert len(folds) == 1
    speeds, stable = np.asarray(branch.speeds), np.asarray(branch.stable)
    top = int(np.argmax(speeds))
    assert folds[0]["speed"] >= speeds[top] * (1 - 1e-9)
    assert stable[:top].all() and not stable[top + 1:].any()
    # A first step too long for the corrector (ds = 3 m/s, seven times the default)
    # falls onto the flat state, an equilibrium at every speed. Before, every sample
    # said converged with max |w| ~ 1e-40 h, printed as buckled states.
    fallen = jp.equilibrium_branch(rom, ds=3.0)
    flat = np.nanmax(np.abs(np.asarray(fallen.theta)), axis=1, initial=0.0) < 1e-9 * 0.003
    assert result_name(fallen.result) == "spurious_root"
    assert not np.any(np.asarray(fallen.converged) & flat)