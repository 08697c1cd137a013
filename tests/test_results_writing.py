"""How the command line writes its results: results before figures, a `complete`
stamp, figure failures as warnings (exit status 3)."""

import json

from jaxplate._app.cli import main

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
