"""`jit`, with XLA's compiler options where JAX takes them: a program called on
concrete arguments at the top level compiles with the options; one called inside
another trace, where JAX refuses them (the outer program compiles the whole), is
traced into it. Depends on nothing of jaxplate but `_xla_flags`, so every layer may
use it."""

import functools

import equinox as eqx
import jax

from ._xla_flags import QUICK_COMPILE


def jit(fn=None, *, compiler_options: dict | None = None):
    """`eqx.filter_jit(fn, compiler_options=compiler_options)`, traced without the
    options inside another trace; a decorator when `fn` is None. `compiler_options`:
    e.g. `QUICK_COMPILE`, for small programs that run a few times."""
    if fn is None:
        return functools.partial(jit, compiler_options=compiler_options)
    jitted = eqx.filter_jit(fn, compiler_options=compiler_options)
    if compiler_options is None:
        return jitted
    nested = eqx.filter_jit(fn)

    @functools.wraps(fn)
    def call(*args, **kwargs):
        if traced(args):
            return nested(*args, **kwargs)
        try:
            return jitted(*args, **kwargs)
        except ValueError as e:  # concrete arguments, but inside another jit's trace
            if "compiler_options" not in str(e):
                raise
            return nested(*args, **kwargs)

    call.lower = jitted.lower
    return call


def traced(args) -> bool:
    """Whether any leaf of `args` is a tracer."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(args))


__all__ = ["QUICK_COMPILE", "jit", "traced"]
