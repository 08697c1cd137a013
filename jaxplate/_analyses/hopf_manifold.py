"""The nonlinear mode of a Hopf point: an invariant manifold over the critical pair
and every pair near-resonant with it, by the parametrisation method, unfolded in the
flow parameter, to any odd order (`DESIGN.md`, section 11).

At a Hopf point of `z' = F(z, mu) = A(mu) z + N(z)` the masters are the critical
eigenvalue `i omega` of `A0 = A(0)`, every eigenvalue near it (the coalescence
partner) or near its odd harmonics, and their conjugates, in an orthonormal Schur
basis `V` (`A0 V = V T`) with the rows `U^H` of the spectral projector. Then

    z = W(p, mu) = V p + sum W_mc p^m mu^c,   p' = R(p, mu) = T p + sum R_mc p^m mu^c,

to weighted degree `|m| + 2 c <= order`. The invariance equation `DW R = F(W, mu)` at
`(m, c)` is the bordered system (Haller & Ponsioen, Nonlinear Dyn. 86, 2016; Jain &
Haller, Nonlinear Dyn. 107, 2022; Opreni, Vizzaccaro, Touze et al., MORFE, Nonlinear
Dyn. 2022-23)

    [[<m, diag T> - A0, V_res], [U_res^H, 0]] [W_mc; R_mc] = [E_mc; 0],

`E_mc` from the lower orders (the multilinear forms of `N` by nested forward mode).
`style="graph"` puts every monomial's master components in `R` (the slaves as a
graph over the masters; the cycle by Fourier collocation of the reduced dynamics);
`style="normal"` only those resonant by frequency (the complex normal form, whose
cycle is a relative equilibrium `R_+(a, conj a, mu) = i Omega a`). With one pair the
normal form is the unfolded Hopf normal form (Kuznetsov, *Elements of Applied
Bifurcation Theory*, sec. 8.7): `R_(2,1,0)` is `c1` (`first_lyapunov_coefficient`).
"""

import collections
import functools
import heapq
import itertools
import math
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg
import numpy as np

from .. import _program_store
from .._custom_types import to_device
from .._physics.basis import deflection_grid, max_deflection
from .._solution import result_name
from .critical import CriticalPoint
from .normal_form import complex_multilinear, crossing_index, derivative, hopf_parameter
from .periodic import periodic_orbit


@_program_store.stored(compiler_options=_program_store.QUICK_COMPILE)
def _taylor(jacobian, mu, count: int):
    """`[J(mu), J'(mu), J''(mu)/2, ...]`, `count + 1` Taylor coefficients (forward mode)."""
    out, g = [jacobian(mu)], jacobian
    for j in range(1, count + 1):
        g = jax.jacfwd(g)
        out.append(g(mu) / math.factorial(j))
    return out


@_program_store.stored(compiler_options=_program_store.QUICK_COMPILE)
def _batched_form(f, *vs):
    return jax.vmap(lambda *v: derivative(f, jnp.zeros_like(v[0]), *v))(*vs)


def _form(f):
    """`D^d f(0)[v_1, ..., v_d]` at a batch of vectors, padded with zero vectors to a
    power of two (at least 128) and taken complex (real parts too, as `_split` passes):
    one compiled program per degree and size."""

    def form(*vs):
        size = vs[0].shape[0]
        pad = max(128, 1 << max(size - 1, 0).bit_length())
        padded = [np.concatenate([v, np.zeros((pad - size,) + v.shape[1:], complex)])
                  for v in vs]
        return np.asarray(_batched_form(f, *padded))[:size]

    return form


def _split(form, xp, *args):
    """`form` at complex `args`, each split into real and imaginary parts."""
    return complex_multilinear(form, args, xp=xp)


@eqx.filter_jit
def _field(jacobian, force, mu, zs):
    """`A(mu) z + N(z)` at a batch of states."""
    return zs @ jacobian(mu).T + jax.vmap(force)(zs)


def _swap(t, z, k):
    """Swap the adjacent eigenvalues `k`, `k + 1` of the complex Schur form `z t z^H`
    by a Givens rotation (LAPACK's ztrexc), in place."""
    x = np.array([t[k, k + 1], t[k + 1, k + 1] - t[k, k]])
    nx = np.linalg.norm(x)
    if nx == 0:
        return
    v = x / nx
    g = np.array([[v[0], -np.conj(v[1])], [v[1], np.conj(v[0])]])
    t[:, k:k + 2] = t[:, k:k + 2] @ g
    t[k:k + 2, :] = g.conj().T @ t[k:k + 2, :]
    t[k + 1, k] = 0.0
    z[:, k:k + 2] = z[:, k:k + 2] @ g


def master_eigenvalues(a0, masters=None, *, harmonics=(1, 3, 5), force=None) -> np.ndarray:
    """The master eigenvalues (upper half plane) of `a0` at a Hopf point: the critical
    `i omega` first, then every `s` with `|Im s - k omega| <= 0.1 omega` for a `k` in
    `harmonics` and `|Re s| <= 0.25 omega`, or those nearest `masters`. `k = 1` is the
    coalescence partner, `k = 3, 5` the pairs the cubic force drives on the cycle
    (small divisors `i k omega - s` as slaves), kept only where `force` reaches them
    from a random state of the other masters' subspace.

    **Raises:** `ValueError` when `a0` has no purely imaginary pair.
    """
    lam = np.linalg.eigvals(np.asarray(a0))
    k = crossing_index(lam)
    omega = lam[k].imag
    if masters is None:
        near = np.min(np.abs(lam.imag[:, None] - omega * np.asarray(harmonics)), axis=1)
        pick = [i for i in range(lam.size) if i != k and lam[i].imag > 0
                and near[i] <= 0.1 * omega and abs(lam[i].real) <= 0.25 * omega]
        pick.sort(key=lambda i: lam[i].imag)
        if force is not None:
            left = np.linalg.inv(np.linalg.eig(np.asarray(a0))[1])  # rows: left vectors
            rng, keep = np.random.default_rng(0), [k]
            for i in pick:
                if abs(lam[i].imag - omega) > 0.1 * omega:
                    vp = master_basis(a0, lam[keep])[0]
                    x = np.real(vp @ (rng.standard_normal(len(keep))
                                      + 1j * rng.standard_normal(len(keep))))
                    fx = np.asarray(force(jnp.asarray(x)))
                    if abs(left[i] @ fx) <= 1e-8 * np.linalg.norm(left[i]) * np.linalg.norm(fx):
                        continue
                keep.append(i)
            pick = keep[1:]
    else:
        pick = sorted({int(np.argmin(np.abs(lam - complex(s)))) for s in masters} - {k})
        if any(lam[i].imag <= 0 for i in pick):
            raise ValueError("`masters` must be eigenvalues in the upper half plane.")
    return lam[[k] + pick]


def solve_sylvester(a, b, c, xp=np):
    """`X` of `a X - X b = c`, in Kronecker form (small `a`, `b`; `xp=jnp` traced)."""
    op = xp.kron(xp.eye(b.shape[0]), a) - xp.kron(b.T, xp.eye(a.shape[0]))
    return xp.linalg.solve(op, c.reshape(-1, order="F")).reshape(c.shape, order="F")


def master_basis(a0, eigenvalues):
    """`(V+, T+, U+)`: an orthonormal Schur basis of the invariant subspace of `a0`
    for `eigenvalues` (`a0 V+ = V+ T+`, `T+` upper triangular, the first eigenvalue
    first, each column's largest entry real) and the left basis (`U+^H V+ = I`,
    `U+^H a0 = T+ U+^H`, `U+^H` zero on the complementary invariant subspace)."""
    t, z = (np.array(x) for x in jax.scipy.linalg.schur(
        to_device(np.asarray(a0, complex)), output="complex"))
    r = len(eigenvalues)
    for slot, s in enumerate(eigenvalues):  # bubble each master up to its slot
        j = slot + int(np.argmin(np.abs(np.diag(t)[slot:] - s)))
        for k in range(j - 1, slot - 1, -1):
            _swap(t, z, k)
    t11 = t[:r, :r]
    x = solve_sylvester(t11, t[r:, r:], t[:r, r:])  # the left subspace U+^H = [I, X] Z^H
    vp, up = z[:, :r], z @ np.vstack([np.eye(r), x.conj().T])
    big = vp[np.argmax(np.abs(vp), axis=0), np.arange(r)]
    d = np.conj(big) / np.abs(big)
    return vp * d, np.conj(d)[:, None] * t11 * d[None, :], up * d


def _keys(nvar: int, order: int):
    """`(m..., c)` by weighted degree `|m| + 2 c` (2 to `order`), `|m| >= 1`, and
    lexicographically descending `m` within a degree and `c` (the order in which
    `itertools` lists the multisets of variables)."""
    return [[tuple(np.bincount(combo, minlength=nvar).tolist()) + (c,)
             for c in range((d - 1) // 2 + 1)
             for combo in itertools.combinations_with_replacement(range(nvar), d - 2 * c)]
            for d in range(2, order + 1)]


def _degree(key) -> int:
    return sum(key[:-1]) + 2 * key[-1]


def degrees(ex) -> np.ndarray:
    """The weighted degrees `|m| + 2 c` of the rows `(m..., c)` of `ex`."""
    return ex[:, :-1].sum(axis=1) + 2 * ex[:, -1]


def checked_order(order, top: int) -> int:
    """`order` (None: `top`) checked to be odd, in `[3, top]`."""
    order = top if order is None else int(order)
    if order > top or order < 3 or order % 2 == 0:
        raise ValueError(f"`order` must be odd, in [3, {top}], got {order}.")
    return order


def _partitions(kappa, parts: int, known: list):
    """`(combo, weight)`: multisets of `parts` keys of `known` summing to `kappa`, with
    `1 / prod(multiplicity!)` (the symmetric form's `d!` orderings over `d!`)."""
    index = {k: i for i, k in enumerate(known)}

    def rec(rem, left, start):
        if left == 1:
            if index.get(rem, -1) >= start:
                yield (rem,)
            return
        dr = _degree(rem)
        for i in range(start, len(known)):
            key = known[i]
            if _degree(key) * left <= dr and all(a <= b for a, b in zip(key, rem)):
                rest = tuple(b - a for a, b in zip(key, rem))
                for tail in rec(rest, left - 1, i):
                    yield (key,) + tail

    for combo in rec(tuple(kappa), parts, 0):
        counts = collections.Counter(combo).values()
        yield combo, 1.0 / math.prod(math.factorial(c) for c in counts)


def parametrise_hopf(
    jacobian: Callable, nonlinear: Callable, mu_c: float, size: int, order: int,
    *, degree: int = 3, masters: Sequence[complex] | None = None, style: str = "graph",
    like: tuple | None = None,
) -> dict:
    """The invariant manifold of the unfolded Hopf point of `z' = jacobian(mu) z +
    nonlinear(z)` at `mu_c` over the master pairs, to weighted order `order` (odd).

    **Arguments:** `jacobian(mu)` -> `(size, size)`; `nonlinear(z)`, a polynomial (in
    `jnp`) of degree <= `degree` with no linear part; `masters` (`master_eigenvalues`);
    `style` (`"graph"` or `"normal"`, module docstring); `like`: `(host, (V+, T+, U+))`,
    this function's result for the system at its value and the master basis there,
    traced: the same terms by JAX operations, differentiable in the system.

    **Returns:** a dict with `omega`, `eigenvalues` (`r`, the `f = +1` group), `V`,
    `U`, `T` (`(size, 2 r)`, `(size, 2 r)`, `(2 r, 2 r)`), `W` and `R`
    (`{(m..., c): vector}`; `R` holds the linear part `T` at `(e_l, 0)`).
    """
    if not (isinstance(order, int) and order >= 3 and order % 2 == 1):
        raise ValueError(f"`order` must be an odd integer >= 3, got {order!r}.")
    if style not in ("graph", "normal"):
        raise ValueError(f"`style` must be 'graph' or 'normal', got {style!r}.")
    # To mu^3 at least: orders 3, 5, 7 share one compiled program.
    xp = np if like is None else jnp  # traced: the host result's terms, in JAX
    if not isinstance(mu_c, jax.core.Tracer):  # transferred: a conversion is a program
        mu_c = to_device(np.asarray(mu_c, jax.dtypes.canonicalize_dtype(float)))
    taylor = [xp.asarray(t) for t in _taylor(jacobian, mu_c, max(order // 2, 3))]
    a0 = taylor[0]
    if like is None:
        # The normal form's frequency index counts every master at omega: no harmonics.
        eig = master_eigenvalues(a0, masters, force=nonlinear,
                                 harmonics=(1, 3, 5) if style == "graph" else (1,))
        vp, tp, up = master_basis(a0, eig)
    else:
        eig, (vp, tp, up) = like[0]["eigenvalues"], like[1]
    r = len(eig)
    v, u = xp.hstack([vp, xp.conj(vp)]), xp.hstack([up, xp.conj(up)])
    t = xp.block([[tp, xp.zeros((r, r))], [xp.zeros((r, r)), xp.conj(tp)]])
    sdiag = xp.diag(t)
    x, y = np.random.default_rng(0).standard_normal((2, 1, size))
    forms = {}
    for d in range(2, degree + 1):
        if like is not None:  # traced: split into real parts
            if d in like[0]["degrees"]:
                forms[d] = functools.partial(_split, functools.partial(_batched_form, nonlinear),
                                             jnp)
            continue
        f = _form(nonlinear)
        if np.any(np.asarray(f(*([x] * d))) != 0):
            # Complex arguments in one evaluation where `nonlinear` is holomorphic (a
            # polynomial in `jnp`), else split into real parts.
            split, z = functools.partial(_split, f, np), [x + 1j * y] * d
            forms[d] = f if np.allclose(f(*z), split(*z), rtol=1e-10, atol=0.0) else split

    def conj(key):
        return key[r:2 * r] + key[:r] + key[-1:]

    unit = [tuple(int(i == j) for i in range(2 * r)) + (0,) for j in range(2 * r)]
    w = {unit[j]: v[:, j] for j in range(2 * r)}
    rr = {unit[j]: t[:, j] for j in range(2 * r)}
    for level in _keys(2 * r, order):
        # One of each conjugate pair: the first of the two in the level's order.
        reps = [key for key in level if key >= conj(key)]
        forcing = {key: np.zeros(size, complex) for key in reps}
        known = sorted(w, key=lambda k: (_degree(k), k))
        # The known R terms (lower weighted degree) and their nonzero components j:
        # alpha = kappa + shift for each (rho, j).
        pairs = [(rho, j, rv[j]) for rho, rv in rr.items()
                 for j in np.flatnonzero(rv if like is None else like[0]["R"][rho])]
        shift = np.array([-np.asarray(rho) + np.eye(2 * r + 1, dtype=int)[j]
                          for rho, j, _ in pairs])
        slot = np.array([j for _, j, _ in pairs])
        coef = xp.stack([v for _, _, v in pairs])
        radix = (order + 2) ** np.arange(2 * r + 1)
        present = {int(np.asarray(k) @ radix) for k in w}
        for d, form in forms.items():  # N's d-linear form at the lower W
            rows = [(key, combo, wt) for key in reps for combo, wt in _partitions(key, d, known)]
            if rows:
                args = [xp.stack([w[cmb[i]] for _, cmb, _ in rows]) for i in range(d)]
                vals = form(*args)
                for (key, _, wt), val in zip(rows, vals):
                    forcing[key] = forcing[key] + wt * val
        for key in reps:
            n, c = key[:-1], key[-1]
            e = forcing[key]
            for j in range(1, c + 1):  # A_j mu^j W_(n, c - j)
                if n + (c - j,) in w:
                    e = e + taylor[j] @ w[n + (c - j,)]
            # Minus DW R: alpha_j W_alpha R_rho,j over alpha = kappa - rho + e_j.
            alpha = np.asarray(key) + shift
            ok = np.flatnonzero(alpha.min(axis=1) >= 0)
            codes = alpha[ok] @ radix
            hit = [(i, w[tuple(alpha[i])]) for i, cd in zip(ok, codes) if cd in present]
            if hit:
                rows = np.array([i for i, _ in hit])
                e = e - (alpha[rows, slot[rows]] * coef[rows]) @ xp.stack([v for _, v in hit])
            if (not np.any(e)) if like is None else key not in like[0]["W"]:
                continue  # exactly zero (parity): no term
            sigma = xp.dot(np.asarray(n, float), sdiag)
            freq = sum(n[:r]) - sum(n[r:])
            op = sigma * np.eye(size) - a0
            if style == "graph" or abs(freq) == 1:
                res = (slice(0, 2 * r) if style == "graph" else
                       slice(0, r) if freq == 1 else slice(r, 2 * r))
                k = res.stop - res.start
                big = xp.block([[op, v[:, res]], [u[:, res].conj().T, xp.zeros((k, k))]])
                sol = xp.linalg.solve(big, xp.concatenate([e, xp.zeros(k)]))
                w[key] = sol[:size]
                rv = xp.concatenate([xp.zeros(res.start), sol[size:], xp.zeros(2 * r - res.stop)])
                rr[key] = rv
                rr[conj(key)] = xp.conj(xp.concatenate([rv[r:], rv[:r]]))
            else:
                w[key] = xp.linalg.solve(op, e)
            w[conj(key)] = xp.conj(w[key])
            present.update(int(np.asarray(k) @ radix) for k in (key, conj(key)))
    return {"omega": float(eig[0].imag), "eigenvalues": eig, "V": v, "U": u, "T": t,
            "W": w, "R": rr, "degrees": tuple(forms)}


def _resample(x, num: int):
    """Samples `x` `(n, ...)` of a smooth periodic function at `num` equal steps
    (trigonometric interpolation)."""
    n = x.shape[0]
    freqs = np.fft.fftfreq(n, 1.0 / n).astype(int)
    keep = np.abs(freqs) <= (min(n, num) - 1) // 2
    spec = np.zeros((num,) + x.shape[1:], complex)
    spec[freqs[keep] % num] = np.fft.fft(x, axis=0)[keep]
    return np.fft.ifft(spec, axis=0) * (num / n)


_NODES = 21  # collocation nodes over a period (odd: no Nyquist mode)
# `_collocate` converges quadratically: after a step of `s` (relative) the error is
# about `K s^2`, K near 5 on the 4 x 4 panel (steps 2.3e-4, 2.4e-7, 1.4e-13). A cycle
# (states, guesses, gradients) stops after a step of 1e-6 (error near 1e-12); a
# prediction of the largest deflection after one of 1e-4 (near 5e-8, far below any
# truncation error of the manifold), most often its first.
_CYCLE_STEP = 1e-6
_PREDICTION_STEP = 1e-4
_SAMPLES = 32  # samples of the full state over a period for the largest deflection
_FINE = 256  # samples in time for the refinement of the largest deflection


def _differentiation(num: int) -> np.ndarray:
    """The Fourier differentiation matrix over `num` (odd) equal steps of `[0, 2 pi)`."""
    k = np.fft.fftfreq(num, 1.0 / num)
    return np.real(np.fft.ifft(1j * k[:, None] * np.fft.fft(np.eye(num), axis=0), axis=0))


def _interpolation(num: int, size: int) -> np.ndarray:
    """`(num, size)`: trigonometric interpolation from `size` to `num` equal steps."""
    return np.real(_resample(np.eye(size), num))


def _expansion(m):
    """The monomials `p^(m_k)` of the rows `m` `(K, 2 r)` (`p = (a, conj a)`) in the
    real master coordinates `y = (Re a, Im a)`: `(cols, alphas, weights)`, `p^(m_k)` the
    sum of `weights * y^alphas` over `cols == k`; `a^u conj(a)^v = sum_j e_uvj
    Re(a)^(u + v - j) Im(a)^j` for each pair in turn."""
    top, r = int(m.max(initial=0)), m.shape[1] // 2
    e = np.zeros((top + 1, top + 1, 2 * top + 1), complex)
    for u, v in itertools.product(range(top + 1), repeat=2):
        e[u, v, :u + v + 1] = np.convolve([math.comb(u, j) * 1j ** j for j in range(u + 1)],
                                          [math.comb(v, j) * (-1j) ** j for j in range(v + 1)])
    cols, alphas = np.arange(m.shape[0]), np.zeros_like(m)
    weights = np.ones(m.shape[0], complex)
    for k in range(r):
        u, v = m[cols, k], m[cols, k + r]
        count = u + v + 1
        cols, alphas, weights, u, v = (np.repeat(x, count, axis=0)
                                       for x in (cols, alphas, weights, u, v))
        j = np.arange(cols.size) - np.repeat(np.cumsum(count) - count, count)
        alphas[:, k], alphas[:, k + r] = u + v - j, j
        weights = weights * e[u, v, j]
    return cols, alphas, weights


class Monomials(eqx.Module):
    """Every monomial of `dim` variables to degree `top`, by degree from `y^0` and, in
    each degree `k`, as the products `y_j L(k - 1, j)` for `j = 0 ... dim - 1` in turn,
    `L(k - 1, j)` the monomials of degree `k - 1` in the variables `j ...` alone: a
    tail of the degree below. Each degree is then `dim` products of contiguous slices
    (`basis_values`), no gather. No array leaves: a static description under `jit`."""

    dim: int = eqx.field(static=True)
    top: int = eqx.field(static=True)

    def tail(self, k: int, j: int) -> int:
        """The number of monomials of degree `k` in the variables `j ... dim - 1`."""
        return math.comb(k + self.dim - j - 1, self.dim - j - 1)

    def exponents(self) -> np.ndarray:
        """The exponents `(B, dim)` of the monomials, in their order."""
        eye, degree = np.eye(self.dim, dtype=int), np.zeros((1, self.dim), int)
        out = [degree]
        for k in range(1, self.top + 1):
            degree = np.concatenate([eye[j] + degree[len(degree) - self.tail(k - 1, j):]
                                     for j in range(self.dim)])
            out.append(degree)
        return np.concatenate(out)


def _basis(*exps):
    """The monomials `y^alpha` of the real master coordinates `y = (Re a, Im a)` `(2 r,)`
    to the top degree of those that the monomials `p^m` of the rows `(m..., c)` of
    `exps` expand into: `(monomials, alpha, up, expansions)`. `monomials` a
    `Monomials`, `alpha` `(B, 2 r)` its exponents, `up[b, j]` the index of `alpha_b +
    e_j` (`B` where it is not in the basis), `expansions[i]` `(rows, cols, weights)` by
    `rows`: `p^(m_k)` of row `k` of `exps[i]` is the sum of `weights * y^(alpha_rows)`
    over `cols == k`. Real monomials: the products with them are real, half the work
    of complex ones."""
    d = exps[0].shape[1] - 1
    terms = [_expansion(np.asarray(ex[:, :-1], int)) for ex in exps]
    top = max(int(alphas.sum(axis=1).max(initial=0)) for _, alphas, _ in terms)
    monomials = Monomials(d, top)
    order = monomials.exponents()
    radix = (1 + monomials.top) ** np.arange(d)  # a monomial's key: its exponents' digits
    keys = order @ radix
    sorter = np.argsort(keys)

    def index(k):  # the basis position of each key (sparse: (1 + top)^d keys in all)
        pos = sorter[np.minimum(np.searchsorted(keys, k, sorter=sorter), keys.size - 1)]
        if not np.array_equal(keys[pos], k):
            raise AssertionError("a monomial outside the manifold's basis")
        return pos

    expansions = []
    for cols, alphas, weights in terms:
        rows = index(alphas @ radix)
        by_row = np.argsort(rows, kind="stable")
        expansions.append((rows[by_row], cols[by_row], weights[by_row]))
    # `alpha + e_j` past the top degree is not in the basis (`B`).
    raised = (order[:, None, :] + np.eye(d, dtype=int)[None]) @ radix
    inside = (order.sum(axis=1) < monomials.top)[:, None]
    up = np.where(inside, index(np.where(inside, raised, 0)), order.shape[0])
    return monomials, order, up, expansions


def basis_values(y, monomials):
    """The basis monomials `y^alpha` (`Monomials`) at the real master coordinates `y`
    `(S, 2 r)`: `(S, B)`."""
    vals = [jnp.ones((y.shape[0], 1), y.dtype)]
    for k in range(1, monomials.top + 1):
        below = vals[-1]
        vals.append(jnp.concatenate(
            [y[:, j, None] * below[:, below.shape[1] - monomials.tail(k - 1, j):]
             for j in range(monomials.dim)], axis=1))
    return jnp.concatenate(vals, axis=1)


def with_derivatives(coef, basis):
    """`[coef, dcoef]` `(B, d + d d)`: the basis coefficients `coef` `(B, d)` of the
    reduced dynamics in real form and those of its derivatives in `y`
    (`_field_jacobian`)."""
    _, m, up = basis
    (size, d), k = m.shape, coef.shape[1]
    # d(y^m)/dy_j = m_j y^(m - e_j): the derivative's coefficient of y^c is `c_j + 1`
    # times the coefficient of y^(c + e_j), a gather (XLA's scatter-add is far slower),
    # from a zero row where y^(c + e_j) is not in the basis.
    padded = jnp.concatenate([coef, jnp.zeros((1, k), coef.dtype)])
    dcoef = (m + 1)[:, :, None] * padded[up]
    return jnp.concatenate([coef, dcoef.reshape(size, d * k)], 1)


def _field_jacobian(y, coefs, basis):
    """The reduced dynamics `(Re, Im) R_+` and its Jacobian in `y = (Re a, Im a)`, at
    the points `y` `(S, 2 r)`, for the basis coefficients and their derivatives'
    `coefs` (`with_derivatives`): `(S, 2 r)`, `(S, 2 r, 2 r)`; one product with the
    basis values."""
    d = y.shape[1]
    both = basis_values(y, basis[0]) @ coefs
    return both[:, :d], both[:, d:].reshape(-1, d, d).transpose(0, 2, 1)


def by_power(ex, cf, expansion, size: int, xp=jnp):
    """`(C_0, C_1, ...)` `(c + 1, B, .)`, complex: `sum_k cf_k p^(m_k) mu^(c_k) = sum_c
    mu^c sum_b C_cb y^(alpha_b)` for the rows `(m..., c)` of `ex` and their
    `expansion` on a basis of `size` monomials (`_basis`; `xp`: NumPy or `jax.numpy`)."""
    rows, cols, weights = expansion
    out = []
    for c in range(int(ex[:, -1].max()) + 1):
        sel = ex[cols, -1] == c
        terms, at = weights[sel, None] * cf[cols[sel]], rows[sel]
        if xp is np:  # sums over runs of equal rows
            total = np.zeros((size, cf.shape[1]), complex)
            if at.size:
                first = np.flatnonzero(np.r_[True, at[1:] != at[:-1]])
                total[at[first]] = np.add.reduceat(terms, first, axis=0)
        else:
            total = jax.ops.segment_sum(terms, at, num_segments=size, indices_are_sorted=True)
        out.append(total)
    return xp.stack(out)


def power_arrays(m, order: int, rcf, cf, basis) -> tuple:
    """`by_power` of the reduced dynamics `R_+` (`rcf`) and of the displacements (`cf`)
    of the `HopfManifold` `m` to weighted order `order`, on the basis `basis`
    (`_basis`), in real form: `(Re, Im) R_+` `(c + 1, B, 2 r)` and the displacements
    `(c + 1, B, n)`; traced coefficients in JAX, concrete ones on the host (NumPy
    arrays)."""
    r, n = m.pairs, m.coefficients.shape[1] // 2
    size, expansions = basis[1].shape[0], basis[3]
    traced = any(isinstance(c, jax.core.Tracer) for c in (rcf, cf))
    xp = jnp if traced else np
    rcf, cf = (c if traced else np.asarray(c) for c in (rcf, cf))
    rc, wc = (by_power(ex, xp.where((degrees(ex) <= order)[:, None], c, 0.0), e, size, xp)
              for ex, c, e in ((m.reduced_exponents, rcf[:, :r], expansions[0]),
                               (m.exponents, cf[:, :n], expansions[1])))
    return xp.concatenate([rc.real, rc.imag], axis=2), wc.real


def combine(mu, by_power):
    """The basis coefficients `(B, .)` at `mu` from `by_power`."""
    return jnp.tensordot(mu ** jnp.arange(by_power.shape[0]), by_power, axes=1)


class _ReducedField(eqx.Module):
    """The reduced dynamics `a' = R_+(a, conj a, mu)` in real form `(Re a, Im a)`, from
    its coefficients by powers of `mu` (`by_power`) on a basis (`_basis`)."""

    by_power: jnp.ndarray
    monomials: Monomials

    def __call__(self, t, x, mu):
        return basis_values(x[None], self.monomials)[0] @ combine(mu, self.by_power)


def collocation_step(y, w, coefs, basis, phase):
    """The Newton step `(dy, dw)` (flat) of the Fourier collocation of the reduced
    dynamics at `(y, w)` (`_collocate`; `coefs` from `with_derivatives`)."""
    num, dim = y.shape
    d = jnp.asarray(_differentiation(num))
    f, jac = _field_jacobian(y, coefs, basis)
    big = w * jnp.kron(d, jnp.eye(dim)) - (  # minus the block diagonal of jac
        jnp.eye(num)[:, None, :, None] * jac[:, :, None, :]).reshape(num * dim, -1)
    row = jnp.zeros(num * dim + 1).at[phase].set(1.0)
    mat = jnp.concatenate([jnp.concatenate([big, (d @ y).reshape(-1, 1)], axis=1),
                           row[None]], axis=0)
    rhs = jnp.concatenate([(w * (d @ y) - f).reshape(-1), y[0, phase][None]])
    return jnp.linalg.solve(mat, -rhs)


@jax.jit
def _collocate(x, om, mu, rc, basis, phase, last_step):
    """Newton on the Fourier collocation of the reduced dynamics: `x` `(M, 2 r)`, the
    real master coordinates `(Re a, Im a)` at `M` equal steps of the phase, `om` the
    frequency, with `x[0, phase] = 0` (the section), for the reduced dynamics at `mu`
    of coefficients `rc` by powers of `mu` (`by_power`); it stops after a contracting
    step of at most `last_step` relative (`_CYCLE_STEP`, `_PREDICTION_STEP`). Returns
    `(x, om, converged)`."""
    num, dim = x.shape
    coefs = with_derivatives(combine(mu, rc), basis)  # once: constant over the iterations

    def step(state):
        y, w, _, it, last = state
        dz = collocation_step(y, w, coefs, basis, phase)
        y, w, size = y + dz[:-1].reshape(num, dim), w + dz[-1], jnp.linalg.norm(dz)
        small = (size <= last_step * (1.0 + jnp.linalg.norm(y))) & (size <= 0.5 * last)
        return y, w, small, it + 1, size

    y, w, done, _, _ = jax.lax.while_loop(
        lambda s: (~s[2]) & (s[3] < 25) & jnp.all(jnp.isfinite(s[0])), step,
        (x, om, jnp.asarray(False), 0, jnp.asarray(jnp.inf)))
    return y, w, done & jnp.all(jnp.isfinite(y))


@functools.partial(jax.jit, static_argnums=3)
def displacements(x, coef, monomials, num: int):
    """The displacements `(num, n)` on the manifold at `num` equal phase steps of the
    cycle whose master coordinates are `x` `(M, 2 r)` at `M` such steps (`coef` `(B,
    n)`: the basis coefficients of the displacements at the cycle's `mu`)."""
    y = jnp.asarray(_interpolation(num, x.shape[0])) @ x
    return basis_values(y, monomials) @ coef


@jax.jit
def _largest_deflection(x, mu, wc, monomials, grid):
    """Largest `|w|` (in the length unit) over the grid and the cycle `x` at `mu`,
    `wc` the displacements' coefficients by powers of `mu` (`by_power`): the states at
    `_SAMPLES` steps, then the `8` grid points largest there refined at `_FINE` steps
    and by the parabola through the largest sample and its neighbours."""
    q = displacements(x, combine(mu, wc), monomials, _SAMPLES)
    coarse, top = jnp.abs(q @ grid.T).max(axis=0), []
    for _ in range(8):  # the 8 largest (a sort, `top_k`, is slower)
        top.append(jnp.argmax(coarse))
        coarse = coarse.at[top[-1]].set(-1.0)
    top = jnp.stack(top)
    w = jnp.abs(jnp.asarray(_interpolation(_FINE, _SAMPLES)) @ q @ grid[top].T)
    k = jnp.argmax(w, axis=0)
    y0, yl, yr = (jnp.take_along_axis(w, ((k + j) % _FINE)[None], 0)[0] for j in (0, -1, 1))
    curve = jnp.minimum(yl + yr - 2 * y0, -1e-300)
    return jnp.max(y0 - (yr - yl) ** 2 / (8 * curve))


class _Solved:
    """The compiled predictions of a `HopfManifold` and the cycles of its reduced
    dynamics solved so far, `{order: [(lam, x, Omega)]}` (warm starts). Plain
    Python (no `eqx.Module` attribute access on the path of a prediction)."""

    def __init__(self):
        self.cycles, self.arrays, self.basis, self.manifold = {}, {}, None, None

    def setup(self, m):
        """Caches what the predictions of `m` need."""
        r, n = m.pairs, m.coefficients.shape[1] // 2
        self.manifold, self.lambda_cr, self.order = m, m.lambda_cr, m.order
        self.phase = np.int64(r + m._direction()[1])
        self.length = float(m.rom.length) if m.rom else 1.0
        # Host arrays transferred once (`jnp.asarray` of each would be a program).
        grid = to_device(np.asarray(deflection_grid(m.rom.linear.modes) if m.rom
                                    else np.eye(n), float))
        self.basis = _basis(m.reduced_exponents, m.exponents)
        basis = to_device(self.basis[:3])
        for order in range(3, m.order + 1, 2):
            self.arrays[order] = (*to_device(power_arrays(
                m, order, m.reduced_coefficients, m.coefficients, self.basis)), basis, grid)
            self.cycles[order] = []

    def cycle(self, lam, order):
        """`(x, Omega, mu)` of the cycle of the reduced dynamics at `lambda`: `x` `(M, 2 r)`,
        `(Re a, Im a)` at `M` equal phase steps from `Im a_k = 0`, by `_collocate` from
        the nearest `lambda` solved before (`predict`) or the relative equilibrium of
        the symmetric part, halving the step where Newton fails. None without one."""
        order, lam = checked_order(order, self.order), float(lam)
        rc, _, basis, _ = self.arrays[order]
        done = self.cycles[order]
        if done:
            points = _nearest(done, lam)
        else:
            m, r = self.manifold, len(self.manifold.eigenvalues)
            start = m._cycles(lam, order)[0]
            if not np.all(np.isfinite(start)):
                return None
            a = (start[:r] + 1j * start[r:2 * r])[None, :] * np.exp(
                2j * np.pi * np.arange(_NODES) / _NODES)[:, None]
            points = [(lam, np.concatenate([a.real, a.imag], axis=1), start[2 * r])]
        target, tries = lam, 0
        while tries < 12:
            guess, om1 = self.predict(points, target)
            mu = np.float64(target - self.lambda_cr)
            x, om, ok = _collocate(guess, np.float64(om1), mu, rc, basis, self.phase,
                                   np.float64(_CYCLE_STEP))
            x = np.asarray(x)
            if bool(ok) and np.linalg.norm(x) > 1e-2 * np.linalg.norm(guess):
                points = [(target, x, float(om)), *points[:2]]
                done.append(points[0])
                if target == lam:
                    return x, float(om), lam - self.lambda_cr
                target, tries = lam, 0
            else:
                target, tries = 0.5 * (points[0][0] + target), tries + 1
        return None

    def predict(self, points, lam):
        """A start `(x, Omega)` for the cycle at `lambda` from solved cycles `points`
        `[(lambda, x, Omega)]`, the nearest first: the polynomial in `sqrt(mu)` through
        the first three (quadratic) where `lambda` lies within their spread of the
        first, else through the first two (linear); from one, its amplitude scaled
        as `sqrt(mu)`."""
        def root(v):
            return np.sqrt(max(v - self.lambda_cr, 0.0))

        s = root(lam)
        nodes = []  # distinct abscissae `sqrt(mu)`
        for v, x, om in points:
            if all(root(v) != t for t, _, _ in nodes):
                nodes.append((root(v), x, om))
        ts = [t for t, _, _ in nodes]
        if len(nodes) == 3 and abs(s - ts[0]) > max(ts) - min(ts):
            nodes = nodes[:2]
        if len(nodes) >= 2:
            ts = [t for t, _, _ in nodes]
            weights = [np.prod([(s - ts[j]) / (ts[i] - ts[j]) for j in range(len(ts)) if j != i])
                       for i in range(len(ts))]
            return (sum(w * x for w, (_, x, _) in zip(weights, nodes)),
                    sum(w * om for w, (_, _, om) in zip(weights, nodes)))
        s0, x0, om0 = nodes[0]
        return (x0 * (s / s0) if s0 > 0 and s > 0 else x0), om0

    def max_deflection(self, lam, order):
        """Largest `|w|` (m) over the grid and the cycle at `lambda`: one compiled
        program from the nearest solved cycle, else by `cycle`."""
        order, lam = checked_order(order, self.order), float(lam)
        arrays = self.arrays[order]
        done = self.cycles[order]
        rc, wc, basis, grid = arrays
        if done:
            guess, om1 = self.predict(_nearest(done, lam), lam)
            mu = np.float64(lam - self.lambda_cr)
            # The programs of `cycle` and of the deflection below: a first prediction
            # compiles everything the later ones run.
            y, om, ok = _collocate(guess, np.float64(om1), mu, rc, basis, self.phase,
                                   np.float64(_PREDICTION_STEP))
            x = np.asarray(y)
            if bool(ok) and np.linalg.norm(x) > 1e-2 * np.linalg.norm(guess):
                done.append((lam, x, float(om)))
                return float(_largest_deflection(y, mu, wc, basis[0], grid)) * self.length
        sol = self.cycle(lam, order)
        if sol is None:
            return np.nan
        return float(_largest_deflection(sol[0], np.float64(sol[2]), wc, basis[0], grid)
                     ) * self.length


def _nearest(done, lam):
    """The three cycles of `done` `[(lam, x, Omega)]` (fewer if it has fewer) nearest
    `lam`, the nearest first."""
    return heapq.nsmallest(3, done, key=lambda c: abs(c[0] - lam))


def _each(lam, fn):
    """`fn` of each `lambda` (an array like `lam`, or a scalar for a scalar)."""
    lams = np.atleast_1d(np.asarray(lam, float))
    out = np.array([fn(lm) for lm in lams])
    return out if np.ndim(lam) else out[0]


def _monomials(p, ex, mu):
    """`p^m mu^c` for the rows `(m..., c)` of `ex`: `(..., K)`."""
    return np.prod(p[..., None, :] ** ex[:, :-1], axis=-1) * mu ** ex[:, -1]


def _monomial_gradients(p, ex, mu):
    """`d(p^m mu^c) / dp_j`: `(..., K, 2 r)`."""
    m, eye = ex[:, :-1], np.eye(ex.shape[1] - 1, dtype=int)
    return np.stack([m[:, j] * np.prod(p[..., None, :] ** np.maximum(m - eye[j], 0), axis=-1)
                     * mu ** ex[:, -1] for j in range(m.shape[1])], axis=-1)


class HopfManifold(eqx.Module):
    """The nonlinear mode of a Hopf point of a reduced model over its master pairs,
    unfolded in the flow parameter (`hopf_manifold`).

    **Fields:** `order` (weighted order solved), `style`, `speed` (m/s, the Hopf speed),
    `lambda_cr`, `omega` (nondimensional crossing frequency), `eigenvalues` (the
    masters, upper half plane, the critical first), `exponents` (`(K, 2 r + 1)`, `(m...,
    c)` of `p^m mu^c`, `mu = lambda - lambda_cr`), `coefficients` (`(K, 2n)`, `W`),
    `reduced_exponents`, `reduced_coefficients` (`(J, 2 r)`, `R`), `jacobian` (`A(mu)`),
    `force` (`N`), `rom`.
    """

    order: int = eqx.field(static=True)
    style: str = eqx.field(static=True)
    speed: float
    lambda_cr: float
    omega: float
    eigenvalues: np.ndarray
    exponents: np.ndarray
    coefficients: np.ndarray
    reduced_exponents: np.ndarray
    reduced_coefficients: np.ndarray
    jacobian: Callable
    force: Callable
    rom: object
    solved: _Solved = eqx.field(default_factory=_Solved)

    @property
    def pairs(self) -> int:
        return len(self.eigenvalues)

    @property
    def normal_form(self) -> dict:
        """`{(m..., c): R_mc}` of the `f = +1` group (`(r,)` complex each)."""
        r = self.pairs
        return {tuple(int(x) for x in k): v[:r]
                for k, v in zip(self.reduced_exponents, self.reduced_coefficients)
                if np.any(v[:r])}

    def terms(self, order=None) -> tuple[int, np.ndarray]:
        """`(order, keep)`: `order` checked (default: the order solved) and the mask of
        the monomials (`exponents`, `coefficients`) of weighted order up to it."""
        order = checked_order(order, self.order)
        return order, degrees(self.exponents) <= order

    def _terms(self, order, reduced=False):
        ex = self.reduced_exponents if reduced else self.exponents
        cf = self.reduced_coefficients if reduced else self.coefficients
        keep = degrees(ex) <= checked_order(order, self.order)
        return ex[keep], cf[keep]

    def _mu(self, lam):
        return np.asarray(lam, float) - self.lambda_cr

    def _equations(self, x, order):
        """The rotating-frame equations `R_+(a, conj a, mu) - i Omega a` at
        `x = (Re a, Im a, Omega, mu)` and their Jacobian `(2 r, 2 r + 2)`."""
        r = self.pairs
        ex, cf = self._terms(order, reduced=True)
        resonant = ex[:, :r].sum(axis=1) - ex[:, r:-1].sum(axis=1) == 1
        cf = cf[:, :r] * resonant[:, None]  # the rotationally symmetric part
        a = x[:r] + 1j * x[r:2 * r]
        om, mu = x[2 * r], x[2 * r + 1]
        p = np.concatenate([a, np.conj(a)])
        g = _monomials(p, ex, mu) @ cf - 1j * om * a
        dp = np.einsum("kj,kl->lj", _monomial_gradients(p, ex, mu), cf)
        dre = dp[:, :r] + dp[:, r:] - 1j * om * np.eye(r)
        dim = 1j * (dp[:, :r] - dp[:, r:]) + om * np.eye(r)
        lower = ex.copy()
        lower[:, -1] = np.maximum(ex[:, -1] - 1, 0)
        dmu = ex[:, -1] * _monomials(p, lower, mu)
        jac = np.hstack([dre, dim, (-1j * a)[:, None], (dmu @ cf)[:, None]])
        return np.concatenate([g.real, g.imag]), np.vstack([jac.real, jac.imag])

    def _newton(self, x, fix, value, order, k):
        """Newton on the rotating-frame equations with `Im a_k = 0` and `x[fix] =
        value`; `None` when it does not converge."""
        r = self.pairs
        for _ in range(40):
            g, jac = self._equations(x, order)
            g = np.concatenate([g, [x[r + k], x[fix] - value]])
            rows = np.zeros((2, 2 * r + 2))
            rows[0, r + k], rows[1, fix] = 1.0, 1.0
            try:
                dx = np.linalg.solve(np.vstack([jac, rows]), -g)
            except np.linalg.LinAlgError:
                return None
            x = x + dx
            if not np.all(np.isfinite(x)):
                return None
            if np.linalg.norm(dx) <= 1e-12 * (1.0 + np.linalg.norm(x)):
                return x
        return None

    def _direction(self):
        """The critical direction `y` of `T+` (`y_k = 1` at its largest entry `k`)."""
        r = self.pairs
        t0 = np.zeros((r, r), complex)
        for e, c in zip(self.reduced_exponents, self.reduced_coefficients):
            if e[-1] == 0 and e[:r].sum() == 1 and e[r:-1].sum() == 0:
                t0[:, int(np.argmax(e[:r]))] = c[:r]
        val, vec = np.linalg.eig(t0)
        y = vec[:, int(np.argmin(np.abs(val - 1j * self.omega)))]
        k = int(np.argmax(np.abs(y)))
        return y / y[k], k

    def _cycles(self, lam, order=None):
        """`x = (Re a, Im a, Omega, mu)` of the relative equilibrium at each `lambda` (NaN
        rows where there is none), followed in the amplitude `a_k` (the largest entry of
        the critical direction, kept real) from the onset to its first crossing of `mu`."""
        order = checked_order(order, self.order)
        r = self.pairs
        lams = np.atleast_1d(np.asarray(lam, float))
        targets = self._mu(lams)
        out = np.full((lams.size, 2 * r + 2), np.nan)
        y, k = self._direction()
        rho, step = 1e-4, 1.25
        x = np.concatenate([rho * y.real, rho * y.imag, [self.omega, 0.0]])
        path = []
        todo = set(range(lams.size))
        top = np.max(np.abs(targets)) if lams.size else 0.0
        while todo and len(path) < 400 and rho < 1e3:
            guess = x if len(path) < 2 else path[-1] + (path[-1] - path[-2]) * (
                (rho - path[-1][k]) / (path[-1][k] - path[-2][k]))
            new = self._newton(guess, k, rho, order, k)
            if new is None:
                if step < 1.01 or not path:
                    break
                rho, step = path[-1][k] * (1 + (step - 1) / 2), 1 + (step - 1) / 2
                continue
            path.append(new)
            x = new
            if len(path) >= 2:
                m0, m1 = path[-2][-1], path[-1][-1]
                for i in list(todo):
                    if (m0 - targets[i]) * (m1 - targets[i]) <= 0 and m0 != m1:
                        s = (targets[i] - m0) / (m1 - m0)
                        sol = self._newton((1 - s) * path[-2] + s * path[-1], 2 * r + 1,
                                           targets[i], order, k)
                        if sol is not None:
                            out[i] = sol
                        todo.discard(i)
                if abs(m1) > 4 * top + 1.0:
                    break
            rho = rho * step
            step = min(step * 1.1, 1.25)
        return out

    def _orbit(self, lam, order, num, floquet=False):
        """`(a, mu, Omega, multipliers)` of the cycle at `lambda` (a scalar), `a` the `f = +1`
        master coordinates at `num` equal steps (the multipliers, graph style, with
        `floquet`: by shooting). None where there is none."""
        r = self.pairs
        if self.style == "normal":
            x = self._cycles(float(lam), order)[0]
            if not np.all(np.isfinite(x)):
                return None
            a0, om, mu = x[:r] + 1j * x[r:2 * r], x[2 * r], x[2 * r + 1]
            _, jac = self._equations(x, order)
            mult = np.exp(np.linalg.eigvals(jac[:, :2 * r]) * 2 * np.pi / om)
            t = np.linspace(0.0, 2 * np.pi, num, endpoint=False)
            return a0[None, :] * np.exp(1j * t)[:, None], mu, om, mult
        sol = self._ready.cycle(lam, order)
        if sol is None:
            return None
        x, om, mu = sol
        mult = None
        if floquet:
            rc, _, basis, _ = self.solved.arrays[checked_order(order, self.order)]
            orbit = periodic_orbit(_ReducedField(rc, basis[0]), x[0], 2 * np.pi / om,
                                   jnp.asarray(mu), section=r + self._direction()[1])
            if result_name(orbit.result) != "successful":
                return None
            mult = np.asarray(orbit.floquet_multipliers)
        return _resample(x[:, :r] + 1j * x[:, r:], num), mu, om, mult

    def _on_cycles(self, lam, order, num: int, fn):
        """`fn(orbit, lambda)` of the cycle (`_orbit`) at each `lambda`, NaN without one."""

        def one(lm):
            o = self._orbit(lm, order, num)
            return np.nan if o is None else fn(o, lm)

        return _each(lam, one)

    def amplitude(self, lam, order=None) -> np.ndarray:
        """Largest `|a|` over the cycle in the master coordinates at each `lambda`
        (NaN where the truncation has no cycle); with one pair, `|w|`."""
        return self._on_cycles(lam, order, 64, lambda o, _: np.linalg.norm(o[0], axis=1).max())

    def frequency(self, lam, order=None) -> np.ndarray:
        """Frequency (rad/s) of the cycle at each `lambda`."""
        return self._on_cycles(lam, order, 8, lambda o, _: o[2] * float(self.rom.time_scale))

    def multipliers(self, lam, order=None) -> np.ndarray:
        """The reduced Floquet multipliers `(2 r,)` of the cycle at `lambda` (a
        scalar; one is 1: the phase)."""
        o = self._orbit(float(lam), order, 8, floquet=True)
        return np.full(2 * self.pairs, np.nan + 0j) if o is None else o[3]

    def _states(self, o, order):
        ex, cf = self._terms(order)
        p = np.concatenate([o[0], np.conj(o[0])], axis=1)
        return np.real(_monomials(p, ex, o[1]) @ cf)

    def states(self, lam, order=None, num: int = 64) -> np.ndarray:
        """Nondimensional states `(num, 2n)` over one cycle at `lambda` (a scalar),
        starting where `Im a_k = 0` (NaN when there is no cycle)."""
        o = self._orbit(float(lam), order, num)
        return np.full((num, 2 * self.rom.size if self.rom else self.coefficients.shape[1]),
                       np.nan) if o is None else self._states(o, order)

    def point(self, lam, fraction: float, order=None) -> np.ndarray:
        """A state on the manifold at `lambda`, at `fraction` of the cycle's master
        coordinates (phase 0): a start off the cycle, on the manifold."""
        o = self._orbit(float(lam), order, 8)
        return self._states((fraction * o[0][:1], o[1]), order)[0]

    @property
    def _ready(self) -> _Solved:
        """`solved`, set up on first use (a property: no bound method per prediction)."""
        if self.solved.manifold is None:
            self.solved.setup(self)
        return self.solved

    def max_deflection(self, lam, order=None) -> np.ndarray:
        """Largest `|w|` (m) over the plate (41 x 41 grid) and the cycle at each
        `lambda`."""
        if self.style == "graph":
            return _each(lam, functools.partial(self._ready.max_deflection, order=order))
        modes, h = self.rom.linear.modes, float(self.rom.length)
        return self._on_cycles(lam, order, 512, lambda o, _: max_deflection(
            self._states(o, order)[:, :self.rom.size], modes).max() * h)

    def cycle_guess(self, lam, order=None) -> tuple[np.ndarray, float]:
        """`(states, period)` (nondimensional) over the predicted cycle at `lambda`: a
        start for `limit_cycle(..., guess=...)`."""
        o = self._orbit(float(lam), order, 64)
        if o is None:
            raise ValueError(f"the truncated reduced dynamics (order {order or self.order}) "
                             f"has no cycle at lambda = {float(lam):.6g} (lambda_cr = "
                             f"{self.lambda_cr:.6g}).")
        return self._states(o, order), 2 * np.pi / o[2]

    def invariance_residual(self, a, lam: float, order=None) -> tuple:
        """`(F(W, mu) - DW R, F(W, mu))` at the master coordinates `a` (`(r,)` or
        `(num, r)` complex, or a scalar for one pair) and `lambda`, `(num, 2n)` each:
        the residual is zero on an invariant manifold."""
        ex, cf = self._terms(order)
        rex, rcf = self._terms(order, reduced=True)
        mu = float(self._mu(lam))
        a = np.asarray(a, complex).reshape(-1, self.pairs)
        p = np.concatenate([a, np.conj(a)], axis=1)
        z = np.real(_monomials(p, ex, mu) @ cf)
        dw = np.einsum("tkj,kl->tlj", _monomial_gradients(p, ex, mu), cf)
        rp = _monomials(p, rex, mu) @ rcf
        f = np.asarray(_field(self.jacobian, self.force, jnp.asarray(float(lam)),
                              jnp.asarray(z)))
        return f - np.real(np.einsum("tlj,tj->tl", dw, rp)), f

    def error_estimate(self, lam, order=None) -> dict:
        """Measured error estimates of the prediction at each `lambda`: `residual`,
        the largest invariance residual along the predicted cycle over the largest
        `|F|` there; `change`, `|max_deflection / max_deflection(order - 2) - 1|`
        (NaN at order 3)."""
        order = checked_order(order, self.order)

        def residual(o, lm):
            e, f = self.invariance_residual(o[0], lm, order)
            return np.linalg.norm(e, axis=1).max() / np.linalg.norm(f, axis=1).max()

        res = self._on_cycles(lam, order, 32, residual)
        change = (np.abs(self.max_deflection(lam, order) / self.max_deflection(lam, order - 2)
                         - 1) if order > 3 else np.full(np.shape(res), np.nan))
        return {"residual": res, "change": change}

    def to_dict(self) -> dict:
        return {"order": self.order, "speed": self.speed, "lambda_cr": self.lambda_cr,
                "omega": self.omega,
                "masters": [[float(s.real), float(s.imag)] for s in self.eigenvalues],
                "normal_form": {"".join(map(str, k)): np.stack([v.real, v.imag], -1).tolist()
                                for k, v in self.normal_form.items()}}


class _JacobianInLambda(eqx.Module):
    """`Gamma(V(lambda))`, `V = V_H sqrt(lambda / lambda_cr)`."""

    rom: object
    speed: float
    lambda_cr: float

    def __call__(self, lam):
        return self.rom.first_order_matrix(self.speed * jnp.sqrt(lam / self.lambda_cr))


class _FirstOrderForce(eqx.Module):
    """The reduced model's nonlinear part in first-order form, `(0, -Mh^-1 Nh(q))`."""

    rom: object

    def __call__(self, z):
        n = self.rom.size
        return jnp.concatenate([jnp.zeros(n, z.dtype),
                                -self.rom.mass_inv @ self.rom.nonlinear_force(z[:n])])


def reduced_system(rom, speed, lambda_cr) -> tuple:
    """`(A(lambda), N)` of `rom` about its Hopf point at `speed` (`hopf_manifold`)."""
    return _JacobianInLambda(rom, speed, lambda_cr), _FirstOrderForce(rom)


def manifold_of(par: dict, order: int, *, style="graph", speed=0.0, lambda_cr=0.0, jacobian=None,
                force=None, rom=None) -> HopfManifold:
    """A `HopfManifold` from `parametrise_hopf`'s dict (`lambda_cr`: its `mu_c`;
    `jacobian`, `force`: its system, for `invariance_residual`)."""
    keys = sorted(par["W"], key=lambda k: (_degree(k), k))
    rkeys = sorted(par["R"], key=lambda k: (_degree(k), k))
    return HopfManifold(
        order=order, style=style, speed=speed, lambda_cr=lambda_cr, omega=par["omega"],
        eigenvalues=np.asarray(par["eigenvalues"]), exponents=np.asarray(keys, int),
        coefficients=np.stack([par["W"][k] for k in keys]),
        reduced_exponents=np.asarray(rkeys, int),
        reduced_coefficients=np.stack([par["R"][k] for k in rkeys]),
        jacobian=jacobian, force=force, rom=rom)


def hopf_manifold(rom, point: CriticalPoint, order: int = 7, *,
                  masters: Sequence[complex] | None = None,
                  style: str = "graph") -> HopfManifold:
    """The nonlinear mode of the reduced model `rom` at the Hopf point `point`, by
    the parametrisation method to weighted order `order` (odd) over the master
    pairs, unfolded in the flow parameter `lambda` (`lambda = lambda_cr (V / V_H)^2`).

    **Arguments:** `masters`: eigenvalues (nondimensional, upper half plane, at the
    Hopf point) of the master pairs; default: the critical pair and the pairs near it
    or its harmonics in frequency (`master_eigenvalues`). `style`: `"graph"` (default)
    or `"normal"` (the complex normal form, whose amplitude series diverges for
    amplitudes of about the plate thickness).

    **Returns:** a `HopfManifold`: its `amplitude`, `frequency`, `max_deflection`
    and `error_estimate` at any `lambda` are the predictions of the truncation.

    **Raises:** `ValueError` for a point that is not a converged Hopf point, or a
    bad `order`.
    """
    vh, lam_c = hopf_parameter(rom, point)
    jac, force = reduced_system(rom, vh, lam_c)
    par = parametrise_hopf(jac, force, lam_c, 2 * rom.size, order, degree=3, masters=masters,
                           style=style)
    return manifold_of(par, order, style=style, speed=vh, lambda_cr=lam_c, jacobian=jac,
                       force=force, rom=rom)
