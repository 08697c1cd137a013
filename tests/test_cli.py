import json

import numpy as np
import pytest

import jaxplate as jp
import jaxplate._physics.fluid.potential as potential
from jaxplate._app.cli import main
from jaxplate._app.run import run_scene
from jaxplate._app.scene import Scene


def test_stability_json(capsys, tmp_path):
    rc = main(["stability", "--json", "--modes", "2", "--fluid-modes", "6",
               "--v-max", "800", "--samples", "81", "--plot", str(tmp_path)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("frequencies_dry_hz", "frequencies_wet_hz", "divergence_speeds",
                "flutter_speed", "stability_map", "inputs"):
        assert key in out
    assert out["inputs"]["plate"]["h"] == 0.02
    assert out["inputs"]["fluid"]["circulation_modes"] == 6
    vd = out["divergence_speeds"]
    assert vd == sorted(vd)
    # Same numbers as the library.
    model = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=6), 2)
    np.testing.assert_allclose(vd[0], float(model.divergence_speeds()[0]), rtol=1e-14)
    assert out["flutter_speed"] is not None and vd[0] < out["flutter_speed"] < 800
    ivs = out["stability_map"]
    assert ivs[0]["v_from"] == 0.0 and ivs[-1]["v_to"] == 800.0
    assert all(set(iv) == {"v_from", "v_to", "real_unstable", "complex_unstable"} for iv in ivs)
    assert (tmp_path / "vf.png").stat().st_size > 10_000
    assert (tmp_path / "vg.png").stat().st_size > 10_000


def test_bad_input_exits_with_a_message(capsys):
    assert main(["stability", "--h", "-0.01", "--vacuum"]) == 2
    err = capsys.readouterr().err
    assert "`h` must be positive" in err
    assert main(["stability", "--fluid-modes", "0"]) == 2
    assert "`circulation_modes`" in capsys.readouterr().err


def test_run_scene_file_and_results_folder(tmp_path, capsys):
    scene = {"name": "small", "modes": 2, "fluid": {"circulation_modes": 6},
             "speed_range": [0, 700], "samples": 41}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    assert main(["run", str(path), "--out", str(tmp_path / "res")]) == 0
    printed = capsys.readouterr().out
    assert "first divergence" in printed and "stability map" in printed
    res = json.loads((tmp_path / "res" / "results.json").read_text())
    assert res["scene"]["name"] == "small"
    assert res["linear"]["stability_map"][-1]["v_to"] == 700.0


def test_bad_scene_files(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        Scene.from_json(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        Scene.from_json(bad)
    with pytest.raises(ValueError, match="unknown keys"):
        Scene.from_dict({"plate": {"thickness": 1.0}})
    with pytest.raises(ValueError, match="analyses"):
        Scene(analyses=("chaos",))
    with pytest.raises(ValueError, match="`h`"):
        Scene(plate={"h": -1.0})


def test_vacuum_scene_never_builds_the_fluid_kernel(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("the fluid kernel was built for an in-vacuo scene")

    monkeypatch.setattr(potential, "hypersingular_matrix", forbidden)
    out = run_scene(Scene(fluid=None, modes=2, speed_range=(0.0, 100.0), samples=5))
    assert out["linear"]["divergence_speeds"] == []
    assert out["linear"]["stability_map"] == [
        {"v_from": 0.0, "v_to": 100.0, "real_unstable": 0, "complex_unstable": 0}
    ]
    # ... while a scene with fluid does call it (the check above can fail).
    with pytest.raises(AssertionError, match="kernel was built"):
        run_scene(Scene(fluid={"circulation_modes": 4}, modes=2, speed_range=(0.0, 100.0),
                        samples=5))


def test_flutter_command_water_and_piston(capsys):
    rc = main(["flutter", "--json", "--modes", "2", "--fluid-modes", "6", "--v-max", "800",
               "--samples", "81"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    kinds = [p.get("kind") for p in out["critical_points"]]
    assert kinds[0] == "divergence" and "coupled_mode_flutter" in kinds
    flutter = [p for p in out["critical_points"] if p.get("kind") == "coupled_mode_flutter"][0]
    assert flutter["converged"] and flutter["newton_steps"] >= 1
    el = out["sensitivities"]["coupled_mode_flutter"]
    assert abs(el["E"]["elasticity"] - 0.5) < 1e-9
    # Piston theory, undamped, two modes: the exact 63 pi^4 / 16 of a square plate.
    rc = main(["flutter", "--json", "--fluid", "piston", "--no-aero-damping", "--modes", "2",
               "--a", "0.5", "--b", "0.5", "--h", "0.001", "--E", "7e10", "--rho", "2700",
               "--lambda-max", "600", "--samples", "41", "--no-sensitivities"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    p = out["critical_points"][0]
    assert p["kind"] == "coalescence_flutter"
    assert abs(p["lambda"] - 63 * np.pi**4 / 16) < 1e-8 * p["lambda"]
