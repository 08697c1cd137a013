"""Command line. Every command builds a `Scene` (a `Design` and its analyses) from its flags."""

import argparse
import gc
import json
import os
import pathlib
import re
import sys
import threading
import time
import warnings

from .._xla_flags import jaxlib_version, with_flag

WATER_SOUND_SPEED = 1480.0  # m/s
AIR_SOUND_SPEED = 340.0  # m/s, sea level


class AnalysisFailed(Exception):
    """A whole analysis failed (exit status 1; bad input is status 2)."""


#: Exit status when the results were written but a figure failed (each is a warning).
EXIT_FIGURE_FAILED = 3
#: Exit status after Ctrl-C (128 + SIGINT, as a shell reports a process it stopped).
EXIT_INTERRUPTED = 130


def _fluid_from_args(args) -> dict | None:
    """The scene's `fluid` dict: water (potential flow), piston theory, or None."""
    if args.vacuum:
        return None
    if getattr(args, "fluid", "water") == "piston":
        return {"model": "piston", "mach": args.mach, "rho": args.air_density,
                "aerodynamic_damping": not args.no_aero_damping}
    c = WATER_SOUND_SPEED if args.sound_speed is None else args.sound_speed
    return {"model": "potential", "rho": args.fluid_density,
            "circulation_modes": args.fluid_modes, "sound_speed": c,
            "circulation_basis": args.circulation_basis}


def _modes(values: list[int]):
    """`--modes NS` or `--modes NX NY`."""
    if len(values) in (1, 2):
        return values[0] if len(values) == 1 else tuple(values)
    raise ValueError(f"`--modes` takes NS or NX NY, got {len(values)} numbers: {values}.")


def _scene_fields(args, name="stability", analyses=("linear",)) -> dict:
    """The scene's fields from the command's flags (plain data: `_check_before_jax`)."""
    from .scene_checks import PLATE_KEYS

    fields = {}
    if hasattr(args, "damping_ratio"):
        fields["damping_ratio"] = args.damping_ratio
    if hasattr(args, "edges"):
        fields["nonlinear"] = {"edges": args.edges, "curvature": tuple(args.curvature)}
    elif any(k != 0.0 for k in args.curvature):
        fields["nonlinear"] = {"curvature": tuple(args.curvature)}
    if getattr(args, "nx", 0.0) != 0.0 or getattr(args, "ny", 0.0) != 0.0:
        fields["inplane_loads"] = (args.nx, args.ny)
    return dict(name=name, plate={k: getattr(args, k) for k in PLATE_KEYS},
                fluid=_fluid_from_args(args), modes=_modes(args.modes),
                speed_range=(args.v_min, args.v_max), samples=args.samples,
                analyses=analyses, **fields)


def _scene_from_args(args, name="stability", analyses=("linear",)):
    """The `Scene` of the flags; under piston theory without `--v-max`, its range's top
    is the speed of `--lambda-max`."""
    import dataclasses

    from .scene import Scene

    scene = Scene(**_scene_fields(args, name, analyses))
    fluid = scene.design.fluid
    if args.v_max is None and getattr(args, "fluid", "") == "piston" and fluid is not None:
        v_top = float(fluid.speed_for_lambda(scene.design.plate, args.lambda_max))
        scene = dataclasses.replace(scene, speed_range=(args.v_min, v_top))
    return scene


def _report(args, out: dict, summary, files=(), drawn=()) -> int:
    """Print `out` (with the `files` written, as `"files"`) as JSON with `--json`, else
    `summary()` (called only then) and a `wrote: ...` line; the exit status:
    `EXIT_FIGURE_FAILED` when `drawn` is None (`_draw`: a figure failed)."""
    written = [str(f) for f in [*files, *(drawn or [])]]
    if written:
        out["files"] = written
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(summary() + ("\nwrote: " + ", ".join(written) if written else ""))
    return EXIT_FIGURE_FAILED if drawn is None else 0


def _write_json(folder, name: str, payload: dict) -> pathlib.Path:
    from .folder import write_atomic

    pathlib.Path(folder).mkdir(parents=True, exist_ok=True)
    return write_atomic(pathlib.Path(folder, name), json.dumps(payload, indent=2))


def _outcome(out: dict) -> int:
    """Warn of each figure of `run_scene`'s `out` that failed; the exit status.
    **Raises:** `AnalysisFailed` when an analysis failed as a whole."""
    from .folder import warn_figures

    warn_figures(out["figure_failures"])
    if out["failures"]:
        raise AnalysisFailed(" ".join(out["failures"]))
    return EXIT_FIGURE_FAILED if out["figure_failures"] else 0


def _draw(figure: str, module: str, plot: str, *args, **kwargs) -> list | None:
    """The files `<module>.<plot>(*args, **kwargs)` writes, or None after a warning
    naming `figure` (imported here: matplotlib may fail to load)."""
    import importlib

    from .folder import draw, warn_figures

    failures = []
    files = draw(figure, lambda: getattr(importlib.import_module(f"{__package__}.{module}"),
                                         plot)(*args, **kwargs), failures=failures)
    warn_figures(failures)
    return None if failures else files if isinstance(files, list) else [files]


def _cmd_stability(args) -> int:
    from .run import run_scene

    out = run_scene(_scene_from_args(args), args.plot, figures=args.plot is not None,
                    progress=args.progress, all_modes=args.all_modes,
                    figure_process=args.drawer)
    _report(args, {"inputs": out["inputs"], **out["linear"]}, lambda: out["summary"])
    return _outcome(out)


def _cmd_equilibria(args) -> int:
    from .jobs import equilibria
    from .run import equilibria_summary
    from .scene import Workspace

    scene = _scene_from_args(args, "equilibria", ("equilibria",))
    ws = Workspace(scene)
    say = args.progress
    say(f"linear model (modes {scene.modes})")
    ws.linear_model
    say(f"buckled states: von Karman terms and arclength continuation ({args.points} speeds)")
    res, branches = equilibria(ws, v_max=args.v_max, num=args.points)
    if res.get("failed"):
        print(equilibria_summary(res))
        raise AnalysisFailed(
            "equilibria: no buckled state was found (every Newton solve failed); nothing "
            "was plotted or fitted. Try more --points, fewer --modes, or a --v-max closer "
            "to the divergence speed."
        )
    payload = {"inputs": scene.inputs(), **res}
    files, drawn = [], []
    if args.plot is not None:
        from .._analyses.stability import stability_map

        say(f"figure: stability map over {args.samples} speeds, equilibria.png")
        smap = stability_map(ws.linear_model, max(b.speeds[-1] for b in branches)
                             if branches else args.v_max, num=args.samples)
        files = [_write_json(args.plot, "equilibria.json", payload)]
        drawn = _draw("buckled states", "plotting", "plot_equilibria", branches, smap,
                      float(ws.plate.h), args.plot, "equilibria")
    return _report(args, payload, lambda: equilibria_summary(res), files, drawn)


def _cmd_simulate(args) -> int:
    import numpy as np

    from .._analyses.simulate import simulate
    from .scene import Workspace

    scene = _scene_from_args(args, "simulate", ())
    ws = Workspace(scene)
    say = args.progress
    say(f"{'linear' if args.linear else 'reduced (von Karman)'} model, modes {scene.modes}")
    rom = ws.reduced_model if not args.linear else ws.linear_rom
    theta0 = np.zeros(rom.size)
    theta0[args.mode] = args.amplitude * float(ws.plate.h)
    duration = args.periods / (float(ws.linear_model.natural_frequencies()[0]) / (2 * np.pi))
    say(f"integrating {duration * 1e3:.4g} ms ({args.periods:g} periods) at V = "
        f"{args.speed:g} m/s (diffrax; compiles on the first run)")
    sim = simulate(rom, args.speed, theta0, np.zeros(rom.size), duration,
                   num_saves=args.saves, rtol=args.rtol, atol=args.rtol * 1e-2)
    if not bool(sim.successful):
        raise ValueError(
            f"integration failed ({sim.result}); the motion may grow without bound at "
            "this speed (check `jaxplate stability`) or need more steps: shorten "
            "--periods or loosen --rtol."
        )
    out = {"inputs": scene.inputs(), "speed": args.speed, "duration_s": duration,
           "initial_mode": args.mode, "initial_amplitude_h": args.amplitude,
           "num_steps": int(sim.num_steps),
           "max_abs_theta": np.abs(np.asarray(sim.theta)).max(axis=0).tolist()}
    if args.npz:
        pathlib.Path(args.npz).parent.mkdir(parents=True, exist_ok=True)
        np.savez(args.npz, t=np.asarray(sim.ts), theta=np.asarray(sim.theta),
                 theta_dot=np.asarray(sim.theta_dot), speed=args.speed)
    drawn = []
    if args.plot is not None:
        say("figures: time_history.png, phase.png")
        drawn = _draw("time history and phase plane", "plotting", "plot_simulation", sim,
                      args.plot, title="simulate", modes=rom.linear.modes)
    return _report(args, out, lambda: (
        f"integrated {duration * 1e3:.3f} ms ({args.periods} periods of the first wet "
        f"mode at rest) at V = {args.speed} m/s in {int(sim.num_steps)} steps\n"
        + _largest_modes(out["max_abs_theta"], rom.linear.mode_shape)),
        [args.npz] if args.npz else [], drawn)


def _largest_modes(amplitudes: list[float], shape, count: int = 6) -> str:
    """The `count` largest `max |theta|` by `(i,j)` label, largest first (those below
    1e-9 of the largest, round-off of a symmetry, left out)."""
    ny, top = shape[1], max(amplitudes)
    order = sorted(range(len(amplitudes)), key=lambda k: -amplitudes[k])
    shown = [k for k in order[:count] if amplitudes[k] >= 1e-9 * top]
    rest = len(amplitudes) - len(shown)
    return ("max |theta| per mode [m], largest first: "
            + ", ".join(f"({k // ny + 1},{k % ny + 1}) {amplitudes[k]:.3e}" for k in shown)
            + (f" (and {rest} smaller)" if rest else ""))


def _cmd_flutter(args) -> int:
    from .._analyses.critical import critical_points
    from .._analyses.stability import stability_map
    from .jobs import first_elasticities
    from .run import newton_steps
    from .scene import Workspace

    scene = _scene_from_args(args, "flutter", ("linear", "critical"))
    fluid = scene.design.fluid
    ws = Workspace(scene)
    say = args.progress
    say(f"linear model ({'in vacuo' if fluid is None else args.fluid}, modes "
        f"{scene.modes}) (compiles on the first run)")
    model = ws.linear_model

    def lam(v) -> float:
        return float(model.dynamic_pressure_parameter(v))

    say(f"stability sweep over {args.samples} speeds")
    smap = stability_map(model, scene.speed_range[1], v_min=args.v_min, num=args.samples)
    v_max = float(smap.speeds[-1])  # the default top (twice the first divergence) resolved
    say("critical points by Newton")
    cps = critical_points(model, stability=smap)
    rows = []
    for t, p in cps:
        row = {"transition": t.kind, "sweep_speed": t.speed,
               "before": list(t.before), "after": list(t.after)}
        if p is not None:
            row.update(p.to_dict())
            row.update({"lambda": lam(float(p.speed)), "status": p.status})
        rows.append(row)
    if not args.no_sensitivities:
        say("elasticities by implicit differentiation")
    table = {} if args.no_sensitivities else first_elasticities(ws, cps)
    fluid_name = "vacuum" if fluid is None else args.fluid
    piston = fluid_name == "piston"
    out = {"fluid": fluid_name, "critical_points": rows, "sensitivities": table}
    if piston:  # lambda, q and rho_c, no speed at odds with the Mach number (the note)
        c = AIR_SOUND_SPEED if args.sound_speed is None else args.sound_speed
        u_mach, rho = float(fluid.mach) * c, float(fluid.rho)
        for r in rows:
            r["sweep_lambda"] = lam(r.pop("sweep_speed"))
            if "kind" in r:
                r["q"] = 0.5 * rho * r.pop("speed") ** 2
                r["rho_c"] = 2.0 * r["q"] / u_mach**2
        out.update({"sound_speed": c, "speed_at_mach": u_mach,
                    "lambda_range": [lam(v) for v in (args.v_min, v_max)],
                    "note": "piston theory: U and M are independent; only lambda (q = rho "
                            "U^2 / 2 at beta = sqrt(M^2 - 1)) matters. U = M c at the stated "
                            "sound speed reaches the critical lambda at the density `rho_c`."})
    else:
        out["speed_range"] = [args.v_min, v_max]
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    if piston:
        lo, hi = out["lambda_range"]
        print(f"critical points on lambda in [{lo:.6g}, {hi:.6g}] (piston theory, "
              f"M = {float(fluid.mach):g}, rho = {rho:g} kg/m^3):")
        print(f"  (U and M are independent here; at c = {c:g} m/s the flow speed is "
              f"U = M c = {u_mach:.6g} m/s, critical at the density rho_c below)")
    else:
        print(f"critical points on [{args.v_min:g}, {v_max:.6g}] m/s ({fluid_name}):")
    if not rows:
        hint = "--lambda-max" if args.fluid == "piston" else "--v-max"
        print(f"  none: the plate is stable on this range; raise {hint} to look further.")
    for r in rows:
        if "kind" not in r:
            at = f"lambda = {r['sweep_lambda']:.8g}" if piston else \
                f"{r['sweep_speed']:.8g} m/s"
            print(f"  {r['transition']:>16s} at {at} (sweep only)")
            continue
        label = r["kind"] if r["transition"] == r["kind"] else \
            f"{r['kind']} ({r['transition']})"
        status = "" if r["converged"] else "  NOT CONVERGED: " + r["status"]
        steps = newton_steps(r["newton_steps"])
        if piston:
            print(f"  {label:>36s}: lambda = {r['lambda']:.10g}, q = {r['q']:.6g} Pa, "
                  f"f = {r['frequency_hz']:.4f} Hz, rho_c = {r['rho_c']:.6g} kg/m^3, "
                  f"{steps}" + status)
        else:
            print(f"  {label:>36s}: V = {r['speed']:.10g} m/s, lambda = {r['lambda']:.6g}, "
                  f"f = {r['frequency_hz']:.4f} Hz, {steps}" + status)
    for kind, el in table.items():
        print(f"elasticities (dV/dp * p/V) of the first {kind} speed:")
        for name, e in el.items():
            val = "n/a (p = 0)" if e["elasticity"] is None else f"{e['elasticity']:+.5f}"
            print(f"  {name:>14s} = {e['value']:<12.6g} {val}")
    return 0


class Progress:
    """The command line's progress on stderr: `say(message)` prints `[elapsed] message`
    as a stage starts; a stage still running after `heartbeat` seconds is named again
    every `heartbeat` seconds (one compilation can take minutes); `close(status)`
    prints the closing line. `quiet`: prints nothing."""

    def __init__(self, quiet: bool = False, heartbeat: float | None = 15.0,
                 start: float | None = None):
        self.quiet, self._period = quiet, heartbeat
        self._start = time.perf_counter() if start is None else start
        self._stage = None  # [message, when it started, when it was last printed]
        self._lock, self._stop, self._beat = threading.Lock(), threading.Event(), None

    def _print(self, text: str) -> None:
        print(f"[{time.perf_counter() - self._start:6.1f} s] {text}", file=sys.stderr,
              flush=True)

    def __call__(self, message: str) -> None:
        if self.quiet:
            return
        with self._lock:
            self._print(message)
            now = time.perf_counter()
            self._stage = [message, now, now]
            if self._period and self._beat is None:
                self._beat = threading.Thread(target=self._heartbeat, daemon=True,
                                              name="jaxplate-progress")
                self._beat.start()

    def _heartbeat(self) -> None:
        while not self._stop.wait(self._period / 4):
            with self._lock:
                message, started, printed = self._stage
                now = time.perf_counter()
                if now - printed >= self._period:
                    self._print(f"... still: {message} ({now - started:.0f} s so far)")
                    self._stage[2] = now

    def close(self, status: int | None) -> None:
        """Stop the heartbeat; the closing line unless `status` is None (an error)."""
        self._stop.set()
        if self._beat is not None:
            self._beat.join()
        if status is not None and not self.quiet:
            self._print("done" + (f" (exit status {status})" if status else ""))


def _cmd_bifurcation(args) -> int:
    from .jobs import bifurcation
    from .report_bifurcation import bifurcation_summary
    from .scene import Workspace

    scene = _scene_from_args(args, "bifurcation", ())
    res, diagram = bifurcation(Workspace(scene), args.v_min, scene.speed_range[1],
                               args.samples, progress=args.progress, orders=tuple(args.orders),
                               cycles=args.cycles, cycle_lambda_max=args.cycle_lambda_max,
                               rhombs=args.rhombs)
    out = {"inputs": scene.inputs(), **res}
    files, drawn = [], []
    if args.plot is not None:
        files = [_write_json(args.plot, "bifurcation.json", out)]
        drawn = _draw("bifurcation diagram", "plotting_bifurcation", "plot_bifurcation",
                      diagram, args.plot, title=args.fluid)
    # The summary evaluates the nonlinear mode: only when printed.
    return _report(args, out, lambda: bifurcation_summary(diagram), files, drawn)


def _cmd_convergence(args) -> int:
    from .convergence import convergence, convergence_summary

    scene = _scene_from_args(args, "convergence", ("linear",))
    res = convergence(scene, args.quantity, args.plate_ladder, args.fluid_ladder,
                      v_max=args.v_max, progress=args.progress)
    return _report(args, {"inputs": scene.inputs(), **res}, lambda: convergence_summary(res))


def _cmd_run(args) -> int:
    from .cache import light_compilation
    from .run import run_scene
    from .scene import Scene, default_scene
    from .scene_checks import results_folder

    scene = default_scene() if args.scene is None else Scene.from_json(args.scene)
    out_dir = pathlib.Path(args.out) if args.out else results_folder(scene.name)
    with light_compilation("bifurcation" not in scene.analyses):
        out = run_scene(scene, out_dir, progress=args.progress, all_modes=args.all_modes,
                        figure_process=args.drawer)
    print(out["summary"])
    return _outcome(out)


def _cmd_study(args) -> int:
    """`jaxplate sweep` and `jaxplate optimize`: the scene file's block, run and summed up."""
    from .folder import warn_figures
    from .scene_checks import results_folder

    sweep = args.command == "sweep"
    if sweep:
        from . import sweep_cmd as m

        read, run, summary = m.read_sweep_scene, m.run_sweep, m.sweep_summary
    else:
        from . import optimize_cmd as m

        read, run, summary = m.read_optimize_scene, m.run_optimize, m.optimize_summary
    scene, block = read(args.scene)
    out_dir = (pathlib.Path(args.out) if args.out
               else results_folder(scene.name, f"-{args.command}"))
    options = {"chunk_size": args.chunk_size, "method": args.method} if sweep else {}
    s = run(scene, block, out_dir, progress=not args.quiet, **options)
    print(summary(s))
    warn_figures(s["figure_failures"])
    if not sweep and s["result"] != "successful":
        from .._solution import RESULTS, result_message

        print(f"jaxplate: study {s['result']} after {s['steps']} steps (constraint "
              f"violation {s['violation']:.3g}): "
              f"{result_message(getattr(RESULTS, s['result']))}", file=sys.stderr)
        return 1
    return EXIT_FIGURE_FAILED if s["figure_failures"] else 0


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default in `--help`, except flags and None (no default)."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


class _Version(argparse.Action):
    """`--version`, looked up only when asked (importing importlib.metadata is slow)."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, *_):
        from .. import __version__

        print(f"jaxplate {__version__}")  # on standard output, as argparse's own does
        parser.exit()


def _add(group, specs) -> None:
    """Add each flag `(name, default, help[, add_argument's keywords])` to `group`: a
    number of the default's type, a switch when the default is False, else a string."""
    for name, default, text, *options in specs:
        kw = dict(options[0]) if options else {}
        if default is False:
            kw.setdefault("action", "store_true")
        elif isinstance(default, int | float):
            kw.setdefault("type", type(default))
        group.add_argument(name, default=default, help=text, **kw)


def _plot(what: str) -> tuple:
    return ("--plot", None, f"write {what} to DIR", {"metavar": "DIR"})


def _fluid_model(lambda_max: float, *loads) -> tuple:
    return ("fluid model and loads", [
        ("--fluid", "water", "two-sided potential flow (water) or supersonic piston theory",
         {"choices": ("water", "piston")}),
        ("--mach", 2.0, "Mach number (piston)"),
        ("--air-density", 1.225, "kg/m^3 (piston)"),
        ("--no-aero-damping", False,
         "drop piston theory's aerodynamic damping (coalescence flutter)"),
        ("--lambda-max", lambda_max,
         "top of the range in lambda when --v-max is not given (piston)"), *loads])


def _scene_file(name: str, text: str) -> tuple:
    """The scene file argument and `--out` of a command that reads one."""
    suffix = "" if name == "run" else f"-{name}"
    return (None, [("scene", None, text, {"nargs": "?"} if name == "run" else {}),
                   ("--out", None, f"results folder (default results/NAME{suffix})")])


#: The flags of every command that builds its scene from flags, by help group.
_PHYSICS = (
    ("plate (SI units; defaults: the seed's steel plate)", [
        ("--a", 0.5, "length along the flow, m"), ("--b", 0.5, "width, m"),
        ("--h", 0.02, "thickness, m"), ("--E", 2e11, "Young's modulus, Pa"),
        ("--nu", 0.3, "Poisson ratio"), ("--rho", 7800.0, "plate density, kg/m^3")]),
    ("fluid (default: water on both sides)", [
        ("--fluid-density", 1000.0, "kg/m^3"),
        ("--sound-speed", None, "m/s (default: 1480 in water, 340 in air under piston "
         "theory): Mach-number labels in water; under piston theory the flow speed U = M c "
         "at which the critical densities are reported", {"type": float}),
        ("--vacuum", False, "no fluid")]),
    ("shell", [
        ("--curvature", (0.0, 0.0), "shallow-shell curvatures kx = z0_xx, ky = z0_yy, 1/m "
         "(0 0: a flat plate); enter the linear model (frequencies, divergence, flutter)",
         {"type": float, "nargs": 2, "metavar": ("KX", "KY")})]),
    ("discretisation and speeds", [
        ("--modes", [4], "plate sine modes: NS per direction (NS x NS), or NX NY "
         "(streamwise x spanwise, e.g. 8 1 for panel flutter)",
         {"type": int, "nargs": "+", "metavar": "N"}),
        ("--fluid-modes", 16, "circulation modes per direction (N1 x N1)", {"metavar": "N1"}),
        ("--circulation-basis", "sine", "circulation modes: the seed's sine modes, or "
         "edge-singular sqrt(1 - s^2) U_k(s) modes (far faster convergence in N1)",
         {"choices": ("sine", "edge")}),
        ("--v-min", 0.0, "m/s"),
        ("--v-max", None, "m/s (default: twice the first divergence speed)", {"type": float}),
        ("--samples", 201, "speeds in the sweep")]),
)
_DAMPING = ("--damping-ratio", 0.0, "modal structural damping ratio of the dry modes")
_NONLINEAR = ("von Karman terms", [
    ("--edges", "movable", "in-plane edge condition (the seed's: movable)",
     {"choices": ("movable", "immovable")}), _DAMPING])
_JSON = ("--json", False, "print results as JSON")
_ALL_MODES = ("--all-modes", False, "V-f figures show every mode (default: zoomed to the "
              "modes that matter: the two lowest and those in a transition)")
_QUIET = ("--quiet", False, "no progress on stderr (warnings and errors still show)")

#: Each command: its function, its help, and its flags by help group (None: no group).
_COMMANDS = {
    "stability": (_cmd_stability, "linear stability against flow speed", *_PHYSICS,
                  (None, [_JSON, _plot("V-f and V-g figures and results.json"), _ALL_MODES,
                          _QUIET])),
    "equilibria": (_cmd_equilibria, "buckled states past divergence, with stability",
                   *_PHYSICS, _NONLINEAR, (None, [
                       ("--points", 40, "speeds on the branch"), _JSON,
                       _plot("equilibria.png and equilibria.json"), _QUIET])),
    "simulate": (_cmd_simulate, "integrate the nonlinear model in time (diffrax)", *_PHYSICS,
                 _NONLINEAR, (None, [
                     ("--speed", None, "flow speed, m/s", {"type": float, "required": True}),
                     ("--mode", 0, "index of the plate mode displaced initially (0 = (1,1))"),
                     ("--amplitude", 0.5, "initial amplitude of that mode, in thicknesses"),
                     ("--periods", 50.0, "duration in periods of the first wet mode"),
                     ("--saves", 2001, "saved time points"),
                     ("--rtol", 1e-8, "integrator tolerance"),
                     ("--linear", False, "drop the von Karman terms"),
                     ("--json", False, "print a JSON summary"),
                     _plot("time_history.png and phase.png"),
                     ("--npz", None, "save t, theta, theta_dot to this NPZ file"), _QUIET])),
    "flutter": (_cmd_flutter, "critical points by Newton, with sensitivities", *_PHYSICS,
                _fluid_model(1500.0, _DAMPING,
                             *((f"--n{f}", 0.0, f"in-plane force N{f}, N/m (tension +)")
                               for f in "xy")),
                (None, [("--no-sensitivities", False, "skip the elasticities"), _JSON,
                        _QUIET])),
    "bifurcation": (_cmd_bifurcation,
                    "bifurcation diagram: limit cycles, nonlinear modes, buckled states",
                    *_PHYSICS, _fluid_model(1000.0), _NONLINEAR, ("diagram", [
                        ("--orders", [3, 5, 7], "orders of the nonlinear mode's amplitude "
                         "curves (odd)", {"type": int, "nargs": "+"}),
                        ("--cycles", 12, "exact limit cycles on the branch"),
                        ("--cycle-lambda-max", None, "top of the limit-cycle branch in lambda "
                         "(default: the smaller of the range's top and 1.5 lambda_cr)",
                         {"type": float}),
                        ("--rhombs", 3, "direct integrations started on the nonlinear mode")]),
                    (None, [_JSON, _plot("bifurcation.png (and backbone.png) and "
                                         "bifurcation.json"), _QUIET])),
    "convergence": (_cmd_convergence,
                    "one quantity against the mode counts Ns and N1, extrapolated", *_PHYSICS,
                    ("convergence check", [
                        ("--quantity", "divergence", "what to converge",
                         {"choices": ("frequency", "divergence", "flutter")}),
                        ("--plate-ladder", [2, 3, 4, 5, 6], "plate mode counts per direction "
                         "to try", {"type": int, "nargs": "+", "metavar": "NS"}),
                        ("--fluid-ladder", [8, 12, 16, 24, 32], "circulation mode counts per "
                         "direction to try", {"type": int, "nargs": "+", "metavar": "N1"})]),
                    (None, [_JSON, _QUIET])),
    "run": (_cmd_run, "run a scene (default: the seed plate in water)",
            _scene_file("run", "scene JSON file"), (None, [_ALL_MODES, _QUIET])),
    "sweep": (_cmd_study, "a critical speed and its gradient over a grid of designs (vmap)",
              _scene_file("sweep", 'scene JSON file with a top-level "sweep" block'), (None, [
                  ("--chunk-size", None, "designs per compiled chunk (default: the scene's, "
                   "else 32 per device)", {"type": int}),
                  ("--method", "vmap", "per device: vectorise the chunk (vmap), or run its "
                   "designs one after another in one program (map: faster when a swept "
                   "length changes the kernel's quadrature, or Newton counts differ)",
                   {"choices": ("vmap", "map")}),
                  ("--quiet", False, "no progress bar or messages")])),
    "optimize": (_cmd_study, "a flutter-margin design study (quasi-Newton or optax, "
                 "augmented Lagrangian)",
                 _scene_file("optimize", 'scene JSON file with a top-level "optimize" block'),
                 (None, [("--quiet", False, "no progress bar")])),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxplate", description="Flutter and divergence of a simply supported plate in flow.")
    parser.add_argument("--version", action=_Version, help="show the version and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    parser.commands = sub.choices  # each subcommand's parser
    for name, (func, text, *groups) in _COMMANDS.items():
        p = sub.add_parser(name, help=text, formatter_class=_Formatter)
        p.set_defaults(func=func)
        for title, specs in groups:
            _add(p if title is None else p.add_argument_group(title), specs)
    return parser


#: Commands whose time goes into compiling many programs that each run a few times:
#: XLA compiles them with most optimisation off (`cache.light_compilation`). `run`
#: decides per scene (a scene with the bifurcation diagram runs its shooting
#: programs many times); `bifurcation`, `sweep` and `optimize` compile fully.
_COMPILE_BOUND = {"stability", "flutter", "equilibria", "simulate", "convergence"}
#: Commands whose progress is a tqdm bar of their own: no heartbeat lines.
_OWN_BAR = {"sweep", "optimize"}
#: True in the console script's own process (`entry`), which ends with the command.
_OWN_PROCESS = False


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """`warnings.showwarning` for the command line: `jaxplate: warning: ...`, one line."""
    text = " ".join(str(message).split())
    print(f"jaxplate: warning: {text}", file=sys.stderr if file is None else file, flush=True)


#: The flag of each scene field that the physics flags set.
_SCENE_FLAGS = {
    **{f"plate.{k}": f"--{k}" for k in ("a", "b", "h", "E", "nu", "rho")},
    "fluid.sound_speed": "--sound-speed", "fluid.circulation_modes": "--fluid-modes",
    "fluid.mach": "--mach", "modes": "--modes", "modes[0]": "--modes", "modes[1]": "--modes",
    "speed_range[0]": "--v-min", "speed_range[1]": "--v-max", "samples": "--samples",
    "damping_ratio": "--damping-ratio", "inplane_loads[0]": "--nx", "inplane_loads[1]": "--ny",
    "nonlinear.curvature[0]": "--curvature", "nonlinear.curvature[1]": "--curvature",
}


def _check_before_jax(args) -> None:
    """The checks of the flags and the scene file that need no JAX, run before it is
    imported. **Raises:** `ValueError` naming the flag or the scene field."""
    from . import scene_checks as sc

    for flag in ("out", "plot"):
        if getattr(args, flag, None) is not None:
            sc.check_out_folder(getattr(args, flag), f"--{flag}")
    for flag, check in _FLAG_CHECKS.get(args.command, {}).items():
        value = getattr(args, flag[2:].replace("-", "_"))
        if value is None:  # not given (a flag without a default)
            continue
        for v in value if isinstance(value, list) else [value]:
            if isinstance(check, str):
                sc.count(flag, v, check)
            else:
                sc.real(flag, v, **check)
    if args.command in ("run", "sweep", "optimize"):
        if args.scene is not None:
            data = sc.read_json(args.scene)
            if args.command != "run" and isinstance(data, dict):
                data = {k: v for k, v in data.items() if k != args.command}
            sc.check_scene(data)
        return
    scene = _scene_fields(args, args.command, ())
    piston = getattr(args, "fluid", "water") == "piston" and not args.vacuum
    if piston:
        sc.real("--lambda-max", args.lambda_max, above=0)
    sc.real("--sound-speed", args.sound_speed, above=0, unit="m/s", null=True)
    try:
        _check_flags(args, sc, scene)
    except ValueError as e:  # the scene's field names as the flags that set them
        flags = dict(_SCENE_FLAGS, **{"fluid.rho": "--air-density" if piston
                                      else "--fluid-density"})
        message = re.sub(r"(?:scene )?`([^`]+)`", lambda m: f"`{flags.get(m[1], m[1])}`",
                         str(e))
        raise ValueError(message.replace('"model": "potential"', "--fluid water")) from None


#: Each command's own number flags: what a whole number >= 1 counts (`count`), or the
#: bounds of a real number (`real`); each number of a list flag is checked, a flag
#: left at None is not.
_FLAG_CHECKS = {
    "sweep": {"--chunk-size": "designs per compiled chunk"},
    "convergence": {"--plate-ladder": "mode counts", "--fluid-ladder": "mode counts"},
    "bifurcation": {"--cycles": "exact limit cycles on the branch", "--rhombs": {"at_least": 0}},
    "equilibria": {"--points": "speeds on the branch"},
    "simulate": {"--speed": {"at_least": 0, "unit": "m/s"}, "--periods": {"above": 0},
                 "--rtol": {"above": 0}, "--amplitude": {}, "--saves": "saved time points"},
}


def _check_flags(args, sc, scene: dict) -> None:
    """`_check_before_jax` of a command with physics flags, on its scene's fields."""
    sc.check_scene(scene)
    if args.command == "convergence":
        # Each ladder at the other's setting (`convergence`).
        n1 = None if scene["fluid"] is None else args.fluid_modes
        sc.check_memory((max(args.plate_ladder),) * 2, n1, args.samples)
        if n1 is not None:
            sc.check_memory(sc.plate_modes(scene["modes"]), max(args.fluid_ladder),
                            args.samples)
    if args.command == "bifurcation":
        for o in args.orders:
            if o < 3 or o % 2 == 0:
                raise ValueError(f"`--orders` must be odd integers >= 3, got {o}.")
    if args.command == "simulate":
        n = sc.plate_modes(scene["modes"])
        if not 0 <= args.mode < n[0] * n[1]:
            raise ValueError(f"`--mode` must be in [0, {n[0] * n[1]}), got {args.mode}.")


def _error(e: ValueError, parser, command: str) -> int:
    print(f"jaxplate: error: {e}{_flag_hint(str(e), parser, command)}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    started = time.perf_counter()
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # the subcommand's usage and flags, not the top level's
        parser.commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        _check_before_jax(args)
    except ValueError as e:
        return _error(e, parser, args.command)
    args.progress = Progress(args.quiet, None if args.command in _OWN_BAR else 15.0,
                             start=started)
    from .figure_process import FigureDrawer

    # Started before this process imports JAX: the figure process's own imports
    # (matplotlib) run on the other core meanwhile (`import jaxplate` loads nothing).
    args.drawer = FigureDrawer(args.command == "run" or (args.command == "stability"
                                                         and args.plot is not None))
    code = None
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            code = _run_command(args)
        return code
    except AnalysisFailed as e:
        print(f"jaxplate: analysis failed: {e}", file=sys.stderr)
        return 1
    except ValueError as e:
        return _error(e, parser, args.command)
    finally:
        args.drawer.close(kill=code is None)  # after an error: no figure to wait for
        args.progress.close(code)


def _run_command(args) -> int:
    """Import JAX, set it up for the command line, and run the command."""
    if "jax" not in sys.modules:
        args.progress("importing JAX")
    import jax

    from .cache import enable_compilation_cache, light_compilation

    jax.config.update("jax_enable_x64", True)
    enable_compilation_cache()  # $XDG_CACHE_HOME/jaxplate/jax; JAXPLATE_NO_CACHE=1: off
    if _OWN_PROCESS:
        # The imports made most of the objects and no garbage (`entry` held collection
        # off): never scan them again. In-process callers' GC is left alone.
        gc.freeze()
        gc.enable()
    with light_compilation(args.command in _COMPILE_BOUND):
        return args.func(args)


def entry() -> None:
    """The `jaxplate` console script and `python -m jaxplate`: `main()` with garbage
    collection off until its imports are done, then exit without the interpreter's
    teardown once the output is flushed (every file is closed, every thread joined).

    `EQX_ON_ERROR` defaults to `nan` here, before equinox is imported: a failed
    `eqx.error_if` gives NaN, reported as a failed solve, and no host callback keeps a
    program out of JAX's persistent cache. Library users keep `raise`.
    `OPENBLAS_NUM_THREADS` defaults to 1 (the eigen-solves' LAPACK, before it loads):
    one thread is the faster on a quiet machine and far faster on a busy one
    (benchmarks/results/stability_map.md)."""
    global _OWN_PROCESS
    _OWN_PROCESS = True
    _exit_on_interrupt()
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    command = sys.argv[1] if len(sys.argv) > 1 else ""
    os.environ["XLA_FLAGS"] = light_xla_flags(command, os.environ.get("XLA_FLAGS", ""),
                                              jaxlib_version())
    gc.disable()
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0 if code is None else int(code))


def _exit_on_interrupt() -> None:
    """Ctrl-C ends the console script's process at once (one line on stderr, the figure
    process killed, exit status `EXIT_INTERRUPTED`, by `os._exit`): a
    `KeyboardInterrupt` would wait for XLA to return, then could abort the process
    in XLA's code. A thread woken by the signal's wakeup fd acts at once; the handler
    is the fallback."""
    import signal

    once = threading.Lock()
    message = (b"jaxplate: interrupted (exit status 130); a results folder begun has no "
               b"`complete` stamp\n")

    def interrupted(*_) -> None:
        if not once.acquire(blocking=False):
            return
        os.write(2, message)
        # Looked up, not imported (the main thread may hold the import lock).
        drawers = sys.modules.get(f"{__package__}.figure_process")
        if drawers is not None:
            drawers.kill_all()
        os._exit(EXIT_INTERRUPTED)

    read, write = os.pipe()
    os.set_blocking(write, False)

    def watch() -> None:
        while os.read(read, 1) != bytes([signal.SIGINT]):
            pass
        interrupted()

    signal.signal(signal.SIGINT, interrupted)
    signal.set_wakeup_fd(write, warn_on_full_buffer=False)
    threading.Thread(target=watch, daemon=True, name="jaxplate-interrupt").start()


#: jaxlib releases whose XLA has `--xla_cpu_use_fusion_emitters` (checked on 0.10.2):
#: an XLA flag that XLA does not know aborts the process.
_EMITTER_FLAG_JAXLIB = ((0, 5), (0, 11))
_EMITTER_FLAG = "--xla_cpu_use_fusion_emitters=false"


def light_xla_flags(command: str, flags: str, jaxlib: tuple[int, ...] | None) -> str:
    """`XLA_FLAGS` for the console script: the compile-bound commands (`_COMPILE_BOUND`
    and `run`) compile with XLA's older, faster-compiling CPU fusion emitters, unless
    `JAXPLATE_FULL_OPTIMIZATION=1`, `flags` already names the flag, or `jaxlib` is not
    known to have it (`_xla_flags.with_flag`). (Code generation in one piece is set
    for every use, at import: `_xla_flags.KNOWN_FAULTS`.)"""
    if (command not in _COMPILE_BOUND | {"run"}
            or os.environ.get("JAXPLATE_FULL_OPTIMIZATION", "").strip().lower()
            not in ("", "0", "false", "no")):
        return flags
    return with_flag(flags, _EMITTER_FLAG, _EMITTER_FLAG_JAXLIB, jaxlib)


#: Library argument names whose command-line flag has another name.
_FLAG_ALIASES = {"circulation_modes": "--fluid-modes", "num": "--samples",
                 "plate_modes": "--modes", "theta0": "--amplitude"}
#: Names shared by several flags (the plate's and the fluid's density): no hint.
_AMBIGUOUS = {"rho"}


def _flag_hint(message: str, parser, command: str) -> str:
    """` (on the command line `v_max` is --v-max, ...)` for the library argument names
    that `message` quotes in backticks and that are flags of `command`."""
    flags = {}
    for a in parser.commands.get(command, parser)._actions:
        longs = [o for o in a.option_strings if o.startswith("--")]
        if longs:
            flags[a.dest] = longs[0]
    flags.update({k: v for k, v in _FLAG_ALIASES.items() if v in flags.values()})
    named = []
    for name in re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", message):
        flag = flags.get(name)
        if flag and name not in _AMBIGUOUS and f"`{name}` is {flag}" not in named \
                and flag not in message:
            named.append(f"`{name}` is {flag}")
    return f" (on the command line {', '.join(named)})" if named else ""


if __name__ == "__main__":
    sys.exit(main())
