"""The shooting problem of a periodic orbit: the flow, the residual with its phase
condition, the Newton solve, the monodromy matrix and its Floquet classification.

A periodic orbit of an autonomous `z' = f(z)` with period `T` is a zero of

    r(z0, T) = phi_T(z0) - z0

(DESIGN.md section 10; Seydel, *Practical Bifurcation and Stability Analysis*, 2010,
sec. 7.3), `phi_T` the flow, integrated by diffrax in the rescaled time `s = t / T`
over `[0, 1]` so that `T` is an ordinary unknown. The phase condition is a Poincare
section `z0[k] = c` built into the unknowns: `x = (z0 without z0[k], T)` (for a
conservative family one more component, an amplitude, is fixed too). The Jacobian of
`r` in `x` is the monodromy matrix `M = d phi_T / d z0` bordered with `f(phi_T)`,
exact by forward-mode autodiff through the integrator (`diffrax.ForwardMode`).

Floquet multipliers are the eigenvalues of `M`. For an autonomous system one is 1
exactly (the phase direction; two for a family of a conservative system, phase and
energy): `floquet` removes the one(s) nearest 1 and reports the distance from 1 as
the accuracy of the computed multipliers, and classifies the rest with one tolerance
(`floquet_tolerance`).
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Complex, Float, Int

# A computed multiplier carries the integrator's relative error `rtol` of each step,
# accumulated over the steps of a period and amplified by the conditioning of the
# eigenvalue problem. The trivial multiplier, exactly 1, measures it: within
# 1e-9 of 1 at `rtol = 1e-10` (Hopf normal form, van der Pol, the piston panel of
# tests/test_periodic.py) and within 1e-8 near folds. A tolerance of 1e3 `rtol` sits
# a decade above that error, so a multiplier farther than it from the unit circle is
# inside or outside for certain; within it the orbit is not called stable.
_TOLERANCE_PER_RTOL = 1e3


def floquet_tolerance(rtol: float) -> float:
    """The one tolerance of the Floquet classification for an integrator `rtol`:
    a multiplier counts as inside the unit circle when `|m| < 1 - tol`, as real when
    `|Im m| <= tol max(|m|, 1)`."""
    return _TOLERANCE_PER_RTOL * float(rtol)


class Flow(eqx.Module):
    """`phi_T(z0)` by diffrax (Dopri8, PID steps) in `s = t / T`, forward-mode
    differentiable."""

    vector_field: Callable  # a function, or a bound method of a system (a pytree)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True, default=100_000)

    def __call__(self, z0, period, args, ts=None, saveat=None):
        """The states at `ts` (fractions of the period; default: the end only) and
        diffrax's result; or what `saveat` asks for (then `ts` and `sol.ts` too)."""

        def rescaled(s, z, a):
            return period * self.vector_field(s * period, z, a)

        given = saveat is not None
        if not given:
            saveat = diffrax.SaveAt(t1=True) if ts is None else diffrax.SaveAt(ts=ts)
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(rescaled),
            diffrax.Dopri8(),
            t0=0.0,
            t1=1.0,
            dt0=None,
            y0=z0,
            args=args,
            saveat=saveat,
            stepsize_controller=diffrax.PIDController(rtol=self.rtol, atol=self.atol),
            max_steps=self.max_steps,
            adjoint=diffrax.ForwardMode(),
            throw=False,
        )
        return ((sol.ts, sol.ys) if given else sol.ys), sol.result


class _Return(eqx.Module):
    """Saved at each step: `(g, d)`, the state's offset from `z0` along the unit
    `normal = f(z0) / |f(z0)|` and its distance from that line. A return to `z0` is
    a crossing of the section `g = 0` from below with `d` near 0."""

    z0: Array
    normal: Array

    def __call__(self, s, z, args):
        e = z - self.z0
        g = e @ self.normal
        return jnp.stack([g, jnp.linalg.norm(e - g * self.normal)])


def minimal_period(flow: Flow, z0, period, args, ts, tol: float, *, tries: int = 4):
    """The orbit through `z0` of period `period` checked for a shorter period.

    One integration saves the states at `ts` (fractions of the period) and, at every
    step, the position relative to the section through `z0` normal to the flow
    (`_Return`). A crossing of that section close to `z0` (within a tenth of the
    orbit's size, interpolated linearly between steps) at a fraction `s <= 2/3` of
    the period is a candidate `k = round(1 / s)`; the first of the first `tries`
    candidates that returns to `z0` as closely as it does at `T` (or to `tol`
    relative, the integrator's accuracy) is the period's factor (each try one
    integration over `T / k`, none without a candidate). Traceable.

    **Returns:** `(states at ts over the period T / k, diffrax's result, k, the
    residual |phi_{T/k}(z0) - z0|)`; `k = 1` when no shorter period is found.
    """
    f0 = flow.vector_field(0.0, z0, args)
    saveat = diffrax.SaveAt(subs=(
        diffrax.SubSaveAt(ts=jnp.append(ts, 1.0)),
        diffrax.SubSaveAt(steps=True, fn=_Return(z0, f0 / jnp.linalg.norm(f0)))))
    ((_, s), (states, gd)), result = flow(z0, period, args, saveat=saveat)
    states, residual = states[:-1], jnp.linalg.norm(states[-1] - z0)
    tol = jnp.maximum(10.0 * residual, tol * (1.0 + jnp.max(jnp.abs(z0))))
    zero = jnp.zeros((1,), s.dtype)
    s, g, d = (jnp.concatenate([zero, x]) for x in (s, gd[:, 0], gd[:, 1]))
    w = -g[:-1] / (g[1:] - g[:-1])  # the crossing's place between two steps
    s_c = s[:-1] + w * (s[1:] - s[:-1])
    d_c = d[:-1] + w * (d[1:] - d[:-1])
    size = jnp.max(jnp.linalg.norm(states - z0[None, :], axis=1))
    near = (g[:-1] < 0) & (g[1:] >= 0) & jnp.isfinite(s[1:]) & (d_c <= 0.1 * size) \
        & (s_c <= 2.0 / 3.0)
    (first,) = jnp.nonzero(near, size=tries, fill_value=0)
    ks = jnp.where(near[first], jnp.round(1.0 / s_c[first]), 1.0)

    def untried(carry):
        i, k, _, _ = carry
        return (i < tries) & (k == 1) & (ks[jnp.minimum(i, tries - 1)] > 1)

    def attempt(carry):
        i, _, kept, kept_gap = carry
        at_k, _ = flow(z0, period / ks[i], args, jnp.append(ts, 1.0))
        gap = jnp.linalg.norm(at_k[-1] - z0)
        ok = gap <= tol
        return (i + 1, jnp.where(ok, ks[i], 1.0), jnp.where(ok, at_k[:-1], kept),
                jnp.where(ok, gap, kept_gap))

    _, k, states, residual = jax.lax.while_loop(
        untried, attempt, (jnp.zeros((), int), jnp.ones((), ks.dtype), states, residual))
    return states, result, k, residual


class Shooting(eqx.Module):
    """The shooting residual `phi_T(z0) - z0` in the unknowns `x = (free components
    of z0, T)`; the components `fixed_index` of `z0` are given (`args[0]`): the
    section, and for a conservative family the amplitude. `args = (fixed_values,
    vector field args)`."""

    flow: Flow
    fixed_index: tuple = eqx.field(static=True)
    size: int = eqx.field(static=True)

    @property
    def free_index(self) -> np.ndarray:
        return np.asarray([i for i in range(self.size) if i not in self.fixed_index], int)

    def unknowns(self, z0, period) -> np.ndarray:
        """`x` of a (concrete) state `z0` and period: the host-side start of Newton."""
        z0 = np.asarray(z0, float)
        return np.concatenate([z0[self.free_index], [float(period)]])

    def state(self, x, fixed_values):
        """The initial state `z0` of the unknowns `x`."""
        z0 = jnp.zeros(self.size, x.dtype).at[self.free_index].set(x[:-1])
        return z0.at[np.asarray(self.fixed_index, int)].set(fixed_values)

    def __call__(self, x, args):
        fixed_values, vf_args = args
        z0 = self.state(x, fixed_values)
        zt, _ = self.flow(z0, x[-1], vf_args)
        return zt[-1] - z0


def solve(shooting: Shooting, x0, args, *, family: bool = False, rtol: float,
          atol: float, max_steps: int) -> optx.Solution:
    """Newton on the shooting equations from `x0` (`optx.root_find`, differentiable by
    `optx.ImplicitAdjoint` in forward mode); for a conservative `family` the system
    is consistent but rank-deficient by one (energy is conserved), so it is solved
    in the least-squares sense (`optx.LevenbergMarquardt`). Traceable: call it
    inside one `eqx.filter_jit` program."""
    if family:
        return optx.least_squares(shooting, optx.LevenbergMarquardt(rtol=rtol, atol=atol),
                                  x0, args=args, max_steps=max_steps, throw=False)
    return optx.root_find(shooting, optx.Newton(rtol=rtol, atol=atol), x0, args=args,
                          max_steps=max_steps, throw=False)


class Floquet(eqx.Module):
    """The Floquet multipliers of a periodic orbit, classified (`floquet`).

    **Fields:** `multipliers` (all, by modulus, descending), `nontrivial` (without
    the trivial one(s), likewise), `trivial_error` (distance from 1 of the
    multiplier nearest 1: the accuracy check), `real_unstable`, `complex_unstable`,
    `negative_unstable` (non-trivial multipliers not inside the unit circle: real,
    complex, real and negative), `stable` (every non-trivial multiplier inside).
    """

    multipliers: Complex[Array, " m"]
    nontrivial: Complex[Array, " r"]
    trivial_error: Float[Array, ""]
    real_unstable: Int[Array, ""]
    complex_unstable: Int[Array, ""]
    negative_unstable: Int[Array, ""]
    stable: Bool[Array, ""]

    def counts(self) -> tuple[int, int, int]:
        """`(real, complex, negative real)` unstable counts, as host integers."""
        return (int(self.real_unstable), int(self.complex_unstable),
                int(self.negative_unstable))


def floquet(monodromy_matrix, *, tol: float, num_trivial: int = 1) -> Floquet:
    """Classify the eigenvalues of `monodromy_matrix`: the `num_trivial` nearest 1
    are the trivial ones (1 for an isolated orbit, 2 for a family of a conservative
    system); each other multiplier is inside the unit circle when `|m| < 1 - tol`,
    otherwise unstable, and real when `|Im m| <= tol max(|m|, 1)`. Traceable."""
    mult = jnp.linalg.eigvals(monodromy_matrix)
    mult = mult[jnp.argsort(-jnp.abs(mult))]
    near = jnp.argsort(jnp.abs(mult - 1.0))
    rest = mult[jnp.sort(near[num_trivial:])]
    modulus = jnp.abs(rest)
    out = modulus >= 1.0 - tol
    real = jnp.abs(rest.imag) <= tol * jnp.maximum(modulus, 1.0)
    return Floquet(
        multipliers=mult,
        nontrivial=rest,
        trivial_error=jnp.abs(mult[near[0]] - 1.0),
        real_unstable=jnp.sum(out & real),
        complex_unstable=jnp.sum(out & ~real),
        negative_unstable=jnp.sum(out & real & (rest.real < 0)),
        stable=~jnp.any(out),
    )


def monodromy(flow: Flow, z0, period, args):
    """`M = d phi_T / d z0` by forward-mode autodiff through the integrator.
    Traceable."""
    return jax.jacfwd(lambda z: flow(z, period, args)[0][-1])(z0)


@eqx.filter_jit
def floquet_at(shooting: Shooting, x, fixed_values, args, *, tol: float,
               num_trivial: int = 1) -> Floquet:
    """`floquet` of the monodromy at the unknowns `x` (`shooting.state(x,
    fixed_values)`, period `x[-1]`): the one monodromy program."""
    z0 = shooting.state(x, fixed_values)
    return floquet(monodromy(shooting.flow, z0, x[-1], args), tol=tol,
                   num_trivial=num_trivial)
