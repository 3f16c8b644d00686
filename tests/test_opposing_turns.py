"""Opposing vehicles that turn (``traffic.opposing_right_share``, ``opposing_left_share``):
the spec's checks, the draws, the merge area from the network's lanes, the envelope's
predictions, the truth metric's cut at the merge, and real SUMO episodes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from leftturn.config import ScenarioSpec, validate_scenario
from leftturn.errors import InputError
from leftturn.planning.conflicts import lane_windows
from leftturn.scenario.demand import OpposingVehicle, opposing_movements, opposing_stream


def turns_spec(right: float = 0.3, left: float = 0.2, volume: float = 800.0, **more):
    data = ScenarioSpec().model_dump()
    data["demand"]["opposing_volume_vphpl"] = volume
    data["traffic"] = {"opposing_right_share": right, "opposing_left_share": left}
    for section, values in more.items():
        data.setdefault(section, {}).update(values)
    return validate_scenario(data)


@pytest.fixture(scope="module")
def maps(network_dir: Path):
    """(roads, map without turns, map with right and left turns) of the Table I network."""
    from leftturn.scenario.build import ensure_network
    from leftturn.scenario.geometry import read_junction_map, study_roads
    from leftturn.scenario.roads import load_net

    plain = ScenarioSpec()
    net_file = ensure_network(plain, network_dir).net
    roads = study_roads(load_net(net_file), plain)
    return roads, read_junction_map(net_file, plain), read_junction_map(net_file, turns_spec())


# -- the spec -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("traffic", "more", "words"),
    [
        ({"opposing_right_share": 0.7, "opposing_left_share": 0.4}, {}, "at most 1"),
        ({"opposing_right_share": 1.2}, {}, "opposing_right_share"),
        ({"opposing_left_share": -0.1}, {}, "opposing_left_share"),
        ({"opposing_right_share": 0.2}, {"pedestrians": {"volume_pph": 300.0}}, "[pedestrians]"),
        ({"opposing_left_share": 0.2}, {"cooperation": {"cav_share": 0.5}}, "cav_share"),
    ],
)
def test_bad_opposing_shares_are_refused_naming_the_field(traffic, more, words) -> None:
    data = ScenarioSpec().model_dump()
    data["traffic"] = traffic
    for section, values in more.items():
        data.setdefault(section, {}).update(values)
    with pytest.raises(InputError) as err:
        validate_scenario(data)
    assert words in str(err.value) and "\n" not in str(err.value)


# -- the draws ----------------------------------------------------------------------------
def test_turn_draws_nest_across_shares_and_keep_the_stream(maps) -> None:
    """The same arrivals at every share; a vehicle that turns at 0.2 turns at 0.4; only a
    lane with that turn has turners; over the stream the share holds (binomial, 5 sigma)."""
    roads = maps[0]
    spec = turns_spec(0.0, 0.0)

    def stream(right: float, left: float) -> list[OpposingVehicle]:
        s = turns_spec(right, left)
        raw = opposing_stream(s, np.random.default_rng(11), roads.opposing_lanes)
        return opposing_movements(s, raw, roads, seed=11)

    none = opposing_stream(spec, np.random.default_rng(11), roads.opposing_lanes)
    assert opposing_movements(spec, none, roads, seed=11) is none
    low, high = stream(0.2, 0.1), stream(0.4, 0.1)
    assert [(v.vid, v.depart_s, v.lane) for v in low] == [(v.vid, v.depart_s, v.lane) for v in none]
    assert [(v.vid, v.depart_s, v.lane) for v in high] == [
        (v.vid, v.depart_s, v.lane) for v in none
    ]
    right_low = {v.vid for v in low if v.movement == "right"}
    right_high = {v.vid for v in high if v.movement == "right"}
    assert right_low < right_high
    turns = {(m, k) for m, k, *_ in roads.opposing_turns}
    assert all((v.movement, v.lane) in turns for v in high if v.movement != "through")
    for movement, share in (("right", 0.4), ("left", 0.1)):
        lane = next(k for m, k, *_ in roads.opposing_turns if m == movement)
        on = [v for v in high if v.lane == lane]
        n, k = len(on), sum(v.movement == movement for v in on)
        assert n > 100 and abs(k - share * n) < 5.0 * math.sqrt(n * share * (1 - share))
    # Another seed draws other turners.
    other = opposing_movements(turns_spec(0.2, 0.1), none, roads, seed=12)
    assert {v.vid for v in other if v.movement == "right"} != right_low


# -- the geometry -------------------------------------------------------------------------
def test_the_merge_area_is_read_from_the_lanes_past_the_crossings(maps) -> None:
    """The right turn from the outer opposing lane merges into the leader's turn road: its
    area lies along the leader's path beyond both lane crossings, and along the turner's
    path inside its turn. The left turn from the inner lane passes the leader's path by
    (no area) but slows its lane. Without turns the map is the paper's."""
    _, plain, turns = maps
    assert plain.turner_conflicts == () and plain.lane_turn_speeds == ()
    (merge,) = turns.turner_conflicts
    assert (merge.key, merge.movement, merge.opposing_lane) == (100, "right", 0)
    assert merge.leader_in_m > max(c.leader_in_m for c in turns.conflicts)
    assert 0.0 < merge.opposing_in_m < merge.opposing_out_m
    speeds = dict(turns.lane_turn_speeds)
    assert set(speeds) == {0, 1} and all(
        0.0 < v < turns.opposing_speed_mps for v in speeds.values()
    )
    assert turns.conflicts == plain.conflicts
    extra = {lane for lane, *_ in turns.opposing_places} - {
        lane for lane, *_ in plain.opposing_places
    }
    assert extra == {":C_3_0", "C2N_0", ":C_6_0", ":C_14_0", "C2S_0"}
    # A right-turner inside its turn is seen on its lane, by its distance along its path.
    assert turns.opposing_to_stop_line(":C_3", 0, 2.0) == (0, -2.0)
    assert plain.opposing_to_stop_line(":C_3", 0, 2.0) is None


# -- the envelope -------------------------------------------------------------------------
def test_a_vehicle_on_a_turning_lane_may_merge_and_the_one_behind_it_leaves_late(maps) -> None:
    """On the outer lane at 13 m/s: the first vehicle, 80 m out, is reckoned at the merge
    area as slowing to the turn's speed by its line (a known answer), and at the crossing as
    without turns (going straight on, nobody ahead slows it). One 20 m behind it leaves the
    crossing no sooner than slowing so allows; one 200 m behind, as without turns. A
    vehicle already slower than the turn is predicted as before."""
    from leftturn.planning.conflicts import behind_turner_m

    _, plain, turns = maps
    turn_mps = dict(turns.lane_turn_speeds)[0]
    length = turns.vehicle_length_m
    cars = [(0, 80.0, 13.0, 0.0), (0, 80.0 + 20.0 + length, 13.0, 0.0), (0, 300.0, 13.0, 0.0)]
    before = {d: w for _, d, w in lane_windows(cars, plain, 1.0, 1.0)}
    got: dict[int, dict[float, object]] = {}
    for key, d, w in lane_windows(cars, turns, 1.0, 1.0):
        got.setdefault(key, {})[d] = w
    assert set(got) == {0, 100}
    assert got[0][80.0] == before[80.0] and got[0][300.0] == before[300.0]
    behind = got[0][80.0 + 20.0 + length]
    assert 20.0 < behind_turner_m(13.0, turn_mps, 1.0, length) < 200.0
    assert behind.start_s == before[80.0 + 20.0 + length].start_s
    assert behind.end_s > before[80.0 + 20.0 + length].end_s
    # Known answer, the merge: at 13 m/s until it must brake at 1 m/s^2 to reach the turn's
    # speed at its line, then at that speed until its rear is 1 m past the area.
    (merge,) = turns.turner_conflicts
    brake_m = (13.0**2 - turn_mps**2) / 2.0
    late = (80.0 - brake_m) / 13.0 + (13.0 - turn_mps) / 1.0
    late += (merge.opposing_out_m + length + 1.0) / turn_mps
    assert got[100][80.0].end_s == pytest.approx(late)
    assert got[100][80.0].start_s > got[0][80.0].start_s
    slow = [(0, 80.0, 0.5 * turn_mps, 0.0), (0, 90.0 + length, 0.5 * turn_mps, 0.0)]
    plain_slow = [w for key, _, w in lane_windows(slow, plain, 1.0, 1.0)]
    assert [w for key, _, w in lane_windows(slow, turns, 1.0, 1.0) if key == 0] == plain_slow


def test_the_truth_cuts_a_turner_a_body_past_its_merge_only(maps) -> None:
    _, plain, turns = maps
    rows = pd.DataFrame(
        {
            "vid": ["opp0_1"] * 3 + ["opp1_2"] * 2,
            "edge": ["E2C", "C2N", "C2N", "C2W", "C2W"],
            "lane_pos_m": [390.0, 4.0, 30.0, 4.0, 30.0],
        }
    )
    from leftturn.metrics.safety import merged_cut

    assert merged_cut(rows, plain) is rows
    kept = merged_cut(rows, turns)
    assert list(kept["lane_pos_m"]) == [390.0, 4.0, 4.0, 30.0]


# -- real episodes ------------------------------------------------------------------------
@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["situation-aware", "base2"])
def test_turning_opposing_traffic_is_driven_and_the_turns_keep_the_margin(
    strategy: str, network_dir: Path
) -> None:
    """Right-turners merge into the turn road and left-turners turn, in SUMO, around the
    controlled leader, which keeps its margin by the recorded bodies (seeds 301-302 at
    800 veh/h/lane, 40% right, 20% left)."""
    from leftturn.experiment.episode import run_episode

    spec = turns_spec(0.4, 0.2)
    for seed in (301, 302):
        res = run_episode(spec, strategy=strategy, seed=seed, network_dir=network_dir)
        s = res.summary
        assert s["completed"] and s["safety_ok"], (seed, s.get("safety_violation"))
        assert s["collisions"] == 0 and s["opposing_forced_yields"] == 0
        assert s["leader_min_pet_s"] >= spec.safety.pet_margin_s
        opp = res.opposing
        assert {"C2N", "C2S", "C2W"} <= set(opp["edge"])  # they turned, both ways


@pytest.mark.sumo
def test_the_follower_still_drives_its_own_model_behind_the_leader(network_dir: Path) -> None:
    """Only a vehicle that merged in ahead caps a studied vehicle's command: with turns
    configured but none drawn (a share of 1e-9), the follower behind SUMO's leader drives
    exactly as without turns (its model's braking is what the study measures)."""
    from leftturn.experiment.episode import run_episode

    a = run_episode(turns_spec(0.0, 0.0), strategy="sumo", seed=7, network_dir=network_dir)
    b = run_episode(turns_spec(1e-9, 1e-9), strategy="sumo", seed=7, network_dir=network_dir)
    fa = a.trajectories[a.trajectories["vid"] == "follower"].reset_index(drop=True)
    fb = b.trajectories[b.trajectories["vid"] == "follower"].reset_index(drop=True)
    pd.testing.assert_frame_equal(fa, fb)
    assert a.summary["follower_abrupt_brakes"] == b.summary["follower_abrupt_brakes"]


# -- the sweep's dimensions ------------------------------------------------------------
def test_the_shares_are_sweep_dimensions_and_zero_is_the_plain_scenario() -> None:
    """``--opposing-right-share`` / ``--opposing-left-share`` (``opposing_right_shares``,
    ``opposing_left_shares``): each value its own scenario and column; a share of 0 is the
    scenario without turns, so its episodes are the plain ones (the same key)."""
    from leftturn.config import SweepSpec
    from leftturn.experiment.sweep import tasks_of

    plain = SweepSpec(volumes_vphpl=(600.0,), seeds=(1,), strategies=("base2",))
    swept = plain.model_copy(
        update={"dimensions": {"opposing_right_shares": (0.0, 0.3), "opposing_left_shares": (0.1,)}}
    )
    swept = SweepSpec.model_validate(swept.model_dump())
    tasks = tasks_of(swept)
    got = sorted(
        (s.traffic.opposing_right_share, s.traffic.opposing_left_share)
        for s in (ScenarioSpec.model_validate_json(t.scenario_json) for t in tasks)
    )
    assert got == [(0.0, 0.1), (0.3, 0.1)]
    zero = SweepSpec.model_validate(
        {**plain.model_dump(), "dimensions": {"opposing_right_shares": (0.0,)}}
    )
    assert [t.key for t in tasks_of(zero)] == [t.key for t in tasks_of(plain)]


@pytest.mark.sumo
def test_an_episode_reports_its_shares(network_dir: Path) -> None:
    from leftturn.experiment.episode import run_episode

    s = run_episode(turns_spec(0.3, 0.0), strategy="base2", seed=5, network_dir=network_dir).summary
    assert (s["opposing_right_share"], s["opposing_left_share"]) == (0.3, 0.0)
