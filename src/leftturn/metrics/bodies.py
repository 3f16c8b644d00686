"""Post-encroachment time measured on the recorded bodies: the standard PET.

Nothing here comes from a controller's or the planner's model of the junction. Each
vehicle is, at each recorded step, the rectangle that its recorded front-bumper position,
heading, length and width give. What it covers between two steps is the convex hull of
its two rectangles: exact for a straight move, within millimetres for the heading change
of one step. The *conflict area* of two vehicles is where what each of them covered over
the episode overlaps. Each occupies the area from when its body first overlaps it to when
its body last does; between steps, the pose is interpolated linearly and the instant
found on a grid of 32 and then 32 x 32 sub-steps (a thousandth of a step), so the result
does not snap to the step grid. The PET of the two is
the time from the first one leaving the area to the second one entering it (0 when both
were in it at once).

A crossing at any angle, a curved turn, three opposing lanes or a joined cluster are all
the same case: only the recorded bodies matter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
import shapely

OVERLAP_M2 = 1e-6
"""A body overlaps an area when their intersection exceeds this, m^2 (touching, or a
floating-point sliver along a shared edge, is not an overlap)."""
_SUBSTEPS = 32
"""Instants tried within a step, at each of ``_LEVELS`` levels of refinement."""
_LEVELS = 2


@dataclass(frozen=True)
class Track:
    """One vehicle's recorded poses, in time order."""

    t_s: np.ndarray
    x_m: np.ndarray
    """Front bumper centre, m."""
    y_m: np.ndarray
    angle_deg: np.ndarray
    """Heading, SUMO's navigational degrees (0 north, clockwise)."""
    length_m: float
    width_m: float

    @staticmethod
    def of(frame: pd.DataFrame, length_m: float, width_m: float) -> Track:
        """The track of one vehicle's recorded rows (``time_s``, ``x_m``, ``y_m``,
        ``angle_deg``)."""
        return Track(
            frame["time_s"].to_numpy(float),
            frame["x_m"].to_numpy(float),
            frame["y_m"].to_numpy(float),
            frame["angle_deg"].to_numpy(float),
            float(length_m),
            float(width_m),
        )

    def __len__(self) -> int:
        return len(self.t_s)

    def without_standing(self) -> Track:
        """The same motion without the inner samples of a stand: a sample whose pose is
        that of both its neighbours adds nothing to the interpolated motion (a vehicle
        waiting at its line for minutes is its first and its last standing sample)."""
        if len(self.t_s) < 3:
            return self
        pose = np.stack([self.x_m, self.y_m, self.angle_deg], axis=1)
        same = np.all(pose[1:] == pose[:-1], axis=1)
        inner = np.concatenate(([False], same[:-1] & same[1:], [False]))
        if not inner.any():
            return self
        keep = ~inner
        return Track(
            self.t_s[keep],
            self.x_m[keep],
            self.y_m[keep],
            self.angle_deg[keep],
            self.length_m,
            self.width_m,
        )


def corners(
    x_m: np.ndarray, y_m: np.ndarray, angle_deg: np.ndarray, length_m: float, width_m: float
) -> np.ndarray:
    """The body rectangles, shape (n, 4, 2): front left, front right, rear right, rear
    left, m. SUMO's position is the front bumper's centre and its angle the heading in
    navigational degrees (0 north, clockwise)."""
    a = np.radians(np.asarray(angle_deg, dtype=float))
    fx, fy = np.sin(a), np.cos(a)  # forward
    rx, ry = fy, -fx  # to the right of forward
    x, y = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float)
    hw = 0.5 * width_m
    bx, by = x - length_m * fx, y - length_m * fy
    return np.stack(
        [
            np.stack([x - hw * rx, y - hw * ry], axis=-1),
            np.stack([x + hw * rx, y + hw * ry], axis=-1),
            np.stack([bx + hw * rx, by + hw * ry], axis=-1),
            np.stack([bx - hw * rx, by - hw * ry], axis=-1),
        ],
        axis=-2,
    )


def bodies(track: Track) -> np.ndarray:
    """The body at each recorded step, as shapely polygons."""
    c = corners(track.x_m, track.y_m, track.angle_deg, track.length_m, track.width_m)
    return shapely.polygons(c)


def swept(track: Track, steps: np.ndarray | None = None) -> np.ndarray:
    """What the body covers from step ``i`` to ``i + 1``, for each ``i`` of ``steps``
    (all: n - 1 polygons; the body itself for a track of one step)."""
    c = corners(track.x_m, track.y_m, track.angle_deg, track.length_m, track.width_m)
    if len(c) == 1:
        return shapely.polygons(c)
    idx = np.arange(len(c) - 1) if steps is None else np.asarray(steps)
    return _sweeps(c[idx], c[idx + 1])


def _sweeps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The hulls of rectangle pairs ``a[k]``, ``b[k]`` (corners, shape (n, 4, 2)). A body
    that did not move is its rectangle; one that moved straight ahead (the same heading,
    the front moved along it, as on a straight lane) the rectangle from the first rear to
    the second front; any other, the convex hull of its two rectangles."""
    still = np.all(a == b, axis=(1, 2))
    out = np.empty(len(a), dtype=object)
    if still.any():
        out[still] = shapely.polygons(a[still])
    d = b[:, 0] - a[:, 0]
    fwd = a[:, 0] - a[:, 3]  # rear left to front left: the heading times the length
    cross = d[:, 0] * fwd[:, 1] - d[:, 1] * fwd[:, 0]
    ahead = (
        ~still
        & np.all(np.abs((b[:, 0] - b[:, 3]) - fwd) < 1e-9, axis=1)
        & (np.abs(cross) < 1e-9 * np.maximum(np.hypot(d[:, 0], d[:, 1]), 1.0))
        & (d[:, 0] * fwd[:, 0] + d[:, 1] * fwd[:, 1] >= 0.0)
    )
    if ahead.any():
        quad = np.stack([b[ahead, 0], b[ahead, 1], a[ahead, 2], a[ahead, 3]], axis=1)
        out[ahead] = shapely.polygons(quad)
    moving = ~still & ~ahead
    if moving.any():
        pts = np.concatenate([a[moving], b[moving]], axis=1)  # (m, 8, 2)
        # (The hull of a line through the 8 corners: the same polygon, built faster
        # than from a multipoint.)
        out[moving] = shapely.convex_hull(shapely.linestrings(pts))
    return out


def _reach_m(c: np.ndarray) -> float:
    """The farthest any corner moves in one step, m: every point of a step's sweep lies
    within it of one of the step's two rectangles."""
    if len(c) < 2:
        return 0.0
    return float(np.linalg.norm(c[1:] - c[:-1], axis=2).max())


def _poses(track: Track, i: int, fs: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, y, angle) at fractions ``fs`` of the way from step ``i`` to ``i + 1`` (linear;
    the heading the short way round)."""
    j = min(i + 1, len(track) - 1)
    a0 = track.angle_deg[i]
    turn = (track.angle_deg[j] - a0 + 180.0) % 360.0 - 180.0
    return (
        track.x_m[i] + fs * (track.x_m[j] - track.x_m[i]),
        track.y_m[i] + fs * (track.y_m[j] - track.y_m[i]),
        a0 + fs * turn,
    )


def _overlap(track: Track, area: shapely.Geometry, i: int, fs: np.ndarray) -> np.ndarray:
    """Whether the body overlaps ``area`` at each fraction ``fs`` of step ``i``."""
    x, y, a = _poses(track, i, fs)
    body = shapely.polygons(corners(x, y, a, track.length_m, track.width_m))
    return shapely.area(shapely.intersection(body, area)) > OVERLAP_M2


_FRACTIONS = np.linspace(0.0, 1.0, _SUBSTEPS + 1)


def _edge_time(track: Track, area: shapely.Geometry, i: int, entering: bool) -> float | None:
    """When, within step ``i`` to ``i + 1``, the body enters (or last leaves) ``area``, s:
    the earliest (latest) of ``_SUBSTEPS`` instants at which it overlaps, then the same
    again between that instant and its neighbour that does not (a resolution of a
    ``_SUBSTEPS ** 2``-th of a step). None where it overlaps at none of the instants (its
    sweep only touched the area, or overlapped it between instants)."""
    t0 = float(track.t_s[i])
    if i + 1 >= len(track):
        return t0 if _overlap(track, area, i, np.zeros(1))[0] else None
    dt = float(track.t_s[i + 1]) - t0
    lo, hi = 0.0, 1.0
    for level in range(_LEVELS):
        fs = lo + (hi - lo) * _FRACTIONS
        inside = np.flatnonzero(_overlap(track, area, i, fs))
        if inside.size == 0:
            # None at the first level; at a finer one the bracket's inside end stands.
            return None if level == 0 else t0 + (hi if entering else lo) * dt
        k = int(inside[0] if entering else inside[-1])
        if entering:
            if k == 0:
                return t0 + float(fs[0]) * dt
            lo, hi = float(fs[k - 1]), float(fs[k])
        else:
            if k == len(fs) - 1:
                return t0 + float(fs[-1]) * dt
            lo, hi = float(fs[k]), float(fs[k + 1])
    return t0 + (hi if entering else lo) * dt


def _bounds(track: Track, run: tuple[int, int]) -> tuple[float, float, float, float]:
    """(earliest entry, latest entry, earliest exit, latest exit) a run of steps allows, s."""
    t, n = track.t_s, len(track) - 1
    first, last = run
    return (
        float(t[first]),
        float(t[min(first + 1, n)]),
        float(t[last]),
        float(t[min(last + 1, n)]),
    )


def _refine(
    track: Track, area: shapely.Geometry, run: tuple[int, int]
) -> tuple[float, float] | None:
    """The interval a run of steps whose sweeps meet ``area`` spends in it, from the first
    step at whose instants the body overlaps it to the last; None if at none (the sweeps
    only touched it)."""
    first, last = run
    if len(track) == 1:
        t = float(track.t_s[0])
        return (t, t) if _overlap(track, area, 0, np.zeros(1))[0] else None
    t_in = next(
        (t for i in range(first, last + 1) if (t := _edge_time(track, area, i, True)) is not None),
        None,
    )
    if t_in is None:
        return None
    t_out = next(
        (
            t
            for i in range(last, first - 1, -1)
            if (t := _edge_time(track, area, i, False)) is not None
        ),
        t_in,
    )
    return t_in, max(t_in, t_out)


@dataclass(frozen=True)
class Encounter:
    """The closest approach in time of the subject and one other vehicle at the area where
    what each body covered overlaps."""

    other: str
    pet_s: float
    subject: tuple[float, float]
    """When the subject's body was in the area, s."""
    foe: tuple[float, float]
    """When the other's body was in the area, s."""
    area_m2: float
    centroid_xy: tuple[float, float]


def _pet(a: tuple[float, float], b: tuple[float, float]) -> float:
    return max(0.0, b[0] - a[1], a[0] - b[1])


def _split(idx: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) of each run of consecutive step indices in sorted ``idx``."""
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    return [(int(r[0]), int(r[-1])) for r in runs if r.size]


def encounters(subject: Track, others: dict[str, Track]) -> list[Encounter]:
    """For each other vehicle whose swept body meets the subject's, the pair of their
    occupations of the area where the two sweeps overlap that are closest in time.

    A body always lies in its own sweep, so the subject's body overlaps that area exactly
    when it overlaps the other's sweep, and the other's when it overlaps the subject's:
    no area needs building to find who was in it when. Where the sweeps meet in separate
    places (paths that cross twice), every pair of visits is compared, the cautious
    reading. The instants of entry and exit are refined only where they can matter for
    the smallest PET; an encounter that certainly is not the smallest (by the bounds the
    steps of its overlapping sweeps allow) reports the PET of those steps' own times, at
    least as large as its exact one, and no area."""
    if len(subject) == 0:
        return []
    subject = subject.without_standing()
    others = {vid: t.without_standing() for vid, t in others.items()}
    own = swept(subject)
    own_steps = np.arange(len(own))
    tree = shapely.STRtree(own)
    # Only the steps of a rectangle near the subject's sweep can meet it: one query for
    # every vehicle's every rectangle.
    names = [vid for vid, track in others.items() if len(track)]
    if not names:
        return []
    shapes = [
        corners(t.x_m, t.y_m, t.angle_deg, t.length_m, t.width_m)
        for t in (others[v] for v in names)
    ]
    cuts = np.cumsum([0] + [len(c) for c in shapes])
    reach = max(_reach_m(c) for c in shapes)
    every = np.concatenate(shapes)
    # Cheap before exact: a body and its step's sweep lie within its diagonal and a
    # step's reach of its front point, so only front points that near the line of the
    # subject's front points can have a rectangle within ``reach`` of its sweep.
    radius = max(math.hypot(t.length_m, 0.5 * t.width_m) for t in others.values())
    own_radius = math.hypot(subject.length_m, 0.5 * subject.width_m)
    path = np.stack([subject.x_m, subject.y_m], axis=1)
    line = shapely.linestrings(path) if len(path) > 1 else shapely.points(path[0])
    own_reach = _reach_m(
        corners(subject.x_m, subject.y_m, subject.angle_deg, subject.length_m, subject.width_m)
    )
    # (A buffer's arcs are chords, inside the true ones: 10% and 0.1 m more.)
    near_m = 1.1 * (own_radius + own_reach + reach + radius) + 0.1
    coarse = shapely.buffer(line, near_m, quad_segs=2)
    shapely.prepare(coarse)
    front = 0.5 * (every[:, 0] + every[:, 1])
    near = np.flatnonzero(shapely.intersects_xy(coarse, front[:, 0], front[:, 1]))
    owner = np.searchsorted(cuts, near, side="right") - 1
    # Each vehicle's steps with a near rectangle at either end, all vehicles at once.
    lengths = np.diff(cuts)
    local = near - cuts[owner]
    steps_o = np.concatenate([owner, owner])
    steps_i = np.concatenate([local - 1, local])
    last = np.maximum(lengths[steps_o] - 2, 0)
    steps_i = np.clip(steps_i, 0, last)
    keys = np.unique(steps_o.astype(np.int64) * (int(cuts[-1]) + 1) + steps_i)
    steps_o, steps_i = keys // (int(cuts[-1]) + 1), keys % (int(cuts[-1]) + 1)
    single = lengths[steps_o] == 1
    first = cuts[steps_o] + steps_i
    second = np.where(single, first, first + 1)
    theirs_all = _sweeps(every[first], every[second])
    hit_theirs, hit_own = tree.query(theirs_all, predicate="intersects")
    found = []  # (lower bound, vid, subject run, foe run, its track, the sweeps that meet)
    by_vehicle = np.argsort(steps_o[hit_theirs], kind="stable")
    hit_theirs, hit_own = hit_theirs[by_vehicle], hit_own[by_vehicle]
    who = steps_o[hit_theirs]
    for k in np.unique(who):
        sel = who == k
        vid, track = names[int(k)], others[names[int(k)]]
        mine = np.unique(hit_own[sel])
        met = np.unique(hit_theirs[sel])
        meeting = (own[mine], theirs_all[met])
        for ra in _split(own_steps[mine]):
            a = _bounds(subject, ra)
            for rb in _split(steps_i[met]):
                b = _bounds(track, rb)
                low = max(0.0, b[0] - a[3], a[0] - b[3])
                found.append((low, vid, ra, rb, track, meeting))
    found.sort(key=lambda f: (f[0], f[1]))
    best = math.inf
    out: dict[str, Encounter] = {}
    for low, vid, ra, rb, track, (mine_sw, theirs_sw) in found:
        area_m2, centroid = math.nan, (math.nan, math.nan)
        if low <= best:
            their_sweep, my_sweep = shapely.union_all(theirs_sw), shapely.union_all(mine_sw)
            a, b = _refine(subject, their_sweep, ra), _refine(track, my_sweep, rb)
            if a is None or b is None:
                continue  # the sweeps only touched: no body was ever in the other's way
            meet = shapely.intersection(my_sweep, their_sweep)
            area_m2 = float(shapely.area(meet))
            c = shapely.centroid(meet)
            centroid = (float(shapely.get_x(c)), float(shapely.get_y(c)))
        else:
            # Certainly not the smallest: the latest entries and earliest exits its steps
            # allow, which give a PET at least as large as the exact one.
            ia, ib = _bounds(subject, ra), _bounds(track, rb)
            a, b = (ia[1], max(ia[1], ia[2])), (ib[1], max(ib[1], ib[2]))
        pet = _pet(a, b)
        best = min(best, pet)
        if vid not in out or pet < out[vid].pet_s:
            out[vid] = Encounter(vid, pet, a, b, area_m2, centroid)
    return list(out.values())


def tracks(frame: pd.DataFrame, length_m: float, width_m: float) -> dict[str, Track]:
    """Each vehicle's track of recorded rows (``vid``, ``time_s``, ``x_m``, ``y_m``,
    ``angle_deg``), in time order."""
    if frame.empty:
        return {}
    codes, names = pd.factorize(frame["vid"], sort=True)
    order = np.lexsort((frame["time_s"].to_numpy(float), codes))
    code = codes[order]
    cols = [frame[k].to_numpy(float)[order] for k in ("time_s", "x_m", "y_m", "angle_deg")]
    cuts = np.searchsorted(code, np.arange(len(names) + 1))
    return {
        str(names[k]): Track(
            *(col[cuts[k] : cuts[k + 1]] for col in cols), float(length_m), float(width_m)
        )
        for k in range(len(names))
    }


def min_pet(encounters_: list[Encounter]) -> tuple[float, Encounter | None]:
    """The smallest PET of some encounters and the encounter, s (NaN, None: none)."""
    if not encounters_:
        return math.nan, None
    worst = min(encounters_, key=lambda e: e.pet_s)
    return worst.pet_s, worst
