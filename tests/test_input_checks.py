"""Bad scenes and flags: each is a clear error naming the field, answered before JAX
is imported (exit status 2), and a scene's name never leaves `results/`.

The command-line cases run in a subprocess that reports whether `jax` was imported
when `main` returned: the checks must come before the import (no timing is asserted).
"""

import json
import pathlib
import re
import subprocess
import sys

import pytest

from jaxplate._app import scene_checks
from jaxplate._app.scene import Scene
from jaxplate._app.scene_checks import check_memory, check_scene, folder_name, results_folder

_MAIN = ("import sys; from jaxplate._app.cli import main; code = main(sys.argv[1:]); "
         "print('exit', code, 'jax' in sys.modules)")


def _cli(tmp_path, *argv):
    """`(exit status, jax imported, stderr)` of `jaxplate ARGV` run in `tmp_path`."""
    out = subprocess.run([sys.executable, "-c", _MAIN, *argv], capture_output=True,
                         text=True, cwd=tmp_path, timeout=120)
    words = out.stdout.split()
    if "exit" not in words:  # argparse exits by itself (status 2, usage on stderr)
        return out.returncode, None, out.stderr
    i = words.index("exit")
    return int(words[i + 1]), words[i + 2] == "True", out.stderr


def _scene_file(tmp_path, data, name="scene.json"):
    path = tmp_path / name
    if data == "DEEP":
        data = "[" * 100000 + "]" * 100000
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return str(path)


@pytest.mark.parametrize("argv, message", [
    # Before: built the model and started the sweep first.
    (["stability", "--v-max", "-5"], "`--v-max` must be > 0.0 m/s"),
    (["stability", "--h", "-1"], "`--h` must be > 0 m"),
    (["stability", "--fluid-density", "0"], "`--fluid-density` must be > 0"),
    (["flutter", "--fluid", "piston", "--mach", "0.5"], "`--mach` must exceed 1"),
    # Before: IndexError after building the model.
    (["bifurcation", "--cycles", "0"], "`--cycles` must be a whole number >= 1"),
    (["stability", "--samples", "100000000"], "`--samples` = 100000000 is more than"),
    (["convergence", "--fluid-ladder", "8", "1000"], "use `--fluid-modes` <= "),
])
def test_bad_flags_exit_2_before_jax_is_imported(tmp_path, argv, message):
    code, jax_imported, err = _cli(tmp_path, *argv)
    assert code == 2 and jax_imported is False, err
    assert message in err


def test_a_wrong_flag_shows_the_subcommands_usage(tmp_path):
    code, _, err = _cli(tmp_path, "stability", "--bogus", "3")
    assert code == 2
    assert "jaxplate stability: error: unrecognized arguments: --bogus 3" in err
    assert "--v-max" in err  # the subcommand's flags, not the top-level usage


@pytest.mark.parametrize("data, message", [
    ("[1, 2]", "a scene must be a JSON object"),
    ("null", "a scene must be a JSON object"),
    ({"analyses": 5}, "scene `analyses` must be an array"),
    ({"inplane_loads": 5}, "scene `inplane_loads` must be [Nx, Ny]"),
    ({"name": 5}, "scene `name` must be a non-empty string"),
    ({"plate": {"h": True}}, "scene `plate.h` must be a number (m), got true"),
    ({"plate": {"h": None}}, "scene `plate.h` must be a number (m), got null"),
    ({"fluid": {"rho": "1000"}}, "scene `fluid.rho` must be a number"),
    ({"damping_ratio": -0.5}, "scene `damping_ratio` must be >= 0"),
    ({"modes": [2, True]}, "scene `modes[1]` must be a whole number"),
    ("DEEP", "nested too deeply"),
    # issue 22 item 7: name the command and the scene's own spelling.
    ({"modes": 2, "sweep": {"parameters": {"plate.h": [0.01, 0.02, 3]}}}, "`jaxplate sweep"),
    ({"fluid": {"model": "piston", "mach": 0.8}}, 'use "model": "potential"'),
])
def test_bad_scenes_exit_2_naming_the_field_before_jax(tmp_path, data, message):
    code, jax_imported, err = _cli(tmp_path, "run", _scene_file(tmp_path, data))
    assert code == 2 and jax_imported is False, err
    assert message in err
    assert "Traceback" not in err


def test_out_must_be_a_writable_folder_before_the_run(tmp_path):
    (tmp_path / "afile").write_text("")
    scene = _scene_file(tmp_path, {"modes": 2})
    for out, message in (("afile", "is a file, not a folder"),
                         ("afile/sub", "cannot write in")):
        code, jax_imported, err = _cli(tmp_path, "run", scene, "--out", out)
        assert code == 2 and jax_imported is False, err
        assert f"`--out` '{out}'" in err and message in err


def test_a_scene_name_is_a_label_inside_results():
    # Before: "../../escaped_dir" and absolute names wrote outside results/.
    for name in ("../../escaped_dir", "/tmp/abs", "..", "a/../../b"):
        folder = results_folder(name)
        assert folder.parent == pathlib.Path("results"), name
        assert folder.name not in ("", ".", "..") and "/" not in folder.name
        assert not folder.name.startswith(".")
    assert folder_name("seed-water") == "seed-water"
    assert results_folder("s", "-sweep") == pathlib.Path("results/s-sweep")


def test_memory_is_estimated_before_building():
    # 20 x 20 plate modes with 200 x 200 circulation modes: the kernel matrix alone
    # holds (200^2)^2 floats, 12 GiB.
    with pytest.raises(ValueError, match=r"needs about .* GiB of memory .* use "
                                         r"`fluid.circulation_modes` <= (\d+)") as e:
        check_memory((20, 20), 200, 201, limit=4 * scene_checks.GIB)
    k = int(re.search(r"<= (\d+)", str(e.value))[1])
    assert scene_checks.memory_bytes((20, 20), k, 201) <= 4 * scene_checks.GIB
    assert scene_checks.memory_bytes((20, 20), k + 1, 201) > 4 * scene_checks.GIB
    with pytest.raises(ValueError, match="`modes` <= 34 per direction"):
        check_memory((200, 200), None, 201, limit=20 * scene_checks.GIB)
    check_memory((4, 4), 16, 201, limit=1 * scene_checks.GIB)  # the seed fits


def test_the_scene_api_refuses_the_same():
    with pytest.raises(ValueError, match="scene `plate.h` must be a number"):
        Scene(plate={"h": True})
    with pytest.raises(ValueError, match="`samples` = 100000000 is more than"):
        Scene(samples=100_000_000)
    with pytest.raises(ValueError, match="`jaxplate optimize"):
        Scene.from_dict({"optimize": {}})
    check_scene(Scene().to_dict())  # the default scene passes its own checks
