"""Opposing drivers follow the one ahead (``safety.opposing_follows``): a driver closing on
a slower one slows to Krauss's safe speed behind it, and its occupation of the area ends
later than its own constant speed says. Known answers, properties, and SUMO's own drivers
against the prediction on the Table I network."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.config import ScenarioSpec
from leftturn.planning.conflicts import CarFollowing, slowed_exits_s
from leftturn.planning.gaps import opposing_following, predicted_occupations

L, GAP, B, TAU = 4.8, 2.5, 1.5, 1.0
FOLLOW = CarFollowing(B, TAU, GAP, L)


def alone_s(to_stop: float, v: float, leave_m: float) -> float:
    return (leave_m + L + to_stop) / v


def test_the_safe_speed_is_krauss_s() -> None:
    # -tau b + sqrt((tau b)^2 + v_l^2 + 2 b (g - min_gap)): 10 m/s ahead, 22.5 m gap.
    assert FOLLOW.safe_mps(22.5, 10.0) == pytest.approx(-1.5 + math.sqrt(2.25 + 100.0 + 60.0))
    assert FOLLOW.safe_mps(1.0, 0.0) == 0.0


def test_a_driver_that_catches_up_settles_at_krauss_s_spacing() -> None:
    """A known answer: 14 m/s closing on 10 m/s ahead, leaving 400 m on. Behind a steady
    leader Krauss's speed equals the leader's at a gap of ``min_gap + v tau``, so it leaves
    (L + min_gap) / v + tau after the leader does."""
    leave = 400.0
    cars = [(0.0, 10.0), (60.0, 14.0)]
    out = slowed_exits_s(cars, leave, FOLLOW)
    assert set(out) == {1}
    leader_leaves = alone_s(0.0, 10.0, leave)
    assert out[1] == pytest.approx(leader_leaves + (L + GAP) / 10.0 + TAU, abs=0.15)
    assert out[1] > alone_s(60.0, 14.0, leave)


@pytest.mark.parametrize(
    ("gap_m", "speed_mps", "lead_mps", "to_go_m"),
    [(30.0, 14.0, 10.0, 120.0), (8.0, 12.0, 4.0, 40.0), (60.0, 16.0, 2.5, 300.0)],
)
def test_the_closing_drivers_time_is_the_continuous_approach_s(
    gap_m, speed_mps, lead_mps, to_go_m
) -> None:
    """The closed form (solved by Newton's method) against the motion it describes, stepped
    at 1 ms: never faster than its start, never above the safe speed behind a leader at
    ``lead_mps``."""
    dt, x, gap, t, v = 1e-3, 0.0, gap_m, 0.0, speed_mps
    while x < to_go_m:
        v = min(v, FOLLOW.safe_mps(gap, lead_mps))
        x += v * dt
        gap += (lead_mps - v) * dt
        t += dt
    assert FOLLOW.closing_exit_s(gap_m, speed_mps, lead_mps, to_go_m) == pytest.approx(t, abs=0.02)


def test_no_slowing_with_room_or_behind_a_faster_one() -> None:
    leave = 20.0
    # 200 m behind: it leaves the area long before it could catch up.
    assert slowed_exits_s([(0.0, 10.0), (200.0, 14.0)], leave, FOLLOW) == {}
    # Slower than the one ahead, at a safe gap.
    assert slowed_exits_s([(0.0, 12.0), (30.0, 10.0)], leave, FOLLOW) == {}
    # One ahead standing or crawling is the queue rule's, not this one's.
    assert slowed_exits_s([(0.0, 0.5), (30.0, 10.0)], leave, FOLLOW) == {}


cars = st.lists(st.tuples(st.floats(-5.0, 150.0), st.floats(2.0, 16.0)), min_size=2, max_size=6)


@settings(max_examples=150, deadline=None)
@given(cars=cars, leave=st.floats(5.0, 40.0))
def test_a_slowed_driver_never_leaves_before_it_would_alone_nor_before_the_one_ahead(
    cars, leave
) -> None:
    spaced = sorted(cars)
    # Reported bodies never overlap: at least a car length apart.
    lane = [spaced[0]]
    for d, v in spaced[1:]:
        lane.append((max(d, lane[-1][0] + L + 0.5), v))
    out = slowed_exits_s(lane, leave, FOLLOW)
    leaves = [out.get(k, max(alone_s(d, v, leave), 0.0)) for k, (d, v) in enumerate(lane)]
    for k, t in out.items():
        d, v = lane[k]
        assert t > alone_s(d, v, leave) - 1e-9
    for k in range(1, len(lane)):
        if lane[k][0] > leave:  # still to come to the area
            assert leaves[k] >= leaves[k - 1] - 1e-6


def test_only_the_end_of_a_closing_driver_s_window_moves(hand_junction) -> None:
    """In the occupations: the follower's window ends later (it may still come as early
    as alone), the leader's is unchanged, and without it the windows are the old ones."""
    c = hand_junction.conflicts[0]
    lane = c.opposing_lane
    seen = [(lane, 20.0, 10.0, 0.0), (lane, 45.0, 14.0, 0.0)]
    before = predicted_occupations(seen, 0.0, hand_junction, 1.0, 0.6)
    after = predicted_occupations(seen, 0.0, hand_junction, 1.0, 0.6, follow=FOLLOW)
    b, a = sorted(before[lane]), sorted(after[lane])
    assert a[0] == b[0]
    assert a[1].start_s == b[1].start_s and a[1].end_s > b[1].end_s


def test_it_is_on_by_default_and_can_be_turned_off() -> None:
    spec = ScenarioSpec()
    f = opposing_following(spec)
    assert f is not None and f.decel_mps2 == spec.vehicle.comfort_decel_mps2
    off = spec.model_copy(
        update={"safety": spec.safety.model_copy(update={"opposing_follows": False})}
    )
    assert opposing_following(off) is None


@pytest.mark.sumo
def test_sumo_s_drivers_leave_no_later_than_the_prediction_says(junction, network_dir) -> None:
    """The truth: SUMO's own opposing drivers at 1000 veh/h/lane on the Table I network
    (SUMO drives the leader too). Seen every second, each driver the prediction says must
    slow behind the one ahead leaves its conflict area no later than predicted; and some
    of them leave later than their own constant speed says (what the prediction is for)."""
    from leftturn.experiment.episode import run_episode

    base = ScenarioSpec()
    spec = base.model_copy(
        update={"demand": base.demand.model_copy(update={"opposing_volume_vphpl": 1000.0})}
    )
    res = run_episode(spec, strategy="sumo", seed=41, network_dir=network_dir)
    follow = opposing_following(spec)
    opp = res.opposing
    placed = [
        (r.time_s, r.vid, *p, r.speed_mps)
        for r in opp.itertuples()
        if (p := junction.opposing_to_stop_line(r.edge, int(r.lane), r.lane_pos_m)) is not None
    ]
    leave = {c.opposing_lane: c.opposing_out_m for c in junction.conflicts}
    left_at: dict[str, float] = {}
    for t, vid, lane, to_stop, _ in sorted(placed):
        if lane in leave and vid not in left_at and -to_stop - L >= leave[lane]:
            left_at[vid] = t
    by_time: dict[float, list] = {}
    for row in placed:
        by_time.setdefault(round(row[0], 1), []).append(row)
    checked = missed_by_constant_speed = 0
    for t in sorted(by_time):
        if abs(t - round(t)) > 1e-6:
            continue
        for lane in leave:
            here = [r for r in by_time[t] if r[2] == lane]
            out = slowed_exits_s([(r[3], r[4]) for r in here], leave[lane], follow)
            for k, exit_s in out.items():
                vid = here[k][1]
                if vid not in left_at:
                    continue
                checked += 1
                assert left_at[vid] <= t + exit_s + 0.2, (t, vid, left_at[vid], t + exit_s)
                if left_at[vid] > t + alone_s(here[k][3], here[k][4], leave[lane]) + 0.2:
                    missed_by_constant_speed += 1
    assert checked >= 20
    assert missed_by_constant_speed >= 5
