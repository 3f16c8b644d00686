"""[traffic]: approach traffic instead of the pair. Known answers for its metrics, the
arrivals' properties, the spec's checks, and real SUMO episodes on the Table I network."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leftturn.config import ScenarioSpec, validate_scenario
from leftturn.errors import InputError
from leftturn.metrics import traffic as tm
from leftturn.planning.following import safe_following_mps
from leftturn.provenance import scenario_hash
from leftturn.scenario.traffic import ApproachLanes, approach_traffic


def traffic_spec(opposing_vphpl: float = 800.0, **traffic) -> ScenarioSpec:
    data = ScenarioSpec().model_dump()
    data["demand"]["opposing_volume_vphpl"] = opposing_vphpl
    data["traffic"] = {"approach_volume_vphpl": 300.0, **traffic}
    return validate_scenario(data)


LANES = ApproachLanes(
    exits={"left": "C2N", "through": "C2E", "right": "C2S"},
    lanes={"left": (1,), "through": (0, 1), "right": (0,)},
    study_lane=1,
    entry_lanes=2,
    single_edge=True,
)


# -- the spec -----------------------------------------------------------------------------
def test_a_default_traffic_section_leaves_the_scenario_identity_alone() -> None:
    spec = ScenarioSpec()
    assert "traffic" not in spec.model_dump()
    assert scenario_hash(spec.model_dump_json()) == scenario_hash(
        validate_scenario({"traffic": {}}).model_dump_json()
    )
    assert "traffic" in traffic_spec().model_dump()


@pytest.mark.parametrize(
    ("traffic", "field"),
    [
        ({"left_share": 0.7, "right_share": 0.4}, "left_share + right_share"),
        ({"duration_s": 850.0}, "traffic.duration_s + traffic.clearance_s"),
        ({"cav_share": 1.5}, "traffic.cav_share"),
        ({"human_model": "idm"}, "traffic.human_model"),
    ],
)
def test_bad_traffic_values_are_refused_naming_the_field(traffic, field) -> None:
    with pytest.raises(InputError, match=field.replace("+", r"\+")):
        traffic_spec(**traffic)


# -- the arrivals -------------------------------------------------------------------------
def _draw(seed: int, **traffic):
    return approach_traffic(traffic_spec(**traffic), np.random.default_rng(seed), LANES)


def test_shares_only_move_thresholds_so_cavs_nest_and_arrivals_stay() -> None:
    low, high = _draw(4, cav_share=0.25), _draw(4, cav_share=0.5)
    assert [(v.depart_s, v.movement, v.lane) for v in low] == [
        (v.depart_s, v.movement, v.lane) for v in high
    ]
    cav_low = {v.vid[3:] for v in low if v.kind == "cav"}
    cav_high = {v.vid[3:] for v in high if v.kind == "cav"}
    assert cav_low < cav_high
    for v in high:
        assert v.vid.startswith("cav" if v.kind == "cav" else "hv")


def test_left_turners_use_the_study_lane_and_right_turners_the_right_lane() -> None:
    for v in _draw(7, left_share=0.4, right_share=0.2):
        if v.movement == "left":
            assert v.lane == 1 and v.lane_is_study
        if v.movement == "right":
            assert v.lane == 0 and not v.lane_is_study
        assert 90.0 <= v.depart_s < 90.0 + 600.0


def test_volume_and_shares_hold_over_seeds() -> None:
    """Over 40 seeds: the mean count per lane is the asked volume within 3 standard errors,
    and the left share the asked share within 3 standard errors."""
    spec = traffic_spec(left_share=0.3, right_share=0.1)
    counts, lefts = [], []
    for seed in range(40):
        vs = approach_traffic(spec, np.random.default_rng(1000 + seed), LANES)
        counts.append(len(vs))
        lefts += [v.movement == "left" for v in vs]
    expected = 2 * 300.0 * 600.0 / 3600.0  # two lanes, 600 s
    mean, se = np.mean(counts), np.std(counts, ddof=1) / math.sqrt(len(counts))
    assert abs(mean - expected) < 3 * se + 1.0
    share, n = np.mean(lefts), len(lefts)
    assert abs(share - 0.3) < 3 * math.sqrt(0.3 * 0.7 / n)


# -- the metrics' known answers -----------------------------------------------------------
def _rows(*rows):
    return pd.DataFrame(rows, columns=["time_s", "vid", "edge", "lane", "lane_pos_m", "speed_mps"])


def test_rear_end_ttc_is_gap_over_closing_speed() -> None:
    # Behind at 10 m/s, ahead at 0 m/s, 10 m bumper gap (front 14.8 m ahead, 4.8 m long).
    frame = _rows((1.0, "b", "e", 0, 100.0, 10.0), (1.0, "a", "e", 0, 114.8, 0.0))
    assert tm.rear_end_pairs(frame, 4.8, 1.5) == (1, pytest.approx(1.0))
    assert tm.rear_end_pairs(frame, 4.8, 0.9)[0] == 0
    # Not closing in, or on another lane: no conflict.
    opening = _rows((1.0, "b", "e", 0, 100.0, 5.0), (1.0, "a", "e", 0, 114.8, 8.0))
    assert tm.rear_end_pairs(opening, 4.8) == (0, math.inf)
    beside = _rows((1.0, "b", "e", 0, 100.0, 10.0), (1.0, "a", "e", 1, 114.8, 0.0))
    assert tm.rear_end_pairs(beside, 4.8)[0] == 0
    # A pair counts once however many steps it stays close.
    twice = pd.concat([frame, frame.assign(time_s=1.1)])
    assert tm.rear_end_pairs(twice, 4.8)[0] == 1


def test_throughput_counts_the_period_only() -> None:
    times = pd.Series([10.0, 20.0, 30.0, 400.0])
    assert tm.throughput_vph(times, 0.0, 360.0) == 30.0


def test_trips_read_sumo_tripinfo(tmp_path: Path) -> None:
    f = tmp_path / "t.xml"
    f.write_text(
        '<tripinfos><tripinfo id="hv1" depart="91.00" departDelay="2.50" arrival="140.00" '
        'timeLoss="7.25"/><tripinfo id="cav2" depart="95.00" departDelay="0.00" '
        'arrival="-1" timeLoss="3.00"/></tripinfos>'
    )
    t = tm.trips(f)
    assert list(t["vid"]) == ["hv1", "cav2"]
    assert list(tm.delay_s(t)) == [9.75, 3.0]
    assert list(t["arrived"]) == [True, False]


def test_safe_following_known_answers() -> None:
    # At the standstill gap behind a standing vehicle: stop.
    assert safe_following_mps(5.0, 0.0, 2.5, 1.5, 1.0, 2.5) == 0.0
    # Krauss: v_l + (g - v_l tau) / (v_mean / b + tau) = 10 + (20 - 10) / (10 / 2 + 1)
    assert safe_following_mps(10.0, 10.0, 22.5, 2.0, 1.0, 2.5) == pytest.approx(10 + 10 / 6)


@given(
    v=st.floats(0.0, 20.0),
    lead=st.floats(0.0, 20.0),
    gap=st.floats(0.0, 200.0),
    more=st.floats(0.1, 50.0),
)
def test_safe_following_is_never_negative_and_grows_with_the_gap(v, lead, gap, more) -> None:
    a = safe_following_mps(v, lead, gap, 1.5, 1.0, 2.5)
    b = safe_following_mps(v, lead, gap + more, 1.5, 1.0, 2.5)
    assert a >= 0.0 and b >= a - 1e-12


# -- real SUMO ----------------------------------------------------------------------------
SHORT = {"duration_s": 150.0, "clearance_s": 120.0, "cav_share": 0.6, "left_share": 0.4}


@pytest.fixture(scope="module")
def short_run(network_dir):
    from leftturn.experiment.episode import run_episode

    spec = traffic_spec(600.0, **SHORT)
    return spec, run_episode(spec, strategy="situation-aware", seed=5, network_dir=network_dir)


@pytest.mark.sumo
def test_a_traffic_episode_drives_every_left_turning_cav_and_keeps_the_envelope(short_run):
    spec, res = short_run
    s = res.summary
    vids = set(res.trajectories["vid"])
    assert vids and all(v.startswith(("cav", "hv")) for v in vids)
    assert "leader" not in vids and "follower" not in vids
    turners = {v for v in vids if v.startswith("cav")} & set(
        res.trajectories[res.trajectories["edge"] == "C2N"]["vid"]
    )
    assert s["controlled_turns"] >= 2
    # Every one turned, or is still queued at the end (counted, not dropped).
    assert len(turners) >= 2
    assert len(turners) + s["vehicles_unfinished"] >= s["controlled_turns"]
    for key in (
        "vehicles",
        "mean_delay_s",
        "p95_delay_s",
        "left_turn_throughput_vph",
        "abrupt_brakes_per_100_human",
        "rear_end_conflicts",
        "min_pet_s",
        "forced_yields",
        "collisions",
    ):
        assert key in s
    assert s["safety_ok"], s["safety_violation"]
    assert s["controlled_collisions"] == 0 and s["forced_yields"] == 0
    assert s["min_pet_s"] >= spec.safety.pet_margin_s
    assert s["mean_delay_s"] > 0.0 and s["p95_delay_s"] >= s["mean_delay_s"]


def _entries_with_the_path_taken(spec, res, junction):
    """(turner, vehicle ahead on its path, time) at each controlled turner's stop-line
    crossing, for every study-lane vehicle ahead still on the turn path then (a
    left-turner not yet on the turn road or a through vehicle whose rear is not clear of
    it), and how many crossings were looked at."""
    traj = res.trajectories
    line = junction.stop_line_route_m
    left_ids = set(traj[traj["edge"] == "C2N"]["vid"])
    # The study lane's vehicles: those that depart on it (W2C_1; lane changes are off).
    first = traj.groupby("vid").first()
    study = first[(first["edge"] == "W2C") & (first["lane"] == 1)].index
    taken, checked = [], 0
    for vid in sorted(v for v in left_ids if v.startswith("cav")):
        own = traj[traj["vid"] == vid]
        over = own[own["route_pos_m"] >= line]
        if over.empty:
            continue
        t = over["time_s"].iloc[0]
        at = traj[(traj["time_s"] == t) & (traj["route_pos_m"] > over["route_pos_m"].iloc[0])]
        at = at[at["vid"].isin(set(study))]
        for _, o in at.iterrows():
            rear = o["route_pos_m"] - spec.vehicle.length_m - line
            if o["vid"] in left_ids:
                on_path = not (o["edge"] == "C2N" or rear >= junction.turn_length_m)
            else:
                on_path = (o["edge"] == "W2C" or o["edge"].startswith(":")) and (
                    rear < junction.clear_s_m - 1e-6
                )
            if on_path:
                taken.append((vid, o["vid"], t))
        checked += 1
    return taken, checked


@pytest.mark.sumo
def test_a_controlled_turner_enters_only_once_the_vehicle_ahead_is_off_its_path(
    network_dir, junction
) -> None:
    """The closed stop line (``follow_through = false``): at the step a controlled turner
    crosses its stop line, every study-lane vehicle ahead of it is a left-turner already
    on the turn road or a through vehicle whose rear is clear of the turn path."""
    from leftturn.experiment.episode import run_episode

    spec = traffic_spec(600.0, **SHORT, follow_through=False)
    res = run_episode(spec, strategy="situation-aware", seed=5, network_dir=network_dir)
    taken, checked = _entries_with_the_path_taken(spec, res, junction)
    assert checked >= 2
    assert taken == []
    assert res.summary["turners_following_steps"] == 0


@pytest.mark.sumo
def test_a_cav_follows_only_a_committed_cav_through_its_gap_and_never_touches_it(
    short_run, junction
) -> None:
    """Following through (the default): a controlled turner enters while the vehicle
    ahead is on its path only behind a CAV turning left (one that told its course), and
    the recorded bodies along the shared path never overlap; every controlled turn keeps
    the margin by the truth (the envelope test above)."""
    spec, res = short_run
    taken, checked = _entries_with_the_path_taken(spec, res, junction)
    assert checked >= 2
    assert taken, "no turner followed another through its gap on this seed"
    assert res.summary["turns_followed_through"] >= 1
    traj = res.trajectories
    for vid, ahead, _ in taken:
        assert ahead.startswith("cav"), (vid, ahead)
        a = traj[traj["vid"] == ahead].set_index("time_s")["route_pos_m"]
        b = traj[traj["vid"] == vid].set_index("time_s")["route_pos_m"]
        both = pd.concat([a, b], axis=1, join="inner").dropna()
        gap = both.iloc[:, 0] - spec.vehicle.length_m - both.iloc[:, 1]
        assert (gap > 0.0).all(), (vid, ahead, float(gap.min()))


@pytest.mark.sumo
def test_a_traffic_episode_is_the_same_to_the_bit_for_the_same_seed(short_run, network_dir):
    from leftturn.experiment.episode import run_episode

    spec, first = short_run
    again = run_episode(spec, strategy="situation-aware", seed=5, network_dir=network_dir)
    pd.testing.assert_frame_equal(first.trajectories, again.trajectories)
    drop = {"wall_time_s", "turner_decision_median_s", "turner_decision_p99_s"}
    a = {k: v for k, v in first.summary.items() if k not in drop}
    b = {k: v for k, v in again.summary.items() if k not in drop}
    assert a == b


@pytest.mark.sumo
def test_at_a_cav_share_of_zero_every_strategy_sees_the_same_traffic(network_dir) -> None:
    from leftturn.experiment.episode import run_episode

    spec = traffic_spec(duration_s=90.0, cav_share=0.0)
    a = run_episode(spec, strategy="base1", seed=3, network_dir=network_dir)
    b = run_episode(spec, strategy="situation-aware", seed=3, network_dir=network_dir)
    assert a.summary["controlled_turns"] == b.summary["controlled_turns"] == 0
    pd.testing.assert_frame_equal(a.trajectories, b.trajectories)


def test_hcm_permitted_left_known_answers() -> None:
    # s_p = v e^(-v 4.5/3600) / (1 - e^(-v 2.5/3600)) at v = 1200 veh/h, by hand.
    by_hand = 1200 * math.exp(-1.5) / (1 - math.exp(-1200 * 2.5 / 3600))
    assert tm.hcm_permitted_saturation_vph(1200.0) == pytest.approx(by_hand)
    assert by_hand == pytest.approx(473.6, abs=0.1)
    # No opposing flow: one turner per follow-up headway.
    assert tm.hcm_permitted_saturation_vph(0.0) == pytest.approx(3600 / 2.5)
    assert tm.hcm_permitted_saturation_vph(1e-6) == pytest.approx(3600 / 2.5, rel=1e-3)
    # g_u / C of it, plus the sneakers of every cycle.
    cap = tm.hcm_permitted_capacity_vph(1200.0, 33.0, 66.0, 2.0)
    assert cap == pytest.approx(by_hand / 2 + 2 * 3600 / 66)
    # A deterministic queue: 600 veh/h arriving through 26 s of red, 1800 veh/h discharge.
    assert tm.queue_clearance_s(600.0, 1800.0, 26.0) == pytest.approx(13.0)


@given(st.floats(1.0, 3000.0), st.floats(1.0, 3000.0))
def test_hcm_saturation_falls_as_the_opposing_flow_grows(a, b) -> None:
    lo, hi = sorted((a, b))
    assert tm.hcm_permitted_saturation_vph(hi) <= tm.hcm_permitted_saturation_vph(lo) + 1e-9


def test_the_spectrum_draws_one_level_per_human_from_the_class_uniform() -> None:
    classes = _draw(9, aggressiveness="classes", aggressive_share=0.5)
    spectrum = _draw(9, aggressiveness="spectrum")
    levels = [v.level for v in spectrum]
    assert all(0.0 <= x < 1.0 for x in levels) and len(set(levels)) == len(levels)
    # The same uniforms: the class is the level's half at a share of 0.5.
    assert [v.aggressive for v in classes] == [v.level < 0.5 for v in spectrum]


@pytest.mark.sumo
def test_shared_lane_greens_are_counted_on_a_fixed_cycle(network_dir) -> None:
    from leftturn.experiment.episode import run_episode

    data = traffic_spec(600.0, duration_s=140.0, cav_share=0.5).model_dump()
    data["signal"]["mode"] = "fixed"
    spec = validate_scenario(data)
    s = run_episode(spec, strategy="situation-aware", seed=2, network_dir=network_dir).summary
    # A 66 s cycle from time 0 (40 s green): green at the period's start (90 s), then its
    # onsets at 132 s and 198 s before 230 s.
    assert s["shared_lane_greens"] == 3
    crossings = s["shared_lane_throughput_vph"] * 140.0 / 3600.0
    assert s["shared_lane_per_green"] == pytest.approx(crossings / 3)
    assert s["safety_ok"], s["safety_violation"]


def test_the_top_opposing_speed_is_the_fastest_road_the_opposing_stream_comes_along(
    hand_junction,
) -> None:
    """An unseen opposing vehicle beyond the coverage is assumed at the top speed: that of
    the fastest road upstream, not the approach's (Bad Hersfeld: 22 m/s off a 120 km/h
    road where 15 m/s was assumed, 0.38 s of PET)."""
    from dataclasses import replace

    from leftturn.planning.gaps import opposing_top_speed_mps

    spec = ScenarioSpec()
    factor = spec.demand.speed_factor_max
    assert opposing_top_speed_mps(spec, hand_junction) == pytest.approx(13.4 * factor)
    faster = replace(hand_junction, opposing_road_speed_mps=33.33)
    assert opposing_top_speed_mps(spec, faster) == pytest.approx(33.33 * factor)
    slower = replace(hand_junction, opposing_road_speed_mps=8.0)
    assert opposing_top_speed_mps(spec, slower) == pytest.approx(13.4 * factor)


def test_the_penetration_study_sweeps_the_share_per_approach_volume_never_pooled() -> None:
    from leftturn.experiment.studies import PENETRATION, SHARES

    parts = PENETRATION.parts((1, 2), (600.0, 900.0), ScenarioSpec())
    assert [p.sweep.scenario.traffic.approach_volume_vphpl for p in parts] == [300.0, 500.0]
    for p in parts:
        assert p.x == "traffic_cav_share"
        assert p.sweep.dimensions == {"traffic_cav_shares": SHARES}
        assert set(p.sweep.strategies) == {"base1", "base2", "situation-aware"}
        assert p.sweep.volumes_vphpl == (600.0, 900.0)


def test_the_safety_table_reads_the_traffic_columns() -> None:
    from leftturn.report.named import derived_columns, safety_rows

    episodes = pd.DataFrame(
        {
            "traffic_cav_share": [0.5, 0.5, 1.0],
            "status": ["ok", "failed", "ok"],
            "collisions": [0, 1, 0],
            "controlled_collisions": [0, 1, 0],
            "forced_yields": [0, 2, 0],
            "min_pet_s": [1.4, 0.8, 2.0],
            "controlled_turns": [3, 4, 5],
            "safety_ok": [True, False, True],
        }
    )
    rows = safety_rows(derived_columns(episodes), "traffic_cav_share").set_index(
        "traffic_cav_share"
    )
    assert rows.loc[0.5, "forced yields"] == 2 and rows.loc[0.5, "min PET (s)"] == 0.8
    assert rows.loc[0.5, "controlled turns"] == 7 and rows.loc[0.5, "controlled collisions"] == 1
    assert rows.loc[1.0, "safe share"] == 1.0 and rows.loc[0.5, "safe share"] == 0.5
