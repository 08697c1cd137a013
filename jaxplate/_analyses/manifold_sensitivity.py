"""Sensitivities of the cycle the nonlinear mode predicts: derivatives of its
amplitude and period at a fixed flow speed with respect to every `Design` parameter.

The prediction (`hopf_manifold`, graph style) is a chain of solves, each value from
the host computation at the design and its derivative from the same chain traced
about that solution: the Hopf speed by the implicit adjoint of its Newton solve
(`critical_speed`), the master basis and the cycle of the reduced dynamics by one
Newton step from the host's solution (a step from a root has the implicit function
theorem's tangent, `-J^-1 dr/dd`), the coefficients by `parametrise_hopf(like=...)`,
the extremum by the envelope theorem. The prediction does not depend on the basis's
gauge (`V -> V S` maps the truncated manifold onto itself).
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._models.design import Design, build
from .critical import critical_speed, solve_critical_point
from .hopf_manifold import (
    HopfManifold,
    basis_values,
    collocation_step,
    combine,
    displacements,
    manifold_of,
    master_basis,
    parametrise_hopf,
    power_arrays,
    reduced_system,
    solve_sylvester,
    with_derivatives,
)
from .normal_form import hopf_parameter


def _interpolate(t, num: int):
    """Weights `(num,)` of the trigonometric interpolation at phase `t` from `num` (odd)
    equal steps of `[0, 2 pi)`."""
    k = np.arange(-(num // 2), num // 2 + 1)
    return jnp.real(jnp.exp(1j * k[None] * (t - 2 * np.pi * np.arange(num) / num)[:, None])
                    ).sum(axis=1) / num


def _master_basis(a0, host):
    """`(V+, T+, U+)` of `a0` (traced), the host basis at the host's `a0` and exact to
    first order about it: one Newton step of the Riccati equations of the right (`V =
    Z [I; X]`) and left (`U^H ~ [I, Y] Z^H`) subspaces in the host's orthonormal `Z =
    [V+, V_c]` (`B = Z^H a0 Z`, `b0` at the host), then `T+` made upper triangular
    again by `V -> V (I + K)`, `K` strictly lower."""
    tp, z, b0, y0 = host["tp"], host["z"], host["b0"], host["y0"]
    r = tp.shape[0]
    b = z.conj().T @ a0 @ z
    b11, b12, b21, b22 = b[:r, :r], b[:r, r:], b[r:, :r], b[r:, r:]
    x = solve_sylvester(b0[r:, r:], b0[:r, :r], -b21, jnp)
    g = y0 @ b22 - b11 @ y0 + b12 - y0 @ b21 @ y0
    y = y0 + solve_sylvester(b0[:r, :r], b0[r:, r:], g, jnp)
    t1 = b11 + b12 @ x
    lower = [(i, j) for j in range(r) for i in range(j + 1, r)]
    s = jnp.eye(r, dtype=complex)
    if lower:
        def commutator(k):  # the strictly lower part of T0 K - K T0
            c = tp @ k - k @ tp
            return jnp.stack([c[i, j] for i, j in lower])
        op = jnp.stack([commutator(np.eye(r)[:, [i]] @ np.eye(r)[[j]]) for i, j in lower], 1)
        kv = jnp.linalg.solve(op, -jnp.stack([t1[i, j] for i, j in lower]))
        s = s.at[tuple(np.array(lower).T)].add(kv)
    v = (z[:, :r] + z[:, r:] @ x) @ s
    uh = jnp.linalg.solve(s, jnp.linalg.solve(jnp.eye(r) + y @ x, z[:, :r].conj().T
                                              + y @ z[:, r:].conj().T))
    return v, jnp.triu(jnp.linalg.solve(s, t1 @ s)), uh.conj().T


def _turning_point(q):
    """`(t, |q(t)|)` at the phase `t` of the largest `|q(t)|`, `q` `(S,)` equal samples of
    a trigonometric polynomial of degree below `S / 2` (Newton on `q'(t) = 0` from the
    largest sample)."""
    c = np.fft.fft(q) / q.size
    j = np.fft.fftfreq(q.size, 1.0 / q.size)
    t = 2 * np.pi * int(np.argmax(np.abs(q))) / q.size
    for _ in range(30):
        e = c * np.exp(1j * j * t)
        step = np.real(np.sum(1j * j * e)) / np.real(np.sum(-(j ** 2) * e))
        t -= step
        if abs(step) < 1e-15:
            break
    return t, abs(np.sum(c * np.exp(1j * j * t)))


def manifold_amplitude_function(
    manifold: HopfManifold, design: Design, modes: int, speed: float, *,
    order: int | None = None,
) -> Callable[[Design], dict]:
    """`f(design) -> {"amplitude": A, "period": T}` of the cycle the nonlinear mode
    `manifold` predicts at the flow speed `speed` (m/s), rebuilt at `design`.

    `A` (m) is the largest `|q_k|` over the cycle, `q_k` the modal amplitude of the
    mode largest at `design` (as `limit_cycle_function`'s), `T` the period (s), at a
    held speed. Each call solves the Hopf point, the manifold of order `order` with
    the same masters and its cycle on the host: call `f` outside `jax.jit`. Reverse
    mode: `jax.grad(lambda d: f(d)["amplitude"])(design)` gives exact derivatives.

    **Arguments:** `manifold` (a graph-style `HopfManifold` of `build(design, modes,
    nonlinear=True)`, `hopf_manifold`), `design`, `modes`, `speed` (past the Hopf
    speed `manifold.speed`), `order` (odd, in `[3, manifold.order]`; default the
    latter).

    **Raises:** `ValueError` for a wrong `manifold` or `design`, a `speed` not past
    the Hopf point, or no predicted cycle at `speed`.
    """
    if not isinstance(manifold, HopfManifold) or manifold.style != "graph" or manifold.rom is None:
        raise ValueError("`manifold` must be a jaxplate.HopfManifold of style 'graph' "
                         "(jaxplate.hopf_manifold(rom, point)).")
    if not isinstance(design, Design):
        raise ValueError(f"`design` must be a jaxplate.Design, got {type(design).__name__}.")
    if not (isinstance(speed, int | float) and speed > manifold.speed):
        raise ValueError(f"`speed` must be a flow speed in m/s past the Hopf speed "
                         f"{manifold.speed:.6g} m/s, got {speed!r}.")
    order = manifold.terms(order)[0]
    speed = float(speed)
    masters = list(manifold.eigenvalues[1:])
    v0 = np.asarray(manifold.speed)
    w0 = np.asarray(manifold.omega * float(manifold.rom.time_scale))
    dynamic, static = eqx.partition(design, eqx.is_inexact_array)
    flat0, unravel = ravel_pytree(dynamic)
    cache = {}

    def host(flat):
        """The prediction at the design `flat` (concrete) and the solution its
        derivative starts from."""
        key = np.asarray(flat).tobytes()
        if key in cache:
            return cache[key]
        d = eqx.combine(unravel(jnp.asarray(flat)), static)
        rom = build(d, modes, nonlinear=True)
        point = solve_critical_point(build(d, modes), "hopf", v0, w0)
        if not bool(point.converged):
            raise ValueError(f"no Hopf point near {float(v0):.6g} m/s at this design "
                             f"({point.status}).")
        vh, lam_c = hopf_parameter(rom, point)
        jac, force = reduced_system(rom, vh, lam_c)
        par = parametrise_hopf(jac, force, lam_c, 2 * rom.size, order, masters=masters)
        m = manifold_of(par, order, speed=vh, lambda_cr=lam_c, jacobian=jac, force=force,
                        rom=rom)
        m.solved.setup(m)
        sol = m.solved.cycle(lam_c * (speed / vh) ** 2, order)
        if sol is None:
            raise ValueError(f"the manifold of order {order} predicts no cycle at "
                             f"{speed:.6g} m/s for this design.")
        x, om, mu = sol
        q = np.asarray(displacements(x, combine(mu, m.solved.arrays[order][1]),
                                     m.solved.arrays[order][2][0], 256))
        k = int(np.argmax(np.abs(q).max(axis=0))) if not cache else cache["mode"]
        t, peak = _turning_point(q[:, k])
        amplitude = peak * float(rom.length)
        a0 = np.asarray(jac(lam_c))
        vp, tp, _ = master_basis(a0, par["eigenvalues"])
        r = vp.shape[1]
        z = np.hstack([vp, np.linalg.qr(vp, mode="complete")[0][:, r:]])
        b0 = z.conj().T @ a0 @ z
        y0 = np.asarray(solve_sylvester(b0[:r, :r], b0[r:, r:], b0[:r, r:], jnp))
        if cache and (set(par["W"]) != set(cache["par"]["W"])
                      or m.solved.phase != cache["manifold"].solved.phase):
            raise ValueError("the manifold at this design has other terms than at the "
                             "first design: use a design nearer it.")
        numbers = {"speed": np.asarray(float(point.speed)),
                   "frequency": np.asarray(float(point.frequency)), "x": x,
                   "om": np.asarray(om), "t": np.asarray(t), "tp": tp, "z": z, "b0": b0,
                   "y0": y0}
        out = {"values": np.array([amplitude, 2 * np.pi / om / float(rom.time_scale)]),
               "numbers": numbers}
        if not cache:
            cache.update(mode=k, par=par, manifold=m)
        cache[key] = out
        return out

    host(np.asarray(flat0))
    m0 = cache["manifold"]
    solved = m0.solved
    basis = solved.arrays[order][2]

    def traced(flat, h):
        """The prediction at `flat` (traced), exact to first order about the host
        solution `h` there (module docstring)."""
        d = eqx.combine(unravel(flat), static)
        rom = build(d, modes, nonlinear=True)
        vh = critical_speed(build(d, modes), "hopf", h["speed"], h["frequency"])
        lam_c = rom.linear.fluid.dynamic_pressure_parameter(rom.linear.plate, vh)
        jac, force = reduced_system(rom, vh, lam_c)
        par = parametrise_hopf(jac, force, lam_c, 2 * rom.size, order,
                               like=(cache["par"], _master_basis(jac(lam_c), h)))
        cf, rcf = (jnp.stack([terms[tuple(int(i) for i in e)] for e in ex])
                   for terms, ex in ((par["W"], m0.exponents), (par["R"], m0.reduced_exponents)))
        rc, wc = power_arrays(m0, order, rcf, cf, solved.basis)
        mu = lam_c * ((speed / vh) ** 2 - 1.0)
        dz = collocation_step(h["x"], h["om"], with_derivatives(combine(mu, rc), basis),
                              basis, solved.phase)
        x = h["x"] + dz[:-1].reshape(h["x"].shape)
        y = _interpolate(h["t"], x.shape[0]) @ x
        q = (basis_values(y[None], basis[0]) @ combine(mu, wc))[0, cache["mode"]]
        return jnp.stack([jnp.abs(q) * rom.length,
                          2 * np.pi / (h["om"] + dz[-1]) / rom.time_scale])

    @jax.jit
    def pullback(flat, numbers, g):
        return jax.vjp(lambda f: traced(f, numbers), flat)[1](g)[0]

    def value(flat):
        return jnp.asarray(host(flat)["values"])

    values = jax.custom_vjp(value)

    def values_fwd(flat):
        return value(flat), flat

    def values_bwd(flat, g):
        return (pullback(flat, host(flat)["numbers"], g),)

    values.defvjp(values_fwd, values_bwd)

    def f(d: Design) -> dict:
        dyn, _ = eqx.partition(d, eqx.is_inexact_array)
        out = values(ravel_pytree(dyn)[0])
        return {"amplitude": out[0], "period": out[1]}

    return f
