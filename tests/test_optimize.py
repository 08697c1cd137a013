"""Flutter-margin optimization (`_analyses/critical_speeds.py`, `optimizer.py`,
`studies.py`): known answers.

- Minimum thickness for a divergence margin in potential flow: `V_div` scales
  exactly as `h^{3/2}` (the flow stiffness does not depend on `h`, `Ks` scales as
  `D ~ h^3`), so `h* = h0 ((1 + m) V_op / V_div(h0))^{2/3}`.
- The KS aggregate lies in `[min - V_ref log(n) / rho, min]`, and its gradient
  matches central finite differences; the exact minimum's elasticity in `h` is 3/2.
- A mode switch: spanwise compression `Ny` lowers the divergence of the
  spanwise-antisymmetric group (j = 2) four times faster than the symmetric one
  (`Ny (j pi / b)^2` in the stiffness), so on a plate with `a / b = 1/2` the
  critical group changes as `Ny` is relaxed; the KS speed keeps rising through it.
- The optimizer alone on problems with closed-form solutions (an equality
  constraint, an active bound).
"""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import jaxplate as jp
from jaxplate._analyses.critical_speeds import critical_speeds, ks_aggregate
from jaxplate._analyses.optimizer import Evaluation, optimize
from jaxplate._analyses.studies import maximize_critical_speed, minimize_mass
from jaxplate._solution import result_name

MODES = 3
WATER = jp.PotentialFlow(rho=1000.0, circulation_modes=5)


@pytest.fixture(scope="module")
def seed():
    """The seed plate in water (small bases) and its two divergence points."""
    design = jp.Design(jp.Plate(h=0.02), WATER)
    model = jp.build(design, MODES)
    speeds = np.asarray(model.divergence_speeds())
    points = tuple(jp.solve_critical_point(model, "divergence", float(v)) for v in speeds[:2])
    assert all(bool(p.converged) for p in points)
    return design, points


def _thickness(design):
    return lambda p: eqx.tree_at(lambda d: d.plate.h, design, p["plate.h"])


def test_minimum_thickness_closed_form(seed, tmp_path):
    design, points = seed
    v0 = float(points[0].speed)
    v_op, margin = 400.0, 0.1
    h_star = 0.02 * ((1 + margin) * v_op / v0) ** (2 / 3)
    result = minimize_mass(
        _thickness(design), {"plate.h": jnp.asarray(0.02)}, MODES, operating_speed=v_op,
        margin=margin, bounds={"plate.h": (0.005, 0.05)}, candidates=points[:1],
        progress=False,
    )
    # default settings: the quasi-Newton augmented Lagrangian meets its stopping rule
    assert result_name(result.result) == "successful"
    assert result.num_evaluations <= 20
    h = float(result.params["plate.h"])
    assert abs(h / h_star - 1) < 1e-5
    # mass ratio = thickness ratio; the constraint active at the optimum
    assert abs(float(result.objective) - h / 0.02) < 1e-12
    assert abs(result.history["v_min"][-1] / ((1 + margin) * v_op) - 1) < 2e-4
    assert float(result.design.plate.h) == h and float(result.initial_design.plate.h) == 0.02
    saved = json.loads(result.save_history(tmp_path / "history.json").read_text())
    for key in ("objective", "inequality", "gradient_norm", "params", "index", "v_ks"):
        assert len(saved["history"][key]) == result.num_steps
    assert saved["history"]["params"][0]["plate.h"] == pytest.approx(0.02)
    assert saved["mode_switches"] == []


def test_ks_bound_and_gradient(seed):
    design, points = seed
    rho, v_ref = 5.0, 400.0
    cs = critical_speeds(design, MODES, points, rho=rho, v_ref=v_ref)
    v = np.asarray(cs.speeds)
    assert int(cs.index) == 0 and float(cs.minimum) == v.min()
    assert float(cs.bound) == pytest.approx(v_ref * np.log(2) / rho)
    assert v.min() - float(cs.bound) <= float(cs.ks) < v.min()
    direct = -(v_ref / rho) * np.log(np.sum(np.exp(-rho * v / v_ref)))
    assert float(cs.ks) == pytest.approx(direct, rel=1e-14)

    def ks(h):
        d = eqx.tree_at(lambda d: d.plate.h, design, h)
        return critical_speeds(d, MODES, points, rho=rho, v_ref=v_ref).ks

    def vmin(h):
        d = eqx.tree_at(lambda d: d.plate.h, design, h)
        return critical_speeds(d, MODES, points, rho=rho, v_ref=v_ref).minimum

    h, eps = 0.02, 1e-6
    grad = float(jax.grad(ks)(jnp.asarray(h)))
    fd = (float(ks(h + eps)) - float(ks(h - eps))) / (2 * eps)
    assert grad == pytest.approx(fd, rel=1e-6)
    # both divergence speeds scale as h^{3/2}: so does the aggregate's min, exactly
    assert float(jax.grad(vmin)(jnp.asarray(h))) == pytest.approx(1.5 * v.min() / h, rel=1e-9)


def test_mode_switch_detected_and_ks_rises():
    plate = jp.Plate(a=0.5, b=1.0, h=0.01)
    n_cr = 16 * float(plate.D) * np.pi**2  # spanwise buckling load of the (1, 2) mode
    t0 = 0.9

    def design_fn(p):
        return jp.Design(plate, WATER, inplane_loads=jnp.stack([0.0, -p["t"] * n_cr]))

    params0 = {"t": jnp.asarray(t0)}
    model = jp.build(design_fn(params0), (2, 2))
    speeds = np.asarray(model.divergence_speeds())[:2]
    points = tuple(jp.solve_critical_point(model, "divergence", float(v)) for v in speeds)
    result = maximize_critical_speed(
        design_fn, params0, (2, 2), bounds={"t": (0.0, t0)}, fixed_mass=False,
        candidates=points, rho=20.0, max_steps=12, inner_steps=12, progress=False,
    )
    index = result.history["index"]
    assert index[0] == 0 and index[-1] == 1  # the other group became critical
    assert len(result.mode_switches) == 1
    switch = result.mode_switches[0]
    assert (switch["from"], switch["to"]) == (0, 1) and index[switch["step"]] == 1
    v_ks = np.asarray(result.history["v_ks"])
    assert np.all(np.diff(v_ks) > 0)  # increases through the switch
    t = np.asarray([p["t"] for p in result.history["params"]])
    assert np.all(np.diff(t) < 0)  # relaxing the compression
    # each candidate followed its own branch: the speeds stay distinct except at the
    # crossing, and the final candidate 1 is the lower one
    last = np.asarray(result.history["speeds"][-1])
    assert last[1] < last[0]


def test_optimizer_equality_and_bound():
    # min x^2 + 2 y^2 s.t. x + y = 1: x = 2/3, y = 1/3, lam = 4/3
    def fn(p, state):
        return Evaluation(p["x"] ** 2 + 2 * p["y"] ** 2, equality=jnp.stack([p["x"] + p["y"] - 1]))

    r = optimize(fn, {"x": jnp.asarray(0.0), "y": jnp.asarray(0.0)},
                 bounds={"x": (-2.0, 2.0), "y": (-2.0, 2.0)}, progress=False)
    assert result_name(r.result) == "successful"
    assert r.num_evaluations <= 30
    assert float(r.params["x"]) == pytest.approx(2 / 3, abs=1e-5)
    assert float(r.params["y"]) == pytest.approx(1 / 3, abs=1e-5)
    assert r.multipliers["equality"][0] == pytest.approx(4 / 3, rel=1e-4)
    # adam stays available (and needs many more steps)
    r = optimize(fn, {"x": jnp.asarray(0.0), "y": jnp.asarray(0.0)},
                 bounds={"x": (-2.0, 2.0), "y": (-2.0, 2.0)}, optimizer=optax.adam(0.02),
                 max_steps=400, progress=False)
    assert result_name(r.result) == "successful"
    assert float(r.params["x"]) == pytest.approx(2 / 3, abs=1e-4)

    # an inequality: min (x - 2)^2 + (y - 2)^2 s.t. x^2 + y^2 <= 1: x = y = 1/sqrt 2,
    # nu = (2 sqrt 2 - 1) (stationarity 2 (x - 2) = -2 nu x)
    r = optimize(lambda p, s: Evaluation((p["x"] - 2) ** 2 + (p["y"] - 2) ** 2,
                                         inequality=jnp.stack([1 - p["x"] ** 2 - p["y"] ** 2])),
                 {"x": jnp.asarray(0.2), "y": jnp.asarray(0.1)}, progress=False)
    assert result_name(r.result) == "successful"
    assert float(r.params["x"]) == pytest.approx(2**-0.5, abs=1e-5)
    assert float(r.params["y"]) == pytest.approx(2**-0.5, abs=1e-5)
    assert r.multipliers["inequality"][0] == pytest.approx(2 * 2**0.5 - 1, rel=1e-4)

    # min (x - 2)^2 on [0, 1]: the bound is active, and the stopping rule is met
    for opt in (None, optax.adam(0.1)):
        r = optimize(lambda p, s: Evaluation((p["x"] - 2.0) ** 2), {"x": jnp.asarray(0.2)},
                     bounds={"x": (0.0, 1.0)}, optimizer=opt, progress=False)
        assert result_name(r.result) == "successful"
        assert float(r.params["x"]) == 1.0
        assert r.history["gradient_norm"][-1] <= 1e-4


def test_line_search_fails_at_a_kink():
    # min |x - 0.3| on [-1, 1]: the iterates reach the kink, where the projected
    # gradient stays 0.65 (scaled) and no step decreases the objective
    r = optimize(lambda p, s: Evaluation(jnp.abs(p["x"] - 0.3)), {"x": jnp.asarray(0.0)},
                 bounds={"x": (-1.0, 1.0)}, progress=False)
    assert result_name(r.result) == "line_search_failed"
    assert r.num_evaluations < 200
    assert float(r.params["x"]) == pytest.approx(0.3, abs=1e-12)
    assert "`max_step`" in jp.RESULTS[r.result]  # the message says what to try


def test_bad_input(seed):
    design, points = seed
    fn = _thickness(design)
    p0 = {"plate.h": jnp.asarray(0.02)}
    with pytest.raises(ValueError, match="rho"):
        ks_aggregate(jnp.ones(2), rho=-1.0)
    with pytest.raises(ValueError, match="values"):
        ks_aggregate(jnp.ones(0))
    with pytest.raises(ValueError, match="operating_speed"):
        minimize_mass(fn, p0, MODES, operating_speed=-1.0, candidates=points)
    with pytest.raises(ValueError, match="margin"):
        minimize_mass(fn, p0, MODES, operating_speed=400.0, margin=-0.1, candidates=points)
    with pytest.raises(ValueError, match="aggregate"):
        minimize_mass(fn, p0, MODES, operating_speed=400.0, aggregate="max", candidates=points)
    with pytest.raises(ValueError, match="design_fn"):
        minimize_mass(lambda p: 1.0, p0, MODES, operating_speed=400.0, candidates=points)
    with pytest.raises(ValueError, match="not a parameter"):
        minimize_mass(fn, p0, MODES, operating_speed=400.0, candidates=points,
                      bounds={"plate.t": (0.0, 1.0)})
    with pytest.raises(ValueError, match="within `bounds`"):
        minimize_mass(fn, p0, MODES, operating_speed=400.0, candidates=points,
                      bounds={"plate.h": (0.03, 0.05)})
    with pytest.raises(ValueError, match="lo < hi"):
        optimize(lambda p, s: Evaluation(p["x"] ** 2), {"x": jnp.asarray(0.0)},
                 bounds={"x": (1.0, -1.0)}, progress=False)
    with pytest.raises(ValueError, match="Evaluation"):
        optimize(lambda p, s: p["x"] ** 2, {"x": jnp.asarray(0.0)}, progress=False)
    with pytest.raises(ValueError, match="max_steps"):
        optimize(lambda p, s: Evaluation(p["x"] ** 2), {"x": jnp.asarray(0.0)}, max_steps=0)
    with pytest.raises(ValueError, match="candidates"):
        critical_speeds(design, MODES, ())
    with pytest.raises(ValueError, match="in vacuo"):
        jp.critical_candidates(jp.Design(jp.Plate()), MODES)


def test_optimize_command(tmp_path, capsys):
    from jaxplate._app.cli import main

    scene = {"name": "opt-tiny", "plate": {"h": 0.02},
             "fluid": {"model": "potential", "rho": 1000, "circulation_modes": 4},
             "modes": 2, "speed_range": [0, 700], "samples": 21,
             "optimize": {"study": "min_mass", "variables": {"plate.h": [0.005, 0.05]},
                          "operating_speed": 400, "margin": 0.1, "kinds": ["divergence"]}}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    out = tmp_path / "res"
    assert main(["optimize", str(path), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    history = json.loads((out / "history.json").read_text())
    steps = history["num_steps"]
    assert text.startswith(f"study min_mass: successful after {steps} steps "
                           f"({history['num_evaluations']} evaluations)")
    assert "plate.h: 0.02 -> " in text and "first critical speed:" in text
    for name in ("history.json", "optimize.png", "design.png", "vg.png"):
        assert (out / name).stat().st_size > 0
        assert str(out / name) in text
    assert len(history["history"]["objective"]) == steps
    # the closed form h* = h0 ((1 + m) V_op / V_div(h0))^(2/3), V_div of the same scene
    # built directly; the second divergence speed is far enough above the first for
    # the KS aggregate to equal the minimum to ~1e-8
    model = jp.build(jp.Design(jp.Plate(h=0.02), jp.PotentialFlow(rho=1000.0,
                                                                   circulation_modes=4)), 2)
    v0 = float(model.divergence_speeds()[0])
    assert history["history"]["speeds"][0][0] == pytest.approx(v0, rel=1e-10)
    h_star = 0.02 * (440.0 / v0) ** (2 / 3)
    assert history["params"]["plate.h"] == pytest.approx(h_star, rel=1e-5)
    # the summary's speeds are the history's, and mass follows h
    h1 = history["params"]["plate.h"]
    assert f"{h1:.6g}" in text
    assert history["history"]["objective"][0] == pytest.approx(1.0)

    bad = dict(scene, optimize={"study": "min_mass", "variables": {"plate.h": [0.005, 0.05]}})
    path.write_text(json.dumps(bad))
    assert main(["optimize", str(path), "--out", str(out)]) == 2
    assert "operating_speed" in capsys.readouterr().err
    bad = dict(scene, optimize={"study": "fastest", "variables": {"plate.h": None}})
    path.write_text(json.dumps(bad))
    assert main(["optimize", str(path)]) == 2
    assert "`study` must be one of" in capsys.readouterr().err
    for key, value in (("max_step", -0.1), ("gtol", 0), ("max_steps", 2.5),
                       ("optimizer", {"name": "adam", "learning_rate": -0.1})):
        bad = dict(scene, optimize=dict(scene["optimize"], **{key: value}))
        path.write_text(json.dumps(bad))
        assert main(["optimize", str(path), "--out", str(out)]) == 2
        assert f"`{key}" in capsys.readouterr().err

    # no h <= 0.03 reaches 5000 m/s: infeasible, exit status 1, the history written
    hard = dict(scene, optimize=dict(scene["optimize"], operating_speed=5000,
                                     variables={"plate.h": [0.005, 0.03]}))
    path.write_text(json.dumps(hard))
    out = tmp_path / "hard"
    assert main(["optimize", str(path), "--out", str(out), "--quiet"]) == 1
    captured = capsys.readouterr()
    assert captured.out.startswith("study min_mass: infeasible after ")
    assert "study infeasible" in captured.err and "constraint" in captured.err
    history = json.loads((out / "history.json").read_text())
    assert history["result"] == "infeasible" and history["params"]["plate.h"] == 0.03
    assert history["history"]["violation"][-1] > 0.5


def test_angle_ply_square_optimum_at_45_degrees():
    # A square [+t/-t]s angle-ply plate in vacuo: swapping x and y maps the laminate
    # to [(90 - t)/-(90 - t)]s and the 3 x 3 sine basis to itself, so the fundamental
    # frequency is even about t = 45 deg, its maximum.
    def design_fn(p):
        t = p["theta"]
        plies = jnp.stack([t, -t, -t, t])
        return jp.Design(jp.LaminatedPlate(angles=plies, thicknesses=jnp.full(4, 0.5e-3)))

    omega = jax.jit(lambda p: jp.build(design_fn(p), 3).natural_frequencies()[0])
    w45 = float(omega({"theta": jnp.asarray(45.0)}))
    assert float(omega({"theta": jnp.asarray(30.0)})) == pytest.approx(
        float(omega({"theta": jnp.asarray(60.0)})), rel=1e-12)
    r = optimize(lambda p, s: Evaluation(-omega(p) / w45), {"theta": jnp.asarray(20.0)},
                 bounds={"theta": (0.0, 90.0)}, gtol=1e-6, progress=False)
    assert result_name(r.result) == "successful"
    assert r.num_evaluations <= 30
    assert float(r.params["theta"]) == pytest.approx(45.0, abs=1e-3)
    assert r.history["objective"][-1] == pytest.approx(-1.0, abs=1e-10)
    assert r.history["objective"][-1] < r.history["objective"][0]


def test_flutter_candidates_disappear_and_are_dropped():
    # An undamped piston panel, (3, 1) modes, under a fixed chordwise compression:
    # three coalescence points, the onset (906 m/s) and the two ends of a second
    # flutter interval (1190.6, 1191.3 m/s). Thinning the plate raises the
    # compression relative to buckling and the second interval closes (its two points
    # merge and vanish, by h = 1.8 mm): both are dropped with an event, the study
    # goes on with the first, and ends with V_crit = V_op.
    plate = jp.Plate(a=0.5, b=0.5, h=0.002)
    load = -0.5 * float(plate.D) * np.pi**2 / 0.5**2
    design = jp.Design(plate, jp.PistonTheory(mach=2.0, aerodynamic_damping=False),
                       inplane_loads=jnp.stack([load, 0.0]))
    points = jp.critical_candidates(design, (3, 1), 1500.0, num=61)
    assert [p.kind for p in points] == ["coalescence_flutter"] * 3
    assert 1190.0 < float(points[1].speed) < float(points[2].speed) < 1192.0
    r = minimize_mass(_thickness(design), {"plate.h": jnp.asarray(0.002)}, (3, 1),
                      operating_speed=700.0, bounds={"plate.h": (0.001, 0.003)},
                      candidates=points, progress=False)
    assert result_name(r.result) == "successful"
    dropped = [e for e in r.events if e["event"] == "dropped"]
    assert sorted(e["candidate"] for e in dropped) == [1, 2]
    step = dropped[0]["step"]
    assert all(s[1] is None and s[2] is None for s in r.history["speeds"][step:])
    assert r.history["followed"][step - 1] == 3 and r.history["followed"][-1] == 1
    assert r.state["ids"] == (0,) and set(r.history["index"]) == {0}
    assert r.history["v_min"][-1] == pytest.approx(700.0, rel=1e-6)
    # the disappearance is genuine, and the followed point is the first critical
    # point: a fresh sweep of the final design finds that one point alone
    fresh = jp.critical_candidates(r.design, (3, 1), 1500.0, num=61)
    assert len(fresh) == 1
    assert float(fresh[0].speed) == pytest.approx(r.history["v_min"][-1], rel=1e-9)
    assert float(r.state["candidates"][0].speed) == pytest.approx(float(fresh[0].speed),
                                                                   rel=1e-9)


@pytest.fixture(scope="module")
def water_candidates(seed):
    """The seed plate's candidates on [0, 2 V_div]: two divergence points and the
    coupled-mode flutter point (640.1 m/s)."""
    points = jp.critical_candidates(seed[0], MODES)
    assert [p.kind for p in points] == ["divergence"] * 2 + ["coupled_mode_flutter"]
    return points


def test_flutter_candidate_followed_across_a_long_step(seed, water_candidates):
    # A thinner plate (h 0.02 -> 0.01775, the first step of a min_mass study) moves the
    # flutter point from 640.1 to 539.8 m/s: Newton from the old speed, which now
    # lies inside the flutter interval, does not reach it, but the point exists (a
    # fresh sweep of the new design finds it) and is followed on its branch.
    design = eqx.tree_at(lambda d: d.plate.h, seed[0], 0.01775)
    cs = critical_speeds(design, MODES, water_candidates)
    assert np.all(np.asarray(cs.converged))
    fresh = jp.critical_candidates(design, MODES)
    assert [p.kind for p in fresh] == [p.kind for p in water_candidates]
    np.testing.assert_allclose(np.asarray(cs.speeds), [float(p.speed) for p in fresh],
                               rtol=1e-9)


def test_study_keeps_a_flutter_candidate_that_exists(seed, water_candidates):
    # The min_mass study of issue 22 (V_crit >= 1.15 x 350 m/s): its first step
    # (max_step, h 0.02 -> 0.01775) moved the flutter point by 16 %, and the study
    # dropped it as "disappeared". It is followed at every iterate, at the speed a
    # fresh sweep of that iterate's design finds.
    design, _ = seed
    r = minimize_mass(_thickness(design), {"plate.h": jnp.asarray(0.02)}, MODES,
                      operating_speed=350.0, margin=0.15, bounds={"plate.h": (0.005, 0.05)},
                      candidates=water_candidates, max_steps=3, progress=False)
    assert r.events == [] and r.history["followed"] == [3] * r.num_steps
    assert r.history["params"][1]["plate.h"] == pytest.approx(0.01775, rel=1e-12)
    h = r.history["params"][-1]["plate.h"]
    fresh = jp.critical_candidates(eqx.tree_at(lambda d: d.plate.h, design, h), MODES)
    assert r.history["speeds"][-1] == pytest.approx([float(p.speed) for p in fresh], rel=1e-9)


def test_infeasible_is_reported():
    # min x s.t. x >= 2 on [0, 1]: the violation (1) is least at the bound x = 1,
    # where no step within the bounds reduces it: infeasible, for both inner solvers
    for opt in (None, optax.adam(0.1)):
        r = optimize(lambda p, s: Evaluation(p["x"], inequality=jnp.stack([p["x"] - 2.0])),
                     {"x": jnp.asarray(0.5)}, bounds={"x": (0.0, 1.0)}, optimizer=opt,
                     max_steps=60, progress=False)
        assert result_name(r.result) == "infeasible"
        assert float(r.params["x"]) == 1.0 and r.history["violation"][-1] == 1.0
        assert "constraint" in jp.RESULTS[r.result]
    # a feasible problem stopped early is not infeasible: the violation still falls
    r = optimize(lambda p, s: Evaluation(p["x"], inequality=jnp.stack([p["x"] - 0.8])),
                 {"x": jnp.asarray(0.0)}, bounds={"x": (0.0, 1.0)}, max_steps=2,
                 progress=False)
    assert r.history["violation"][-1] > 1e-6
    assert result_name(r.result) == "max_steps_reached"


def test_step_outside_the_domain_is_shortened():
    # an unbounded thickness from 2 cm to the minimiser 1 cm: the first steps (0.2
    # scaled, i.e. 0.2 m, and adam's 0.05 m) would make it negative, which the plate
    # refuses (a user error at the start): each is shortened, and the study goes on
    def fn(p, s):
        plate = jp.Plate(h=jax.lax.stop_gradient(p["h"]))  # checks h > 0
        return Evaluation(100.0 * (p["h"] - 1e-2) ** 2 + 0.0 * plate.rho)

    for opt, steps in ((None, 60), (optax.adam(0.05), 400)):
        r = optimize(fn, {"h": jnp.asarray(0.02)}, optimizer=opt, max_steps=steps,
                     progress=False)
        assert result_name(r.result) == "successful" and r.events == []
        assert float(r.params["h"]) == pytest.approx(1e-2, rel=1e-4)
        assert r.history["params"][1]["h"] == pytest.approx(0.0075)  # 0.02 - 0.2 / 16


def test_optimizer_settings_checked():
    f = lambda p, s: Evaluation(p["x"] ** 2)  # noqa: E731
    p0 = {"x": jnp.asarray(0.5)}
    with pytest.raises(ValueError, match="optimizer.*learning rate"):
        optimize(f, p0, optimizer=optax.adam(-0.1), progress=False)
    for bad in ({"gtol": float("nan")}, {"max_step": float("inf")}, {"ctol": -1.0},
                {"max_steps": True}, {"penalty_growth": float("inf")}):
        with pytest.raises(ValueError, match=f"`{next(iter(bad))}`"):
            optimize(f, p0, progress=False, **bad)


def test_flutter_bound_study_follows_its_binding_flutter_point():
    # Piston theory without aerodynamic damping: the onset is coalescence flutter at a
    # fixed lambda_cr = rho U^2 a^3 / (beta D), so U_cr ~ h^{3/2} and the thinnest plate
    # with U_cr >= (1 + m) U_op is h* = h0 ((1 + m) U_op / U_cr(h0))^{2/3}. The study is
    # bound by that flutter point: its candidate must be followed at every iterate
    # (the long first steps move it by 16 %) and the optimum meet the closed form.
    alu = jp.Plate(a=0.5, b=0.5, h=2e-3, E=7e10, nu=0.3, rho=2700.0)
    air = jp.PistonTheory(mach=2.0, rho=0.54, aerodynamic_damping=False)
    design, modes = jp.Design(alu, air), 2
    v_max = float(air.speed_for_lambda(alu, 900.0))
    cands = jp.critical_candidates(design, modes, v_max=v_max)
    assert cands[0].kind == "coalescence_flutter"
    u0 = float(cands[0].speed)
    u_op, margin = 0.6 * u0, 0.15
    h_star = 2e-3 * ((1 + margin) * u_op / u0) ** (2 / 3)
    r = minimize_mass(_thickness(design), {"plate.h": jnp.asarray(2e-3)}, modes,
                      operating_speed=u_op, margin=margin, bounds={"plate.h": (5e-4, 5e-3)},
                      candidates=cands[:1], v_max=v_max, progress=False)
    assert result_name(r.result) == "successful"
    assert r.events == [] and r.history["followed"] == [1] * r.num_steps
    assert r.history["params"][1]["plate.h"] < 0.9 * 2e-3  # a long step
    assert float(r.params["plate.h"]) == pytest.approx(h_star, rel=1e-6)
