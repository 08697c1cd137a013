"""A results folder: each file written whole (a temporary name, then a rename) and a
`complete` stamp, written last, listing what the run wrote; without it the folder is
incomplete (a run in progress, interrupted or killed)."""

import json
import os
import pathlib
import sys
import threading

#: The stamp's file name.
STAMP = "complete"


def write_atomic(path, data: str | bytes) -> pathlib.Path:
    """Write `data` to `path` whole: a reader sees the old file or the new one."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def begin(out_dir) -> pathlib.Path:
    """Make `out_dir` and mark it incomplete: remove an earlier run's stamp and the
    files it lists (other files are left alone)."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = out_dir / STAMP
    try:
        earlier = json.loads(stamp.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        earlier = []
    stamp.unlink(missing_ok=True)
    for name in earlier:
        path = out_dir / str(name)
        if path.parent == out_dir and path.is_file():  # a plain name of this folder
            path.unlink(missing_ok=True)
    return out_dir


def finish(out_dir, files, figure_failures) -> pathlib.Path:
    """Write the stamp: the names of the files written and the figures that failed."""
    record = {"files": sorted({pathlib.Path(f).name for f in files}),
              "figure_failures": list(figure_failures)}
    return write_atomic(pathlib.Path(out_dir) / STAMP, json.dumps(record, indent=2) + "\n")


def draw(name, plot, *args, failures: list):
    """`plot(*args)` (a figure's file), or None after noting `"name: error"` in
    `failures` (the results are written first: a figure that fails loses nothing)."""
    try:
        return plot(*args)
    except Exception as e:  # noqa: BLE001 - reported; the results are written
        failures.append(f"{name}: {type(e).__name__}: {e}")
        return None


def warn_figures(failures) -> None:
    """One warning on stderr per figure that failed (`draw`'s `failures`)."""
    for failure in failures:
        print(f"jaxplate: warning: figure not drawn: {failure}", file=sys.stderr)
