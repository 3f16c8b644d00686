"""Gaps at the conflict areas (Sections III-B and III-C).

An opposing vehicle occupies its lane's conflict area from when its front is ``buffer_in``
before the crossing point until its rear is ``buffer_out`` past it, at constant speed
(interpretation.md). The CAV occupies the same area while its own front is ``buffer_in``
before its crossing point until its rear is ``buffer_out`` past it, on its outflow profile.
A gap is an arrival time at the stop line at which no occupation of the CAV overlaps one of
an opposing vehicle, with ``margin_s`` to spare on both sides.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator

from leftturn.config import SafetySpec, ScenarioSpec, SensorSpec
from leftturn.planning.conflicts import (
    EXACT,
    CarFollowing,
    Interval,
    QueueStart,
    Uncertainty,
    bisect_up,
    lane_windows,
    occupation_window,
    slowed_exits_s,
    stops_for_red,
    time_to_travel_s,
)
from leftturn.scenario.geometry import JunctionMap
from leftturn.state import PROTECTED, is_green


def queue_under(queue: QueueStart | None, state: str, time_to_change_s: float, foes: Iterable = ()):
    """The queue prediction under this step's signals: with a protected green (``G``) of
    its own, opposing traffic faces red until the change; with the opposing movements'
    own signal states and timing (``foes``: anything with ``state`` and
    ``time_to_change_s``, the roadside unit's SPaT), they face red at least until the
    first of them changes (:func:`red_hold_s`). A standing vehicle then pulls away only
    after that, and one that can still stop for its red waits for it."""
    if queue is None:
        return queue
    foes = tuple(foes)
    # A green arrow is protected only if no opposing movement shows green with it (a
    # network may give a left turn the signal index of its through movement: its "G"
    # then runs beside the opposing green; read as protected, 8 of 12 sampled episodes
    # on such an Ingolstadt junction broke the envelope, 7 of them in a collision).
    arrow = state in PROTECTED and not any(is_green(f.state) for f in foes)
    hold = time_to_change_s if arrow else 0.0
    hold = max(hold, red_hold_s(foes))
    return queue.held(hold) if hold > 0.0 else queue


def red_hold_s(foes: Iterable) -> float:
    """How long every one of ``foes`` (signal states with ``state``, ``time_to_change_s``
    and ``state_left_s``) still shows red, at least, s: 0 if one does not (or there are
    none). The SPaT's end of the red itself where it says (``state_left_s``: the next
    phases may be red again); the next phase change where it does not (the cautious
    reading). Red-yellow holds until its own change (a red-yellow after the red is not
    counted into the red's end: the hold ends when the red does, the cautious side)."""
    hold = math.inf
    seen = False
    for f in foes:
        seen = True
        if f.state not in "ru":
            return 0.0
        left = getattr(f, "state_left_s", math.nan) if f.state == "r" else math.nan
        hold = min(hold, f.time_to_change_s if math.isnan(left) else left)
    return hold if seen else 0.0


def opposing_top_speed_mps(spec: ScenarioSpec, junction: JunctionMap) -> float:
    """The fastest an opposing driver goes: the speed limit times the largest speed
    factor the demand draws, m/s. The limit is the fastest of the major road's and the
    opposing road's as far upstream as the study reads it (on Bad Hersfeld an opposing
    car came at 22 m/s off a faster road upstream, unseen beyond the roadside unit's
    coverage, where one at the approach's 15 m/s was assumed: 0.38 s of PET)."""
    limit = junction.major_speed_mps
    for other in (junction.opposing_speed_mps, junction.opposing_road_speed_mps):
        if not math.isnan(other):
            limit = max(limit, other)
    return limit * spec.demand.speed_factor_max


def following_step_s(spec: ScenarioSpec, junction: JunctionMap) -> float | None:
    """The least time between two opposing vehicles of one lane leaving a conflict area,
    s: the drivers' time gap (``safety.follow_headway_s``) plus the time a vehicle's length
    and minimum gap take at the top opposing speed. None: no bound (time gap 0)."""
    if spec.safety.follow_headway_s <= 0.0:
        return None
    v = spec.vehicle
    return spec.safety.follow_headway_s + (v.length_m + v.min_gap_m) / opposing_top_speed_mps(
        spec, junction
    )


def opposing_following(spec: ScenarioSpec) -> CarFollowing | None:
    """How the scenario's opposing drivers follow the one ahead (None: not predicted,
    ``safety.opposing_follows`` off): SUMO's Krauss driver of their type, at the vehicle's
    comfort deceleration and SUMO's 1 s reaction."""
    if not spec.safety.opposing_follows:
        return None
    v = spec.vehicle
    return CarFollowing(v.comfort_decel_mps2, 1.0, v.min_gap_m, v.length_m)


def queue_start(spec: ScenarioSpec, junction: JunctionMap) -> QueueStart | None:
    """How the scenario predicts standing opposing vehicles (None: at constant speed)."""
    if spec.safety.queue_speed_mps <= 0.0:
        return None
    return QueueStart(
        spec.safety.queue_speed_mps,
        spec.vehicle.max_accel_mps2,
        opposing_top_speed_mps(spec, junction),
        stop_decel_mps2=spec.safety.red_stop_decel_mps2,
    )


def camera_uncertainty(
    safety: SafetySpec, sensors: SensorSpec, camera_std: tuple[float, float] | None = None
) -> Uncertainty:
    """How far a front-camera prediction may be off: ``camera_std`` (distance, speed error
    after the tracker) or the raw sensor spec, times the envelope's sigmas, plus the
    drivers' speed change."""
    pos, speed = camera_std or (
        sensors.front_camera_distance_std_m,
        sensors.front_camera_speed_std_mps,
    )
    return Uncertainty(
        position_std_m=pos,
        speed_std_mps=speed,
        sigmas=safety.noise_sigmas,
        drift_mps2=safety.opposing_speed_change_mps2,
        # One frame's error, not the settled track's: the track of a braking car lags.
        line_band_m=safety.noise_sigmas * sensors.front_camera_distance_std_m,
    )


def predicted_occupations(
    vehicles: Iterable[tuple[int, float, float, float]],
    t_ref_s: float,
    junction: JunctionMap,
    buffer_in_m: float,
    buffer_out_m: float,
    coverage_m: float | None = None,
    max_speed_mps: float | None = None,
    uncertainty: Uncertainty = EXACT,
    queue: QueueStart | None = None,
    follow_step_s: float | None = None,
    follow: CarFollowing | None = None,
) -> dict[int, list[Interval]]:
    """Absolute occupation intervals of each opposing lane's conflict area.

    ``vehicles`` are (lane, distance of the front to the opposing stop line, speed,
    acceleration: :func:`~leftturn.planning.conflicts.sightings`) seen at ``t_ref_s``; one
    speeding up goes on at its rate up to ``max_speed_mps`` (without it, with no bound;
    :func:`~leftturn.planning.conflicts.occupation_window`). With ``coverage_m`` and
    ``max_speed_mps`` an unseen vehicle just beyond the coverage is assumed at the top
    speed: the area is occupied from then on, so no gap is promised beyond what the
    observer can see. Each interval is widened on both sides
    by ``uncertainty`` over the time from the observation to that side; a standing
    vehicle is predicted by ``queue`` (:func:`occupation_window`). A vehicle predicted to
    wait (standing, or held before its red) is not widened: ``queue`` predicts it from an
    observation moved by :meth:`Uncertainty.observation_error` (nearer, faster), and one
    held at its line enters no earlier than the widened constant-speed prediction.

    With ``follow_step_s`` (s), no vehicle passes the one ahead of it in its lane: its
    rear leaves the area no sooner than that after that one's (:func:`no_overtaking`,
    :func:`following_step_s`).

    With ``follow``, a driver closing on a slower one ahead in its lane slows to the safe
    following speed behind it: its occupation ends as late as that makes it, if later
    (:func:`~leftturn.planning.conflicts.slowed_exits_s`; it may still come as early as
    it alone would).
    """
    out: dict[int, list[Interval]] = {c.opposing_lane: [] for c in junction.conflicts}
    if follow is not None:
        vehicles = list(vehicles)
        late = _slowed_ends(vehicles, junction, buffer_out_m, follow)
    # Where each prediction starts from, by area (for no_overtaking; kept only for it).
    track = follow_step_s is not None
    where: dict[int, list[float]] = {c.opposing_lane: [] for c in junction.conflicts}
    entry = {c.opposing_lane: c.opposing_in_m for c in junction.conflicts}
    for tc in junction.turner_conflicts:  # a turn's area: by its key (lane_windows)
        out[tc.key], where[tc.key], entry[tc.key] = [], [], tc.opposing_in_m
    held = queue is not None and queue.holds_moving
    top = max_speed_mps if max_speed_mps is not None else math.inf
    seen = lane_windows(
        vehicles, junction, buffer_in_m, buffer_out_m, queue, top, uncertainty, t_ref_s
    )
    for lane, to_stop_line_m, w in seen:
        if follow is not None:
            # (Keyed by the through areas' lanes: a turn's area is never slowed here.)
            end = late.get((lane, to_stop_line_m))
            if end is not None and t_ref_s + end > w.end_s:
                w = Interval(w.start_s, t_ref_s + end)
        out[lane].append(w)
        if track:
            where[lane].append(to_stop_line_m)
    if coverage_m is not None and max_speed_mps is not None:
        # One that can still stop for a held red (it comes at the top speed from where it
        # is first seen) crosses its line at the end of the hold, at the earliest.
        unseen_waits = held and stops_for_red(queue, coverage_m, max_speed_mps)  # type: ignore[arg-type]
        for lane, s_o in entry.items():
            t_unseen = (coverage_m + s_o - buffer_in_m) / max_speed_mps
            if unseen_waits:
                t_unseen = max(t_unseen, queue.not_before_s + (s_o - buffer_in_m) / max_speed_mps)  # type: ignore[union-attr]
            out[lane].append(Interval(t_ref_s + t_unseen, math.inf))
            if track:
                where[lane].append(coverage_m)
    if track:
        for lane, ivs in out.items():
            out[lane] = no_overtaking(where[lane], ivs, follow_step_s)  # type: ignore[arg-type]
    for ivs in out.values():
        ivs.sort()  # by start (then end): tuples
    return out


def _slowed_ends(
    vehicles: list[tuple[int, float, float, float]],
    junction: JunctionMap,
    buffer_out_m: float,
    follow: CarFollowing,
) -> dict[tuple[int, float], float]:
    """When each opposing vehicle that must slow behind the one ahead leaves its lane's
    area, s from the observation, by (lane, distance to its stop line)."""
    exit_ = {c.opposing_lane: c.opposing_out_m for c in junction.conflicts}
    by_lane: dict[int, list[tuple[float, float]]] = {}
    for lane, to_stop, speed, _ in vehicles:
        if lane in exit_:
            by_lane.setdefault(lane, []).append((to_stop, speed))
    out: dict[tuple[int, float], float] = {}
    for lane, these in by_lane.items():
        if len(these) < 2:
            continue
        for k, t in slowed_exits_s(these, exit_[lane] + buffer_out_m, follow).items():
            out[(lane, these[k][0])] = t
    return out


def no_overtaking(
    to_stop_line_m: list[float], intervals: list[Interval], step_s: float
) -> list[Interval]:
    """One lane's occupations (``intervals``, of vehicles ``to_stop_line_m`` from their
    stop line), each ending no sooner than ``step_s`` after the end of every one of a
    vehicle ahead of it: a driver keeps to its lane and does not pass the one ahead.

    Each prediction on its own is of a vehicle alone on its road; a fast one closing on a
    slower one ahead (a queue pulling away, traffic inserted behind it) leaves later than
    that, and only the end moves (it may still come as early as it alone would). Reports
    less than a metre apart (one vehicle reported two ways) do not bound each other.
    """
    order = sorted(range(len(intervals)), key=lambda k: to_stop_line_m[k])
    out = list(intervals)
    bound = ahead_end = -math.inf
    group_m = -math.inf
    for k in order:
        if to_stop_line_m[k] > group_m + 1.0:
            # Every vehicle so far is ahead of this one.
            bound, group_m = max(bound, ahead_end + step_s), to_stop_line_m[k]
        start, end = out[k]
        if bound > end:
            out[k] = Interval(start, bound)
        ahead_end = max(ahead_end, out[k].end_s)
    return out


def keep_promises(
    vehicles: Iterable[tuple[int, float, float, float]],
    t_ref_s: float,
    promises: Iterable,
    junction: JunctionMap,
    buffer_in_m: float,
    slowest_mps: float,
    match_m: float = 3.0,
) -> list[tuple[int, float, float, float]]:
    """``vehicles`` (lane, distance to the stop line m, speed m/s, acceleration m/s^2,
    seen at ``t_ref_s``)
    with each one that promised over V2V not to enter its area before a time
    (:class:`~leftturn.sensing.v2v.YieldPromise`) replaced by a vehicle at ``slowest_mps``
    placed to enter just then: its occupation starts when promised and, at the slowest
    speed it may drive while it keeps the promise, lasts as long as it can. A
    promise is matched to the nearest vehicle in its lane within ``match_m`` of where the
    promiser was at ``t_ref_s``; a promise never brings a vehicle earlier."""
    out = list(vehicles)
    entry = {c.opposing_lane: c.opposing_in_m for c in junction.conflicts}
    exit_ = {c.opposing_lane: c.opposing_out_m for c in junction.conflicts}
    length = junction.vehicle_length_m
    taken: set[int] = set()
    for p in promises:
        if p.lane not in entry:
            continue
        expected = p.to_stop_line_m + p.speed_mps * (p.sent_s - t_ref_s)
        best, best_k = match_m, None
        for k, (lane, to_stop, _, _) in enumerate(out):
            if lane == p.lane and k not in taken and abs(to_stop - expected) <= best:
                best, best_k = abs(to_stop - expected), k
        if best_k is None:
            continue
        lane, to_stop, speed, _ = out[best_k]
        taken.add(best_k)
        # When it would enter at constant speed (a promiser has not entered yet).
        predicted = occupation_window(
            to_stop, speed, 0.0, entry[lane], exit_[lane], length, buffer_in_m, buffer_in_m
        )
        if predicted is not None and p.not_before_s - t_ref_s > predicted.start_s:
            # The vehicle at the slowest speed that enters just when it promised: entry
            # no earlier, and the longest stay it may have.
            at = (p.not_before_s - t_ref_s) * slowest_mps - entry[lane] + buffer_in_m
            out[best_k] = (lane, at, slowest_mps, 0.0)
    return out


def first_time_at_s(
    position_m: Callable[[float], float], target_m: float, t_end_s: float = 60.0
) -> float:
    """The first time in [0, ``t_end_s``] at which a non-decreasing ``position_m(t)``
    reaches ``target_m``, s (infinite if it does not)."""
    if position_m(0.0) >= target_m:
        return 0.0
    if position_m(t_end_s) < target_m:
        return math.inf
    # The position never decreases, and 48 halvings of the horizon leave well under a
    # microsecond.
    return bisect_up(position_m, target_m, t_end_s)


def occupation_offsets(
    position_m: Callable[[float], float],
    junction: JunctionMap,
    buffer_in_m: float,
    buffer_out_m: float,
    t_end_s: float = 60.0,
    reach: Callable[[float], float] | None = None,
) -> dict[int, Interval]:
    """When the CAV occupies each conflict area, relative to crossing its stop line, s.

    ``position_m(t)`` is the distance driven past the stop line ``t`` seconds after
    crossing it (non-decreasing). ``reach``: a faster ``target -> first_time_at_s(
    position_m, target, t_end_s)`` with the very same results (a jerk profile's
    :meth:`~leftturn.planning.profiles.JerkProfile.reach_fn`).
    """
    length = junction.vehicle_length_m

    def bisected(target_m: float) -> float:
        return first_time_at_s(position_m, target_m, t_end_s)

    first_time = reach or bisected

    return {
        key: Interval(
            first_time(leader_in - buffer_in_m),
            first_time(leader_out + buffer_out_m + length),
        )
        for key, leader_in, leader_out in own_areas(junction)
    }


def own_areas(junction: JunctionMap) -> list[tuple[int, float, float]]:
    """(key, leader in m, leader out m) of every area the leader's turn occupies: each
    opposing lane's conflict area (keyed by the lane) and each crosswalk it drives over
    (keyed by :attr:`~leftturn.scenario.geometry.CrosswalkArea.key`, negative)."""
    out = [(c.opposing_lane, c.leader_in_m, c.leader_out_m) for c in junction.conflicts]
    out += [(c.key, c.leader_in_m, c.leader_out_m) for c in junction.turner_conflicts]
    out += [(c.key, c.leader_in_m, c.leader_out_m) for c in junction.crosswalks]
    return out


def _forbidden(
    occupations: dict[int, list[Interval]],
    offsets: dict[int, Interval],
    margin_s: float,
    blocked: tuple[Interval, ...],
) -> Iterator[Interval]:
    yield from blocked
    for lane, (own_start, own_end) in offsets.items():
        for s, e in occupations.get(lane, ()):
            yield Interval(s - own_end - margin_s, e - own_start + margin_s)


def forbidden_arrivals(
    occupations: dict[int, list[Interval]],
    offsets: dict[int, Interval],
    margin_s: float,
    blocked: tuple[Interval, ...] = (),
) -> list[Interval]:
    """Stop-line arrival times at which some own occupation meets an opposing one, plus
    ``blocked`` ones (the signal's red, :func:`signal_blocks`), sorted by start."""
    return sorted(_forbidden(occupations, offsets, margin_s, blocked))


def earliest_gap_s(
    occupations: dict[int, list[Interval]],
    offsets: dict[int, Interval],
    earliest_s: float,
    latest_s: float,
    margin_s: float,
    blocked: tuple[Interval, ...] = (),
) -> float | None:
    """The first stop-line arrival time in [earliest_s, latest_s] that is a gap, or None."""
    t = first_outside_s(forbidden_arrivals(occupations, offsets, margin_s, blocked), earliest_s)
    return t if t <= latest_s else None


def first_outside_s(intervals: Iterable[Interval], t_s: float) -> float:
    """The first time from ``t_s`` on outside every one of ``intervals`` (sorted by start),
    s; infinite if none. A time exactly at an end is moved past it too: at the boundary an
    own and an opposing occupation touch, and recomputed in another order they overlap."""
    for start, end in intervals:
        if end < t_s:
            continue
        if start > t_s:
            break
        t_s = end + 1e-6  # just past the boundary, whatever the rounding
    return t_s


def is_gap(
    occupations: dict[int, list[Interval]],
    offsets: dict[int, Interval],
    arrival_s: float,
    margin_s: float,
    blocked: tuple[Interval, ...] = (),
) -> bool:
    """Is a stop-line arrival at ``arrival_s`` outside every :func:`forbidden_arrivals`?
    (They need no sorting for that.)"""
    return not any(
        start <= arrival_s < end
        for start, end in _forbidden(occupations, offsets, margin_s, blocked)
    )


def signal_blocks(
    state: str,
    time_to_change_s: float,
    next_state: str,
    t_s: float,
    promised: bool = True,
    unsure_slack_s: float = 0.0,
    green_ends_s: float = math.nan,
):
    """Stop-line arrival times the signal forbids, as far as its phase timing says: from
    now until the change while it is not green, from the change on if it turns to not
    green, or from the end of the greens that follow (``green_ends_s`` from now: a
    permissive green into a protected arrow ends with the arrow) if it turns to another
    green; a red turning green blocks from the end of that green too. Yellow counts as
    not green: no plan enters on it. A red's end that is only the earliest an actuated
    phase may end (``promised`` False) blocks ``unsure_slack_s`` longer: an arrival then
    leaves room to stop at the line should the red run on."""
    change = t_s + time_to_change_s
    # Where the greens end, if the program says (the current green's, or the coming one's).
    after = (Interval(t_s + green_ends_s, math.inf),) if math.isfinite(green_ends_s) else ()
    if is_green(state):
        if not is_green(next_state):
            return (Interval(change, math.inf),)
        return after  # green into green: blocked from where the greens end
    if is_green(next_state) and time_to_change_s > 0.0:
        red = Interval(-math.inf, change if promised else change + unsure_slack_s)
        return (red, *after)
    # Red with no end ahead (an actuated phase past its minimum, waiting for a call: the
    # SPaT's change is "now" at every step) or turning to red again: no arrival until it
    # shows green (a Hamburg CAV rolled off its line on such a red, taking the change at
    # "now" for the end of it, and crossed it 1.4 s later on red).
    return (Interval(-math.inf, math.inf),)


def hold_point_m(
    junction: JunctionMap, buffer_in_m: float, stop_margin_m: float, people: bool = True
) -> float:
    """Where a turner waiting inside the junction stops, its front this far past its stop
    line: short of the first conflict area by ``buffer_in_m`` (its own position error
    included) and ``stop_margin_m``, and never on a crosswalk; 0 where there is no room,
    m. With ``people`` (a scenario with people on foot) it stops short of the first
    crosswalk it drives over too: the way in to wait is not checked for people, and one
    that waited on the approach arm's crosswalk into the next phase stood in the way of
    everyone walking on its green (with ``crosswalks = "all"`` under a fixed program the
    CAV met 83 people so). Without people a crosswalk at its stop line (an OSM junction's)
    is driven over to wait beyond it."""
    areas = (
        own_areas(junction)
        if people
        else [(c.opposing_lane, c.leader_in_m, c.leader_out_m) for c in junction.conflicts]
    )
    hold = min(leader_in for _, leader_in, _ in areas) - buffer_in_m - stop_margin_m
    # Its front off every crosswalk its body would stand on, moving back past each.
    for c in sorted(junction.crosswalks, key=lambda c: -c.leader_in_m):
        if c.leader_in_m - buffer_in_m <= hold <= c.leader_out_m + buffer_in_m:
            hold = c.leader_in_m - buffer_in_m - stop_margin_m
    return max(hold, 0.0)


def kinematic_offsets(
    junction: JunctionMap,
    v_line_mps: float,
    accel_mps2: float,
    v_top_mps: float,
    buffer_in_m: float,
    buffer_out_m: float,
    past_m: float = 0.0,
) -> dict[int, Interval]:
    """Like :func:`occupation_offsets`, for a vehicle that crosses its stop line at
    ``v_line_mps`` and then speeds up at ``accel_mps2`` to ``v_top_mps`` (closed form).
    ``past_m``: it is that far past its stop line already (waiting inside the junction),
    and the times count from there."""
    length = junction.vehicle_length_m

    def to(target_m: float) -> float:
        # x - 0.0 is x, and a distance at or below 0 takes no time: past_m 0 is the
        # stop-line crossing to the bit.
        return time_to_travel_s(target_m - past_m, v_line_mps, accel_mps2, v_top_mps)

    return {
        key: Interval(to(leader_in - buffer_in_m), to(leader_out + buffer_out_m + length))
        for key, leader_in, leader_out in own_areas(junction)
    }
