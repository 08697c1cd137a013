"""Traced programs kept across processes as StableHLO (`jax.export`), so a later
process skips tracing and lowering (JAX's persistent cache, `_app/cache.py`, keeps
XLA's work, but its key is the lowered module).

`stored(fn)` (used as `eqx.filter_jit`) keys a program by what determines it before
tracing: the code (a hash of every jaxplate source file, the versions of the
packages it traces through, Python's), the environment (the `jax.config` values
that change a trace, `XLA_FLAGS`, the backend, `EQX_ON_ERROR`), and the function
and its arguments (the tree structure, every static value by `repr` and each
array's shape, dtype and weak type). An argument whose description holds an object
address (a closure, a lambda) is not keyed: the call runs as plain
`eqx.filter_jit`, as it does inside a trace, when an output is not an array, or
when the program cannot be exported (a host callback, say).

A program is saved as `<key>.stablehlo`, written 0600: a header, the SHA-256 of
the rest, the key (a file copied from another entry is refused), the output's tree
structure as JSON (node types restricted to `_TRUSTED` modules, resolved by name)
and the serialized `jax.export.Exported`. Nothing is unpickled. A file that does
not match, fails to load, or whose program fails when run, is removed and the
program rebuilt. The store is off until `enable(path)` (the command line's cache
checks the folder's owner and mode first, `_app/cache.py`).
"""

import functools
import hashlib
import importlib
import importlib.metadata
import json
import os
import pathlib
import platform
import re
import shutil
import sys
import threading
import time

import equinox as eqx
import jax
import numpy as np

from . import _compile
from ._compile import QUICK_COMPILE
from ._validation import is_concrete

_FORMAT = b"jaxplate-program-2\n"
_PACKAGES = ("jax", "jaxlib", "equinox", "lineax", "optimistix", "diffrax", "optax",
             "jaxtyping", "numpy")
_CONFIG = ("jax_enable_x64", "jax_numpy_rank_promotion", "jax_default_matmul_precision",
           "jax_disable_most_optimizations", "jax_numpy_dtype_promotion")
#: How equinox's run-time checks run in this process (read by equinox at its import,
#: above): part of every key, since `nan` and `raise` trace different programs.
_EQX_ON_ERROR = os.environ.get("EQX_ON_ERROR", "raise")
#: Modules whose classes may appear as node types (or static values) of a stored output.
_TRUSTED = ("jaxplate.", "equinox.", "optimistix.", "lineax.", "diffrax.")



_store: pathlib.Path | None = None
#: key -> `(program, out_treedef, path)`, or None for a program that cannot be stored.
_memory: dict[str, tuple | None] = {}
_UNSEEN = object()
_lock = threading.Lock()
#: key -> the lock its builder holds.
_building: dict[str, threading.Lock] = {}
#: Counts since `enable` (tests read them): programs loaded, built, and plain calls.
stats: dict[str, int] = {"loaded": 0, "built": 0, "plain": 0}


#: A sub-folder of another code key unused for this long is removed.
_UNUSED_DAYS = 14


def enable(path) -> pathlib.Path:
    """Keep programs under the folder `path` (which must exist and be private), in a
    sub-folder named after the code key; another key's sub-folder unused for
    `_UNUSED_DAYS` is removed. **Returns:** the sub-folder in use."""
    global _store
    root = pathlib.Path(path)
    store = root / _code_key()[:24]
    store.mkdir(mode=0o700, exist_ok=True)
    os.utime(store)  # when this code last used its folder
    for other in root.iterdir():
        try:
            stale = time.time() - other.stat().st_mtime > _UNUSED_DAYS * 86400
        except OSError:
            continue
        if stale and other.is_dir() and not other.is_symlink() and other != store:
            shutil.rmtree(other, ignore_errors=True)
    with _lock:
        _store = store
        _memory.clear()
        stats.update(loaded=0, built=0, plain=0)
    return store


def disable() -> None:
    global _store
    with _lock:
        _store = None
        _memory.clear()


@functools.cache
def _code_key() -> str:
    h = hashlib.sha256()
    root = pathlib.Path(__file__).resolve().parent
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    for name in _PACKAGES:
        try:
            h.update(f"{name}={importlib.metadata.version(name)}".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{name}=none".encode())
    h.update(sys.version.encode())
    h.update(platform.machine().encode())
    return h.hexdigest()


# --- the output's tree structure as JSON ------------------------------------------


class _Probe(eqx.Module):
    x: jax.Array


#: equinox's marker for a dynamic field in a Module's node data.
_MISSING = jax.tree.structure(_Probe(np.zeros(0))).node_data()[1][0]


class _NotStorable(Exception):
    pass


def _class_name(cls) -> str:
    name = f"{cls.__module__}:{cls.__qualname__}"
    if not cls.__module__.startswith(_TRUSTED) or "<locals>" in cls.__qualname__:
        raise _NotStorable(name)
    return name


def _class(name: str):
    module, _, qualname = name.partition(":")
    if not module.startswith(_TRUSTED):
        raise _NotStorable(name)
    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    if not isinstance(obj, type):
        raise _NotStorable(name)
    return obj


def _encode(x):
    if x is None or isinstance(x, (bool, int, str)):
        return x
    if isinstance(x, float):
        return {"f": repr(x)}
    if x is _MISSING:
        return {"m": 0}
    if isinstance(x, (tuple, list)):
        return {"t" if isinstance(x, tuple) else "l": [_encode(y) for y in x]}
    if isinstance(x, type):
        return {"c": _class_name(x)}
    raise _NotStorable(type(x).__name__)


def _decode(x):
    if not isinstance(x, dict):
        return x
    (tag, value), = x.items()
    if tag == "f":
        return float(value)
    if tag == "m":
        return _MISSING
    if tag in ("t", "l"):
        items = [_decode(y) for y in value]
        return tuple(items) if tag == "t" else items
    if tag == "c":
        return _class(value)
    raise _NotStorable(tag)


_BUILTIN = {tuple: "tuple", list: "list", dict: "dict", type(None): "None"}
_LEAF = jax.tree.structure(0)


def _encode_tree(td) -> dict:
    node = td.node_data()
    if node is None:
        return {"leaf": 1}
    kind, aux = node
    name = _BUILTIN.get(kind) or _class_name(kind)
    return {"type": name, "aux": _encode(aux),
            "children": [_encode_tree(c) for c in td.children()]}


def _decode_tree(d: dict):
    if d.get("leaf"):
        return _LEAF
    names = {v: k for k, v in _BUILTIN.items()}
    kind = names.get(d["type"]) or _class(d["type"])
    aux = _decode(d["aux"])
    if kind is dict:
        aux = list(aux)
    children = [_decode_tree(c) for c in d["children"]]
    return _LEAF.from_node_data_and_children(jax.tree_util.default_registry, (kind, aux),
                                             children)


# --- keys, files, calls ---------------------------------------------------------

_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def _key(fn, dynamic, static) -> str | None:
    leaves, treedef = jax.tree.flatten(dynamic)
    static_leaves, static_def = jax.tree.flatten(static)
    parts = [
        _code_key(), f"{fn.__module__}.{fn.__qualname__}", repr(treedef), repr(static_def),
        repr(static_leaves),
        repr([(x.shape, str(x.dtype), bool(getattr(x, "weak_type", False))) for x in leaves]),
        repr([(k, _config(k)) for k in _CONFIG]), os.environ.get("XLA_FLAGS", ""),
        jax.default_backend(), _EQX_ON_ERROR,
    ]
    text = "\n".join(parts)
    if _ADDRESS.search(text):
        return None
    return hashlib.sha256(text.encode()).hexdigest()


def _config(name: str):
    try:  # the settings that are also context managers
        return getattr(jax.config, name)
    except AttributeError:
        return jax.config.read(name)


def _write(path: pathlib.Path, key: str, tree: dict, payload: bytes) -> None:
    body = key.encode() + b"\n" + json.dumps(tree).encode() + b"\n" + payload
    data = _FORMAT + hashlib.sha256(body).hexdigest().encode() + b"\n" + body
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _read(path: pathlib.Path, key: str):
    data = path.read_bytes()
    if not data.startswith(_FORMAT):
        raise _NotStorable("format")
    digest, _, body = data[len(_FORMAT):].partition(b"\n")
    if hashlib.sha256(body).hexdigest().encode() != digest:
        raise _NotStorable("hash")
    stored_key, _, rest = body.partition(b"\n")
    if stored_key != key.encode():  # another program's file under this name
        raise _NotStorable("key")
    tree, _, payload = rest.partition(b"\n")
    exported = jax.export.deserialize(bytearray(payload))
    return exported, _decode_tree(json.loads(tree))


def _remove(path: pathlib.Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def _entry(key, fn, dynamic, static, compiler_options):
    """`(compiled program, out_treedef, path)` of the program under `key`: from memory,
    from disk, or exported now (then written); None when it cannot be stored. One
    thread builds a key while the others asking for it wait."""
    with _lock:
        entry = _memory.get(key, _UNSEEN)
        store = _store
        gate = _building.setdefault(key, threading.Lock())
    if entry is not _UNSEEN or store is None:
        return None if entry is _UNSEEN else entry
    with gate:
        with _lock:
            entry = _memory.get(key, _UNSEEN)
        if entry is _UNSEEN:
            entry = _build(store / f"{key}.stablehlo", key, fn, dynamic, static,
                           compiler_options)
            with _lock:
                _memory[key] = entry  # None: not tried again in this process
    return entry


def _build(path, key, fn, dynamic, static, compiler_options):
    leaves, treedef = jax.tree.flatten(dynamic)
    specs = [jax.ShapeDtypeStruct(np.shape(x), x.dtype,
                                  weak_type=bool(getattr(x, "weak_type", False)))
             for x in leaves]
    exported = None
    if path.is_file():
        try:
            exported, out = _read(path, key)
            stats["loaded"] += 1
        except Exception:  # noqa: BLE001 - any unreadable entry is rebuilt
            _remove(path)
            exported = None
    if exported is None:
        box = {}

        def flat(*xs):
            result = fn(*eqx.combine(jax.tree.unflatten(treedef, xs), static))
            outs, box["tree"] = jax.tree.flatten(result)
            return outs

        flat.__name__ = flat.__qualname__ = fn.__name__  # names it in JAX's logs
        try:
            exported = jax.export.export(jax.jit(flat))(*specs)
            out = box["tree"]
            _write(path, key, _encode_tree(out), exported.serialize())
            stats["built"] += 1
        except Exception:  # noqa: BLE001 - not exportable: plain jit from now on
            return None

    def run(*xs):
        return exported.call(*xs)

    run.__name__ = run.__qualname__ = fn.__name__
    try:
        program = jax.jit(run, compiler_options=compiler_options).lower(*specs).compile()
    except Exception:  # noqa: BLE001 - a stored program that fails is removed
        _remove(path)
        return None
    return program, out, path


def stored(fn=None, *, compiler_options: dict | None = None):
    """`eqx.filter_jit(fn)`, with the traced program kept in the store when it is on
    (see the module docstring). Arrays (JAX or NumPy) are traced, everything else
    static, as `eqx.filter_jit`; keyword arguments are static and not stored.
    `compiler_options`: XLA's options for the program (`jax.jit`'s), e.g.
    `QUICK_COMPILE`; `stored(compiler_options=...)` is a decorator."""
    if fn is None:
        return functools.partial(stored, compiler_options=compiler_options)
    unstored = _compile.jit(fn, compiler_options=compiler_options)

    @functools.wraps(fn)
    def call(*args, **kwargs):
        if _store is None or kwargs or not is_concrete(args):
            return unstored(*args, **kwargs)
        dynamic, static = eqx.partition(args, eqx.is_array)
        key = _key(fn, dynamic, static)
        entry = None if key is None else _entry(key, fn, dynamic, static, compiler_options)
        if entry is None:
            stats["plain"] += 1
            return unstored(*args)
        program, out, path = entry
        try:
            leaves = program(*jax.tree.leaves(dynamic))
            return jax.tree.unflatten(out, leaves)
        except Exception:  # noqa: BLE001 - a stored program that fails is rebuilt
            _remove(path)
            with _lock:
                _memory.pop(key, None)
            return unstored(*args)

    call.lower = unstored.lower
    return call


__all__ = ["QUICK_COMPILE", "disable", "enable", "stats", "stored"]
