"""Sensitivities of a self-sustained vibration: derivatives of a limit cycle's
amplitude and period at a fixed flow speed with respect to every `Design` parameter.

The cycle solves the shooting equations `r(x, d) = 0` (`shooting.py`), so `dx/dd =
-(dr/dx)^-1 dr/dd`: `optx.ImplicitAdjoint` of the Newton solve gives it in forward
mode. Reverse mode through the solve would transpose the integrator's `while_loop`,
which JAX cannot (diffrax's `DirectAdjoint` can, but is 1e-4 off the forward-mode
derivatives and finite differences here); so `jax.grad` transposes the forward-mode
Jacobian of the solve in the design (a `jax.custom_vjp`).
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._models.design import Design, build
from .._solution import result_name
from .periodic import LimitCycle, dominant_mode
from .shooting import Flow, Shooting, solve


def limit_cycle_function(
    cycle: LimitCycle, design: Design, modes: int, *, rtol: float = 1e-11, atol: float = 1e-13,
) -> Callable[[Design], dict]:
    """`f(design) -> {"amplitude": A, "period": T}` of the limit cycle `cycle`
    continued to `design` at the cycle's speed.

    `A` (m) is the largest modal amplitude's value at the turning point where the orbit
    starts (the shooting section: the orbit's extremum of that mode, a smooth function
    of the design, unlike the grid maximum `max_deflection`), and `T` the period (s).
    Each call runs Newton from `cycle`, so `f` is accurate near the design `cycle` was
    found for; `jax.grad(lambda d: f(d)["amplitude"])(design)` gives a `Design` of exact
    derivatives (implicit differentiation, module docstring).

    **Arguments:** `cycle` (a successful `LimitCycle` of `build(design, modes,
    nonlinear=True)`), `design`, `modes`; `rtol`, `atol` of the integrator.

    **Raises:** `ValueError` for a failed cycle or a wrong `design` type.
    """
    if not isinstance(cycle, LimitCycle) or result_name(cycle.result) != "successful":
        raise ValueError("`cycle` must be a successful jaxplate.LimitCycle.")
    if not isinstance(design, Design):
        raise ValueError(f"`design` must be a jaxplate.Design, got {type(design).__name__}.")
    orbit = cycle.orbit
    size = orbit.initial_state.size
    n = size // 2
    k = dominant_mode(orbit.states, n)
    fixed = (n + k,)
    x_star = Shooting(None, fixed, size).unknowns(orbit.initial_state, orbit.period)
    amp_index = int(np.flatnonzero(Shooting(None, fixed, size).free_index == k)[0])
    speed = jnp.asarray(float(cycle.speed))
    dynamic, static = eqx.partition(design, eqx.is_inexact_array)
    _, unravel = ravel_pytree(dynamic)

    @eqx.filter_jit
    def forward(flat, x0):
        rom = build(eqx.combine(unravel(flat), static), modes, nonlinear=True)
        shooting = Shooting(Flow(rom.vector_field, float(rtol), float(atol)), fixed, size)
        sol = solve(shooting, x0, (jnp.zeros(1), speed), rtol=1e-12, atol=1e-12,
                    max_steps=40)
        return sol.value

    @jax.custom_vjp
    def x_of(flat):
        return forward(flat, x_star)

    def x_of_fwd(flat):
        x = forward(flat, x_star)
        return x, (flat, x)

    @jax.jit
    def x_of_bwd(res, x_bar):
        # Newton from the root: one step, and the tangents of ImplicitAdjoint.
        flat, x = res
        return (jax.jacfwd(forward)(flat, x).T @ x_bar,)

    x_of.defvjp(x_of_fwd, x_of_bwd)

    def f(d: Design) -> dict:
        dyn, _ = eqx.partition(d, eqx.is_inexact_array)
        flat, _ = ravel_pytree(dyn)
        x = x_of(flat)
        rom = build(d, modes, nonlinear=True)
        return {"amplitude": jnp.abs(x[amp_index]) * rom.length,
                "period": x[-1] / rom.time_scale}

    return f
