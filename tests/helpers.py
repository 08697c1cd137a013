"""Reference problems and checks shared by the tests (small mode counts, fast)."""

import functools

import equinox as eqx
import jax.numpy as jnp

import jaxplate as jp

#: The seed's steel plate in water, discretised coarsely: Ns = 2, N1 = 6.
PLATE = jp.Plate()
WATER = jp.PotentialFlow(circulation_modes=6)
NS = 2
#: Dowell's aluminium panel for piston theory.
ALU = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
#: Supersonic air over it: M = 2, mass ratio rho a / (rho_p h) = 0.1 (damped).
AIR = jp.PistonTheory(mach=2.0, rho=0.54)


@functools.cache
def piston_panel(modes: int = 2):
    """`(linear model, reduced model, first Hopf point)` of `ALU` under `AIR`."""
    lin = jp.linear_model(ALU, AIR, modes)
    rom = jp.reduced_model(lin, jp.vonkarman_terms(ALU, modes))
    cps = jp.critical_points(lin, float(AIR.speed_for_lambda(ALU, 900.0)), num=41)
    hopf = [p for _, p in cps if p is not None and p.kind == "hopf"][0]
    return lin, rom, hopf

_GETTERS = {
    "rho_fluid": lambda d: d.fluid.rho,
    "mach": lambda d: d.fluid.mach,
    "damping_ratio": lambda d: d.damping_ratio,
}


def water_design(**kwargs) -> jp.Design:
    return jp.Design(PLATE, WATER, **kwargs)


@functools.cache
def water_points():
    """`(stability map, critical points)` of the coarse seed model in water."""
    model = jp.build(water_design(), NS)
    smap = jp.stability_map(model, 800.0, num=161)
    return smap, jp.critical_points(model, stability=smap)


def water_point(kind: str):
    """The first Newton point of `kind` of the coarse seed model in water."""
    return [p for _, p in water_points()[1] if p is not None and p.kind == kind][0]


def with_parameter(design: jp.Design, name: str, value) -> jp.Design:
    """`design` with the parameter `name` (a key of `Design.parameters()`) set."""
    value = jnp.asarray(value, dtype=float)
    if name in ("Nx", "Ny"):
        loads = design.inplane_loads.at[{"Nx": 0, "Ny": 1}[name]].set(value)
        return eqx.tree_at(lambda d: d.inplane_loads, design, loads)
    if name in ("kx", "ky"):
        k = design.curvature.at[{"kx": 0, "ky": 1}[name]].set(value)
        return eqx.tree_at(lambda d: d.curvature, design, k)
    getter = _GETTERS.get(name, lambda d: getattr(d.plate, name))
    return eqx.tree_at(getter, design, value)


def finite_difference(f, design: jp.Design, name: str, rel_step: float = 1e-6) -> float:
    """Central difference of `f(design)` in the parameter `name` (pass `f` jitted: it
    is called twice per parameter)."""
    p = float(design.parameters()[name])
    h = rel_step * abs(p)
    up = float(f(with_parameter(design, name, p + h)))
    down = float(f(with_parameter(design, name, p - h)))
    return (up - down) / (2 * h)


def assert_rel(actual, expected, rtol: float, what="") -> None:
    """`|actual - expected| <= rtol |expected|`, with both numbers in the message."""
    actual, expected = float(actual), float(expected)
    assert abs(actual - expected) <= rtol * abs(expected), (what, actual, expected)
