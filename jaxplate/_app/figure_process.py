"""Figures drawn in a second process while the first one computes.

Drawing the default job's figures (importing matplotlib, laying out and writing
six PNGs) takes about 2 s of a single core, and the computing process cannot
share it with its threads: drawing holds Python's interpreter lock. A second
process draws on the other core instead, started (and its imports done) while the
first builds its models; each figure's data (NumPy arrays and result modules) is
pickled to it.
"""

import concurrent.futures
import multiprocessing


def _start() -> None:
    """The worker's initializer: float64, as in the parent, and the plotting modules
    imported before the first figure is asked for."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from . import plotting, plotting_shapes, plotting_tracked  # noqa: F401


class FigureDrawer:
    """`submit(plot, *args)` draws with `plot(*args)` (a module-level function that
    returns the list of files it wrote) in a second process, or at once in this
    one when `separate` is False; `result()` of the returned future gives the
    files. `close()` waits for the figures still being drawn.
    """

    def __init__(self, separate: bool):
        self._pool = None
        if separate:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                1, mp_context=multiprocessing.get_context("spawn"), initializer=_start)
            self._pool.submit(int)  # starts the process now, so its imports overlap

    def submit(self, plot, *args, **kwargs) -> concurrent.futures.Future:
        if self._pool is not None:
            return self._pool.submit(plot, *args, **kwargs)
        done = concurrent.futures.Future()
        done.set_result(plot(*args, **kwargs))
        return done

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


def tracked_figures(tracked, out_dir, title: str, all_modes: bool) -> list:
    """The tracked V-f / V-g figures and the flutter summary of `tracked`."""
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
