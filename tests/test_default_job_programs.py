"""The default job's compiled programs: free of host callbacks under the command
line's `EQX_ON_ERROR=nan` (so JAX's persistent compilation cache keeps them), with
equinox's checks in place for library users; the compiled assembly is the eager one."""

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp

# Lowered in a fresh process with the given EQX_ON_ERROR: the critical-point solve,
# its elasticities (gradient through the solve), the eigen sweep of the stability
# map and an equilibrium branch. Prints, per program, whether it holds a callback
# (a custom call into Python: `eqx.error_if`'s `pure_callback`, ...).
SCRIPT = textwrap.dedent("""
    import json
    import equinox as eqx, jax
    jax.config.update("jax_enable_x64", True)
    import jaxplate as jp

    design = jp.Design(jp.Plate(), jp.PotentialFlow(circulation_modes=6))
    model = jp.build(design, 2)
    p = jp.solve_critical_point(model, "coupled_mode_flutter", 640.0, 11700.0)
    assert bool(p.converged), p.status
    f = jp.critical_speed_function(p, design, 2)
    programs = {
        "solve": eqx.filter_jit(lambda m: jp.solve_critical_point(
            m, "coupled_mode_flutter", 640.0, 11700.0).speed).lower(model),
        "gradient": eqx.filter_jit(eqx.filter_grad(f)).lower(design),
        "sweep": eqx.filter_jit(lambda m, v: m.system().eigenvalues(v)).lower(
            model, 500.0),
        "assembly": eqx.filter_jit(lambda d: jp.build(d, 2).mass).lower(design),
    }
    print(json.dumps({k: "callback" in v.as_text() for k, v in programs.items()}))
""")


def _callbacks(mode: str) -> dict:
    import json
    import os

    env = {**os.environ, "EQX_ON_ERROR": mode}
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_programs_carry_no_host_callback_under_the_command_lines_setting():
    # The command line sets EQX_ON_ERROR=nan before importing equinox: its programs
    # are then free of callbacks. With equinox's default (`raise`, what library users
    # get) the programs that build a model or take a speed check their values through
    # callbacks, so the comparison shows the checks are there and that the test sees
    # them. (The solve of a built model has no run-time check of its own.)
    assert _callbacks("nan") == {k: False for k in ("solve", "gradient", "sweep", "assembly")}
    checked = _callbacks("raise")
    assert checked["gradient"] and checked["sweep"] and checked["assembly"]


def test_compiled_assembly_is_the_eager_one_and_checks_concrete_values():
    from jaxplate._models.linear import _compiled_structure, _structure
    from jaxplate._models.reduced import _compiled_scales, _scales

    plate = jp.Plate(a=0.7, h=0.003, nu=0.33)
    args = (jnp.asarray(0.02), (0.1, 1e-4), (jnp.asarray(-300.0), jnp.asarray(50.0)),
            jnp.array([0.3, 0.1]))
    for modes in (3, (4, 2)):
        for extra in ((None,) * 4, args):
            eager, compiled = _structure(plate, modes, *extra), _compiled_structure(
                plate, modes, *extra)
            for x, y in zip(eager, compiled, strict=True):
                if x is None:
                    assert y is None
                    continue
                scale = float(jnp.max(jnp.abs(x)))
                np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=0,
                                           atol=4e-16 * scale)
        model = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=6), modes)
        for x, y in zip(_scales(model), _compiled_scales(model), strict=True):
            np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-15)
        # The model built (compiled path) is the eager one, closed forms included:
        # Ms = rho h a b / 4 I, and the dry frequencies of the sine modes.
        dry = jp.linear_model(plate, None, modes)
        np.testing.assert_allclose(np.asarray(dry.mass),
                                   float(plate.rho * plate.h * plate.a * plate.b) / 4
                                   * np.eye(dry.size), rtol=1e-15, atol=0)
        nx, ny = (modes, modes) if isinstance(modes, int) else modes
        a, b, h, e, nu, rho = (float(getattr(plate, k)) for k in ("a", "b", "h", "E", "nu", "rho"))
        r, q = np.meshgrid(np.arange(1, nx + 1), np.arange(1, ny + 1), indexing="ij")
        omega = np.pi**2 * (r**2 / a**2 + q**2 / b**2) * np.sqrt(
            e * h**3 / (12 * (1 - nu**2)) / (rho * h))
        np.testing.assert_allclose(np.asarray(dry.natural_frequencies()),
                                   np.sort(omega.ravel()), rtol=1e-13)
    # The builders' value checks still apply to concrete inputs (made on the host
    # before the compiled assembly, whose builders see tracers).
    for kwargs, name in (({"damping_ratios": -0.1}, "damping_ratios"),
                         ({"rayleigh": (-1.0, 0.0)}, "rayleigh mass"),
                         ({"rayleigh": (0.0, -1.0)}, "rayleigh stiffness"),
                         ({"inplane_loads": (np.nan, 0.0)}, "Nx"),
                         ({"inplane_loads": (0.0, np.inf)}, "Ny"),
                         ({"damping_ratios": jnp.ones(3)}, "damping_ratios")):
        with pytest.raises(ValueError, match=name):
            jp.linear_model(plate, None, 2, **kwargs)
    # Traced (under jit and grad) the eager builders run, as before: the same values.
    f = jax.jit(lambda h: jp.linear_model(jp.Plate(h=h), None, 2, damping_ratios=0.02,
                                          inplane_loads=(100.0, 0.0)).stiffness)
    ref = jp.linear_model(jp.Plate(h=0.01), None, 2, damping_ratios=0.02,
                          inplane_loads=(100.0, 0.0)).stiffness
    np.testing.assert_allclose(np.asarray(f(0.01)), np.asarray(ref), rtol=1e-15)


def test_the_elasticities_program_compiles_beside_the_newton_solves():
    # `prepare_elasticities` runs, from the map's transitions, the program that the
    # elasticities of the solved points then reuse: it compiles there, not after.
    from jaxplate._app.jobs import (
        critical_points_of,
        first_elasticities,
        linear_stability,
        prepare_elasticities,
    )
    from jaxplate._app.scene import Scene, Workspace

    # A fluid basis no other test uses: the program is new to this process.
    ws = Workspace(Scene(name="small", modes=2, fluid={"circulation_modes": 5},
                         speed_range=(0.0, 700.0), samples=41))
    _, smap = linear_stability(ws, v_max=700.0, num=41)
    _, cps = critical_points_of(ws, smap)
    compiled = []

    def listener(event, duration, **kwargs):
        if (event == "/jax/core/compile/backend_compile_duration"
                and "_speeds_and_gradients" in kwargs.get("fun_name", "")):
            compiled.append(kwargs["fun_name"])

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        prepare_elasticities(ws, smap)
        before = len(compiled)
        tables = first_elasticities(ws, cps)
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    assert before == 1 and len(compiled) == 1, compiled
    assert set(tables) == {"divergence", "coupled_mode_flutter"}
    assert all(np.isfinite(v["derivative"]) for t in tables.values() for v in t.values())
