"""A slower road beyond the junction: the opposing stream comes on a 70 km/h road and
drives on into a 30 km/h street (``tests/data/fall.*``, built with netconvert). SUMO's
drivers keep their speed factor and brake at their ``decel`` ahead of a lower limit, so a
car at its own pace slows down before and inside the junction and leaves the leader's
conflict area later than at constant speed. Found on an OSM import of Cologne's port
(DLR-TS/sumo-scenarios, `port_tutorials/port_cologne`), which nobody here had run: a car
at 17.1 m/s on a 70 km/h road slowed at 1.5 m/s^2 for the 50 km/h road beyond, left the
area 0.32 s later than predicted, and the CAV, pulling away behind it, kept 0.91 s."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pandas as pd
import pytest
from tests.conftest import assert_envelope_kept, plain_net, scenario_on

from leftturn.config import ScenarioSpec
from leftturn.experiment.episode import run_episode
from leftturn.planning.conflicts import lane_windows
from leftturn.planning.gaps import opposing_following
from leftturn.scenario.geometry import read_junction_map


@pytest.fixture(scope="module")
def fall(tmp_path_factory) -> ScenarioSpec:
    return scenario_on(plain_net(tmp_path_factory.mktemp("fall"), "fall"))


def test_a_driver_slowing_for_a_lower_limit_ahead_known_answers(hand_junction) -> None:
    """50 m before its line at 16 m/s on a 20 m/s road (its factor 0.8), the street
    beyond the junction (20 m past the line) at 10 m/s: it holds 8 m/s there, and braking
    at 2 m/s^2 from 16 m/s takes 48 m, so it brakes from 22 m on. 80 m: 22 m at 16 m/s,
    4 s braking, 10 m at 8 m/s."""
    lane = hand_junction.conflicts[0].opposing_lane
    j = dataclasses.replace(
        hand_junction,
        opposing_limits=((lane, ((300.0, 0.0, 20.0), (0.0, -20.0, 20.0))),),
        opposing_exit_limits=((lane, -20.0, 10.0),),
        opposing_decel_mps2=2.0,
    )
    assert lane in j.falling_limits
    assert j.limit_slowed_s(lane, 50.0, 80.0, 16.0) == pytest.approx(22.0 / 16.0 + 4.0 + 1.25)
    # 30 m: 22 m at 16 m/s, then braking down to sqrt(8^2 + 2 * 2 * 40) m/s.
    assert j.limit_slowed_s(lane, 50.0, 30.0, 16.0) == pytest.approx(
        22.0 / 16.0 + (16.0 - math.sqrt(224.0)) / 2.0
    )
    # Where it is done before the braking begins, nothing slows it.
    assert j.limit_slowed_s(lane, 50.0, 20.0, 16.0) is None
    # Already past the lower limit's start: no stretch ahead slows it.
    assert j.limit_slowed_s(lane, -30.0, 10.0, 8.0) is None
    # Not predicted (decel 0), and on a road of one limit (the Table I map), nothing.
    off = dataclasses.replace(j, opposing_decel_mps2=0.0)
    assert off.falling_limits == {} and off.limit_slowed_s(lane, 50.0, 80.0, 16.0) is None
    assert hand_junction.limit_slowed_s(lane, 50.0, 80.0, 16.0) is None


def test_the_window_ends_later_and_begins_as_before(hand_junction) -> None:
    """The slowed driver's occupation ends later by what the slowing costs it; its start
    (the earliest it may come) is the constant-speed one."""
    c = hand_junction.conflicts[0]
    lane = c.opposing_lane
    j = dataclasses.replace(
        hand_junction,
        opposing_limits=((lane, ((300.0, 0.0, 20.0), (0.0, -30.0, 20.0))),),
        opposing_exit_limits=((lane, -30.0, 8.0),),
        opposing_decel_mps2=1.5,
    )
    seen = [(lane, 60.0, 16.0, 0.0)]
    ((_, _, flat),) = lane_windows(seen, hand_junction, 1.0, 1.0)
    ((_, _, slowed),) = lane_windows(seen, j, 1.0, 1.0)
    assert slowed.start_s == flat.start_s
    to_go = 60.0 + c.opposing_out_m + j.vehicle_length_m + 1.0
    extra = j.limit_slowed_s(lane, 60.0, to_go, 16.0) - to_go / 16.0
    assert extra > 0.1 and slowed.end_s == pytest.approx(flat.end_s + extra)
    # One seen slowing already is left to its own braking prediction.
    ((_, _, braking),) = lane_windows([(lane, 60.0, 16.0, -1.0)], j, 1.0, 1.0)
    ((_, _, braking_flat),) = lane_windows([(lane, 60.0, 16.0, -1.0)], hand_junction, 1.0, 1.0)
    assert braking == braking_flat


@pytest.mark.sumo
def test_the_map_reads_the_fall_from_the_network(fall) -> None:
    j = read_junction_map(Path(fall.network.net_file), fall)
    (lane,) = (c.opposing_lane for c in j.conflicts)
    assert lane in j.falling_limits
    ((_, start, limit),) = j.opposing_exit_limits
    assert start < 0.0 and limit == pytest.approx(8.33)
    assert j.opposing_decel_mps2 == fall.vehicle.comfort_decel_mps2
    off = fall.model_copy(
        update={"safety": fall.safety.model_copy(update={"opposing_slow_for_limits": False})}
    )
    assert read_junction_map(Path(fall.network.net_file), off).falling_limits == {}


@pytest.mark.sumo
def test_no_opposing_car_leaves_its_area_after_its_prediction(fall, tmp_path) -> None:
    """From SUMO's recorded opposing cars (150 veh/h/lane, seeds 3-5): every time a car
    that no car ahead holds back (Krauss's safe speed behind each one ahead, at its speed
    then, is above its own) and that then drives on freely (it neither stops for its red
    nor queues: never slower than the street holds it to) is seen at its own steady pace
    on its way, its rear leaves its area no later than predicted (it may leave sooner;
    never later; one closing on a car ahead is the car-following prediction's question).
    At constant speed through the junction most of them leave later than predicted."""
    spec = fall.with_volume(150.0)
    j = read_junction_map(Path(spec.network.net_file), spec)
    flat_map = dataclasses.replace(j, opposing_decel_mps2=0.0)
    (conflict,) = j.conflicts
    rows = []
    for seed in (3, 4, 5):
        out_dir = tmp_path / str(seed)
        run_episode(spec, strategy="base1", seed=seed, out_dir=out_dir)
        for r in pd.read_csv(out_dir / "opposing.csv").itertuples():
            place = j.opposing_to_stop_line(r.edge, int(r.lane), r.lane_pos_m)
            if place is not None:
                rows.append((f"{seed}/{r.vid}", r.time_s + 1e4 * seed, place[1], r.speed_mps))
    frame = pd.DataFrame(rows, columns=["vid", "t", "d", "v"]).sort_values(["vid", "t"])
    at_time = {t: list(zip(g["d"], g["v"], strict=True)) for t, g in frame.groupby("t")}
    follow = opposing_following(spec)
    assert follow is not None
    step = spec.simulation.step_length_s
    gone_at = conflict.opposing_out_m + j.vehicle_length_m
    checked = late_flat = 0
    for _, car in frame.groupby("vid"):
        t, d, v = (car[k].to_numpy() for k in ("t", "d", "v"))
        out = d <= -gone_at
        if not out.any() or out[0]:
            continue
        left = t[out.argmax()]
        # Free: never slower than the street's limit times its factor, a little less.
        free = v[: out.argmax()].min() >= 0.9 * v[0] * 8.33 / 19.44
        if not free:
            continue
        # (The first sighting has no speed change of its own to read: not counted steady.)
        accel = [math.nan, *((v[1:] - v[:-1]) / (t[1:] - t[:-1]))]
        # Held back at each sighting by a car ahead, at its speed then.
        held = [
            any(
                follow.safe_mps(d[i] - o - j.vehicle_length_m, vo) < v[i] + 1.0
                for o, vo in at_time[t[i]]
                if o < d[i]
            )
            for i in range(len(t))
        ]
        last = int(out.argmax())
        for k in range(len(t)):
            steady = abs(accel[k]) <= 1e-6 and v[k] >= 5.0
            if not steady or d[k] <= -conflict.opposing_in_m or d[k] > 200.0:
                continue
            if any(held[k:last]):
                continue  # closing on one ahead: the car-following prediction's question
            seen = [(conflict.opposing_lane, d[k], v[k], accel[k])]
            ((_, _, w),) = lane_windows(seen, j, 0.0, 0.0, t_ref_s=t[k])
            ((_, _, flat),) = lane_windows(seen, flat_map, 0.0, 0.0, t_ref_s=t[k])
            # One step's resolution of the recorded exit.
            assert left <= w.end_s + step + 1e-6, (car.vid.iloc[0], t[k], left, w.end_s)
            late_flat += left > flat.end_s + step + 1e-6
            checked += 1
    assert checked > 40 and late_flat > checked // 2, (checked, late_flat)


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base2", "situation-aware"])
def test_controllers_keep_the_envelope_before_a_slower_road(fall, network_dir, strategy) -> None:
    """Seeds 2301-2304 at 600 and 900 veh/h/lane (none used while building)."""
    assert_envelope_kept(fall, strategy, (600.0, 900.0), range(2301, 2305), network_dir)
