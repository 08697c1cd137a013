"""The command line runs equinox's run-time checks as NaN (`EQX_ON_ERROR=nan`, set
before equinox is imported), so that its programs carry no host callback; a
library user keeps equinox's default (`raise`)."""

import os
import subprocess
import sys
import textwrap

import pytest

# Runs the command line (the console script's `entry`, or `python -m jaxplate`) with
# `main` wrapped: after the real command, print the variable and what a failing
# `eqx.error_if` does in that process.
SCRIPT = textwrap.dedent(
    """
    import os, runpy, sys
    from jaxplate._app import cli

    real = cli.main

    def main(argv=None):
        seen = os.environ.get("EQX_ON_ERROR")
        code = real(argv)
        import equinox as eqx
        import jax.numpy as jnp
        try:
            value = float(eqx.error_if(jnp.asarray(1.0), jnp.asarray(True), "failed check"))
        except Exception as e:
            value = type(e).__name__
        print("EQX_ON_ERROR", seen, "error_if", value, flush=True)
        return code

    cli.main = main
    sys.argv = ["jaxplate", "stability", "--vacuum", "--modes", "2", "--v-max", "10",
                "--samples", "5"]
    if {how!r} == "module":
        runpy.run_module("jaxplate", run_name="__main__", alter_sys=True)
    else:
        cli.entry()
    """
)


def _env():
    return {k: v for k, v in os.environ.items() if k != "EQX_ON_ERROR"}


@pytest.mark.parametrize("how", ["entry", "module"])
def test_the_command_line_runs_checks_as_nan(how):
    done = subprocess.run([sys.executable, "-c", SCRIPT.format(how=how)], env=_env(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "EQX_ON_ERROR nan error_if nan" in done.stdout
    assert "first frequencies in vacuo" in done.stdout  # the command itself ran


def test_a_users_setting_is_kept():
    done = subprocess.run([sys.executable, "-c", SCRIPT.format(how="entry")],
                          env={**_env(), "EQX_ON_ERROR": "raise"}, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "EQX_ON_ERROR raise error_if EquinoxRuntimeError" in done.stdout


def test_importing_jaxplate_leaves_equinox_raising():
    code = ("import os, jaxplate, equinox as eqx, jax.numpy as jnp\n"
            "jaxplate.Plate()\n"
            "print(os.environ.get('EQX_ON_ERROR'))\n"
            "try:\n"
            "    eqx.error_if(jnp.asarray(1.0), jnp.asarray(True), 'x').block_until_ready()\n"
            "except eqx.EquinoxRuntimeError:\n"
            "    print('raised')\n")
    done = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["None", "raised"]


def test_compile_bound_commands_use_the_older_cpu_emitters(monkeypatch):
    # The console script's XLA_FLAGS: the flags are added for compile-bound commands
    # on a jaxlib known to have them, and never otherwise (an unknown XLA flag aborts).
    from jaxplate._app.cli import light_xla_flags
    from jaxplate._xla_flags import jaxlib_version

    flag = "--xla_cpu_use_fusion_emitters=false"
    monkeypatch.delenv("JAXPLATE_FULL_OPTIMIZATION", raising=False)
    assert light_xla_flags("run", "", (0, 10, 2)) == flag
    assert light_xla_flags("stability", "--xla_foo=1", (0, 10, 2)) == f"--xla_foo=1 {flag}"
    assert light_xla_flags("bifurcation", "", (0, 10, 2)) == ""  # runs its programs often
    assert light_xla_flags("run", "--xla_cpu_use_fusion_emitters=true", (0, 10, 2)) == (
        "--xla_cpu_use_fusion_emitters=true")  # the user's choice
    assert light_xla_flags("run", "", (0, 9, 0)) == flag
    assert light_xla_flags("run", "", (0, 4, 30)) == ""
    assert light_xla_flags("run", "", (0, 11, 0)) == ""
    assert light_xla_flags("run", "", None) == ""
    monkeypatch.setenv("JAXPLATE_FULL_OPTIMIZATION", "1")
    assert light_xla_flags("run", "", (0, 10, 2)) == ""
    import jaxlib

    assert jaxlib_version() == tuple(int(x) for x in jaxlib.__version__.split(".")[:3])
