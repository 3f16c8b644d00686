"""Occupation of the conflict areas by opposing vehicles (Sections III-B and III-C): the one
place that says when an observed opposing vehicle is on a conflict area."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

from leftturn.scenario.geometry import JunctionMap


class Sighting(Protocol):
    """An observed opposing vehicle: a camera detection, a roadside unit's report."""

    @property
    def lane(self) -> int: ...
    @property
    def to_stop_line_m(self) -> float: ...
    @property
    def speed_mps(self) -> float: ...
    @property
    def accel_mps2(self) -> float: ...


def sightings(observed: Iterable[Sighting]) -> Iterator[tuple[int, float, float, float]]:
    """(opposing lane, distance of the front to the opposing stop line m, speed m/s,
    acceleration m/s^2) of each observed vehicle: the form every occupation prediction
    takes."""
    return ((o.lane, o.to_stop_line_m, o.speed_mps, o.accel_mps2) for o in observed)


class Interval(NamedTuple):
    """[start_s, end_s), s (a tuple: predictions make many of them every step)."""

    start_s: float
    end_s: float

    def overlaps(self, other: Interval) -> bool:
        return self.start_s < other.end_s and other.start_s < self.end_s


@dataclass(frozen=True, slots=True)
class Uncertainty:
    """How far a constant-speed prediction of an opposing vehicle may be off.

    The position error at ``horizon_s`` after the observation is the observation's own
    error (``position_std_m``) plus the speed error carried over the horizon
    (``speed_std_mps``), both Gaussian and independent, taken ``sigmas`` times; a driver
    may also change speed by up to ``drift_mps2`` (1/2 a t^2). All zero: the exact
    constant-speed prediction.
    """

    position_std_m: float = 0.0
    speed_std_mps: float = 0.0
    sigmas: float = 0.0
    drift_mps2: float = 0.0
    line_band_m: float = 0.0
    """A vehicle below the queue speed seen up to this far past its stop line stands at
    it (it stops at its line, not beyond; a tracker that saw it brake may still place it
    a metre or two on), m."""
    exact: bool = field(init=False, compare=False, repr=False)
    """All zero: the exact constant-speed prediction."""
    nearer_m: float = field(init=False, compare=False, repr=False)
    faster_mps: float = field(init=False, compare=False, repr=False)
    _half_drift: float = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        # Asked for every predicted vehicle: worked out once.
        exact = not (
            self.position_std_m
            or self.speed_std_mps
            or self.sigmas
            or self.drift_mps2
            or self.line_band_m
        )
        object.__setattr__(self, "exact", exact)
        object.__setattr__(self, "nearer_m", self.sigmas * self.position_std_m)
        object.__setattr__(self, "faster_mps", self.sigmas * self.speed_std_mps)
        object.__setattr__(self, "_half_drift", 0.5 * self.drift_mps2)

    def widen_s(self, horizon_s: float, speed_mps: float) -> float:
        """Time by which an occupation predicted ``horizon_s`` ahead is widened, s: the
        position error then (the observation's, and its speed error carried over the
        horizon, ``sigmas`` times; a speed change of up to ``drift_mps2``) over the speed
        (at least 0.1 m/s). An occupation without end stays without end."""
        if math.isinf(horizon_s):
            return 0.0
        h = horizon_s if horizon_s > 0.0 else 0.0
        noise = math.hypot(self.position_std_m, h * self.speed_std_mps)
        error = self.sigmas * noise + self._half_drift * h * h
        return error / (speed_mps if speed_mps > 0.1 else 0.1)

    def observation_error(self) -> tuple[float, float]:
        """(m nearer, m/s faster) than observed that a vehicle predicted to wait is taken
        to be: its observation's errors, ``sigmas`` times. A waiting vehicle's queue model
        starts from there (it pulls away as fast as a queue may, so speed changes are in
        it already), instead of an interval widened by an error divided by a speed that
        is nearly zero."""
        return self.nearer_m, self.faster_mps


EXACT = Uncertainty()


@dataclass(frozen=True)
class QueueStart:
    """A (nearly) standing opposing vehicle may pull away at any moment: at a light that
    has just turned green, a queue discharges. Below ``speed_mps`` a vehicle is predicted
    to enter its area as early as accelerating at ``accel_mps2`` up to ``top_speed_mps``
    would bring it, and to stay in the way until it is seen moving."""

    speed_mps: float
    accel_mps2: float
    top_speed_mps: float
    not_before_s: float = 0.0
    """It cannot pull away before this, s from now: while the observer's own movement has a
    protected green, the opposing queue faces red until that phase ends."""
    stop_decel_mps2: float = 0.0
    """While held, a moving vehicle that can still stop before its stop line braking at
    most this waits there too (:func:`held_entry_s`); 0: it comes on at constant speed."""

    def held(self, not_before_s: float) -> QueueStart:
        """The same queue, held until ``not_before_s`` from now."""
        return QueueStart(
            self.speed_mps, self.accel_mps2, self.top_speed_mps, not_before_s, self.stop_decel_mps2
        )

    holds_moving: bool = field(init=False, compare=False, repr=False)
    """Does :func:`held_entry_s` apply (held for a while, and a braking to reckon)? (Asked
    for every predicted vehicle: worked out once.)"""

    def __post_init__(self) -> None:
        held = self.stop_decel_mps2 > 0.0 and 0.0 < self.not_before_s < math.inf
        object.__setattr__(self, "holds_moving", held)


def waiting_entry_s(
    queue: QueueStart, to_area_m: float, speed_mps: float, stopping: bool = False
) -> float:
    """When a vehicle slower than ``queue.speed_mps``, ``to_area_m`` from its area, enters
    it at the earliest, s from now: the sooner of going on at its speed (at least 0.1
    m/s) and pulling away as a queue does (:func:`queue_entry_s`); only the latter if it
    is ``stopping`` for its red (:func:`stops_for_red`)."""
    pull = queue_entry_s(queue, to_area_m, speed_mps)
    if stopping:
        return pull
    return min(max(to_area_m / max(speed_mps, 0.1), 0.0), pull)


def stops_for_red(queue: QueueStart, to_stop_line_m: float, speed_mps: float) -> bool:
    """Does a vehicle ``to_stop_line_m`` before its line wait there for the end of the
    hold (:attr:`QueueStart.holds_moving`): can it still stop before the line braking at
    most ``stop_decel_mps2``?"""
    return (
        queue.holds_moving
        and to_stop_line_m > 0.0
        and speed_mps * speed_mps <= 2.0 * queue.stop_decel_mps2 * to_stop_line_m
    )


def queue_entry_s(queue: QueueStart, to_area_m: float, speed_mps: float) -> float:
    """When a standing opposing vehicle (slower than ``queue.speed_mps``) ``to_area_m``
    from its area enters it at the earliest, s from now: pulling away once the hold ends,
    speeding up at ``accel_mps2`` to ``top_speed_mps``."""
    return queue.not_before_s + time_to_travel_s(
        to_area_m, max(speed_mps, 0.0), queue.accel_mps2, queue.top_speed_mps
    )


def held_entry_s(
    queue: QueueStart, to_stop_line_m: float, line_to_area_m: float, speed_mps: float
) -> float | None:
    """When a moving opposing vehicle facing red (``queue`` held, :attr:`QueueStart.
    holds_moving`) enters its area at the earliest, s from now, if it can still stop
    before its stop line (``to_stop_line_m`` ahead) braking at ``stop_decel_mps2``: from
    the line at the end of the hold, at its present speed, speeding up as a queue does,
    over ``line_to_area_m``. None where it cannot stop (past the line, or too fast for the
    braking): then it may come on at constant speed."""
    if not stops_for_red(queue, to_stop_line_m, speed_mps):
        return None
    return queue.not_before_s + time_to_travel_s(
        line_to_area_m, speed_mps, queue.accel_mps2, queue.top_speed_mps
    )


def time_to_brake_through_s(distance_m: float, v0_mps: float, decel_mps2: float) -> float:
    """Time to cover ``distance_m`` from ``v0_mps`` slowing down at ``decel_mps2`` (> 0)
    all the way, s; infinite if it stops first."""
    if distance_m <= 0.0:
        return 0.0
    disc = v0_mps * v0_mps - 2.0 * decel_mps2 * distance_m
    if disc < 0.0:
        return math.inf
    return (v0_mps - math.sqrt(disc)) / decel_mps2


def time_to_travel_s(
    distance_m: float, v0_mps: float, accel_mps2: float, v_top_mps: float
) -> float:
    """Time to cover ``distance_m`` from ``v0_mps``, speeding up at ``accel_mps2`` to
    ``v_top_mps`` and holding it (or holding ``v0_mps`` if already faster), s."""
    if distance_m <= 0.0:
        return 0.0
    if v0_mps >= v_top_mps or accel_mps2 <= 0.0:
        return distance_m / max(v0_mps, 1e-3)
    d_acc = (v_top_mps**2 - v0_mps**2) / (2.0 * accel_mps2)
    if distance_m <= d_acc:
        return (-v0_mps + math.sqrt(v0_mps * v0_mps + 2.0 * accel_mps2 * distance_m)) / accel_mps2
    return (v_top_mps - v0_mps) / accel_mps2 + (distance_m - d_acc) / v_top_mps


def occupation_window(
    to_stop_line_m: float,
    speed_mps: float,
    accel_mps2: float,
    entry_m: float,
    exit_m: float,
    length_m: float,
    buffer_in_m: float,
    buffer_out_m: float,
    queue: QueueStart | None = None,
    top_speed_mps: float = math.inf,
    uncertainty: Uncertainty | None = None,
    t_ref_s: float = 0.0,
    speed_up: tuple[float, float, float] | None = None,
) -> Interval | None:
    """When one opposing vehicle, seen at ``t_ref_s``, occupies its conflict area, s; None
    once it is past. The one definition every prediction of the opposing stream uses (the
    CAV's, the base AVs' rule, the cooperating vehicles').

    It is seen ``to_stop_line_m`` before its stop line at ``speed_mps``, ``accel_mps2``;
    ``entry_m`` and ``exit_m`` are where, past that line, its body first and last overlaps
    the area (:class:`~leftturn.scenario.geometry.ConflictPoint`'s ``opposing_in_m`` and
    ``opposing_out_m``). It occupies the area from when its front is ``buffer_in_m``
    before the entry until its rear is ``buffer_out_m`` past the exit (interpretation.md,
    eqs. 8-11), at constant speed (at least 0.1 m/s). One seen speeding up enters as early
    as going on at that rate up to ``top_speed_mps`` brings it (a car pulling away from a
    signal upstream); one seen slowing down leaves as late as going on slowing brings it,
    never if it would stop first (a car slowing for a lower speed inside a joined
    junction). Each enters no later, and leaves no sooner, than at constant speed.
    With ``speed_up`` (m ahead, speed m/s, acceleration m/s^2: a faster road ahead,
    :meth:`~leftturn.scenario.geometry.JunctionMap.speed_up`) it enters no later than
    speeding up there to that speed brings it.

    One slower than ``queue.speed_mps`` is a queue that may pull away at any moment
    (:func:`waiting_entry_s`; while the queue is held, one that can stop for its red waits
    for the end of the hold, :func:`stops_for_red`), in the way until seen moving on. While
    the queue is held, a moving one that can stop for its red enters no earlier than
    :func:`held_entry_s` says, and stays in the way.

    With an ``uncertainty`` other than the exact one the window widens on each side by
    :meth:`Uncertainty.widen_s` over the time to that side; one predicted to wait is not
    widened but predicted from its observation moved nearer and faster
    (:meth:`Uncertainty.observation_error`; seen up to ``line_band_m`` past its line it
    counts as at it), and one held at its line enters no earlier than the widened
    constant-speed prediction.
    """
    to_entry = to_stop_line_m + entry_m
    v = speed_mps if speed_mps > 0.1 else 0.1
    leave = (to_stop_line_m + exit_m + length_m + buffer_out_m) / v
    if leave <= 0.0:
        return None
    enter = max((to_entry - buffer_in_m) / v, 0.0)
    if accel_mps2 > 0.0:
        enter = time_to_travel_s(to_entry - buffer_in_m, speed_mps, accel_mps2, top_speed_mps)
    elif accel_mps2 < 0.0:
        leave = time_to_brake_through_s(
            to_stop_line_m + exit_m + length_m + buffer_out_m, speed_mps, -accel_mps2
        )
    if speed_up is not None:
        ahead_m, v_up, a_up = speed_up
        to_go = to_entry - buffer_in_m
        if ahead_m < to_go and v_up > speed_mps:
            at = ahead_m if ahead_m > 0.0 else 0.0
            enter = min(enter, at / v + time_to_travel_s(to_go - at, speed_mps, a_up, v_up))
    waits = queue is not None and speed_mps < queue.speed_mps
    held = queue is not None and queue.holds_moving
    if uncertainty is None or uncertainty.exact:
        if waits:
            stopping = held and stops_for_red(queue, to_stop_line_m, speed_mps)  # type: ignore[arg-type]
            enter = waiting_entry_s(queue, to_entry - buffer_in_m, speed_mps, stopping)  # type: ignore[arg-type]
            return Interval(t_ref_s + enter, math.inf)
        if held:
            late = held_entry_s(queue, to_stop_line_m, entry_m - buffer_in_m, speed_mps)  # type: ignore[arg-type]
            if late is not None and late > enter:
                return Interval(t_ref_s + late, math.inf)
        return Interval(t_ref_s + enter, t_ref_s + leave)
    nearer, faster = uncertainty.nearer_m, uncertainty.faster_mps
    if waits:
        # At a walking pace it can stop anywhere: whether it waits for its red is which
        # side of its line it is (Uncertainty.line_band_m).
        stopping = held and stops_for_red(
            queue, to_stop_line_m + uncertainty.line_band_m, speed_mps
        )  # type: ignore[arg-type]
        early = waiting_entry_s(
            queue,  # type: ignore[arg-type]
            to_entry - buffer_in_m - nearer,
            speed_mps + faster,
            stopping,
        )
        return Interval(t_ref_s + early, math.inf)
    wide_in = uncertainty.widen_s(enter, v)
    if held:
        late = held_entry_s(
            queue, to_stop_line_m - nearer, entry_m - buffer_in_m, speed_mps + faster
        )  # type: ignore[arg-type]
        if late is not None and late > enter - wide_in:
            return Interval(t_ref_s + late, math.inf)
    return Interval(t_ref_s + enter - wide_in, t_ref_s + leave + uncertainty.widen_s(leave, v))


def first_occupation_s(
    approaches: Iterable[tuple[int, float, float]],
    junction: JunctionMap,
    buffer_in_m: float,
    buffer_out_m: float,
    queue: QueueStart | None = None,
    top_speed_mps: float = math.inf,
) -> float:
    """Time until the first of ``approaches`` occupies its lane's conflict area, s.

    ``approaches`` are (opposing lane, distance of the front to the opposing stop line in
    m, speed in m/s, acceleration in m/s^2: :func:`sightings`). 0 when one occupies it
    now; infinity for none coming.
    """
    return min(
        (
            w.start_s
            for _, _, w in lane_windows(
                approaches, junction, buffer_in_m, buffer_out_m, queue, top_speed_mps
            )
        ),
        default=math.inf,
    )


def lane_windows(
    vehicles: Iterable[tuple[int, float, float, float]],
    junction: JunctionMap,
    buffer_in_m: float,
    buffer_out_m: float,
    queue: QueueStart | None = None,
    top_speed_mps: float = math.inf,
    uncertainty: Uncertainty | None = None,
    t_ref_s: float = 0.0,
) -> Iterator[tuple[int, float, Interval]]:
    """(area key, distance to its stop line m, :func:`occupation_window`) of each of
    ``vehicles`` (:func:`sightings`) at each area of its lane it is not yet past: its
    lane's conflict area (keyed by the lane) and, where opposing vehicles turn
    (:attr:`~leftturn.scenario.geometry.JunctionMap.turner_conflicts`), the area where a
    turn from its lane meets the leader's (keyed by the area's key: whether it turns is
    not known). On a lane with turns (``lane_turn_speeds``) a vehicle leaves its turn's
    area no sooner than slowing to the turn's speed by its line allows
    (:func:`turn_slowed_s`), and its lane's crossing so too if it is within
    :func:`behind_turner_m` of one ahead (which may turn); it enters each as early as at
    its own speed."""
    areas: dict[int, list[tuple[int, float, float]]] = {
        c.opposing_lane: [(c.opposing_lane, c.opposing_in_m, c.opposing_out_m)]
        for c in junction.conflicts
    }
    for tc in junction.turner_conflicts:
        areas.setdefault(tc.opposing_lane, []).append((tc.key, tc.opposing_in_m, tc.opposing_out_m))
    slow = dict(junction.lane_turn_speeds)
    length = junction.vehicle_length_m
    if slow:
        vehicles = list(vehicles)
        ahead_m = _gaps_ahead_m(vehicles, length)
    rising = junction.rising_limits
    falling = junction.falling_limits
    # How far back a road's lower limit may still hold a driver below its new pace: the
    # distance to speed up from standing to the top speed (1.2 times the road's fastest
    # limit where no top is given).
    if rising:
        top = top_speed_mps
        if math.isinf(top):
            top = 1.2 * junction.opposing_road_speed_mps
        back_m = top * top / (2.0 * junction.opposing_accel_mps2) if top == top else 0.0
    for lane, to_stop_line_m, speed_mps, accel_mps2 in vehicles:
        for key, entry_m, exit_m in areas.get(lane, ()):
            up = None
            if rising and lane in rising:
                # A faster road before its area: it speeds up there, as drivers do
                # (keeping its speed factor), up to the top speed at most.
                found = junction.speed_up(lane, to_stop_line_m, to_stop_line_m + entry_m, back_m)
                if found is not None:
                    ahead_m, ratio = found
                    up = (
                        ahead_m,
                        min(speed_mps * ratio, top_speed_mps),
                        junction.opposing_accel_mps2,
                    )
            w = occupation_window(
                to_stop_line_m,
                speed_mps,
                accel_mps2,
                entry_m,
                exit_m,
                length,
                buffer_in_m,
                buffer_out_m,
                queue,
                top_speed_mps,
                uncertainty,
                t_ref_s,
                up,
            )
            if (
                falling
                and w is not None
                and accel_mps2 >= 0.0
                and lane in falling
                and not math.isinf(w.end_s)
            ):
                # A lower limit on its way on: it slows for it, and leaves later.
                to_go = to_stop_line_m + exit_m + length + buffer_out_m
                slowed = junction.limit_slowed_s(lane, to_stop_line_m, to_go, speed_mps)
                if slowed is not None:
                    extra = slowed - to_go / max(speed_mps, 0.1)
                    if extra > 0.0:
                        w = Interval(w.start_s, w.end_s + extra)
            turn_mps = slow.get(lane)
            if (
                w is not None
                and turn_mps is not None
                and speed_mps > turn_mps
                # Its own turn is its turn's area; going straight on, it slows only
                # behind one ahead that turns.
                and (
                    key != lane
                    or ahead_m[(lane, to_stop_line_m)]
                    < behind_turner_m(speed_mps, turn_mps, junction.turn_decel_mps2, length)
                )
            ):
                to_go = to_stop_line_m + exit_m + length + buffer_out_m
                late = turn_slowed_s(
                    to_stop_line_m, to_go, speed_mps, turn_mps, junction.turn_decel_mps2
                )
                if uncertainty is not None and not uncertainty.exact:
                    late += uncertainty.widen_s(late, turn_mps)
                if t_ref_s + late > w.end_s:
                    w = Interval(w.start_s, t_ref_s + late)
            if w is not None:
                yield key, to_stop_line_m, w


def _gaps_ahead_m(
    vehicles: list[tuple[int, float, float, float]], length_m: float
) -> dict[tuple[int, float], float]:
    """Each vehicle's bumper gap to the nearest one ahead in its lane, m (inf: none), by
    (lane, distance to its stop line)."""
    by_lane: dict[int, list[float]] = {}
    for lane, d, _, _ in vehicles:
        by_lane.setdefault(lane, []).append(d)
    out: dict[tuple[int, float], float] = {}
    for lane, ds in by_lane.items():
        ds.sort()
        out[(lane, ds[0])] = math.inf
        for near, far in zip(ds, ds[1:], strict=False):
            # Reports less than a metre apart are one vehicle reported twice.
            out[(lane, far)] = far - near - length_m if far - near > 1.0 else out[(lane, near)]
    return out


def behind_turner_m(speed_mps: float, turn_mps: float, decel_mps2: float, length_m: float) -> float:
    """How close behind one that turns (slowing to ``turn_mps`` by its line at
    ``decel_mps2``, as :func:`turn_slowed_s`) a driver at ``speed_mps`` must slow too, m:
    going on at its speed it would reach the line before the turner's rear is ``1 s`` past
    it at the turn's speed."""
    brake_m = (speed_mps * speed_mps - turn_mps * turn_mps) / (2.0 * decel_mps2)
    late_s = (speed_mps - turn_mps) / decel_mps2 + length_m / turn_mps + 1.0
    return max(speed_mps * late_s - brake_m, 0.0)


def turn_slowed_s(
    to_stop_line_m: float, to_go_m: float, speed_mps: float, turn_mps: float, decel_mps2: float
) -> float:
    """Time to drive ``to_go_m`` for a driver ``to_stop_line_m`` before its stop line at
    ``speed_mps`` that slows to ``turn_mps`` by the line, at ``decel_mps2`` (harder if it
    is nearer than that takes), and holds it from there (a driver turning, or one behind
    it), s. Past its line it goes on at the turn's speed, or its own if slower."""
    if to_stop_line_m <= 0.0:
        return to_go_m / max(min(speed_mps, turn_mps), 0.1)
    brake_m = (speed_mps * speed_mps - turn_mps * turn_mps) / (2.0 * decel_mps2)
    if brake_m > to_stop_line_m:  # too near for that: it brakes harder, from now
        brake_m = to_stop_line_m
    b = (speed_mps * speed_mps - turn_mps * turn_mps) / (2.0 * brake_m)
    t_brake = (speed_mps - turn_mps) / b
    if to_go_m <= to_stop_line_m:  # an area before the line: no later than the line
        return (to_stop_line_m - brake_m) / speed_mps + t_brake
    return (to_stop_line_m - brake_m) / speed_mps + t_brake + (to_go_m - to_stop_line_m) / turn_mps


HALVINGS = 48
"""Halvings of a root finding's bracket: of a 60 s horizon, well under a microsecond."""


def bisect_up(
    f: Callable[[float], float], target: float, hi: float, halvings: int = HALVINGS
) -> float:
    """The least ``x`` in (0, ``hi``] with ``f(x) >= target`` for a non-decreasing ``f``
    with ``f(hi) >= target``, to ``hi / 2**halvings``."""
    lo = 0.0
    for _ in range(halvings):
        mid = 0.5 * (lo + hi)
        if f(mid) >= target:
            hi = mid
        else:
            lo = mid
    return hi


@dataclass(frozen=True, slots=True)
class CarFollowing:
    """How an opposing driver follows the one ahead in its lane: Krauss's safe speed
    (SUMO's default model, ``-tau b + sqrt((tau b)^2 + v_l^2 + 2 b (gap - min_gap))``)
    at deceleration ``decel_mps2`` and reaction ``tau_s``. A vehicle ahead slower than
    ``moving_mps`` (a queue, one pulling away) is left to the queue rule."""

    decel_mps2: float
    tau_s: float
    min_gap_m: float
    length_m: float
    moving_mps: float = 2.0

    def safe_mps(self, gap_m: float, lead_mps: float) -> float:
        tb = self.tau_s * self.decel_mps2
        room = max(gap_m - self.min_gap_m, 0.0)
        v2 = tb * tb + lead_mps * lead_mps + 2.0 * self.decel_mps2 * room
        return max(-tb + math.sqrt(v2), 0.0)

    def binding_gap_m(self, speed_mps: float, lead_mps: float) -> float:
        """The gap at which the safe speed behind one at ``lead_mps`` is ``speed_mps``, m."""
        tb, b = self.tau_s * self.decel_mps2, self.decel_mps2
        return self.min_gap_m + ((speed_mps + tb) ** 2 - tb * tb - lead_mps**2) / (2.0 * b)

    def closing_exit_s(
        self, gap_m: float, speed_mps: float, lead_mps: float, to_go_m: float
    ) -> float:
        """When a driver ``gap_m`` behind one at a steady ``lead_mps`` has driven
        ``to_go_m``, starting at ``speed_mps`` and never speeding up: at its speed until
        the safe speed binds, then at the safe speed as the gap closes (continuous time:
        with ``w = v + tau b`` and ``K = v_l + tau b``, ``dw/dt = b (K - w) / w``, so
        ``b t = w0 - w + K ln((w0 - K) / (w - K))``), s."""
        b, tb = self.decel_mps2, self.tau_s * self.decel_mps2
        k = lead_mps + tb
        bind = self.binding_gap_m(speed_mps, lead_mps)
        t0 = 0.0
        if gap_m > bind:  # free until the gap has closed to where it binds
            t0 = (gap_m - bind) / (speed_mps - lead_mps)
            if speed_mps * t0 >= to_go_m:
                return to_go_m / speed_mps
            to_go_m -= speed_mps * t0
            gap_m = bind
        w0 = self.safe_mps(gap_m, lead_mps) + tb
        if w0 <= k + 1e-9:
            # At or inside the steady gap already: no faster than the leader from now.
            return t0 + to_go_m / max(min(w0 - tb, lead_mps), 1e-3)

        # In u = ln((w0 - K) / (w - K)) >= 0, a time-like parameter: w = K + (w0 - K) e^-u.
        def t_of(u: float) -> float:
            return (w0 - (k + (w0 - k) * math.exp(-u)) + k * u) / b

        # Newton's method on the travel, from u = 0: the travel rises with u, ever less
        # steeply (d/du = w v / b, w falling to K), so every tangent lies above it and the
        # steps climb to the root from below, never past it.
        u = 0.0
        for _ in range(100):
            w = k + (w0 - k) * math.exp(-u)
            short = to_go_m - (lead_mps * ((w0 - w + k * u) / b) + (w0 * w0 - w * w) / (2.0 * b))
            if short <= 0.0:
                break
            step = short * b / (w * (w - tb))
            u += step
            if u > 1e6:  # a leader all but standing: it never gets there
                return math.inf
            if step <= 1e-13 * u:
                break
        return t0 + t_of(u)


def slowed_exits_s(
    lane_vehicles: list[tuple[float, float]], leave_m: float, follow: CarFollowing
) -> dict[int, float]:
    """One lane's vehicles (distance of the front to the stop line m, speed m/s): for each
    one that closing on the one ahead must slow before its rear is ``leave_m`` past the
    stop line, the time that takes it (s from the observation), by index. Each never
    speeds up (the latest it may come) and follows the one ahead as if that one drove on
    at the slowest speed it is bound to by the ones ahead of it (a slower one ahead bounds
    it more, :meth:`CarFollowing.closing_exit_s`); one behind a vehicle slower than
    ``moving_mps`` is left to the queue rule. The others are missing: their own
    prediction stands."""
    order = sorted(range(len(lane_vehicles)), key=lambda k: lane_vehicles[k][0])
    length, moving = follow.length_m, follow.moving_mps
    out: dict[int, float] = {}
    # The one ahead: where it is, its speed as seen, the slowest it may drive from now.
    ahead: tuple[float, float, float] | None = None
    for k in order:
        to_stop, v = lane_vehicles[k]
        x = -to_stop
        lead, ahead = ahead, (x, v, v)
        if lead is None or v < moving or lead[1] < moving:
            continue
        gap = lead[0] - length - x
        pace = lead[2]
        # The slowest it may drive from now: the one ahead's pace, or less if too close.
        ahead = (x, v, min(v, pace, follow.safe_mps(gap, pace)))
        to_go = leave_m + length - x
        if v <= pace or to_go <= 0.0:
            continue
        t = follow.closing_exit_s(gap, v, pace, to_go) if pace > 0.05 else math.inf
        if t > to_go / v + 1e-9:
            out[k] = t
    return out
