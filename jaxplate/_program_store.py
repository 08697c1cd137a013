"""Compiled programs kept across processes, so a second run neither traces nor lowers.

JAX's persistent compilation cache (`_app/cache.py`) saves XLA's work, but every
new process still traces each jitted function in Python and lowers it to
StableHLO, because the lowered module *is* the cache key. For the default job that
is most of a warm run (about 3.5 s of CPU for 33 programs, measured;
`benchmarks/results/default_job.md`). This module keys a program by what
determines it instead, before tracing:

- the code: a hash of every jaxplate source file, the versions of jax, jaxlib,
  equinox, lineax, optimistix, diffrax, numpy and ml_dtypes, Python's version;
- the environment: every `jax.config` value, `XLA_FLAGS`, the devices;
- the function (module and qualified name) and its arguments: the structure and
  every non-array value in full (Python scalars by `repr`, which round-trips; the
  classes and fields of `eqx.Module`s; functions by module and qualified name),
  and for each array its shape, dtype and weak type.

and keeps the compiled executable under that key
(`jax.experimental.serialize_executable`), with the non-array part of its output.
A later call with the same key loads it (a few ms) and calls it directly.

What is not keyed is not stored, never guessed: a call runs as plain
`eqx.filter_jit` / `jax.jit` (traced, lowered, compiled through JAX's caches) when
an argument holds anything the key cannot describe in full (a closure, a lambda,
an array in a static field, an unknown object), when it is called inside a trace
(the program is then part of the outer one), when the program has host
callbacks, effects or hoisted constants, or when its output's non-array part does
not pickle. A file that fails to load is removed and the program rebuilt.

The store is off until `enable(path)` (the command line turns it on beside JAX's
cache, `_app/cache.enable_compilation_cache`; `JAXPLATE_NO_CACHE=1` keeps both
off, `JAXPLATE_NO_PROGRAM_STORE=1` this one). In-process callers of the library
get plain jit unless they enable it.
"""

import contextlib
import dataclasses
import enum
import functools
import hashlib
import importlib.metadata
import inspect
import os
import pathlib
import pickle
import sys
import threading
import types
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import numpy as np
from jax.experimental import serialize_executable

_FORMAT = "jaxplate-program-1"
_PACKAGES = ("jax", "jaxlib", "equinox", "lineax", "optimistix", "diffrax", "numpy",
             "ml_dtypes")

_store: pathlib.Path | None = None
_memory: dict[str, "_Entry"] = {}
_locks: dict[str, threading.Lock] = {}
_guard = threading.Lock()
#: Counts since `enable` (what tests and benchmarks read): programs loaded from
#: disk, built and written, and calls that ran as plain jit (with the reason).
stats: dict[str, Any] = {"loaded": 0, "built": 0, "plain": {}}


def enable(path) -> pathlib.Path:
    """Keep compiled programs in the directory `path` (created if needed) from now
    on. **Returns:** the directory."""
    global _store
    path = pathlib.Path(path)
    path.mkdir(parents=True, exist_ok=True)
    with _guard:
        _store = path
        _memory.clear()
        stats.update(loaded=0, built=0, plain={})
    return path


def disable() -> None:
    """Stop using the store (programs already loaded are dropped too)."""
    global _store
    with _guard:
        _store = None
        _memory.clear()


def enabled() -> pathlib.Path | None:
    """The store's directory, or None when it is off."""
    return _store


class _NotKeyed(Exception):
    """An argument the key cannot describe in full."""


@functools.lru_cache(maxsize=1)
def _code_key() -> str:
    """Hash of the jaxplate sources and the versions of what they run on."""
    h = hashlib.sha256(_FORMAT.encode())
    root = pathlib.Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    for name in _PACKAGES:
        try:
            version = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            version = "absent"
        h.update(f"{name}={version};".encode())
    h.update(sys.version.encode())
    return h.hexdigest()


def _environment_key() -> str:
    """Every `jax.config` value (x64, optimisation level, promotion rules, ...),
    `XLA_FLAGS` and the devices: read at each call, since they can change."""
    from jax._src import config as jax_config

    config = sorted((k, repr(v)) for k, v in jax.config.values.items())
    # trace_context(): the thread-local settings too (`with jax.default_matmul_precision`)
    # (its axis environment is an object without a value repr, empty outside traces,
    # where alone the store is used).
    context = [type(v).__qualname__ if " at 0x" in repr(v) else repr(v)
               for v in jax_config.trace_context()]
    config.append(("trace_context", repr(context)))
    devices = [(d.platform, d.device_kind, d.id) for d in jax.devices()]
    return repr((config, os.environ.get("XLA_FLAGS", ""), devices,
                 jax.devices()[0].client.platform_version))


#: Packages whose code the key covers (jaxplate's by its sources, the others by
#: their versions): functions and classes from anywhere else (a user's script)
#: could change without changing the key, so they are not keyed.
_KEYED = ("jaxplate", *_PACKAGES, "builtins", "math", "operator", "functools")


def _name(obj) -> str:
    """`module:qualname` of a module-level function or class of a keyed package."""
    module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    if not module or not qualname or "<" in qualname:
        raise _NotKeyed(f"{obj!r} is not a module-level function or class")
    if module.split(".")[0] not in _KEYED:
        raise _NotKeyed(f"{module}.{qualname} is outside the code the key covers")
    return f"{module}:{qualname}"


def _qualified(obj) -> str:
    """`_name(obj)`, for an object its module gives back by that name."""
    name = _name(obj)
    module, qualname = obj.__module__, obj.__qualname__
    found = sys.modules.get(module)
    for part in qualname.split("."):
        found = getattr(found, part, None)
    if found is not obj and getattr(found, "__wrapped__", None) is not obj:
        raise _NotKeyed(f"{module}.{qualname} is not {obj!r}")
    return name


def _aval(x) -> str:
    weak = bool(getattr(x, "weak_type", False)) or type(x) in (int, float, complex, bool)
    return f"A{tuple(np.shape(x))}{np.result_type(x)}{'w' if weak else ''}"


def _describe(x, out: list, traced: Callable[[Any], bool], in_static: bool = False) -> None:
    """Append to `out` a description of `x` that determines the program: arrays
    (`traced(x)` true) by aval, everything else in full. Raises `_NotKeyed` for
    anything it cannot describe in full."""
    if not in_static and traced(x):
        out.append(_aval(x))
    elif x is None or x is Ellipsis or type(x) in (bool, int, float, complex, str, bytes):
        out.append(f"{type(x).__name__}:{x!r}")
    elif isinstance(x, (np.ndarray, np.generic, jax.Array)):
        raise _NotKeyed("an array where the program takes a constant (a static field)")
    elif type(x) in (tuple, list):
        out.append(f"{type(x).__name__}{len(x)}(")
        for item in x:
            _describe(item, out, traced, in_static)
        out.append(")")
    elif type(x) is dict:
        out.append(f"dict{len(x)}(")
        for k in sorted(x, key=repr):
            _describe(k, out, traced, True)
            _describe(x[k], out, traced, in_static)
        out.append(")")
    elif isinstance(x, eqx.Module):
        out.append(f"M{_qualified(type(x))}(")
        for f in dataclasses.fields(x):
            out.append(f.name + "=")
            _describe(getattr(x, f.name), out, traced,
                      in_static or bool(f.metadata.get("static", False)))
        out.append(")")
    elif isinstance(x, tuple) and hasattr(type(x), "_fields"):  # a namedtuple
        out.append(f"T{_qualified(type(x))}(")
        for item in x:
            _describe(item, out, traced, in_static)
        out.append(")")
    elif isinstance(x, (types.FunctionType, types.BuiltinFunctionType, type, np.ufunc)):
        # Only what its module gives back by name: defined by the code (a closure or
        # lambda made at run time is not, and `_qualified` refuses it).
        out.append(f"F{_qualified(x)}")
    elif isinstance(x, enum.Enum):
        out.append(f"E{_qualified(type(x))}.{x.name}")
    elif isinstance(x, (frozenset, set)):
        parts = []
        for item in x:
            sub: list = []
            _describe(item, sub, traced, True)
            parts.append("".join(sub))
        out.append(f"{type(x).__name__}({','.join(sorted(parts))})")
    elif isinstance(x, functools.partial):
        out.append("partial(")
        _describe(x.func, out, traced, True)
        _describe(x.args, out, traced, True)
        _describe(x.keywords, out, traced, True)
        out.append(")")
    elif isinstance(x, np.dtype):
        out.append(f"D{x.str}")
    else:
        raise _NotKeyed(f"cannot describe a {type(x).__qualname__}")


@functools.lru_cache(maxsize=1)
def _runtime_ready() -> str | None:
    """Prepare what a loaded executable calls but only lowering sets up, or say
    why the store cannot be used. LAPACK's entry points (the eigensolvers,
    Cholesky, LU) are bound when a linear-algebra operation is first lowered; an
    executable loaded without any lowering would jump through an unbound pointer
    (a segfault, seen). Only the CPU backend is supported: other backends may set
    up more at lowering time."""
    if jax.default_backend() != "cpu":
        return f"the store is used on the CPU only (backend {jax.default_backend()!r})"
    try:
        from jax._src.lax import linalg
    except ImportError:
        return "this JAX has no jax._src.lax.linalg"
    if not hasattr(linalg, "initialize_lapack"):
        return "this JAX has no linalg.initialize_lapack"
    linalg.initialize_lapack()
    return None


def _inside_trace() -> bool:
    from jax._src import core

    return not core.trace_state_clean()


@dataclasses.dataclass(frozen=True)
class _Entry:
    compiled: Any  # jax.stages.Compiled taking the flat dynamic leaves
    skeleton: Any  # the output's array part, arrays replaced by 0 (for its structure)
    static: Any  # the output's non-array part (eqx.partition)

    def __call__(self, leaves):
        out = self.compiled(*leaves)
        treedef = jax.tree_util.tree_structure(self.skeleton)
        return eqx.combine(jax.tree_util.tree_unflatten(treedef, out), self.static)


def _lock(key: str) -> threading.Lock:
    with _guard:
        return _locks.setdefault(key, threading.Lock())


def _plain(reason: str) -> None:
    with _guard:
        stats["plain"][reason] = stats["plain"].get(reason, 0) + 1


def _stored(fn: Callable, plain: Callable, split: Callable) -> Callable:
    """`plain` (the jitted `fn`), with the store in front of it. `split(args,
    kwargs)` returns `(dynamic, rebuild, describe)`: the traced pytree, the function
    giving `(args, kwargs)` back from it, and the description for the key."""
    @functools.wraps(fn)
    def call(*args, **kwargs):
        if _store is None:
            return plain(*args, **kwargs)
        if (why := _runtime_ready()) is not None:
            _plain(why)
            return plain(*args, **kwargs)
        try:
            name = _qualified(fn)
            dynamic, rebuild, parts = split(args, kwargs)
        except _NotKeyed as e:
            _plain(f"{fn.__module__}.{fn.__qualname__}: {e}")
            return plain(*args, **kwargs)
        leaves, treedef = jax.tree_util.tree_flatten(dynamic)
        if any(isinstance(x, jax.core.Tracer) for x in leaves) or _inside_trace():
            return plain(*args, **kwargs)
        key = hashlib.sha256("\x1f".join(
            [_code_key(), _environment_key(), name, *parts]).encode()).hexdigest()
        entry = _memory.get(key)
        if entry is None:
            with _lock(key):
                entry = _memory.get(key) or _load(key) or _build(
                    key, fn, name, leaves, treedef, rebuild)
        try:
            return entry(leaves)
        except jax.errors.JaxRuntimeError as e:
            if not str(e).startswith("NOT_FOUND"):
                raise
            # A kept executable that lacks code it calls (module docstring of
            # `_fresh_compilation`): drop it, and run this call as plain jit.
            _memory.pop(key, None)
            if _store is not None:
                (_store / f"{key}.pkl").unlink(missing_ok=True)
            _plain(f"{name}: a kept program failed to run ({e}); removed")
            return plain(*args, **kwargs)

    call.__wrapped_plain__ = plain
    return call


def _load(key: str):
    path = _store / f"{key}.pkl" if _store is not None else None
    if path is None or not path.exists():
        return None
    try:
        with open(path, "rb") as f:
            payload, in_tree, out_tree, skeleton, static = pickle.load(f)
        compiled = serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
    except Exception:  # noqa: BLE001 - a damaged or foreign file: rebuild it
        path.unlink(missing_ok=True)
        return None
    entry = _Entry(compiled, skeleton, static)
    _memory[key] = entry
    with _guard:
        stats["loaded"] += 1
    return entry


def _build(key, fn, name, leaves, treedef, rebuild):
    box = []

    def flat(*flat_leaves):
        args, kwargs = rebuild(jax.tree_util.tree_unflatten(treedef, flat_leaves))
        out_dynamic, out_static = eqx.partition(fn(*args, **kwargs), eqx.is_array)
        box.append((out_dynamic, out_static))
        return tuple(jax.tree_util.tree_leaves(out_dynamic))

    flat.__name__ = flat.__qualname__ = fn.__name__  # the program's name, as with jit
    lowered = jax.jit(flat).lower(*leaves)
    fresh = _fresh_compilation()
    with fresh if fresh is not None else contextlib.nullcontext():
        compiled = lowered.compile()
    out_dynamic, out_static = box[-1]
    entry = _Entry(compiled, jax.tree_util.tree_map(lambda _: 0, out_dynamic), out_static)
    reason = _unstorable(lowered) or (
        None if fresh is not None else "this JAX cannot compile past its persistent cache")
    if reason is None:
        try:
            payload, in_tree, out_tree = serialize_executable.serialize(compiled)
            blob = pickle.dumps((payload, in_tree, out_tree, entry.skeleton, entry.static))
        except Exception as e:  # noqa: BLE001 - hoisted constants, unpicklable output, ...
            reason = f"does not serialise ({type(e).__name__})"
    if reason is not None:
        _plain(f"{name}: {reason}")
        _memory[key] = entry  # this process still skips re-tracing it
        return entry
    path = _store / f"{key}.pkl"
    tmp = path.with_suffix(f".tmp{os.getpid()}.{threading.get_ident()}")
    try:
        tmp.write_bytes(blob)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
    _memory[key] = entry
    with _guard:
        stats["built"] += 1
    return entry


def _fresh_compilation():
    """A context in which this thread compiles without JAX's persistent cache, or
    None. An executable JAX loaded from its cache serialises without its kernels'
    code: loaded in another process it fails with "NOT_FOUND: Function ... not
    found" (seen with jax 0.10.2 on the CPU), so what the store keeps is always
    compiled afresh."""
    from jax._src import config as jax_config

    state = getattr(jax_config, "enable_compilation_cache", None)
    try:
        return state(False)
    except TypeError:  # not a context-manager state in this JAX
        return None


def _unstorable(lowered) -> str | None:
    """Why a program cannot be kept (host callbacks, effects), or None."""
    args = getattr(getattr(lowered, "_lowering", None), "compile_args", None)
    if args is None:
        return "this JAX's lowering cannot be inspected"
    if args.get("host_callbacks"):
        return "host callbacks"
    if args.get("ordered_effects") or args.get("unordered_effects"):
        return "effects"
    return None


def _filter_split(args, kwargs):
    parts: list = []
    _describe((args, kwargs), parts, eqx.is_array)
    dynamic, static = eqx.partition((args, kwargs), eqx.is_array)
    return dynamic, lambda dyn: eqx.combine(dyn, static), parts


def filter_jit(fn: Callable) -> Callable:
    """`eqx.filter_jit(fn)` (arrays traced, everything else static), with its
    compiled program kept in the store when the store is on (module docstring)."""
    return _stored(fn, eqx.filter_jit(fn), _filter_split)


def jit(fn: Callable | None = None, *, static_argnums=(), static_argnames=()) -> Callable:
    """`jax.jit(fn, static_argnums=..., static_argnames=...)` (every leaf of the
    other arguments traced, Python scalars weakly typed), with its compiled program
    kept in the store when the store is on (module docstring)."""
    if fn is None:
        return functools.partial(jit, static_argnums=static_argnums,
                                 static_argnames=static_argnames)
    nums = (static_argnums,) if isinstance(static_argnums, int) else tuple(static_argnums)
    names = (static_argnames,) if isinstance(static_argnames, str) else tuple(static_argnames)
    # As jax.jit: a static argument is static whether passed by position or name.
    params = list(inspect.signature(fn).parameters)
    nums = tuple(sorted({*nums, *(params.index(n) for n in names if n in params)}))
    names = tuple({*names, *(params[i] for i in nums if i < len(params))})

    def split(args, kwargs):
        static_args = {i: a for i, a in enumerate(args) if i in nums}
        static_kwargs = {k: v for k, v in kwargs.items() if k in names}
        dynamic = ([a for i, a in enumerate(args) if i not in nums],
                   {k: v for k, v in kwargs.items() if k not in names})
        parts: list = [f"n{len(args)}"]
        _describe((static_args, static_kwargs), parts, lambda x: False, True)
        _describe(dynamic, parts, eqx.is_array_like)

        def rebuild(dyn):
            positional, keywords = iter(dyn[0]), dict(dyn[1])
            full = [static_args[i] if i in static_args else next(positional)
                    for i in range(len(args))]
            return full, {**keywords, **static_kwargs}

        return dynamic, rebuild, parts

    plain = jax.jit(fn, static_argnums=nums, static_argnames=names)
    return _stored(fn, plain, split)


__all__ = ["disable", "enable", "enabled", "filter_jit", "jit", "stats"]
