"""JAX's persistent compilation cache for the command line.

Most of a first `jaxplate run` is XLA compilation of the same programs every
time; the persistent cache stores the compiled programs on disk, so a later
process loads them instead (`jax.config` options `jax_compilation_cache_dir`,
`jax_persistent_cache_min_compile_time_secs`,
`jax_persistent_cache_min_entry_size_bytes`; JAX docs, "Persistent compilation
cache").

The cache lives in `$XDG_CACHE_HOME/jaxplate/jax` (default `~/.cache/jaxplate/jax`),
is on by default, and is off with `JAXPLATE_NO_CACHE=1`. Beside it, in `programs/`,
jaxplate keeps the traced programs themselves (`jaxplate._program_store`, StableHLO
by `jax.export`), so a later process skips tracing too; `JAXPLATE_NO_PROGRAM_STORE=1`
keeps that part off. What the cache holds is
native code that the process runs, so its folders must be the user's alone: they
are created with mode 0700, and a folder owned by another user or writable by
group or others is refused (with a warning; the job then runs without the cache).
"""

import contextlib
import os
import pathlib
import stat
import warnings

_ENABLED: pathlib.Path | None = None


def cache_dir() -> pathlib.Path:
    """`$XDG_CACHE_HOME/jaxplate`, or `~/.cache/jaxplate` when it is unset or empty."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "jaxplate"


def _flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no")


def _disabled() -> bool:
    return _flag("JAXPLATE_NO_CACHE")


def _private_folder(path: pathlib.Path) -> str | None:
    """Create `path` (mode 0700) if it is missing; **returns** why it must not hold
    the cache (owned by another user, writable by group or others, not a folder),
    or None."""
    try:
        path.mkdir(mode=0o700)
        os.chmod(path, 0o700)  # mkdir's mode is reduced by the umask; this is not
    except FileExistsError:
        pass
    info = path.stat()
    if not stat.S_ISDIR(info.st_mode):
        return "it is not a folder"
    if os.name != "posix":  # owners and mode bits as POSIX has them
        return None
    if info.st_uid != os.getuid():
        return f"it is owned by another user (uid {info.st_uid})"
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"it is writable by group or others (mode {stat.S_IMODE(info.st_mode):o})"
    return None


def enable_compilation_cache() -> pathlib.Path | None:
    """Turn on JAX's persistent compilation cache in `cache_dir() / "jax"`.

    The command line calls it; in a notebook or script, `jaxplate.enable_compilation_cache()`
    (after `jax_enable_x64`, before the first computation) keeps the compiled programs
    across kernel restarts in the same way.

    Idempotent (a second call returns the same directory and changes nothing).
    Every compiled program is cached, however quick its compilation: the job
    compiles hundreds of small programs, and together they are most of its time.
    The folders are created with mode 0700; one owned by another user or writable
    by group or others is refused.

    **Returns:** JAX's cache directory, or None when the cache is off
    (`JAXPLATE_NO_CACHE=1`) or a folder is refused or cannot be created or written
    (then a `UserWarning` names it and the job runs without the cache).
    """
    global _ENABLED
    if _ENABLED is not None:
        return _ENABLED
    if _disabled():
        return None
    root = cache_dir()
    path = root / "jax"
    folder = root
    try:
        root.parent.mkdir(parents=True, exist_ok=True)
        programs = root / "programs"
        for folder in (root, path, programs):
            why = _private_folder(folder)
            if why is not None:
                warnings.warn(
                    f"jaxplate: refusing the compilation cache folder {folder}: {why}, so "
                    "anyone else could plant the code it would run. Running without the "
                    f"cache. Fix: make it yours and private (`chown $USER {folder}; chmod "
                    f"700 {folder}`), remove it, or set XDG_CACHE_HOME to a folder of your "
                    "own (JAXPLATE_NO_CACHE=1 silences this).",
                    stacklevel=2,
                )
                return None
        probe = path / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        warnings.warn(
            f"jaxplate: the compilation cache folder {folder} is not writable ({e}); "
            "running without the cache (every run compiles from scratch). Set "
            "XDG_CACHE_HOME to a writable directory, or JAXPLATE_NO_CACHE=1 to silence "
            "this.",
            stacklevel=2,
        )
        return None
    import jax

    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if not _flag("JAXPLATE_NO_PROGRAM_STORE"):
        from .. import _program_store

        _program_store.enable(programs)
    _ENABLED = path
    return path


def _full_optimization() -> bool:
    return _flag("JAXPLATE_FULL_OPTIMIZATION")


@contextlib.contextmanager
def light_compilation(enabled: bool = True):
    """Inside the block XLA compiles with most of its optimisation off (JAX's
    `jax_disable_most_optimizations`: backend optimisation level 0, no expensive
    LLVM passes), unless `enabled` is False or `JAXPLATE_FULL_OPTIMIZATION=1`.

    For jobs whose time is compiling many programs that each run a few times (the
    default job, `benchmarks/results/default_job.md`), not for jobs that run the
    same programs many times (the bifurcation diagram's shooting, sweeps and
    optimisation loops). The setting is part of each program's cache key,
    so both kinds of program live side by side in the persistent cache. The
    previous setting is restored on exit.
    """
    import jax

    previous = bool(jax.config.read("jax_disable_most_optimizations"))
    light = enabled and not _full_optimization()
    jax.config.update("jax_disable_most_optimizations", light or previous)
    try:
        yield light
    finally:
        jax.config.update("jax_disable_most_optimizations", previous)


__all__ = ["cache_dir", "enable_compilation_cache", "light_compilation"]
