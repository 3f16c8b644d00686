"""Connected opposing vehicles asked to keep out of the CAV's conflict areas (beyond the
paper, ``[cooperation]``).

The kinematics, one vehicle at a time: can it delay its entry into the area until a
given time by slowing at no more than a comfortable deceleration, never below a minimum
speed; and what speed should it drive to do so. It only ever slows or holds its speed
while it cooperates: a vehicle that sped up again could arrive earlier than the CAV, which
saw it slow, predicted. :class:`OpposingFleet` is the behaviour of them all: which agree
to a request, and the speeds they then drive.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar

from leftturn.config import CooperationSpec
from leftturn.planning.conflicts import occupation_window
from leftturn.scenario.geometry import JunctionMap
from leftturn.sensing.v2v import GapRequest, LaneWindow, YieldPromise
from leftturn.state import VehicleState


def latest_entry_s(t_s: float, v_mps: float, to_entry_m: float, decel_mps2: float,
                   min_speed_mps: float) -> float:  # fmt: skip
    """The latest time it can enter, ``to_entry_m`` ahead, slowing at ``decel_mps2`` down
    to ``min_speed_mps`` and holding it (s; ``t_s`` when already in)."""
    if to_entry_m <= 0.0:
        return t_s
    if v_mps <= min_speed_mps:
        return t_s + to_entry_m / max(v_mps, 1e-3)
    braking_m = (v_mps * v_mps - min_speed_mps * min_speed_mps) / (2.0 * decel_mps2)
    if braking_m <= to_entry_m:
        return t_s + (v_mps - min_speed_mps) / decel_mps2 + (to_entry_m - braking_m) / min_speed_mps
    # It reaches the area still slowing down: v t - a t^2 / 2 = distance.
    tau = (v_mps - math.sqrt(v_mps * v_mps - 2.0 * decel_mps2 * to_entry_m)) / decel_mps2
    return t_s + tau


def entry_time_s(t_s: float, v_mps: float, u_mps: float, to_entry_m: float,
                 decel_mps2: float) -> float:  # fmt: skip
    """When it enters, slowing from ``v_mps`` to ``u_mps`` at ``decel_mps2`` and then
    holding ``u_mps`` (s)."""
    braking_m = (v_mps * v_mps - u_mps * u_mps) / (2.0 * decel_mps2)
    if braking_m >= to_entry_m:
        tau = v_mps - math.sqrt(max(v_mps * v_mps - 2.0 * decel_mps2 * to_entry_m, 0.0))
        return t_s + tau / decel_mps2
    return t_s + (v_mps - u_mps) / decel_mps2 + (to_entry_m - braking_m) / max(u_mps, 1e-3)


def yielding_speed_mps(t_s: float, v_mps: float, to_entry_m: float, not_before_s: float,
                       decel_mps2: float, min_speed_mps: float) -> float:  # fmt: skip
    """The fastest speed ``u <= v`` that, reached by slowing at ``decel_mps2``, enters no
    earlier than ``not_before_s`` (``min_speed_mps`` if none does: as late as it can)."""
    if to_entry_m <= 0.0 or t_s + to_entry_m / max(v_mps, 1e-3) >= not_before_s:
        return v_mps  # at its speed it is late enough already: hold it
    lo, hi = min(min_speed_mps, v_mps), v_mps
    if entry_time_s(t_s, v_mps, lo, to_entry_m, decel_mps2) < not_before_s:
        return lo
    for _ in range(40):  # entry time falls as u rises: bisection to 1e-12 of the range
        mid = 0.5 * (lo + hi)
        if entry_time_s(t_s, v_mps, mid, to_entry_m, decel_mps2) >= not_before_s:
            lo = mid
        else:
            hi = mid
    return lo


@dataclass
class OpposingFleet:
    """The connected vehicles of the opposing stream (``[cooperation]``). Each step the
    CAV's gap request is met, or not, as a whole (:meth:`_agreements`): if every vehicle
    that would otherwise be in a requested conflict area during its window can keep out
    of it (connected, in radio range, able to slow at most ``comfort_decel_mps2``, never
    below ``min_speed_mps``, and delayed by at most ``max_delay_s`` in all), or is held
    back behind one that does, those vehicles slow so that they enter only ``margin_s``
    after the window; otherwise nobody does, and the CAV waits as it would. A vehicle
    that agreed never speeds up until it is released: once it is in the area, or its
    time has come and the CAV no longer needs its lane's area (held until then at no more
    than the speed it slowed to), or once something else (a red light, its leader) has
    slowed it below the queue speed, unless the CAV is turning on its promise.

    Each vehicle knows its own position and speed; whether it is connected is one draw
    per vehicle from the episode's seed."""

    spec: CooperationSpec
    junction: JunctionMap
    draw: Callable[[str], float]
    buffer_in_m: float
    dt_s: float
    queue_speed_mps: float
    """Below this the CAV predicts a vehicle as a queue that may launch at any moment
    (``safety.queue_speed_mps``), m/s."""
    _connected: dict[str, bool] = field(default_factory=dict, init=False)
    _not_before: dict[str, float] = field(default_factory=dict, init=False)
    _free_entry: dict[str, float] = field(default_factory=dict, init=False)
    """When each vehicle would have entered, at the speed it had when it first agreed."""
    cooperated: set[str] = field(default_factory=set, init=False)
    """Vehicles that slowed for the CAV at least once."""
    requests: int = field(default=0, init=False)
    yielded_s: float = field(default=0.0, init=False)
    """The delay the cooperating vehicles agreed to, summed, s (each vehicle's latest
    entry time it accepted against its entry at the speed it had when it agreed)."""

    @cached_property
    def _entry_m(self) -> dict[int, float]:
        """Where each opposing lane's area begins for a vehicle's front, m past the stop
        line."""
        return {
            p.opposing_lane: p.opposing_in_m - self.buffer_in_m for p in self.junction.conflicts
        }

    @cached_property
    def _span_m(self) -> dict[int, float]:
        """How far a front drives from the start of its lane's area (:attr:`_entry_m`)
        until its rear leaves it, less the length, m: the area's own extent and twice the
        buffer before it (the way in, and the same again past the way out)."""
        return {
            p.opposing_lane: p.opposing_out_m - p.opposing_in_m + 2.0 * self.buffer_in_m
            for p in self.junction.conflicts
        }

    def is_connected(self, vid: str) -> bool:
        hit = self._connected.get(vid)
        if hit is None:
            hit = self._connected[vid] = self.draw(vid) < self.spec.cav_share
        return hit

    def act(
        self, t_s: float, nearby: dict[str, VehicleState], request: GapRequest | None
    ) -> tuple[dict[str, float], list[str], tuple[YieldPromise, ...]]:
        """(speed commands, vehicles released back to their own driving, the promises of
        the vehicles that keep out: the V2V reply) for this step."""
        c = self.spec
        if request is not None:
            self.requests += 1
        windows = {w.lane: w for w in request.windows} if request is not None else {}
        entry = self._entry_m
        for vid in [v for v in self._not_before if v not in nearby]:
            del self._not_before[vid]  # out of range: long past the junction
        # Every vehicle on the opposing through path, by lane, nearest first.
        lanes: dict[int, list[tuple[float, str, VehicleState]]] = {}
        for s, lane, to_stop in self.junction.opposing_view(nearby):
            if lane in entry:
                lanes.setdefault(lane, []).append((to_stop + entry[lane], s.vid, s))
        for cars in lanes.values():
            cars.sort()
        if request is not None:
            agreed = self._agreements(t_s, request, windows, lanes)
            for vid, (not_before, free) in (agreed or {}).items():
                before = self._not_before.get(vid)
                self._free_entry.setdefault(vid, free)
                self.yielded_s += not_before - (free if before is None else before)
                self._not_before[vid] = not_before  # later than before: see _agreements
                self.cooperated.add(vid)
        commands: dict[str, float] = {}
        releases: list[str] = []
        promises: list[YieldPromise] = []
        for lane, cars in lanes.items():
            w = windows.get(lane)
            for to_entry, vid, s in cars:
                if vid not in self._not_before:
                    continue
                v = s.speed_mps
                needed = w is not None and self._hears(request, s) and t_s < w.end_s + c.margin_s
                # Stopped or crawling (a red light, its leader), the CAV reads it as a
                # queue that may launch at any moment: its prediction already covers it
                # speeding up, and holding it there would block its lane for good. Not
                # while the CAV turns on its promise, though: it is kept to the end.
                crawling = v < self.queue_speed_mps and not (
                    needed and request is not None and request.committed
                )
                if to_entry <= 0.0 or crawling or (t_s >= self._not_before[vid] and not needed):
                    del self._not_before[vid]
                    releases.append(vid)
                    continue
                # Released, it would speed up again: not while the CAV still needs its
                # lane's area (the CAV predicted it at the speed it slowed to).
                u = yielding_speed_mps(
                    t_s, v, to_entry, self._not_before[vid], c.comfort_decel_mps2, c.min_speed_mps
                )
                commands[vid] = min(v, max(v - c.comfort_decel_mps2 * self.dt_s, u))
                promises.append(
                    YieldPromise(lane, to_entry - entry[lane], v, t_s, self._not_before[vid])
                )
        return commands, releases, tuple(promises)

    def _hears(self, request: GapRequest | None, s: VehicleState) -> bool:
        return request is not None and (
            math.hypot(s.x_m - request.x_m, s.y_m - request.y_m) <= self.spec.v2v_range_m
        )

    def _agreements(
        self,
        t_s: float,
        request: GapRequest,
        windows: dict[int, LaneWindow],
        lanes: dict[int, list[tuple[float, str, VehicleState]]],
    ) -> dict[str, tuple[float, float]] | None:
        """Who slows for the request, and to when: {vehicle: (enter no earlier than, when
        it would have entered)}; None when the request cannot be met.

        It is met only if, in every requested lane, each vehicle that would be in the
        area during its window (widened by ``margin_s``) can keep out of it, or is held
        back behind one that does (opposing vehicles keep their lanes). Otherwise nobody
        slows for it: a vehicle slowing for a gap that cannot open only closes others."""
        c = self.spec
        length = self.junction.vehicle_length_m
        out: dict[str, tuple[float, float]] = {}
        for lane, w in windows.items():
            until = w.end_s + c.margin_s
            held = False
            for to_entry, vid, s in lanes.get(lane, ()):
                v = max(s.speed_mps, 0.1)
                # Its occupation at its speed now, by the one definition, measured from
                # where it begins (``to_entry``) to where its rear leaves (the span).
                occupied = occupation_window(
                    to_entry, s.speed_mps, 0.0, 0.0, self._span_m[lane], length, 0.0, 0.0
                )
                if occupied is None or t_s + occupied.end_s <= w.start_s - c.margin_s:
                    continue  # through before the window (or past the area already)
                enter = t_s + occupied.start_s
                if enter >= until:
                    break  # after it, and so is everyone behind (no overtaking)
                if held:
                    continue  # behind one that keeps out: it cannot pass it
                if self._not_before.get(vid, -math.inf) >= until:
                    held = True  # it has agreed already
                    continue
                can = (
                    to_entry > 0.0
                    and s.speed_mps >= self.queue_speed_mps
                    and self.is_connected(vid)
                    and self._hears(request, s)
                    and latest_entry_s(t_s, v, to_entry, c.comfort_decel_mps2, c.min_speed_mps)
                    >= until
                    and until - self._free_entry.get(vid, enter) <= c.max_delay_s
                )
                if not can:
                    return None
                out[vid] = (until, enter)
                held = True
        return out

    NOBODY: ClassVar[dict[str, Any]] = {
        "opposing_connected_seen": 0,
        "opposing_cooperated": 0,
        "v2v_requests": 0,
        "opposing_yield_delay_s": 0.0,
    }
    """The summary of an episode without connected opposing vehicles."""

    def summary(self) -> dict[str, Any]:
        return {
            "opposing_connected_seen": sum(self._connected.values()),
            "opposing_cooperated": len(self.cooperated),
            "v2v_requests": self.requests,
            "opposing_yield_delay_s": self.yielded_s,
        }
