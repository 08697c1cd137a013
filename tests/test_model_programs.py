"""Building a concrete model and reading its host-side results dispatches no eager
JAX operations (each would be one more compiled XLA program per shape on a cold
start, and one more lowering on every warm one): the closed forms run in NumPy or
inside a few compiled programs, which keep their values, derivatives and
batching, and compile once for every speed."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._physics.basis import derivative_matrix, overlap_matrix

NS = 2


def _design(h=0.02):
    return jp.Design(plate=jp.Plate(h=h), fluid=jp.PotentialFlow(circulation_modes=6))


# The compiled programs of the model build path and of the host-side reads below;
# an eagerly dispatched operation would show up under its own name (`multiply`,
# `convert_element_type`, `dynamic_slice`, ...).
COMPILED = {
    "_structure", "_unit_matrix", "_eliminate", "_divergence_modes",
    "_natural_frequencies", "_sorted_dry_frequencies", "_compiled_reference_frequency",
    "_compiled_dynamic_pressure", "_mass_ratio", "_dense_build", "_scales", "_mass",
    "_damping", "_stiffness", "_nonlinear_force", "_spectrum",
    "_transfer",  # a host scalar's transfer (`_custom_types.to_device`), once per dtype
}

# In a fresh process (nothing compiled yet, so every program is lowered once and
# seen, as `jax.monitoring` reports each lowering): the programs lowered by building
# the seed design's models and reading their results, then those lowered by the same
# reads at other speeds.
SCRIPT = textwrap.dedent(
    """
    import json
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.monitoring
    names = []

    def lowered(event, seconds, fun_name="?", **kwargs):
        # JAX reports each program lowered to a module: `jit(name)`.
        if event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
            names.append(fun_name[4:-1] if fun_name.startswith("jit(") else fun_name)

    jax.monitoring.register_event_duration_secs_listener(lowered)
    import numpy as np
    import jaxplate as jp

    def reads(model, rom, speed):
        out = [
            model.natural_frequencies(), model.dry_frequencies(),
            model.reference_frequency, model.dynamic_pressure_parameter(speed),
            model.mass_ratio(), rom.mass(), rom.damping(speed), rom.stiffness(speed),
            rom.nonlinear_force(np.linspace(0.1, 0.4, NS * NS)), rom.eigenvalues(speed),
        ]
        if model.conservative:
            return out + [model.divergence_speeds(), model.divergence_modes()[1]]
        air = model.fluid  # piston theory's closed forms, as a user calls them
        return out + [air.speed_for_lambda(model.plate, 500.0),
                      air.dynamic_pressure_parameter(model.plate, speed), air.mass_ratio(plate)]

    NS = {ns}
    plate = {plate}
    design = jp.Design(plate=plate, fluid={fluid})
    model = jp.build(design, NS)
    rom = jp.build(design, NS, nonlinear=True)
    jax.block_until_ready(reads(model, rom, 300.0))
    first = list(names)
    jax.block_until_ready(reads(model, rom, 250.0) + reads(model, rom, 412.5))
    print(json.dumps({"first": first, "again": names[len(first):]}))
    """
)


# The seed design in water, and an aluminium panel under piston theory.
DESIGNS = {
    "water": ("jp.Plate(h=0.02)", "jp.PotentialFlow(circulation_modes=6)"),
    "piston": ("jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)",
               "jp.PistonTheory(mach=2.0, rho=0.54)"),
}


@pytest.fixture(scope="module", params=sorted(DESIGNS))
def lowered(request):
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    env["JAXPLATE_NO_CACHE"] = "1"
    plate, fluid = DESIGNS[request.param]
    script = SCRIPT.replace("{ns}", str(NS)).replace("{plate}", plate).replace("{fluid}", fluid)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         env=env, timeout=300, check=True)
    data = json.loads(out.stdout.strip().splitlines()[-1])
    # The count is not vacuous: JAX reported the programs it lowered.
    assert data["first"], "jax.monitoring reported no lowered program"
    return dict(data, design=request.param)


def test_building_and_reading_a_concrete_model_dispatches_nothing_eagerly(lowered):
    # Every program is one of the build path's compiled functions, each lowered once
    # (no eager operation, no function compiled twice).
    assert set(lowered["first"]) <= COMPILED, set(lowered["first"]) - COMPILED
    assert len(lowered["first"]) == len(set(lowered["first"]))
    # The reads really ran compiled code (the hook sees programs).
    ran = {"_stiffness", "_spectrum"} | (
        {"_eliminate", "_divergence_modes"} if lowered["design"] == "water" else set())
    assert ran <= set(lowered["first"])


def test_a_new_speed_compiles_nothing(lowered):
    # A Python speed is traced, not compiled in as a constant.
    assert lowered["again"] == []


def test_the_compiled_reads_are_the_closed_forms():
    model = jp.build(_design(), NS)
    rom = jp.build(_design(), NS, nonlinear=True)
    plate = model.plate
    lam = 1000.0 * 300.0**2 * plate.a**3 / plate.D
    np.testing.assert_allclose(model.dynamic_pressure_parameter(300.0), lam, rtol=1e-14)
    np.testing.assert_allclose(model.mass_ratio(), 1000.0 * 0.5 / (7800.0 * 0.02),
                               rtol=1e-14)
    k = rom.stiffness(300.0) * rom.mass_scale * rom.time_scale**2
    np.testing.assert_allclose(k, model.stiffness + 300.0**2 * model.speed_stiffness,
                               rtol=1e-13, atol=1e-13 * float(jnp.max(jnp.abs(k))))
    # Divergence speeds solve det(Ks + V^2 Kv) = 0: the smallest eigenvalue of the
    # stiffness at the first speed vanishes against its value at rest.
    vd = model.divergence_speeds()[0]
    at_vd = jnp.linalg.eigvalsh(model.stiffness + vd**2 * model.speed_stiffness)
    assert abs(float(at_vd[0])) < 1e-10 * float(jnp.linalg.eigvalsh(model.stiffness)[0])


def _summary(model):
    return jnp.concatenate([
        model.divergence_speeds()[:1], model.natural_frequencies()[:1],
        model.dry_frequencies()[1:2], model.reference_frequency[None],
        model.dynamic_pressure_parameter(300.0)[None], model.mass_ratio()[None],
    ])


def _rom_summary(rom):
    q = jnp.linspace(0.1, 0.4, NS * NS)
    return jnp.concatenate([rom.stiffness(300.0)[0], rom.damping(300.0)[0],
                            rom.mass()[0], rom.nonlinear_force(q)])


def test_compiled_and_traced_routes_agree():
    # The concrete route (host NumPy and small programs) against the whole build
    # traced inside one jit (the eager closed forms).
    design = _design()
    concrete = _summary(jp.build(design, NS))
    traced = jax.jit(lambda d: _summary(jp.build(d, NS)))(design)
    np.testing.assert_allclose(concrete, traced, rtol=1e-13)
    concrete = _rom_summary(jp.build(design, NS, nonlinear=True))
    traced = jax.jit(lambda d: _rom_summary(jp.build(d, NS, nonlinear=True)))(design)
    np.testing.assert_allclose(concrete, traced, rtol=1e-12, atol=1e-12)
    # The closed-form projections on the host against their traced form.
    for modes in (NS, (3, 1)):
        for fun in (overlap_matrix, derivative_matrix):
            host = fun(0.5, 0.7, 3, modes)
            traced = jax.jit(lambda a, b, f=fun, m=modes: f(a, b, 3, m))(0.5, 0.7)
            np.testing.assert_allclose(host, traced, rtol=1e-15, atol=1e-15)
            assert isinstance(host, jax.Array) and host.dtype == jnp.float64


@pytest.mark.parametrize("which", ["linear", "reduced"])
def test_gradients_through_the_compiled_pieces_match_finite_differences(which):
    if which == "linear":
        def f(h):
            return jnp.sum(_summary(jp.build(_design(h), NS)) * jnp.arange(1.0, 7.0))
    else:
        def f(h):
            return jnp.sum(_rom_summary(jp.build(_design(h), NS, nonlinear=True)))
    h0, dh = 0.02, 1e-6 * 0.02
    grad = jax.grad(f)(h0)
    fd = (f(h0 + dh) - f(h0 - dh)) / (2 * dh)
    np.testing.assert_allclose(grad, fd, rtol=2e-6)


def test_vmap_over_designs_matches_a_loop():
    hs = jnp.array([0.015, 0.02, 0.025])
    batched = jax.vmap(lambda h: _summary(jp.build(_design(h), NS)))(hs)
    for h, row in zip(hs, batched):
        np.testing.assert_allclose(row, _summary(jp.build(_design(float(h)), NS)),
                                   rtol=1e-12)

