"""Mode tracking against flow speed by eigenvector correlation (MAC).

LAPACK returns the eigenvalues of `eigenvalue_sweep` in no particular order: each is
followed from speed to speed by the correlation of its mode shape, the modal
assurance criterion of Allemang & Brown (Proc. IMAC 1982),

    MAC(phi1, phi2) = |phi1^H phi2|^2 / (|phi1|^2 |phi2|^2),

of the displacement part `phi` of the state eigenvector `z = (theta, theta')`:
uncoupled modes keep orthogonal shapes where their frequencies cross.
"""

import math

import equinox as eqx
import numpy as np

from .._physics.basis import mode_label
from .._solution import RESULTS, event_name, result_name
from .._thresholds import GROWTH_TOL, IMAG_TOL
from .._validation import check_open_interval, check_positive
from .eigencounts import transition_kind
from .stability import assignment, eigenvalue_sweep

# Eigenvalues closer than this (in omega_11) are one degenerate eigenvalue, whose
# arbitrary LAPACK basis is rotated onto the previous shapes (`_resolve_clusters`).
_CLUSTER_TOL = 1e-8
# Weight of the eigenvalue distance (in omega_11) against 1 - MAC in the cost: a
# tie-breaker where shapes coincide (at collisions).
_DIST_WEIGHT = 0.1
# Biases far below any real difference of cost: they decide the ties of a birth (the
# growing member continues the branch) and of an end (the younger branch ends).
_BIAS = 1e-9
# Relative tolerance on `|lambda|` of a coalesced pair's symmetry, `+-sigma + i omega`.
_TIE_TOL = 1e-6


class Collision(eqx.Module):
    """Branches changing type (imaginary / real / complex) between two speeds.

    `kind` is an `EVENTS` name as for `jaxplate.Transition`; the collision lies in
    `[v_from, v_to]` (m/s), consecutive points of the refined grid. `branches`: the
    indices of the branches involved, one born or ended there included.
    """

    v_from: float
    v_to: float
    kind: str = eqx.field(static=True)
    branches: tuple = eqx.field(static=True)

    def __check_init__(self):
        event_name(self.kind)

    def to_dict(self) -> dict:
        return {"v_from": float(self.v_from), "v_to": float(self.v_to), "kind": self.kind,
                "branches": [int(b) for b in self.branches]}


class TrackedBranches(eqx.Module):
    """Result of `track_branches`: eigenvalue branches on a refined speed grid.

    **Fields:**

    - `speeds`: the refined grid, m/s, shape `(S,)`.
    - `eigenvalues`: complex, 1/s, shape `(B, S)`; NaN where a branch does not
      exist (before its birth or after its end).
    - `frequency_hz`: `Im(lambda) / 2 pi`, shape `(B, S)`; `growth`: `Re(lambda)`,
      1/s, shape `(B, S)`.
    - `label`: `(i, j)` per branch, shape `(B, 2)`: the sine mode that dominates
      the branch's shape where it starts.
    - `parent`: per branch, the branch it split from at a divergence, or -1 for a
      branch present at the first speed.
    - `mac`: MAC between consecutive points of each branch, `(B, S)` (NaN at the
      branch's first point); `min_mac`: its minimum, `(B,)`.
    - `collisions`: tuple of `Collision`, ascending in speed.
    - `reference_frequency`: `omega_11`, rad/s (the scale of `GROWTH_TOL`).
    - `refinements`: speeds added to the given grid by adaptive refinement.
    - `result`: `RESULTS.successful`, or `nonfinite` when some eigenvalue was not
      finite.
    """

    speeds: np.ndarray
    eigenvalues: np.ndarray
    frequency_hz: np.ndarray
    growth: np.ndarray
    label: np.ndarray
    parent: np.ndarray
    mac: np.ndarray
    min_mac: np.ndarray
    collisions: tuple
    reference_frequency: float
    refinements: int
    result: RESULTS

    @property
    def num_branches(self) -> int:
        return int(self.eigenvalues.shape[0])

    def label_text(self, k: int) -> str:
        """`"(i,j)"`, primed for a branch born at a divergence."""
        i, j = self.label[k]
        return f"({i},{j})" + ("'" if self.parent[k] >= 0 else "")

    def find(self, i: int, j: int) -> int:
        """Index of the first branch (present at the first speed) labelled `(i, j)`.

        **Raises:** `ValueError` if there is none.
        """
        for k in range(self.num_branches):
            if self.parent[k] < 0 and tuple(self.label[k]) == (i, j):
                return k
        raise ValueError(
            f"no branch labelled ({i},{j}); labels are "
            f"{[self.label_text(k) for k in range(self.num_branches)]}."
        )

    def unstable(self) -> np.ndarray:
        """Boolean `(B, S)`: growth above `GROWTH_TOL * omega_11` (as `stability_map`)."""
        return self.growth > GROWTH_TOL * self.reference_frequency  # NaN: False, no warning

    def to_dict(self) -> dict:
        """Plain-Python form for JSON (NaN as None)."""

        def clean(row):
            return [None if not math.isfinite(x) else float(x) for x in row]

        return {
            "speeds": [float(v) for v in self.speeds],
            "reference_frequency": self.reference_frequency,
            "refinements": self.refinements,
            "branches": [
                {
                    "label": [int(self.label[k, 0]), int(self.label[k, 1])],
                    "name": self.label_text(k),
                    "parent": int(self.parent[k]),
                    "min_mac": float(self.min_mac[k]),
                    "frequency_hz": clean(self.frequency_hz[k]),
                    "growth": clean(self.growth[k]),
                }
                for k in range(self.num_branches)
            ],
            "collisions": [c.to_dict() for c in self.collisions],
            "result": result_name(self.result),
        }


def _eigenpairs(system, speeds):
    """Per speed: the members (upper half-plane and real eigenvalues, in units of the
    system's time scale) and the normalised displacement parts of their eigenvectors."""
    n = system.size
    omega = float(system.time_scale)
    lam, z = eigenvalue_sweep(system, speeds, vectors=True)
    out = []
    for lam_s, z_s in zip(lam / omega, z):
        keep = lam_s.imag >= -IMAG_TOL
        lam_s = lam_s[keep]
        lam_s = np.where(np.abs(lam_s.imag) <= IMAG_TOL, lam_s.real + 0j, lam_s)
        phi = z_s[:n, keep]
        norm = np.linalg.norm(phi, axis=0)
        out.append((lam_s, phi / np.where(norm > 0, norm, 1.0)))
    return out


def _resolve_clusters(lam, phi, ref):
    """Replace the arbitrary basis LAPACK returns for a degenerate eigenvalue by the
    projections of the reference shapes (columns of `ref`) that lie most in its
    eigenspace, one per member, greedily."""
    phi = phi.copy()
    done = np.zeros(lam.size, dtype=bool)
    for k in range(lam.size):
        if done[k]:
            continue
        members = np.flatnonzero(np.abs(lam - lam[k]) <= _CLUSTER_TOL * max(1.0, abs(lam[k])))
        done[members] = True
        if members.size < 2:
            continue
        u, s, _ = np.linalg.svd(phi[:, members], full_matrices=False)
        q = u[:, s > 1e-6 * s[0]]
        available = np.ones(ref.shape[1], dtype=bool)
        for m in members[: q.shape[1]]:
            proj = q.conj().T @ ref
            score = np.where(available, np.sum(np.abs(proj) ** 2, axis=0), -1.0)
            best = int(np.argmax(score))
            available[best] = False
            vec = q @ proj[:, best]
            vec = vec / np.linalg.norm(vec)
            phi[:, m] = vec
            # Deflate: the other members take the rest of the eigenspace.
            q = q - np.outer(vec, vec.conj() @ q)
            u, s, _ = np.linalg.svd(q, full_matrices=False)
            q = u[:, s > 1e-6] if s.size else q[:, :0]
    return phi


def _kind_of(lam) -> tuple[int, int]:
    """A member's type as the `(real, complex)` counts `transition_kind` names its
    changes by: `(1, 0)` real, `(0, 0)` imaginary, `(0, 1)` complex."""
    if abs(lam.imag) <= IMAG_TOL:
        return 1, 0
    return (0, 0) if abs(lam.real) <= GROWTH_TOL else (0, 1)


def _tied(z):
    """`(n, n)` booleans: members `z[i]`, `z[j]` are a pair `+-sigma + i omega` of one
    frequency and opposite growth: of a coupled-mode coalescence (off both axes) or
    of a divergence (`+-sigma` on the real axis, where the shapes of a conservative
    model are those of one mode, so round-off would decide which is which)."""
    z = np.asarray(z)
    off = (np.abs(z.imag) > IMAG_TOL) & (np.abs(z.real) > GROWTH_TOL)
    real = np.abs(z.imag) <= IMAG_TOL
    tol = _TIE_TOL * np.abs(z)[:, None]
    opposite = (np.abs(z.real[:, None] + z.real) <= tol) & (z.real[:, None] != z.real)
    return opposite & (np.abs(z.imag[:, None] - z.imag) <= tol) & (
        (off[:, None] & off[None, :]) | (real[:, None] & real[None, :]))


def _growing_continues(cols, lam):
    """The assignment with a branch that meets its own `+-sigma` pair (a divergence:
    one member matched, the other left to start a new branch) continuing as the
    growing member `+sigma`, whichever of the two its shape matched."""
    cols = cols.copy()
    for c in sorted(set(range(lam.size)) - set(cols.tolist())):
        pair = _tied(np.append(lam[cols], lam[c]))[-1, :-1]
        for k in np.flatnonzero(pair):
            if lam[c].real > lam[cols[k]].real:
                cols[k] = c
                break
    return cols


def _first(p, q, tied):
    """Whether `p` ranks before `q`: by growth rate (larger first) where tied, else by
    frequency (lower first); None where neither tells them apart (a double root, such
    as the zero of a divergence)."""
    if tied:
        return bool(p.real > q.real)
    return None if p.imag == q.imag else bool(p.imag < q.imag)


def _order_tied(rows, cols, before, lam):
    """The assignment `rows -> cols` with each pair of branches tied before, after or
    both matched by rank, not shape (`_first`): the collision rules of
    `track_branches`. A pair that was a double root ranks the older branch (the
    lower row) first, so that at a divergence the branch continues as `+sigma`
    whatever the round-off at the root; a pair that becomes one keeps its order."""
    cols = cols.copy()
    b = np.asarray(before)[rows]
    was, now = _tied(b), _tied(lam[cols])
    for i, j in zip(*np.nonzero(np.triu(was | now, 1))):
        first_before = _first(b[i], b[j], was[i, j])
        first_before = True if first_before is None else first_before
        first_after = _first(lam[cols[i]], lam[cols[j]], now[i, j])
        if first_after is not None and first_before != first_after:
            cols[i], cols[j] = cols[j], cols[i]
    return cols


def _label(phi, modes):
    return mode_label(int(np.argmax(np.abs(phi))), modes)


def _distinct_labels(phi, modes):
    """One sine mode per starting branch, maximising the total weight `|phi|^2`: in
    fluid the square plate's wet modes near (1,3) and (3,1) are their sum and
    difference, and labels by the largest component could coincide."""
    rows, cols = assignment(-np.abs(phi) ** 2)
    labels = [None] * phi.shape[1]
    for r, c in zip(rows, cols):
        labels[c] = mode_label(r, modes)
    return [lab if lab is not None else _label(phi[:, c], modes) for c, lab in enumerate(labels)]


def track_branches(
    model,
    speeds,
    *,
    max_step: float | None = None,
    mac_threshold: float = 0.8,
    max_refinements: int = 6,
) -> TrackedBranches:
    """Follow every eigenvalue of `model` across `speeds` by its mode shape.

    Of each conjugate pair of `eigenvalue_sweep` only the member with `Im >= 0` is
    kept (a real pair `+-sigma` is two members). Members at consecutive speeds are
    matched by an assignment on the cost `1 - MAC + 0.1 |lambda_pred - lambda| /
    omega_11`, `lambda_pred` the branch's linear extrapolation. A step is halved (at
    most `max_refinements` times per grid interval) while a matched MAC is below
    `mac_threshold` or a branch changes type (imaginary / real / complex).

    **Through collisions**, where shapes coincide, each branch stays continuous in
    its eigenvalue: at a divergence it continues as the growing `+sigma`, and
    `-sigma` starts a new branch (its `parent` that branch, its label primed); at a
    restabilisation the older branch continues on the axis, the younger ends; at
    coupled-mode flutter the branch lower in frequency takes the growing member and
    keeps it while the pair is tied, and takes the lower frequency where the pair
    separates (flutter end). Each such interval is a `Collision`. In a damped model
    a collision shows only where a pair reaches the real axis: take divergence and
    Hopf speeds from `stability_map`. Labels are those at the first speed.

    **Arguments:**

    - `model`: a `LinearModel`.
    - `speeds`: strictly increasing 1-D flow speeds, m/s (at least 2).
    - `max_step`: if given, the grid is first subdivided to steps `<= max_step`.
    - `mac_threshold`: refine while a matched MAC is below this (default 0.8).
    - `max_refinements`: halvings allowed per grid interval (default 6).

    **Returns:** a `TrackedBranches`.

    **Raises:** `ValueError` for a bad speed grid or option.
    """
    speeds = np.asarray(speeds, dtype=float)
    if speeds.ndim != 1 or speeds.size < 2:
        raise ValueError("`speeds` must be a 1-D array of at least 2 flow speeds (m/s).")
    if not np.all(np.isfinite(speeds)) or not np.all(np.diff(speeds) > 0):
        raise ValueError("`speeds` must be finite and strictly increasing (m/s).")
    if max_step is not None:
        check_positive("max_step", max_step, "m/s")
        pieces = [np.linspace(v0, v1, int(np.ceil((v1 - v0) / max_step)) + 1)[:-1]
                  for v0, v1 in zip(speeds[:-1], speeds[1:])]
        speeds = np.concatenate(pieces + [speeds[-1:]])
    check_open_interval("mac_threshold", mac_threshold, 0, 1)
    if int(max_refinements) != max_refinements or max_refinements < 0:
        raise ValueError(f"`max_refinements` must be an integer >= 0, got {max_refinements}.")
    modes = model.modes  # n or (nx, ny): labels (i, j) of the nx x ny basis
    system = model.system()
    omega = float(system.time_scale)

    grid = _eigenpairs(system, speeds)
    lam0, phi0 = grid[0]
    phi0 = _resolve_clusters(lam0, phi0, np.eye(phi0.shape[0]))
    order = np.lexsort((lam0.real, lam0.imag))
    # Per branch: list of (point index, scaled eigenvalue, mac) and the last shape.
    hist = [[(0, lam0[j], np.nan)] for j in order]
    shape = [phi0[:, j] for j in order]
    start_labels = _distinct_labels(phi0, modes)
    label = [start_labels[j] for j in order]
    parent = [-1] * len(order)
    alive = list(range(len(order)))

    points = [speeds[0]]
    collisions = []
    # Pending targets as (speed, depth, cached eigenpairs), nearest last.
    pending = [(v, 0, g) for v, g in zip(speeds[:0:-1], grid[:0:-1])]
    depth = 0
    while pending:
        v_new, d_new, pairs = pending[-1]
        if pairs is None:
            pairs = _eigenpairs(system, [v_new])[0]
        v_old = points[-1]
        lam, phi = pairs
        ref = np.stack([shape[b] for b in alive], axis=1)
        phi = _resolve_clusters(lam, phi, ref)
        mac = np.abs(ref.conj().T @ phi) ** 2
        pred = []
        for b in alive:
            h = hist[b]
            if len(h) >= 2:
                (i1, l1, _), (i2, l2, _) = h[-2], h[-1]
                v1, v2 = points[i1], points[i2]
                pred.append(l2 + (l2 - l1) * (v_new - v2) / (v2 - v1))
            else:
                pred.append(h[-1][1])
        dist = np.abs(np.asarray(pred)[:, None] - lam[None, :])
        cost = 1.0 - mac + _DIST_WEIGHT * dist
        cost = cost - _BIAS * lam.real[None, :] / (1.0 + np.abs(lam[None, :]))
        cost = cost + _BIAS * np.arange(len(alive))[:, None] / len(alive)
        rows, cols = assignment(cost)
        cols = _order_tied(rows, cols, [hist[b][-1][1] for b in alive], lam)
        cols = _growing_continues(cols, lam)
        matched = mac[rows, cols]
        changed = len(rows) != len(alive) or len(cols) != lam.size or any(
            _kind_of(hist[alive[r]][-1][1]) != _kind_of(lam[c]) for r, c in zip(rows, cols)
        )
        refine = matched.size and matched.min() < mac_threshold or changed
        if refine and max(depth, d_new) < max_refinements:
            pending.append((0.5 * (v_old + v_new), max(depth, d_new) + 1, None))
            continue
        pending.pop()
        depth = d_new
        points.append(v_new)
        p = len(points) - 1
        events = {}
        for r, c in zip(rows, cols):
            b = alive[r]
            before, after = _kind_of(hist[b][-1][1]), _kind_of(lam[c])
            hist[b].append((p, lam[c], mac[r, c]))
            shape[b] = phi[:, c]
            if before != after:
                kind = transition_kind(before, after, False, False, bool(model.conservative))
                events.setdefault(kind, []).append(b)
        ended = [alive[r] for r in set(range(len(alive))) - set(rows.tolist())]
        born = []
        for c in sorted(set(range(lam.size)) - set(cols.tolist())):
            # The branch it split from: the matched one nearest in eigenvalue.
            near = int(np.argmin(np.abs(lam[cols] - lam[c])))
            b = len(hist)
            hist.append([(p, lam[c], np.nan)])
            shape.append(phi[:, c])
            label.append(_label(phi[:, c], modes))
            parent.append(alive[rows[near]])
            born.append(b)
        # A birth or an end belongs to the collision it takes part in.
        for extra, default in ((born, "divergence"), (ended, "restabilisation")):
            if extra:
                kind = next(iter(events)) if len(events) == 1 else default
                events.setdefault(kind, []).extend(extra)
        for kind, branches in events.items():
            collisions.append(Collision(float(v_old), float(v_new), kind, tuple(branches)))
        alive = [b for b in alive if b not in ended] + born

    points = np.asarray(points)
    nb, ns = len(hist), points.size
    finite = bool(np.all(np.isfinite([e[1] for h in hist for e in h])))
    eig = np.full((nb, ns), np.nan + 1j * np.nan)
    macs = np.full((nb, ns), np.nan)
    for b, h in enumerate(hist):
        idx = [e[0] for e in h]
        eig[b, idx] = [e[1] for e in h]
        macs[b, idx] = [e[2] for e in h]
    eig = eig * omega
    min_mac = np.nan_to_num(np.fmin.reduce(macs, axis=1), nan=1.0)  # 1: no step taken
    return TrackedBranches(
        speeds=points,
        eigenvalues=eig,
        frequency_hz=eig.imag / (2 * math.pi),
        growth=eig.real,
        label=np.asarray(label, dtype=int).reshape(nb, 2),
        parent=np.asarray(parent, dtype=int),
        mac=macs,
        min_mac=min_mac,
        collisions=tuple(collisions),
        reference_frequency=omega,
        refinements=int(ns - speeds.size),
        result=RESULTS.successful if finite else RESULTS.nonfinite,
    )
