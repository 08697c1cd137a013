"""`jit`, with XLA's compiler options where JAX takes them: a program called on
concrete arguments at the top level compiles with the options; one called inside
another trace, where JAX refuses them (the outer program compiles the whole), is
traced into it. Depends on nothing of jaxplate but the base modules `_xla_flags` and
`_validation`, so every layer may use it."""

import functools

import equinox as eqx

from ._validation import is_concrete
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
        if not is_concrete(args):
            return nested(*args, **kwargs)
        try:
            return jitted(*args, **kwargs)
        except ValueError as e:  # concrete arguments, but inside another jit's trace
            if "compiler_options" not in str(e):
                raise
            return nested(*args, **kwargs)

    call.lower = jitted.lower
    return call


__all__ = ["QUICK_COMPILE", "jit"]
