"""Numeric helpers shared across jaxplate."""

import jax
import jax.numpy as jnp
import numpy as np


def as_real(x):
    """`x` as a JAX array of the default real dtype (float64 when x64 is enabled).

    A Python number, NumPy value or sequence without tracers is converted on the host
    and transferred (`jnp.asarray` of a host value is an eagerly dispatched, compiled
    program of its own); JAX arrays and tracers go through `jnp.asarray`."""
    dtype = jax.dtypes.canonicalize_dtype(float)
    if isinstance(x, (int, float, np.ndarray, np.generic)) or (
        isinstance(x, (list, tuple))
        and not any(isinstance(v, jax.core.Tracer) for v in jax.tree.leaves(x))
    ):
        return jax.device_put(np.asarray(x, dtype=dtype))
    return jnp.asarray(x, dtype=dtype)


def host_math(fn, *args):
    """`fn(xp, *args)`. With no tracer among the leaves of `args`: in NumPy (`xp = np`,
    the arguments as NumPy arrays of the default real dtype), the result transferred
    to the device, so that a closed form of concrete inputs dispatches no JAX
    operation (each would be a program compiled per primitive and shape on a cold
    start). Otherwise in JAX (`xp = jnp`), traced. Write powers as products
    (`a * a * a`): both then do the same IEEE operations."""
    if any(isinstance(v, jax.core.Tracer) for v in jax.tree.leaves(args)):
        return fn(jnp, *args)
    dtype = jax.dtypes.canonicalize_dtype(float)
    out = fn(np, *jax.tree.map(lambda v: np.asarray(v, dtype=dtype), args))
    return jax.tree.map(lambda v: jax.device_put(np.asarray(v, dtype=dtype)), out)
