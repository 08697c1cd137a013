"""Sensitivities of critical speeds over a Design, against central differences."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import (
    ALU,
    NS,
    PLATE,
    assert_rel,
    finite_difference,
    water_design,
    water_point,
)

import jaxplate as jp


def test_flutter_speed_sensitivities_against_finite_differences():
    point = water_point("coupled_mode_flutter")
    design = water_design()
    el = jp.elasticities(point, design, NS)
    assert list(el) == ["h", "a", "b", "E", "nu", "rho", "rho_fluid"]
    f = eqx.filter_jit(jp.critical_speed_function(point, design, NS))
    for name in el:
        assert_rel(el[name]["derivative"], finite_difference(f, design, name), 1e-6, name)
    # Exact consequences of dimensional analysis, V = sqrt(D/(rho_w a^3)) F(mu, b/a)
    # with mu = rho_w a / (rho_p h):
    e = {k: v["elasticity"] for k, v in el.items()}
    nu = float(PLATE.nu)
    assert abs(e["E"] - 0.5) < 1e-10
    assert abs(e["nu"] - nu**2 / (1 - nu**2)) < 1e-10
    assert abs(e["h"] - (1.5 + e["rho"])) < 1e-10
    assert abs(e["rho_fluid"] - (-0.5 - e["rho"])) < 1e-10
    assert abs(e["a"] + e["b"] + e["h"]) < 1e-10
    # The values are the design's, the speed the point's.
    assert el["h"]["value"] == 0.02 and el["rho_fluid"]["value"] == 1000.0
    assert_rel(f(design), point.speed, 1e-12)


def test_gradient_is_a_design_of_derivatives():
    point = water_point("divergence")
    design = water_design()
    f = jp.critical_speed_function(point, design, NS)
    grads = jax.jit(jax.grad(f))(design)
    assert isinstance(grads, jp.Design)
    el = jp.elasticities(point, design, NS)
    v = float(point.speed)
    for name, g in grads.parameters().items():
        p = float(design.parameters()[name])
        assert abs(float(g) * p / v - el[name]["elasticity"]) < 1e-12, name
    # Divergence is static: no dependence on the plate's density.
    assert abs(float(grads.plate.rho)) * float(PLATE.rho) < 1e-12 * float(point.speed)


def test_divergence_sensitivity_to_damping_and_inplane_loads():
    design = water_design(damping_ratio=0.01, inplane_loads=(1e5, -2e4))
    model = jp.build(design, NS)
    point = jp.solve_critical_point(model, "divergence", float(model.divergence_speeds()[0]))
    el = jp.elasticities(point, design, NS)
    assert list(el)[-3:] == ["damping_ratio", "Nx", "Ny"]
    assert el["Nx"]["value"] == 1e5 and el["Ny"]["value"] == -2e4
    f = eqx.filter_jit(jp.critical_speed_function(point, design, NS))
    assert el["damping_ratio"]["derivative"] == 0.0  # damping does not enter divergence
    for name in ("Nx", "Ny", "h"):
        assert_rel(el[name]["derivative"], finite_difference(f, design, name), 1e-6, name)
    # Tension stiffens: divergence later.
    assert el["Nx"]["derivative"] > 0 and el["Ny"]["derivative"] > 0


def test_vmap_over_stacked_designs():
    point = water_point("coupled_mode_flutter")
    design = water_design()
    f = jp.critical_speed_function(point, design, NS)
    hs = [0.019, 0.02, 0.021]
    designs = [eqx.tree_at(lambda d: d.plate.h, design, jnp.asarray(h)) for h in hs]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *designs)
    grid = jax.vmap(f)(stacked)
    single = [float(eqx.filter_jit(f)(d)) for d in designs]
    np.testing.assert_allclose(np.asarray(grid), single, rtol=1e-12)
    assert single[0] < single[1] < single[2]  # thicker is stiffer


def test_hopf_speed_sensitivities_to_damping_inplane_load_and_mach():
    air = jp.PistonTheory(mach=2.0)
    design = jp.Design(ALU, air, damping_ratio=0.005, inplane_loads=(200.0, 0.0))
    model = jp.build(design, 2)
    v_lo, v_hi = (float(air.speed_for_lambda(ALU, x)) for x in (200.0, 600.0))
    p = [p for t, p in jp.critical_points(model, v_hi, v_min=v_lo, num=41)
         if t.kind == "hopf"][0]
    el = jp.elasticities(p, design, 2)
    assert "mach" in el and el["mach"]["value"] == 2.0
    f = eqx.filter_jit(jp.critical_speed_function(p, design, 2))
    for name in ("damping_ratio", "Nx", "h", "rho_fluid", "mach"):
        assert_rel(el[name]["derivative"], finite_difference(f, design, name), 1e-6, name)
    assert el["damping_ratio"]["derivative"] > 0  # structural damping delays the Hopf
    assert el["Nx"]["derivative"] > 0  # so does tension


def test_unknown_inputs_are_named():
    point = water_point("divergence")
    with pytest.raises(ValueError, match="`design`"):
        jp.critical_speed_function(point, {"h": 0.02}, NS)
    with pytest.raises(ValueError, match="`point`"):
        jp.elasticities(400.0, water_design(), NS)


def test_shell_divergence_sensitivities_to_curvature():
    # The curvature is in the linear model, so the shell's divergence speed and its
    # implicit derivatives (kx, ky included) see it.
    design = water_design(curvature=(0.2, 0.5))
    model = jp.build(design, NS)
    flat = jp.build(water_design(), NS)
    assert float(model.divergence_speeds()[0]) > 1.05 * float(flat.divergence_speeds()[0])
    point = jp.solve_critical_point(model, "divergence", float(model.divergence_speeds()[0]))
    el = jp.elasticities(point, design, NS)
    assert list(el)[-2:] == ["kx", "ky"]
    f = eqx.filter_jit(jp.critical_speed_function(point, design, NS))
    assert_rel(f(design), model.divergence_speeds()[0], 1e-10)
    for name in ("kx", "ky", "h", "E"):
        assert_rel(el[name]["derivative"], finite_difference(f, design, name), 1e-6, name)
    assert el["ky"]["derivative"] > 0  # curvature stiffens: divergence later


def test_several_points_in_one_program_match_one_at_a_time():
    # The default job differentiates its first divergence and flutter speeds in one
    # program (one assembly, one batched reverse pass); each must equal its own.
    from jaxplate._analyses.sensitivity import elasticities_of

    design = water_design()
    points = [water_point("divergence"), water_point("coupled_mode_flutter")]
    together = elasticities_of(points, design, NS)
    for point, table in zip(points, together, strict=True):
        alone = jp.elasticities(point, design, NS)
        assert list(table) == list(alone)
        for name in alone:
            assert_rel(table[name]["derivative"], alone[name]["derivative"], 1e-12, name)
    assert elasticities_of([], design, NS) == []
