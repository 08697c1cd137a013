"""Command sequences in a fresh persistent compilation cache (each a `jaxplate`
process of its own, `XDG_CACHE_HOME` in a new folder), then the last command again
on the warm cache: every command exits 0. Both sequences once poisoned the cache
(issue 20): a program stored by one command failed in every later one."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.cli_sequence

SEQUENCES = {
    "flutter_equilibria_simulate": [
        ["flutter", "--fluid", "piston", "--modes", "2"],
        ["equilibria", "--modes", "2", "--fluid-modes", "6", "--points", "8"],
        ["simulate", "--speed", "300", "--modes", "2", "--fluid-modes", "6",
         "--periods", "5", "--saves", "101"],
    ],
    "bifurcation_air_then_water": [
        ["bifurcation", "--fluid", "piston", "--a", "0.5", "--b", "0.5", "--h", "1e-3",
         "--E", "7e10", "--rho", "2700", "--air-density", "0.54", "--modes", "2",
         "--lambda-max", "300", "--quiet"],
        ["bifurcation", "--modes", "2", "--fluid-modes", "6", "--quiet"],
    ],
}


def _jaxplate(args, cache, cwd):
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAXPLATE_NO_CACHE", "EQX_ON_ERROR")}
    env["XDG_CACHE_HOME"] = str(cache)
    return subprocess.run([sys.executable, "-m", "jaxplate", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=900)


@pytest.mark.parametrize("name", sorted(SEQUENCES))
def test_a_command_sequence_in_a_fresh_cache(tmp_path, name):
    cache = tmp_path / "cache"
    commands = SEQUENCES[name]
    for args in [*commands, commands[-1]]:  # the last one again, on the warm cache
        done = _jaxplate(args, cache, tmp_path)
        assert done.returncode == 0, (args, done.stderr[-3000:])
        assert "Traceback" not in done.stderr, (args, done.stderr[-3000:])
    # The runs used the persistent cache (it was not refused or off).
    assert any((cache / "jaxplate" / "jax").iterdir())
