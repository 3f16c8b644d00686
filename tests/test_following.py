"""Two CAVs in a row through one gap (traffic): the safe following check, known answers,
and the CAV behind a committed CAV on the hand-built junction (pure logic, no SUMO)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leftturn.config import ScenarioSpec
from leftturn.control.situation_aware import CAVObservation, Mode, SituationAwareCAV
from leftturn.planning.following import (
    CAV_REACTION_S,
    ahead_at,
    keeps_behind,
    safe_following_mps,
)
from leftturn.sensing.sensors import EgoReading, FrontReading
from leftturn.sensing.v2i import V2IMessage
from leftturn.sensing.v2v import CourseAhead

LENGTH, MIN_GAP, DECEL, DT = 5.0, 2.5, 1.5, 0.1


def steady(t0: float, pos0: float, speed: float, n: int = 100) -> CourseAhead:
    ts = t0 + DT * np.arange(n)
    return CourseAhead(t0, (), tuple(ts), tuple(pos0 + speed * (ts - t0)), (speed,) * n)


def check(course: CourseAhead, pos0: float, speed: float, t1: float, slack: float = 0.0):
    return keeps_behind(
        lambda t: pos0 + speed * (t - course.t_s[0]),
        lambda t: speed,
        course.t_s[0],
        t1,
        course,
        LENGTH,
        MIN_GAP,
        DECEL,
        CAV_REACTION_S,
        DT,
        slack,
    )


def test_the_course_ahead_is_interpolated_and_goes_on_at_its_last_speed() -> None:
    c = steady(10.0, -3.0, 4.0, n=11)  # samples over [10, 11] s
    p, v = ahead_at(c, np.array([10.05, 11.0, 13.0]))
    assert p == pytest.approx([-2.8, 1.0, 9.0])
    assert v == pytest.approx([4.0, 4.0, 4.0])


def test_following_at_the_same_speed_keeps_behind_only_with_the_safe_gap() -> None:
    """At 10 m/s behind 10 m/s Krauss's safe speed is above 10 m/s once the gap less the
    minimum gap exceeds the 10 m of the reaction time: 5 m body + 2.5 m + 10 m + margin."""
    ahead = steady(0.0, 0.0, 10.0)
    far = -(LENGTH + MIN_GAP + 10.0 + 1.0)
    near = -(LENGTH + MIN_GAP + 10.0 - 1.0)
    assert check(ahead, far, 10.0, 5.0)
    assert not check(ahead, near, 10.0, 5.0)
    # The slack counts against it.
    assert not check(ahead, far, 10.0, 5.0, slack=2.0)
    # Overlapping bodies never pass.
    assert not check(ahead, -LENGTH + 0.5, 0.0, 1.0)
    assert safe_following_mps(10.0, 10.0, 18.5, DECEL, CAV_REACTION_S, MIN_GAP) > 10.0


def test_closing_in_on_a_slower_course_fails_before_it_touches() -> None:
    """12 m/s, 100 m behind 3 m/s: the bodies would touch after 10.6 s; the safe speed
    (3 + (g - 3) / 6 m/s at 1.5 m/s^2 and 1 s) drops below 12 m/s once the gap less the
    minimum gap is under 57 m, about 3.9 s on."""
    ahead = steady(0.0, 0.0, 3.0, n=200)
    assert check(ahead, -100.0, 12.0, 3.5)
    assert not check(ahead, -100.0, 12.0, 4.5)


def test_nothing_to_check_over_an_empty_horizon() -> None:
    # 0.1 m behind a standing car at 5 m/s: fails over any horizon, holds over none.
    assert check(steady(0.0, 0.0, 0.0), -LENGTH - 0.1, 5.0, 0.0)
    assert not check(steady(0.0, 0.0, 0.0), -LENGTH - 0.1, 5.0, 0.5)


# -- the controller -----------------------------------------------------------------------
def _obs(t: float, pos: float, v: float, ahead: CourseAhead | None) -> CAVObservation:
    return CAVObservation(
        ego=EgoReading(t, pos, 0.0, 0.0, v, 0.0),
        rear=None,
        front=FrontReading(t, ()),
        v2i=V2IMessage(t, ()),
        dt_s=DT,
        ahead=ahead,
    )


def test_a_cav_behind_a_committed_cav_follows_it_through_and_keeps_the_margin(
    hand_junction,
) -> None:
    """A mechanism: the CAV ahead pulls away from its stop line into an empty junction;
    the one behind, queued at the minimum gap, is told its course. It pulls away before
    the first has left the areas (through the same gap), never above the safe following
    speed behind it, its body never on the first's, and its occupation of every conflict
    area begins at least the PET margin after the first's ended. Until it pulls away its
    command is cut to the safe following speed, as the traffic loop cuts it."""
    spec = ScenarioSpec()
    line = hand_junction.stop_line_route_m
    a = SituationAwareCAV.from_scenario(spec, hand_junction)
    b = SituationAwareCAV.from_scenario(spec, hand_junction)
    t, pa, va = 100.0, line - 0.3, 0.0
    pb, vb = pa - LENGTH - spec.vehicle.min_gap_m, 0.0
    trace = []
    for _ in range(400):
        ca = a.act(_obs(t, pa, va, None))
        course = a.course_for_behind(t)
        cb = b.act(_obs(t, pb, vb, course))
        cap = safe_following_mps(
            vb, va, pa - LENGTH - pb, spec.vehicle.comfort_decel_mps2, CAV_REACTION_S, MIN_GAP
        )
        if b.committed:
            assert cb <= cap + 1e-9, (t, cb, cap)  # committed, it is never cut
        cb = min(cb, max(cap, vb - spec.vehicle.emergency_decel_mps2 * DT))
        if course is not None:
            trace.append((t, pa, va, pb, vb, cb, course))
        pa, va = pa + ca * DT, ca
        pb, vb = pb + cb * DT, cb
        t += DT
        if b.mode is Mode.TURN and pb > line + b.clear_m:
            break
    assert a.committed and b.mode is Mode.TURN
    assert b.tally.followed_through == 1
    first = trace[0][6]  # the first course told: its windows over every area
    windows = {w.lane: w for w in first.windows}
    assert windows
    # It pulled away while the one ahead still occupied an area.
    assert b.course.pull_s is not None
    assert b.course.pull_s < max(w.end_s for w in windows.values())
    for tt, pa_, _, pb_, _, _, _ in trace:
        assert pa_ - LENGTH - pb_ > 0.0, tt
    # Its own occupations, from its outflow, against the first's windows.
    own = b._offsets(b.outflow, b.course.pull_lead_m)
    margin = spec.safety.pet_margin_s
    for lane, iv in own.items():
        if lane in windows and not math.isinf(iv.start_s):
            assert b.course.pull_s + iv.start_s >= windows[lane].end_s + margin - 1e-6


def test_without_a_course_the_cav_behind_waits_at_its_line(hand_junction) -> None:
    """The same queue with no course told (the loop closes its line instead: here it has
    none to close, so it drives up to its line and pulls from there): it never pulls away
    from behind the line."""
    spec = ScenarioSpec()
    line = hand_junction.stop_line_route_m
    b = SituationAwareCAV.from_scenario(spec, hand_junction)
    t, pb, vb = 100.0, line - 0.3 - LENGTH - spec.vehicle.min_gap_m, 0.0
    for _ in range(50):
        cb = b.act(_obs(t, pb, vb, None))
        pb, vb, t = pb + cb * DT, cb, t + DT
    assert b.tally.followed_through == 0
