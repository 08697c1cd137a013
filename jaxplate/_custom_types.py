"""Numeric helpers shared across jaxplate."""

import jax
import jax.numpy as jnp


def as_real(x):
    """`x` as a JAX array of the default real dtype (float64 when x64 is enabled)."""
    return jnp.asarray(x, dtype=jax.dtypes.canonicalize_dtype(float))
