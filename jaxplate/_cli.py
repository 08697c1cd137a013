"""Command line: `jaxplate stability` and `jaxplate run`."""

import argparse
import json
import pathlib
import sys


def _add_physics(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("plate (SI units; defaults: the seed's steel plate)")
    g.add_argument("--a", type=float, default=0.5, help="length along the flow, m")
    g.add_argument("--b", type=float, default=0.5, help="width, m")
    g.add_argument("--h", type=float, default=0.02, help="thickness, m")
    g.add_argument("--E", type=float, default=2e11, help="Young's modulus, Pa")
    g.add_argument("--nu", type=float, default=0.3, help="Poisson ratio")
    g.add_argument("--rho", type=float, default=7800.0, help="plate density, kg/m^3")
    g = p.add_argument_group("fluid (default: water on both sides)")
    g.add_argument("--fluid-density", type=float, default=1000.0, help="kg/m^3")
    g.add_argument("--sound-speed", type=float, default=1480.0,
                   help="m/s, only for Mach-number labels")
    g.add_argument("--vacuum", action="store_true", help="no fluid")
    g = p.add_argument_group("discretisation and speeds")
    g.add_argument("--modes", type=int, default=4, metavar="NS",
                   help="plate sine modes per direction (NS x NS)")
    g.add_argument("--fluid-modes", type=int, default=16, metavar="N1",
                   help="circulation modes per direction (N1 x N1)")
    g.add_argument("--v-min", type=float, default=0.0, help="m/s")
    g.add_argument("--v-max", type=float, default=None,
                   help="m/s (default: twice the first divergence speed)")
    g.add_argument("--samples", type=int, default=201, help="speeds in the sweep")


def _scene_from_args(args):
    from ._scene import Scene

    fluid = None
    if not args.vacuum:
        fluid = {"rho": args.fluid_density, "modes": args.fluid_modes,
                 "sound_speed": args.sound_speed}
    plate = {k: getattr(args, k) for k in ("a", "b", "h", "E", "nu", "rho")}
    return Scene(
        name="stability",
        plate=plate,
        fluid=fluid,
        modes=args.modes,
        speed_range=(args.v_min, args.v_max),
        samples=args.samples,
        analyses=("linear",),
    )


def _cmd_stability(args) -> int:
    from ._run import run_scene

    scene = _scene_from_args(args)
    out = run_scene(scene, args.plot, figures=args.plot is not None)
    if args.json:
        payload = {"inputs": out["inputs"], **out["linear"]}
        print(json.dumps(payload, indent=2))
    else:
        print(out["summary"])
    return 0


def _cmd_run(args) -> int:
    from ._run import run_scene
    from ._scene import DEFAULT_SCENE, Scene

    scene = DEFAULT_SCENE if args.scene is None else Scene.from_json(args.scene)
    out_dir = pathlib.Path(args.out) if args.out else pathlib.Path("results") / scene.name
    out = run_scene(scene, out_dir)
    print(out["summary"])
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxplate",
        description="Flutter and divergence of a simply supported plate in flow.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("stability", help="linear stability against flow speed")
    _add_physics(p)
    p.add_argument("--json", action="store_true", help="print results as JSON")
    p.add_argument("--plot", metavar="DIR", default=None,
                   help="write V-f and V-g figures and results.json to DIR")
    p.set_defaults(func=_cmd_stability)
    p = sub.add_parser("run", help="run a scene (default: the seed plate in water)")
    p.add_argument("scene", nargs="?", default=None, help="scene JSON file")
    p.add_argument("--out", default=None, help="results folder (default results/NAME)")
    p.set_defaults(func=_cmd_run)
    return parser


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:
        print(f"jaxplate: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
