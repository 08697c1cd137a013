"""Input checks shared by the physical objects and the analyses.

These checks run on concrete values and raise `ValueError` at once, naming the
argument. Under `jax.jit`, `jax.grad` or `jax.vmap` the values are tracers and are
skipped here; the conditions that matter there are enforced at run time with
`eqx.error_if` where the values are used (`checked_value`: `Plate.checked`, the
fluids' `checked`, the spectrum's and `simulate`'s finite speeds and states).
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._custom_types import as_real


def is_concrete(x) -> bool:
    """True when `x` holds real numbers (not a JAX tracer)."""
    leaves = jax.tree_util.tree_leaves(x)
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in leaves)


def _fmt(value) -> str:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return repr(value)
    return repr(float(arr)) if arr.ndim == 0 else np.array2string(arr)


def _values(name: str, value) -> np.ndarray | None:
    if value is None or isinstance(value, (bool, np.bool_)):
        raise ValueError(f"`{name}` must be a real number, got {value!r}.")
    if not is_concrete(value):
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"`{name}` must be a real number, got {_fmt(value)} of type "
            f"{type(value).__name__}."
        ) from None
    if not np.isfinite(arr).all():
        raise ValueError(f"`{name}` must be finite, got {_fmt(value)}.")
    return arr


def check_not_text(name: str, value, owner: str = "") -> None:
    """Refuse a string, bool, None or dict where a number is expected (NumPy would
    silently parse `"0.02"` and take True as 1). **Raises:** `ValueError` naming `name` (and
    its `owner`, e.g. `Ply`)."""
    who = f"{owner} " if owner else ""
    if value is None or isinstance(value, (bool, np.bool_, dict)):
        raise ValueError(f"{who}`{name}` must be a real number, got {value!r}.")
    if isinstance(value, (str, bytes)):
        raise ValueError(
            f"{who}`{name}` must be a real number (or array), got the string {value!r}: "
            f"pass a number (e.g. {name}=float(...)), not text."
        )


def check_positive(name: str, value, unit: str = "") -> None:
    """Raise `ValueError` unless `value` is finite and > 0."""
    arr = _values(name, value)
    if arr is not None and not (arr > 0).all():
        u = f" {unit}" if unit else ""
        raise ValueError(
            f"`{name}` must be positive, got {_fmt(value)}{u}. Pass a value > 0 in SI "
            "units."
        )


def check_nonnegative(name: str, value, unit: str = "") -> None:
    """Raise `ValueError` unless `value` is finite and >= 0."""
    arr = _values(name, value)
    if arr is not None and not (arr >= 0).all():
        u = f" {unit}" if unit else ""
        raise ValueError(f"`{name}` must be >= 0, got {_fmt(value)}{u}.")


def check_finite(name: str, value) -> None:
    """Raise `ValueError` unless `value` is finite."""
    _values(name, value)


def check_open_interval(name: str, value, lo: float, hi: float) -> None:
    """Raise `ValueError` unless lo < value < hi."""
    arr = _values(name, value)
    if arr is not None and not ((arr > lo) & (arr < hi)).all():
        raise ValueError(
            f"`{name}` must lie strictly between {lo} and {hi}, got {_fmt(value)}."
        )


def check_count(name: str, value, what: str = "a whole number") -> int:
    """Return `value` as an int >= 1, else raise `ValueError` naming `what` it counts."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f"`{name}` must be {what} (an int >= 1), got {value!r}.")
    if value < 1:
        raise ValueError(f"`{name}` must be at least 1 ({what}), got {value}.")
    return int(value)


def check_mode_count(name: str, value) -> int:
    """Return `value` as an int >= 1 sine modes per direction, else raise `ValueError`."""
    return check_count(name, value, "the number of sine modes per direction")


def real_pair(name: str, value, what: str):
    """`value` as a finite real array of shape `(2,)`, else `ValueError` naming `name`
    and saying `what` the pair is."""
    try:
        k = as_real(value)
    except (TypeError, ValueError):
        k = None
    if k is None or k.shape != (2,):
        raise ValueError(f"`{name}` must be a pair {what}, got {value!r}.")
    check_finite(name, k)
    return k


def checked_input(name: str, x, unit: str = "", *, nonnegative: bool = False,
                  message: str | None = None):
    """`x` checked finite (and >= 0 if `nonnegative`): at once when concrete
    (`check_finite`, `check_nonnegative`), at run time when traced (`eqx.error_if`,
    with `message` if given)."""
    if is_concrete(x):
        if nonnegative:
            check_nonnegative(name, x, unit)
        else:
            check_finite(name, x)
        return x
    x = as_real(x)
    ok = jnp.isfinite(x) & (x >= 0) if nonnegative else jnp.isfinite(x)
    need = "finite and >= 0" if nonnegative else "finite"
    u = f" ({unit})" if unit else ""
    return checked_value(x, jnp.all(ok), message or f"`{name}` must be {need}{u}.")


def checked_value(x, ok, message: str):
    """`x` as a real array that raises `message` at run time where `ok` is False
    (`eqx.error_if`): the form of the checks above for traced values."""
    return eqx.error_if(as_real(x), ~jnp.asarray(ok), message)


def checked_positive(x, message: str):
    """`checked_value` for a finite, positive `x`."""
    x = as_real(x)
    return checked_value(x, jnp.isfinite(x) & (x > 0), message)
