"""Type aliases used across jaxplate (jaxtyping shapes in signatures)."""

import numpy as np
from jaxtyping import Array, ArrayLike, Float

RealScalarLike = float | int | np.floating | ArrayLike
Scalar = Float[Array, ""]

__all__ = ["Array", "ArrayLike", "Float", "RealScalarLike", "Scalar"]


def as_real(x):
    """`x` as a JAX array of the default real dtype (float64 when x64 is enabled)."""
    import jax
    import jax.numpy as jnp

    return jnp.asarray(x, dtype=jax.dtypes.canonicalize_dtype(float))
