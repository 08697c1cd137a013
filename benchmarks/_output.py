"""Where a benchmark writes: a scratch folder, or `benchmarks/results/` with `--record`.

Running a benchmark must not overwrite the tracked results by accident; the
recorded files are the ones the READMEs quote (as in `bench_core.py`).
"""

import argparse
import pathlib
import sys
import tempfile

RESULTS = pathlib.Path(__file__).resolve().parent / "results"


def output_dir() -> pathlib.Path:
    """`benchmarks/results/` if `--record` is on the command line, else a new
    scratch folder (printed). Other command-line arguments are left alone."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--record", action="store_true")
    args, _ = parser.parse_known_args(sys.argv[1:])
    if args.record:
        RESULTS.mkdir(parents=True, exist_ok=True)
        return RESULTS
    out = pathlib.Path(tempfile.mkdtemp(prefix="jaxplate-bench-"))
    print(f"writing to the scratch folder {out} (pass --record to write to {RESULTS})")
    return out
