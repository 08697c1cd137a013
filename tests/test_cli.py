import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from helpers import ALU, NS, PLATE, WATER

import jaxplate as jp
import jaxplate._physics.circulation.sine as sine
from jaxplate._app.cli import main
from jaxplate._app.run import run_scene
from jaxplate._app.scene import Scene

SMALL = ["--modes", "2", "--fluid-modes", "6"]


def _numbers(line: str) -> list[float]:
    """The numbers of a printed line, in order."""
    return [float(x) for x in re.findall(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?", line)]


def _line(lines: list[str], start: str) -> str:
    """The one line that starts (after indentation) with `start`."""
    found = [ln for ln in lines if ln.strip().startswith(start)]
    assert len(found) == 1, (start, lines)
    return found[0]


def _elasticity_table(lines: list[str], kind: str) -> dict[str, float]:
    """`{name: elasticity}` of the printed table of the first `kind` speed."""
    i = lines.index(f"elasticities (dV/dp * p/V) of the first {kind} speed:")
    table = {}
    for ln in lines[i + 1:]:
        if not ln.startswith("  "):
            break
        name, rest = ln.split(" = ")
        table[name.strip()] = float(rest.split()[-1])
    return table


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
    assert all({"v_from", "v_to", "real_unstable", "complex_unstable"} <= set(iv) for iv in ivs)
    assert (tmp_path / "vf.png").stat().st_size > 10_000
    assert (tmp_path / "vg.png").stat().st_size > 10_000


def test_bad_input_exits_with_a_message(capsys):
    assert main(["stability", "--h", "-0.01", "--vacuum"]) == 2
    err = capsys.readouterr().err
    assert "`--h` must be > 0 m" in err
    assert main(["stability", "--fluid-modes", "0"]) == 2
    assert "`--fluid-modes` must be a whole number >= 1" in capsys.readouterr().err


def test_run_scene_file_and_results_folder(tmp_path, capsys):
    scene = {"name": "small", "modes": 2, "fluid": {"circulation_modes": 6},
             "speed_range": [0, 700], "samples": 41}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    assert main(["run", str(path), "--out", str(tmp_path / "res")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "scene 'small'"
    model = jp.linear_model(PLATE, WATER, NS)
    vd = float(model.divergence_speeds()[0])
    assert _matches(_numbers(_line(lines, "first divergence:"))[0], vd, 6)
    assert _line(lines, "stability map [m/s]:")
    assert _matches(_numbers(_line(lines, "divergence (divergence):"))[0], vd, 10)
    table = _line(lines, "elasticities of the first divergence speed:").split(": ")[1]
    e = {k: float(v) for k, v in (item.split() for item in table.split(", "))}
    assert list(e) == ["h", "a", "b", "E", "nu", "rho", "rho_fluid"]
    assert (e["h"], e["E"], e["rho_fluid"], abs(e["rho"])) == (1.5, 0.5, -0.5, 0.0)
    assert lines[-1].startswith("wrote: ") and str(tmp_path / "res" / "results.json") in lines[-1]
    res = json.loads((tmp_path / "res" / "results.json").read_text())
    assert res["scene"]["name"] == "small"
    assert res["linear"]["stability_map"][-1]["v_to"] == 700.0
    assert "mode_shapes.png" in lines[-1] and (tmp_path / "res" / "mode_shapes.png").exists()
    div = [p for p in res["critical"]["points"] if p["kind"] == "divergence"][0]
    shape = np.array([complex(*z) for z in div["mode_shape"]])
    assert shape.shape == (NS * NS,) and abs(np.linalg.norm(shape) - 1) < 1e-12


def test_run_piston_scene(tmp_path, capsys):
    air = jp.PistonTheory(mach=2.0, aerodynamic_damping=False)
    lam_exact = 63 * np.pi**4 / 16
    v_top = float(air.speed_for_lambda(ALU, 600.0))
    plate = {k: float(getattr(ALU, k)) for k in ("a", "b", "h", "E", "nu", "rho")}
    scene = {"name": "panel", "plate": plate, "modes": 2, "samples": 41,
             "fluid": {"model": "piston", "mach": 2.0, "aerodynamic_damping": False},
             "speed_range": [0, v_top], "analyses": ["linear"]}
    path = tmp_path / "panel.json"
    path.write_text(json.dumps(scene))
    assert main(["run", str(path), "--out", str(tmp_path / "res")]) == 0
    lines = capsys.readouterr().out.splitlines()
    onset = _numbers(_line(lines, "first coalescence flutter onset:"))
    assert _matches(onset[0], float(air.speed_for_lambda(ALU, lam_exact)), 8)
    assert _matches(onset[1], lam_exact, 5)
    res = json.loads((tmp_path / "res" / "results.json").read_text())
    assert res["inputs"]["fluid"]["mach"] == 2.0
    assert res["linear"]["flutter_kind"] == "coalescence_flutter"
    assert "mach" not in res["linear"]["first_flutter"]  # no sound speed under piston theory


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
    with pytest.raises(ValueError, match="`plate.h`"):
        Scene(plate={"h": -1.0})


def test_vacuum_scene_never_builds_the_fluid_kernel(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("the fluid kernel was built for an in-vacuo scene")

    monkeypatch.setattr(sine, "hypersingular_matrix", forbidden)
    out = run_scene(Scene(fluid=None, modes=2, speed_range=(0.0, 100.0), samples=5))
    assert out["linear"]["divergence_speeds"] == []
    keys = ("v_from", "v_to", "real_unstable", "complex_unstable")
    assert [{k: iv[k] for k in keys} for iv in out["linear"]["stability_map"]] == [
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
    # As the text: lambda, q = lambda beta D / (2 a^3) and rho_c = 2 q / (M c)^2, and no
    # speed (the model's U at the given rho is at odds with M = 2).
    D = 7e10 * 0.001**3 / (12 * (1 - 0.3**2))
    assert "speed" not in p and "speed_range" not in out
    assert abs(p["q"] - p["lambda"] * math.sqrt(3) * D / (2 * 0.5**3)) < 1e-10 * p["q"]
    assert abs(p["rho_c"] - 2 * p["q"] / 680.0**2) < 1e-12 * p["rho_c"]
    assert abs(p["sweep_lambda"] - p["lambda"]) < 1e-3 * p["lambda"]


def _matches(printed: float, value: float, digits: int) -> bool:
    """`printed` is `value` shown with `digits` significant digits (half a unit in the
    last digit, with a little slack for the binary representation)."""
    unit = 10.0 ** (math.floor(math.log10(abs(value))) - digits + 1) if value else 10.0**-digits
    return abs(printed - value) <= 0.51 * unit


def _dry_frequencies_hz(plate, modes):
    """Closed form `pi^2 (r^2/a^2 + s^2/b^2) sqrt(D / (rho h))`, sorted, Hz."""
    a, b, h, E, nu, rho = (float(getattr(plate, k)) for k in ("a", "b", "h", "E", "nu", "rho"))
    D = E * h**3 / (12 * (1 - nu**2))
    r = np.arange(1, modes + 1)
    w = np.pi**2 * ((r[:, None] / a) ** 2 + (r[None, :] / b) ** 2) * np.sqrt(D / (rho * h))
    return np.sort(w.ravel()) / (2 * np.pi), D


def test_stability_text(capsys):
    assert main(["stability", *SMALL, "--v-max", "800", "--samples", "81"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "scene 'stability'"
    dry, D = _dry_frequencies_hz(PLATE, NS)
    printed = _numbers(_line(lines, "first frequencies in vacuo [Hz]:"))
    np.testing.assert_allclose(printed, dry[:3], atol=0.0051)
    model = jp.linear_model(PLATE, WATER, NS)
    wet = np.asarray(model.natural_frequencies())[:3] / (2 * np.pi)
    np.testing.assert_allclose(_numbers(_line(lines, "first frequencies in fluid [Hz]:")), wet,
                               atol=0.0051)
    vd, vr = (float(v) for v in model.divergence_speeds()[:2])
    v, lam = _numbers(_line(lines, "first divergence:"))
    assert _matches(v, vd, 6) and _matches(lam, 1000.0 * vd**2 * 0.5**3 / D, 5)
    flutter = _line(lines, "first coupled-mode flutter onset:")
    t = [t for t in jp.stability_map(model, 800.0, num=81).transitions
         if t.kind == "coupled_mode_flutter"][0]
    vf = float(jp.solve_critical_point(model, "coupled_mode_flutter", t.speed, t.frequency).speed)
    assert _matches(_numbers(flutter)[0], vf, 8), (flutter, vf)
    # The map: stable, divergence, restabilised, flutter to the end of the range.
    i = lines.index("stability map [m/s]:")
    rows = lines[i + 1:]
    assert len(rows) == 4
    expected = [(0.0, vd, "stable"), (vd, vr, "unstable: 1 real, 0 complex"),
                (vr, vf, "stable"), (vf, 800.0, "unstable: 0 real, 2 complex")]
    for row, (lo, hi, state) in zip(rows, expected):
        assert row.endswith(state), row
        np.testing.assert_allclose(_numbers(row)[:2], [lo, hi], atol=5.1e-5)


def test_flutter_text_water_default_range(capsys):
    # No --v-max and no --json: the range is twice the first divergence speed (this
    # used to crash formatting v_max=None).
    assert main(["flutter", *SMALL, "--samples", "81"]) == 0
    lines = capsys.readouterr().out.splitlines()
    model = jp.linear_model(PLATE, WATER, NS)
    vd, vr = (float(v) for v in model.divergence_speeds()[:2])
    assert lines[0] == f"critical points on [0, {2 * vd:.6g}] m/s (water):"
    div = _numbers(_line(lines, "divergence: V ="))
    assert _matches(div[0], vd, 10) and div[2] == 0.0 and div[3] >= 1  # V, lambda, f, steps
    assert _matches(div[1], float(model.dynamic_pressure_parameter(vd)), 6)
    assert _matches(_numbers(_line(lines, "divergence (restabilisation): V ="))[0], vr, 10)
    fl = _numbers(_line(lines, "coupled_mode_flutter: V ="))
    p = jp.solve_critical_point(model, "coupled_mode_flutter", 0.97 * fl[0],
                                0.9 * 2 * np.pi * fl[2])
    assert _matches(fl[0], float(p.speed), 10)
    assert abs(fl[2] - float(p.frequency) / (2 * np.pi)) <= 5.1e-5  # printed .4f
    # Elasticities: exact consequences of V = sqrt(D/(rho_w a^3)) F(mu, b/a).
    e_nu = 0.3**2 / (1 - 0.3**2)
    e = _elasticity_table(lines, "divergence")
    assert list(e) == ["h", "a", "b", "E", "nu", "rho", "rho_fluid"]
    for name, exact in (("h", 1.5), ("E", 0.5), ("nu", e_nu), ("rho", 0.0), ("rho_fluid", -0.5)):
        assert abs(e[name] - exact) <= 5.1e-6, name
    assert abs(e["a"] + e["b"] + 1.5) <= 1.1e-5
    e = _elasticity_table(lines, "coupled_mode_flutter")
    assert abs(e["E"] - 0.5) <= 5.1e-6 and abs(e["nu"] - e_nu) <= 5.1e-6
    assert abs(e["h"] - 1.5 - e["rho"]) <= 1.1e-5
    assert abs(e["rho_fluid"] + 0.5 + e["rho"]) <= 1.1e-5
    assert abs(e["a"] + e["b"] + e["h"]) <= 1.6e-5
    assert e["rho"] < -1e-3  # flutter, unlike divergence, depends on the mass ratio


def test_flutter_text_piston(capsys):
    argv = ["flutter", "--fluid", "piston", "--no-aero-damping", "--modes", "2", "--h", "0.001",
            "--E", "7e10", "--rho", "2700", "--lambda-max", "600", "--samples", "41"]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    _, D = _dry_frequencies_hz(ALU, NS)
    beta, rho, a = math.sqrt(2.0**2 - 1), 1.225, 0.5

    def speed(lam):  # lambda = rho U^2 a^3 / (beta D)
        return math.sqrt(lam * beta * D / (rho * a**3))

    # Piston theory reports lambda, the dynamic pressure and, at the stated sound
    # speed (default 340 m/s), U = M c and the density at which lambda_cr is reached;
    # no speed inconsistent with the Mach number.
    assert lines[0] == "critical points on lambda in [0, 600] (piston theory, M = 2, " \
        "rho = 1.225 kg/m^3):"
    assert "U = M c = 680 m/s" in lines[1]
    assert not any(" m/s" in ln for ln in lines[2:])
    lam_exact = 63 * np.pi**4 / 16  # two chordwise modes, square plate
    lam, q, _, rho_c, _, steps = _numbers(_line(lines, "coalescence_flutter: lambda ="))
    assert _matches(lam, lam_exact, 10) and steps >= 1
    # lambda = 2 q a^3 / (beta D) = rho_c (M c)^2 a^3 / (beta D)
    assert _matches(q, lam_exact * beta * D / (2 * a**3), 6)
    assert _matches(rho_c, lam_exact * beta * D / (680.0**2 * a**3), 6)
    assert main([*argv, "--sound-speed", "300", "--no-sensitivities"]) == 0
    other = capsys.readouterr().out.splitlines()
    assert "U = M c = 600 m/s" in other[1]
    rho_c = _numbers(_line(other, "coalescence_flutter: lambda ="))[3]
    assert _matches(rho_c, lam_exact * beta * D / (600.0**2 * a**3), 6)
    # lambda_cr is a pure number here, so V = sqrt(lambda_cr beta D / (rho a^3)) exactly.
    e = _elasticity_table(lines, "coalescence_flutter")
    assert list(e) == ["h", "a", "b", "E", "nu", "rho", "rho_fluid", "mach"]
    exact = {"h": 1.5, "E": 0.5, "nu": 0.3**2 / (1 - 0.3**2), "rho": 0.0, "rho_fluid": -0.5,
             "mach": 0.5 * 2.0**2 / (2.0**2 - 1)}
    for name, value in exact.items():
        assert abs(e[name] - value) <= 5.1e-6, name
    assert abs(e["a"] + e["b"] + 1.5) <= 1.1e-5


def test_simulate_text(capsys):
    # At rest in water the (1,1) mode is the only doubly symmetric one of Ns = 2: it
    # oscillates alone (linear and cubic terms keep the symmetry), its amplitude
    # bounded by the initial one (energy).
    argv = ["simulate", "--speed", "0", *SMALL, "--periods", "2", "--saves", "101"]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    f1 = float(jp.linear_model(PLATE, WATER, NS).natural_frequencies()[0]) / (2 * np.pi)
    head = _numbers(lines[0])
    assert lines[0].startswith("integrated ") and "at V = 0.0 m/s" in lines[0]
    assert _matches(head[0], 2.0 / f1 * 1e3, 4) and head[1] == 2.0
    assert head[-1] >= 10 and head[-1] == int(head[-1])  # steps
    # The other modes are round-off (below 1e-9 of it): not listed.
    assert lines[1] == "max |theta| per mode [m], largest first: (1,1) 1.000e-02 (and 3 smaller)"


def test_scene_fluid_models_and_design():
    scene = Scene(fluid={"model": "piston", "mach": 2.0, "rho": 1.3,
                         "aerodynamic_damping": False},
                  plate={"h": 0.001}, modes=2, damping_ratio=0.02,
                  inplane_loads=(100.0, -50.0), nonlinear={"edges": "immovable"})
    d = scene.design
    assert isinstance(d, jp.Design) and isinstance(d.fluid, jp.PistonTheory)
    assert float(d.fluid.mach) == 2.0 and float(d.fluid.rho) == 1.3
    assert d.fluid.aerodynamic_damping is False
    assert float(d.plate.h) == 0.001 and float(d.damping_ratio) == 0.02
    assert d.inplane_loads.tolist() == [100.0, -50.0] and d.edges == "immovable"
    assert list(d.parameters()) == ["h", "a", "b", "E", "nu", "rho", "rho_fluid", "mach",
                                    "damping_ratio", "Nx", "Ny"]
    # JSON round trip, and the inputs name the model.
    again = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
    assert again == scene
    assert again.inputs()["fluid"]["model"] == "first-order supersonic piston theory"
    assert again.inputs()["inplane_loads"] == [100.0, -50.0]
    # The workspace builds with `build`: loads and damping are in the model.
    ws = jp._app.scene.Workspace(scene)
    np.testing.assert_array_equal(ws.linear_model.stiffness, jp.build(d, 2).stiffness)
    plain = jp.linear_model(d.plate, d.fluid, 2)
    kg = jp.geometric_stiffness(d.plate, 2, 100.0, -50.0)
    np.testing.assert_allclose(ws.linear_model.stiffness, plain.stiffness + kg, rtol=1e-14)
    assert np.all(np.diag(np.asarray(ws.linear_model.damping)) > 0)
    # The default scene: the seed in water, undamped (0 means none).
    d = Scene().design
    assert isinstance(d.fluid, jp.PotentialFlow) and d.fluid.circulation_modes == 16
    assert d.damping_ratio is None and d.inplane_loads is None and d.curvature is None


def test_scene_unknown_keys_list_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown keys \['mach'\]; use \['model', 'rho', "
                                         r"'circulation_modes', 'sound_speed', "
                                         r"'circulation_basis'\]"):
        Scene(fluid={"model": "potential", "mach": 2.0})
    with pytest.raises(ValueError, match=r"unknown circulation_basis 'chebyshev'; use one "
                                         r"of \['sine', 'edge'\]"):
        Scene(fluid={"circulation_basis": "chebyshev"})
    edge = Scene(fluid={"circulation_modes": 6, "circulation_basis": "edge"}, modes=2)
    assert isinstance(edge.design.fluid.basis, jp.EdgeBasis)
    assert edge.inputs()["fluid"]["circulation_basis"] == "edge"
    with pytest.raises(ValueError, match=r"unknown keys \['circulation_modes'\]; use \['model', "
                                         r"'mach', 'rho', 'aerodynamic_damping', 'one_sided'\]"):
        Scene(fluid={"model": "piston", "mach": 2.0, "circulation_modes": 8})
    with pytest.raises(ValueError, match=r"unknown model 'vortex'; use one of \['potential', "
                                         r"'piston'\]"):
        Scene(fluid={"model": "vortex"})
    with pytest.raises(ValueError, match="needs `mach`"):
        Scene(fluid={"model": "piston"})
    with pytest.raises(ValueError, match=r"unknown keys \['plates'\]; use \[.*'inplane_loads'"):
        Scene.from_dict({"plates": {}})
    with pytest.raises(ValueError, match="inplane_loads"):
        Scene.from_dict({"inplane_loads": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match="`nonlinear.edges`"):
        Scene(nonlinear={"edges": "clamped"})
    with pytest.raises(ValueError, match="`fluid.mach` must exceed 1"):
        Scene(fluid={"model": "piston", "mach": 0.8})
    with pytest.raises(ValueError, match="`damping_ratio` must be >= 0"):
        Scene(damping_ratio=-0.1)


def test_flutter_command_rejects_negative_damping(capsys):
    assert main(["flutter", *SMALL, "--damping-ratio", "-0.01", "--no-sensitivities"]) == 2
    assert "`--damping-ratio` must be >= 0" in capsys.readouterr().err


SHELL_ARGS = ["--a", "0.4", "--b", "0.8", "--h", "0.003", "--E", "70e9", "--nu", "0.33",
              "--rho", "2700", *SMALL, "--samples", "41"]


def test_curvature_changes_stability_and_flutter(capsys):
    # The aluminium shell in water: curvature must change the linear results
    # of `stability` and `flutter`, to the library's numbers.
    plate = jp.Plate(a=0.4, b=0.8, h=0.003, E=70e9, nu=0.33, rho=2700.0)
    shell = jp.build(jp.Design(plate, WATER, curvature=(0.0, 0.5)), NS)
    flat = jp.build(jp.Design(plate, WATER), NS)
    speeds = {}
    for name, extra in (("flat", []), ("shell", ["--curvature", "0", "0.5"])):
        assert main(["stability", *SHELL_ARGS, *extra]) == 0
        lines = capsys.readouterr().out.splitlines()
        speeds[name] = _numbers(_line(lines, "first divergence:"))[0]
        wet = _numbers(_line(lines, "first frequencies in fluid"))
        model = shell if name == "shell" else flat
        np.testing.assert_allclose(wet, np.asarray(model.natural_frequencies()[:3])
                                   / (2 * np.pi), rtol=0, atol=0.005)  # printed .2f
    assert speeds["shell"] > 3 * speeds["flat"]
    for name, model in (("flat", flat), ("shell", shell)):
        assert speeds[name] == pytest.approx(float(model.divergence_speeds()[0]), rel=1e-5)
    assert main(["flutter", *SHELL_ARGS, "--curvature", "0", "0.5",
                 "--no-sensitivities"]) == 0
    lines = capsys.readouterr().out.splitlines()
    first = [ln for ln in lines if ln.strip().startswith("divergence:")][0]
    assert _numbers(first)[0] == pytest.approx(float(shell.divergence_speeds()[0]), rel=1e-9)


def test_equilibria_that_all_fail_exit_nonzero(monkeypatch, capsys, tmp_path):
    # Every sample a failure (Newton reported not converged): nothing is plotted or
    # fitted and the command exits 1.
    import equinox as eqx

    import jaxplate._analyses.equilibria as eqmod

    original = eqmod.equilibrium_branch

    def failing(*args, **kwargs):
        b = original(*args, **kwargs)
        return eqx.tree_at(lambda b: b.converged, b, np.zeros_like(b.converged))

    monkeypatch.setattr(eqmod, "equilibrium_branch", failing)
    rc = main(["equilibria", *SMALL, "--points", "4", "--plot", str(tmp_path)])
    captured = capsys.readouterr()
    assert rc == 1
    assert "analysis failed" in captured.err and "no buckled state" in captured.err
    assert "(not fitted)" in captured.out
    assert not (tmp_path / "equilibria.png").exists()


def test_version_and_defaults_in_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"jaxplate {jp.__version__}"
    with pytest.raises(SystemExit):
        main(["flutter", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "thickness, m (default: 0.02)" in text
    assert "(default: 201)" in text and "(default: 1500.0)" in text  # samples, lambda-max
    assert "(default: None)" not in text and "(default: False)" not in text


def test_stability_plot_writes_a_sol145_flutter_summary(capsys, tmp_path):
    import csv

    assert main(["stability", *SMALL, "--v-max", "800", "--samples", "81",
                 "--plot", str(tmp_path)]) == 0
    assert "flutter_summary.csv" in capsys.readouterr().out  # listed as written
    with (tmp_path / "flutter_summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    text = (tmp_path / "flutter_summary.txt").read_text()
    assert text.startswith("FLUTTER SUMMARY") and "MODE 1  (1,1)" in text
    assert "-0.00000" not in text and "+0.00000" not in text  # neutral: unsigned zero
    model = jp.linear_model(PLATE, WATER, NS)
    wet = np.sort(np.asarray(model.natural_frequencies())) / (2 * np.pi)
    first = sorted(float(r["frequency_hz"]) for r in rows if float(r["speed_m_s"]) == 0.0)
    np.testing.assert_allclose(first, wet, rtol=1e-8)
    v_fl = jp.stability_map(model, 800.0, num=81).flutter_speed
    grows = False
    for r in rows:
        v, g, f = (float(r[k]) for k in ("speed_m_s", "damping_g", "frequency_hz"))
        s = np.asarray(model.eigenvalues(v))
        if np.isfinite(g):  # an oscillating mode: one eigenvalue s has this g and f
            s = s[s.imag > 0]  # (past flutter a pair shares f, with g and -g)
            match = (np.abs(s.imag / (2 * np.pi) - f) <= 1e-6 * max(f, 1.0)) & (
                np.abs(2 * s.real / s.imag - g) <= 1e-6)
            assert match.any(), (v, g, f)
            if v < 300.0:  # conservative and undamped: neutral before divergence
                assert abs(g) < 1e-6
            grows |= v > v_fl and g > 1e-3
    assert grows  # past the coupled-mode flutter onset a pair has g > 0


def test_default_scene_is_float64_although_jaxplate_was_imported_first():
    # `jaxplate run` imports the package (x64 off) before main() turns float64 on; a
    # scene built at import held a float32 plate (h = 0.01999999955) and shifted the
    # seed's divergence speed by 2e-8.
    code = (
        "import jaxplate, jax; from jaxplate._app.scene import default_scene; "
        "jax.config.update('jax_enable_x64', True); "
        "print(default_scene().design.plate.h.dtype, repr(float(default_scene().design.plate.h)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["float64", "0.02"]


def test_rectangular_modes_on_the_command_line_and_in_scenes(capsys):
    # Undamped piston theory with 4 chordwise modes and one spanwise: the square
    # plate's lambda_cr of 4 x 4 modes, 505.128 (the spanwise modes decouple).
    code = main(["flutter", "--fluid", "piston", "--no-aero-damping", "--a", "0.5", "--b",
                 "0.5", "--h", "1e-3", "--E", "7e10", "--rho", "2700", "--modes", "4", "1",
                 "--no-sensitivities"])
    out = capsys.readouterr().out.splitlines()
    assert code == 0
    line = _line(out, "coalescence_flutter")
    assert abs(_numbers(line.split("lambda = ")[1])[0] - 505.128) < 1e-3
    scene = Scene.from_dict({"name": "panel", "modes": [4, 1], "fluid": None,
                             "analyses": ["linear"]})
    assert scene.modes == (4, 1) and scene.inputs()["plate_modes"] == [4, 1]
    assert main(["stability", "--modes", "3", "2", "1"]) == 2
    assert "NS or NX NY" in capsys.readouterr().err
    with pytest.raises(ValueError, match="modes"):
        Scene(modes=(0, 2))


def test_convergence_command_and_its_extrapolation(capsys):
    from jaxplate._app.convergence import _richardson

    n = np.array([8.0, 12.0, 16.0])
    q_inf, p = _richardson(n, 3.0 + 2.0 * n**-1.5)
    assert abs(q_inf - 3.0) < 1e-9 and abs(p - 1.5) < 1e-6
    assert np.isnan(_richardson(n, np.array([1.0, 2.0, 1.5]))[0])  # not monotone
    code = main(["convergence", "--modes", "2", "--fluid-modes", "6", "--plate-ladder", "2",
                 "3", "--fluid-ladder", "6", "8", "12", "--quiet"])
    lines = capsys.readouterr().out.splitlines()
    assert code == 0
    assert lines[0].startswith("first divergence speed [m/s] at the setting Ns = 2, N1 = 6")
    got = {int(re.match(r"\s*N1 =\s*(\d+):", ln).group(1)): _numbers(ln)[-1]
           for ln in lines if ln.strip().startswith("N1 =")}
    assert sorted(got) == [6, 8, 12]
    exact = {}
    for n1, value in got.items():  # each rung is the model's own divergence speed
        model = jp.linear_model(PLATE, jp.PotentialFlow(circulation_modes=n1), 2)
        exact[n1] = float(model.divergence_speeds()[0])
        assert abs(value / exact[n1] - 1) < 1e-7
    ext = _line(lines, "extrapolated in N1")
    q_inf, p = _richardson(np.array([6.0, 8.0, 12.0]), np.array([exact[6], exact[8],
                                                                 exact[12]]))
    assert abs(_numbers(ext)[1] / q_inf - 1) < 1e-7 and 0.5 < p < 2.0
    with pytest.raises(SystemExit):  # argparse refuses an unknown quantity
        main(["convergence", "--quantity", "mass"])
    assert main(["convergence", "--plate-ladder", "0", "2"]) == 2
    assert "--plate-ladder" in capsys.readouterr().err


def test_error_messages_name_the_command_line_flag(capsys):
    assert main(["stability", *SMALL, "--v-max", "-5"]) == 2
    assert "`--v-max` must be > 0.0 m/s" in capsys.readouterr().err
    assert main(["stability", "--modes", "2", "--fluid-modes", "0"]) == 2
    assert "`--fluid-modes` must be" in capsys.readouterr().err
    assert main(["stability", *SMALL, "--rho", "-1"]) == 2  # plate or fluid density: no hint
    assert "on the command line" not in capsys.readouterr().err


def test_equilibria_summary_says_when_the_branch_fell_onto_the_flat_state():
    from jaxplate._app.run import equilibria_summary

    branch = {"max_deflection": [1e-5, np.nan, np.nan], "converged": [True, False, False],
              "stable": [True, False, False], "speeds": [42.87, 50.0, 60.0], "events": [],
              "result": "spurious_root", "message": "(the critical-point message)"}
    res = {"divergence_speed": 42.86, "branches": [branch], "thickness": 0.003,
           "amplitude_exponent_near_onset": None, "failed_samples": [2, 2]}
    text = equilibria_summary(res)
    assert "fell onto the flat state (2 of 3 samples without a buckled state)" in text
    assert "critical-point message" not in text
    assert text.count("no state (Newton failed") == 2


def test_in_process_main_leaves_the_callers_garbage_collection_alone(capsys):
    # Only the console script's own process (`entry`) freezes its imports and runs
    # with collection held off until then; a notebook or test calling `main` keeps
    # its collector as it was.
    import gc

    frozen, enabled = gc.get_freeze_count(), gc.isenabled()
    assert main(["stability", "--vacuum", "--modes", "2", "--samples", "5", "--json"]) == 0
    assert gc.get_freeze_count() == frozen and gc.isenabled() == enabled
