"""Contract tests for every sensor: range, noise, nothing for what is out of range."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.config import SensorSpec
from leftturn.sensing.sensors import FrontCamera, Gps, RearCamera
from leftturn.state import VehicleState


def vs(vid, edge, lane, pos, odo, x, y, v=10.0, a=0.0) -> VehicleState:
    return VehicleState(vid, edge, lane, pos, x, y, v, a, odo)


def leader_at(route_pos: float, hand_junction) -> VehicleState:
    start = hand_junction.stop_line_route_m
    # On the approach, x runs towards the junction; position along the lane = odometer + start.
    lane_len = 369.0
    x = -7.6 - (start - route_pos)
    return vs("leader", "W2C", 1, lane_len - (start - route_pos), route_pos, x, -1.8)


def test_gps_perfect_by_default(hand_junction) -> None:
    g = Gps(SensorSpec(), np.random.default_rng(0))
    own = leader_at(100.0, hand_junction)
    r = g.measure(1.0, own)
    assert r.route_pos_m == 100.0 and r.speed_mps == 10.0


def test_gps_noise_has_the_asked_spread(hand_junction) -> None:
    g = Gps(SensorSpec(gps_std_m=2.0), np.random.default_rng(1))
    own = leader_at(100.0, hand_junction)
    err = np.array([g.measure(0.0, own).route_pos_m - 100.0 for _ in range(4000)])
    assert err.mean() == pytest.approx(0.0, abs=0.15)
    assert err.std() == pytest.approx(2.0, rel=0.05)


def test_rear_camera_sees_the_follower_within_range(hand_junction) -> None:
    cam = RearCamera(SensorSpec(), hand_junction, np.random.default_rng(0))
    own = leader_at(250.0, hand_junction)
    near = leader_at(150.0, hand_junction)
    near = near._replace(vid="follower")
    r = cam.measure(0.0, own, {"leader": own, "follower": near})
    assert r is not None and r.relative_position_m == pytest.approx(-100.0)
    far = leader_at(40.0, hand_junction)
    far = far._replace(vid="follower")
    assert cam.measure(0.0, own, {"leader": own, "follower": far}) is None  # 210 m back
    other_lane = VehicleState(
        "follower", "W2C", 0, near.lane_pos_m, near.odometer_m, near.x_m, -5.4, 10.0, 0.0
    )
    assert cam.measure(0.0, own, {"follower": other_lane}) is None
    ahead = leader_at(260.0, hand_junction)
    ahead = ahead._replace(vid="follower")
    assert cam.measure(0.0, own, {"follower": ahead}) is None


def test_front_camera_range_and_projection(hand_junction) -> None:
    cam = FrontCamera(SensorSpec(), hand_junction, np.random.default_rng(0))
    own = leader_at(330.0, hand_junction)  # 7 m before the stop line
    near = vs("opp0_1", "E2C", 0, hand_junction.opposing_approach_m - 50.0, 0.0, 57.6, 5.4, 12.0)
    far = vs("opp1_1", "E2C", 1, 10.0, 0.0, 399.6, 1.8, 12.0)
    same_dir = vs("follower", "W2C", 1, 300.0, 300.0, -70.0, -1.8)
    r = cam.measure(0.0, own, {v.vid: v for v in (near, far, same_dir)})
    assert len(r.detections) == 1
    d = r.detections[0]
    assert d.lane == 0 and d.to_stop_line_m == pytest.approx(50.0)
    assert d.speed_mps == 12.0
    assert d.range_m == pytest.approx(np.hypot(57.6 - own.x_m, 5.4 + 1.8))


@settings(max_examples=60, deadline=None)
@given(
    std=st.floats(0.0, 5.0),
    pos=st.floats(0.0, 390.0),
    speed=st.floats(0.0, 20.0),
    seed=st.integers(0, 2**16),
)
def test_front_camera_contract(hand_junction, std, pos, speed, seed) -> None:
    cam = FrontCamera(
        SensorSpec(front_camera_distance_std_m=std, front_camera_speed_std_mps=std),
        hand_junction,
        np.random.default_rng(seed),
    )
    own = leader_at(330.0, hand_junction)
    opp = vs("opp0_0", "E2C", 0, pos, 0.0, 409.6 - pos, 5.4, speed)
    r = cam.measure(0.0, own, {"opp0_0": opp})
    true_range = np.hypot(opp.x_m - own.x_m, opp.y_m - own.y_m)
    if true_range > cam.range_m:
        assert r.detections == ()
    else:
        (d,) = r.detections
        assert d.speed_mps >= 0.0
        if std == 0.0:
            assert d.to_stop_line_m == pytest.approx(hand_junction.opposing_approach_m - pos)


def test_a_roadside_unit_sees_past_a_network_cut_short(hand_junction) -> None:
    """Coverage 300 m, an opposing approach of 90 m: a vehicle still beyond the network's
    edge is reported where it is on the road beyond, coming at its entry speed; due but not
    yet in the network, standing at the approach's start (held there by the traffic ahead:
    on a Hamburg approach of 26 m one came 4.6 s late at 5.8 m/s, not at its 11 m/s, into
    a CAV that had planned behind it); once in the network, as it is seen. One
    due before the unit first looked is in the network or gone. On a longer approach
    (Table I's 402 m) nothing is added."""
    from dataclasses import replace

    from leftturn.config import V2ISpec
    from leftturn.sensing.v2i import RoadsideUnit, Upstream

    short = replace(hand_junction, opposing_approach_m=90.0, opposing_edge_m=90.0)
    ups = (
        Upstream("opp0_0", 9.0, 0, 12.0),  # due before the first look
        Upstream("opp1_1", 15.0, 1, 12.0),
        Upstream("opp0_2", 40.0, 0, 12.0),  # (300 - 90) / 12 = 17.5 s: beyond at 10 s
    )
    rsu = RoadsideUnit(V2ISpec(coverage_m=300.0), short, ups)
    msg = rsu.broadcast(10.0, {})
    assert msg.covered_m == 300.0
    assert [(r.lane, r.to_stop_line_m, r.speed_mps) for r in msg.vehicles] == [
        (1, 90.0 + 12.0 * 5.0, 12.0)
    ]
    # Due, not in yet: held at the edge, at the approach's start both at its entry speed
    # and standing (it may come at once, or much later).
    assert [(r.to_stop_line_m, r.speed_mps) for r in rsu.broadcast(16.0, {}).vehicles] == [
        (90.0, 12.0),
        (90.0, 0.0),
    ]
    inside = {"opp1_1": vs("opp1_1", "E2C", 1, 5.0, 0.0, 100.0, 1.8)}
    assert [r.to_stop_line_m for r in rsu.broadcast(16.1, inside).vehicles] == [
        pytest.approx(short.opposing_approach_m - 5.0)
    ]
    # Gone from the range afterwards, it is not announced again.
    assert rsu.broadcast(30.0, {}).vehicles == ((0, pytest.approx(90.0 + 12.0 * 10.0), 12.0, 0.0),)
    long = RoadsideUnit(V2ISpec(coverage_m=300.0), hand_junction, ups)
    assert long.broadcast(10.0, {}).vehicles == () and long.broadcast(10.0, {}).covered_m == 300.0
    # No upstream knowledge: the report ends where the approach begins.
    assert RoadsideUnit(V2ISpec(coverage_m=300.0), short).broadcast(10.0, {}).covered_m == 90.0


def test_a_vehicle_from_the_road_beyond_comes_in_no_faster_than_it_can_behind_the_one_ahead(
    hand_junction,
) -> None:
    """Known answer: SUMO inserts a vehicle at the largest speed at which it could still
    stop behind the one ahead (Krauss: -b tau + sqrt((b tau)^2 + v_ahead^2 + 2 b gap)).
    A car due in 2 s at 14 m/s behind one 10 m past the edge (its rear) at 5 m/s: the gap
    at its entry is 10 + 5 * 2 - 2.5 = 17.5 m, so it comes at 7.43 m/s, and it is listed at
    its own speed and at that one (on Berlin-Rudow 414563781 one announced at 13.8 m/s came
    at 11.1 m/s behind a queue pulling away, into a CAV that had planned behind it: PET
    0.23 s). The next one on that lane comes in behind it; one on a free lane once."""
    from dataclasses import replace

    from leftturn.config import V2ISpec
    from leftturn.sensing.v2i import Insertion, RoadsideUnit, Upstream

    ins = Insertion(length_m=4.8, min_gap_m=2.5, decel_mps2=1.5)
    bt = 1.5 * 1.0
    expected = -bt + math.sqrt(bt * bt + 5.0**2 + 2 * 1.5 * 17.5)
    assert ins.speed_mps(17.5, 5.0, 14.0) == pytest.approx(expected)
    assert expected == pytest.approx(7.43, abs=0.01)
    assert ins.speed_mps(-1.0, 5.0, 14.0) == 0.0 and ins.speed_mps(1e4, 5.0, 14.0) == 14.0

    short = replace(hand_junction, opposing_approach_m=90.0, opposing_edge_m=90.0)
    ups = (Upstream("opp0_1", 12.0, 0, 14.0), Upstream("opp1_1", 12.0, 1, 14.0))
    # The one in the network on lane 0: front 90 - 14.8 m before the stop line, so its
    # rear is 10 m past the approach's start.
    ahead = {"opp0_0": vs("opp0_0", "E2C", 0, 14.8, 0.0, 200.0, -1.6, 5.0)}
    for insertion, want in (
        (None, {(0, 14.0), (1, 14.0)}),
        (ins, {(0, 14.0), (0, 7.43), (1, 14.0)}),
    ):
        rsu = RoadsideUnit(V2ISpec(coverage_m=300.0), short, ups, insertion)
        beyond = [r for r in rsu.broadcast(10.0, ahead).vehicles if r.to_stop_line_m > 90.0]
        assert {(r.lane, round(r.speed_mps, 2)) for r in beyond} == want
        assert all(r.to_stop_line_m == pytest.approx(90.0 + 28.0) for r in beyond)


def test_a_car_due_at_the_edge_behind_a_queue_reaching_back_to_it_is_reported_standing(
    hand_junction,
) -> None:
    """A car due but not yet in the network is reported at the edge both at its entry speed
    and standing; while the queue ahead of it reaches back to the edge (its last car's
    rear 0.6 m short of it) it cannot come in at all, so only standing. On Hamburg
    43145235#3 (a 19.8 m opposing approach, 600 veh/h/lane) the entry-speed report of such
    a car, 2.1 s from the conflict area at 12 m/s and unable to stop for its red, closed
    every 5 s protected green of the leader: all three controllers waited out the time
    limit, where SUMO's driver turned in 30 s. With room ahead it is reported both ways."""
    from dataclasses import replace

    from leftturn.config import V2ISpec
    from leftturn.sensing.v2i import Insertion, RoadsideUnit, Upstream

    ins = Insertion(length_m=4.8, min_gap_m=2.5, decel_mps2=1.5)
    short = replace(hand_junction, opposing_approach_m=19.8, opposing_edge_m=19.8)
    ups = (Upstream("opp0_9", 9.5, 0, 12.0),)
    # Its room: none (the queue's last car 15.6 m before the stop line, its rear 0.6 m
    # short of the edge); 11.5 m (the last one at the line: -1.5 + sqrt(1.5^2 + 2 * 1.5 *
    # 11.5) = 4.56 m/s); the whole approach (nobody on it).
    for front_m, want in ((15.6, [0.0]), (1.0, [4.56, 0.0]), (None, [12.0, 0.0])):
        ahead = {}
        if front_m is not None:
            pos = short.opposing_approach_m - front_m
            ahead = {"opp0_8": vs("opp0_8", "E2C", 0, pos, 0.0, 200.0, -1.6, 0.0)}
        rsu = RoadsideUnit(V2ISpec(coverage_m=300.0), short, ups, ins)
        rsu.broadcast(9.0, {})  # it looks before the car is due
        at_edge = [r for r in rsu.broadcast(10.0, ahead).vehicles if r.to_stop_line_m == 19.8]
        assert [round(r.speed_mps, 2) for r in at_edge] == want


def test_a_roadside_unit_reports_each_vehicles_speed_change_since_its_last_frame(
    hand_junction,
) -> None:
    """Known answer: 6.0 then 6.26 m/s 0.1 s apart is 2.6 m/s^2 (SUMO's own acceleration is
    that step's speed change); a vehicle seen the first time reports 0."""
    from leftturn.config import V2ISpec
    from leftturn.sensing.v2i import RoadsideUnit

    rsu = RoadsideUnit(V2ISpec(), hand_junction)
    first = {"opp0_0": vs("opp0_0", "E2C", 0, 300.0, 0.0, 110.0, -1.6, 6.0)}
    (r,) = rsu.broadcast(10.0, first).vehicles
    assert r.accel_mps2 == 0.0
    second = {
        "opp0_0": vs("opp0_0", "E2C", 0, 300.6, 0.0, 109.4, -1.6, 6.26),
        "opp0_1": vs("opp0_1", "E2C", 0, 250.0, 0.0, 160.0, -1.6, 12.0),
    }
    got = {round(r.to_stop_line_m, 1): r.accel_mps2 for r in rsu.broadcast(10.1, second).vehicles}
    to_stop = hand_junction.opposing_approach_m
    assert got[round(to_stop - 300.6, 1)] == pytest.approx(2.6)
    assert got[round(to_stop - 250.0, 1)] == 0.0


def test_a_front_camera_sees_the_road_past_a_network_cut_short(hand_junction) -> None:
    """Known answer: an opposing approach of 90 m whose lanes begin 100 m from the camera
    (range 200 m): it sees 100 m of the road beyond the edge, so the frame is complete to
    190 m before the stop line. A vehicle due in 5 s at 12 m/s is 60 m beyond (seen at
    150 m, 160 m away at most); one due in 10 s (120 m beyond) is not; one already due
    is in the network or gone. Lanes beginning out of range: nothing beyond, and the
    frame says no more than the approach."""
    from dataclasses import replace

    from leftturn.sensing.v2i import Upstream

    own = leader_at(330.0, hand_junction)
    head = (own.x_m + 100.0, own.y_m)
    short = replace(
        hand_junction, opposing_approach_m=90.0, opposing_edge_m=90.0, opposing_heads_xy=(head,)
    )
    ups = (
        Upstream("opp0_0", 9.0, 0, 12.0),
        Upstream("opp1_1", 15.0, 1, 12.0),
        Upstream("opp0_2", 20.0, 0, 12.0),
    )
    cam = FrontCamera(SensorSpec(), short, np.random.default_rng(0), ups)
    r = cam.measure(10.0, own, {})
    assert r.covered_m == pytest.approx(190.0)
    assert [(d.lane, d.to_stop_line_m, d.range_m, d.speed_mps) for d in r.detections] == [
        (1, pytest.approx(150.0), pytest.approx(160.0), 12.0)
    ]
    # Due but not in the network yet (held at the edge): both at its entry speed and
    # standing, at the approach's start; once seen in the network, as it is seen.
    r = cam.measure(15.0, own, {})
    assert [(d.to_stop_line_m, d.speed_mps) for d in r.detections if d.lane == 1] == [
        (90.0, 12.0),
        (90.0, 0.0),
    ]
    inside = {"opp1_1": vs("opp1_1", "E2C", 1, 5.0, 0.0, 100.0, 1.8)}
    r = cam.measure(15.1, own, inside)
    assert not [d for d in r.detections if d.to_stop_line_m == pytest.approx(90.0)]
    far = replace(short, opposing_heads_xy=((own.x_m + 250.0, own.y_m),))
    r = FrontCamera(SensorSpec(), far, np.random.default_rng(0), ups).measure(10.0, own, {})
    assert r.detections == () and r.covered_m == 0.0
