"""The junction map read from the built network."""

from __future__ import annotations

import numpy as np
import pytest

from leftturn.scenario.geometry import _segment_intersections, point_at, polyline_length

pytestmark = pytest.mark.sumo


def test_polyline_helpers_known_answers() -> None:
    a = np.array([[0.0, 0.0], [10.0, 0.0]])
    b = np.array([[5.0, -5.0], [5.0, 5.0]])
    assert _segment_intersections(a, b) == [(5.0, 5.0)]
    assert polyline_length(np.array([[0, 0], [3, 4], [3, 10]])) == pytest.approx(11.0)
    assert point_at(a, 2.5) == pytest.approx([2.5, 0.0])


def test_conflicts_in_driving_order(junction) -> None:
    first, second = junction.conflict(1), junction.conflict(2)
    # The first opposing lane the leader crosses is the inner one (SUMO index 1).
    assert first.opposing_lane == 1 and second.opposing_lane == 0
    assert 0 < first.leader_s_m < second.leader_s_m < junction.turn_length_m
    # Lanes are 3.6 m apart: the crossings are about a lane width apart along the path.
    assert 3.0 < second.leader_s_m - first.leader_s_m < 6.0
    # On the opposing side, the inner lane's crossing is farther from its stop line.
    assert first.opposing_s_m > second.opposing_s_m


def test_turn_and_clearance(junction) -> None:
    assert junction.stop_line_route_m == pytest.approx(337.0)
    assert 10.0 < junction.turn_length_m < 30.0
    assert junction.turn_speed_mps > 0
    # The leader leaves the through path before it reaches the first opposing lane.
    assert 0 < junction.clear_s_m < junction.conflict(1).leader_s_m


def test_parabolic_path_model(junction) -> None:
    from leftturn.scenario.geometry import paper_turn_length_m, with_parabolic_path

    p = with_parabolic_path(junction, 3.6)
    assert p.turn_length_m == pytest.approx(paper_turn_length_m(3.6))
    scale = p.turn_length_m / junction.turn_length_m
    for a, b in zip(junction.conflicts, p.conflicts, strict=True):
        assert b.leader_s_m == pytest.approx(a.leader_s_m * scale)
        assert b.opposing_s_m == a.opposing_s_m  # the opposing side is the network's


def test_the_hand_built_map_is_the_network_s(junction) -> None:
    """The map the pure-logic tests use (tests/conftest.py) is what netconvert's Table I
    network gives, value for value."""
    import dataclasses

    from tests.conftest import hand_built_junction

    hand = hand_built_junction()
    for f in dataclasses.fields(junction):
        real, mine = getattr(junction, f.name), getattr(hand, f.name)
        if f.name == "conflicts":
            for a, b in zip(real, mine, strict=True):
                assert dataclasses.astuple(a) == pytest.approx(dataclasses.astuple(b))
        elif isinstance(real, float):
            assert mine == pytest.approx(real, abs=1e-9), f.name
        elif f.name == "turn_path":
            assert np.allclose(real, mine), f.name
        else:
            assert mine == real, f.name


@pytest.mark.parametrize("angle_deg", [90.0, 60.0, 35.0, 125.0])
def test_body_extents_of_straight_paths_known_answer(angle_deg: float) -> None:
    """Straight paths crossing at ``angle_deg``, each 40 m past its stop line: the area
    where two W-wide bodies swept along them meet reaches h = W / (2 sin) + W |cot| / 2
    either side of the crossing along each path, so a body's front first overlaps it at
    40 - h and its rear last at 40 + h."""
    from leftturn.scenario.geometry import body_extents

    w, length = 1.8, 4.8
    a = np.radians(angle_deg)
    turn = np.array([[-50.0, 0.0], [60.0, 0.0]])
    d = np.array([np.cos(a), np.sin(a)])
    opposing = np.array([-50.0 * d, 60.0 * d])
    h = w / (2 * np.sin(a)) + w * abs(np.cos(a)) / (2 * np.sin(a))
    got = body_extents(turn, 10.0, 60.0, opposing, 10.0, 60.0, length, w)
    # Within a few millimetres: an overlap counts from 1 mm^2, which an acute corner of
    # the area reaches about 1 mm in.
    assert got == pytest.approx((40.0 - h, 40.0 + h, 40.0 - h, 40.0 + h), abs=5e-3)


def test_body_extents_of_parallel_paths_are_none() -> None:
    from leftturn.scenario.geometry import body_extents

    a = np.array([[0.0, 0.0], [100.0, 0.0]])
    assert body_extents(a, 10.0, 50.0, a + [0.0, 3.0], 10.0, 50.0, 4.8, 1.8) is None


def test_the_turning_body_reaches_the_areas_before_its_centre_line_does(junction) -> None:
    """On the network's curved turn the turning body's front corner reaches each area
    before the centre-line strip of the crossing angle (half_extent_m either side of the
    crossing) says, and the opposing body leaves it later: the map takes the bodies."""
    for c in junction.conflicts:
        assert c.leader_in_m < c.leader_s_m - c.half_extent_m
        assert c.opposing_out_m > c.opposing_s_m + c.half_extent_m
        assert c.leader_in_m < c.leader_out_m and c.opposing_in_m < c.opposing_out_m
