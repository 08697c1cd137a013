"""The default job's speed-ups that change how, not what, it computes: analyses
side by side in threads (`run_scene(workers=...)`), figures drawn in a second
process (`run_scene(figure_process=True)`) and XLA's light compilation for
compile-bound commands (`cache.light_compilation`)."""

import json
import subprocess
import sys
import textwrap

import equinox as eqx
import jax
import jax.monitoring
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._app import run as run_module
from jaxplate._app.cache import light_compilation
from jaxplate._app.cli import main
from jaxplate._app.figure_process import FigureDrawer
from jaxplate._app.run import run_scene
from jaxplate._app.scene import Scene
from jaxplate._physics.kernels import hypersingular_matrix

SMALL = dict(name="small", modes=2, fluid={"circulation_modes": 6}, speed_range=(0.0, 700.0),
             samples=41)


def _flag() -> bool:
    return bool(jax.config.read("jax_disable_most_optimizations"))


@pytest.mark.default_compilation
def test_threads_and_figure_process_change_nothing(tmp_path):
    runs = {}
    for workers, separate in ((0, False), (2, True)):
        out_dir = tmp_path / f"w{workers}"
        out = run_scene(Scene(**SMALL), out_dir, workers=workers, figure_process=separate)
        summary = out["summary"].splitlines()
        assert summary[-1].startswith("wrote: ")
        written = [s.rsplit("/", 1)[-1] for s in summary[-1][len("wrote: "):].split(", ")]
        runs[workers] = (summary[:-1], written,
                         json.loads((out_dir / "results.json").read_text()),
                         sorted(p.name for p in out_dir.iterdir()))
    serial, threaded = runs[0], runs[2]
    assert threaded[0] == serial[0]  # every printed number
    assert threaded[1] == serial[1]  # the same files, listed in the same order
    assert threaded[2] == serial[2]  # results.json, every value
    assert threaded[3] == serial[3]
    assert {"equilibria.png", "mode_shapes.png", "tracked_branches.json", "vf.png",
            "vg_tracked.png", "flutter_summary.csv"} <= set(threaded[3])
    for name in ("vf.png", "equilibria.png", "mode_shapes.png"):  # drawn, not empty
        assert (tmp_path / "w2" / name).stat().st_size > 10_000
    # The elasticities (computed in a worker) are those of the first divergence.
    table = threaded[2]["critical"]["elasticities"]["divergence"]
    assert table["h"]["elasticity"] == pytest.approx(1.5, abs=1e-9)


def test_an_equilibria_only_scene_draws_its_figure_without_a_stability_map(tmp_path):
    # No "linear" analysis: no stability map, so the buckled states are drawn
    # without the flat state's stability (the copy for the figure process is None).
    scene = Scene(**{**SMALL, "samples": 11, "analyses": ("equilibria",)})
    out = run_scene(scene, tmp_path, figure_process=True)
    assert "linear" not in out and out["equilibria"]["branches"]
    assert (tmp_path / "equilibria.png").stat().st_size > 10_000


def test_an_error_in_a_worker_reaches_the_caller(monkeypatch):
    def broken(ws, v_max=None):
        raise ValueError("`v_max` broken on purpose")

    monkeypatch.setattr(run_module, "equilibria", broken)
    with pytest.raises(ValueError, match="broken on purpose"):
        run_scene(Scene(**{**SMALL, "samples": 11}), workers=2)


def test_workers_must_be_a_whole_number():
    with pytest.raises(ValueError, match="`workers`"):
        run_scene(Scene(**SMALL), workers=-1)
    with pytest.raises(ValueError, match="`workers`"):
        run_scene(Scene(**SMALL), workers=1.5)


def test_light_compilation_is_scoped_and_can_be_turned_off(monkeypatch):
    monkeypatch.delenv("JAXPLATE_FULL_OPTIMIZATION", raising=False)
    suite = _flag()  # the suite compiles light (conftest); start from full here
    jax.config.update("jax_disable_most_optimizations", False)
    try:
        assert not _flag()
        with light_compilation() as light:
            assert light and _flag()
        assert not _flag()
        with light_compilation(False) as light:
            assert not light and not _flag()
        monkeypatch.setenv("JAXPLATE_FULL_OPTIMIZATION", "1")
        with light_compilation() as light:
            assert not light and not _flag()
        # A command restores the setting it found, after success and after failure.
        monkeypatch.delenv("JAXPLATE_FULL_OPTIMIZATION")
        assert main(["stability", "--vacuum", "--modes", "2", "--v-max", "10",
                     "--samples", "5"]) == 0
        assert not _flag()
        assert main(["stability", "--h", "-1", "--vacuum"]) == 2
        assert not _flag()
    finally:
        jax.config.update("jax_disable_most_optimizations", suite)


def test_light_compilation_computes_the_same_numbers():
    """One program (the kernel and the model's reads, in a function made afresh
    each time so that nothing compiled earlier is reused: each is compiled, as
    `jax.monitoring` counts) compiled fully optimised and light agrees to
    round-off."""
    compiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda name, secs, **kw: compiles.append(name)
        if name == "/jax/core/compile/backend_compile_duration" else None)
    model = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=6), 2)

    def numbers():
        def reads(m, a, b):
            lam = m.system().eigenvalues(300.0)
            return (hypersingular_matrix(a, b, 6), m.divergence_speeds(),
                    m.natural_frequencies(), jnp.sort(jnp.abs(lam)))

        before = len(compiles)
        out = [np.asarray(x).ravel() for x in eqx.filter_jit(reads)(model, 0.5, 0.7)]
        assert len(compiles) > before  # compiled now, under the setting in force
        return np.concatenate(out)

    suite = _flag()
    jax.config.update("jax_disable_most_optimizations", False)
    try:
        full = numbers()
        with light_compilation() as on:
            assert on
            light = numbers()
    finally:
        jax.config.update("jax_disable_most_optimizations", suite)
    np.testing.assert_allclose(light, full, rtol=1e-12)


def test_figure_process_answers_and_reports_errors():
    import math

    drawer = FigureDrawer(True)
    try:
        ok = drawer.submit(math.hypot, 3.0, 4.0)
        bad = drawer.submit(math.sqrt, -1.0)
        assert ok.result(timeout=120) == 5.0
        with pytest.raises(ValueError, match="math domain error"):
            bad.result(timeout=120)
    finally:
        drawer.close()


def test_the_figure_process_imports_no_jax_and_refuses_jax_objects():
    # Its modules load without JAX (importing it would cost the figure process a
    # second or more, on the core the computation shares) ...
    code = ("import sys\n"
            "from jaxplate._app import figure_process, flutter_summary\n"
            "from jaxplate._app import plotting, plotting_shapes, plotting_tracked\n"
            "print(sorted(m for m in ('jax', 'jaxlib', 'equinox') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
    # ... and a JAX array sent to it is an error of that request, not a silent import
    # (which, without the parent's x64 setting, would round it to float32).
    import math

    drawer = FigureDrawer(True)
    try:
        bad = drawer.submit(math.hypot, jnp.asarray(3.0), 4.0)
        ok = drawer.submit(math.hypot, np.float64(3.0), 4.0)
        with pytest.raises(Exception, match="figure data must be plain"):
            bad.result(timeout=120)
        assert ok.result(timeout=120) == 5.0
    finally:
        drawer.close()


def test_the_payloads_carry_what_the_figures_read():
    # The figures read the results' to_dict() payloads: what they rebuild from them
    # is what the results hold.
    from jaxplate._analyses.tracking import track_branches
    from jaxplate._app.figure_process import stability_payload
    from jaxplate._app.flutter_summary import tracked_arrays
    from jaxplate._app.plotting import interval_stable
    from jaxplate._app.scene import Workspace

    model = Workspace(Scene(**SMALL)).linear_model
    smap = jp.stability_map(model, 700.0, num=41)
    data = stability_payload(smap)
    np.testing.assert_array_equal(data["eigenvalues"], np.asarray(smap.eigenvalues))
    np.testing.assert_array_equal(data["speeds"], np.asarray(smap.speeds))
    assert [(i["v_from"], i["v_to"], interval_stable(i)) for i in data["stability_map"]] == [
        (i.v_from, i.v_to, i.stable) for i in smap.intervals]
    assert any(not interval_stable(i) for i in data["stability_map"])  # both kinds occur
    assert [(t["speed"], t["kind"]) for t in data["transitions"]] == [
        (t.speed, t.kind) for t in smap.transitions]
    tracked = track_branches(model, smap.speeds)
    plain = tracked_arrays(json.loads(json.dumps(tracked.to_dict())))  # as JSON holds it
    np.testing.assert_array_equal(plain["unstable"], tracked.unstable())
    assert plain["unstable"].any()
    assert plain["labels"] == [tracked.label_text(k) for k in range(tracked.num_branches)]
    np.testing.assert_array_equal(plain["parent"], tracked.parent)
    lam = np.asarray(tracked.eigenvalues)
    assert np.array_equal(np.isnan(plain["eigenvalues"]), np.isnan(lam))
    finite = np.isfinite(lam)
    np.testing.assert_allclose(plain["eigenvalues"][finite], lam[finite], rtol=1e-15,
                               atol=0)


@pytest.mark.parametrize("separate", [False, True])
def test_a_failed_figure_loses_no_results(monkeypatch, tmp_path, separate):
    import math

    # The V-f / V-g figure fails (in the figure process too: the standard library's
    # hypot refuses its arguments); the results and the other figures are written.
    monkeypatch.setattr(run_module, "vf_vg_figures", math.hypot)
    scene = Scene(**{**SMALL, "analyses": ("linear", "critical")})
    out = run_scene(scene, tmp_path, figure_process=separate)
    assert not out["failures"] and len(out["figure_failures"]) == 1
    assert out["figure_failures"][0].startswith("V-f and V-g: TypeError")
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["linear"] == out["linear"] and saved["critical"]["points"]
    assert (tmp_path / "mode_shapes.png").stat().st_size > 10_000
    assert not (tmp_path / "vf.png").exists()


def test_an_unguarded_script_runs_once(tmp_path):
    """A script without `if __name__ == "__main__"` that draws in the figure process
    does not start itself again (as a `multiprocessing` spawn child would)."""
    script = tmp_path / "job.py"
    script.write_text(textwrap.dedent(f"""
        import jax
        jax.config.update("jax_enable_x64", True)
        from jaxplate._app.run import run_scene
        from jaxplate._app.scene import Scene
        print("START", flush=True)
        out = run_scene(Scene(fluid=None, modes=2, speed_range=(0.0, 50.0), samples=5,
                              analyses=("linear",)), {str(tmp_path / "res")!r},
                        figure_process=True)
        print("FILES", out["summary"].splitlines()[-1], flush=True)
    """))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("START") == 1
    assert "vf.png" in done.stdout and (tmp_path / "res" / "vf.png").stat().st_size > 10_000


def test_requests_after_the_figure_process_died_fail_instead_of_hanging():
    import math

    drawer = FigureDrawer(True)
    try:
        drawer._proc.kill()  # as if the worker crashed
        drawer._proc.wait()
        late = drawer.submit(math.hypot, 3.0, 4.0)
        with pytest.raises(RuntimeError, match="figure process ended"):
            late.result(timeout=60)
    finally:
        drawer.close()
