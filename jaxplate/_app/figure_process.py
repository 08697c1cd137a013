"""Figures drawn in a second process while the first one computes.

Drawing the default job's figures (importing matplotlib, laying out and writing
six PNGs) takes about 2 s of a single core, and the computing process cannot
share it with its threads: drawing holds Python's interpreter lock. A second
process draws instead, started (and its imports done) while the first builds its
models; each figure's data is pickled to it as plain Python and NumPy
(`figure_data`), so it never imports JAX: that import and the analysis modules a
result module would pull in took 1.7 s of its 4 s (measured), on the core the
computation shares. On Linux it draws two figures at once, each in a child forked
from it (`_serve`): the default job's figures arrive faster than one process
draws them (a warm job waited 1.5 s for them after its first result, measured).
"""

import collections
import concurrent.futures
import gc
import io
import os
import pickle
import queue
import selectors
import struct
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
    over its standard input (each after a `_HEADER`) and output, not
    `multiprocessing`, whose spawned children re-run the parent's main script: a
    user's script without an `if __name__ == "__main__"` guard would start the
    job again.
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
            # The key goes in a header of its own, so that the worker knows what to
            # answer even when it refuses the call's contents (`_PlainUnpickler`).
            call = pickle.dumps((plot, args, kwargs))
            request = _HEADER.pack(key, len(call)) + call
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


#: A request's header: its key and the length of the pickled call that follows.
_HEADER = struct.Struct("<QQ")


def _drawers() -> int:
    """How many figures the worker draws at once: one per core, at most two (the
    computing process shares the cores), each in a process forked from the worker
    once its imports are done; one, in the worker itself, where `fork` is not
    known to be safe (off Linux) or `JAXPLATE_FIGURE_DRAWERS=1` (benchmarks
    compare the two)."""
    if not sys.platform.startswith("linux") or not hasattr(os, "fork"):
        return 1
    cores = len(os.sched_getaffinity(0))
    return 1 if os.environ.get("JAXPLATE_FIGURE_DRAWERS") == "1" else max(1, min(2, cores))


def _serve() -> None:
    """The worker: read requests (`_HEADER`, then a pickled `(plot, args, kwargs)`)
    from standard input and answer each with a pickled `(key, ok, files or
    exception)` on standard output, in the order they finish, until end of input.

    With more than one drawer (`_drawers`) each request is drawn in a child forked
    from this process (`_serve_forked`); with one, here, in turn."""
    replies = os.dup(sys.stdout.fileno())
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray prints go to stderr
    from . import plotting, plotting_shapes, plotting_tracked  # noqa: F401

    drawers = _drawers()
    _warm_up()
    gc.freeze()  # matplotlib's objects: never scanned by the collections while drawing
    if drawers > 1:
        _serve_forked(sys.stdin.fileno(), replies, drawers)
    else:
        requests = sys.stdin.buffer
        while len(header := requests.read(_HEADER.size)) == _HEADER.size:
            key, size = _HEADER.unpack(header)
            _write_all(replies, _draw(key, requests.read(size)))
    os.close(replies)
    sys.stderr.flush()
    # Every figure is written and answered: skip the interpreter's shutdown, which
    # the parent would wait for.
    os._exit(0)


def _serve_forked(requests: int, replies: int, drawers: int) -> None:
    """Draw each request in a child forked from this process, `drawers` at a time:
    it starts with matplotlib imported and its fonts loaded, and a figure that
    arrives while another is being drawn does not wait for it (the default job's
    last figures arrive together, when the computation ends). This process only
    reads requests and passes answers on; where a fork fails, it draws the figure
    itself."""
    selector = selectors.DefaultSelector()
    selector.register(requests, selectors.EVENT_READ)
    unread, pending = bytearray(), collections.deque()
    running = {}  # a drawing child's answer pipe -> (pid, key, its answer so far)
    reading = True
    while reading or pending or running:
        while pending and len(running) < drawers:
            key, call = pending.popleft()
            answer, done = os.pipe()
            try:
                pid = os.fork()
            except OSError:  # no process to spare: draw it here
                os.close(answer)
                os.close(done)
                _write_all(replies, _draw(key, call))
                continue
            if pid == 0:  # the child: draw, answer, and leave without clean-up
                try:
                    os.close(answer)
                    _write_all(done, _draw(key, call))
                finally:
                    os._exit(0)
            os.close(done)
            running[answer] = (pid, key, bytearray())
            selector.register(answer, selectors.EVENT_READ)
        if not (reading or running):
            break
        for ready, _ in selector.select():
            chunk = os.read(ready.fd, 1 << 16)
            if ready.fd == requests:
                if not chunk:  # end of input: finish what was asked, then exit
                    reading = False
                    selector.unregister(requests)
                    continue
                unread += chunk
                while len(unread) >= _HEADER.size:
                    key, size = _HEADER.unpack_from(unread)
                    if len(unread) < _HEADER.size + size:
                        break
                    pending.append((key, bytes(unread[_HEADER.size:_HEADER.size + size])))
                    del unread[:_HEADER.size + size]
            elif chunk:
                running[ready.fd][2].extend(chunk)
            else:  # the child has answered and exited (or died)
                pid, key, reply = running.pop(ready.fd)
                selector.unregister(ready.fd)
                os.close(ready.fd)
                status = os.waitpid(pid, 0)[1]
                if status != 0 or not reply:
                    reply = pickle.dumps((key, False, RuntimeError(
                        f"the process drawing this figure ended (wait status {status}) "
                        "without an answer; its error is above on stderr.")))
                _write_all(replies, bytes(reply))


def _draw(key: int, call: bytes) -> bytes:
    """The pickled answer to one request."""
    try:
        plot, args, kwargs = _PlainUnpickler(io.BytesIO(call)).load()
        return pickle.dumps((key, True, plot(*args, **kwargs)))
    except Exception as e:  # reported to the parent, raised by result()
        try:
            return pickle.dumps((key, False, e))
        except Exception:  # an exception that does not pickle
            return pickle.dumps((key, False, RuntimeError(f"{type(e).__name__}: {e}")))


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _warm_up() -> None:
    """Draw a small figure with text, so that the fonts are found and loaded once,
    here, while the computation has not yet sent anything (every drawing child
    inherits them)."""
    from .plotting import plt

    fig, ax = plt.subplots(figsize=(1, 1), dpi=20)
    ax.set_title("0.5 m/s", fontsize=7)
    ax.set_xlabel("flow speed V [m/s]")
    ax.legend(handles=ax.plot([0, 1], [0, 1], label="x"), fontsize=8)
    fig.canvas.draw()
    plt.close(fig)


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
