"""The shooting problem of a periodic orbit: the flow, the residual with its phase
condition, the Newton solve, the monodromy matrix and its Floquet classification.

A periodic orbit of an autonomous `z' = f(z)` with period `T` is a zero of

    r(z0, T) = phi_T(z0) - z0

(DESIGN.md section 10; Seydel, *Practical Bifurcation and Stability Analysis*, 2010,
sec. 7.3), `phi_T` the flow, integrated in `s = t / T` over `[0, 1]` so that `T` is
an ordinary unknown. The Poincare section `z0[k] = c` is built into the unknowns `x =
(z0 without z0[k], T)` (a conservative family fixes an amplitude too). The Jacobian
is the monodromy `M = d phi_T / d z0` bordered with `f(phi_T)`, from the variational
equations on steps shared with the orbit (`Flow.linearised`: the exact derivative of
the integrator's map on those steps, as forward-mode autodiff through it gives).

Floquet multipliers are the eigenvalues of `M`; one is exactly 1 (two for a
conservative family): `floquet` removes the one(s) nearest 1, reports their distance
from 1 as the accuracy, and classifies the rest with one tolerance.
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Complex, Float, Int

# A multiplier carries the integrator's error accumulated over a period; the trivial
# multiplier (exactly 1) measures it: within 1e-9 of 1 at `rtol = 1e-10`, 1e-8 near
# folds. 1e3 `rtol` sits a decade above, so a multiplier apart from the others and
# farther than that from the unit circle is inside or outside for certain. A cluster's
# eigenvalues are more sensitive (those of the panel near `|mu| ~ 0.77` carry more
# than this tolerance): that matters only for a cluster at the circle.
_TOLERANCE_PER_RTOL = 1e3


def floquet_tolerance(rtol: float) -> float:
    """The tolerance of the Floquet classification (`floquet`) for an integrator `rtol`."""
    return _TOLERANCE_PER_RTOL * float(rtol)


class Frozen(eqx.Module):
    """A system's vector field whose state-independent part `Flow` forms once
    (`frozen_vector_field`)."""

    system: eqx.Module

    def freeze(self, speed):
        """`(field(t, z, a), its Jacobian in z)` at `speed`."""
        frozen = self.system.frozen_vector_field(speed)
        return lambda t, z, a: frozen(t, z), lambda t, z, a: frozen.jacobian(z)

    def __call__(self, t, z, speed):
        return self.system.vector_field(t, z, speed)


# The weight of the tangents in the variational equations' error norm (`Flow.linearised`).
_TANGENTS = 1e-2
# The smallest step, a fraction of the period (`Flow`'s time runs over [0, 1]): a
# step refused below it ends the solve. 100_000 steps, the default limit, average
# 1e-5.
_DTMIN = 1e-10


class Flow(eqx.Module):
    """`phi_T(z0)` by diffrax (Dopri8, PID steps) in `s = t / T`, forward-mode
    differentiable."""

    vector_field: Callable  # a function, or a bound method of a system (a pytree)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True, default=100_000)

    def _field(self, args):
        """`(field(t, z, a), d field / d z)`: a `Frozen` system's own, else autodiff."""
        if isinstance(self.vector_field, Frozen):
            return self.vector_field.freeze(args)
        return self.vector_field, jax.jacfwd(self.vector_field, argnums=1)

    def _solve(self, rhs, y0, args, saveat, norm=optx.rms_norm):
        """`(diffrax solution, result)`. Where the field is not finite (a NaN
        parameter, a state that blew up) every step is refused: the step floor
        `_DTMIN` ends the solve at once (`dt_min_reached`) instead of after
        `max_steps` refused steps (seconds). From a start that is not finite
        diffrax's first step is NaN, which no floor catches: such a solve runs from
        zeros and reports the same result."""
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(y)) for y in jax.tree.leaves(y0)]))
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(rhs), diffrax.Dopri8(), t0=0.0, t1=1.0, dt0=None,
            y0=jax.tree.map(lambda y: jnp.where(finite, y, 0.0), y0), args=args,
            saveat=saveat, max_steps=self.max_steps, adjoint=diffrax.ForwardMode(), throw=False,
            stepsize_controller=diffrax.PIDController(
                rtol=self.rtol, atol=self.atol, norm=norm, dtmin=_DTMIN, force_dtmin=False),
        )
        return sol, diffrax.RESULTS.where(finite, sol.result, diffrax.RESULTS.dt_min_reached)

    def __call__(self, z0, period, args, ts=None, saveat=None):
        """`(states at ts (fractions of T; default the end), diffrax result)`; with
        `saveat`, `((sol.ts, states), result)`."""
        field = self._field(args)[0]

        def rescaled(s, z, a):
            return period * field(s * period, z, a)

        given = saveat is not None
        if not given:
            saveat = diffrax.SaveAt(t1=True) if ts is None else diffrax.SaveAt(ts=ts)
        sol, result = self._solve(rescaled, z0, args, saveat)
        return ((sol.ts, sol.ys) if given else sol.ys), result

    def linearised(self, z0, period, args, ts=None, parameter: bool = False):
        """`(states at ts (default the end), [M, d phi_T / d T] (m, m + 1), result)`: the
        variational equations `Phi' = T J(z) Phi (+ f(z) for T)` beside the orbit, on
        shared steps: forward-mode autodiff through the integrator (DESIGN.md section
        10), with `J` formed once per stage instead of each tangent pushed through `f`.
        With `parameter`, a last column `d phi_T / d args` for a scalar `args` (`+ T
        df/dargs`), so that one integration gives the whole `[M, d phi_T / d T, d phi_T
        / d args]`. States at `ts` interpolate `Phi` too (at (12, 3) modes 257 of them
        doubled the cost): a plain `Flow` beside it is cheaper there. The error norm is
        the orbit's, or the tangents' at `1 / _TANGENTS` times the tolerances where
        larger: the orbit alone does not see a mode it hardly moves, whose tangent then
        decays at the wrong rate when the steps are long for it (and so would its
        Floquet multiplier)."""
        field, jac = self._field(args)

        def rhs(s, y, a):
            z, phi = y
            f = field(s * period, z, a)
            dphi = period * (jac(s * period, z, a) @ phi)
            if parameter:
                df = jax.jvp(lambda b: self.vector_field(s * period, z, b), (a,),
                             (jnp.ones_like(a),))[1]
                dphi = dphi.at[:, -1].add(period * df)
            return period * f, dphi.at[:, m].add(f)

        def part(i):
            return lambda t, y, a: y[i]

        states = diffrax.SubSaveAt(t1=True, fn=part(0)) if ts is None else \
            diffrax.SubSaveAt(ts=ts, fn=part(0))
        saveat = diffrax.SaveAt(subs=[states, diffrax.SubSaveAt(t1=True, fn=part(1))])
        m = z0.shape[0]
        sol, result = self._solve(rhs, (z0, jnp.eye(m, m + 1 + parameter, dtype=z0.dtype)),
                                  args, saveat, norm=lambda y: jnp.maximum(
                                      optx.rms_norm(y[0]), _TANGENTS * optx.rms_norm(y[1])))
        return sol.ys[0], sol.ys[1][-1], result


def shorter_period(states, z0, normal, tries: int = 4):
    """Up to `tries` candidates `k` (1 for none) for an orbit that closes after `T / k`:
    crossings, at a fraction `s <= 2/3` of the period, of the section through `z0`
    normal to `normal` within a tenth of the orbit's size of `z0` give `round(1 / s)`."""
    e = states - z0[None, :]
    normal = normal / jnp.linalg.norm(normal)
    g = e @ normal
    d = jnp.linalg.norm(e - g[:, None] * normal[None, :], axis=1)
    s = jnp.linspace(0.0, 1.0, states.shape[0])
    w = -g[:-1] / jnp.where(g[1:] == g[:-1], 1.0, g[1:] - g[:-1])
    s_c = s[:-1] + w * (s[1:] - s[:-1])
    d_c = d[:-1] + w * (d[1:] - d[:-1])
    size = jnp.max(jnp.linalg.norm(e, axis=1))
    near = (g[:-1] < 0) & (g[1:] >= 0) & (d_c <= 0.1 * size) & (s_c <= 2.0 / 3.0) \
        & (s_c > 0.0)
    (first,) = jnp.nonzero(near, size=tries, fill_value=0)
    return jnp.where(near[first], jnp.round(1.0 / s_c[first]), 1.0)


def _failed_nan(x, result):
    """`x`, or NaN where the integration behind it failed (`result`): diffrax then
    returns the last state it reached, whose residual can be anything, even the zero
    of a solve that never left `z0`."""
    return jnp.where(result == diffrax.RESULTS.successful, x, jnp.nan)


class Shooting(eqx.Module):
    """`phi_T(z0) - z0` in `x = (free components of z0, T)`, `args = (fixed_values,
    vector field args)`: `z0[fixed_index]` are the section (and a family's amplitude)."""

    flow: Flow
    fixed_index: tuple = eqx.field(static=True)
    size: int = eqx.field(static=True)

    @property
    def free_index(self) -> np.ndarray:
        return np.asarray([i for i in range(self.size) if i not in self.fixed_index], int)

    def unknowns(self, z0, period) -> np.ndarray:
        """`x` of a concrete state `z0` and period."""
        z0 = np.asarray(z0, float)
        return np.concatenate([z0[self.free_index], [float(period)]])

    def state(self, x, fixed_values):
        """The initial state `z0` of the unknowns `x`."""
        z0 = jnp.zeros(self.size, x.dtype).at[self.free_index].set(x[:-1])
        return z0.at[np.asarray(self.fixed_index, int)].set(fixed_values)

    def __call__(self, x, args):
        """The residual, NaN where the integration failed (`_failed_nan`)."""
        fixed_values, vf_args = args
        z0 = self.state(x, fixed_values)
        zt, result = self.flow(z0, x[-1], vf_args)
        return _failed_nan(zt[-1] - z0, result)

    def parameter_derivative(self, x, fixed_values, p):
        """`d r / d p` for a scalar vector-field parameter `p` (one tangent)."""
        z0 = self.state(x, fixed_values)

        def end(q):
            zt, result = self.flow(z0, x[-1], q)
            return zt[-1], result

        _, dz, result = jax.jvp(end, (p,), (jnp.ones_like(p),), has_aux=True)
        return _failed_nan(dz, result)

    def jacobian(self, dz, dt):
        """`d r / d x` `(m, m)` from the monodromy `dz` and `d phi_T / d T` `dt`."""
        eye = jnp.eye(self.size, dtype=dz.dtype)
        return jnp.concatenate([(dz - eye)[:, self.free_index], dt[:, None]], 1)

    def linearise(self, x, fixed_values, p, *, tol: float):
        """For a scalar vector-field parameter `p`: `d r / d (x, p)` `(m, m + 1)` and the
        `floquet` of the monodromy, from one integration (`Flow.linearised` with its
        `parameter` column)."""
        z0 = self.state(x, fixed_values)
        _, phi, result = self.flow.linearised(z0, x[-1], p, parameter=True)
        phi = _failed_nan(phi, result)
        m = self.size
        jac = self.jacobian(phi[:, :m], phi[:, m])
        return jnp.concatenate([jac, phi[:, -1:]], 1), floquet(phi[:, :m], tol=tol)


@eqx.filter_jit
def tangent_prediction(shooting: Shooting, x, fixed_values, monodromy, p0, p1):
    """The orbit at the scalar vector-field parameter `p1`, to first order in `p1 - p0`,
    from the orbit `x` at `p0` and its monodromy: `x - (d r / d x)^{-1} d r / d p (p1 -
    p0)` (the tangent predictor of a natural continuation step; `d phi_T / d T` is
    `f(z0)` on the orbit). A step that is not finite, or that changes the state by more
    than twice the orbit's size or the period by more than half, is not taken (as near
    a fold, where `d r / d x` is singular): `x` is returned."""
    z0 = shooting.state(x, fixed_values)
    jac = shooting.jacobian(monodromy, shooting.flow.vector_field(0.0, z0, p0))
    step = -jnp.linalg.solve(jac, shooting.parameter_derivative(x, fixed_values, p0)) * (p1 - p0)
    dz = shooting.state(x + step, fixed_values) - z0
    keep = (jnp.all(jnp.isfinite(step)) & (jnp.max(jnp.abs(dz)) <= 2 * jnp.max(jnp.abs(z0)))
            & (jnp.abs(step[-1]) <= 0.5 * x[-1]))
    return jnp.where(keep, x + step, x)


def solve(shooting: Shooting, x0, args, *, family: bool = False, rtol: float,
          atol: float, max_steps: int) -> optx.Solution:
    """Newton on the shooting equations from `x0`, differentiable (implicit adjoint); a
    conservative `family` (rank-deficient by one) by least squares."""
    if family:
        return optx.least_squares(shooting, optx.LevenbergMarquardt(rtol=rtol, atol=atol),
                                  x0, args=args, max_steps=max_steps, throw=False)
    return optx.root_find(shooting, optx.Newton(rtol=rtol, atol=atol), x0, args=args,
                          max_steps=max_steps, throw=False)


class Shot(eqx.Module):
    """`shoot`'s unknowns, states at `ts`, residual norm, monodromy, Newton steps,
    convergence, integration success and divergence (`_DIVERGING`)."""

    x: Array
    states: Array
    residual: Array
    monodromy: Array
    num_steps: Array
    converged: Array
    integrated: Array
    diverged: Array


# State dimension from which `shoot` takes chord steps (`chord`). Measured on the
# README panel at 1.02 Hopf speed (load 7-11 on 2 cores): at (12, 3) modes (m = 72)
# one period of `Flow.linearised` costs 9x a plain `Flow` (0.31 against 0.023 s:
# the field's Jacobian at each stage) and the continuation step's CPU time fell from
# 1.47 to 0.58 s with chord steps; at (12, 1) (m = 24), 2 Newton steps from the
# settled start, `limit_cycle` took 0.15-0.18 s with Newton steps, 0.40 s with chord
# steps (and twice the compile time).
CHORD_SIZE = 48
# A far iterate's Newton matrix integrates at this multiple of the flow's tolerances
# (3x fewer Dopri8 steps): near the root such a matrix stalls the steps.
_COARSE = 1e4
# "Far": a last step above this multiple of the step tolerance `atol + rtol |x|`.
_FAR = 1e4
# A chord step at most this fraction of the last one keeps the Newton matrix.
_CONTRACTION = 0.5
# Newton has diverged when its residual exceeds this multiple of the start's (or of
# `atol`, if larger: round-off of a converged start is no divergence), or its next
# period leaves `(T0 / _PERIOD_SPAN, _PERIOD_SPAN T0)` (`T0` the start's: another
# orbit, or none, and ever longer integrations), or it stalls: `_STALL` steps
# without halving its least residual while that is above `_DIVERGING atol` (near
# the root the residual floors at the integration's error while the steps still
# shrink). It stops there (`Shot.diverged`).
_DIVERGING = 1e3
_PERIOD_SPAN = 4.0
_STALL = 8


def shoot(shooting: Shooting, x0, fixed_values, args, ts, *, family: bool, rtol: float,
          atol: float, max_steps: int, tol: float, tries: int = 4,
          chord: bool | None = None) -> Shot:
    """Newton on the shooting equations from `x0` (a `family`: minimum-norm steps).
    It stops at the first step within `atol + rtol |x|` and returns the iterate plus
    that step, or where it diverges or stalls (`_DIVERGING`: `Shot.diverged`). Then the
    candidates `k` of `shorter_period` are tried, one iteration each at `T / k`, kept
    when it closes as well as at `T` (or to `tol`). Traceable; not differentiable
    (`solve` is).

    Without `chord`, each iteration integrates the variational equations
    (`Flow.linearised`, `m + 1` tangents) for the Newton matrix `[M - I, f]`, and the
    monodromy `M` of the last iterate is returned. With `chord` (default: an isolated
    orbit of `m >= CHORD_SIZE` states) the LU-factored Newton matrix is kept while
    the steps contract by `_CONTRACTION` or better, each such step costing one plain
    integration (the chord method with refreshes, Kelley, *Solving Nonlinear
    Equations with Newton's Method*, 2003, secs. 2.3 and 2.7); far from the root
    (`_FAR`) the matrix comes from `_COARSE`-times looser tolerances. The monodromy,
    at the flow's tolerances, is then formed once more at the returned orbit unless
    its last iteration formed it. Matrix-free Newton-Krylov is far dearer for the
    panel: its multipliers lie near a circle `|mu| ~ 0.77` (uniform aerodynamic
    damping), on which GMRES gains little per monodromy-vector product (2 to 2.5 plain
    integrations each); at (12, 3) modes `lineax.GMRES(rtol=1e-3, restart=40)` took 17
    restarts (about 700 products) for one Newton step."""
    m = shooting.size
    chord = (not family and m >= CHORD_SIZE) if chord is None else chord
    if chord and family:
        raise ValueError("`chord` needs an isolated orbit (a square Newton matrix).")
    coarse = Flow(shooting.flow.vector_field, _COARSE * shooting.flow.rtol,
                  _COARSE * shooting.flow.atol, shooting.flow.max_steps)

    def integrate(x, dz, flow):
        """The `Shot` at `x` (monodromy `dz`, or `flow`'s where None), the residual and
        the Newton matrix (None without a `flow`)."""
        z0 = shooting.state(x, fixed_values)
        jac = None
        if flow is None or chord:  # chord: the states by the plain flow its steps use
            states, result = shooting.flow(z0, x[-1], args, ts)
            ok = result == diffrax.RESULTS.successful
        if flow is not None:
            saved, phi, result = flow.linearised(z0, x[-1], args, None if chord else ts)
            if not chord:  # one integration, `Phi` interpolated at `ts` too
                states, ok = saved, True
            ok = ok & (result == diffrax.RESULTS.successful)
            dz = phi[:, :-1] if dz is None else dz
            jac = shooting.jacobian(phi[:, :-1], phi[:, -1])
        r = states[-1] - z0
        return Shot(x, states, jnp.linalg.norm(r), dz, jnp.zeros((), int), jnp.array(False),
                    ok, jnp.array(False)), r, jac

    def factored(flow, own):
        def evaluate(x, lu, dz):
            del lu
            shot, r, jac = integrate(x, None if own else dz, flow)
            lu = jax.scipy.linalg.lu_factor(jac)
            return shot, jax.scipy.linalg.lu_solve(lu, -r), lu
        return evaluate

    def chord_step(x, lu, dz):
        shot, r, _ = integrate(x, dz, None)
        return shot, jax.scipy.linalg.lu_solve(lu, -r), lu

    def evaluate(x, kind, lu, dz):
        """kind 0: a chord step; 1: a coarse Newton matrix; 2: the Newton matrix."""
        if chord:
            return jax.lax.switch(kind, [chord_step, factored(coarse, False),
                                         factored(shooting.flow, True)], x, lu, dz)
        shot, r, jac = integrate(x, None, shooting.flow)
        dx = jnp.linalg.lstsq(jac, -r)[0] if family else jnp.linalg.solve(jac, -r)
        return shot, dx, lu

    num_ts = 1 if ts is None else ts.shape[0]
    kept = Shot(jnp.zeros_like(x0), jnp.zeros((num_ts, m), x0.dtype), jnp.zeros((), x0.dtype),
                jnp.zeros((m, m), x0.dtype), jnp.zeros((), int), jnp.array(False),
                jnp.array(False), jnp.array(False))
    lu = (jnp.zeros((m, m), x0.dtype), jnp.zeros(m, jnp.int32)) if chord else None
    # phase 0: Newton; 1: trying the candidate `ks[i]`; 2: done. `kind`: of the next
    # evaluation (`evaluate`); `last`: the last step's size; `exact`: whether the kept
    # shot's monodromy is its own.
    init = (x0, jnp.zeros((), int), jnp.zeros((), int), jnp.ones(tries, x0.dtype),
            jnp.zeros((), int), kept, jnp.asarray(2 if not chord else 1), lu,
            jnp.asarray(jnp.inf, x0.dtype), jnp.array(True), jnp.asarray(jnp.inf, x0.dtype),
            jnp.asarray(jnp.inf, x0.dtype), jnp.zeros((), int))

    def cond(c):
        x, n, phase = c[:3]
        return (phase < 2) & ~((phase == 0) & (n >= max_steps))

    def body(c):
        x, n, phase, ks, i, kept, kind, lu, last, exact, start, least, since = c
        shot, dx, lu = evaluate(x, kind, lu, kept.monodromy)
        finite = jnp.isfinite(shot.residual) & jnp.all(jnp.isfinite(dx))
        size = jnp.max(jnp.abs(dx) / (atol + rtol * jnp.abs(x)))
        small = size < 1.0
        newton = phase == 0
        done_newton = newton & small & finite & shot.integrated
        start = jnp.where(newton & (n == 0), shot.residual, start)
        halved = shot.residual < 0.5 * least
        least = jnp.where(newton & halved, shot.residual, least)
        since = jnp.where(newton & halved, 0, since + newton)
        stalled = (since >= _STALL) & (least > _DIVERGING * atol)
        period = x[-1] + dx[-1]
        diverged = newton & ~done_newton & (
            (shot.residual > _DIVERGING * jnp.maximum(start, atol)) | stalled
            | (period * _PERIOD_SPAN < x0[-1]) | (period > _PERIOD_SPAN * x0[-1]))
        z0 = shooting.state(x, fixed_values)
        new_ks = shorter_period(shot.states, z0, shooting.flow.vector_field(0.0, z0, args),
                                tries)
        ks = jnp.where(done_newton, new_ks, ks)
        # A trial at T / k is kept when it closes as well as the orbit at T.
        close = jnp.maximum(10.0 * kept.residual,
                            tol * (1.0 + jnp.max(jnp.abs(kept.states[0]))))
        trial_ok = (phase == 1) & finite & shot.integrated & (shot.residual <= close)
        # converged: the iterate plus its last step, with the iterate's states
        shot = eqx.tree_at(lambda s: (s.x, s.num_steps, s.converged, s.diverged), shot,
                           (jnp.where(done_newton, x + dx, x), n, done_newton | trial_ok,
                            diverged))
        take = newton | trial_ok
        kept = jax.tree.map(lambda a, b: jnp.where(take, a, b), shot, kept)
        exact = jnp.where(take, kind == 2, exact)
        i = jnp.where(done_newton, 0, jnp.where(phase == 1, i + 1, i))
        more = (i < tries) & (ks[jnp.minimum(i, tries - 1)] > 1)
        next_phase = jnp.where(
            newton, jnp.where(done_newton, jnp.where(more, 1, 2),
                              jnp.where(finite & shot.integrated & ~diverged, 0, 2)),
            jnp.where(trial_ok | ~more, 2, 1))
        base = jnp.where(done_newton, x, kept.x)
        trial = base.at[-1].divide(ks[jnp.minimum(i, tries - 1)])
        x = jnp.where(newton & ~done_newton, x + dx, jnp.where(next_phase == 1, trial, x))
        if chord:  # a new Newton matrix after a poor contraction, coarse when far
            poor = (kind == 0) & (size > _CONTRACTION * last)
            kind = jnp.where(poor, jnp.where(size > _FAR, 1, 2), 0)
        return (x, n + (newton & ~done_newton), next_phase, ks, i, kept, kind, lu, size,
                exact, start, least, since)

    *_, kept, _, _, _, exact, _, _, _ = jax.lax.while_loop(cond, body, init)
    if chord:
        def own(shot):
            z0 = shooting.state(shot.x, fixed_values)
            return eqx.tree_at(lambda s: s.monodromy, shot,
                               monodromy(shooting.flow, z0, shot.x[-1], args))
        kept = jax.lax.cond(exact, lambda s: s, own, kept)
    return kept


class Floquet(eqx.Module):
    """The Floquet multipliers of a periodic orbit, classified (`floquet`).

    **Fields:** `multipliers` (all, by modulus, descending), `nontrivial` (without
    the trivial one(s), likewise), `trivial_error` (distance from 1 of the
    multiplier nearest 1: the accuracy check), `real_unstable`, `complex_unstable`,
    `negative_unstable` (non-trivial multipliers not inside the unit circle: real,
    complex, real and negative), `stable` (every non-trivial multiplier inside; False
    when any multiplier is not finite).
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
    """Classify the eigenvalues of `monodromy_matrix`: the `num_trivial` nearest 1 are
    trivial; another is inside when `|m| < 1 - tol`, real when `|Im m| <= tol
    max(|m|, 1)`."""
    mult = jnp.linalg.eigvals(monodromy_matrix)
    mult = mult[jnp.argsort(-jnp.abs(mult))]
    near = jnp.argsort(jnp.abs(mult - 1.0))
    rest = mult[jnp.sort(near[num_trivial:])]
    modulus = jnp.abs(rest)
    out = modulus >= 1.0 - tol
    real = jnp.abs(rest.imag) <= tol * jnp.maximum(modulus, 1.0)
    return Floquet(
        multipliers=mult, nontrivial=rest, trivial_error=jnp.abs(mult[near[0]] - 1.0),
        real_unstable=jnp.sum(out & real), complex_unstable=jnp.sum(out & ~real),
        negative_unstable=jnp.sum(out & real & (rest.real < 0)),
        stable=~jnp.any(out) & jnp.all(jnp.isfinite(mult)),
    )


def monodromy(flow: Flow, z0, period, args):
    """`M = d phi_T / d z0` (`Flow.linearised`), NaN where the integration failed."""
    _, phi, result = flow.linearised(z0, period, args)
    return _failed_nan(phi[:, :-1], result)


@eqx.filter_jit
def floquet_at(shooting: Shooting, x, fixed_values, args, *, tol: float,
               num_trivial: int = 1) -> Floquet:
    """`floquet` of the monodromy at the unknowns `x`: the one monodromy program."""
    z0 = shooting.state(x, fixed_values)
    return floquet(monodromy(shooting.flow, z0, x[-1], args), tol=tol,
                   num_trivial=num_trivial)
