"""Issue 13, pure logic: sweep dimensions, the level estimate, cooperative opposing
vehicles, weather. No SUMO (``tests/test_beyond_paper_sumo.py`` runs them on SUMO)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leftturn.config import (
    GRAVITY_MPS2,
    LIMITED_BY_FRICTION,
    WEATHER_PRESETS,
    IntentSpec,
    ScenarioSpec,
    SweepSpec,
    load_sweep,
    validate_scenario,
)
from leftturn.control.cooperative import (
    OpposingFleet,
    entry_time_s,
    latest_entry_s,
    yielding_speed_mps,
)
from leftturn.errors import InputError
from leftturn.experiment.rng import EpisodeRandom
from leftturn.experiment.sweep import episode_key, tasks_of
from leftturn.intent.level import LevelEstimator, level_of, quantile
from leftturn.sensing.v2v import GapRequest, LaneWindow
from leftturn.state import VehicleState

# -- sweep dimensions ----------------------------------------------------------------------


def test_a_sweep_without_dimensions_keeps_every_episode_key() -> None:
    spec = SweepSpec(volumes_vphpl=(600.0,), seeds=(1, 2))
    tasks = tasks_of(spec)
    scen = spec.scenario.with_volume(600.0).model_dump_json()
    old = {
        episode_key(scen, t.strategy, t.follower, t.seed, (t.leftturn_version, t.sumo_version))
        for t in tasks
    }
    assert {t.key for t in tasks} == old


def test_dimensions_multiply_the_episodes_and_set_the_scenario() -> None:
    spec = SweepSpec(
        volumes_vphpl=(600.0, 800.0),
        seeds=(1, 2),
        strategies=("situation-aware",),
        dimensions={"aggressiveness_levels": (0.0, 0.5, 1.0), "v2i_delays_s": (0.0, 0.5)},
    )
    tasks = tasks_of(spec)
    assert len(tasks) == spec.n_episodes() == 2 * 3 * 2 * 2
    assert len({t.key for t in tasks}) == len(tasks)
    # A dimension of the spectrum follower runs it.
    assert {t.follower for t in tasks} == {"spectrum"}
    seen = {
        (ScenarioSpec.model_validate_json(t.scenario_json).spectrum.level,
         ScenarioSpec.model_validate_json(t.scenario_json).v2i.delay_s)
        for t in tasks
    }  # fmt: skip
    assert seen == {(lv, d) for lv in (0.0, 0.5, 1.0) for d in (0.0, 0.5)}


def test_sweep_toml_lists_become_dimensions(tmp_path) -> None:
    f = tmp_path / "s.toml"
    f.write_text('seeds = [1]\ncav_shares = [0, 0.5, 0.5, 1]\nweathers = ["dry", "snow"]\n')
    notes: list[str] = []
    spec = load_sweep(f, {}, notes=notes.append)
    assert spec.dimensions == {"cav_shares": (0.0, 0.5, 1.0), "weathers": ("dry", "snow")}
    assert any("cav_shares" in n for n in notes)


@pytest.mark.parametrize(
    ("data", "needles"),
    [
        ({"aggressiveness_levels": [1.5]}, ("spectrum.level",)),
        ({"weathers": ["fog"]}, ("weather.preset",)),
        ({"v2i_losses": [1.0]}, ("v2i.loss",)),
        ({"cav_shares": ["half"]}, ("cav_shares", "not a number")),
        ({"aggressiveness_levels": [0.5], "followers": ["normal"]}, ("spectrum",)),
        ({"dimensions": {"humidity": [1]}}, ("humidity", "allowed")),
        ({"aggressiveness_levels": []}, ("at least one",)),
    ],
)
def test_bad_dimension_values_are_refused_naming_the_field(data, needles) -> None:
    with pytest.raises(InputError) as err:
        load_sweep(None, data)
    for n in needles:
        assert n in str(err.value)
    assert "\n" not in str(err.value)


# -- the level estimate --------------------------------------------------------------------


@settings(max_examples=80, deadline=None)
@given(
    xs=st.lists(st.floats(-8.0, 8.0), min_size=1, max_size=60),
    q=st.floats(0.0, 1.0),
)
def test_quantile_is_numpys(xs, q) -> None:
    assert quantile(sorted(xs), q) == pytest.approx(float(np.quantile(xs, q)), abs=1e-9)


def test_level_known_answers() -> None:
    assert level_of(1.5, 1.5, 2.5) == 0.0
    assert level_of(2.5, 1.5, 2.5) == 1.0
    assert level_of(2.0, 1.5, 2.5) == pytest.approx(0.5)
    assert level_of(0.3, 1.5, 2.5) == 0.0 and level_of(9.0, 1.5, 2.5) == 1.0


def test_the_estimate_reads_the_launch_quantile() -> None:
    est = LevelEstimator(IntentSpec())
    assert est.level is None
    # Nine readings at 1.5 and one at 2.5: the 0.9 quantile is 1.6 -> level 0.1.
    for a in [1.5] * 9 + [2.5]:
        est.update(a)
    assert est.level == pytest.approx(0.1)
    with pytest.raises(ValueError):
        IntentSpec(level_accel_careful_mps2=2.5, level_accel_aggressive_mps2=2.5)


# -- cooperative vehicles: kinematics ----------------------------------------------------


def test_latest_entry_known_answers() -> None:
    # 10 m/s to 6 m/s at 1 m/s^2: 4 s and 32 m, then 68 m at 6 m/s.
    assert latest_entry_s(0.0, 10.0, 100.0, 1.0, 6.0) == pytest.approx(4.0 + 68.0 / 6.0)
    # Too close to finish slowing: 10 t - t^2/2 = 18 -> t = 2.
    assert latest_entry_s(0.0, 10.0, 18.0, 1.0, 6.0) == pytest.approx(2.0)
    assert latest_entry_s(5.0, 10.0, 0.0, 1.0, 6.0) == 5.0


@settings(max_examples=150, deadline=None)
@given(
    v=st.floats(6.5, 16.0),
    dist=st.floats(5.0, 300.0),
    extra=st.floats(0.0, 1.0),
)
def test_the_yielding_speed_keeps_the_promise(v, dist, extra) -> None:
    free = dist / v
    latest = latest_entry_s(0.0, v, dist, 1.0, 6.0)
    target = free + extra * (latest - free)  # a feasible promise
    u = yielding_speed_mps(0.0, v, dist, target, 1.0, 6.0)
    assert 6.0 - 1e-9 <= u <= v
    assert entry_time_s(0.0, v, u, dist, 1.0) >= target - 1e-6


def _opposing(vid: str, to_stop_m: float, speed: float, lane: int = 1) -> VehicleState:
    # On the opposing approach E2C, whose length is the junction's opposing_approach_m.
    pos = 402.0 - to_stop_m
    return VehicleState(vid, "E2C", lane, pos, to_stop_m, 1.8, speed, math.nan, math.nan)


def _fleet(hand_junction, share: float = 1.0) -> OpposingFleet:
    spec = ScenarioSpec().with_dimensions({"cav_shares": share})
    return OpposingFleet(
        spec.cooperation,
        hand_junction,
        EpisodeRandom.from_seed(3).connected_draw,
        spec.conflict.buffers_m()[0],
        0.1,
        spec.safety.queue_speed_mps,
    )


def test_a_connected_vehicle_slows_for_the_window_then_is_released(hand_junction) -> None:
    fleet = _fleet(hand_junction)
    car = _opposing("opp1_7", 80.0, 12.0)
    ask = GapRequest(0.0, -10.0, -1.8, (LaneWindow(1, 6.0, 9.0), LaneWindow(0, 6.5, 9.5)))
    cmds, rel, _ = fleet.act(0.0, {car.vid: car}, ask)
    assert 12.0 - 0.1 - 1e-9 <= cmds[car.vid] < 12.0  # at most its comfort deceleration
    assert fleet.summary()["opposing_cooperated"] == 1
    # Much later, with nothing asked, past its promised time: back to its own driving.
    cmds, rel, _ = fleet.act(30.0, {car.vid: car._replace(lane_pos_m=350.0)}, None)
    assert rel == [car.vid] and not cmds


def test_a_vehicle_that_cannot_keep_out_drives_on(hand_junction) -> None:
    fleet = _fleet(hand_junction)
    # 12 m from the stop line at 12 m/s: it is in the area before it could slow enough.
    car = _opposing("opp1_7", 12.0, 12.0)
    cmds, rel, _ = fleet.act(
        0.0, {car.vid: car}, GapRequest(0.0, 0.0, 0.0, (LaneWindow(1, 0.5, 4.0),))
    )
    assert not cmds and not rel


def test_nobody_out_of_radio_range_or_unconnected_is_asked(hand_junction) -> None:
    car = _opposing("opp1_7", 80.0, 12.0)
    far = GapRequest(0.0, -2000.0, 0.0, (LaneWindow(1, 6.0, 9.0),))
    assert fleet_cmds(_fleet(hand_junction), car, far) == {}
    near = GapRequest(0.0, -10.0, 0.0, (LaneWindow(1, 6.0, 9.0),))
    assert fleet_cmds(_fleet(hand_junction, share=0.0), car, near) == {}


def fleet_cmds(fleet: OpposingFleet, car: VehicleState, ask: GapRequest) -> dict:
    return fleet.act(0.0, {car.vid: car}, ask)[0]


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(
        st.tuples(st.floats(1.0, 150.0), st.floats(0.0, 16.0), st.booleans()),
        min_size=1,
        max_size=30,
    )
)
def test_a_cooperating_vehicle_never_speeds_up(hand_junction, steps) -> None:
    fleet = _fleet(hand_junction)
    for k, (to_stop, v, asks) in enumerate(steps):
        t = 0.1 * k
        car = _opposing("opp1_3", to_stop, v)
        ask = GapRequest(t, 0.0, 0.0, (LaneWindow(1, t + 2.0, t + 5.0),)) if asks else None
        cmds, _, _ = fleet.act(t, {car.vid: car}, ask)
        if car.vid in cmds:
            assert v - 0.1 * 1.0 - 1e-9 <= cmds[car.vid] <= v


def test_connection_draws_are_seeded_and_order_free() -> None:
    a, b = EpisodeRandom.from_seed(5), EpisodeRandom.from_seed(5)
    ids = [f"opp{k % 2}_{k}" for k in range(50)]
    first = [a.connected_draw(v) for v in ids]
    assert first == [b.connected_draw(v) for v in reversed(ids)][::-1]
    assert all(0.0 <= u < 1.0 for u in first)
    share = np.mean([u < 0.5 for u in first])
    assert 0.25 < share < 0.75
    assert first != [EpisodeRandom.from_seed(6).connected_draw(v) for v in ids]


def test_the_older_streams_are_unchanged() -> None:
    rnd = EpisodeRandom.from_seed(11)
    traffic, sensors, v2i = np.random.SeedSequence(11).spawn(3)
    assert rnd.traffic.random() == np.random.default_rng(traffic).random()
    assert rnd.sensors.random() == np.random.default_rng(sensors).random()
    assert rnd.v2i.random() == np.random.default_rng(v2i).random()


def test_a_cooperator_slower_than_the_queue_speed_is_refused() -> None:
    with pytest.raises(InputError) as err:
        validate_scenario({"cooperation": {"min_speed_mps": 4.0}})
    assert "queue_speed_mps" in str(err.value)


# -- weather -------------------------------------------------------------------------------


def test_dry_weather_changes_nothing() -> None:
    spec = ScenarioSpec()
    assert spec.under_weather() == spec


@pytest.mark.parametrize("preset", ["wet", "snow"])
def test_friction_caps_every_limit_and_the_sensors_degrade(preset) -> None:
    spec = ScenarioSpec().with_dimensions({"weathers": preset})
    w = spec.under_weather()
    cap = WEATHER_PRESETS[preset]["friction"] * GRAVITY_MPS2
    for section, key in LIMITED_BY_FRICTION:
        given_value = getattr(getattr(spec, section), key)
        assert getattr(getattr(w, section), key) == min(given_value, cap)
    assert w.sensors.front_camera_range_m < spec.sensors.front_camera_range_m
    assert w.sensors.front_camera_distance_std_m > spec.sensors.front_camera_distance_std_m
    assert w.aggressive.headway_s > spec.aggressive.headway_s
    assert w.demand.speed_factor_mean < spec.demand.speed_factor_mean
    # The thresholds that define the metrics are not physics: they stay.
    assert w.metrics == spec.metrics
    assert w.weather.preset == preset


def test_no_release_while_the_cav_still_needs_the_lane(hand_junction) -> None:
    fleet = _fleet(hand_junction)
    car = _opposing("opp1_7", 80.0, 12.0)
    first = GapRequest(0.0, -10.0, -1.8, (LaneWindow(1, 6.0, 9.0),))
    fleet.act(0.0, {car.vid: car}, first)
    promised = fleet._not_before[car.vid]
    # Its promised time has passed, but the CAV now needs the lane until later: it holds
    # (no faster than it goes), it is not handed back to SUMO to speed up.
    slow = car._replace(speed_mps=7.0, lane_pos_m=402.0 - 40.0)
    later = GapRequest(promised, -10.0, -1.8, (LaneWindow(1, promised + 5.0, promised + 8.0),))
    cmds, rel, _ = fleet.act(promised + 0.1, {car.vid: slow}, later)
    assert rel == [] and cmds[car.vid] <= 7.0


def test_intervals_of_the_named_pages() -> None:
    from leftturn.report.named import mean_ci

    m, lo, hi, n = mean_ci(np.array([0.0, 1.0, 1.0, 1.0, np.nan]))
    assert (m, n) == (0.75, 4) and 0.0 < lo < m < hi < 1.0  # Wilson: inside [0, 1]
    skewed = np.array([0.1] * 45 + [60.0] * 5)
    m, lo, hi, _ = mean_ci(skewed)
    assert lo >= 0.1 and lo < m < hi  # a bootstrap never leaves the values' range
    assert mean_ci(skewed) == mean_ci(skewed)  # seeded: the same page every time


def test_a_kept_promise_delays_the_prediction_and_never_advances_it(hand_junction) -> None:
    from leftturn.planning.gaps import keep_promises, predicted_occupations
    from leftturn.sensing.v2v import YieldPromise

    seen = [(1, 60.0, 12.0, 0.0), (1, 120.0, 12.0, 0.0), (0, 61.0, 12.0, 0.0)]
    promise = YieldPromise(1, 61.2, 12.0, 10.0, 20.0)  # 0.1 s old: 1.2 m further then
    kept = keep_promises(seen, 10.1, [promise], hand_junction, 2.7, 6.0)
    assert kept[1:] == seen[1:]  # only the vehicle that promised
    occ = predicted_occupations(kept, 10.1, hand_junction, 2.7, 0.9)
    first = min(occ[1])
    assert first.start_s == pytest.approx(20.0)
    # It stays as long as a vehicle at 6 m/s would: from its front 2.7 m before the area
    # to its rear 0.9 m past it.
    c = next(c for c in hand_junction.conflicts if c.opposing_lane == 1)
    span = c.opposing_out_m - c.opposing_in_m
    assert first.end_s - first.start_s == pytest.approx((span + 4.8 + 2.7 + 0.9) / 6.0)
    # No vehicle where the promiser must be: nothing changes.
    far = YieldPromise(1, 90.0, 12.0, 10.0, 20.0)
    assert keep_promises(seen, 10.1, [far], hand_junction, 2.7, 6.0) == seen
    # A promise earlier than the vehicle would come anyway changes nothing.
    early = YieldPromise(1, 61.2, 12.0, 10.0, 11.0)
    assert keep_promises(seen, 10.1, [early], hand_junction, 2.7, 6.0) == seen


@pytest.mark.parametrize("committed", [False, True])
def test_a_slowed_promiser_is_released_unless_the_cav_turns_on_it(hand_junction, committed) -> None:
    fleet = _fleet(hand_junction)
    car = _opposing("opp1_7", 80.0, 12.0)
    ask = GapRequest(0.0, -10.0, -1.8, (LaneWindow(1, 6.0, 9.0),))
    fleet.act(0.0, {car.vid: car}, ask)
    assert car.vid in fleet._not_before
    # Its leader has slowed it to a crawl, 30 m from the line, while the CAV needs the lane.
    crawl = car._replace(speed_mps=3.0, lane_pos_m=402.0 - 30.0)
    turning = GapRequest(1.0, -5.0, -1.8, (LaneWindow(1, 6.0, 9.0),), committed)
    cmds, rel, promises = fleet.act(1.0, {car.vid: crawl}, turning)
    if committed:
        assert rel == [] and cmds[car.vid] <= 3.0 and promises  # kept to the end
    else:
        assert rel == [car.vid] and not promises  # the CAV reads it as a queue
