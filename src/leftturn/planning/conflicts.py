"""Occupation of the conflict areas by opposing vehicles (Sections III-B and III-C): the one
place that says when an observed opposing vehicle is on a conflict area."""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Protocol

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

    @property
    def holds_moving(self) -> bool:
        """Does :func:`held_entry_s` apply (held for a while, and a braking to reckon)?"""
        return self.stop_decel_mps2 > 0.0 and 0.0 < self.not_before_s < math.inf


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
    to_entry_m: float,
    to_exit_m: float,
    speed_mps: float,
    length_m: float,
    buffer_in_m: float,
    buffer_out_m: float,
    queue: QueueStart | None = None,
    line_to_entry_m: float | None = None,
    accel_mps2: float = 0.0,
    top_speed_mps: float = math.inf,
) -> tuple[float, float] | None:
    """(enter, leave), s from now, of one opposing vehicle on its conflict area; None once
    it is past. ``to_entry_m`` is how far its front is from where its body first overlaps
    the area, ``to_exit_m`` how far its rear is from where its body last does
    (:class:`~leftturn.scenario.geometry.ConflictPoint`'s ``opposing_in_m`` and
    ``opposing_out_m``). It occupies the area from when its front is ``buffer_in_m``
    before the entry until its rear is ``buffer_out_m`` past the exit (interpretation.md,
    eqs. 8-11), at constant speed, or as :class:`QueueStart` says for a standing one;
    while the queue is held, one that can stop for its red (:func:`stops_for_red`, with
    ``line_to_entry_m`` from its stop line to the entry) waits: a standing one pulls away
    only after the hold, a moving one enters no earlier than :func:`held_entry_s` says;
    both stay in the way until seen moving on. One seen speeding up (``accel_mps2`` > 0)
    enters as early as going on at that rate up to ``top_speed_mps`` brings it (a car
    pulling away from a signal upstream); one seen slowing down leaves as late as going on
    slowing at that rate brings it, never if it would stop first (a car slowing for a
    lower speed inside a joined junction). Each enters no later, and leaves no sooner,
    than at constant speed."""
    v = max(speed_mps, 0.1)
    leave = (to_exit_m + length_m + buffer_out_m) / v
    if leave <= 0.0:
        return None
    enter = max((to_entry_m - buffer_in_m) / v, 0.0)
    if accel_mps2 > 0.0:
        enter = time_to_travel_s(to_entry_m - buffer_in_m, speed_mps, accel_mps2, top_speed_mps)
    elif accel_mps2 < 0.0:
        leave = time_to_brake_through_s(to_exit_m + length_m + buffer_out_m, speed_mps, -accel_mps2)
    if queue is not None and speed_mps < queue.speed_mps:
        stopping = line_to_entry_m is not None and stops_for_red(
            queue, to_entry_m - line_to_entry_m, speed_mps
        )
        enter = waiting_entry_s(queue, to_entry_m - buffer_in_m, speed_mps, stopping)
        leave = math.inf
    elif queue is not None and queue.holds_moving and line_to_entry_m is not None:
        late = held_entry_s(
            queue,
            to_entry_m - line_to_entry_m,
            line_to_entry_m - buffer_in_m,
            speed_mps,
        )
        if late is not None and late > enter:
            enter, leave = late, math.inf
    return enter, leave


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
    best = math.inf
    entry = {c.opposing_lane: c.opposing_in_m for c in junction.conflicts}
    exit_ = {c.opposing_lane: c.opposing_out_m for c in junction.conflicts}
    length = junction.vehicle_length_m
    queue_speed = queue.speed_mps if queue is not None else -math.inf
    held = queue is not None and queue.holds_moving
    # A base AV asks every step about every vehicle it sees: occupation_window's entry
    # written out, the same arithmetic in the same order (tests/test_gaps.py, to the bit).
    for lane, to_stop_line_m, speed_mps, accel_mps2 in approaches:
        to_entry = to_stop_line_m + entry[lane]
        v = max(speed_mps, 0.1)
        if (to_stop_line_m + exit_[lane] + length + buffer_out_m) / v <= 0.0:
            continue  # already past the area
        enter = max((to_entry - buffer_in_m) / v, 0.0)
        if accel_mps2 > 0.0:
            enter = time_to_travel_s(to_entry - buffer_in_m, speed_mps, accel_mps2, top_speed_mps)
        if speed_mps < queue_speed:
            stopping = held and stops_for_red(queue, to_stop_line_m, speed_mps)  # type: ignore[arg-type]
            enter = waiting_entry_s(queue, to_entry - buffer_in_m, speed_mps, stopping)  # type: ignore[arg-type]
        elif held:
            late = held_entry_s(queue, to_stop_line_m, entry[lane] - buffer_in_m, speed_mps)  # type: ignore[arg-type]
            if late is not None and late > enter:
                enter = late
        if enter < best:
            best = enter
    return best
