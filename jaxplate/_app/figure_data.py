"""What the figures read from a result, in plain Python and NumPy.

The figure process (`figure_process`) is sent these instead of the results: a
result is an equinox module, and unpickling one imports JAX, equinox and the
analysis modules that define it (1.7 s of the figure process's 4 s in a warm
default job, measured), where drawing needs only NumPy and matplotlib. Each class
has the attributes and methods of its result that the figures use (the plotting
functions take either), copied by `of` in the computing process.

This module imports no JAX, and neither do the plotting modules the figure process
loads (`tests/test_run_parallel.py` checks both).
"""

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Interval:
    """A `StabilityInterval` as the figures read it."""

    v_from: float
    v_to: float
    stable: bool


@dataclasses.dataclass(frozen=True)
class Mark:
    """A `Transition`'s speed and kind."""

    speed: float
    kind: str


@dataclasses.dataclass(frozen=True)
class StabilityMapData:
    """A `StabilityMap`'s sweep, intervals and transitions."""

    speeds: np.ndarray
    eigenvalues: np.ndarray
    intervals: tuple
    transitions: tuple

    @classmethod
    def of(cls, smap) -> "StabilityMapData":
        return cls(np.asarray(smap.speeds, float), np.asarray(smap.eigenvalues),
                   tuple(Interval(float(i.v_from), float(i.v_to), bool(i.stable))
                         for i in smap.intervals),
                   tuple(Mark(float(t.speed), str(t.kind)) for t in smap.transitions))


@dataclasses.dataclass(frozen=True)
class CollisionData:
    """A tracked `Collision`."""

    v_from: float
    v_to: float
    kind: str
    branches: tuple


@dataclasses.dataclass(frozen=True)
class TrackedData:
    """`TrackedBranches` as the figures and the flutter summary read them: its
    arrays, and the values of `label_text(k)` and `unstable()`."""

    speeds: np.ndarray
    eigenvalues: np.ndarray
    frequency_hz: np.ndarray
    parent: np.ndarray
    labels: tuple
    growing: np.ndarray
    collisions: tuple

    @classmethod
    def of(cls, tracked) -> "TrackedData":
        return cls(np.asarray(tracked.speeds, float), np.asarray(tracked.eigenvalues),
                   np.asarray(tracked.frequency_hz, float), np.asarray(tracked.parent),
                   tuple(tracked.label_text(k) for k in range(tracked.num_branches)),
                   np.asarray(tracked.unstable(), bool),
                   tuple(CollisionData(float(c.v_from), float(c.v_to), str(c.kind),
                                       tuple(int(b) for b in c.branches))
                         for c in tracked.collisions))

    @property
    def num_branches(self) -> int:
        return len(self.labels)

    def label_text(self, k: int) -> str:
        return self.labels[k]

    def unstable(self) -> np.ndarray:
        return self.growing


@dataclasses.dataclass(frozen=True)
class BranchData:
    """An `EquilibriumBranch`'s sign, and the values of `path()` and `event_list()`."""

    sign: int
    path_si: dict
    events: tuple

    @classmethod
    def of(cls, branch) -> "BranchData":
        path = {k: np.asarray(v) for k, v in branch.path().items()}
        return cls(int(branch.sign), path, tuple(branch.event_list()))

    def path(self) -> dict:
        return self.path_si

    def event_list(self) -> list[dict]:
        return list(self.events)
