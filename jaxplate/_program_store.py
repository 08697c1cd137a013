"""Compiled programs kept across processes, so a second run neither traces nor lowers.

JAX's persistent compilation cache (`_app/cache.py`) saves XLA's work, but every
new process still traces each jitted function in Python and lowers it to
StableHLO, because the lowered module *is* the cache key. For the default job that
is most of a warm run (about 3.5 s of CPU for 33 programs, measured;
`benchmarks/results/default_job.md`). This module keys a program by what
determines it instead, before tracing:

- the code: a hash of every jaxplate source file, the versions of jax, jaxlib,
  equinox, lineax, optimistix, diffrax, optax, jaxtyping, numpy and ml_dtypes,
  Python's version;
- the environment: every `jax.config` value (and the thread's trace-time
  settings), `XLA_FLAGS`, the devices, the processor's model and features;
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
get plain jit unless they enable it. Like JAX's cache, the folder holds executable
code and pickles: it must be the user's own (`XDG_CACHE_HOME`), never shared with
someone untrusted.
"""

import dataclasses
import enum
import functools
import hashlib
import importlib.metadata
import inspect
import os
import pathlib
import pickle
import platform
import shutil
import sys
import threading
import time
import types
import weakref
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import numpy as np
from jax.experimental import serialize_executable

_FORMAT = "jaxplate-program-1"
_PACKAGES = ("jax", "jaxlib", "equinox", "lineax", "optimistix", "diffrax", "optax",
             "jaxtyping", "numpy", "ml_dtypes")

_store: pathlib.Path | None = None
_memory: dict[str, "_Entry"] = {}
_locks: dict[str, threading.Lock] = {}
_guard = threading.Lock()
#: Counts since `enable` (what tests and benchmarks read): programs loaded from
#: disk, built and written, and calls that ran as plain jit (with the reason).
stats: dict[str, Any] = {"loaded": 0, "built": 0, "plain": {}}


#: A folder of the store unused (not enabled) for this long is removed.
_UNUSED_DAYS = 14


def enable(path) -> pathlib.Path:
    """Keep compiled programs under the directory `path` (created if needed) from
    now on, in a folder named after the code key (jaxplate's sources and the
    versions beneath them): another version's folder is removed once it has not been
    used for 14 days. **Returns:** the folder in use."""
    global _store, _manifest
    root = pathlib.Path(path)
    store = root / _code_key()[:24]
    store.mkdir(parents=True, exist_ok=True)
    os.utime(store)  # when this version last used its folder
    for other in root.iterdir():
        try:
            stale = time.time() - other.stat().st_mtime > _UNUSED_DAYS * 86400
        except OSError:
            continue
        if other.is_dir() and other != store and stale:
            shutil.rmtree(other, ignore_errors=True)
    with _guard:
        _store = store
        _manifest = None
        _memory.clear()
        stats.update(loaded=0, built=0, plain={})
    return store


def disable() -> None:
    """Stop using the store (programs already loaded are dropped too)."""
    global _store, _manifest
    with _guard:
        _store = None
        _manifest = None
        _memory.clear()


# What `prefetch` loads: the programs that the last process with the same tag
# called, in the order it first called them (`<store>/manifests/<tag hash>`).
_manifest: pathlib.Path | None = None
_used: dict[str, str] = {}  # key -> name, of the programs called since `prefetch`
_recorded: dict[str, str] = {}  # the manifest as `prefetch` read it


def prefetch(tag: str) -> threading.Thread | None:
    """Start loading, in a background thread, the programs that the last process
    which called `prefetch` with this `tag` used (the command line's tag is its
    command and arguments), and record this process's for the next one
    (`save_manifest`). A call for a program being loaded waits for it.

    Loading an executable is mostly XLA's work, done without Python's interpreter
    lock: about 0.4 s of the default job's warm run, which then overlaps the
    imports and the first analyses instead of preceding each first call.
    **Returns:** the thread (None when the store is off or nothing is recorded)."""
    global _manifest
    store = _store
    if store is None:
        return None
    path = store / "manifests" / hashlib.sha256(tag.encode()).hexdigest()[:24]
    try:
        lines = path.read_text().splitlines()
    except OSError:
        lines = []
    recorded = dict(line.split(" ", 1) for line in lines if " " in line)
    with _guard:
        _manifest = path
        _used.clear()
        _recorded.clear()
        _recorded.update(recorded)
    if not recorded:
        return None

    def load_all():
        if _runtime_ready() is not None:
            return
        for key, name in recorded.items():
            with _lock(key):
                if _store is store and key not in _memory:
                    _load(key, name)

    thread = threading.Thread(target=load_all, daemon=True, name="jaxplate-prefetch")
    thread.start()
    return thread


def save_manifest() -> None:
    """Write the programs this process called since `prefetch` as its tag's manifest,
    if they differ from the one it read."""
    with _guard:
        path, used = _manifest, dict(_used)
    if path is None or not used or used == _recorded:
        return
    try:
        path.parent.mkdir(exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text("".join(f"{k} {v}\n" for k, v in used.items()))
        os.replace(tmp, path)
    except OSError:
        pass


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
    """Every `jax.config` value (x64, optimisation level, promotion rules, ...), the
    thread's trace-time settings, `XLA_FLAGS` and the devices: read at each call,
    since they can change; the text is formed once per distinct setting."""
    from jax._src import config as jax_config

    snapshot = (tuple(jax.config.values.values()), jax_config.trace_context(),
                os.environ.get("XLA_FLAGS", ""))
    try:
        return _environments[snapshot]
    except (KeyError, TypeError):  # new, or a setting that does not hash
        pass
    config = sorted((k, repr(v)) for k, v in jax.config.values.items())
    # trace_context(): the thread-local settings too (`with jax.default_matmul_precision`)
    # (its axis environment is an object without a value repr, empty outside traces,
    # where alone the store is used).
    context = [type(v).__qualname__ if " at 0x" in repr(v) else repr(v)
               for v in jax_config.trace_context()]
    devices = [(d.platform, d.device_kind, d.id) for d in jax.devices()]
    text = repr((config, context, snapshot[2], devices, _host(),
                 jax.devices()[0].client.platform_version))
    try:
        _environments[snapshot] = text
    except TypeError:
        pass
    return text


_environments: dict = {}


@functools.lru_cache(maxsize=1)
def _host() -> str:
    """The processor: XLA compiles for the host's instruction set, so a cache folder
    shared between machines (a network home) must not hand one machine's code to
    another. Its model and feature flags from /proc/cpuinfo where there is one."""
    try:
        with open("/proc/cpuinfo") as f:
            lines = [line for line in f if line.startswith(("model name", "flags"))]
        info = "".join(sorted(set(lines)))
    except OSError:
        info = ""
    return hashlib.sha256(
        f"{platform.machine()}|{platform.processor()}|{info}".encode()).hexdigest()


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
    if type(x) in (int, float, complex, bool):  # weakly typed; its dtype follows x64
        return f"S{type(x).__name__}"
    dtype = x.dtype
    name = _dtype_names.get(dtype) or _dtype_names.setdefault(dtype, dtype.name)
    return f"A{x.shape}{name}{'w' if getattr(x, 'weak_type', False) else ''}"


_dtype_names: dict = {}


@functools.cache
def _layout(cls) -> tuple[str, tuple[tuple[str, bool], ...]]:
    """A Module class's name and its fields, each with whether it is static."""
    return _qualified(cls), tuple((f.name, bool(f.metadata.get("static", False)))
                                  for f in dataclasses.fields(cls))


def _describe(x, out: list, traced: Callable[[Any], bool], in_static: bool = False) -> bool:
    """Append to `out` a description of `x` that determines the program: arrays
    (`traced(x)` true) by aval, everything else in full. Raises `_NotKeyed` for
    anything it cannot describe in full. **Returns:** whether nothing in `x` can
    change in place (no list, dict, set or NumPy array), so that its description
    may be reused while the object lives (`_described`)."""
    if not in_static and traced(x):
        out.append(_aval(x))
        return not isinstance(x, np.ndarray)  # NumPy arrays can be reshaped in place
    if x is None or x is Ellipsis or type(x) in (bool, int, float, complex, str, bytes):
        out.append(f"{type(x).__name__}:{x!r}")
        return True
    if isinstance(x, (np.ndarray, np.generic, jax.Array)):
        raise _NotKeyed("an array where the program takes a constant (a static field)")
    if type(x) in (tuple, list):
        out.append(f"{type(x).__name__}{len(x)}(")
        frozen = type(x) is tuple
        for item in x:
            frozen &= _describe(item, out, traced, in_static)
        out.append(")")
        return frozen
    if type(x) is dict:
        out.append(f"dict{len(x)}(")
        for k in sorted(x, key=repr):
            _describe(k, out, traced, True)
            _describe(x[k], out, traced, in_static)
        out.append(")")
        return False
    if isinstance(x, eqx.Module):
        # The same model goes into many calls (the stability map's hundreds of
        # sweeps): its description is kept while it lives, unless part of it could
        # change in place.
        memo = _described.get(id(x))
        if memo is not None and memo[0]() is x and memo[1] is traced and memo[2] == in_static:
            out.extend(memo[3])
            return True
        start = len(out)
        cls, fields = _layout(type(x))
        out.append(f"M{cls}(")
        values = object.__getattribute__(x, "__dict__")  # skips eqx's method wrapping
        frozen = True
        for field, static in fields:
            out.append(field + "=")
            value = values[field] if field in values else getattr(x, field)
            frozen &= _describe(value, out, traced, in_static or static)
        out.append(")")
        if frozen:
            try:
                ref = weakref.ref(x, lambda _, k=id(x): _described.pop(k, None))
            except TypeError:  # not weakly referenceable: described every time
                return True
            _described[id(x)] = (ref, traced, in_static, out[start:])
        return frozen
    if isinstance(x, tuple) and hasattr(type(x), "_fields"):  # a namedtuple
        out.append(f"T{_qualified(type(x))}(")
        frozen = True
        for item in x:
            frozen &= _describe(item, out, traced, in_static)
        out.append(")")
        return frozen
    if isinstance(x, (types.FunctionType, types.BuiltinFunctionType, type, np.ufunc)):
        # Only what its module gives back by name: defined by the code (a closure or
        # lambda made at run time is not, and `_qualified` refuses it).
        out.append(f"F{_qualified(x)}")
        return True
    if isinstance(x, enum.Enum):
        out.append(f"E{_qualified(type(x))}.{x.name}")
        return True
    if isinstance(x, (frozenset, set)):
        parts = []
        for item in x:
            sub: list = []
            _describe(item, sub, traced, True)
            parts.append("".join(sub))
        out.append(f"{type(x).__name__}({','.join(sorted(parts))})")
        return type(x) is frozenset
    if isinstance(x, functools.partial):
        out.append("partial(")
        _describe(x.func, out, traced, True)
        _describe(x.args, out, traced, True)
        _describe(x.keywords, out, traced, True)
        out.append(")")
        return False  # its arguments can be rebound
    if isinstance(x, np.dtype):
        out.append(f"D{x.str}")
        return True
    raise _NotKeyed(f"cannot describe a {type(x).__qualname__}")


#: id -> (weak reference, traced, in_static, description) of Modules described.
_described: dict[int, tuple] = {}


def _runtime_ready() -> str | None:
    with _ready_lock:  # the prefetching thread and a caller may both ask first
        return _runtime_ready_once()


_ready_lock = threading.Lock()


@functools.lru_cache(maxsize=1)
def _runtime_ready_once() -> str | None:
    """Prepare what a loaded executable calls but only lowering sets up, or say
    why the store cannot be used. LAPACK's entry points (the eigensolvers,
    Cholesky, LU) are bound when a linear-algebra operation is first lowered; an
    executable loaded without any lowering would jump through an unbound pointer
    (a segfault, seen). Only the CPU backend is supported: other backends may set
    up more at lowering time."""
    if jax.default_backend() != "cpu":
        return f"the store is used on the CPU only (backend {jax.default_backend()!r})"
    # The JAX internals the store relies on (checked, not assumed: jaxplate supports
    # older JAX releases, which then run every program as plain jit).
    from jax._src import config as jax_config
    from jax._src import core
    from jax._src.lax import linalg

    needed = {"jax.config.values": hasattr(jax.config, "values"),
              "config.trace_context": hasattr(jax_config, "trace_context"),
              "core.trace_state_clean": hasattr(core, "trace_state_clean"),
              "linalg.initialize_lapack": hasattr(linalg, "initialize_lapack"),
              "a thread-local enable_compilation_cache": _fresh_compilation() is not None}
    missing = [name for name, present in needed.items() if not present]
    if missing:
        return f"this JAX lacks {', '.join(missing)}"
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
    name: str  # the function's `module:qualname`

    def __post_init__(self):
        object.__setattr__(self, "_treedef", jax.tree_util.tree_structure(self.skeleton))

    def __call__(self, leaves):
        out = self.compiled(*leaves)
        return eqx.combine(jax.tree_util.tree_unflatten(self._treedef, out), self.static)


def _lock(key: str) -> threading.Lock:
    with _guard:
        return _locks.setdefault(key, threading.Lock())


def _plain(reason: str) -> None:
    with _guard:
        stats["plain"][reason] = stats["plain"].get(reason, 0) + 1


def _stored(fn: Callable, plain: Callable, split: Callable) -> Callable:
    """`plain` (the jitted `fn`), with the store in front of it. `split(args,
    kwargs)` returns `(leaves, parts, prepare)`: the traced leaves, the description
    for the key, and `prepare()` giving `(treedef, rebuild)` to build the program
    (the leaves' structure, and the function from that tree to `(args, kwargs)`)."""
    qualified: list[str] = []

    @functools.wraps(fn)
    def call(*args, **kwargs):
        if _store is None:
            return plain(*args, **kwargs)
        if (why := _runtime_ready()) is not None:
            _plain(why)
            return plain(*args, **kwargs)
        try:
            name = qualified[0] if qualified else _qualified(fn)
            leaves, parts, prepare = split(args, kwargs)
        except _NotKeyed as e:
            _plain(f"{fn.__module__}.{fn.__qualname__}: {e}")
            return plain(*args, **kwargs)
        qualified[:] = [name]  # resolved once: a module-level function stays itself
        if any(isinstance(x, jax.core.Tracer) for x in leaves) or _inside_trace():
            return plain(*args, **kwargs)
        key = hashlib.sha256("\x1f".join(
            [_code_key(), _environment_key(), name, *parts]).encode()).hexdigest()
        entry = _memory.get(key)
        if entry is None:
            with _lock(key):
                entry = _memory.get(key) or _load(key, name) or _build(
                    key, fn, name, leaves, *prepare())
        if _manifest is not None and key not in _used:
            _used[key] = name
        return entry(leaves)

    call.__wrapped_plain__ = plain
    return call


def _load(key: str, name: str):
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
    entry = _Entry(compiled, skeleton, static, name)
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
    with _fresh_compilation():
        compiled = _compile(lowered)
    out_dynamic, out_static = box[-1]
    entry = _Entry(compiled, jax.tree_util.tree_map(lambda _: 0, out_dynamic), out_static,
                   name)
    reason = _unstorable(lowered)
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


#: XLA's options under light compilation (`jax_disable_most_optimizations`, on for
#: the command line's compile-bound jobs): the CPU's older fusion emitters, which
#: XLA compiles about 3x faster (jaxlib 0.10.2: the default job's XLA time 9.2 ->
#: 3.1 s) and whose programs ran no slower here (warm job 3.1 -> 2.6 s, runs one
#: after the other, not interleaved).
_LIGHT_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
_light_options: dict | None = _LIGHT_OPTIONS  # None once XLA has said it lacks them


def _compile(lowered):
    """`lowered.compile()`, with `_LIGHT_OPTIONS` under light compilation where XLA
    has them (an XLA without one says so, and is not asked again)."""
    global _light_options
    options = _light_options
    if options is not None and jax.config.read("jax_disable_most_optimizations"):
        try:
            return lowered.compile(options)
        except Exception as e:  # noqa: BLE001 - XLA's own error type varies
            if "compile option" not in str(e):
                raise
            _light_options = None
    return lowered.compile()


def _fresh_compilation():
    """A context in which this thread compiles without JAX's persistent cache, or
    None. An executable JAX loaded from its cache serialises without its kernels'
    code: loaded in another process it fails with "NOT_FOUND: Function ... not
    found" (seen with jax 0.10.2 on the CPU), so what the store keeps is always
    compiled afresh."""
    from jax._src import config as jax_config

    state = getattr(jax_config, "enable_compilation_cache", None)
    try:
        context = state(False)
    except TypeError:  # not a thread-local state in this JAX
        return None
    return context if hasattr(context, "__enter__") else None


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
    # The leaves of eqx.partition's array part, in its order, without building it.
    leaves = [x for x in jax.tree_util.tree_leaves((args, kwargs)) if eqx.is_array(x)]

    def prepare():
        dynamic, static = eqx.partition((args, kwargs), eqx.is_array)
        return jax.tree_util.tree_structure(dynamic), lambda dyn: eqx.combine(dyn, static)

    return leaves, parts, prepare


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
    names = tuple(sorted({*names, *(params[i] for i in nums if i < len(params))}))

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

        leaves, treedef = jax.tree_util.tree_flatten(dynamic)
        return leaves, parts, lambda: (treedef, rebuild)

    plain = jax.jit(fn, static_argnums=nums, static_argnames=names)
    return _stored(fn, plain, split)


__all__ = ["disable", "enable", "enabled", "filter_jit", "jit", "stats"]
