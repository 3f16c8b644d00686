"""Contract test for every AV controller: any observation gives a command within limits."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.config import BaseAVSpec, ScenarioSpec, VehicleSpec
from leftturn.control.base_av import (
    AVObservation,
    BaseAV1,
    BaseAV2,
    stop_line_rule,
    time_to_conflict_s,
)
from leftturn.sensing.sensors import Detection, EgoReading, FrontReading

DT = 0.1
detections = st.lists(
    st.builds(
        Detection,
        lane=st.integers(0, 1),
        range_m=st.floats(0.0, 200.0),
        to_stop_line_m=st.floats(-40.0, 200.0),
        speed_mps=st.floats(0.0, 16.0),
    ),
    max_size=8,
)


@settings(max_examples=200, deadline=None)
@given(
    pos=st.floats(0.0, 380.0),
    v=st.floats(0.0, 14.0),
    dets=detections,
    steps=st.integers(1, 5),
    kind=st.sampled_from([BaseAV1, BaseAV2]),
)
def test_av_command_within_limits(hand_junction, pos, v, dets, steps, kind) -> None:
    veh = VehicleSpec()
    ctrl = kind(BaseAVSpec(), hand_junction, veh, stop_line_rule(ScenarioSpec(), hand_junction))
    for k in range(steps):
        ego = EgoReading(k * DT, pos, 0.0, 0.0, v, 0.0)
        cmd = ctrl.act(AVObservation(ego, FrontReading(k * DT, tuple(dets)), DT))
        assert cmd >= 0.0
        assert cmd <= max(v, hand_junction.major_speed_mps) + 1e-9
        assert (cmd - v) / DT <= veh.max_accel_mps2 + 1e-6
        assert (v - cmd) / DT <= veh.emergency_decel_mps2 + 1e-6
        pos += cmd * DT
        v = cmd


def test_gap_known_answers(hand_junction) -> None:
    c1 = hand_junction.conflict(1)
    buf_in, buf_out = 2.7, 1.5
    # Inner-lane car 100 m from its stop line at 10 m/s.
    det = Detection(lane=c1.opposing_lane, range_m=100.0, to_stop_line_m=100.0, speed_mps=10.0)
    t = time_to_conflict_s(FrontReading(0.0, (det,)), hand_junction, buf_in, buf_out)
    assert t == pytest.approx((100.0 + c1.opposing_in_m - buf_in) / 10.0)
    # A car in the conflict area now: no gap.
    inside = Detection(c1.opposing_lane, 5.0, -c1.opposing_s_m, 10.0)
    assert time_to_conflict_s(FrontReading(0.0, (inside,)), hand_junction, buf_in, buf_out) == 0.0
    # A car well past the area does not count; nobody seen: an endless gap.
    past = Detection(c1.opposing_lane, 20.0, -c1.opposing_s_m - 10.0, 10.0)
    assert time_to_conflict_s(FrontReading(0.0, (past,)), hand_junction, buf_in, buf_out) == float(
        "inf"
    )


def test_waiting_inside_reckons_cars_speeding_up(hand_junction) -> None:
    """Waiting inside the junction, a car the camera sees at one speed may be speeding up
    (``base_av.inside_speed_up``): some turns its constant-speed prediction allows are
    refused, and none is allowed that the constant-speed prediction refuses."""
    spec = ScenarioSpec()
    c1 = hand_junction.conflict(1)
    rules = {}
    for on in (False, True):
        rule = stop_line_rule(spec.model_copy(update={"base_av": BaseAVSpec(inside_speed_up=on)}),
                              hand_junction)  # fmt: skip
        rule.inside = True
        rules[on] = rule
    assert rules[True].inside_speed_up_mps2 == spec.vehicle.max_accel_mps2
    past = rules[True].hold_m
    refused_only_when_speeding_up = 0
    for d in range(0, 160, 2):
        det = Detection(c1.opposing_lane, float(d), float(d), 7.0)
        front = FrontReading(0.0, (det,))
        const, up = (rules[on].within_envelope(front, 0.0, 0.0, past) for on in (False, True))
        assert const or not up
        refused_only_when_speeding_up += const and not up
    assert refused_only_when_speeding_up > 0
    # At its stop line (not inside) the rule is the paper's: constant speed.
    rules[True].inside = False
    det = Detection(c1.opposing_lane, 60.0, 60.0, 7.0)
    front = FrontReading(0.0, (det,))
    assert rules[True].within_envelope(front, 0.0, 0.0) == rules[False].within_envelope(
        front, 0.0, 0.0
    )
