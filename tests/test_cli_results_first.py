"""`jaxplate sweep` and `jaxplate optimize` write their results before their figures
(a figure that fails loses nothing: exit status 3, the `complete` stamp lists it),
and `optimize` exits 1 when the study does not end `successful`."""

import json

import numpy as np
import pytest

from jaxplate._app import optimize_cmd, sweep_cmd
from jaxplate._app.cli import main

OPT = {"name": "opt-tiny", "plate": {"h": 0.02},
       "fluid": {"model": "potential", "rho": 1000, "circulation_modes": 4},
       "modes": 2, "speed_range": [0, 700], "samples": 21,
       "optimize": {"study": "min_mass", "variables": {"plate.h": [0.005, 0.05]},
                    "operating_speed": 400, "margin": 0.1, "kinds": ["divergence"]}}
SWEEP = {"name": "tiny", "modes": 3, "fluid": {"circulation_modes": 5}, "analyses": ["linear"],
         "sweep": {"parameters": {"plate.h": [0.015, 0.025, 3], "plate.a": [0.4, 0.6, 2]},
                   "quantity": "divergence", "gradient": True}}


def _broken(*args, **kwargs):
    raise RuntimeError("no figure today")


def _stamp(out):
    return json.loads((out / "complete").read_text())


def test_optimize_that_runs_out_of_steps_exits_1_with_the_reason(tmp_path, capsys):
    scene = dict(OPT, optimize=dict(OPT["optimize"], max_steps=1))
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    out = tmp_path / "res"
    assert main(["optimize", str(path), "--out", str(out), "--quiet"]) == 1
    cap = capsys.readouterr()
    assert cap.out.startswith("study min_mass: max_steps_reached after 1 steps")
    # One line: what ended the study, and the advice.
    assert cap.err.count("\n") == 1
    assert cap.err.startswith("jaxplate: study max_steps_reached after 1 steps")
    assert "raise `max_steps`" in cap.err
    history = json.loads((out / "history.json").read_text())
    assert history["result"] == "max_steps_reached" and history["num_steps"] == 1
    stamp = _stamp(out)
    assert stamp["figure_failures"] == []
    assert set(stamp["files"]) == {"history.json", "optimize.png", "design.png", "vg.png"}


def test_optimize_figure_that_fails_keeps_the_history(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(optimize_cmd, "_plot_history", _broken)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(OPT))
    out = tmp_path / "res"
    assert main(["optimize", str(path), "--out", str(out), "--quiet"]) == 3
    cap = capsys.readouterr()
    assert cap.out.startswith("study min_mass: successful after ")
    assert cap.err == ("jaxplate: warning: figure not drawn: optimize.png: RuntimeError: "
                       "no figure today\n")
    assert json.loads((out / "history.json").read_text())["result"] == "successful"
    stamp = _stamp(out)
    assert stamp["figure_failures"] == ["optimize.png: RuntimeError: no figure today"]
    assert set(stamp["files"]) == {"history.json", "design.png", "vg.png"}
    assert not (out / "optimize.png").exists()


def test_sweep_figure_that_fails_keeps_the_results(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sweep_cmd, "_plot", _broken)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(SWEEP))
    out = tmp_path / "out"
    (out / "sweep.png").parent.mkdir()
    (out / "sweep.png").write_bytes(b"an earlier run's")
    (out / "complete").write_text(json.dumps({"files": ["sweep.png"]}))
    assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 3
    cap = capsys.readouterr()
    assert cap.err == ("jaxplate: warning: figure not drawn: sweep.png: RuntimeError: "
                       "no figure today\n")
    assert "failed (NaN): 0 of 6" in cap.out
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["failed"] == 0 and summary["grid_shape"] == [3, 2]
    values = np.load(out / "sweep.npz")["values"]
    assert values.shape == (3, 2) and np.isfinite(values).all()
    assert summary["max"]["value"] == pytest.approx(values.max())
    stamp = _stamp(out)
    assert stamp == {"files": ["sweep.json", "sweep.npz"],
                     "figure_failures": ["sweep.png: RuntimeError: no figure today"]}
    assert not (out / "sweep.png").exists()  # the earlier run's figure is gone
