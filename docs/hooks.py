"""mkdocs hook: the benchmark pages are the recorded files of `benchmarks/results/`.

Each page is that file as recorded, headed by the command that wrote it, so the site
shows the current numbers without a second copy to keep in step.
"""

import pathlib

from mkdocs.structure.files import File

RESULTS = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "results"

#: results file (stem) -> the command that records it (from the repository root)
COMMANDS = {
    "kernel": "python benchmarks/bench_kernel.py --record",
    "frontier": "python benchmarks/bench_frontier.py --record",
    "default_job": "python benchmarks/bench_default_job.py --record",
    "critical_core": "python benchmarks/bench_critical_core.py --record",
    "critical": "python benchmarks/bench_critical.py --record",
    "peer_panels": "python benchmarks/bench_peer_panels.py --record",
    "stability_map": "python benchmarks/bench_stability_map.py --record",
    "limit_cycle": "python benchmarks/bench_limit_cycle.py --record",
    "floquet_accuracy": "python benchmarks/bench_floquet_accuracy.py --record",
    "first_bifurcation": ("python benchmarks/bench_first_bifurcation.py "
                          "--base /tmp/jp_base --record"),
    "vonkarman": "python benchmarks/bench_vonkarman.py --record",
    "integration": "python benchmarks/bench_integration.py --record",
    "sweep": "python benchmarks/bench_sweep.py --record",
    "optimize": "python benchmarks/bench_optimize.py --record",
    "self_sustained": "python benchmarks/bench_self_sustained.py --record",
    "manifold_masters": "python benchmarks/bench_manifold_masters.py --record",
    "manifold_prediction": ("python benchmarks/bench_manifold_prediction.py "
                            "--base /tmp/jp_base --record"),
    "convergence_linear": "python benchmarks/convergence_linear.py --record",
    "float32": None,
}


def page(stem):
    """The page of one results file: its title, the command, then the file's body."""
    title, _, body = (RESULTS / f"{stem}.md").read_text().partition("\n")
    command = COMMANDS[stem]
    made = (f"Recorded by `{command}` (`benchmarks/results/{stem}.md`)." if command else
            f"Recorded by hand from `tests/test_float32.py`'s computations "
            f"(`benchmarks/results/{stem}.md`).")
    return f"{title}\n\n{made}\n{body}"


def on_files(files, config):
    for stem in COMMANDS:
        files.append(File.generated(config, f"benchmarks/{stem}.md", content=page(stem)))
    for png in sorted(RESULTS.glob("*.png")):
        files.append(File.generated(config, f"benchmarks/{png.name}", abs_src_path=str(png)))
    return files
