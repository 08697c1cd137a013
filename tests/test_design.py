"""The Design pytree: gradients, vmap, optax updates, validation, build."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from helpers import NS, PLATE, WATER, assert_rel, finite_difference, water_design

import jaxplate as jp
import jaxplate._models.design as design_module
import jaxplate._physics.circulation.sine as sine


def divergence_speed(d: jp.Design):
    return jp.build(d, NS).divergence_speeds()[0]


def test_filter_grad_over_a_design_against_finite_differences():
    design = water_design(damping_ratio=0.01, inplane_loads=(1e5, -2e4))
    grads = eqx.filter_grad(divergence_speed)(design)
    assert isinstance(grads, jp.Design) and isinstance(grads.fluid, jp.PotentialFlow)
    g = grads.parameters()
    assert list(g) == list(design.parameters())
    f = eqx.filter_jit(divergence_speed)
    v = float(f(design))
    for name, p in design.parameters().items():
        if name in ("rho", "damping_ratio"):
            # Divergence is static: neither mass nor damping enters it.
            assert abs(float(g[name]) * float(p) / v) < 1e-12, name
        else:
            assert_rel(g[name], finite_difference(f, design, name), 1e-6, name)
    # det(Ks(E) + Kg(Nx, Ny) - V^2 Kf(rho_w)) = 0 with Ks ~ E, Kg ~ N, Kf ~ rho_w:
    # V^2 is homogeneous of degree 1 in (E, Nx, Ny) together and of degree -1 in rho_w.
    p = design.parameters()
    e = {k: float(g[k]) * float(p[k]) / v for k in p}
    assert abs(e["E"] + e["Nx"] + e["Ny"] - 0.5) < 1e-10
    assert abs(e["rho_fluid"] + 0.5) < 1e-10
    assert abs(e["E"] - 0.5) > 1e-3  # the loads matter


def test_vmap_over_stacked_designs_equals_a_loop():
    hs = (0.018, 0.02, 0.022)
    designs = [jp.Design(jp.Plate(h=h), WATER) for h in hs]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *designs)
    assert stacked.plate.h.shape == (3,) and stacked.fluid.circulation_modes == 6
    batched = np.asarray(jax.vmap(divergence_speed)(stacked))
    loop = np.array([float(divergence_speed(d)) for d in designs])
    np.testing.assert_allclose(batched, loop, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(eqx.filter_vmap(divergence_speed)(stacked)), loop,
                               rtol=1e-12)
    # Independent of the mass ratio, V_div ~ h^(3/2) exactly (D ~ h^3).
    np.testing.assert_allclose(loop / loop[1], (np.array(hs) / 0.02) ** 1.5, rtol=1e-10)


def test_optax_step_on_a_design_raises_the_divergence_speed():
    design = water_design()
    params = eqx.filter(design, eqx.is_inexact_array)
    optimiser = optax.sgd(1e-8)
    state = optimiser.init(params)
    v0, grads = eqx.filter_value_and_grad(lambda d: -divergence_speed(d))(design)
    updates, state = optimiser.update(grads, state, params)
    new = eqx.apply_updates(design, updates)
    assert isinstance(new, jp.Design)
    # Thicker is stiffer: the step thickens the plate, by exactly lr * dV/dh.
    dh = float(new.plate.h) - float(design.plate.h)
    assert dh > 0
    assert_rel(dh, -1e-8 * float(grads.plate.h), 1e-9)
    assert float(new.plate.rho) == float(design.plate.rho)  # no gradient, no change
    assert float(divergence_speed(new)) > -float(v0)


def test_bad_inputs_name_the_field():
    cases = [
        (dict(plate="steel"), "`plate` must be a jaxplate.Plate"),
        (dict(plate=PLATE, fluid="water"), "`fluid` must be a jaxplate fluid model"),
        (dict(plate=PLATE, damping_ratio=-0.1), "`damping_ratio` must be >= 0"),
        (dict(plate=PLATE, damping_ratio=[0.01, 0.02]), "`damping_ratio` must be a scalar"),
        (dict(plate=PLATE, damping_ratio="light"), "`damping_ratio` must be a scalar"),
        (dict(plate=PLATE, inplane_loads=(1.0,)), "`inplane_loads` must be a pair"),
        (dict(plate=PLATE, inplane_loads=(np.inf, 0.0)), "`inplane_loads` must be finite"),
        (dict(plate=PLATE, edges="clamped"), "`edges` must be one of"),
        (dict(plate=PLATE, curvature=(0.1, 0.0, 0.0)), "`curvature` must be a pair"),
        (dict(plate=PLATE, curvature=(np.nan, 0.0)), "`curvature` must be finite"),
        (dict(plate=PLATE, edges="immovable", curvature=(0.1, 0.0)), "`edges='immovable'`"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ValueError, match=message):
            jp.Design(**kwargs)
    # ... and good ones pass: a flat plate with immovable edges, zero loads.
    jp.Design(PLATE, edges="immovable", curvature=(0.0, 0.0), inplane_loads=(0.0, 0.0))
    with pytest.raises(ValueError, match="`design` must be a jaxplate.Design"):
        jp.build(PLATE, NS)
    with pytest.raises(ValueError, match="`modes`"):
        jp.build(water_design(), 0)


def test_parameters_name_the_leaves():
    air = jp.PistonTheory(mach=3.0, rho=0.4)
    d = jp.Design(PLATE, air, damping_ratio=0.02, inplane_loads=(10.0, -5.0))
    values = {k: float(v) for k, v in d.parameters().items()}
    assert values == {"h": 0.02, "a": 0.5, "b": 0.5, "E": 2e11, "nu": 0.3, "rho": 7800.0,
                      "rho_fluid": 0.4, "mach": 3.0, "damping_ratio": 0.02, "Nx": 10.0,
                      "Ny": -5.0}
    assert list(jp.Design(PLATE).parameters()) == ["h", "a", "b", "E", "nu", "rho"]
    # Every array is a leaf; `edges` is static metadata.
    leaves = jax.tree_util.tree_leaves(d)
    assert len(leaves) == 6 + 2 + 1 + 1 and all(isinstance(x, jax.Array) for x in leaves)
    assert jax.tree_util.tree_structure(jp.Design(PLATE, edges="immovable")) != \
        jax.tree_util.tree_structure(jp.Design(PLATE))


def test_build_builds_only_what_is_asked(monkeypatch):
    d = jp.Design(PLATE, None, damping_ratio=0.01, inplane_loads=(1e4, 0.0),
                  curvature=(0.2, 0.0))
    expected = jp.linear_model(PLATE, None, NS, damping_ratios=0.01, inplane_loads=(1e4, 0.0),
                               curvature=(0.2, 0.0))

    def forbidden(*args, **kwargs):
        raise AssertionError("built what was not asked for")

    monkeypatch.setattr(sine, "hypersingular_matrix", forbidden)  # vacuum: no fluid kernel
    monkeypatch.setattr(design_module, "vonkarman_terms", forbidden)
    linear = jp.build(d, NS)
    assert isinstance(linear, jp.LinearModel)
    for field in ("mass", "damping", "stiffness", "speed_damping", "speed_stiffness"):
        np.testing.assert_array_equal(getattr(linear, field), getattr(expected, field))
    with pytest.raises(AssertionError, match="not asked for"):  # the check above can fail
        jp.build(d, NS, nonlinear=True)
    monkeypatch.undo()
    rom = jp.build(d, NS, nonlinear=True)
    assert isinstance(rom, jp.ReducedModel)
    assert rom.nonlinear.edges == "movable" and rom.nonlinear.shell
    np.testing.assert_array_equal(rom.nonlinear.curvature, [0.2, 0.0])
    flat = jp.build(jp.Design(PLATE, edges="immovable"), NS, nonlinear=True)
    assert flat.nonlinear.edges == "immovable" and not flat.nonlinear.shell
