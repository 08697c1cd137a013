"""Linear stability against flow speed: eigenvalue sweeps and the stability map.

The seed's gyroscopic conservative model (DESIGN.md section 3) loses stability by
divergence (a real pair through zero where `Ks - V^2 Kf` is singular: exact speeds
from `LinearModel.divergence_speeds`; past a second one gyroscopic coupling may
restabilise the plate) or by coupled-mode flutter (two imaginary pairs collide, a
Krein collision). Other changes of the unstable counts are bracketed by bisection
(every bracket at once) and finished by Newton on their defining system.
"""

import math
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _program_store
from .._models.linear import LinearModel
from .._models.system import AbstractSystem
from .._solution import ONSET_KINDS, RESULTS, event_name, result_name
from .._thresholds import GROWTH_TOL, IMAG_TOL
from .._validation import check_count, check_finite, check_nonnegative, is_concrete
from .eigencounts import onset_kind, transition_kind, unstable_counts


@_program_store.stored
def _sweep(system: AbstractSystem, speeds, states, vectors: bool):
    # The spectrum of `AbstractSystem.eigenvalues` / `eigenpairs` without their
    # traced check of the speed: `eigenvalue_sweep` checks its (host) speeds first.
    def one(speed, state):
        gamma = jax.lax.stop_gradient(system.linearisation(speed, state))
        if vectors:
            lam, vec = jnp.linalg.eig(gamma)
            return system.time_scale * lam, vec
        return system.time_scale * jnp.linalg.eigvals(gamma)

    return jax.vmap(one)(speeds, states)


@_program_store.stored
def _linearisations(system: AbstractSystem, speeds, states):
    return jax.vmap(system.linearisation)(speeds, states)


def second_order(model) -> bool:
    """True for a concrete `LinearModel` with no velocity term (`C = 0`, `Cv = 0`),
    whose spectrum is that of an `n x n` matrix (`spectrum`)."""
    return (is_concrete(model) and not np.asarray(model.damping).any()
            and not np.asarray(model.speed_damping).any())


def spectrum(system: AbstractSystem, speed, second_order: bool, blocks=None):
    """Eigenvalues (1/s) of `Gamma(V)` about the flat state, traced. With
    `second_order` (`Ch(V) = 0`) they are `+-sqrt(-mu)`, `mu` those of `Mh^-1 Kh(V)`.
    `blocks` (`coupled_blocks`): sets of modes solved apart, concatenated in order."""
    m_inv, k, c = jax.lax.stop_gradient(
        (system.mass_inv, system.stiffness(speed), system.damping(speed)))
    lam = []
    for idx in blocks or (tuple(range(system.size)),):
        at = np.ix_(idx, idx)
        mk, mc = m_inv[at] @ k[at], m_inv[at] @ c[at]
        if second_order:
            root = jnp.sqrt(-jnp.linalg.eigvals(mk))
            lam += [root, -root]
        else:
            lam.append(jnp.linalg.eigvals(jnp.block(
                [[jnp.zeros_like(mk), jnp.eye(len(idx), dtype=mk.dtype)], [-mk, -mc]])))
    return system.time_scale * jnp.concatenate(lam)


def coupled_blocks(model) -> tuple[tuple[int, ...], ...]:
    """The modes of a concrete `LinearModel` in sets that no matrix couples (exact
    zeros: e.g. the spanwise parities of a symmetric plate in symmetric flow), as
    sorted index tuples ordered by their first mode: each set's spectrum is its own."""
    reach = np.eye(model.size, dtype=bool)
    for m in (model.mass, model.damping, model.stiffness, model.speed_damping,
              model.speed_stiffness):
        reach |= np.asarray(m) != 0
    while True:
        more = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
        if np.array_equal(more, reach):
            break
        reach = more
    return tuple(sorted({tuple(np.flatnonzero(row).tolist()) for row in reach}))


@_program_store.stored(compiler_options=_program_store.QUICK_COMPILE)
def _gyroscopic_spectra(system: AbstractSystem, speeds, blocks):
    """Eigenvalues (1/s) of an undamped gyroscopic system (`Ch(V)` skew) where
    `Kh(V)` is positive definite, by a symmetric solve: with `Mh = Lm Lm^T`,
    `Kh = Lk Lk^T` the `2n` eigenvalues are those of the real skew matrix
    `S = [[Lm^-1 Ch Lm^-T, Lm^-1 Lk], [-Lk^T Lm^-T, 0]]`, `+-i sigma` with `sigma^2`
    the (doubled) eigenvalues of the symmetric `S^T S`; block by block (`spectrum`)."""
    solve = jax.scipy.linalg.solve_triangular

    def one(v):
        lam = []
        for idx in blocks:
            at = np.ix_(idx, idx)
            lm = jnp.linalg.cholesky(system.mass()[at])
            c = solve(lm, solve(lm, system.damping(v)[at], lower=True).T, lower=True).T
            b = solve(lm, jnp.linalg.cholesky(system.stiffness(v)[at]), lower=True)
            skew = jnp.block([[c, b], [-b.T, jnp.zeros_like(b)]])
            sigma = jnp.sqrt(jnp.maximum(jnp.linalg.eigvalsh(skew.T @ skew)[1::2], 0.0))
            lam += [1j * sigma, -1j * sigma]
        return system.time_scale * jnp.concatenate(lam)

    return jax.vmap(one)(jax.lax.stop_gradient(speeds))


@_program_store.stored(compiler_options=_program_store.QUICK_COMPILE)
def _spectra(system: AbstractSystem, speeds, omega, second_order: bool, blocks=None):
    """Eigenvalues and unstable counts at each speed (the stability map's samples)."""
    def one(v):
        eigs = spectrum(system, v, second_order, blocks)
        return eigs, jnp.stack(unstable_counts(eigs, omega))

    return jax.vmap(one)(speeds)


@_program_store.stored(compiler_options=_program_store.QUICK_COMPILE)
def _bisection(system: AbstractSystem, lo, hi, c_lo, c_hi, tol, omega, second_order: bool,
               blocks, steps: int):
    """Bisection of every bracket `(lo, hi)` of counts `c_lo != c_hi` (rows of
    `(real, complex)`) at once, in one loop: a bracket moves the end whose count its
    midpoint shares, and stops where it is no wider than `tol` relative or its
    midpoint shows a third count. Returns each step's midpoints `(steps, B)` (NaN
    once a bracket has stopped), their counts and eigenvalues (`_spectra`'s): the
    trail `_locate` follows."""
    def one(v):
        eigs = spectrum(system, v, second_order, blocks)
        return eigs, jnp.stack(unstable_counts(eigs, omega))

    def wide(lo, hi):
        return hi - lo > tol * jnp.maximum(jnp.abs(hi), 1e-300)

    size = 2 * system.size
    trail = (jnp.full((steps,) + lo.shape, jnp.nan, lo.dtype),
             jnp.zeros((steps,) + c_lo.shape, c_lo.dtype),
             jnp.zeros((steps, lo.size, size), jnp.result_type(lo.dtype, jnp.complex64)))

    def body(state):
        k, lo, hi, c_lo, c_hi, live, (mids, counts, eigs) = state
        mid = 0.5 * (lo + hi)
        e, c = jax.vmap(one)(mid)
        as_lo, as_hi = jnp.all(c == c_lo, axis=1), jnp.all(c == c_hi, axis=1)
        trail = (mids.at[k].set(jnp.where(live, mid, jnp.nan)), counts.at[k].set(c),
                 eigs.at[k].set(e))
        lo, c_lo = jnp.where(live & as_lo, mid, lo), jnp.where((live & as_lo)[:, None], c, c_lo)
        hi, c_hi = jnp.where(live & as_hi, mid, hi), jnp.where((live & as_hi)[:, None], c, c_hi)
        return k + 1, lo, hi, c_lo, c_hi, live & (as_lo | as_hi) & wide(lo, hi), trail

    state = (0, lo, hi, c_lo, c_hi, wide(lo, hi), trail)
    return jax.lax.while_loop(lambda s: (s[0] < steps) & jnp.any(s[5]), body, state)[-1]


def eigenvalue_sweep(model, speeds, *, states=None, vectors: bool = False):
    """Eigenvalues (1/s) of the linearisation at each speed: the one eigen sweep.

    **Arguments:**

    - `model`: a `LinearModel` or any `AbstractSystem` (e.g. a `ReducedModel`).
    - `speeds`: 1-D array of flow speeds, m/s.
    - `states`: optional nondimensional states `(S, 2n)` of the system to linearise
      about, one per speed (default: the flat state, `Gamma(V)`).
    - `vectors`: also return the eigenvectors.

    **Returns:** complex array `(S, 2n)`; with `vectors`, also `(S, 2n, 2n)`
    eigenvectors (columns, nondimensional state).
    """
    system = model.system() if isinstance(model, LinearModel) else model
    if not isinstance(system, AbstractSystem):
        raise ValueError(
            f"`model` must be a LinearModel or a jaxplate system, got {type(model).__name__}."
        )
    speeds = np.asarray(speeds, dtype=float)
    if speeds.ndim != 1 or speeds.size == 0:
        raise ValueError("`speeds` must be a non-empty 1-D array of flow speeds (m/s).")
    check_finite("speeds", speeds)
    if states is not None:
        states = np.asarray(states)  # a host copy: `jnp.asarray` would be a program
        if states.shape != (speeds.size, 2 * system.size):
            raise ValueError(
                f"`states` must have shape ({speeds.size}, {2 * system.size}) (one state "
                f"per speed), got {states.shape}."
            )
    if jnp.finfo(system.mass_inv.dtype).bits < 64:
        # Float32 eigenvalues near collisions err by ~sqrt(eps) |Gamma|, far above
        # GROWTH_TOL: the float32 matrices are solved in float64 on the host instead.
        dtype = system.mass_inv.dtype
        gammas = np.asarray(_linearisations(system, speeds.astype(dtype), states),
                            dtype=np.float64)
        scale = float(system.time_scale)
        if vectors:
            lam, vec = np.linalg.eig(gammas)
            return scale * lam, vec
        return scale * np.linalg.eigvals(gammas)
    return _chunked(lambda v, s: _sweep(system, v, s, vectors), _widths(speeds.size),
                    speeds, states)


# Speeds per call of a compiled sweep: large chunks for long sweeps, small ones for
# the rest (the refinement's few speeds, bisection's one).
_CHUNK = 16
_SMALL_CHUNK = 4


def _widths(size: int, singles: bool = False) -> list[int]:
    """Chunk widths covering `size` speeds: `_CHUNK`s while more than two small
    chunks remain, then `_SMALL_CHUNK`s; with `singles`, fewer than `_SMALL_CHUNK`
    left over go one by one (a bisection step of one bracket solves one spectrum)."""
    widths = []
    while size - sum(widths) > 2 * _SMALL_CHUNK:
        widths.append(_CHUNK)
    while sum(widths) < size:
        rest = size - sum(widths)
        widths += [1] * rest if singles and rest < _SMALL_CHUNK else [_SMALL_CHUNK]
    return widths


def _chunked(program, widths, *arrays):
    """`program` of the `arrays` (one row per speed; None passes through) in chunks
    of `widths`, the last padded by repeating its last row (each speed's result is
    the same whatever the batch): few compiled shapes, not one per batch size."""
    size = arrays[0].shape[0]
    pad = sum(widths) - size
    arrays = [None if a is None else np.concatenate([a, np.repeat(a[-1:], pad, axis=0)])
              for a in arrays]
    starts = np.cumsum([0, *widths[:-1]]).tolist()
    outs = [program(*(None if a is None else a[i:i + w] for a in arrays))
            for i, w in zip(starts, widths)]
    return jax.tree.map(lambda *o: np.concatenate([np.asarray(x) for x in o])[:size], *outs)


class StabilityInterval(eqx.Module):
    """A speed interval (m/s) with a constant number of unstable eigenvalues.

    `finite` is False when the sweep met NaN or infinite eigenvalues in the interval:
    its counts are then unknown, and it is not `stable`.
    """

    v_from: float
    v_to: float
    real_unstable: int = eqx.field(static=True)
    complex_unstable: int = eqx.field(static=True)
    finite: bool = eqx.field(static=True, default=True)

    @property
    def stable(self) -> bool:
        return self.finite and self.real_unstable == 0 and self.complex_unstable == 0

    def to_dict(self) -> dict:
        return {"v_from": float(self.v_from), "v_to": float(self.v_to),
                "real_unstable": self.real_unstable, "complex_unstable": self.complex_unstable,
                "finite": self.finite}


class Transition(eqx.Module):
    """A change of the unstable counts at `speed` (m/s).

    `kind` is its `EVENTS` name (`"divergence"`, `"coupled_mode_flutter"`, `"hopf"`,
    ..., each described there). `frequency` (rad/s): the pair's for flutter and Hopf
    kinds and their ends, else 0.
    """

    speed: float
    kind: str = eqx.field(static=True)
    before: tuple[int, int] = eqx.field(static=True)
    after: tuple[int, int] = eqx.field(static=True)
    frequency: float = 0.0

    def __check_init__(self):
        event_name(self.kind)

    def to_dict(self) -> dict:
        return {
            "speed": float(self.speed),
            "kind": self.kind,
            "before": {"real_unstable": self.before[0], "complex_unstable": self.before[1]},
            "after": {"real_unstable": self.after[0], "complex_unstable": self.after[1]},
            "frequency_hz": float(self.frequency) / (2 * math.pi),
        }


class StabilityMap(eqx.Module):
    """Result of `stability_map`: intervals, transitions and the sweep behind them.

    **Fields:** `intervals` (list of `StabilityInterval`, covering the speed range),
    `transitions` (list of `Transition`, ascending), `divergence_speeds` (all exact
    divergence speeds in the range, m/s), `speeds` and `eigenvalues` (the sweep grid,
    for V-f / V-g plots), `rtol` (relative width to which transitions found by
    bisection are located), `result` (`RESULTS.successful`, or `nonfinite` when
    the sweep met NaN or infinite eigenvalues: the map is then not to be trusted;
    see `StabilityInterval.finite`).
    """

    intervals: list
    transitions: list
    divergence_speeds: list
    speeds: np.ndarray
    eigenvalues: np.ndarray
    rtol: float
    result: RESULTS

    @property
    def flutter_speed(self) -> float | None:
        """First oscillatory onset (coupled-mode flutter or Hopf), m/s, or None."""
        return next((t.speed for t in self.transitions if t.kind in ONSET_KINDS), None)

    @property
    def first_instability(self) -> Transition | None:
        """The first transition out of stability, or None if stable throughout."""
        return self.transitions[0] if self.transitions else None

    def to_dict(self) -> dict:
        """Plain-Python form for JSON."""
        return {
            "stability_map": [i.to_dict() for i in self.intervals],
            "transitions": [t.to_dict() for t in self.transitions],
            "bisection_rtol": self.rtol,
            "result": result_name(self.result),
        }


def stability_map(
    model: LinearModel,
    v_max: float | None = None,
    *,
    v_min: float = 0.0,
    num: int = 201,
    rtol: float = 1e-10,
) -> StabilityMap:
    """Every stability interval of `model` on `[v_min, v_max]`, transitions located.

    The range is sampled at `num` speeds. Divergence speeds are exact (symmetric
    eigenproblem); every other change of the unstable counts is bisected (all
    together) to 1e-4 and finished by Newton on its defining system, or bisected on
    to `rtol` where it has none or Newton leaves the bracket. The sampling is then
    refined until no two eigenvalues can meet inside an interval or the interval
    is narrower than 1e-7 of the range, so transitions closer together than the
    sampling step are found. The stored sweep (`speeds`, `eigenvalues`) is the
    `num` samples, for plots; a warning says when the range is far wider than the
    phenomena in it.

    **Arguments:**

    - `model`: a `LinearModel` (in vacuo it is stable at every speed).
    - `v_max`: top of the range, m/s; default twice the first divergence speed (or
      1000 m/s if there is none).
    - `v_min`: bottom of the range, m/s (default 0).
    - `num`: samples of the sweep (default 201).
    - `rtol`: relative location accuracy of bisected transitions (default 1e-10;
      from 1e-4 up, no Newton).

    **Returns:** a `StabilityMap`.

    **Raises:** `ValueError` for a negative, non-finite or empty speed range, or
    `num < 2`.
    """
    if model.conservative:
        vdiv_all = np.asarray(model.divergence_speeds())
        vdiv_all = vdiv_all[np.isfinite(vdiv_all)]
    else:  # no symmetric divergence problem: every transition is bisected
        vdiv_all = np.zeros(0)
    damped = model.damped
    if v_max is None:
        v_max = 2.0 * float(vdiv_all[0]) if vdiv_all.size else 1000.0
    check_nonnegative("v_min", v_min, "m/s")
    check_nonnegative("v_max", v_max, "m/s")
    v_min, v_max = float(v_min), float(v_max)
    if not v_max > v_min:
        raise ValueError(
            f"`v_max` ({v_max} m/s) must exceed `v_min` ({v_min} m/s): give a speed "
            "range with v_min < v_max."
        )
    num = check_count("num", num, "speeds in the sweep")
    if num < 2:
        raise ValueError("`num` must be at least 2 sweep samples.")
    if not 0 < rtol < 1e-2:
        raise ValueError(f"`rtol` must lie in (0, 1e-2), got {rtol}.")
    system = model.system()  # built once: every sweep below reuses it
    omega = float(system.time_scale)  # the model's reference frequency
    # Float32 spectra are solved on the host in float64 (`eigenvalue_sweep`).
    compiled = jnp.finfo(system.mass_inv.dtype).bits >= 64
    structure = second_order(model)
    omega_arr = np.asarray(omega)
    # Uncoupled sets of modes are solved apart; `labels`: each eigenvalue's set.
    blocks = coupled_blocks(model) if compiled else (tuple(range(model.size)),)
    labels = np.concatenate([np.full(2 * len(b), k) for k, b in enumerate(blocks)])

    def counts_at(speeds, widths=None):
        # The grid in one call; the refinement's and bisection's batches in chunks.
        if not compiled:
            eigs = eigenvalue_sweep(system, speeds)
            return [unstable_counts(e, omega) for e in eigs], eigs
        eigs, counts = _chunked(lambda v: _spectra(system, v, omega_arr, structure, blocks),
                                widths or _widths(speeds.size, singles=True), speeds)
        return [tuple(c) for c in counts.tolist()], eigs

    def advance(brackets, tol):
        # Bisection's trail of every bracket: one step (`counts_at`) on the host
        # path, all steps in one `_bisection` call on the compiled one.
        if not compiled:
            mids = [0.5 * (lo + hi) for lo, hi, _, _ in brackets]
            return [[step] for step in zip(mids, *counts_at(np.asarray(mids)))]
        lo, hi, c_lo, c_hi = (np.asarray(x) for x in zip(*brackets))
        # Steps to `tol` of the widest, at most 64 (`bisect` goes on if more are
        # needed), in a few sizes; the batch padded to a power of two.
        with np.errstate(over="ignore", divide="ignore"):  # a bracket from 0: inf
            need = min(64.0, float(np.log2(np.max(
                (hi - lo) / (tol * np.maximum(np.abs(lo), 1e-300))))))
        steps = min(64, max(8, 1 << int(max(need, 1.0) + 1).bit_length()))
        pad = (1 << (len(brackets) - 1).bit_length()) - len(brackets)
        padded = [np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]) for x in (lo, hi)]
        counts = [np.concatenate([c, np.repeat(c[-1:], pad, axis=0)]).astype(np.int64)
                  for c in (c_lo, c_hi)]
        mids, counts, eigs = (np.asarray(x) for x in _bisection(
            system, *padded, *counts, np.asarray(tol), omega_arr, structure, blocks, steps))
        return [[(float(mids[k, i]), tuple(counts[k, i].tolist()), eigs[k, i])
                 for k in range(steps) if not math.isnan(mids[k, i])]
                for i in range(len(brackets))]

    speeds = np.linspace(v_min, v_max, num)
    # A conservative model is stable below its first divergence speed (its energy
    # is positive definite there, DESIGN.md section 3): no change hides there, and
    # an undamped one's spectrum there comes from a symmetric solve.
    stable_below = (float(vdiv_all[0]) if vdiv_all.size else math.inf) if model.conservative \
        else -math.inf
    gyroscopic = int(np.sum(speeds < stable_below * (1 - 1e-6))) if (
        compiled and not damped and model.fluid is not None) else 0
    counts, eigs = [(0, 0)] * gyroscopic, np.zeros((0, 2 * system.size), complex)
    if gyroscopic:
        eigs = np.asarray(_gyroscopic_spectra(system, speeds[:gyroscopic], blocks))
    if gyroscopic < num:
        more_counts, more = counts_at(speeds[gyroscopic:], [num - gyroscopic])
        counts, eigs = counts + more_counts, np.concatenate([eigs, more])
    vdiv = [float(v) for v in vdiv_all if v_min < v < v_max]

    # Samples: the grid (less any speed between the two sides of a divergence
    # speed, whose change is that speed's) plus both sides of every divergence speed.
    eps = 1e-7
    samples = {v: (c, e) for v, c, e in zip(speeds.tolist(), counts, eigs)
               if not any(abs(v - d) <= eps * d for d in vdiv)}
    if vdiv:
        sides = np.concatenate([[v * (1 - eps), v * (1 + eps)] for v in vdiv])
        side_counts, side_eigs = counts_at(sides)
        samples.update(zip(sides.tolist(), zip(side_counts, side_eigs)))
    div_pairs = {(v * (1 - eps), v * (1 + eps)): v for v in vdiv}
    min_width = _REFINE_RTOL * (v_max - v_min)
    # Newton in float64 only: a float32 solve cannot reach `rtol`.
    finish = None if model.fluid is None or not compiled else (
        lambda brackets: _newton_finish(model, brackets, samples, omega))

    def neighbours():
        """Consecutive samples, as brackets `(v0, v1, c0, c1)`."""
        v = sorted(samples)
        return [(v0, v1, samples[v0][0], samples[v1][0]) for v0, v1 in zip(v[:-1], v[1:])]

    transitions, found = [], []
    for v0, v1, c0, c1 in neighbours():
        if c0 != c1 and (v0, v1) in div_pairs:
            kind = transition_kind(c0, c1, True, damped, model.conservative)
            transitions.append(Transition(div_pairs[v0, v1], kind, c0, c1))
    # Locate every change, then refine the intervals with equal counts at both ends
    # (bisection's discarded halves included) and locate the changes found there.
    # Changes are located first, so that the refinement knows their collisions.
    located, collisions, checked = set(div_pairs), [], set()
    while True:
        more, finals = _locate([b for b in neighbours() if b[2] != b[3] and b[:2] not in located],
                               rtol, omega, advance, samples, finish)
        found += more
        located.update(finals)
        collisions += [(v, 1j * w / omega) for v, c0, c1, w in more
                       if c0[0] == c1[0] and c0[1] != c1[1] and not damped]
        new = [(v0, v1) for v0, v1, c0, c1 in neighbours()
               if (v0, v1) not in checked and v1 > stable_below and c0 == c1]
        if not new:
            break
        _refine(samples, div_pairs, counts_at, omega, min_width, new, collisions,
                model.conservative, labels)
        checked.update(b[:2] for b in neighbours())
    for speed, c0, c1, frequency in found:
        kind = transition_kind(c0, c1, False, damped, model.conservative)
        if kind not in _OSCILLATORY:
            frequency = 0.0
        transitions.append(Transition(speed, kind, c0, c1, frequency))
    transitions.sort(key=lambda t: t.speed)
    first_change = next((v1 for _, v1, c0, c1 in neighbours() if c0 != c1), None)
    # The first change within the first step and 1 % of the range: plots miss it.
    if (first_change is not None and first_change < v_min + (speeds[1] - speeds[0])
            and first_change - v_min < 0.01 * (v_max - v_min)):
        warnings.warn(
            f"the first change of stability (near {first_change:.4g} m/s) lies within the "
            f"first sampling step ({speeds[1] - speeds[0]:.4g} m/s) of the range "
            f"[{v_min:g}, {v_max:g}] m/s: transitions are still located (the sampling is "
            "refined), but the stored sweep does not resolve them for plots. Narrow the "
            "range (`v_max`) or raise `num`.",
            stacklevel=2,
        )

    # Intervals holding a non-finite spectrum are marked (counts take NaN as stable).
    at = list(samples)
    bad = np.array(at)[~np.isfinite(np.stack([samples[v][1] for v in at])).all(axis=1)]
    edges = [v_min, *(t.speed for t in transitions), v_max]
    counts = [samples[min(samples)][0], *(t.after for t in transitions)]
    intervals = [StabilityInterval(v0, v1, *c, finite=not np.any((bad >= v0) & (bad <= v1)))
                 for v0, v1, c in zip(edges[:-1], edges[1:], counts)]
    result = RESULTS.successful if bad.size == 0 else RESULTS.nonfinite
    return StabilityMap(intervals, transitions, vdiv, speeds, eigs, rtol, result)


# Sampling is refined until every interval is resolved (`_resolved`) or narrower
# than this fraction of the range; transitions are then bisected to `rtol`.
_REFINE_RTOL = 1e-7
_MAX_LEVELS = 40
# Distance (in omega_11) below which two eigenvalues are one degenerate eigenvalue.
_DEGENERATE = 1e-4
# An interval is resolved when no two eigenvalues move across it by more than this
# fraction of their distance (`_resolved`).
_MOTION_FRACTION = 0.5


def assignment(cost):
    """Row/column pairs minimising the total `cost` (rectangular allowed), as
    `scipy.optimize.linear_sum_assignment` returns them (rows ascending; of tied
    pairings either may come back), without importing scipy.optimize (slow).

    The Hungarian method with shortest augmenting paths and dual potentials (Kuhn
    1955; Jonker & Volgenant 1987), O(n^2 m), in plain Python: the matrices are a
    few modes across.

    **Raises:** `ValueError` if `cost` is not a finite 2-D array.
    """
    c = np.asarray(cost, dtype=float)
    if c.ndim != 2 or not np.all(np.isfinite(c)):
        raise ValueError(f"`cost` must be a finite 2-D array, got shape {c.shape}.")
    if c.shape[0] > c.shape[1]:
        cols, rows = assignment(c.T)
        order = np.argsort(rows)
        return rows[order], cols[order]
    n, m = c.shape
    if n == 0:  # nothing to pair (an empty spectrum: a non-finite sample)
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    nearest = c.argmin(axis=1)
    if np.unique(nearest).size == n:
        # Every row's cheapest column is its own: no assignment costs less than the
        # sum of the row minima (the usual case between neighbouring samples).
        return np.arange(n), nearest
    rows_of = c.tolist()  # plain floats: the matrices are small, NumPy's per-call cost is not
    inf = float("inf")
    u, v = [0.0] * (n + 1), [0.0] * (m + 1)  # dual potentials of rows and columns
    owner = [0] * (m + 1)  # row (1-based) on column j; column 0: the row being added
    way = [0] * (m + 1)  # previous column on the shortest path
    for i in range(1, n + 1):
        owner[0], j0 = i, 0
        slack = [inf] * (m + 1)
        used = [False] * (m + 1)
        while True:
            used[j0] = True
            i0 = owner[j0]
            row, ui = rows_of[i0 - 1], u[i0]
            delta, j1 = inf, 0
            for j in range(1, m + 1):
                if not used[j]:
                    reduced = row[j - 1] - ui - v[j]
                    if reduced < slack[j]:
                        slack[j], way[j] = reduced, j0
                    if slack[j] < delta:
                        delta, j1 = slack[j], j
            for j in range(m + 1):
                if used[j]:
                    u[owner[j]] += delta
                    v[j] -= delta
                else:
                    slack[j] -= delta
            j0 = j1
            if owner[j0] == 0:
                break
        while j0:  # augment along the path
            j1 = way[j0]
            owner[j0] = owner[j1]
            j0 = j1
    pairs = sorted((owner[j] - 1, j - 1) for j in range(1, m + 1) if owner[j])
    return (np.array([r for r, _ in pairs], dtype=int),
            np.array([k for _, k in pairs], dtype=int))


def _members(eigs, omega, labels) -> list:
    """`(members, their labels)` of each spectrum (row) of `eigs` `(S, 2n)`: the upper
    half-plane and real eigenvalues in omega_11, in order, and their `labels` `(2n,)`;
    the spectra with equal numbers of members in one indexing."""
    z = np.asarray(eigs) / omega
    keep = z.imag >= -IMAG_TOL
    count = keep.sum(axis=1)
    label = np.broadcast_to(labels, z.shape)
    out = [None] * z.shape[0]
    for c in np.unique(count):
        rows = np.flatnonzero(count == c)
        at = keep[rows]
        zs, ls = (x[rows][at].reshape(rows.size, c) for x in (z, label))
        for r, pair in zip(rows, zip(zs, ls)):
            out[r] = pair
    return out


def _all_finite(arrays) -> np.ndarray:
    """Whether each of `arrays` (1-D, of any lengths) is finite throughout, by one
    `isfinite` over them all."""
    if not arrays:
        return np.zeros(0, bool)
    bad = np.concatenate([[0], np.cumsum(~np.isfinite(np.concatenate(arrays)))])
    ends = np.cumsum([a.size for a in arrays])
    return bad[ends] == bad[ends - np.array([a.size for a in arrays])]


def _resolved(starts, ends, near_divergence, collision=None, conservative=False,
              labels=None) -> np.ndarray:
    """For each interval, True when the spectrum moves little across it: the same
    number of members (`_members`: `starts[k]`, `ends[k]`) at both ends, and no two
    of them move by more than `_MOTION_FRACTION` of their distance at either end,
    so that no two can collide in between (on paths that do not curve back).

    Members accounted for exactly are not checked: near a known divergence speed
    (`near_divergence[k]`) the one that reaches zero; next to a located collision
    (`collision[k]`, its point in omega_11, or NaN) the two nearest it; in a
    `conservative` model two real ones of opposite signs (they meet only at a
    divergence speed). `labels`: optional `(start_labels, end_labels)`, each
    member's set of uncoupled modes (`coupled_blocks`): members of different sets
    never meet, and each set must keep its number of members. Intervals with the
    same number of members are checked together as arrays."""
    out = np.zeros(len(starts), bool)
    groups: dict[tuple, list[int]] = {}
    finite = _all_finite(starts) & _all_finite(ends)
    for k, (m0, m1) in enumerate(zip(starts, ends)):
        # The labels' bytes as the key: equal for equal label sequences of a size.
        key = (m0.size, labels[0][k].tobytes() if labels is not None else b"")
        if m0.size != m1.size or (labels is not None and key[1] != labels[1][k].tobytes()):
            continue
        if not finite[k]:
            out[k] = True  # nothing to resolve; the map reports RESULTS.nonfinite
            continue
        groups.setdefault(key, []).append(k)
    for (n, _), ks in groups.items():
        label = labels[0][ks[0]] if labels is not None else np.zeros(n, int)
        same = np.equal.outer(label, label)
        if n == 0:  # nothing moves
            out[ks] = True
            continue
        a = np.stack([starts[k] for k in ks])  # (K, n)
        b_all = np.stack([ends[k] for k in ks])
        cost = np.where(same, np.abs(a[:, :, None] - b_all[:, None, :]), 1e30)  # (K, n, n)
        cols = cost.argmin(axis=2)
        # Where every member's nearest partner is its own, that pairing is the
        # optimal assignment (`assignment`'s fast path); elsewhere ask it.
        paired = np.sort(cols, axis=1)
        for i in np.flatnonzero(np.any(paired[:, 1:] == paired[:, :-1], axis=1)):
            cols[i] = assignment(cost[i])[1]  # rows come back ascending: 0 ... n-1
        b = np.take_along_axis(b_all, cols, axis=1)
        motion = np.take_along_axis(cost, cols[:, :, None], axis=2)[:, :, 0]
        keep = np.ones(a.shape, bool)
        for i in np.flatnonzero(np.asarray(near_divergence)[ks]):
            off = (np.abs(a[i].imag) > IMAG_TOL) & (np.abs(b[i].imag) > IMAG_TOL)
            keep[i] = off
            if np.any(off):  # the member nearest zero: the one that diverges
                keep[i, np.flatnonzero(off)[np.argmin(np.abs(a[i][off]))]] = False
        if collision is not None:
            point = np.asarray(collision)[ks]
            rows = np.flatnonzero(np.isfinite(point))
            nearest = np.argsort(np.abs(a[rows] - point[rows, None]), axis=1)[:, :2]
            keep[rows[:, None], nearest] = False
        # Two members moving along (nearly) straight paths can only meet if their
        # motions add up to their distance; a member meets its own conjugate (at a
        # divergence) only if it moves by its distance to the real axis.
        reach = motion[:, :, None] + motion[:, None, :]
        both = keep[:, :, None] & keep[:, None, :] & ~np.eye(n, dtype=bool) & same
        ok = np.ones(len(ks), bool)
        for z in (a, b):
            d = np.abs(z[:, :, None] - z[:, None, :])
            # Members degenerate at a sample (a symmetry, or a collision exactly
            # there) are seen by the counts at that sample.
            d[(d < _DEGENERATE) | ~both] = np.inf
            if conservative:
                real = np.abs(z.imag) <= IMAG_TOL
                d[real[:, :, None] & real[:, None, :]
                  & (z.real[:, :, None] * z.real[:, None, :] < 0)] = np.inf
            ok &= ~np.any(reach > _MOTION_FRACTION * d, axis=(1, 2))
            off_axis = keep & (np.abs(z.imag) > IMAG_TOL)
            ok &= ~np.any(off_axis & (motion > _MOTION_FRACTION * np.abs(z.imag)), axis=1)
        out[ks] = ok
    return out


def _refine(samples: dict, div_pairs: dict, counts_at, omega, min_width, todo,
            collisions, conservative, labels) -> None:
    """Add midpoints (one sweep per level) to every unresolved interval of `todo`
    (pairs of speeds in `samples`, speed -> `(counts, eigenvalues)`, extended in
    place) until all are `_resolved` or narrower than `min_width`. An interval
    within its own width of a divergence speed or of a located collision
    (`collisions`: `(speed, point in omega_11)`) skips the members meeting there;
    `labels`: each eigenvalue's set of uncoupled modes."""
    vdiv = np.array(sorted(div_pairs.values()))
    members = {}  # speed -> its spectrum's members and their labels, found once

    def members_at(speeds):
        """`_members` of each of `speeds`, the new ones together."""
        new = [v for v in dict.fromkeys(speeds) if v not in members]
        if new:
            members.update(zip(new, _members(np.stack([samples[v][1] for v in new]), omega,
                                             labels)))
        return [members[v] for v in speeds]

    for _ in range(_MAX_LEVELS):
        # Only the intervals made at the last level are checked again.
        check = [(v0, v1) for v0, v1 in todo if (v0, v1) not in div_pairs
                 and v1 - v0 > min_width]
        if not check:
            return
        lo, hi = np.array(check).reshape(-1, 2).T
        width = hi - lo
        near = np.any((vdiv >= (lo - width)[:, None]) & (vdiv <= (hi + width)[:, None]),
                      axis=1)
        point = np.full(len(check), np.nan, complex)
        for v, z in collisions:
            point[(v >= lo - width) & (v <= hi + width)] = z
        m0, m1 = (members_at(ends) for ends in zip(*check))
        resolved = _resolved([m for m, _ in m0], [m for m, _ in m1], near, point,
                             conservative, ([x for _, x in m0], [x for _, x in m1]))
        split = [interval for interval, ok in zip(check, resolved) if not ok]
        if not split:
            return
        new = [0.5 * (v0 + v1) for v0, v1 in split]
        counts, eigs = counts_at(np.asarray(new))
        samples.update(zip(new, zip(counts, eigs)))
        todo = [half for (v0, v1), m in zip(split, new) for half in ((v0, m), (m, v1))]


def _locate(brackets, rtol, omega, advance, samples, finish=None):
    """`(speed, before, after, frequency)` of the count change in every bracket
    `(lo, hi, c_lo, c_hi)` of neighbouring `samples`, and the final brackets
    `(lo, hi)`. All brackets are bisected together by `advance` (brackets, tol ->
    each one's trail of `(midpoint, counts, eigenvalues)`: `_bisection`'s steps, or
    one step), every midpoint added to `samples`; a midpoint with a third count
    splits its bracket in two. With `finish` (brackets -> a Newton-refined
    `(speed, frequency)` or None for each), bisection stops at `_NEWTON_RTOL` and
    only the brackets Newton does not solve are bisected on to `rtol`."""
    def wide(b, tol):
        return b[1] - b[0] > tol * max(abs(b[1]), 1e-300)

    def bisect(active, tol):
        done = []
        while active:
            todo = [b for b in active if wide(b, tol)]
            done += [b for b in active if not wide(b, tol)]
            if not todo:
                break
            active = []
            for (lo, hi, c_lo, c_hi), trail in zip(todo, advance(todo, tol)):
                for mid, c_mid, eigs in trail:
                    samples[mid] = c_mid, eigs
                    if c_mid != c_lo and c_mid != c_hi:  # a third count: two brackets
                        active += [(lo, mid, c_lo, c_mid), (mid, hi, c_mid, c_hi)]
                        break
                    lo, c_lo, hi, c_hi = ((mid, c_mid, hi, c_hi) if c_mid == c_lo
                                          else (lo, c_lo, mid, c_mid))
                else:
                    active.append((lo, hi, c_lo, c_hi))
        return done

    coarse = max(rtol, _NEWTON_RTOL) if finish is not None else rtol
    final = bisect(list(brackets), coarse)
    solved = finish(final) if final and coarse > rtol else [None] * len(final)
    final = ([(b, s) for b, s in zip(final, solved) if s is not None]
             + [(b, None) for b in bisect([b for b, s in zip(final, solved) if s is None], rtol)])
    found = []
    for bracket, newton in final:
        if newton is None:
            newton = 0.5 * (bracket[0] + bracket[1]), _frequency(bracket, samples, omega)
        found.append((float(newton[0]), *bracket[2:], float(newton[1])))
    return found, [(lo, hi) for (lo, hi, _, _), _ in final]


def _frequency(bracket, samples, omega) -> float:
    """|Im| (rad/s) of the least unstable eigenvalue above the threshold on the side
    of `bracket` `(lo, hi, c_lo, c_hi)` with more complex unstable ones."""
    lo, hi, c_lo, c_hi = bracket
    eigs = samples[hi if c_hi[1] > c_lo[1] else lo][1]
    growth = np.where(eigs.real > GROWTH_TOL * omega, eigs.real, np.inf)
    return float(abs(eigs[np.argmin(growth)].imag))


def _newton_finish(model, brackets, samples, omega):
    """Newton-refined `(speed, frequency)` of the oscillatory change in each bracket
    (from its middle and `_frequency`), or None where there is no defining system,
    Newton does not converge, or its root lies outside the bracket."""
    from .critical import solve_critical_points  # critical.py builds on this module

    damped, conservative = model.damped, model.conservative
    defining = onset_kind(damped, conservative)
    starts = {}
    for k, (lo, hi, c_lo, c_hi) in enumerate(brackets):
        if transition_kind(c_lo, c_hi, False, damped, conservative) in _OSCILLATORY:
            w = _frequency(brackets[k], samples, omega)
            if w > 0 and math.isfinite(w):
                starts[k] = (0.5 * (lo + hi), w)
    out = [None] * len(brackets)
    if not starts:
        return out
    points = solve_critical_points(model, defining, [v for v, _ in starts.values()],
                                   [w for _, w in starts.values()], verify=True)
    for k, p in zip(starts, points):
        v, lo, hi = float(p.speed), brackets[k][0], brackets[k][1]
        if bool(p.converged) and lo <= v <= hi:
            out[k] = v, float(p.frequency)
    return out


# Relative width to which transitions with a defining system are bisected before
# Newton finishes them (`_locate`).
_NEWTON_RTOL = 1e-4
# Transition kinds of a complex pair: their frequency is kept and Newton refines them.
_OSCILLATORY = ONSET_KINDS + ("flutter_end", "hopf_end")
