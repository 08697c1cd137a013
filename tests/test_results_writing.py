"""How the command line writes its results and shows progress: results before
figures, a `complete` stamp, figure failures as warnings (exit status 3), Ctrl-C
(exit status 130), stage lines, a closing line and `--quiet`."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import warnings

import numpy as np
import pytest

from jaxplate._app.cli import main
from jaxplate._app.run import critical_summary

SMALL = ["--modes", "2", "--fluid-modes", "6"]
SCENE = {"name": "small", "modes": 2, "fluid": {"circulation_modes": 6},
         "speed_range": [0, 700], "samples": 21, "analyses": ["linear"]}


def _scene_file(tmp_path, **fields) -> str:
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({**SCENE, **fields}))
    return str(path)


def test_a_broken_figure_process_keeps_the_results_and_exits_3(tmp_path, monkeypatch, capfd):
    out = tmp_path / "res"
    out.mkdir()
    # An earlier run's folder: its stamp lists a figure this scene does not draw.
    (out / "complete").write_text(json.dumps({"files": ["bifurcation.png", "results.json"]}))
    (out / "bifurcation.png").write_bytes(b"old")
    (out / "results.json").write_text("{}")
    (out / "notes.txt").write_text("mine")  # listed by no stamp: left alone
    monkeypatch.setenv("MPLBACKEND", "nonsense")  # the figure process cannot draw
    assert main(["run", _scene_file(tmp_path), "--out", str(out)]) == 3
    err = capfd.readouterr().err
    assert "Traceback" not in err
    warned = [ln for ln in err.splitlines() if ln.startswith("jaxplate: warning: ")]
    assert any("V-f and V-g: ValueError" in ln and "nonsense" in ln for ln in warned), err
    results = json.loads((out / "results.json").read_text())
    assert results["linear"]["stability_map"][-1]["v_to"] == 700.0
    assert (out / "flutter_summary.csv").read_text().startswith("mode,label,")
    names = {p.name for p in out.iterdir()}
    assert not any(n.endswith(".png") or n.endswith(".tmp") for n in names), names
    assert "notes.txt" in names
    stamp = json.loads((out / "complete").read_text())
    assert {"results.json", "tracked_branches.json", "flutter_summary.csv"} <= set(
        stamp["files"]) and "bifurcation.png" not in stamp["files"]
    assert any(f.startswith("V-f and V-g: ") for f in stamp["figure_failures"])


def _lines_until(proc, needle: str) -> list[str]:
    """stderr lines of `proc` up to the first that contains `needle` (all of them if
    the process ends first)."""
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if needle in line:
            break
    return seen


@pytest.mark.parametrize("trigger", ["importing JAX", "stability sweep over"])
def test_ctrl_c_exits_130_with_one_line_and_no_complete_folder(tmp_path, trigger):
    out = tmp_path / "res"
    out.mkdir()
    if trigger != "importing JAX":  # an earlier run's stamp, on a folder begun again
        (out / "complete").write_text(json.dumps({"files": []}))
    # A session of its own, signalled as a whole, as a terminal's Ctrl-C does.
    proc = subprocess.Popen([sys.executable, "-m", "jaxplate", "run",
                             _scene_file(tmp_path), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, cwd=tmp_path)
    guard = threading.Timer(600, proc.kill)  # never hang the suite
    guard.start()
    try:
        seen = _lines_until(proc, trigger)
        assert trigger in seen[-1], "".join(seen)
        os.killpg(proc.pid, signal.SIGINT)
        _, rest = proc.communicate(timeout=300)
    finally:
        guard.cancel()
        proc.kill()
    err = "".join(seen) + rest
    assert proc.returncode == 130, err
    assert err.splitlines()[-1].startswith("jaxplate: interrupted"), err
    assert "Traceback" not in err and "FATAL" not in err, err
    assert not (out / "complete").exists()


COMMANDS = {
    "flutter": ["flutter", *SMALL, "--no-sensitivities", "--v-max", "700", "--samples", "21"],
    "equilibria": ["equilibria", *SMALL, "--points", "6"],
    "simulate": ["simulate", "--speed", "0", *SMALL, "--periods", "1", "--saves", "11"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_commands_show_progress_a_closing_line_and_quiet_silences_them(capsys, command):
    argv = COMMANDS[command]
    assert main(argv) == 0
    captured = capsys.readouterr()
    stages = captured.err.splitlines()
    assert len(stages) >= 3, stages  # stages, then the closing line
    assert all(re.match(r"\[ *\d+\.\d s\] ", ln) for ln in stages), stages
    assert re.fullmatch(r"\[ *\d+\.\d s\] done", stages[-1]), stages
    for line in captured.out.splitlines():  # "1 Newton step", "2 Newton steps"
        if m := re.search(r"(\d+) Newton (steps?)\b", line):
            assert (m[1] == "1") == (m[2] == "step"), line
    assert main([*argv, "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_a_long_stage_is_named_again_until_it_ends(capsys):
    from jaxplate._app.cli import Progress

    say = Progress(heartbeat=0.05)
    say("a long stage")
    err, deadline = "", time.monotonic() + 60
    while "still: a long stage" not in err and time.monotonic() < deadline:
        time.sleep(0.05)
        err += capsys.readouterr().err
    say.close(0)
    err += capsys.readouterr().err
    assert "still: a long stage" in err
    assert err.splitlines()[-1].endswith("] done")
    quiet = Progress(quiet=True, heartbeat=0.05)
    quiet("a stage")
    quiet.close(0)
    assert capsys.readouterr().err == ""


def test_newton_step_counts_read_as_english():
    point = {"transition": "divergence", "kind": "divergence", "speed": 400.0,
             "frequency_hz": 0.0, "converged": True}
    text = critical_summary({"points": [{**point, "newton_steps": 1},
                                        {**point, "newton_steps": 3}], "elasticities": {}})
    assert "1 Newton step\n" in text + "\n" and "3 Newton steps" in text
    assert "1 Newton steps" not in text


def test_simulate_prints_the_largest_modes_largest_first(capsys, tmp_path):
    # At rest in water, (1,1) displaced excites only the doubly symmetric modes
    # (1,3), (3,1) and (3,3) (the added mass keeps the symmetry); the others stay 0.
    npz = tmp_path / "run.npz"
    assert main(["simulate", "--speed", "0", "--modes", "3", "--fluid-modes", "6",
                 "--linear", "--periods", "1", "--saves", "41", "--npz", str(npz)]) == 0
    line = capsys.readouterr().out.splitlines()[1]
    pairs = re.findall(r"\((\d),(\d)\) ([^,\s]+)", line.split(": ", 1)[1])
    shown = [(int(i), int(j)) for i, j, _ in pairs]
    values = [float(x) for _, _, x in pairs]
    assert shown[0] == (1, 1) and set(shown) == {(1, 1), (1, 3), (3, 1), (3, 3)}, line
    assert values == sorted(values, reverse=True)
    theta = np.load(npz)["theta"]
    top = np.abs(theta).max(axis=0)  # (i, j) is index 3 (i - 1) + (j - 1)
    for (i, j), v in zip(shown, values):
        assert v == pytest.approx(top[3 * (i - 1) + (j - 1)], rel=1e-3)


def test_library_warnings_show_as_one_line(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert main(["stability", "--modes", "2", "--fluid-modes", "3", "--v-max", "100",
                     "--samples", "5", "--quiet"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err and all(ln.startswith("jaxplate: warning: ") for ln in err), err
    assert any("`circulation_modes` = 3 is below" in ln for ln in err), err
    assert not any("UserWarning" in ln for ln in err)


def test_a_failed_figure_of_simulate_or_equilibria_keeps_the_data_and_exits_3(
        monkeypatch, capsys, tmp_path):
    from jaxplate._app import plotting

    def broken(*args, **kwargs):
        raise RuntimeError("no display")

    monkeypatch.setattr(plotting, "plot_simulation", broken)
    monkeypatch.setattr(plotting, "plot_equilibria", broken)
    npz = tmp_path / "sim.npz"
    assert main([*COMMANDS["simulate"], "--plot", str(tmp_path / "sim"), "--npz", str(npz),
                 "--quiet"]) == 3
    assert np.load(npz)["theta"].shape[0] == 11
    assert main([*COMMANDS["equilibria"], "--samples", "21", "--plot", str(tmp_path / "eq"),
                 "--quiet"]) == 3
    assert json.loads((tmp_path / "eq" / "equilibria.json").read_text())["branches"]
    assert capsys.readouterr().err.splitlines() == [
        "jaxplate: warning: figure not drawn: time history and phase plane: RuntimeError: "
        "no display",
        "jaxplate: warning: figure not drawn: buckled states: RuntimeError: no display"]


def test_a_killed_figure_process_loses_no_results(tmp_path):
    from jaxplate._app.figure_process import FigureDrawer
    from jaxplate._app.run import run_scene
    from jaxplate._app.scene import Scene

    drawer = FigureDrawer(True)
    try:
        drawer._proc.kill()  # as if killed from outside before the first figure
        drawer._proc.wait()
        out = run_scene(Scene.from_dict(SCENE), tmp_path, figure_process=drawer)
    finally:
        drawer.close()
    assert [f.split(":")[0] for f in out["figure_failures"]] == ["V-f and V-g",
                                                                "tracked V-f and V-g"]
    assert all("figure process ended" in f for f in out["figure_failures"])
    assert json.loads((tmp_path / "results.json").read_text())["linear"] == out["linear"]
    assert json.loads((tmp_path / "complete").read_text())["figure_failures"] == out[
        "figure_failures"]
