"""The persistent compilation cache of the command line (`jaxplate._app.cache`).

Each case runs in a fresh process with its own `XDG_CACHE_HOME`, since JAX's cache
settings are process-wide.
"""

import os
import subprocess
import sys
import textwrap

# Enables the cache, compiles one small program, prints what JAX was told.
SCRIPT = textwrap.dedent(
    """
    import warnings
    warnings.simplefilter("always")
    import jax
    import jax.numpy as jnp
    import jaxplate
    from jaxplate import _program_store
    from jaxplate._app.cache import enable_compilation_cache
    assert jaxplate.enable_compilation_cache is enable_compilation_cache  # public
    first = jaxplate.enable_compilation_cache()
    second = enable_compilation_cache()
    assert first == second, (first, second)
    jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)(jnp.arange(5.0)).block_until_ready()
    print("DIR", first)
    print("JAX", jax.config.jax_compilation_cache_dir)
    print("STORE", _program_store.enabled())
    """
)


def _run(tmp_path, **env):
    full = {k: v for k, v in os.environ.items() if k not in ("JAXPLATE_NO_CACHE",)}
    full.update(env)
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=full, capture_output=True,
                         text=True, cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines())
    return lines, out.stderr


def test_cache_dir_from_xdg_cache_home_is_created_and_filled(tmp_path):
    xdg = tmp_path / "xdg"
    lines, _ = _run(tmp_path, XDG_CACHE_HOME=str(xdg))
    expect = xdg / "jaxplate"
    assert lines["DIR"] == str(expect)
    assert lines["JAX"] == str(expect)
    assert lines["STORE"].startswith(str(expect / "programs"))  # the store beside it
    # The compiled program was written, although it compiled in milliseconds.
    assert expect.is_dir() and any(expect.iterdir())


def test_default_is_under_home_dot_cache(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    lines, _ = _run(tmp_path, HOME=str(home), XDG_CACHE_HOME="")
    assert lines["DIR"] == str(home / ".cache" / "jaxplate")
    assert (home / ".cache" / "jaxplate").is_dir()


def test_disabled_by_jaxplate_no_cache(tmp_path):
    xdg = tmp_path / "xdg"
    lines, _ = _run(tmp_path, XDG_CACHE_HOME=str(xdg), JAXPLATE_NO_CACHE="1")
    assert lines["DIR"] == "None"
    assert lines["JAX"] == "None"
    assert not (xdg / "jaxplate").exists()


def test_unusable_directory_warns_and_runs_without_cache(tmp_path):
    # A file where the directory should be: mkdir fails even for root.
    xdg = tmp_path / "not-a-directory"
    xdg.write_text("")
    lines, err = _run(tmp_path, XDG_CACHE_HOME=str(xdg))
    assert lines["DIR"] == "None"
    assert lines["JAX"] == "None"
    assert "not writable" in err and "running without the cache" in err
