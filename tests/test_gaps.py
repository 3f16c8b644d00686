"""Conflict-area occupations and gaps: known answers and the no-overlap invariant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from leftturn.config import V2ISpec
from leftturn.planning import plan_outflow
from leftturn.planning.gaps import (
    Interval,
    earliest_gap_s,
    is_gap,
    occupation_offsets,
    predicted_occupations,
)
from leftturn.sensing.v2i import OpposingReport, V2IMessage, V2IReceiver

BUF = (2.7, 1.5)


def test_predicted_occupation_known_answer(hand_junction) -> None:
    c = hand_junction.conflict(1)
    occ = predicted_occupations([(c.opposing_lane, 50.0, 10.0, 0.0)], 100.0, hand_junction, *BUF)
    (iv,) = occ[c.opposing_lane]
    # From its front 2.7 m before the area's entry to its rear 1.5 m past its exit.
    assert iv.start_s == pytest.approx(100.0 + (50.0 + c.opposing_in_m - 2.7) / 10.0)
    assert iv.end_s == pytest.approx(100.0 + (50.0 + c.opposing_out_m + 4.8 + 1.5) / 10.0)
    assert occ[hand_junction.conflict(2).opposing_lane] == []


def test_unseen_traffic_closes_the_horizon(hand_junction) -> None:
    occ = predicted_occupations([], 0.0, hand_junction, *BUF, coverage_m=300.0, max_speed_mps=15.0)
    for c in hand_junction.conflicts:
        (iv,) = occ[c.opposing_lane]
        assert iv.start_s == pytest.approx((300.0 + c.opposing_in_m - 2.7) / 15.0)
        assert iv.end_s == math.inf


def test_offsets_follow_the_outflow(hand_junction) -> None:
    out = plan_outflow(2.5)
    off = occupation_offsets(out.position, hand_junction, *BUF)
    first, second = hand_junction.conflict(1), hand_junction.conflict(2)
    a, b = off[first.opposing_lane], off[second.opposing_lane]
    assert out.position(a.start_s) == pytest.approx(first.leader_in_m - 2.7, abs=1e-4)
    assert out.position(a.end_s) == pytest.approx(first.leader_out_m + 1.5 + 4.8, abs=1e-4)
    assert a.start_s < b.start_s and a.end_s < b.end_s


def test_earliest_gap_known_answer() -> None:
    occ = {0: [Interval(10.0, 12.0)], 1: []}
    off = {0: Interval(1.0, 2.0), 1: Interval(0.5, 1.5)}
    # Arrivals in (10 - 2 - 0.5, 12 - 1 + 0.5) = (7.5, 11.5) meet the opposing car.
    assert earliest_gap_s(occ, off, 0.0, 60.0, 0.5) == 0.0
    assert earliest_gap_s(occ, off, 8.0, 60.0, 0.5) == pytest.approx(11.5, abs=1e-5)
    assert earliest_gap_s(occ, off, 8.0, 11.0, 0.5) is None


intervals = st.lists(
    st.tuples(st.floats(0.0, 60.0), st.floats(0.1, 5.0)).map(lambda p: Interval(p[0], p[0] + p[1])),
    max_size=12,
)


@settings(max_examples=300, deadline=None)
@example(  # an arrival exactly at a forbidden end: it touched, and overlapped by 3e-16 s
    lane0=[Interval(0.0, 1.0429297872328596)],
    lane1=[],
    o0=(1.0429297872328596, 1.0),
    o1=(0.0, 1.0),
    t0=1.0,
    margin=1.0,
)
@given(
    lane0=intervals,
    lane1=intervals,
    o0=st.tuples(st.floats(0.0, 4.0), st.floats(0.1, 3.0)),
    o1=st.tuples(st.floats(0.0, 4.0), st.floats(0.1, 3.0)),
    t0=st.floats(0.0, 30.0),
    margin=st.floats(0.0, 1.0),
)
def test_a_gap_never_overlaps_an_occupation(lane0, lane1, o0, o1, t0, margin) -> None:
    occ = {0: sorted(lane0, key=lambda i: i.start_s), 1: sorted(lane1, key=lambda i: i.start_s)}
    off = {0: Interval(o0[0], o0[0] + o0[1]), 1: Interval(o1[0], o1[0] + o1[1])}
    t = earliest_gap_s(occ, off, t0, 200.0, margin)
    assert t is not None and t >= t0
    assert is_gap(occ, off, t, margin)
    for lane, own in off.items():
        mine = Interval(t + own.start_s - margin, t + own.end_s + margin)
        for opp in occ[lane]:
            assert not mine.overlaps(opp)
    # Nothing earlier was a gap: check a grid of earlier arrivals.
    for s in np.arange(t0, t, 0.05):
        assert not is_gap(occ, off, float(s), margin) or abs(s - t) < 1e-5


def _msg(t: float) -> V2IMessage:
    return V2IMessage(t, (OpposingReport(0, 50.0, 10.0),))


def test_v2i_perfect_channel_delivers_every_step_in_range() -> None:
    rx = V2IReceiver(V2ISpec(), np.random.default_rng(0))
    assert rx.step(0.0, _msg(0.0), 400.0) is None  # out of range
    assert rx.step(0.1, _msg(0.1), 250.0).sent_s == 0.1
    assert rx.received == 1 and rx.lost == 0


def test_v2i_delay_and_loss() -> None:
    rx = V2IReceiver(V2ISpec(delay_s=0.3), np.random.default_rng(0))
    got = [rx.step(round(0.1 * k, 1), _msg(round(0.1 * k, 1)), 100.0) for k in range(6)]
    assert got[2] is None and got[3].sent_s == 0.0 and got[5].sent_s == 0.2
    lossy = V2IReceiver(V2ISpec(loss=0.3), np.random.default_rng(1))
    for k in range(2000):
        lossy.step(0.1 * k, _msg(0.1 * k), 100.0)
    assert lossy.lost / 2000 == pytest.approx(0.3, abs=0.04)


# Up to 30 (lane, distance to the stop line m, speed m/s, acceleration m/s^2): past, near
# and far, standing, braking, cruising and speeding up.
_SEEN = st.lists(
    st.tuples(
        st.sampled_from([0, 1]),
        st.floats(-60.0, 400.0, allow_nan=False),
        st.floats(0.0, 25.0, allow_nan=False),
        st.one_of(st.just(0.0), st.floats(-4.0, 3.0, allow_nan=False)),
    ),
    max_size=30,
)


def _reference_window(to_stop, c, out, speed, accel, length, b_in, b_out, queue, top, unc):
    """The occupation window as its docstring defines it, composed from its parts (the
    kinematic helpers, the queue rules, Uncertainty's widening), as an oracle for the one
    definition, occupation_window."""
    from leftturn.planning.conflicts import (
        held_entry_s,
        stops_for_red,
        time_to_brake_through_s,
        time_to_travel_s,
        waiting_entry_s,
    )

    v = max(speed, 0.1)
    leave = (to_stop + out + length + b_out) / v
    if leave <= 0.0:
        return None
    enter = max((to_stop + c - b_in) / v, 0.0)
    if accel > 0.0:
        enter = time_to_travel_s(to_stop + c - b_in, speed, accel, top)
    elif accel < 0.0:
        leave = time_to_brake_through_s(to_stop + out + length + b_out, speed, -accel)
    waits = queue is not None and speed < queue.speed_mps
    nearer, faster = unc.observation_error()
    band = unc.line_band_m
    if waits:
        stopping = stops_for_red(queue, to_stop + band, speed)
        early = waiting_entry_s(queue, to_stop + c - b_in - nearer, speed + faster, stopping)
        return (early, math.inf)
    wide_in = unc.widen_s(enter, v)
    if queue is not None and queue.holds_moving:
        late = held_entry_s(queue, to_stop - nearer, c - b_in, speed + faster)
        if late is not None and late > enter - wide_in:
            return (late, math.inf)
    return (enter - wide_in, leave + unc.widen_s(leave, v))


@settings(max_examples=300, deadline=None)
@given(
    vehicles=_SEEN,
    t_ref=st.floats(0.0, 500.0),
    std=st.tuples(st.floats(0.0, 3.0), st.floats(0.0, 2.0), st.floats(0.0, 4.0)),
    drift=st.floats(0.0, 2.0),
    band=st.floats(0.0, 4.0),
    queued=st.booleans(),
    held_s=st.sampled_from([0.0, 3.5, math.inf]),
    stop_decel=st.sampled_from([0.0, 1.5]),
    top=st.sampled_from([None, 16.7]),
)
def test_predicted_occupations_are_the_window_of_each_vehicle(
    hand_junction, vehicles, t_ref, std, drift, band, queued, held_s, stop_decel, top
) -> None:
    """predicted_occupations is occupation_window over the vehicles, by lane and sorted,
    and the window is its definition (the oracle above, to within rounding: t_ref is added
    after the widening there)."""
    from leftturn.planning.conflicts import EXACT, QueueStart, Uncertainty, occupation_window

    unc = Uncertainty(std[0], std[1], std[2], drift, band) if any(std) or drift else EXACT
    assert unc.exact == (unc == EXACT)
    queue = QueueStart(5.0, 2.6, 15.0, held_s, stop_decel) if queued else None
    top_ = math.inf if top is None else top
    got = predicted_occupations(
        vehicles, t_ref, hand_junction, *BUF, max_speed_mps=top, uncertainty=unc, queue=queue
    )
    entry = {c.opposing_lane: c.opposing_in_m for c in hand_junction.conflicts}
    exit_ = {c.opposing_lane: c.opposing_out_m for c in hand_junction.conflicts}
    length = hand_junction.vehicle_length_m
    expected = {lane: [] for lane in entry}
    for lane, d, v, a in vehicles:
        w = occupation_window(
            d, v, a, entry[lane], exit_[lane], length, *BUF, queue, top_, unc, t_ref
        )
        ref = _reference_window(d, entry[lane], exit_[lane], v, a, length, *BUF, queue, top_, unc)
        assert (w is None) == (ref is None)
        if w is None:
            continue
        expected[lane].append(w)
        for got_s, ref_s in zip(w, ref, strict=True):
            assert got_s == pytest.approx(t_ref + ref_s, rel=1e-12, abs=1e-9)
    assert got == {lane: sorted(ivs) for lane, ivs in expected.items()}


@settings(max_examples=300, deadline=None)
@given(
    vehicles=_SEEN,
    queued=st.booleans(),
    held_s=st.sampled_from([0.0, 3.5, math.inf]),
    stop_decel=st.sampled_from([0.0, 1.5]),
)
def test_first_occupation_is_the_earliest_exact_window(
    hand_junction, vehicles, queued, held_s, stop_decel
) -> None:
    """The base AVs' rule and the CAV's prediction read one definition: the first
    occupation is the earliest start of the exact predicted occupations, seen now."""
    from leftturn.planning.conflicts import QueueStart, first_occupation_s

    queue = QueueStart(5.0, 2.6, 15.0, held_s, stop_decel) if queued else None
    occ = predicted_occupations(vehicles, 0.0, hand_junction, *BUF, max_speed_mps=16.7, queue=queue)
    expected = min((iv.start_s for ivs in occ.values() for iv in ivs), default=math.inf)
    assert first_occupation_s(vehicles, hand_junction, *BUF, queue, 16.7) == expected


def test_a_moving_vehicle_facing_red_waits_at_its_line_if_it_can_stop() -> None:
    """Known answers of the red-stop rule: held 6 s, braking 1.5 m/s^2 to reckon."""
    from leftturn.planning.conflicts import (
        QueueStart,
        held_entry_s,
        occupation_window,
        time_to_travel_s,
    )

    held = QueueStart(5.0, 2.6, 15.0, 6.0, 1.5)
    # 30 m before its line at 8 m/s: 64 <= 2 x 1.5 x 30, it can stop. From the line at the
    # end of the hold, 4 m to the area at 8 m/s speeding up at 2.6.
    late = held_entry_s(held, 30.0, 4.0, 8.0)
    assert late == pytest.approx(6.0 + time_to_travel_s(4.0, 8.0, 2.6, 15.0))
    assert late == pytest.approx(6.0 + (-8.0 + math.sqrt(64.0 + 2.0 * 2.6 * 4.0)) / 2.6)
    w = occupation_window(30.0, 8.0, 0.0, 6.7, 6.7, 4.8, 2.7, 1.5, held)  # 30 m to its line
    assert w == (pytest.approx(held_entry_s(held, 30.0, 4.0, 8.0)), math.inf)
    # At 13 m/s, 30 m short of the line, it cannot stop that gently: constant speed.
    assert held_entry_s(held, 30.0, 4.0, 13.0) is None
    fast = occupation_window(30.0, 13.0, 0.0, 6.7, 6.7, 4.8, 2.7, 1.5, held)
    assert fast == pytest.approx(((36.7 - 2.7) / 13.0, (36.7 + 4.8 + 1.5) / 13.0))
    # Past its line: it is coming.
    assert held_entry_s(held, -1.0, 4.0, 3.0) is None
    # Not held (no protected green), or no braking to reckon: constant speed as before.
    for q in (QueueStart(5.0, 2.6, 15.0, 0.0, 1.5), QueueStart(5.0, 2.6, 15.0, 6.0, 0.0)):
        assert not q.holds_moving
        w = occupation_window(30.0, 8.0, 0.0, 6.7, 6.7, 4.8, 2.7, 1.5, q)
        assert w == pytest.approx(((36.7 - 2.7) / 8.0, (36.7 + 4.8 + 1.5) / 8.0))
    # A hold without end (a signal that never changes) is not reckoned with.
    assert not QueueStart(5.0, 2.6, 15.0, math.inf, 1.5).holds_moving
    # held() keeps the braking.
    assert QueueStart(5.0, 2.6, 15.0, 0.0, 1.5).held(4.0).holds_moving


def test_a_waiting_vehicle_is_predicted_from_its_observation_moved_not_widened(
    hand_junction,
) -> None:
    """Known answers of the envelope for vehicles predicted to wait. Camera error 1.0 m
    and 0.5 m/s, 3 sigmas: a waiting vehicle is taken 3.0 m nearer and 1.5 m/s faster
    than seen, and its queue model starts from there (no widening divided by its 0.1 m/s
    floor, which put a car standing at its line in the way from 30 s ago on)."""
    from leftturn.planning.conflicts import QueueStart, Uncertainty, time_to_travel_s

    unc = Uncertainty(1.0, 0.5, 3.0, 0.3, line_band_m=3.0)
    assert unc.observation_error() == (3.0, 1.5)
    c = hand_junction.conflict(1)
    lane, to_area = c.opposing_lane, c.opposing_in_m - BUF[0]

    def first(to_stop_m, speed_mps, queue, u=unc):
        (iv,) = predicted_occupations(
            [(lane, to_stop_m, speed_mps, 0.0)],
            100.0,
            hand_junction,
            *BUF,
            uncertainty=u,
            queue=queue,
        )[lane]
        return iv

    free = QueueStart(5.0, 2.6, 15.0)
    # Standing 1.0 m before its line, nothing holds it: it pulls away from 3 m nearer at
    # 1.5 m/s, now.
    iv = first(1.0, 0.0, free)
    pull = time_to_travel_s(1.0 + to_area - 3.0, 1.5, 2.6, 15.0)
    assert iv.start_s == pytest.approx(100.0 + pull)
    assert iv.start_s > 100.0 and iv.end_s == math.inf
    # The leader's arrow holds the queue 6 s: it pulls away only then.
    held = QueueStart(5.0, 2.6, 15.0, 6.0, 3.0)
    iv = first(1.0, 0.0, held)
    assert iv.start_s == pytest.approx(106.0 + pull)
    # Seen 0.8 m past its line, slowly (a lagging track): it stands at its line...
    assert first(-0.8, 1.5, held).start_s > 106.0
    # ...unless the band is narrower than that: then it may roll on at once.
    assert first(-0.8, 1.5, held, Uncertainty(1.0, 0.5, 3.0, 0.3, 0.5)).start_s < 106.0
    # Moving 12 m/s, 26 m before its line: as seen it can stop braking 3 m/s^2 (144 <=
    # 156) and waits; 3 m nearer and 1.5 m/s faster it cannot (182 > 138), so with the
    # camera's error it comes on at constant speed, widened.
    exact = first(26.0, 12.0, held, Uncertainty())
    assert exact.start_s > 106.0 and exact.end_s == math.inf
    moving = first(26.0, 12.0, held)
    enter = (26.0 + c.opposing_in_m - BUF[0]) / 12.0
    assert moving.start_s == pytest.approx(100.0 + enter - unc.widen_s(enter, 12.0))
    assert moving.end_s < math.inf


def test_a_vehicle_speeding_up_is_predicted_to_go_on_speeding_up(hand_junction) -> None:
    """Known answer: 80 m from its area at 8 m/s, speeding up at 2.6 m/s^2 to 16 m/s, it
    enters after (16-8)/2.6 s over 36.9 m, then 43.1 m at 16 m/s: 5.77 s (10 s at
    constant speed); it leaves no later than at constant speed. A braking one (or one
    at its top speed) is predicted at constant speed, as before."""
    from leftturn.planning.conflicts import occupation_window

    to_area = 80.0 + BUF[0]
    d_acc = (16.0**2 - 8.0**2) / (2 * 2.6)
    expected = (16.0 - 8.0) / 2.6 + (80.0 - d_acc) / 16.0
    enter, leave = occupation_window(0.0, 8.0, 2.6, to_area, to_area, 4.8, *BUF, None, 16.0)
    assert enter == pytest.approx(expected)
    assert leave == pytest.approx((to_area + 4.8 + BUF[1]) / 8.0)
    for a, top in ((-2.0, 16.0), (2.6, 8.0), (0.0, 16.0)):
        w = occupation_window(0.0, 8.0, a, to_area, to_area, 4.8, *BUF, None, top)
        assert w[0] == pytest.approx(10.0)


@settings(max_examples=200, deadline=None)
@given(
    d=st.floats(0.0, 300.0),
    v0=st.floats(5.0, 15.0),
    a=st.floats(0.05, 3.0),
    v_des=st.floats(5.0, 20.0),
)
def test_an_accelerating_vehicle_never_arrives_before_its_prediction(d, v0, a, v_des):
    """Property: a car at v0 speeding up at ``a`` to its own desired speed (at most the top
    speed, 20 m/s), stepped as SUMO steps it (0.1 s, Euler, the new speed over the step),
    reaches its area ``d`` m on no more than one step before its predicted entry (at
    constant speed it was predicted later than it came whenever it kept accelerating)."""
    from leftturn.planning.conflicts import occupation_window

    to_area = d + BUF[0]
    enter, _ = occupation_window(0.0, v0, a, to_area, to_area, 4.8, *BUF, None, 20.0)
    x, v, t, dt = 0.0, v0, 0.0, 0.1
    top = max(v_des, v0)
    while x < d:
        v = min(v + a * dt, top)
        x += v * dt
        t += dt
    assert t >= enter - dt - 1e-9


def test_a_vehicle_slowing_down_is_predicted_to_go_on_slowing_down(hand_junction) -> None:
    """Known answer: its rear 30 m from leaving its area at 7.6 m/s, slowing at 0.26
    m/s^2, it leaves after (7.6 - sqrt(7.6^2 - 2 0.26 30)) / 0.26 = 4.28 s (3.95 s at
    constant speed); slowing at 1 m/s^2 it stops first (28.9 m) and never leaves. Its
    entry is the constant-speed one (no later than it may come)."""
    from leftturn.planning.conflicts import occupation_window

    to_exit = 30.0 - 4.8 - BUF[1]
    enter, leave = occupation_window(0.0, 7.6, -0.26, 10.0, to_exit, 4.8, *BUF, None, 16.0)
    assert leave == pytest.approx((7.6 - math.sqrt(7.6**2 - 2 * 0.26 * 30.0)) / 0.26)
    assert enter == pytest.approx((10.0 - BUF[0]) / 7.6)
    _, never = occupation_window(0.0, 7.6, -1.0, 10.0, to_exit, 4.8, *BUF, None, 16.0)
    assert never == math.inf


def test_a_red_without_an_end_ahead_blocks_every_arrival() -> None:
    """Known answers: a red turning green in 4 s blocks arrivals until then; a red whose
    change is "now" at every step (an actuated phase waiting for a call) blocks them all
    until it is seen green, as a red turning red again does."""
    from leftturn.planning.gaps import Interval, signal_blocks

    assert signal_blocks("r", 4.0, "g", 100.0) == (Interval(-math.inf, 104.0),)
    assert signal_blocks("r", 0.0, "g", 100.0) == (Interval(-math.inf, math.inf),)
    assert signal_blocks("r", 4.0, "r", 100.0) == (Interval(-math.inf, math.inf),)
    assert signal_blocks("g", 4.0, "y", 100.0) == (Interval(104.0, math.inf),)
    # An actuated red's earliest end is no promise: the arrival leaves room to stop.
    assert signal_blocks("r", 4.0, "g", 100.0, promised=False, unsure_slack_s=0.5) == (
        Interval(-math.inf, 104.5),
    )
    assert signal_blocks("r", 4.0, "g", 100.0, promised=True, unsure_slack_s=0.5) == (
        Interval(-math.inf, 104.0),
    )
    assert signal_blocks("g", 4.0, "y", 100.0, promised=False, unsure_slack_s=0.5) == (
        Interval(104.0, math.inf),
    )


def test_a_green_into_another_green_is_blocked_where_the_greens_end() -> None:
    """Known answers: a permissive green turning into a protected arrow (or into the same
    green of the next phase) blocks arrivals from where the program says the greens end
    (a Hamburg CAV planned a slow approach for a gap at 112 s while the arrow that
    followed its ``g`` ended at 110.1 s, found out at 105.5 s and waited a whole cycle,
    59.5 s against base #2's 24.3 s); without that end, or without an end, none."""
    from leftturn.planning.gaps import Interval, signal_blocks

    assert signal_blocks("g", 4.0, "G", 100.0, green_ends_s=9.0) == (Interval(109.0, math.inf),)
    assert signal_blocks("G", 4.0, "g", 100.0, green_ends_s=30.0) == (Interval(130.0, math.inf),)
    assert signal_blocks("g", 4.0, "G", 100.0) == ()  # no end known
    assert signal_blocks("g", 4.0, "G", 100.0, green_ends_s=math.inf) == ()
    # A change to not green blocks from the change whatever the rest.
    assert signal_blocks("g", 4.0, "y", 100.0, green_ends_s=9.0) == (Interval(104.0, math.inf),)
    # A red turning green: until the change, and from the end of the green it turns to
    # (a Hamburg CAV learnt of a 4.5 s arrow only as it began).
    assert signal_blocks("r", 4.0, "G", 100.0, green_ends_s=8.5) == (
        Interval(-math.inf, 104.0),
        Interval(108.5, math.inf),
    )
    assert signal_blocks("r", 4.0, "G", 100.0) == (Interval(-math.inf, 104.0),)


def test_a_fast_vehicle_behind_a_slow_one_leaves_after_it(hand_junction) -> None:
    """Known answer: on one lane a car at 60 m doing 15 m/s behind one at 30 m doing 5 m/s
    would, alone, leave its area first; no driver passes the one ahead in its lane, so it
    leaves ``follow_step_s`` after it. Its start is untouched (it may still come as early
    as it alone would), and a car on another lane is not bound by either."""
    c1, c2 = hand_junction.conflict(1), hand_junction.conflict(2)
    seen = [(c1.opposing_lane, 30.0, 5.0, 0.0), (c1.opposing_lane, 60.0, 15.0, 0.0)]
    seen.append((c2.opposing_lane, 60.0, 15.0, 0.0))
    alone = predicted_occupations(seen, 0.0, hand_junction, *BUF)
    bound = predicted_occupations(seen, 0.0, hand_junction, *BUF, follow_step_s=1.5)
    slow_end = (30.0 + c1.opposing_out_m + 4.8 + BUF[1]) / 5.0
    fast = (60.0 + c1.opposing_in_m - BUF[0]) / 15.0
    assert sorted(alone[c1.opposing_lane])[0].end_s < slow_end  # the fast one, alone
    got = sorted(bound[c1.opposing_lane], key=lambda iv: iv.end_s)
    slow_start = (30.0 + c1.opposing_in_m - BUF[0]) / 5.0
    assert [tuple(iv) for iv in got] == [
        (pytest.approx(slow_start), pytest.approx(slow_end)),
        (pytest.approx(fast), pytest.approx(slow_end + 1.5)),
    ]
    assert bound[c2.opposing_lane] == alone[c2.opposing_lane]


def test_one_vehicle_reported_two_ways_does_not_bound_itself() -> None:
    """A car held at the network's edge is reported at its entry speed and standing, at
    one place: the standing report's endless occupation must not close the other's."""
    from leftturn.planning.gaps import no_overtaking

    out = no_overtaking([0.0, 0.0], [Interval(2.0, 3.0), Interval(5.0, math.inf)], 1.5)
    assert out == [Interval(2.0, 3.0), Interval(5.0, math.inf)]
    # Behind both, a third is bound by the later end of the two.
    out = no_overtaking([0.0, 0.0, 20.0], [Interval(2, 3), Interval(1, 4), Interval(1, 2)], 1.5)
    assert out[2] == Interval(1, 5.5)


@settings(max_examples=200, deadline=None)
@given(
    cars=st.lists(
        st.tuples(st.floats(-20.0, 300.0), st.floats(0.0, 60.0), st.floats(0.0, 20.0)),
        max_size=12,
    ),
    step=st.floats(0.0, 5.0),
)
def test_no_overtaking_only_delays_ends(cars, step) -> None:
    """Property: starts never move, no end moves earlier, and along the lane each end is at
    least ``step`` after every end of a car more than a metre ahead."""
    from leftturn.planning.gaps import no_overtaking

    where = [d for d, _, _ in cars]
    given_ = [Interval(s, s + w) for _, s, w in cars]
    out = no_overtaking(where, given_, step)
    for a, b in zip(given_, out, strict=True):
        assert b.start_s == a.start_s and b.end_s >= a.end_s
    for i, di in enumerate(where):
        for j, dj in enumerate(where):
            # The same arithmetic as the function's ("more than a metre"), so a pair
            # exactly a metre apart in floating point is judged alike by both.
            if di > dj + 1.0:
                assert out[i].end_s >= out[j].end_s + step - 1e-9


def test_the_following_bound_is_off_by_default_and_reaches_both_controllers(hand_junction) -> None:
    """``safety.follow_headway_s`` 0 (the default) predicts every vehicle alone; set, the
    step is that time gap plus a length and a minimum gap at the top opposing speed, and
    the base AVs' envelope and the CAV both carry it."""
    from leftturn.config import SafetySpec, ScenarioSpec
    from leftturn.control.base_av import stop_line_rule
    from leftturn.control.situation_aware import SituationAwareCAV
    from leftturn.planning.gaps import following_step_s, opposing_top_speed_mps

    assert following_step_s(ScenarioSpec(), hand_junction) is None
    spec = ScenarioSpec(safety=SafetySpec(follow_headway_s=1.0))
    step = following_step_s(spec, hand_junction)
    v = spec.vehicle
    assert step == pytest.approx(
        1.0 + (v.length_m + v.min_gap_m) / opposing_top_speed_mps(spec, hand_junction)
    )
    assert stop_line_rule(spec, hand_junction).follow_step_s == step
    assert SituationAwareCAV.from_scenario(spec, hand_junction).follow_step_s == step
