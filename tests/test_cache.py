"""The persistent compilation cache of the command line (`jaxplate._app.cache`).

Each case runs in a fresh process with its own `XDG_CACHE_HOME`, since JAX's cache
settings are process-wide.
"""

import os
import pickle
import stat
import subprocess
import sys
import textwrap

import pytest

# Enables the cache, compiles one small program, prints what JAX was told.
SCRIPT = textwrap.dedent(
    """
    import warnings
    warnings.simplefilter("always")
    import jax
    import jax.numpy as jnp
    import jaxplate
    from jaxplate._app.cache import enable_compilation_cache
    assert jaxplate.enable_compilation_cache is enable_compilation_cache  # public
    first = jaxplate.enable_compilation_cache()
    second = enable_compilation_cache()
    assert first == second, (first, second)
    jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)(jnp.arange(5.0)).block_until_ready()
    print("DIR", first)
    print("JAX", jax.config.jax_compilation_cache_dir)
    """
)


def _env(**env):
    full = {k: v for k, v in os.environ.items() if k not in ("JAXPLATE_NO_CACHE",)}
    full.update(env)
    return full


def _run(tmp_path, **env):
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=_env(**env), capture_output=True,
                         text=True, cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines())
    return lines, out.stderr


def _mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_cache_dir_from_xdg_cache_home_is_created_private_and_filled(tmp_path):
    xdg = tmp_path / "xdg"
    lines, _ = _run(tmp_path, XDG_CACHE_HOME=str(xdg))
    expect = xdg / "jaxplate" / "jax"
    assert lines["DIR"] == str(expect)
    assert lines["JAX"] == str(expect)
    # The compiled program was written, although it compiled in milliseconds.
    assert expect.is_dir() and any(expect.iterdir())
    # Both folders are the user's alone, whatever the umask.
    assert _mode(xdg / "jaxplate") == 0o700 and _mode(expect) == 0o700


def test_folders_are_private_under_a_permissive_umask(tmp_path):
    xdg = tmp_path / "xdg"
    code = "import os; os.umask(0); exec(compile(open(0).read(), 'script', 'exec'))"
    out = subprocess.run([sys.executable, "-c", code], input=SCRIPT,
                         env=_env(XDG_CACHE_HOME=str(xdg)), capture_output=True, text=True,
                         cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr
    assert _mode(xdg / "jaxplate") == 0o700 and _mode(xdg / "jaxplate" / "jax") == 0o700


def test_default_is_under_home_dot_cache(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    lines, _ = _run(tmp_path, HOME=str(home), XDG_CACHE_HOME="")
    assert lines["DIR"] == str(home / ".cache" / "jaxplate" / "jax")
    assert (home / ".cache" / "jaxplate" / "jax").is_dir()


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


def _refused(xdg, folder, err, lines):
    assert lines["DIR"] == "None" and lines["JAX"] == "None"
    assert f"refusing the compilation cache folder {folder}:" in err
    assert "chmod 700" in err and "XDG_CACHE_HOME" in err  # the fix
    jax_dir = xdg / "jaxplate" / "jax"
    assert not jax_dir.exists() or not any(jax_dir.iterdir())  # nothing written there


@pytest.mark.skipif(os.name != "posix" or os.getuid() != 0,
                    reason="giving a folder to another user takes root")
@pytest.mark.parametrize("which", ["jaxplate", "jaxplate/jax"])
def test_a_folder_owned_by_another_user_is_refused(tmp_path, which):
    xdg = tmp_path / "xdg"
    folder = xdg / which
    folder.mkdir(parents=True, mode=0o700)
    os.chown(folder, 12345, -1)
    lines, err = _run(tmp_path, XDG_CACHE_HOME=str(xdg))
    _refused(xdg, folder, err, lines)
    assert "owned by another user (uid 12345)" in err


@pytest.mark.skipif(os.name != "posix", reason="POSIX mode bits")
@pytest.mark.parametrize("which", ["jaxplate", "jaxplate/jax"])
@pytest.mark.parametrize("mode", [0o777, 0o770])
def test_a_folder_writable_by_others_is_refused(tmp_path, which, mode):
    xdg = tmp_path / "xdg"
    folder = xdg / which
    folder.mkdir(parents=True, mode=0o700)
    os.chmod(folder, mode)
    lines, err = _run(tmp_path, XDG_CACHE_HOME=str(xdg))
    _refused(xdg, folder, err, lines)
    assert f"writable by group or others (mode {mode:o})" in err
    assert _mode(folder) == mode  # left as it was: the user decides


class _Planted:
    """Unpickling it creates the folder `path` (what a planted pickle could do)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (os.mkdir, (self.path,))


def _plant(folder, marker):
    for name in ("planted.pkl", "0" * 64 + ".pkl"):
        (folder / name).write_bytes(pickle.dumps(_Planted(marker)))


def test_a_planted_pickle_anywhere_in_the_cache_runs_no_code(tmp_path):
    """Pickles in every folder of the cache tree, under the names an earlier
    version's store of programs used too (`programs/<version>/<key>.pkl`, with a
    manifest), are never unpickled by a command run on that cache."""
    xdg = tmp_path / "xdg"
    command = [sys.executable, "-m", "jaxplate", "stability", "--vacuum", "--modes", "2",
               "--v-max", "10", "--samples", "5"]
    env = _env(XDG_CACHE_HOME=str(xdg))
    first = subprocess.run(command, env=env, capture_output=True, text=True, cwd=tmp_path,
                           timeout=300)
    assert first.returncode == 0, first.stderr
    root = xdg / "jaxplate"
    old_store = root / "programs" / ("a" * 24)
    (old_store / "manifests").mkdir(parents=True)
    (old_store / "manifests" / ("b" * 24)).write_text(f"{'0' * 64} x:y\n")
    marker = tmp_path / "code-ran"
    folders = [root, *(p for p in root.rglob("*") if p.is_dir())]
    assert root / "jax" in folders and len(folders) >= 4
    for folder in folders:
        _plant(folder, marker)
    # Not vacuous: the planted file runs code when unpickled.
    pickle.loads((root / "planted.pkl").read_bytes())
    assert marker.is_dir()
    marker.rmdir()
    again = subprocess.run(command, env=env, capture_output=True, text=True, cwd=tmp_path,
                           timeout=300)
    assert again.returncode == 0, again.stderr
    assert again.stdout == first.stdout
    assert not marker.exists()
