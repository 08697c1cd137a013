"""Sensitivities of a self-sustained vibration: derivatives of a limit cycle's
amplitude and period at a fixed flow speed with respect to every `Design` parameter.

The cycle solves the shooting equations `r(x, d) = 0` (`jaxplate._analyses.periodic`:
`x` = the free initial state and the period, `d` the design), so by the implicit
function theorem `dx/dd = -(dr/dx)^-1 dr/dd`. Both Jacobians are taken in forward
mode (the flow is integrated by diffrax with `ForwardMode`, exact tangents through
the integrator; reverse mode through the integrator is not needed), and wrapped in
a `jax.custom_vjp` so that `jax.grad` of any function of the amplitude and period
works: the backward pass is one transposed solve, `d_bar = -(dr/dd)^T (dr/dx)^-T
x_bar`.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._models.design import Design, build
from .._solution import result_name
from .periodic import LimitCycle, _Flow, _Shooting, _solve


def limit_cycle_function(
    cycle: LimitCycle, design: Design, modes: int, *, rtol: float = 1e-11,
    atol: float = 1e-13,
) -> Callable[[Design], dict]:
    """`f(design) -> {"amplitude": A, "period": T}` of the limit cycle `cycle`
    continued to `design` at the cycle's speed.

    `A` (m) is the largest modal amplitude's value at the turning point where the
    orbit starts (the shooting section: the orbit's extremum of that mode, a
    smooth function of the design, unlike the grid maximum `max_deflection`), and
    `T` the period (s). Each call runs Newton from `cycle`, so `f` is accurate near
    the design `cycle` was found for; `jax.grad(lambda d: f(d)["amplitude"])(design)`
    gives a `Design` of exact derivatives (implicit differentiation, module
    docstring).

    **Arguments:** `cycle` (a successful `LimitCycle` of `build(design, modes,
    nonlinear=True)`), `design`, `modes`; `rtol`, `atol` of the integrator.

    **Raises:** `ValueError` for a failed cycle or a wrong `design` type.
    """
    if not isinstance(cycle, LimitCycle) or result_name(cycle.result) != "successful":
        raise ValueError("`cycle` must be a successful jaxplate.LimitCycle.")
    if not isinstance(design, Design):
        raise ValueError(f"`design` must be a jaxplate.Design, got {type(design).__name__}.")
    orbit = cycle.orbit
    z_star = np.asarray(orbit.initial_state)
    size = z_star.size
    n = size // 2
    k = int(np.argmax(np.max(np.abs(np.asarray(orbit.states)[:, :n]), axis=0)))
    fixed = (n + k,)
    free = np.asarray([i for i in range(size) if i not in fixed], int)
    x_star = np.concatenate([z_star[free], [float(orbit.period)]])
    amp_index = int(np.flatnonzero(free == k)[0])
    speed = jnp.asarray(float(cycle.speed))
    dynamic, static = eqx.partition(design, eqx.is_inexact_array)
    _, unravel = ravel_pytree(dynamic)

    def residual(x, flat):
        rom = build(eqx.combine(unravel(flat), static), modes, nonlinear=True)
        flow = _Flow(rom.vector_field, float(rtol), float(atol), 100_000)
        return _Shooting(flow, fixed, size)(x, (jnp.zeros(1), speed)), rom

    @jax.custom_vjp
    def solve(flat):
        return _forward(flat)[0]

    def _forward(flat):
        rom = build(eqx.combine(unravel(flat), static), modes, nonlinear=True)
        flow = _Flow(rom.vector_field, float(rtol), float(atol), 100_000)
        shooting = _Shooting(flow, fixed, size)
        x, _, _ = _solve(shooting, jnp.asarray(x_star), (jnp.zeros(1), speed), False,
                         1e-12, 1e-12, 40)
        return x, (x, flat)

    @jax.jit
    def _backward(res, x_bar):
        x, flat = res
        jx = jax.jacfwd(lambda y: residual(y, flat)[0])(x)
        jd = jax.jacfwd(lambda p: residual(x, p)[0])(flat)
        lam = jnp.linalg.solve(jx.T, x_bar)
        return (-(jd.T @ lam),)

    solve.defvjp(_forward, _backward)

    def f(d: Design) -> dict:
        dyn, _ = eqx.partition(d, eqx.is_inexact_array)
        flat, _ = ravel_pytree(dyn)
        x = solve(flat)
        rom = build(d, modes, nonlinear=True)
        return {"amplitude": jnp.abs(x[amp_index]) * rom.length,
                "period": x[-1] / rom.time_scale}

    return f
