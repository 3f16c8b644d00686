"""The roadside unit and its V2I channel (Section III-B).

The unit's camera sees the opposing approach; each step the unit broadcasts every opposing
vehicle's lane, distance to the stop line and speed. A CAV within radio range receives the
message after ``delay_s``, unless it is lost (probability ``loss``), both drawn from the
episode's V2I generator. The paper's channel is perfect (no delay, no loss), the default.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from leftturn.config import V2ISpec
from leftturn.scenario.geometry import JunctionMap
from leftturn.state import CrosswalkSignal, PersonSighting, VehicleState


class OpposingReport(NamedTuple):
    """One opposing vehicle in a roadside unit's message (a tuple: a message has dozens)."""

    lane: int
    to_stop_line_m: float
    speed_mps: float
    accel_mps2: float = 0.0
    """Its speed change since the unit's previous frame, per second, m/s^2 (0 for a
    vehicle seen the first time): the unit tracks what its camera sees, as it must to
    report speeds at all."""


@dataclass(frozen=True, slots=True)
class V2IMessage:
    sent_s: float
    vehicles: tuple[OpposingReport, ...]
    covered_m: float = math.inf
    """How far before the stop line the report is complete, m: a vehicle beyond may be
    coming unseen."""
    people: tuple[PersonSighting, ...] = ()
    """The people on foot near the junction (``[pedestrians]``)."""
    walks: tuple[tuple[str, CrosswalkSignal], ...] = ()
    """Each crosswalk's walk signal (crossing edge, its SPaT)."""


class Upstream(NamedTuple):
    """An opposing vehicle still on the road beyond the network's edge, as the unit's
    upstream detection knows it: when it enters the modelled approach, in which lane, how
    fast (it is inserted at the lane's speed times its own speed factor)."""

    vid: str
    depart_s: float
    lane: int
    speed_mps: float


class Insertion(NamedTuple):
    """How a vehicle from the road beyond comes into the network: SUMO inserts it at the
    largest speed up to its own (``departSpeed="max"``) at which it could still stop behind
    the vehicle ahead, braking at ``decel_mps2`` after its drivers' time gap ``tau_s`` (the
    Krauss model's safe speed)."""

    length_m: float
    min_gap_m: float
    decel_mps2: float
    tau_s: float = 1.0

    def speed_mps(self, gap_m: float, ahead_mps: float, own_mps: float) -> float:
        """Its entry speed with ``gap_m`` to the rear of one ahead at ``ahead_mps``, m/s."""
        if gap_m <= 0.0:
            return 0.0
        bt = self.decel_mps2 * self.tau_s
        safe = -bt + math.sqrt(bt * bt + ahead_mps * ahead_mps + 2.0 * self.decel_mps2 * gap_m)
        return min(own_mps, max(safe, 0.0))


class RoadBeyond:
    """The road past a network cut off short, as an observer that sees it knows it: the
    vehicles of ``upstream`` still to enter the modelled approach, each once, until it is
    seen in the network. One per observer (the roadside unit, a front camera).

    With ``insertion``, a vehicle behind a slower one (the last one in the network on its
    lane, or one before it on the road beyond) is listed a second time, at the speed it can
    enter at behind that one (:class:`Insertion`): it may come at its own speed or that
    much slower, and later. One due, held at the edge, comes at no more than that speed
    (standing, while the queue ahead reaches back to the edge)."""

    def __init__(self, upstream: tuple[Upstream, ...], insertion: Insertion | None = None) -> None:
        self._up = deque(sorted(upstream, key=lambda u: (u.depart_s, u.vid)))
        self._slowest = min((u.speed_mps for u in upstream), default=1.0)
        self._seen: set[str] = set()
        self._looked = False
        self._insertion = insertion

    def __bool__(self) -> bool:
        return bool(self._up)

    def coming(
        self,
        t_s: float,
        present: Mapping[str, object],
        reach_m: float,
        last_in: Mapping[int, tuple[float, float]] | None = None,
    ) -> list[tuple[int, float, float]]:
        """(lane, distance beyond the approach's start m, speed m/s) of each vehicle on the
        road within ``reach_m`` past the approach's start at ``t_s``; ``present``: what is
        in the network now (a vehicle in it is seen there, not here). One due but not in
        yet (held at the edge by the traffic ahead of it) may come on at any moment, or
        much later and slower: it is listed both ways, at the start, at its entry speed
        (with ``insertion``, no faster than the one ahead lets it; not at all if that is
        0) and standing (in the way until seen moving). ``last_in``: by lane, the last
        vehicle in the network (its rear's distance past the approach's start m, its speed
        m/s), for ``insertion``."""
        up, seen = self._up, self._seen
        if not self._looked:
            # Whoever was due before it first looked is in the network (seen) or gone.
            self._looked = True
            while up and up[0].depart_s < t_s:
                up.popleft()
        out: list[tuple[int, float, float]] = []
        ins = self._insertion
        # By lane, the vehicle each next one comes in behind: (its rear's distance past the
        # start at t_s, m; its speed, m/s).
        ahead: dict[int, tuple[float, float]] = dict(last_in or {}) if ins is not None else {}
        horizon = t_s + reach_m / max(self._slowest, 0.1)
        for u in up:
            if u.depart_s > horizon:
                break
            if u.vid in present:
                seen.add(u.vid)
            if u.vid in seen:
                continue
            if u.depart_s <= t_s:
                # Due: it comes in as soon as there is room, as fast as the one ahead lets
                # it (not at all while a queue reaches back to the edge).
                speed = u.speed_mps
                if ins is not None and u.lane in ahead:
                    rear_m, v_ahead = ahead[u.lane]
                    speed = ins.speed_mps(rear_m - ins.min_gap_m, v_ahead, u.speed_mps)
                if speed > 0.05:
                    out.append((u.lane, 0.0, speed))
                out.append((u.lane, 0.0, 0.0))
                if ins is not None:
                    ahead[u.lane] = (-ins.length_m, 0.0)
                continue
            ahead_m = u.speed_mps * (u.depart_s - t_s)
            if ahead_m <= reach_m:
                out.append((u.lane, ahead_m, u.speed_mps))
            if ins is None:
                continue
            wait_s = u.depart_s - t_s
            speed = u.speed_mps
            if u.lane in ahead:
                rear_m, v_ahead = ahead[u.lane]
                gap = rear_m + v_ahead * wait_s - ins.min_gap_m
                speed = ins.speed_mps(gap, v_ahead, u.speed_mps)
                if speed < u.speed_mps - 0.05 and ahead_m <= reach_m:
                    out.append((u.lane, ahead_m, speed))
            # Behind it, the next one comes in behind its rear as it enters.
            ahead[u.lane] = (-ins.length_m - speed * wait_s, speed)
        while up and up[0].vid in seen:  # in the network now: seen directly
            seen.discard(up.popleft().vid)
        return out


def last_in_network(
    seen: Iterable[tuple[int, float, float]], start_m: float, length_m: float
) -> dict[int, tuple[float, float]]:
    """By lane, the vehicle of ``seen`` (lane, distance of its front to the stop line m,
    speed m/s) nearest the approach's start, ``start_m`` before the stop line: (its rear's
    distance past the start m, its speed m/s)."""
    out: dict[int, tuple[float, float]] = {}
    for lane, to_stop_m, speed in seen:
        rear_m = start_m - to_stop_m - length_m
        if lane not in out or rear_m < out[lane][0]:
            out[lane] = (rear_m, speed)
    return out


class RoadsideUnit:
    """Observes the opposing approach (within its camera coverage) and builds messages.

    Where the modelled opposing approach is shorter than the coverage (a network cut off
    short of the unit's reach), the road goes on beyond the network's edge and the unit
    sees it: a vehicle not yet in the network (``upstream``) is reported where it is on
    that road, coming at its entry speed (and, with ``insertion``, also at the slower speed
    the vehicle ahead lets it come in at); due but not yet in the network (held at the edge
    by the traffic ahead), at the approach's start both at the speed it can come in at and
    standing (it may come at once or much later). With a longer approach (Table I) nothing
    changes (:class:`RoadBeyond`)."""

    def __init__(
        self,
        spec: V2ISpec,
        junction: JunctionMap,
        upstream: tuple[Upstream, ...] = (),
        insertion: Insertion | None = None,
    ) -> None:
        self._spec = spec
        self._junction = junction
        start = junction.opposing_approach_m
        # It sees past the network's edge only where it is told what comes (``upstream``).
        beyond = spec.coverage_m > start and bool(upstream)
        self._covered_m = spec.coverage_m if beyond else min(spec.coverage_m, start)
        self._beyond = RoadBeyond(upstream if beyond else (), insertion)
        self._last_t_s = math.nan
        self._last_speed: dict[str, float] = {}
        self._last_message: V2IMessage | None = None

    @property
    def reach_m(self) -> float:
        """Every vehicle its coverage takes in lies this close to the centre, m: at most
        ``coverage_m`` along its lane before the stop line (a lane is never shorter than
        the straight line), the stop line at most ``opposing_stop_line_m`` from the centre.
        Past the stop line it reports what it is handed: those are behind their areas."""
        return self._spec.coverage_m + self._junction.opposing_stop_line_m

    def broadcast(
        self,
        t_s: float,
        nearby: dict[str, VehicleState],
        people: tuple[PersonSighting, ...] = (),
        walks: tuple[tuple[str, CrosswalkSignal], ...] = (),
    ) -> V2IMessage:
        """This step's message (one per step: every receiver asking again at the same
        time hears the same broadcast). ``people`` and ``walks``: what its camera sees
        on foot and the crosswalks' signals (``[pedestrians]``), sent with it."""
        if t_s == self._last_t_s and self._last_message is not None:
            return self._last_message
        message = self._broadcast(t_s, nearby)
        if people or walks:
            message = replace(message, people=people, walks=walks)
        self._last_message = message
        return message

    def _broadcast(self, t_s: float, nearby: dict[str, VehicleState]) -> V2IMessage:
        cover = self._spec.coverage_m
        # Each vehicle's acceleration from its previous frame's speed (one frame back, as
        # SUMO's own acceleration is: exact under the paper's perfect camera).
        dt = t_s - self._last_t_s
        last = self._last_speed if dt > 0.0 else {}
        speeds: dict[str, float] = {}
        reports = []
        for s, lane, to_stop in self._junction.opposing_view(nearby):
            if to_stop > cover:
                continue
            v = s.speed_mps
            speeds[s.vid] = v
            before = last.get(s.vid)
            a = 0.0 if before is None else (v - before) / dt
            reports.append(OpposingReport(lane, to_stop, v, a))
        self._last_t_s, self._last_speed = t_s, speeds
        seen = tuple(reports)
        if not self._beyond:
            return V2IMessage(t_s, seen, self._covered_m)
        start = self._junction.opposing_approach_m
        last_in = last_in_network(
            ((r.lane, r.to_stop_line_m, r.speed_mps) for r in reports),
            start,
            self._junction.vehicle_length_m,
        )
        coming = tuple(
            OpposingReport(lane, start + ahead_m, speed)
            for lane, ahead_m, speed in self._beyond.coming(t_s, nearby, cover - start, last_in)
        )
        return V2IMessage(t_s, seen + coming, self._covered_m)


@dataclass
class V2IReceiver:
    """The CAV's radio: what arrived, in range, after the channel's delay and losses."""

    spec: V2ISpec
    rng: np.random.Generator
    _in_flight: deque[tuple[float, V2IMessage]] = field(default_factory=deque, init=False)
    latest: V2IMessage | None = field(default=None, init=False)
    received: int = field(default=0, init=False)
    lost: int = field(default=0, init=False)

    def step(self, t_s: float, message: V2IMessage, distance_to_rsu_m: float) -> V2IMessage | None:
        """Offer this step's broadcast; return the newest message delivered by now."""
        if distance_to_rsu_m <= self.spec.range_m:
            if self.spec.loss > 0.0 and self.rng.random() < self.spec.loss:
                self.lost += 1
            else:
                self._in_flight.append((t_s + self.spec.delay_s, message))
        while self._in_flight and self._in_flight[0][0] <= t_s + 1e-9:
            self.latest = self._in_flight.popleft()[1]
            self.received += 1
        return self.latest
