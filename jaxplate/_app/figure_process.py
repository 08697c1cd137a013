"""Figures drawn in a second process while the first one computes.

Drawing the default job's figures (importing matplotlib, laying out and writing
six PNGs) takes about 2 s of a single core, and the computing process cannot
share it with its threads: drawing holds Python's interpreter lock. A second
process draws on the other core instead, started (and its imports done) while the
first builds its models; each figure's data is pickled to it as plain Python and
NumPy (`figure_data`), so it never imports JAX: that import and the analysis
modules a result module would pull in took 1.7 s of its 4 s (measured), on the
core the computation shares.
"""

import concurrent.futures
import gc
import io
import os
import pickle
import queue
import subprocess
import sys
import threading


class FigureDrawer:
    """`submit(plot, *args)` draws with `plot(*args)` (a module-level function that
    returns the list of files it wrote) in a second process, or at once in this
    one when `separate` is False; `result()` of the returned future gives the files
    (or raises what the drawing raised). `close()` waits for the figures still being
    drawn and ends the process.

    The second process is `python -m jaxplate._app.figure_process` talking pickles
    over its standard input and output (not `multiprocessing`, whose spawned
    children re-run the parent's main script: a user's script without an
    `if __name__ == "__main__"` guard would start the job again).
    """

    def __init__(self, separate: bool):
        self._proc = None
        if not separate:
            return
        self._futures: dict[int, concurrent.futures.Future] = {}
        self._lock = threading.Lock()
        self._next = 0
        self._ended = None  # the error for requests once the process has ended
        self._proc = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE)
        # Requests go through a queue and a writer thread: writing to the pipe blocks
        # while the worker is drawing, and `submit` must not hold up the computation.
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._threads = [threading.Thread(target=t, daemon=True, name="jaxplate-figures")
                         for t in (self._read, self._write)]
        for t in self._threads:
            t.start()

    def _write(self) -> None:
        while (request := self._requests.get()) is not None:
            try:
                self._proc.stdin.write(request)
                self._proc.stdin.flush()
            except OSError:  # the process is gone; the reader fails the futures
                break
        try:
            self._proc.stdin.close()  # the worker finishes what it was given, then exits
        except OSError:
            pass

    def _read(self) -> None:
        while True:
            try:
                key, ok, value = pickle.load(self._proc.stdout)
            except (EOFError, pickle.UnpicklingError, OSError):
                break
            with self._lock:
                future = self._futures.pop(key)
            if ok:
                future.set_result(value)
            else:
                future.set_exception(value)
        ended = RuntimeError(f"the figure process ended (exit status {self._proc.wait()}) "
                             "before drawing this figure; its error is above on stderr.")
        with self._lock:  # nothing more will be drawn, now or later
            pending, self._futures, self._ended = list(self._futures.values()), {}, ended
        for future in pending:
            future.set_exception(ended)

    def submit(self, plot, *args, **kwargs) -> concurrent.futures.Future:
        future = concurrent.futures.Future()
        if self._proc is None:
            future.set_result(plot(*args, **kwargs))
            return future
        with self._lock:
            if self._ended is not None:
                future.set_exception(self._ended)
                return future
            key, self._next = self._next, self._next + 1
            self._futures[key] = future
        try:
            # The call goes inside as bytes, so that the worker knows the key to
            # answer even when it refuses the call's contents (`_PlainUnpickler`).
            request = pickle.dumps((key, pickle.dumps((plot, args, kwargs))))
        except Exception:
            with self._lock:
                self._futures.pop(key, None)
            raise
        self._requests.put(request)
        return future

    def close(self) -> None:
        if self._proc is None:
            return
        if self._next == 0:  # nothing was asked (a command that failed early): no
            self._proc.kill()  # need to wait for the worker's imports to finish
        self._requests.put(None)
        for t in self._threads:
            t.join()
        self._proc.wait()
        self._proc.stdout.close()


def _serve() -> None:
    """The worker: draw each pickled `(key, pickled (plot, args, kwargs))` from
    standard input, answer `(key, ok, files or exception)` on standard output, until
    end of input."""
    replies = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray prints go to stderr
    from . import plotting, plotting_shapes, plotting_tracked  # noqa: F401

    gc.freeze()  # matplotlib's objects: never scanned by the collections while drawing

    requests = sys.stdin.buffer
    while True:
        try:
            key, call = pickle.load(requests)
        except EOFError:
            break
        try:
            plot, args, kwargs = _PlainUnpickler(io.BytesIO(call)).load()
            reply = pickle.dumps((key, True, plot(*args, **kwargs)))
        except Exception as e:  # reported to the parent, raised by result()
            try:
                reply = pickle.dumps((key, False, e))
            except Exception:  # an exception that does not pickle
                reply = pickle.dumps((key, False, RuntimeError(f"{type(e).__name__}: {e}")))
        replies.write(reply)
        replies.flush()
    replies.close()
    sys.stdout.flush()
    sys.stderr.flush()
    # Every figure is written and answered: skip the interpreter's shutdown, which
    # the parent would wait for.
    os._exit(0)


class _PlainUnpickler(pickle.Unpickler):
    """Refuses JAX and equinox objects: unpickling one would import JAX (a second
    or more of this process's time) and, without the parent's `jax_enable_x64`,
    would round a float64 array to float32. Send `figure_data`'s plain copies."""

    def find_class(self, module, name):
        if module.split(".")[0] in ("jax", "jaxlib", "equinox"):
            raise pickle.UnpicklingError(
                f"the figure process was sent a {module}.{name}: figure data must be plain "
                "Python and NumPy (see jaxplate._app.figure_data).")
        return super().find_class(module, name)


def tracked_figures(tracked, out_dir, title: str, all_modes: bool) -> list:
    """The tracked V-f / V-g figures and the flutter summary of `tracked`
    (`figure_data.TrackedData`)."""
    from .flutter_summary import write_summary
    from .plotting_tracked import plot_tracked

    return plot_tracked(tracked, out_dir, title, all_modes=all_modes) + write_summary(
        tracked, out_dir)


def equilibria_figure(branches, smap, thickness: float, out_dir, title: str) -> list:
    """`equilibria.png`, as a one-file list."""
    from .plotting import plot_equilibria

    return [plot_equilibria(branches, smap, thickness, out_dir, title)]


def vf_vg_figures(smap, omega_ref: float, out_dir, title: str, all_modes: bool) -> list:
    from .plotting import plot_vf_vg

    return plot_vf_vg(smap, omega_ref, out_dir, title, all_modes=all_modes)


def mode_shape_figure(points, modes, a: float, b: float, out_dir, title: str) -> list:
    from .plotting_shapes import plot_mode_shapes

    return plot_mode_shapes(points, modes, a, b, out_dir, title)


if __name__ == "__main__":
    _serve()
