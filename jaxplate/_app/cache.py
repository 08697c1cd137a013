"""JAX's persistent compilation cache for the command line (JAX docs, "Persistent
compilation cache"): a later process loads the compiled programs instead of compiling.

It lives in `$XDG_CACHE_HOME/jaxplate/jax` (default `~/.cache/jaxplate/jax`), off with
`JAXPLATE_NO_CACHE=1`; beside it `programs/` holds the traced programs
(`jaxplate._program_store`; off with `JAXPLATE_NO_PROGRAM_STORE=1`). The cache holds
code the process runs, so its folders are created 0700 and one owned by another user
or writable by group or others is refused (with a warning; the job runs without it).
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


def _private_folder(path: pathlib.Path) -> str | None:
    """Create `path` (mode 0700) if missing; why it must not hold the cache, or None."""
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

    The command line calls it; in a notebook or script, call it after `jax_enable_x64`
    and before the first computation to keep the compiled programs across kernel
    restarts. Idempotent. Every program is cached, however quick its compilation (a
    job compiles hundreds of small ones). The folders are created with mode 0700; one
    owned by another user or writable by group or others is refused.

    **Returns:** JAX's cache directory, or None when the cache is off
    (`JAXPLATE_NO_CACHE=1`) or a folder is refused or cannot be created or written
    (then a `UserWarning` names it and the job runs without the cache).
    """
    global _ENABLED
    if _ENABLED is not None:
        return _ENABLED
    if _flag("JAXPLATE_NO_CACHE"):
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


@contextlib.contextmanager
def light_compilation(enabled: bool = True):
    """Inside the block XLA compiles with most of its optimisation off (JAX's
    `jax_disable_most_optimizations`), unless `enabled` is False or
    `JAXPLATE_FULL_OPTIMIZATION=1`: for jobs that compile many programs that each run
    a few times, not for those that run the same programs many times (shooting,
    sweeps, optimisation). The setting is part of each program's cache key; the
    previous one is restored on exit.
    """
    import jax

    previous = bool(jax.config.read("jax_disable_most_optimizations"))
    light = enabled and not _flag("JAXPLATE_FULL_OPTIMIZATION")
    jax.config.update("jax_disable_most_optimizations", light or previous)
    try:
        yield light
    finally:
        jax.config.update("jax_disable_most_optimizations", previous)


__all__ = ["cache_dir", "enable_compilation_cache", "light_compilation"]
