"""Known answers for the episode metrics."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from leftturn.metrics.episode import (
    abrupt_braking_events,
    hardest_decel_mps2,
    leader_phases_s,
    stops,
    travel_time_s,
    waiting_time_s,
)


def test_abrupt_braking_counts_contiguous_intervals() -> None:
    a = np.array([0, -1, -3.0, -4, -2.9, -3.5, 0, -3, 1])
    assert abrupt_braking_events(a, 3.0) == 3
    assert abrupt_braking_events(a, 5.0) == 0
    assert abrupt_braking_events(np.array([]), 3.0) == 0
    assert abrupt_braking_events(np.array([-6.0]), 3.0) == 1


def test_abrupt_braking_is_a_sudden_reduction_of_speed() -> None:
    """Hand-made follower traces at 0.1 s steps: a one-step blip and a hard stop from a
    creep are not events; a real hard brake from speed is one, however long it lasts."""
    dt = 0.1
    # 12 m/s, then 8 steps at -5 m/s^2 (0.8 s, from 12 m/s): one event.
    acc = np.r_[np.zeros(10), -5.0 * np.ones(8), np.zeros(10)]
    v = np.maximum(0.0, 12.0 + np.cumsum(acc) * dt)
    assert abrupt_braking_events(acc, 3.0, v, dt, 0.3, 3.0) == 1
    # The same as a one-step blip (0.1 s < 0.3 s): none.
    blip = np.r_[np.zeros(10), -7.5, np.zeros(10)]
    vb = 12.0 + np.cumsum(blip) * dt
    assert abrupt_braking_events(blip, 3.0, vb, dt, 0.3, 3.0) == 0
    assert abrupt_braking_events(blip, 3.0) == 1  # the old count
    # A 0.5 s brake from a creep at 1.5 m/s: none (starts below 3 m/s).
    creep = np.r_[np.zeros(5), -3.0 * np.ones(5), np.zeros(5)]
    vc = np.maximum(0.0, 1.5 + np.cumsum(creep) * dt)
    assert abrupt_braking_events(creep, 3.0, vc, dt, 0.3, 3.0) == 0
    # Two separate real brakes: two events; exactly 0.3 s counts.
    two = np.r_[np.zeros(3), -4.0 * np.ones(3), np.zeros(3), -4.0 * np.ones(4), 0.0]
    v2 = 10.0 + np.cumsum(two) * dt
    assert abrupt_braking_events(two, 3.0, v2, dt, 0.3, 3.0) == 2


def test_hardest_decel() -> None:
    assert hardest_decel_mps2(np.array([1.0, -2.5, -0.5])) == 2.5
    assert hardest_decel_mps2(np.array([1.0, 2.0])) == 0.0


def test_stops_and_waiting() -> None:
    v = np.array([5, 0.05, 0.0, 3, 0.0, 4])
    assert stops(v) == 2
    assert waiting_time_s(v, 0.1) == pytest.approx(0.3)
    # Standing still from the first step is not a stop "from above".
    assert stops(np.array([0.0, 0.0, 2.0])) == 0


def test_travel_time_interpolates_the_crossing() -> None:
    traj = pd.DataFrame(
        {
            "time_s": [10.0, 10.1, 10.2],
            "edge": ["A", "A", "B"],
            "lane_pos_m": [0.0, 5.0, 0.5],
            "speed_mps": [10.0, 10.0, 10.0],
        }
    )
    # Seen 0.5 m into B at 10.2 s at 10 m/s: it entered at 10.15 s.
    assert travel_time_s(traj, "B") == pytest.approx(0.15)
    assert np.isnan(travel_time_s(traj, "C"))


def test_leader_phases_add_up_to_the_travel_time() -> None:
    """A hand-made leader: 10 m/s to 10 m before a stop line at 100 m, stands 5 s there,
    then 2 m/s over the line and on. Phases: 9 s, 5 + 5 s, 6 m / 2 = 3 s, the rest."""
    t = np.round(np.arange(0.0, 30.0, 0.1), 6)
    pos = np.where(t <= 9.0, 10.0 * t, 90.0)
    pos = np.where(t > 14.0, 90.0 + 2.0 * (t - 14.0), pos)
    traj = pd.DataFrame({"time_s": t, "route_pos_m": pos})
    phases = leader_phases_s(traj, 100.0, 6.0, 25.0)
    assert phases["approach"] == pytest.approx(9.0)
    assert phases["stopline"] == pytest.approx(5.0 + 5.0)
    assert phases["clear_lane"] == pytest.approx(3.0)
    assert sum(phases.values()) == pytest.approx(25.0)


def test_ssm_collision_typed_counts_type_111_encounters_with_opposing(tmp_path) -> None:
    from leftturn.metrics.ssm import collision_typed

    xml = tmp_path / "ssm.xml"
    xml.write_text(
        "<SSMLog>"
        '<conflict ego="leader" foe="opp1_3"><minTTC type="111" value="0.00"/></conflict>'
        '<conflict ego="leader" foe="opp0_4"><minTTC type="4" value="2.10"/></conflict>'
        '<conflict ego="leader" foe="follower"><minTTC type="111" value="0.00"/></conflict>'
        '<conflict ego="follower" foe="opp1_3"><minTTC type="111" value="0.00"/></conflict>'
        "</SSMLog>"
    )
    assert collision_typed(xml, "leader", "opp") == 1
    assert collision_typed(tmp_path / "missing.xml", "leader", "opp") == 0


def test_the_safety_words_come_from_the_episodes() -> None:
    from leftturn.report.study import safety_text

    safe = pd.DataFrame(
        {
            "status": ["ok", "ok"],
            "safety_ok": [True, True],
            "controlled_collisions": [0, 0],
            "opposing_forced_yields": [0, 0],
            "leader_min_pet_s": [1.31, 2.5],
            "leader_ssm_collision_typed": [2, 0],
        }
    )
    text = safety_text(safe)
    assert "All 2 episodes kept" in text and "1.31 s" in text
    assert "typed 2 of the leader's encounters" in text and "in 1 episodes" in text
    assert "The TTC columns are SUMO's SSM device's" in text  # always said, typed or not
    assert "typed" not in safety_text(safe.assign(leader_ssm_collision_typed=[0, 0]))
    bad = safe.assign(safety_ok=[True, False], leader_min_pet_s=[1.31, 0.89])
    text = safety_text(bad)
    assert "1 of 2 episodes broke the safety envelope" in text and "0.89 s" in text
    assert "All 2" not in text
