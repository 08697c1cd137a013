"""`jaxplate sweep SCENE.json`: a critical speed and its gradient over a grid of designs.

The scene file is a `Scene` (`jaxplate/_app/scene.py`) with one more top-level
block, read here:

    "sweep": {"parameters": {"plate.h": [0.01, 0.03, 41], "plate.a": [0.4, 0.8, 41]},
              "quantity": "divergence" | "flutter" | "first_critical",
              "gradient": true}

Each parameter is `[low, high, count]` (evenly spaced, `count >= 1`) or
`{"values": [...]}`; one or two parameters. Writes `sweep.npz`, `sweep.json` and
`sweep.png` to the output folder.
"""

import json
import math
import pathlib
import sys
import time

import numpy as np

QUANTITIES = ("divergence", "flutter", "first_critical")
SWEEP_KEYS = ("parameters", "quantity", "gradient", "chunk_size")


def add_parser(subparsers) -> None:
    """Add the `sweep` command to the command line's subparsers."""
    p = subparsers.add_parser(
        "sweep", help="a critical speed and its gradient over a grid of designs (vmap)")
    p.add_argument("scene", help='scene JSON file with a top-level "sweep" block')
    p.add_argument("--out", default=None, help="results folder (default results/NAME-sweep)")
    p.add_argument("--chunk-size", type=int, default=None,
                   help="designs per compiled chunk (default: the scene's, else 32 per "
                        "device)")
    p.add_argument("--method", choices=("vmap", "map"), default="vmap",
                   help="per device: vectorise the chunk (vmap), or run its designs one "
                        "after another in one program (map: faster when a swept length "
                        "changes the kernel's quadrature, or Newton counts differ)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    p.set_defaults(func=run_sweep_command)


def read_sweep_scene(path):
    """`(scene, sweep_block)` from a scene file whose `"sweep"` block is checked.

    **Raises:** `ValueError` for a missing or malformed file or block.
    """
    from .scene import Scene, split_block

    data, block = split_block(
        path, "sweep", SWEEP_KEYS,
        '{"parameters": {"plate.h": [0.01, 0.03, 21]}, "quantity": "divergence"}')
    quantity = block.get("quantity", "divergence")
    if quantity not in QUANTITIES:
        raise ValueError(f'scene "sweep" `quantity` must be one of {list(QUANTITIES)}, got '
                         f"{quantity!r}.")
    params = block.get("parameters")
    if not isinstance(params, dict) or not 1 <= len(params) <= 2:
        raise ValueError('scene "sweep" `parameters` must name one or two parameters, e.g. '
                         '{"plate.h": [0.01, 0.03, 21], "plate.a": [0.4, 0.8, 21]}.')
    grids = {name: _axis(name, spec) for name, spec in params.items()}
    gradient = block.get("gradient", True)
    if not isinstance(gradient, bool):
        raise ValueError(f'scene "sweep" `gradient` must be true or false, got {gradient!r}.')
    chunk = block.get("chunk_size")
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int)
                              or chunk < 1):
        raise ValueError(f'scene "sweep" `chunk_size` must be a positive integer, got {chunk!r}.')
    scene = Scene.from_dict(data)
    return scene, {"parameters": grids, "quantity": quantity, "gradient": gradient,
                   "chunk_size": chunk}


def _axis(name, spec) -> np.ndarray:
    if isinstance(spec, dict) and set(spec) == {"values"}:
        values = np.asarray(spec["values"], dtype=float)
    elif isinstance(spec, list | tuple) and len(spec) == 3:
        lo, hi, num = spec
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise ValueError(f'scene "sweep" parameter {name!r}: the count (third entry) must '
                             f"be a positive integer, got {num!r}.")
        values = np.linspace(float(lo), float(hi), num)
    else:
        raise ValueError(f'scene "sweep" parameter {name!r} must be [low, high, count] or '
                         f'{{"values": [...]}}, got {spec!r}.')
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
        raise ValueError(f'scene "sweep" parameter {name!r} must give finite values, got '
                         f"{values.tolist()}.")
    return values


def _start_point(scene, design, quantity):
    """The critical point of the centre design that every Newton solve starts from."""
    import jaxplate as jp

    model = jp.build(design, scene.modes)
    v_min, v_max = scene.speed_range
    pts = [p for _, p in jp.critical_points(model, v_max, v_min=v_min, num=scene.samples)
           if p is not None and bool(p.converged)]
    if quantity == "flutter":
        pts = [p for p in pts if p.kind != "divergence"]
    if not pts:
        what = "flutter point" if quantity == "flutter" else "critical point"
        raise ValueError(
            f"no converged {what} of the centre design on the scene's `speed_range` "
            f"[{v_min}, {v_max}]: widen it, or sweep another quantity."
        )
    return min(pts, key=lambda p: float(p.speed))


def sweep_quantity(scene, block):
    """`(fn, centre, point)`: `fn(design, v0, w0) -> (speed, frequency, d speed /
    d parameters)` of the block's quantity, Newton started at `(v0, w0)` (m/s,
    rad/s; ignored for divergence) and NaN where it does not converge; the centre
    design; and its critical point that the first pass starts from (None for
    divergence)."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import jaxplate as jp

    from .._models.paths import resolve_path

    design = scene.design
    params = block["parameters"]
    centre, _ = jp.design_grid(design, {k: [v[len(v) // 2]] for k, v in params.items()})
    centre = jax.tree.map(lambda x: x[0] if eqx.is_array(x) else x, centre)
    modes = scene.modes
    if block["quantity"] == "divergence":
        # The model's structure is static: abstract evaluation, no assembly.
        if design.fluid is None or not eqx.filter_eval_shape(
                lambda d: jp.build(d, modes), centre).conservative:
            raise ValueError('scene "sweep" `quantity` "divergence" needs a conservative '
                             'fluid (potential flow); use "flutter" or "first_critical".')
        point = None

        def speed(d, v0, w0):
            return jp.build(d, modes).divergence_speeds()[0], jnp.zeros(())
    else:
        point = _start_point(scene, centre, block["quantity"])
        kind = point.kind

        def speed(d, v0, w0):
            p = jp.solve_critical_point(jp.build(d, modes), kind, v0, w0)
            return (jnp.where(p.converged, p.speed, jnp.nan),
                    jnp.where(p.converged, p.frequency, jnp.nan))

    getters = [resolve_path(design, k) for k in params]

    def with_params(d, x):
        for i, (get, index) in enumerate(getters):
            new = x[i] if index is None else get(d).at[index].set(x[i])
            d = eqx.tree_at(get, d, new)
        return d

    def read(d):
        return jnp.stack([get(d) if index is None else get(d)[index]
                          for get, index in getters])

    if block["gradient"]:
        def fn(d, v0, w0):
            (v, w), g = jax.value_and_grad(lambda x: speed(with_params(d, x), v0, w0),
                                           has_aux=True)(read(d))
            return v, w, g
    else:
        def fn(d, v0, w0):
            v, w = speed(d, v0, w0)
            return v, w, jnp.full(len(getters), jnp.nan)

    return fn, centre, point


def _neighbour_starts(failed, tried):
    """For each failed grid point with a converged neighbour (4-neighbourhood) it
    has not restarted from yet (`tried`: a set of `(point, neighbour)` pairs), the
    index of that neighbour; `{}` when there is none. Each pair is tried once, so
    the passes end after at most `2 d` restarts per design (`d` grid axes)."""
    shape = failed.shape
    starts = {}
    for idx in zip(*np.nonzero(failed)):
        idx = tuple(int(i) for i in idx)
        for axis in range(len(shape)):
            for step in (-1, 1):
                nb = list(idx)
                nb[axis] += step
                nb = tuple(nb)
                if (0 <= nb[axis] < shape[axis] and not failed[nb]
                        and (idx, nb) not in tried):
                    starts.setdefault(idx, nb)
    return starts


def run_sweep(scene, block, out_dir, *, chunk_size=None, method="vmap",
              progress=True) -> dict:
    """Run a sweep scene; write `sweep.npz`, `sweep.json`, `sweep.png` to `out_dir`.

    A Newton quantity (flutter, first critical) is solved first from the centre
    design's critical point for every design; a design where Newton does not
    converge is then restarted from a converged grid neighbour's speed and
    frequency, pass after pass, while any failed design has a converged neighbour
    it has not restarted from (a continuation over the grid, in batches; each
    neighbour is tried once). Those still failed stay NaN.

    **Returns:** the summary dict written to `sweep.json`.
    """
    import jax.numpy as jnp

    import jaxplate as jp

    t0 = time.perf_counter()
    params = block["parameters"]
    if progress:
        print(f"sweep: {block['quantity']} of the centre design, then the grid",
              file=sys.stderr, flush=True)
    fn, centre, point = sweep_quantity(scene, block)
    kind = "divergence" if point is None else point.kind
    designs, shape = jp.design_grid(scene.design, params)
    n = int(np.prod(shape))
    v0 = 1.0 if point is None else float(point.speed)
    w0 = 0.0 if point is None else float(point.frequency)
    size = chunk_size or block["chunk_size"]
    res = jp.sweep(lambda b: fn(*b), (designs, jnp.full(n, v0), jnp.full(n, w0)),
                   chunk_size=size, method=method, progress=progress)
    values, freqs, grads = (np.array(x) for x in res.values)
    values = values.reshape(shape)
    freqs = freqs.reshape(shape)
    grads = grads.reshape(shape + (len(params),))
    # Failed: no speed (gradients are NaN by design when not asked for).
    first_failed = int(np.sum(~np.isfinite(values)))
    passes = 0
    stats = dict(res.stats)
    tried = set()  # (design, neighbour) restarts done: none is repeated
    while point is not None:
        failed = ~np.isfinite(values)
        starts = _neighbour_starts(failed, tried)
        if not starts:
            break
        passes += 1
        todo = list(starts)
        tried.update(starts.items())
        flat = np.array([np.ravel_multi_index(i, shape) for i in todo])
        nbs = [starts[i] for i in todo]
        subset = _take(designs, flat)
        again = jp.sweep(lambda b: fn(*b), (subset, jnp.asarray([values[i] for i in nbs]),
                                            jnp.asarray([freqs[i] for i in nbs])),
                         chunk_size=size, method=method, progress=False)
        v2, w2, g2 = (np.asarray(x) for x in again.values)
        fixed = np.isfinite(v2)
        for k, i in enumerate(todo):
            if fixed[k]:
                values[i], freqs[i], grads[i] = v2[k], w2[k], g2[k]
        stats["run_seconds"] += again.stats["run_seconds"]
    failed = ~np.isfinite(values)
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = list(params)
    np.savez(out_dir / "sweep.npz", parameters=np.array(names),
             **{f"axis_{i}": v for i, v in enumerate(params.values())},
             values=values, frequencies=freqs, gradients=grads, failed=failed)
    finite = np.isfinite(values)
    summary = {
        "inputs": scene.inputs(),
        "quantity": block["quantity"], "kind": kind, "unit": "m/s",
        "parameters": {k: {"min": float(v.min()), "max": float(v.max()), "count": int(v.size)}
                       for k, v in params.items()},
        "grid_shape": list(shape), "gradient": block["gradient"],
        "failed": int(failed.sum()), "designs": int(values.size),
        "failed_from_the_centre_start": first_failed, "neighbour_restart_passes": passes,
        "min": _extreme(values, params, np.nanargmin) if finite.any() else None,
        "max": _extreme(values, params, np.nanargmax) if finite.any() else None,
        "timing": {k: stats[k] for k in ("compile_seconds", "run_seconds",
                                         "designs_per_second")}
        | {"total_seconds": time.perf_counter() - t0},
        "chunk_size": stats["chunk_size"], "num_devices": stats["num_devices"],
        "method": method,
    }
    _plot(out_dir / "sweep.png", params, values, grads if block["gradient"] else None, kind)
    summary["files"] = [str(out_dir / f) for f in ("sweep.npz", "sweep.json", "sweep.png")]
    (out_dir / "sweep.json").write_text(json.dumps(summary, indent=2))
    return summary


def _take(tree, index):
    """The designs at `index` of a stacked batch (every array leaf indexed)."""
    import equinox as eqx
    import jax

    return jax.tree.map(lambda x: x[index] if eqx.is_array(x) else x, tree)


def _extreme(values, params, arg) -> dict:
    idx = np.unravel_index(arg(values), values.shape)
    at = {k: float(v[i]) for (k, v), i in zip(params.items(), idx)}
    return {"value": float(values[idx]), "at": at}


def sweep_summary(s: dict) -> str:
    """The plain-text summary of a sweep (`run_sweep`'s dict)."""
    lines = [f"{s['kind'].replace('_', ' ')} speed over "
             + " x ".join(f"{k} in [{p['min']:.6g}, {p['max']:.6g}] ({p['count']})"
                          for k, p in s["parameters"].items())
             + f": {s['designs']} designs"]
    for which in ("min", "max"):
        e = s[which]
        if e is not None:
            at = ", ".join(f"{k} = {v:.6g}" for k, v in e["at"].items())
            lines.append(f"  {which}: {e['value']:.6g} m/s at {at}")
    restarted = s.get("failed_from_the_centre_start", s["failed"]) - s["failed"]
    lines.append(f"  failed (NaN): {s['failed']} of {s['designs']}"
                 + (f" ({restarted} more converged when restarted from a converged "
                    f"neighbour, {s['neighbour_restart_passes']} passes)" if restarted else ""))
    t = s["timing"]
    lines.append(f"  {s['num_devices']} device(s), chunks of {s['chunk_size']}: compile "
                 f"{t['compile_seconds']:.2f} s, run {t['run_seconds']:.2f} s "
                 f"({t['designs_per_second']:.4g} designs/s)")
    lines.append("wrote " + ", ".join(s["files"]))
    return "\n".join(lines)


def _plot(path, params, values, grads, kind) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(params)
    axes = list(params.values())
    label = f"{kind.replace('_', ' ')} speed, m/s"
    fig, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
    long = [i for i, v in enumerate(axes) if v.size > 1]
    if len(long) < 2:  # one parameter (or a second of one value): a curve
        i = long[0] if long else 0
        x = axes[i]
        ax.plot(x, values.ravel(), "o-" if x.size < 30 else "-")
        ax.set_xlabel(names[i])
        ax.set_ylabel(label)
        if grads is not None:
            tw = ax.twinx()
            tw.plot(x, grads.reshape(values.size, -1)[:, i], "--", color="C1")
            tw.set_ylabel(f"d speed / d {names[i]}", color="C1")
    else:
        x, y = axes
        mesh = ax.pcolormesh(x, y, values.T, shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=label)
        if grads is not None:
            # The gradient in axes-fraction units (each parameter scaled by its range):
            # arrows point along the steepest ascent as drawn, the longest one
            # spanning about one arrow spacing.
            step = max(1, math.ceil(max(values.shape) / 15))
            sx, sy = np.ptp(x) or 1.0, np.ptp(y) or 1.0
            gx = grads[::step, ::step, 0] * sx
            gy = grads[::step, ::step, 1] * sy
            xx, yy = np.meshgrid(x[::step], y[::step], indexing="ij")
            size = np.hypot(gx, gy)
            size = size[np.isfinite(size)]
            norm = size.max() if size.size and size.max() > 0 else 1.0
            length = 0.9 / max(xx.shape)
            ax.quiver(xx, yy, gx / norm * sx * length, gy / norm * sy * length,
                      angles="xy", scale_units="xy", scale=1.0, color="white",
                      width=0.004)
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        nan = ~np.isfinite(values)
        if nan.any():
            xx, yy = np.meshgrid(x, y, indexing="ij")
            ax.plot(xx[nan], yy[nan], "rx", ms=4, label="failed")
            ax.legend(loc="upper right")
    ax.set_title(f"{kind.replace('_', ' ')} speed" + (" and its gradient" if grads is not None
                                                      else ""))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_sweep_command(args) -> int:
    """The `jaxplate sweep` handler."""
    if args.chunk_size is not None and args.chunk_size < 1:
        raise ValueError(f"`--chunk-size` must be a positive integer, got {args.chunk_size}.")
    scene, block = read_sweep_scene(args.scene)
    from .scene_checks import results_folder

    out_dir = pathlib.Path(args.out) if args.out else results_folder(scene.name, "-sweep")
    summary = run_sweep(scene, block, out_dir, chunk_size=args.chunk_size,
                        method=args.method, progress=not args.quiet)
    print(sweep_summary(summary))
    return 0
