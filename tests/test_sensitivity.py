"""Sensitivities of critical speeds (moved from test_critical.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._analyses.critical import critical_points, solve_critical_point
from jaxplate._analyses.sensitivity import (
    critical_speed_function,
    elasticities,
    finite_difference,
    parameters_of,
)

PLATE = jp.Plate()
WATER = jp.PotentialFlow(circulation_modes=6)
NS = 2
ALU = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)


@pytest.fixture(scope="module")
def model():
    return jp.linear_model(PLATE, WATER, NS)


@pytest.fixture(scope="module")
def points(model):
    smap = jp.stability_map(model, 800.0, num=161)
    return smap, critical_points(model, stability=smap)


@pytest.fixture(scope="module")
def flutter_point(points):
    return [p for _, p in points[1] if p.kind == "coupled_mode_flutter"][0]


def test_flutter_speed_sensitivities_against_finite_differences(flutter_point):
    params = parameters_of(PLATE, WATER)
    el = elasticities(flutter_point, params, WATER, NS)
    f = critical_speed_function(flutter_point, WATER, NS)
    for name in params:
        fd = finite_difference(f, params, name, rel_step=1e-6)
        ad = el[name]["derivative"]
        assert abs(ad - fd) <= 1e-6 * abs(fd), (name, ad, fd)
    # Exact consequences of dimensional analysis, V = sqrt(D/(rho_w a^3)) F(mu, b/a)
    # with mu = rho_w a / (rho_p h):
    e = {k: v["elasticity"] for k, v in el.items()}
    nu = float(PLATE.nu)
    assert abs(e["E"] - 0.5) < 1e-10
    assert abs(e["nu"] - nu**2 / (1 - nu**2)) < 1e-10
    assert abs(e["h"] - (1.5 + e["rho"])) < 1e-10
    assert abs(e["rho_fluid"] - (-0.5 - e["rho"])) < 1e-10
    assert abs(e["a"] + e["b"] + e["h"]) < 1e-10


def test_divergence_sensitivity_to_damping_and_inplane_loads(model):
    point = solve_critical_point(model, "divergence", float(model.divergence_speeds()[0]))
    params = parameters_of(PLATE, WATER, damping_ratio=0.01, inplane_loads=(1e5, -2e4))
    el = elasticities(point, params, WATER, NS)
    f = critical_speed_function(point, WATER, NS)
    assert el["damping_ratio"]["derivative"] == 0.0  # damping does not enter divergence
    for name in ("Nx", "Ny", "h"):
        fd = finite_difference(f, params, name, rel_step=1e-6)
        assert abs(el[name]["derivative"] - fd) <= 1e-6 * abs(fd), name
    # Tension stiffens: divergence later.
    assert el["Nx"]["derivative"] > 0 and el["Ny"]["derivative"] > 0


def test_vmap_over_a_parameter_grid(flutter_point):
    f = critical_speed_function(flutter_point, WATER, NS)
    base = parameters_of(PLATE, WATER)
    hs = jnp.array([0.019, 0.02, 0.021])
    grid = jax.vmap(lambda h: f({**base, "h": h}))(hs)
    single = [float(f({**base, "h": jnp.asarray(h)})) for h in hs]
    np.testing.assert_allclose(np.asarray(grid), single, rtol=1e-12)


def test_hopf_speed_sensitivities_to_damping_and_inplane_load():
    air = jp.PistonTheory(mach=2.0)
    kw = dict(damping_ratio=0.005, inplane_loads=(200.0, 0.0))
    model = jp.linear_model(ALU, air, 2, damping_ratios=0.005, inplane_loads=(200.0, 0.0))
    v_lo, v_hi = (float(air.speed_for_lambda(ALU, x)) for x in (200.0, 600.0))
    p = [p for t, p in critical_points(model, v_hi, v_min=v_lo, num=41) if t.kind == "hopf"][0]
    params = jp.parameters_of(ALU, air, **kw)
    el = jp.elasticities(p, params, air, 2)
    f = jp.critical_speed_function(p, air, 2)
    for name in ("damping_ratio", "Nx", "h", "rho_fluid"):
        fd = finite_difference(f, params, name, rel_step=1e-6)
        assert abs(el[name]["derivative"] - fd) <= 1e-6 * abs(fd), name
    assert el["damping_ratio"]["derivative"] > 0  # structural damping delays the Hopf
    assert el["Nx"]["derivative"] > 0  # so does tension
