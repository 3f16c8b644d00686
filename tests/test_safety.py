"""The safety envelope and its truth metrics: known answers on hand-made traces, the
widening of predictions with uncertainty, the camera tracker and the localiser, and, on
real SUMO, every controller kept inside the envelope with strict opposing drivers."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.metrics import safety
from leftturn.planning.gaps import (
    Uncertainty,
    kinematic_offsets,
    predicted_occupations,
    time_to_travel_s,
)
from leftturn.scenario.geometry import ConflictPoint, JunctionMap, area_half_extent_m
from leftturn.scenario.network import OPPOSING_EDGE
from leftturn.scenario.roads import Roads
from leftturn.sensing.localisation import Localiser
from leftturn.sensing.sensors import Detection, EgoReading, FrontReading
from leftturn.sensing.tracking import DetectionTracker
from leftturn.state import PersonSighting

H = 1.0  # conflict-area half extent of the hand-made junction, m
L = 4.8


def toy_junction() -> JunctionMap:
    """A hand-built map: the stop line 100 m down the corridor, two crossings."""
    return JunctionMap(
        stop_line_route_m=100.0,
        center_xy=(0.0, 0.0),
        turn_path=((0.0, 0.0), (10.0, 10.0)),
        turn_length_m=18.0,
        turn_speed_mps=9.0,
        through_length_m=20.0,
        conflicts=(
            ConflictPoint(
                opposing_lane=1, order=1, leader_s_m=8.0, opposing_s_m=8.0, half_extent_m=H
            ),
            ConflictPoint(
                opposing_lane=0, order=2, leader_s_m=12.0, opposing_s_m=6.0, half_extent_m=H
            ),
        ),
        clear_s_m=6.0,
        opposing_approach_m=400.0,
        opposing_via=((0, ":C_4_0"), (1, ":C_4_1")),
        leader_via=(":C_13_0",),
        follower_via=(":C_14_0",),
        approach_lane_index=1,
        minor_speed_mps=7.0,
        major_speed_mps=13.4,
        vehicle_length_m=L,
        vehicle_width_m=1.8,
        roads=Roads("C", "W2C", "C2N", "C2E", OPPOSING_EDGE, "C2W", 1, (0, 1), "C", 3, 2),
        lane_width_m=3.6,
    )


def traces(leader_speed: float, opp_speed: float, opp_start_s: float, dt: float = 0.1):
    """The leader crossing its stop line at t = 0 at constant speed, and one opposing car
    on lane 1 whose front reaches its stop line at ``opp_start_s``."""
    t = np.round(np.arange(-5.0, 15.0, dt), 6)
    lead = pd.DataFrame({"time_s": t, "vid": "leader", "route_pos_m": 100.0 + leader_speed * t})
    s_opp = opp_speed * (t - opp_start_s)  # past the opposing stop line
    rows = []
    for tk, sk in zip(t, s_opp, strict=True):
        if sk < 0:
            rows.append((tk, "opp1_0", OPPOSING_EDGE, 1, 400.0 + sk, opp_speed))
        else:
            rows.append((tk, "opp1_0", ":C_4", 1, sk, opp_speed))
    opp = pd.DataFrame(rows, columns=["time_s", "vid", "edge", "lane", "lane_pos_m", "speed_mps"])
    return lead, opp


def test_forced_yield_counts_only_braking_for_the_leader() -> None:
    j = toy_junction()
    lead, opp = traces(leader_speed=5.0, opp_speed=10.0, opp_start_s=4.0)
    areas = safety.area_occupations(lead, safety.opposing_paths(opp, j), j)
    assert safety.forced_yields(areas, safety.opposing_paths(opp, j), j, 2.0, 3.0, 60.0) == 0
    braking = opp.copy()
    # It brakes at 3 m/s^2 for 1 s from t = 1 s, 30 m before the area: a forced yield.
    mask = (braking["time_s"] > 1.0) & (braking["time_s"] <= 2.0)
    braking.loc[mask, "speed_mps"] = 10.0 - 3.0 * (braking.loc[mask, "time_s"] - 1.0)
    braking.loc[braking["time_s"] > 2.0, "speed_mps"] = 7.0
    assert safety.forced_yields(areas, safety.opposing_paths(braking, j), j, 2.0, 3.0, 60.0) == 1
    # The same braking long before the leader comes is not the leader's doing.
    assert (
        safety.forced_yields(areas, safety.opposing_paths(braking, j), j, 2.0, 0.0, 60.0) == 1
    )  # it occupies then
    early = braking.assign(time_s=braking["time_s"] - 30.0)
    lead_late = lead.assign(time_s=lead["time_s"])
    areas_late = safety.area_occupations(lead_late, safety.opposing_paths(early, j), j)
    assert safety.forced_yields(areas_late, safety.opposing_paths(early, j), j, 2.0, 3.0, 60.0) == 0


def test_violations_name_what_broke() -> None:
    ok = {"controlled_collisions": 0, "opposing_forced_yields": 0, "leader_min_pet_s": 1.5}
    assert safety.violations(ok, 1.0, True) == []
    bad = {**ok, "leader_min_pet_s": 0.4, "opposing_forced_yields": 2}
    msgs = safety.violations(bad, 1.0, True)
    assert len(msgs) == 2 and "0.40 s below the 1 s margin" in msgs[1]
    # SUMO's own driver is not ours: only collisions of our vehicles count then.
    assert safety.violations(bad, 1.0, False) == []


def test_area_half_extent() -> None:
    assert area_half_extent_m(1.8, 1.0) == pytest.approx(0.9)
    # Skewed: longer along the path (0.9 / sin + 0.9 cos / sin).
    assert area_half_extent_m(1.8, 0.5) == pytest.approx(0.9 / 0.5 + 0.9 * math.sqrt(0.75) / 0.5)


@settings(max_examples=200, deadline=None)
@given(
    d=st.floats(-5.0, 200.0),
    v=st.floats(0.5, 16.0),
    pos=st.floats(0.0, 3.0),
    spd=st.floats(0.0, 1.0),
    drift=st.floats(0.0, 1.0),
)
def test_uncertainty_only_widens(d, v, pos, spd, drift) -> None:
    """Property: an uncertain prediction's window contains the exact one, and grows with
    every error source."""
    j = toy_junction()
    exact = predicted_occupations([(1, d, v, 0.0)], 0.0, j, 2.7, 1.5)[1]
    unc = Uncertainty(pos, spd, 3.0, drift)
    wide = predicted_occupations([(1, d, v, 0.0)], 0.0, j, 2.7, 1.5, uncertainty=unc)[1]
    assert len(exact) == len(wide)
    for a, b in zip(exact, wide, strict=True):
        assert b.start_s <= a.start_s + 1e-12 and b.end_s >= a.end_s - 1e-12


def test_uncertainty_known_answer() -> None:
    u = Uncertainty(position_std_m=1.0, speed_std_mps=0.5, sigmas=3.0, drift_mps2=0.2)
    # 4 s ahead: 3 * hypot(1, 2) + 0.1 * 16 = 6.708 + 1.6 m, at 10 m/s.
    assert u.widen_s(4.0, 10.0) == pytest.approx((3.0 * math.hypot(1.0, 2.0) + 1.6) / 10.0)


def test_kinematic_offsets_known_answer() -> None:
    j = toy_junction()
    off = kinematic_offsets(j, 1.0, 2.0, 8.0, 2.7, 1.5)
    # Area 1 (8 - H = 7 m past the line on this map without lane shapes) entered when the
    # front is 7 - 2.7 = 4.3 m past the line, from 1 m/s at 2 m/s^2.
    assert off[1].start_s == pytest.approx((-1.0 + math.sqrt(1.0 + 4.0 * 4.3)) / 2.0)
    assert time_to_travel_s(100.0, 8.0, 2.0, 8.0) == pytest.approx(12.5)


def test_tracker_filters_camera_noise() -> None:
    """Over 400 frames of one car at constant speed, the tracked speed error is well below
    the camera's, and close to the tracker's own settled estimate (seeded)."""
    rng = np.random.default_rng(7)
    tr = DetectionTracker(position_std_m=1.0, speed_std_mps=0.5)
    pos_std, speed_std = tr.steady_std(0.1)
    errs = []
    for k in range(400):
        t = k * 0.1
        true_d = 180.0 - 12.0 * t
        det = Detection(1, true_d, true_d + rng.normal(0, 1.0), 12.0 + rng.normal(0, 0.5))
        out = tr.update(FrontReading(t, (det,)))
        if k > 100:
            errs.append(out.detections[0].speed_mps - 12.0)
    assert np.std(errs) < 0.5 * 0.5
    assert np.std(errs) < 2.0 * speed_std and pos_std < 1.0


def test_tracker_keeps_two_cars_apart_and_passes_exact_frames() -> None:
    tr = DetectionTracker(position_std_m=0.5, speed_std_mps=0.3)
    for k in range(50):
        t = k * 0.1
        dets = (Detection(0, 0, 100 - 10 * t, 10.0), Detection(0, 0, 130 - 10 * t, 10.0))
        out = tr.update(FrontReading(t, dets))
    assert sorted(round(d.to_stop_line_m) for d in out.detections) == [51, 81]
    exact = DetectionTracker(0.0, 0.0)
    frame = FrontReading(0.0, (Detection(1, 5.0, 5.0, 3.0),))
    assert exact.update(frame) is frame


def test_trackers_shared_gains_give_what_each_track_computes_alone() -> None:
    """The trackers compute a covariance's prediction and gain once and share them among
    tracks (cars that enter and leave view at different frames, people too): the tracked
    frames are the same floats as with both computed afresh for every track at every frame
    (seeded)."""
    from leftturn.sensing.tracking import PeopleTracker

    rng = np.random.default_rng(3)
    cars = [DetectionTracker(1.0, 0.5) for _ in range(2)]
    walkers = [PeopleTracker(1.0, 0.5) for _ in range(2)]
    for k in range(120):
        t = 0.1 * k + (0.05 if k > 60 else 0.0)  # one uneven frame interval
        dets = tuple(
            Detection(
                lane,
                vid,
                150.0 - 12.0 * t + 40 * vid + rng.normal(0, 1.0),
                12.0 + rng.normal(0, 0.5),
            )  # fmt: skip
            for lane, vid in ((0, 0), (1, 1), (0, 2))
            if vid != 2 or 30 <= k < 90
        )
        people = tuple(
            PersonSighting(
                f"p{i}",
                1.3 * t + rng.normal(0, 1.0),
                i + rng.normal(0, 1.0),
                max(1.3 + rng.normal(0, 0.5), 0.0),
                90.0,
            )  # fmt: skip
            for i in range(3)
            if i != 1 or k >= 20
        )
        cars[1]._gains.clear()
        cars[1]._predicted.clear()
        walkers[1]._gains.clear()
        a, b = (c.update(FrontReading(t, dets)) for c in cars)
        assert a == b
        pa, pb = (w.update(t, people) for w in walkers)
        assert pa == pb
    assert cars[0]._gains and walkers[0]._gains


def test_localiser_speed_wanders_far_less_than_raw_readings() -> None:
    """A controller that holds its speed by commanding what it reads: with raw readings the
    speed is a random walk of the sensor's full error per step; through the localiser (fed
    its commands) the walk is several times smaller. 20 seeds, 300 steps each."""

    def wander(filtered: bool, seed: int) -> float:
        rng = np.random.default_rng(seed)
        loc = Localiser(gps_std_m=0.5, speed_std_mps=0.2)
        v_true, cmd = 10.0, None
        for k in range(300):
            z = v_true + rng.normal(0, 0.2)
            reading = EgoReading(k * 0.1, k + rng.normal(0, 0.5), 0, 0, z, 0.0)
            cmd = loc.update(reading, cmd).speed_mps if filtered else z
            v_true = cmd
        return abs(v_true - 10.0)

    raw = np.mean([wander(False, s) for s in range(20)])
    filt = np.mean([wander(True, s) for s in range(20)])
    assert filt < 0.4 * raw
    assert Localiser(0.5, 0.2).steady_position_std_m(0.1) < 0.5
    assert Localiser(0.0, 0.0).steady_position_std_m(0.1) == 0.0


@pytest.mark.sumo
@pytest.mark.parametrize("noise", ["perfect", "realistic"])
def test_every_controller_keeps_the_envelope_with_strict_opposing(tmp_path, noise) -> None:
    """Real SUMO, strict opposing drivers (they do not give way inside the junction): every
    strategy, 2 unseen seeds at 1000 veh/h/lane, perfect sensors and the realistic noise
    preset: no collision, no forced yield, PET at or above the margin."""
    from leftturn.config import SafetySpec, ScenarioSpec, SweepSpec, with_noise
    from leftturn.experiment.sweep import run_sweep
    from leftturn.store.sqlite import ResultsStore

    base = ScenarioSpec(safety=SafetySpec(strict_opposing=True))
    spec = SweepSpec(
        volumes_vphpl=(1000.0,),
        seeds=(501, 502),
        strategies=("base1", "base2", "situation-aware"),
        scenario=with_noise(base, noise),
    )
    db = tmp_path / "r.sqlite"
    with ResultsStore(db) as store:
        run_sweep(spec, store, workers=2)
        eps = store.episodes()
    assert len(eps) == 6
    assert (eps["status"] == "ok").all(), eps[eps["status"] != "ok"][["strategy", "seed", "error"]]
    assert (eps["controlled_collisions"] == 0).all()
    assert (eps["opposing_forced_yields"] == 0).all()
    assert (eps["leader_min_pet_s"] >= base.safety.pet_margin_s).all()


def test_strict_mode_is_written_into_every_opposing_vehicle(tmp_path) -> None:
    """Strict opposing drivers ignore the leader alone (SUMO reads the ignore list from
    each vehicle, not from its type): they still give way to the human follower."""
    from leftturn.config import SafetySpec, ScenarioSpec
    from leftturn.scenario.demand import LEADER_ID, OpposingVehicle, write_routes
    from leftturn.scenario.roads import Chain, Corridor

    fleet = [OpposingVehicle(f"opp{k}_1", 5.0 + k, k, 1.0) for k in (0, 1)]
    ignore = f'<param key="junctionModel.ignoreIDs" value="{LEADER_ID}"/>'
    for strict in (False, True):
        spec = ScenarioSpec(safety=SafetySpec(strict_opposing=strict))
        roads = Roads("C", "W2C", "C2N", "C2E", "E2C", "C2W", 1, (0, 1), "C", 3, 2)
        entry = Corridor(Chain(("W2C_1",), (347.0,)), 10.0, 337.0)
        text = write_routes(spec, fleet, tmp_path / "r.rou.xml", entry, 0.0, roads).read_text()
        assert text.count(ignore) == (len(fleet) if strict else 0)
        blocks = text.split("<vehicle ")[1:]
        for block in blocks:
            assert (ignore in block) is (strict and block.startswith('id="opp'))
        assert "jmIgnoreJunctionFoeProb" not in text
