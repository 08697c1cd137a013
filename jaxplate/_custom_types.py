"""Numeric helpers shared across jaxplate."""

import jax
import jax.numpy as jnp
import numpy as np


@jax.jit
def _transfer(x):
    return x


def to_device(tree):
    """Host values (a pytree of NumPy arrays or numbers) as JAX arrays of their NumPy
    dtypes. Each scalar goes through a compiled identity, whose C++ dispatch is far
    cheaper than the Python path of `jax.device_put` (one trivial program per scalar
    dtype and process); the other arrays by one `jax.device_put` of them all, which
    compiles nothing per shape."""
    leaves, treedef = jax.tree.flatten(tree)
    leaves = [np.asarray(v) for v in leaves]
    out = [_transfer(v) if v.ndim == 0 else None for v in leaves]
    arrays = [i for i, v in enumerate(leaves) if v.ndim]
    for i, v in zip(arrays, jax.device_put([leaves[i] for i in arrays]) if arrays else ()):
        out[i] = v
    return jax.tree.unflatten(treedef, out)


def as_real(x):
    """`x` as a JAX array of the default real dtype (float64 when x64 is enabled).

    A Python number, NumPy value or sequence without tracers is converted on the host
    and transferred (`to_device`: `jnp.asarray` of a host value is an eagerly
    dispatched, compiled program of its own); JAX arrays and tracers go through
    `jnp.asarray`."""
    dtype = jax.dtypes.canonicalize_dtype(float)
    if isinstance(x, (int, float, np.ndarray, np.generic)) or (
        isinstance(x, (list, tuple))
        and not any(isinstance(v, jax.core.Tracer) for v in jax.tree.leaves(x))
    ):
        return to_device(np.asarray(x, dtype=dtype))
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
    return to_device(jax.tree.map(lambda v: np.asarray(v, dtype=dtype), out))
