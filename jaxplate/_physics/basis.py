"""The sine basis `psi_(i,j) = sin(i pi x/a) sin(j pi y/b)` and its inner products.

A plate basis is an `nx x ny` grid (`nx` streamwise along `x`, `ny` spanwise),
given as `modes = (nx, ny)` or `modes = n` for `n x n`. Modes are flattened with
`(i, j)` (1-based) at index `(i - 1) * ny + (j - 1)`, so a 2-D product of 1-D
matrices is a Kronecker product `kron(X, Y)`; a square set keeps the same order.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._custom_types import host_math
from .._validation import check_mode_count


def mode_shape(modes, name: str = "modes") -> tuple[int, int]:
    """`(nx, ny)` of a plate mode set given as an int `n` (`n x n`) or a pair.

    **Raises:** `ValueError` naming `name` for anything but a whole number >= 1 or
    a pair of them (zero, negative, non-integer, or not of length 2).
    """
    if isinstance(modes, (str, bytes)) or np.ndim(modes) == 0:
        try:
            n = check_mode_count(name, _python(modes))
        except ValueError as err:
            raise ValueError(
                f"{err} Pass `{name}=n` for n x n sine modes or `{name}=(nx, ny)` "
                "(streamwise x spanwise), each a whole number >= 1."
            ) from None
        return n, n
    if np.ndim(modes) != 1 or len(modes) != 2:
        raise ValueError(
            f"`{name}` must be an int n (n x n sine modes) or a pair (nx, ny) of "
            f"streamwise and spanwise mode counts, got {modes!r}."
        )
    counts = []
    for k, m in zip(("nx", "ny"), modes):
        try:
            counts.append(check_mode_count(f"{name}[{len(counts)}]", _python(m)))
        except ValueError as err:
            raise ValueError(
                f"{err} In `{name}=(nx, ny)` each count ({k} here) must be a whole "
                "number >= 1."
            ) from None
    return counts[0], counts[1]


def _python(m):
    """A NumPy scalar or 0-d array as a Python number (`check_mode_count` takes ints)."""
    return m.item() if isinstance(m, (np.generic, np.ndarray)) else m


def canonical_modes(modes, name: str = "modes") -> int | tuple[int, int]:
    """The one stored form of a mode set: `n` for a square set (`n` or `(n, n)`),
    `(nx, ny)` otherwise. Two sets are the same basis exactly when these are equal."""
    nx, ny = mode_shape(modes, name)
    return nx if nx == ny else (nx, ny)


def mode_count(modes) -> int:
    """Number of plate modes `nx * ny`."""
    nx, ny = mode_shape(modes)
    return nx * ny


def mode_label(index: int, modes) -> tuple[int, int]:
    """The `(i, j)` (1-based) of flat index `index` in the `nx x ny` basis."""
    _, ny = mode_shape(modes)
    return int(index) // ny + 1, int(index) % ny + 1


def wavenumbers_squared(a, b, modes) -> Float[Array, " n"]:
    """`k_ij^2 = (i pi/a)^2 + (j pi/b)^2` in the basis order (`nx * ny` values)."""
    nx, ny = mode_shape(modes)
    kx2 = (np.arange(1, nx + 1) * jnp.pi / a) ** 2
    ky2 = (np.arange(1, ny + 1) * jnp.pi / b) ** 2
    return (kx2[:, None] + ky2[None, :]).reshape(-1)


def sine_gram(n_rows: int, n_cols: int, length, xp=jnp) -> Float[Array, "n_rows n_cols"]:
    """`int_0^L sin(m pi x/L) sin(n pi x/L) dx = (L/2) delta_mn` (`xp`: NumPy or
    `jax.numpy`, as `host_math` passes it)."""
    return 0.5 * length * xp.eye(n_rows, n_cols, dtype=_real_dtype())


def _real_dtype():
    return jax.dtypes.canonicalize_dtype(float)


def sine_cosine_integral(m, p) -> np.ndarray:
    """`int_0^pi sin(m t) cos(p t) dt = 2 m / (m^2 - p^2)` for `m + p` odd, else 0, for
    integer arrays `m`, `p` broadcast together (Gradshteyn & Ryzhik 2.5)."""
    odd = (m + p) % 2 == 1
    return np.where(odd, 2.0 * m / np.where(odd, m * m - p * p, 1), 0.0)


def sine_derivative_1d(n_rows: int, n_cols: int) -> np.ndarray:
    """`int_0^L sin(m pi x/L) d/dx sin(n pi x/L) dx = 2 m n / (m^2 - n^2)` for `m + n`
    odd, else 0: dimensionless, `n` times `sine_cosine_integral(m, n)`."""
    n = np.arange(1, n_cols + 1)[None, :]
    return n * sine_cosine_integral(np.arange(1, n_rows + 1)[:, None], n)


def overlap_matrix(a, b, rows, cols) -> Float[Array, "rows cols"]:
    """`P[p, q] = <psi_p, psi_q>` between two sine bases (`rows`, `cols`: each an int
    `n` for `n x n` or a pair `(nx, ny)`)."""
    return host_math(lambda xp, a, b: overlap_forms(xp, a, b, rows, cols), a, b)


def derivative_matrix(a, b, rows, cols) -> Float[Array, "rows cols"]:
    """`B[p, q] = <psi_p, d/dx psi_q>` between two sine bases (as `overlap_matrix`).

    Units of length (the `y` overlap `b/2` times a dimensionless `x` factor).
    """
    return host_math(lambda xp, b: derivative_forms(xp, b, rows, cols), b)


def overlap_forms(xp, a, b, rows, cols):
    """`overlap_matrix` in `xp` (NumPy or `jax.numpy`), for a caller's `host_math`."""
    (rx, ry), (cx, cy) = mode_shape(rows, "rows"), mode_shape(cols, "cols")
    return xp.kron(sine_gram(rx, cx, a, xp), sine_gram(ry, cy, b, xp))


def derivative_forms(xp, b, rows, cols):
    """`derivative_matrix` in `xp` (NumPy or `jax.numpy`), for a caller's `host_math`."""
    (rx, ry), (cx, cy) = mode_shape(rows, "rows"), mode_shape(cols, "cols")
    bx = sine_derivative_1d(rx, cx)
    return xp.kron(xp.asarray(bx, dtype=_real_dtype()), sine_gram(ry, cy, b, xp))


@functools.cache
def _sines(count: int, points: int) -> np.ndarray:
    """`sin(i pi t)`, `i = 1..count`, at `points` equal steps of `t` in `[0, 1]`."""
    t = np.linspace(0.0, 1.0, points)
    out = np.sin(np.pi * np.outer(t, np.arange(1, count + 1)))
    out.flags.writeable = False
    return out


def deflection_grid(modes, points: int = 41):
    """`psi_(i,j)` on a `points x points` grid of the unit square, `(points^2, N)`;
    `modes` is `n` (`n x n`) or `(nx, ny)`, `N = nx ny` in the basis order."""
    nx, ny = mode_shape(modes)
    sx, sy = _sines(nx, points), _sines(ny, points)
    return np.einsum("xi,yj->xyij", sx, sy).reshape(points * points, nx * ny)


def max_deflection(theta, modes) -> np.ndarray:
    """Largest `|w|` (m) on a 41 x 41 grid of the plate for modal amplitudes `theta`
    (m, `(..., nx ny)`; `modes` is `n` or `(nx, ny)`, as `LinearModel.modes`): the
    grid of `deflection_grid`, by its two sine factors, with no second grid-sized
    array (the pages of a fresh one can cost more than the arithmetic)."""
    theta = np.asarray(theta, dtype=float)
    nx, ny = mode_shape(modes)
    with np.errstate(invalid="ignore"):  # NaN amplitudes (no cycle): NaN, as before
        w = _sines(nx, 41) @ theta.reshape(theta.shape[:-1] + (nx, ny)) @ _sines(ny, 41).T
    return np.max(np.abs(w, out=w), axis=(-2, -1))
