"""The junction as a map: paths, stop lines and conflict points, read from the built network.

This is static knowledge a vehicle has from its map (not simulation truth): where the stop
line is, the left-turn path through the junction, where that path crosses each opposing
lane, and how far along the path the leader is clear of the follower's through path.
"""

from __future__ import annotations

import functools
import gzip
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import sumolib

from leftturn.config import ScenarioSpec
from leftturn.errors import InputError
from leftturn.provenance import file_sha256
from leftturn.scenario.roads import (
    Chain,
    Corridor,
    Roads,
    corridor,
    find_roads,
    junction_crossings,
    junction_edges,
    load_net,
    via_lanes,
)

Polyline = np.ndarray  # shape (n, 2), metres


def parabolic_arc_length(a_m: float, b_m: float) -> float:
    """Eq. (7): arc length of a parabola with axis length ``a_m`` and chord ``b_m``, m.

    AL = sqrt(b^2 + 16 a^2) / 2 + b^2 / (8 a) ln((4 a + sqrt(b^2 + 16 a^2)) / b).
    The paper takes a = 2.5 w_l and b = 3 w_l for two lanes per direction.
    """
    if a_m <= 0.0 or b_m <= 0.0:
        raise ValueError(f"a_m and b_m must be positive (got {a_m}, {b_m})")
    root = math.sqrt(b_m * b_m + 16.0 * a_m * a_m)
    return 0.5 * root + b_m * b_m / (8.0 * a_m) * math.log((4.0 * a_m + root) / b_m)


def paper_turn_length_m(lane_width_m: float) -> float:
    """The left-turn path length of the paper's model for a lane width, m."""
    return parabolic_arc_length(2.5 * lane_width_m, 3.0 * lane_width_m)


def polyline_length(p: Polyline) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _segment_intersections(a: Polyline, b: Polyline) -> list[tuple[float, float]]:
    """Arc positions (along a, along b) of every crossing of two polylines, m."""
    return [(sa, sb) for sa, sb, _ in _crossings(a, b)]


def _crossings(a: Polyline, b: Polyline) -> list[tuple[float, float, float]]:
    """(along a, along b, |sin| of the crossing angle) of every crossing of two polylines."""
    out = []
    sa = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(a, axis=0), axis=1))))
    sb = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(b, axis=0), axis=1))))
    for i in range(len(a) - 1):
        p, r = a[i], a[i + 1] - a[i]
        for j in range(len(b) - 1):
            q, s = b[j], b[j + 1] - b[j]
            denom = r[0] * s[1] - r[1] * s[0]
            if abs(denom) < 1e-12:
                continue
            qp = q - p
            t = (qp[0] * s[1] - qp[1] * s[0]) / denom
            u = (qp[0] * r[1] - qp[1] * r[0]) / denom
            if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
                sin = abs(denom) / (np.linalg.norm(r) * np.linalg.norm(s))
                out.append(
                    (
                        sa[i] + t * (sa[i + 1] - sa[i]),
                        sb[j] + u * (sb[j + 1] - sb[j]),
                        float(sin),
                    )
                )
    return out


def area_half_extent_m(width_m: float, sin_angle: float) -> float:
    """Half the length, along either path, of the area where two vehicle-wide strips that
    cross at this angle overlap, m (``width_m / 2`` at a right angle, longer when skewed)."""
    sin = min(max(sin_angle, 0.05), 1.0)
    cos = math.sqrt(max(0.0, 1.0 - sin * sin))
    return 0.5 * width_m / sin + 0.5 * width_m * cos / sin


def point_at(p: Polyline, s_m: float) -> np.ndarray:
    """The point at arc length ``s_m`` along ``p`` (clamped to its ends)."""
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    cum = np.concatenate(([0.0], np.cumsum(seg)))
    s = min(max(s_m, 0.0), cum[-1])
    i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
    f = (s - cum[i]) / seg[i] if seg[i] > 0 else 0.0
    return p[i] + f * (p[i + 1] - p[i])


def points_at(p: Polyline, s_m: np.ndarray) -> np.ndarray:
    """:func:`point_at` of every arc length of ``s_m`` at once, shape (n, 2)."""
    cum = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))))
    s = np.clip(np.asarray(s_m, dtype=float), 0.0, cum[-1])
    return np.stack([np.interp(s, cum, p[:, 0]), np.interp(s, cum, p[:, 1])], axis=1)


def distance_to_polyline(p: Polyline, x: np.ndarray) -> float:
    best = np.inf
    for i in range(len(p) - 1):
        a, b = p[i], p[i + 1]
        ab = b - a
        t = np.clip(np.dot(x - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(x - (a + t * ab))))
    return best


_UNSEEN = object()


@dataclass(frozen=True)
class ConflictPoint:
    """Where the leader's left-turn path crosses one opposing through lane."""

    opposing_lane: int
    """SUMO index of the opposing lane (0 = outermost)."""
    order: int
    """1 = first opposing lane the leader crosses (nearest), 2 = second."""
    leader_s_m: float
    """Distance along the leader's path from its stop line to the crossing."""
    opposing_s_m: float
    """Distance along the opposing path from the opposing stop line to the crossing."""
    half_extent_m: float = 0.9
    """Half the length along either path of where a leader-wide strip and an opposing-
    vehicle-wide strip overlap at the crossing angle: the extent a map without the lane
    shapes can give (the defaults of the four bounds below)."""
    leader_in_m: float = math.nan
    """Where the leader's front is, along its path from its stop line, when its body first
    overlaps the area where its swept body and an opposing one meet (the network's lane
    shapes and the vehicles' size, :func:`body_extents`), m."""
    leader_out_m: float = math.nan
    """Where its front is when its body last overlaps that area, less its length: the rear
    position of the leaving body, as if it drove straight, m."""
    opposing_in_m: float = math.nan
    """As :attr:`leader_in_m` for the opposing vehicle, along its path from its stop line."""
    opposing_out_m: float = math.nan
    """As :attr:`leader_out_m` for the opposing vehicle."""

    def __post_init__(self) -> None:
        # Without the lane shapes (a hand-made map): the strips' extent about the crossing.
        h = self.half_extent_m
        for name, value in (
            ("leader_in_m", self.leader_s_m - h),
            ("leader_out_m", self.leader_s_m + h),
            ("opposing_in_m", self.opposing_s_m - h),
            ("opposing_out_m", self.opposing_s_m + h),
        ):
            if math.isnan(getattr(self, name)):
                object.__setattr__(self, name, value)


@dataclass(frozen=True)
class TurnerConflict:
    """Where the leader's turn meets the path of an opposing vehicle that turns
    (``traffic.opposing_right_share``, ``opposing_left_share``): on a four-way junction a
    right-turner merges into the leader's turn road, and the area runs from where the two
    bodies first overlap until both are a body length into the exit (beyond it one
    follows the other in one lane). The bounds as :class:`ConflictPoint`'s, the opposing
    ones along the turner's own path."""

    key: int
    """The area's key among the conflict areas: ``100 + lane`` (right), ``200 + lane``
    (left)."""
    movement: str
    opposing_lane: int
    leader_in_m: float
    leader_out_m: float
    opposing_in_m: float
    opposing_out_m: float


TURNER_KEYS = {"right": 100, "left": 200}
"""The first key of each movement's :class:`TurnerConflict` areas."""


@dataclass(frozen=True)
class CrosswalkArea:
    """A crosswalk the left turn drives over (``[pedestrians]``): where, along the turn,
    the leader's body is on it, and where, across the road, its body passes.

    ``leader_in_m`` and ``leader_out_m`` follow :class:`ConflictPoint`'s: the front past
    the stop line at the body's first overlap, and at its last less the length. The
    crosswalk's own frame runs from ``origin_xy`` along ``axis`` (a unit vector, the
    direction people walk over it from its first shape point) for ``length_m``, ``width_m``
    wide; the leader's swept body covers ``band_m`` of it, m along the axis."""

    key: int
    """Its key among the conflict areas' (negative: ``-1`` the first crosswalk): the
    pedestrians' occupations and the leader's own share the opposing lanes' mappings."""
    edge: str
    """SUMO's crossing edge (``:<junction>_c<k>``)."""
    leader_in_m: float
    leader_out_m: float
    origin_xy: tuple[float, float]
    axis: tuple[float, float]
    length_m: float
    width_m: float
    band_m: tuple[float, float]
    tls: str | None = None
    """Its walk signal: the traffic light and link index (None: unsignalled)."""
    link_index: int = -1
    walking_area: bool = False
    """A walking area the turn sweeps (a corner, a refuge island), not a crossing: people
    stand and turn on it, they do not walk over it along its axis."""
    covered_xy: tuple[tuple[float, float], ...] = ()
    """A walking area's part the body covers (polygon vertices, m; its frame's box is
    larger): a person is in the way by its distance to this."""

    def along(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(m along the axis from its start, m across it) of a point."""
        dx, dy = x_m - self.origin_xy[0], y_m - self.origin_xy[1]
        ux, uy = self.axis
        return dx * ux + dy * uy, -dx * uy + dy * ux


@dataclass(frozen=True)
class JunctionMap:
    """Static geometry a vehicle knows from its map (all distances in m)."""

    stop_line_route_m: float
    """Distance from the corridor start to the leader's stop line."""
    center_xy: tuple[float, float]
    """The junction's centre (where the roadside unit stands), m."""
    turn_path: tuple[tuple[float, float], ...]
    turn_length_m: float
    """Left-turn path length inside the junction (stop line to the minor road)."""
    turn_speed_mps: float
    """Speed limit on the left-turn path (from its curvature, as netconvert set it)."""
    through_length_m: float
    """The follower's through path inside the junction."""
    conflicts: tuple[ConflictPoint, ...]
    clear_s_m: float
    """Along the turn path, from the stop line: once the leader's rear is past this point
    it no longer overlaps the follower's through path."""
    opposing_approach_m: float
    """Length of the opposing approach lane (its start to the opposing stop line)."""
    opposing_via: tuple[tuple[int, str], ...]
    """(opposing lane, internal lane id) of the opposing through paths."""
    leader_via: tuple[str, ...]
    """Internal lane ids of the left turn, in driving order."""
    follower_via: tuple[str, ...]
    approach_lane_index: int
    """SUMO index of the shared left + through lane on the approach."""
    minor_speed_mps: float
    """Speed limit of the road the leader turns onto."""
    major_speed_mps: float
    """Speed limit of the shared approach lane."""
    vehicle_length_m: float
    vehicle_width_m: float
    roads: Roads
    """The edges and signal links of the study movement."""
    lane_width_m: float
    """Width of the shared approach lane."""
    opposing_stop_line_m: float = math.inf
    """Farthest an opposing stop line lies from :attr:`center_xy`, m (inf: not known, as
    on a hand-made map)."""
    opposing_speed_mps: float = math.nan
    """Speed limit of the opposing approach's through lanes (the fastest), m/s (NaN: not
    known, as on a hand-made map)."""
    opposing_road_speed_mps: float = math.nan
    """The fastest speed limit along every opposing lane's chain (the road upstream as far
    as the study reads it: a faster road before the last edge brings faster drivers), m/s
    (NaN: not known)."""
    opposing_edge_m: float = math.nan
    """Length of the opposing edge itself (NaN: ``opposing_approach_m``, the edge being
    the whole approach)."""
    opposing_places: tuple[tuple[str, int, int, float], ...] = ()
    """(lane id, opposing lane, part, offset m) of the opposing path's lanes other than
    the opposing edge's and the exit edge's: part 0 upstream of the opposing edge (a
    vehicle at lane position p is ``offset - p`` from the stop line), part 1 inside the
    junction (``-(offset + p)``), part 2 the exit edge's lane (``offset`` the path inside
    the junction). Empty on a hand-made map: the first internal lane of each path
    (``opposing_via``) and ``through_length_m`` stand for it."""
    approach_lanes: frozenset[str] = frozenset()
    """The lanes of the studied vehicles' corridor up to the stop line, normal and
    internal (empty: the approach lane alone)."""
    opposing_heads_xy: tuple[tuple[float, float], ...] = ()
    """Where each opposing lane's chain begins: the network's edge, beyond which the road
    goes on unmodelled (empty: unknown), m."""
    handover_lanes: frozenset[str] = frozenset()
    """The lanes of the corridor before its last signal upstream of the study junction
    (empty: none). There SUMO's own driver takes the studied vehicles through the signals;
    their controllers take over on the first lane past it."""
    follower_turns: bool = False
    """The follower turns left behind the leader (``roads.follower_turns``)."""
    opposing_signals_ahead: tuple[tuple[str, str, int], ...] = ()
    """(lane id, traffic light, link index) of each opposing lane whose next signal is
    one upstream of the study junction (the stream comes through it)."""
    opposing_limits: tuple[tuple[int, tuple[tuple[float, float, float], ...]], ...] = ()
    """For each opposing lane, the speed limits along its way: (from, to, limit m/s)
    stretches by distance to its stop line in m (positive before the line, negative past
    it, inside the junction), upstream first. Empty: unknown (a hand-made map), and no
    driver is predicted to speed up for a faster road ahead (:meth:`speed_up`)."""
    opposing_accel_mps2: float = 0.0
    opposing_exit_limits: tuple[tuple[int, float, float], ...] = ()
    """(opposing lane, where its exit lane begins by distance to its stop line (negative:
    past it), m, that lane's limit, m/s): the road the opposing stream drives on to after
    the junction, beyond :attr:`opposing_limits` (empty: unknown)."""
    opposing_decel_mps2: float = 0.0
    """How an opposing driver slows ahead of a lower limit, m/s^2 (the vehicle type's
    ``decel``, as SUMO's driver does; 0: not predicted, :meth:`limit_slowed_s`)."""
    turner_conflicts: tuple[TurnerConflict, ...] = ()
    """Areas where opposing vehicles that turn meet the leader's turn (empty: the opposing
    stream goes straight on, as in the paper)."""
    lane_turn_speeds: tuple[tuple[int, float], ...] = ()
    """(opposing lane, speed limit of its slowest turn, m/s) of the lanes some of whose
    vehicles turn: the one turning slows to it, and one close behind it may
    (:func:`~leftturn.planning.conflicts.behind_turner_m`)."""
    turn_decel_mps2: float = 1.0
    """How gently such a vehicle may slow to the turn's speed, m/s^2
    (``traffic.opposing_turn_decel_mps2``)."""
    crosswalks: tuple[CrosswalkArea, ...] = ()
    """The crosswalks the leader's turn drives over (empty: none, as without
    ``[pedestrians]``)."""
    """How hard an opposing driver speeds up where the road ahead is faster, m/s^2 (the
    vehicle type's ``accel``; 0: not predicted)."""

    @cached_property
    def rising_limits(self) -> dict[int, tuple[tuple[float, float, float], ...]]:
        """The lanes of :attr:`opposing_limits` on which a limit rises on the way (only
        there does :meth:`speed_up` find anything; on a road of one limit, nothing)."""
        if self.opposing_accel_mps2 <= 0.0:
            return {}
        out = {}
        for lane, stretches in self.opposing_limits:
            if any(b[2] > a[2] for a, b in zip(stretches, stretches[1:], strict=False)):
                out[lane] = stretches
        return out

    @cached_property
    def falling_limits(self) -> dict[int, tuple[tuple[float, float, float], ...]]:
        """The lanes on whose way on, the exit lane included, a limit falls (only there
        does :meth:`limit_slowed_s` find anything): their stretches, upstream first."""
        if self.opposing_decel_mps2 <= 0.0:
            return {}
        exits = {lane: (start, limit) for lane, start, limit in self.opposing_exit_limits}
        out = {}
        for lane, stretches in self.opposing_limits:
            way = list(stretches)
            if lane in exits and way:
                start, limit = exits[lane]
                way.append((start, -math.inf, limit))
            if any(b[2] < a[2] - 1e-6 for a, b in zip(way, way[1:], strict=False)):
                out[lane] = tuple(way)
        return out

    def limit_slowed_s(
        self, lane: int, to_stop_line_m: float, to_go_m: float, speed_mps: float
    ) -> float | None:
        """How long a driver on opposing ``lane``, ``to_stop_line_m`` before its stop line
        at ``speed_mps``, takes to drive ``to_go_m`` on where the limits fall on its way,
        s (None: no lower limit ahead slows it, or the map does not say).

        SUMO's drivers keep their speed factor: ahead of a lower limit a driver brakes at
        its ``decel`` (:attr:`opposing_decel_mps2`) to reach the new limit times its factor
        where that stretch begins (on an OSM import of Cologne a car at 17.1 m/s on a 70
        km/h road slowed at 1.5 m/s^2 inside the junction for the 50 km/h road beyond it,
        and left the leader's conflict area 0.32 s later than at constant speed). Its
        factor is its speed over the limit where it is; it is taken never to speed up
        again (the latest it may leave)."""
        stretches = self.falling_limits.get(lane)
        if stretches is None or to_go_m <= 0.0:
            return None
        d = to_stop_line_m
        present = next((lim for start, end, lim in stretches if start >= d >= end), None)
        if present is None or present <= 0.0:
            return None
        v0 = max(speed_mps, 0.1)
        b = self.opposing_decel_mps2
        # (distance ahead where each lower stretch begins, the speed it holds the driver to)
        lows = []
        for start, _, limit in stretches:
            x = d - start
            v = v0 * limit / present
            if x > 0.0 and v < v0 - 1e-9 and x < to_go_m + (v0 * v0 - v * v) / (2.0 * b):
                lows.append((x, v))
        if not lows:
            return None

        def speed_at(x: float) -> float:
            # The slowest the limits ahead allow there (braking at b to each in time),
            # never faster again after a slower one.
            v = v0
            for xs, vs in lows:
                v = min(v, math.sqrt(vs * vs + 2.0 * b * max(xs - x, 0.0)))
            return v

        # Break points: where braking for a stretch begins from each level above it, and
        # where the stretches begin; between them one piece (braking or constant) holds.
        levels = [v0] + [v for _, v in lows]
        cuts = {0.0, to_go_m}
        for xs, vs in lows:
            cuts.add(xs)
            for lv in levels:
                if lv > vs:
                    cuts.add(xs - (lv * lv - vs * vs) / (2.0 * b))
        pts = sorted(x for x in cuts if 0.0 <= x <= to_go_m)
        t = 0.0
        for x1, x2 in zip(pts, pts[1:], strict=False):
            if x2 - x1 <= 1e-12:
                continue
            v1, v2 = speed_at(x1), speed_at(x2)
            if abs(v1 - v2) <= 1e-9:
                t += (x2 - x1) / v1
            else:  # on a braking curve: v^2 falls linearly with x at 2b
                t += (v1 - v2) / b
        return t

    def speed_up(
        self, lane: int, to_stop_line_m: float, ahead_m: float, back_m: float
    ) -> tuple[float, float] | None:
        """Where a driver on opposing ``lane``, ``to_stop_line_m`` before its stop line,
        may speed up for a faster limit within ``ahead_m``: (m ahead where the first
        stretch faster than its present one begins, at most 0; the fastest limit within
        ``ahead_m`` over the present one). None: none faster (or the map does not say).

        SUMO's drivers keep their speed factor: on a lane of a higher limit a driver at
        its own pace speeds up by the limits' ratio (on Bad Hersfeld a car at 7.3 m/s on
        a 30 km/h street came on at 12.1 m/s on the 50 km/h one before the junction; at
        constant speed it was predicted 3 s later than it came). Its present limit is the
        slowest of the last ``back_m`` it drove (m): a driver that has just reached the
        faster road is still on its way up to its new speed."""
        stretches = self.rising_limits.get(lane)
        if stretches is None:
            return None
        d = to_stop_line_m
        behind = d + back_m
        present = math.inf
        for start, end, limit in stretches:
            if end < behind and start >= d:
                present = min(present, limit)
        if math.isinf(present):
            return None
        first, best = None, present
        horizon = d - ahead_m
        for start, end, limit in stretches:
            if end >= d or start <= horizon:
                continue  # behind it, or beyond its area
            if limit > present + 1e-6:
                if first is None:
                    first = d - start
                best = max(best, limit)
        if first is None:
            return None
        return first, best / present

    def conflict(self, order: int) -> ConflictPoint:
        return next(c for c in self.conflicts if c.order == order)

    def opposing_lane_of_via(self, lane_id: str) -> int | None:
        for lane, via in self.opposing_via:
            if via == lane_id:
                return lane
        return None

    @cached_property
    def _on_path(self) -> dict[tuple[str, int], tuple[int, int, float] | None]:
        """Memo of :meth:`_place`: sensors ask about the same few lanes every step."""
        return {}

    @cached_property
    def _places(self) -> dict[str, tuple[int, int, float]]:
        return {lane: (k, part, offset) for lane, k, part, offset in self.opposing_places}

    def _place(self, edge: str, lane_index: int) -> tuple[int, int, float] | None:
        """(opposing lane, part of the through path: 0 approach, 1 junction, 2 exit,
        offset, m) of a lane, or None off the path: a vehicle at lane position ``p`` is
        ``offset - p`` (part 0) or ``-(offset + p)`` (parts 1 and 2) from the stop line."""
        if edge == self.roads.opposing_edge:
            approach = self.opposing_edge_m
            if math.isnan(approach):
                approach = self.opposing_approach_m
            return self._through_lane(lane_index), 0, approach
        place = self._places.get(f"{edge}_{lane_index}")
        if place is not None:
            return place
        lane = self.opposing_lane_of_via(f"{edge}_{lane_index}")
        if lane is not None:
            return lane, 1, 0.0
        if edge == self.roads.opposing_exit_edge:
            k = self._through_lane(lane_index)
            exit_place = self._places.get(f"{_EXIT}{k}")
            return k, 2, exit_place[2] if exit_place is not None else self.through_length_m
        return None

    def _through_lane(self, lane_index: int) -> int:
        """The opposing through lane a vehicle in lane ``lane_index`` of the opposing
        approach or exit edge is predicted on: its own, or the nearest. Only through
        traffic is sent down the opposing edge, so one in another lane (overtaking, or in
        a turn lane by mistake) must come back; on the exit it is past the junction."""
        lanes = self.roads.opposing_lanes
        if lane_index in lanes:
            return lane_index
        return min(lanes, key=lambda k: (abs(k - lane_index), k))

    @cached_property
    def _last_view(self) -> list[Any]:
        """[vehicles, their view] of the latest :meth:`opposing_view`."""
        return [None, ()]

    def opposing_view(self, vehicles: Mapping[str, Any]) -> tuple[tuple[Any, int, float], ...]:
        """(vehicle, opposing lane, distance of its front to the opposing stop line, m) of
        each of ``vehicles`` (anything with ``edge``, ``lane_index`` and ``lane_pos_m``)
        on the opposing through path, in their order: :meth:`opposing_to_stop_line` for
        a whole step's vehicles in one pass (the sensors' and the roadside unit's loop).

        A step's vehicles are read by the front camera, the roadside unit and the
        cooperating fleet in turn: the view of the same mapping object (never changed
        once a step made it) is computed once and handed to each of them."""
        last = self._last_view
        if last[0] is vehicles:
            return last[1]
        view = tuple(self._view(vehicles))
        # Holding the mapping keeps its identity from being reused by another one.
        last[0], last[1] = vehicles, view
        return view

    def _view(self, vehicles: Mapping[str, Any]) -> list[tuple[Any, int, float]]:
        places = self._on_path
        out = []
        for s in vehicles.values():
            key = (s.edge, s.lane_index)
            place = places.get(key, _UNSEEN)
            if place is _UNSEEN:
                place = places[key] = self._place(*key)
            if place is None:
                continue
            out.append((s, place[0], _to_stop(place, s.lane_pos_m)))
        return out

    def opposing_lane_at(self, edge: str, lane_index: int) -> int | None:
        """The opposing through lane whose path a lane is part of (upstream, inside the
        junction, or on the exit), or None off every path: lane indices change along a
        chain, so a vehicle's own index names its opposing lane on the opposing edge
        alone."""
        key = (edge, lane_index)
        memo = self._on_path
        if key not in memo:
            memo[key] = self._place(edge, lane_index)
        place = memo[key]
        return None if place is None else place[0]

    def opposing_to_stop_line(
        self, edge: str, lane_index: int, lane_pos_m: float
    ) -> tuple[int, float] | None:
        """(opposing lane, distance of the front to the opposing stop line, m) for a vehicle
        on the opposing through path (negative once past the stop line); ``None`` for any
        other position."""
        key = (edge, lane_index)
        memo = self._on_path
        if key not in memo:
            memo[key] = self._place(edge, lane_index)
        place = memo[key]
        if place is None:
            return None
        return place[0], _to_stop(place, lane_pos_m)


def _before_last_signal(chain: Chain) -> frozenset[str]:
    """The lanes of ``chain`` that still have a signal upstream of the study junction
    ahead of them."""
    ahead = chain.signals_ahead
    return frozenset(lane for lane, sig in zip(chain.lanes, ahead, strict=False) if sig)


_EXIT = "exit:"
"""Key prefix of the exit part's offset in :attr:`JunctionMap.opposing_places`."""


def _to_stop(place: tuple[int, int, float], pos_m: float) -> float:
    """Distance of the front to the opposing stop line, m (negative past it)."""
    _, part, offset = place
    if part == 0:
        return offset - pos_m
    if offset == 0.0:
        return -pos_m  # not -(0.0 + pos): the same bits as before the offsets
    return -(offset + pos_m)


_OVERLAP_M2 = 1e-6
"""A body overlaps an area when their intersection exceeds this, m^2."""
_GRID_M = 0.25
"""Front positions along a path at which the bodies are placed, m apart."""


def _bodies_along(path: Polyline, s_m: np.ndarray, length_m: float, width_m: float):
    """The rectangles of a body whose front centre is at arc length ``s_m`` along
    ``path``, headed from the point ``length_m`` behind it on the path to its front, as
    SUMO heads a vehicle on a curve (from its back position to its front)."""
    front, back = points_at(path, s_m), points_at(path, s_m - length_m)
    d = front - back
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    right = np.stack([d[:, 1], -d[:, 0]], axis=1)
    hw, rear = 0.5 * width_m, front - length_m * d
    ring = np.stack(
        [front - hw * right, front + hw * right, rear + hw * right, rear - hw * right], axis=1
    )
    return shapely.polygons(ring)


def _overlap_range(
    path: Polyline,
    s_m: np.ndarray,
    bodies: np.ndarray,
    area,
    length_m: float,
    width_m: float,
) -> tuple[float, float] | None:
    """(first, last) front position at which the body overlaps ``area``, refined between
    grid points by bisection, m (None: never)."""
    hit = np.flatnonzero(shapely.area(shapely.intersection(bodies, area)) > _OVERLAP_M2)
    if hit.size == 0:
        return None

    def inside(s: float) -> bool:
        body = _bodies_along(path, np.array([s]), length_m, width_m)[0]
        return bool(shapely.area(shapely.intersection(body, area)) > _OVERLAP_M2)

    def edge(lo: float, hi: float, want_inside_at_hi: bool) -> float:
        # ``lo``..``hi`` brackets the change; returns the position on the inside side.
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if inside(mid) == want_inside_at_hi:
                hi = mid
            else:
                lo = mid
        return hi

    first, last = int(hit[0]), int(hit[-1])
    s_in = float(s_m[first]) if first == 0 else edge(s_m[first - 1], s_m[first], True)
    if last == len(s_m) - 1:
        s_out = float(s_m[last])
    else:
        s_out = edge(s_m[last + 1], s_m[last], True)
    return s_in, s_out


def body_extents(
    turn: Polyline,
    turn_line_m: float,
    turn_inside_m: float,
    opposing: Polyline,
    opposing_line_m: float,
    opposing_inside_m: float,
    length_m: float,
    width_m: float,
) -> tuple[float, float, float, float] | None:
    """(leader in, leader out, opposing in, opposing out), m from each one's stop line,
    of the area where the leader's body swept along ``turn`` and an opposing body swept
    along ``opposing`` meet (:class:`ConflictPoint`: ``in`` the front at the first
    overlap, ``out`` the front at the last, less the length). Each path runs from its
    approach lane through the junction onto its exit; ``*_line_m`` is the arc length of
    the stop line on it, ``*_inside_m`` the length of its path inside the junction. None
    where the bodies never meet."""

    def grid(path: Polyline, line_m: float, inside_m: float) -> np.ndarray:
        # From the stop line until the rear has left the junction, and a body more.
        end = min(polyline_length(path), line_m + inside_m + 2.0 * length_m)
        return np.arange(line_m, end + 1e-9, _GRID_M)

    s_l = grid(turn, turn_line_m, turn_inside_m)
    s_o = grid(opposing, opposing_line_m, opposing_inside_m)
    lead = _bodies_along(turn, s_l, length_m, width_m)
    opp = _bodies_along(opposing, s_o, length_m, width_m)

    # What each sweeps: the hulls of consecutive bodies _GRID_M apart, together.
    def sweep(b: np.ndarray) -> object:
        c = shapely.get_coordinates(b).reshape(len(b), 5, 2)[:, :4]
        pairs = np.concatenate([c[:-1], c[1:]], axis=1)
        return shapely.union_all(shapely.convex_hull(shapely.multipoints(pairs)))

    area = shapely.intersection(sweep(lead), sweep(opp))
    if shapely.is_empty(area) or shapely.area(area) < _OVERLAP_M2:
        return None
    a = _overlap_range(turn, s_l, lead, area, length_m, width_m)
    b = _overlap_range(opposing, s_o, opp, area, length_m, width_m)
    if a is None or b is None:
        return None
    return (
        float(a[0] - turn_line_m),
        float(a[1] - turn_line_m - length_m),
        float(b[0] - opposing_line_m),
        float(b[1] - opposing_line_m - length_m),
    )


def _cached_extents(*args):
    """:func:`body_extents`, remembered by value: a sweep's episodes read one network again
    and again, and the extents are a pure function of the shapes and the sizes. (Paths go
    in as tuples of floats, which come back as the same arrays to the last bit.)"""
    key = tuple(
        tuple(map(tuple, a.tolist())) if isinstance(a, np.ndarray) else float(a) for a in args
    )
    return _extents_of(*key)


@functools.lru_cache(maxsize=256)
def _extents_of(*key) -> tuple[float, float, float, float] | None:
    return body_extents(*(np.array(k) if isinstance(k, tuple) else k for k in key))


def _via_chain(net: sumolib.net.Net, from_lane: str, to_edge: str) -> list[str]:
    lane = net.getLane(from_lane)
    for c in lane.getOutgoing():
        if c.getTo().getID() == to_edge:
            return via_lanes(net, c)
    raise ValueError(f"no connection {from_lane} -> {to_edge}")


def _uncrossed(roads: Roads, lane: int) -> str:
    return (
        f"network.opposing_edge: the left-turn path does not cross opposing lane "
        f"{roads.opposing_edge}_{lane}"
    )


def path_problem(net: sumolib.net.Net, roads: Roads) -> str | None:
    """Why the junction map of ``roads`` cannot be built (one line), or None: the leader's
    turn path must cross every opposing through lane's path (``leftturn scenario
    movements`` lists a movement as runnable only if it does)."""
    turn = _shape(
        net, _via_chain(net, f"{roads.approach_edge}_{roads.approach_lane}", roads.turn_edge)
    )
    for lane in roads.opposing_lanes:
        via = _via_chain(net, f"{roads.opposing_edge}_{lane}", roads.opposing_exit_edge)
        if not _crossings(turn, _shape(net, via)):
            return _uncrossed(roads, lane)
    return None


WAITING_CLEARANCE_M = 3.0
"""How far short of touching an opposing body a car waits, m: the set-back puts the
waiting front this far behind the last position at which its body is clear. A SUMO driver
that pulls away into a gap and then stops again (its gap closed) rolls on 1.7 m at its
1.5 m/s^2 before it stands: on Hamburg ``144911428#0`` (clear 0.3 m short of SUMO's point)
set-backs of 1.0 m and 1.8 m left 2 of 6 re-run episodes in a collision that way, 2.0 m
none of them, and at this clearance (3.3 m) none of the movement's 16. Chosen there; the
other 38 movements with a set-back are the check (docs/interpretation.md)."""


def waiting_setback_m(net: sumolib.net.Net, roads: Roads, length_m: float, width_m: float) -> float:
    """How far short of SUMO's waiting point for the left turn a SUMO-driven car must stop
    to stand clear of every opposing through body, m (0: it is clear there).

    SUMO's drivers wait for the opposing stream with their front at the end of the turn's
    first internal lane (the internal junction). netconvert places it for a body at a right
    angle; on a joined cluster's skewed or curved paths a standing car's corner can lie in
    an opposing lane, and SUMO's drivers, which do not see it there, drive into it (Hamburg
    ``144911428#0``). The car's body (``length_m`` by ``width_m``, headed along the path as
    SUMO heads it) is placed along the first internal lane; the set-back brings its front
    back to ``WAITING_CLEARANCE_M`` behind the last place it is clear.
    """
    first_m, fronts, hit = _hits_of(net, roads, length_m, width_m)
    if hit.size == 0 or not hit[0]:
        return 0.0
    clear = np.flatnonzero(~hit)
    if clear.size == 0:
        return first_m  # nowhere inside: at its stop line
    return float(min(first_m, first_m - fronts[clear[0]] + WAITING_CLEARANCE_M))


def _hits_of(
    net: sumolib.net.Net, roads: Roads, length_m: float, width_m: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """:func:`_waiting_hits` of the movement ``roads`` describes."""
    return _waiting_hits(
        net,
        f"{roads.approach_edge}_{roads.approach_lane}",
        roads.turn_edge,
        roads.turn_lane,
        tuple(f"{roads.opposing_edge}_{lane}" for lane in roads.opposing_lanes),
        roads.opposing_exit_edge,
        float(length_m),
        float(width_m),
    )


def crossing_before_waiting_m(
    net: sumolib.net.Net, roads: Roads, length_m: float, width_m: float
) -> float:
    """How far before SUMO's waiting point for the left turn a car's body on its way there
    first touches an opposing through body, m (0: nowhere before it).

    On a joined cluster the turn's first internal lane can cross an opposing lane well
    before its end, where SUMO's drivers wait (Hamburg ``457986148#0``: 24 m). A SUMO
    driver turning there (the leader under ``--strategy sumo``, a follower turning from a
    bay) decides that crossing by SUMO's crossing logic inside the junction, and can stop
    in the opposing lane (``docs/results/junctions.md``, eighth part)."""
    first_m, fronts, hit = _hits_of(net, roads, length_m, width_m)
    touching = np.flatnonzero(hit)
    if touching.size == 0:
        return 0.0
    return float(first_m - fronts[touching[-1]])  # ``fronts`` run back to the stop line


@functools.lru_cache(maxsize=256)
def _waiting_hits(
    net: sumolib.net.Net,
    approach: str,
    turn_edge: str,
    turn_lane: int,
    opposing: tuple[str, ...],
    opposing_exit_edge: str,
    length_m: float,
    width_m: float,
) -> tuple[float, np.ndarray, np.ndarray]:
    """(length of the turn's first internal lane m, fronts m, touching): a car's body
    (``length_m`` by ``width_m``, headed along the path as SUMO heads it) with its front at
    each of ``fronts`` along the first internal lane, from its end (SUMO's waiting point)
    back to the stop line, and whether it touches an opposing through body there (no
    fronts: no internal junction, it waits at its stop line). Remembered: every episode of
    a sweep asks it again of one parsed network (``load_net`` hands out the same one), and
    it is a pure function of it."""
    via = _via_chain(net, approach, turn_edge)
    if len(via) < 2:
        return 0.0, np.zeros(0), np.zeros(0, dtype=bool)
    path = _shape(net, [approach, *via, f"{turn_edge}_{turn_lane}"])
    line_m = net.getLane(approach).getLength()
    first_m = net.getLane(via[0]).getLength()
    bodies = []
    for start in opposing:
        opp = _shape(net, [start, *_via_chain(net, start, opposing_exit_edge)])
        s = np.arange(net.getLane(start).getLength(), polyline_length(opp) + 1e-9, _GRID_M)
        bodies.append(shapely.union_all(_bodies_along(opp, s, length_m, width_m)))
    foes = shapely.union_all(bodies)
    fronts = np.arange(first_m, -1e-9, -0.05)
    waiting = _bodies_along(path, line_m + fronts, length_m, width_m)
    hit = shapely.area(shapely.intersection(waiting, foes)) > _OVERLAP_M2
    return first_m, fronts, hit


def _shape(net: sumolib.net.Net, lanes: list[str]) -> Polyline:
    pts: list[tuple[float, float]] = []
    for lid in lanes:
        for p in net.getLane(lid).getShape():
            if not pts or np.hypot(p[0] - pts[-1][0], p[1] - pts[-1][1]) > 1e-6:
                pts.append((p[0], p[1]))
    return np.array(pts)


def opposing_need_m(spec: ScenarioSpec) -> float:
    """How far upstream the opposing stream is inserted, at most, m: as far as the roadside
    unit and the front camera see (the roadside unit reports the rest from the inserted
    schedule, :class:`~leftturn.sensing.v2i.Upstream`)."""
    return max(spec.v2i.coverage_m, spec.sensors.front_camera_range_m)


def study_roads(net: sumolib.net.Net, spec: ScenarioSpec) -> Roads:
    """The study movement the spec names, found on ``net`` (read with its internal lanes),
    with the lanes upstream of both approaches as far as the study needs them."""
    n = spec.network
    return find_roads(
        net,
        n.approach_edge,
        n.turn_edge,
        n.opposing_edge,
        n.follower_movement,
        approach_need_m=n.approach_length_m,
        opposing_need_m=opposing_need_m(spec),
    )


def study_corridor(net: sumolib.net.Net, spec: ScenarioSpec, roads: Roads) -> Corridor:
    """Where the studied vehicles enter (``approach_length_m`` before the stop line)."""
    length = net.getLane(f"{roads.approach_edge}_{roads.approach_lane}").getLength()
    return corridor(roads, length, spec.network.approach_length_m)


def read_junction_map(
    net_path: Path, spec: ScenarioSpec, path_model: str | None = None
) -> JunctionMap:
    """The junction map of a network (generated or the user's). ``path_model`` overrides
    the spec's ``conflict.path_model`` (the truth metrics always read the network's own
    path)."""
    net = load_net(Path(net_path))
    roads = study_roads(net, spec)
    entry = study_corridor(net, spec, roads)
    approach_lane = net.getLane(f"{roads.approach_edge}_{roads.approach_lane}")
    approach = approach_lane.getID()
    leader_via = _via_chain(net, approach, roads.turn_edge)
    follower_via = _via_chain(net, approach, roads.follower_edge)
    turn = _shape(net, leader_via)
    through = _shape(net, follower_via)
    # The paths the bodies sweep: from the approach lane over the junction onto the exit
    # (a body half on its lane, half in the junction is a body in the junction).
    turn_lane = net.getEdge(roads.turn_edge).getLanes()[0]
    turn_long = _shape(net, [approach, *leader_via, turn_lane.getID()])
    turn_line = polyline_length(_shape(net, [approach]))
    length, w = spec.vehicle.length_m, spec.vehicle.width_m
    conflicts = []
    opposing_via = []
    cx, cy = net.getNode(roads.junction).getCoord()
    stop_lines = []
    edge_m = net.getEdge(roads.opposing_edge).getLength()
    places: list[tuple[str, int, int, float]] = []
    starts = [edge_m]
    # Each opposing lane's speed limits on its way, upstream first (opposing_limits).
    limits: dict[int, list[tuple[float, float, float]]] = {}
    exit_limits: list[tuple[int, float, float]] = []
    for k, chain in zip(roads.opposing_lanes, roads.opposing_chains, strict=False):
        # Upstream of the opposing edge: its length, and the lanes between.
        to_end = chain.to_stop_line_m()
        ups = []
        for lid in chain.lanes[:-1]:
            places.append((lid, k, 0, to_end[lid] - chain.lengths_m[-1] + edge_m))
            ups.append((to_end[lid] - chain.lengths_m[-1] + edge_m, lid))
        limits[k] = [
            (start, ups[j + 1][0] if j + 1 < len(ups) else edge_m, _speed(net, lid))
            for j, (start, lid) in enumerate(ups)
        ]
        starts.append(chain.length_m - chain.lengths_m[-1] + edge_m)
    for lane in roads.opposing_lanes:
        via = _via_chain(net, f"{roads.opposing_edge}_{lane}", roads.opposing_exit_edge)
        opposing_via.append((lane, via[0]))
        into_lane = f"{roads.opposing_edge}_{lane}"
        way = limits.setdefault(lane, [])
        way.append((edge_m, 0.0, _speed(net, into_lane)))
        inside = 0.0  # of the through path inside the junction, before each part
        for part in via:
            if part != via[0]:
                places.append((part, lane, 1, inside))
            part_m = net.getLane(part).getLength()
            way.append((-inside, -(inside + part_m), _speed(net, part)))
            inside += part_m
        places.append((f"{_EXIT}{lane}", lane, 2, inside))
        exit_limits.append(
            (lane, -inside, _speed(net, net.getLane(via[-1]).getOutgoing()[0].getToLane().getID()))
        )
        path = _shape(net, via)
        stop_lines.append(math.hypot(path[0][0] - cx, path[0][1] - cy))
        hits = _crossings(turn, path)
        if not hits:
            raise InputError(_uncrossed(roads, lane))
        s_l, s_o, sin = hits[0]
        into = f"{roads.opposing_edge}_{lane}"
        exit_lane = net.getLane(via[-1]).getOutgoing()[0].getToLane().getID()
        extents = _cached_extents(
            turn_long,
            turn_line,
            polyline_length(turn),
            _shape(net, [into, *via, exit_lane]),
            polyline_length(_shape(net, [into])),
            polyline_length(path),
            length,
            w,
        )
        conflicts.append((s_l, lane, s_o, sin, extents))
    conflicts.sort()
    points = tuple(
        ConflictPoint(
            opposing_lane=lane,
            order=k + 1,
            leader_s_m=float(s_l),
            opposing_s_m=float(s_o),
            half_extent_m=area_half_extent_m(spec.vehicle.width_m, sin),
            **(
                dict(
                    zip(
                        ("leader_in_m", "leader_out_m", "opposing_in_m", "opposing_out_m"),
                        ext,
                        strict=True,
                    )
                )
                if ext is not None
                else {}
            ),
        )
        for k, (s_l, lane, s_o, sin, ext) in enumerate(conflicts)
    )
    turners, turn_speeds = _turner_conflicts(
        net, spec, roads, turn_long, turn_line, polyline_length(turn), places
    )
    # Clear of the through path once the leader's body (half its width, plus half the
    # follower's, plus 0.3 m) is beside it, not on it.
    turn_len = polyline_length(turn)
    clear = turn_len
    for s in np.arange(0.0, turn_len, 0.1):
        if distance_to_polyline(through, point_at(turn, s)) > w + 0.3:
            clear = float(s)
            break
    junction = JunctionMap(
        # The corridor starts approach_length_m before the stop line (scenario.build).
        stop_line_route_m=entry.to_stop_line_m,
        center_xy=(float(cx), float(cy)),
        turn_path=tuple((float(x), float(y)) for x, y in turn),
        turn_length_m=sum(net.getLane(v).getLength() for v in leader_via),
        turn_speed_mps=min(net.getLane(v).getSpeed() for v in leader_via),
        through_length_m=sum(net.getLane(v).getLength() for v in follower_via),
        conflicts=points,
        clear_s_m=clear,
        opposing_approach_m=max(starts),
        opposing_via=tuple(opposing_via),
        leader_via=tuple(leader_via),
        follower_via=tuple(follower_via),
        approach_lane_index=roads.approach_lane,
        minor_speed_mps=float(turn_lane.getSpeed()),
        major_speed_mps=float(approach_lane.getSpeed()),
        vehicle_length_m=spec.vehicle.length_m,
        vehicle_width_m=w,
        roads=roads,
        lane_width_m=float(approach_lane.getWidth()),
        opposing_stop_line_m=float(max(stop_lines)),
        opposing_speed_mps=max(
            float(net.getLane(f"{roads.opposing_edge}_{k}").getSpeed())
            for k in roads.opposing_lanes
        ),
        opposing_road_speed_mps=max(
            [float(net.getLane(lane).getSpeed()) for c in roads.opposing_chains for lane in c.lanes]
            + [
                float(net.getLane(f"{roads.opposing_edge}_{k}").getSpeed())
                for k in roads.opposing_lanes
            ]
        ),
        opposing_edge_m=edge_m,
        opposing_places=tuple(places),
        approach_lanes=frozenset(entry.lanes.lanes),
        handover_lanes=_before_last_signal(entry.lanes),
        opposing_heads_xy=tuple(
            tuple(float(v) for v in net.getLane(lane).getShape()[0])  # type: ignore[misc]
            for lane in (
                [c.lanes[0] for c in roads.opposing_chains]
                or [f"{roads.opposing_edge}_{k}" for k in roads.opposing_lanes]
            )
        ),
        follower_turns=roads.follower_turns,
        opposing_limits=tuple((k, tuple(limits[k])) for k in sorted(limits)),
        crosswalks=_crosswalk_areas(
            net,
            Path(net_path),
            roads.junction,
            turn_long,
            turn_line,
            polyline_length(turn),
            length,
            w,
        ),  # fmt: skip
        opposing_accel_mps2=spec.vehicle.max_accel_mps2,
        opposing_exit_limits=tuple(exit_limits),
        opposing_decel_mps2=spec.vehicle.comfort_decel_mps2
        if spec.safety.opposing_slow_for_limits
        else 0.0,
        turner_conflicts=turners,
        lane_turn_speeds=turn_speeds,
        turn_decel_mps2=spec.traffic.opposing_turn_decel_mps2,
        opposing_signals_ahead=tuple(
            sorted(
                {
                    (lane, sig[0], sig[1])
                    for c in roads.opposing_chains
                    for lane, sig in zip(c.lanes, c.signals_ahead, strict=False)
                    if sig is not None
                }
            )
        ),
    )
    if (path_model or spec.conflict.path_model) == "parabola":
        return with_parabolic_path(junction, junction.lane_width_m)
    return junction


def _turner_conflicts(
    net: sumolib.net.Net,
    spec: ScenarioSpec,
    roads: Roads,
    turn_long: Polyline,
    turn_line_m: float,
    turn_inside_m: float,
    places: list[tuple[str, int, int, float]],
) -> tuple[tuple[TurnerConflict, ...], tuple[tuple[int, float], ...]]:
    """The areas where the opposing turns the scenario has (``traffic.opposing_*_share``
    above 0) meet the leader's turn, and each such lane's slowest turn speed. The turns'
    lanes inside the junction and their exit's first lane join ``places`` (a turner is
    seen there, by its distance along its own path)."""
    tr = spec.traffic
    shares = {"right": tr.opposing_right_share, "left": tr.opposing_left_share}
    length, w = spec.vehicle.length_m, spec.vehicle.width_m
    out: list[TurnerConflict] = []
    speeds: dict[int, float] = {}
    for movement, lane, exit_edge, _ in roads.opposing_turns:
        if shares[movement] <= 0.0:
            continue
        into = f"{roads.opposing_edge}_{lane}"
        via = _via_chain(net, into, exit_edge)
        exit_lane = net.getLane(via[-1]).getOutgoing()[0].getToLane().getID()
        inside = 0.0
        for part in via:
            places.append((part, lane, 1, inside))
            inside += net.getLane(part).getLength()
        places.append((exit_lane, lane, 1, inside))
        speeds[lane] = min(speeds.get(lane, math.inf), min(_speed(net, v) for v in via))
        ext = _cached_extents(
            turn_long,
            turn_line_m,
            turn_inside_m,
            _shape(net, [into, *via, exit_lane]),
            polyline_length(_shape(net, [into])),
            inside,
            length,
            w,
        )
        if ext is not None:
            out.append(TurnerConflict(TURNER_KEYS[movement] + lane, movement, lane, *ext))
    return tuple(out), tuple(sorted(speeds.items()))


def _crosswalk_areas(
    net: sumolib.net.Net,
    net_path: Path,
    junction: str,
    turn: Polyline,
    turn_line_m: float,
    turn_inside_m: float,
    length_m: float,
    width_m: float,
) -> tuple[CrosswalkArea, ...]:
    """The crosswalks of ``junction`` the leader's body sweeps over along ``turn`` (from
    its approach lane over the junction onto its road; the stop line at ``turn_line_m``),
    nearest the stop line first."""
    crossings = junction_crossings(net, junction)
    if not crossings:
        return ()
    end = min(polyline_length(turn), turn_line_m + turn_inside_m + 2.0 * length_m)
    grid = np.arange(turn_line_m, end + 1e-9, _GRID_M)
    bodies = _bodies_along(turn, grid, length_m, width_m)
    links = _crossing_links(str(net_path.resolve()), file_sha256(net_path))
    found = []
    for edge in crossings:
        lane = edge.getLanes()[0]
        shape = np.array(lane.getShape(), dtype=float)[:, :2]
        wide = float(lane.getWidth())
        line = shapely.linestrings(shape)
        area = shapely.buffer(line, 0.5 * wide, cap_style="flat")
        span = _overlap_range(turn, grid, bodies, area, length_m, width_m)
        if span is None:
            continue
        hit = bodies[shapely.area(shapely.intersection(bodies, area)) > _OVERLAP_M2]
        covered = shapely.intersection(shapely.union_all(hit), area)
        d = shape[-1] - shape[0]
        total = float(np.hypot(*d))
        ux, uy = d / max(total, 1e-9)
        pts = shapely.get_coordinates(covered) - shape[0]
        along = pts[:, 0] * ux + pts[:, 1] * uy
        tls, link = links.get(edge.getID(), (None, -1))
        found.append(
            (
                float(span[0] - turn_line_m),
                edge.getID(),
                float(span[1] - turn_line_m - length_m),
                (float(shape[0][0]), float(shape[0][1])),
                (float(ux), float(uy)),
                total,
                wide,
                (float(along.min()), float(along.max())),
                tls,
                link,
            )
        )
    areas = _walking_areas_swept(net, junction, turn, turn_line_m, grid, bodies, length_m, width_m)
    covered = {row[1]: row[-1] for row in areas}
    found += [row[:-1] for row in areas]
    found.sort()
    return tuple(
        CrosswalkArea(
            -1 - k, e, a, b, o, u, n, wd, band, tls, link, e in covered, covered.get(e, ())
        )
        for k, (a, e, b, o, u, n, wd, band, tls, link) in enumerate(found)
    )


_WALKING_AREA_M2 = 0.05
"""A walking area the turn's body covers more of than this is one people may stand in its
way on, m² (a refuge island a city import's turn path cuts over)."""


def _walking_areas_swept(net, junction, turn, turn_line_m, grid, bodies, length_m, width_m):
    """The walking areas of ``junction`` (a corner, a refuge island) the leader's body
    sweeps over, as crosswalk areas (their rows for :func:`_crosswalk_areas`): a frame
    along the turn's heading there, around the part the body covers, unsignalled. On a
    city import netconvert's island between two crossings of a divided road may lie in a
    turn's path: a CAV met a person waiting there (Bad Hersfeld, seed 3001). A person on
    it is beside every crosswalk, so the envelope keeps it in the way until seen walking
    away."""
    rows = []
    for edge in junction_edges(net, junction, "walkingarea"):
        eid = edge.getID()
        shape = np.array(edge.getLanes()[0].getShape(), dtype=float)[:, :2]
        if len(shape) < 3:
            continue
        area = shapely.make_valid(shapely.polygons(shape))
        covered_m2 = shapely.area(shapely.intersection(bodies, area))
        if covered_m2.max() <= _WALKING_AREA_M2:
            continue
        span = _overlap_range(turn, grid, bodies, area, length_m, width_m)
        if span is None:
            continue
        hit = bodies[covered_m2 > _OVERLAP_M2]
        covered = shapely.intersection(shapely.union_all(hit), area)
        # The frame: along the turn's heading where the body first covers the area.
        first = float(grid[int(np.flatnonzero(covered_m2 > _OVERLAP_M2)[0])])
        d = point_at(turn, first + 0.5) - point_at(turn, first)
        ux, uy = d / max(float(np.hypot(*d)), 1e-9)
        pts = shapely.get_coordinates(covered)
        u = pts[:, 0] * ux + pts[:, 1] * uy
        w = -pts[:, 0] * uy + pts[:, 1] * ux
        u0, u1, w0, w1 = float(u.min()), float(u.max()), float(w.min()), float(w.max())
        wm = 0.5 * (w0 + w1)
        # origin = u0 along the axis, wm across it (left normal (-uy, ux)).
        ox, oy = u0 * ux - wm * uy, u0 * uy + wm * ux
        rows.append(
            (
                float(span[0] - turn_line_m),
                eid,
                float(span[1] - turn_line_m - length_m),
                (float(ox), float(oy)),
                (float(ux), float(uy)),
                u1 - u0,
                w1 - w0,
                (0.0, u1 - u0),
                None,
                -1,
                tuple(
                    (float(x), float(y))
                    for x, y in shapely.get_coordinates(shapely.convex_hull(covered))
                ),
            )
        )
    return rows


@functools.lru_cache(maxsize=32)
def _crossing_links(path: str, digest: str) -> dict[str, tuple[str, int]]:
    """Each crossing's walk signal, (traffic light, link index), read from the network
    file's connections onto it (sumolib leaves pedestrian connections out unless asked)."""
    import xml.etree.ElementTree as ET

    out: dict[str, tuple[str, int]] = {}
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rb") as fh:
        for _, el in ET.iterparse(fh):
            if el.tag == "connection" and el.get("tl") and el.get("to", "").startswith(":"):
                to = el.get("to", "")
                if to.rsplit("_", 1)[-1].startswith("c"):
                    out[to] = (el.get("tl", ""), int(el.get("linkIndex", "-1")))
            el.clear()
    return out


def _speed(net: sumolib.net.Net, lane_id: str) -> float:
    return float(net.getLane(lane_id).getSpeed())


def with_parabolic_path(junction: JunctionMap, lane_width_m: float) -> JunctionMap:
    """The paper's path model: the turn is a parabola of length eq. (7) with a = 2.5 w_l and
    b = 3 w_l, and each crossing point (and the clearance point) lies at the same fraction
    of it as on the network's own path. Only the controllers' picture changes; SUMO still
    drives the network's junction lanes."""
    length = paper_turn_length_m(lane_width_m)
    scale = length / junction.turn_length_m
    return replace(
        junction,
        turn_length_m=length,
        clear_s_m=junction.clear_s_m * scale,
        conflicts=tuple(
            replace(
                c,
                leader_s_m=c.leader_s_m * scale,
                leader_in_m=c.leader_in_m * scale,
                leader_out_m=c.leader_out_m * scale,
            )
            for c in junction.conflicts
        ),
    )
