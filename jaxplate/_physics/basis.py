"""The sine basis `psi_(i,j) = sin(i pi x/a) sin(j pi y/b)` and its inner products.

Modes are flattened with `(i, j)` (1-based) at index `(i - 1) * n_y + (j - 1)`, so a
2-D product of 1-D matrices is a Kronecker product `kron(X, Y)`.
"""

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float


def mode_numbers(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mode numbers `(i, j)` of the flattened `n x n` basis, each of shape `(n*n,)`."""
    i, j = np.meshgrid(np.arange(1, n + 1), np.arange(1, n + 1), indexing="ij")
    return i.reshape(-1), j.reshape(-1)


def sine_gram(n_rows: int, n_cols: int, length) -> Float[Array, "n_rows n_cols"]:
    """`int_0^L sin(m pi x/L) sin(n pi x/L) dx = (L/2) delta_mn`."""
    return 0.5 * length * jnp.eye(n_rows, n_cols)


def sine_derivative_1d(n_rows: int, n_cols: int) -> np.ndarray:
    """`int_0^L sin(m pi x/L) d/dx sin(n pi x/L) dx`, dimensionless (closed form).

    Equals `m n (1 - (-1)^(m+n)) / (m^2 - n^2)` for `m != n` and `0` for `m = n`
    (Gradshteyn & Ryzhik 2.5); nonzero only for `m + n` odd.
    """
    m = np.arange(1, n_rows + 1)[:, None]
    n = np.arange(1, n_cols + 1)[None, :]
    odd = (m + n) % 2 == 1
    denom = np.where(odd, m**2 - n**2, 1)
    return np.where(odd, 2.0 * m * n / denom, 0.0)


def sine_integrals_1d(n: int, length) -> Float[Array, " n"]:
    """`int_0^L sin(m pi x / L) dx = L (1 - (-1)^m) / (m pi)`."""
    m = np.arange(1, n + 1)
    return length * jnp.asarray((1.0 - (-1.0) ** m) / (m * np.pi))


def overlap_matrix(a, b, n_rows: int, n_cols: int) -> Float[Array, "rows cols"]:
    """`P[p, q] = <psi_p, psi_q>` between an `n_rows^2` and an `n_cols^2` basis."""
    return jnp.kron(sine_gram(n_rows, n_cols, a), sine_gram(n_rows, n_cols, b))


def derivative_matrix(a, b, n_rows: int, n_cols: int) -> Float[Array, "rows cols"]:
    """`B[p, q] = <psi_p, d/dx psi_q>` between an `n_rows^2` and an `n_cols^2` basis.

    Units of length (the `y` overlap `b/2` times a dimensionless `x` factor).
    """
    bx = jnp.asarray(sine_derivative_1d(n_rows, n_cols))
    return jnp.kron(bx, sine_gram(n_rows, n_cols, b))
