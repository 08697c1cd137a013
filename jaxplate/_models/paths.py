"""Design fields named by attribute path: `plate.h`, `fluid.rho`, `inplane_loads[0]`.

`resolve_path` turns a dotted path into a getter of the leaf and the index inside
it; `design_grid` and `parametrize` set the leaf it names with `eqx.tree_at`. It
works on any equinox pytree (any plate or fluid type).
"""

import re

import equinox as eqx
import jax.numpy as jnp

_PATH = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(\[(\d+(?:, *\d+)*)\])?$")


def resolve_path(design, path: str):
    """The getter `design -> leaf` for `path` (`plate.h`, `fluid.rho`,
    `inplane_loads[0]`, `plate.coefficients[1, 0]`), and the index tuple inside the
    leaf (or None)."""
    parts = path.split(".") if isinstance(path, str) else None
    if not parts or not all(_PATH.match(p) for p in parts):
        raise ValueError(
            f"`parameters` key {path!r} is not a path like 'plate.h', 'fluid.rho', "
            "'damping_ratio', 'inplane_loads[0]' or 'plate.coefficients[1, 0]'."
        )
    node, names = design, []
    index = None
    for i, part in enumerate(parts):
        m = _PATH.match(part)
        name = m.group(1)
        if not hasattr(node, name):
            fields = [f for f in getattr(type(node), "__dataclass_fields__", {})]
            raise ValueError(
                f"`parameters` key {path!r}: {'.'.join(names) or 'the design'} "
                f"({type(node).__name__}) has no field {name!r}; its fields are {fields}."
            )
        node = getattr(node, name)
        names.append(name)
        if m.group(3) is not None:
            if i != len(parts) - 1:
                raise ValueError(f"`parameters` key {path!r}: an index [i] only on the last "
                                 "part.")
            index = tuple(int(i) for i in m.group(3).split(","))
    if not eqx.is_array(node) or not jnp.issubdtype(node.dtype, jnp.inexact):
        raise ValueError(
            f"`parameters` key {path!r} is {type(node).__name__}, not a real array leaf "
            "of the design: only array fields can be swept (set an optional field such "
            "as damping_ratio to a number first)."
        )
    if index is None and node.ndim != 0:
        zeros = ", ".join("0" * node.ndim)
        raise ValueError(f"`parameters` key {path!r} is an array of shape {node.shape}; "
                         f"name one entry, e.g. {path}[{zeros}].")
    if index is not None and (len(index) != node.ndim
                              or any(i >= n for i, n in zip(index, node.shape))):
        raise ValueError(f"`parameters` key {path!r}: index out of range for shape "
                         f"{node.shape} (give one index per axis).")

    def get(d):
        for name in names:
            d = getattr(d, name)
        return d

    return get, index


__all__ = ["resolve_path"]
