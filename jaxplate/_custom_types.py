"""Numeric helpers shared across jaxplate."""

import jax
import jax.numpy as jnp
import numpy as np


def as_real(x):
    """`x` as a JAX array of the default real dtype (float64 when x64 is enabled).

    A Python number or NumPy value is converted on the host and transferred
    (`jnp.asarray` of a host value is an eagerly dispatched, compiled program of its
    own); JAX arrays, tracers and sequences (which may hold tracers) go through
    `jnp.asarray`."""
    dtype = jax.dtypes.canonicalize_dtype(float)
    if isinstance(x, (int, float, np.ndarray, np.generic)):
        return jax.device_put(np.asarray(x, dtype=dtype))
    return jnp.asarray(x, dtype=dtype)
