"""A faster road before the junction: the opposing approach is a 30 km/h street up to a
priority node 60 m before the signal and a 50 km/h road from there (``tests/data/rise.*``,
built with netconvert). SUMO's drivers keep their speed factor, so a car at its own pace
on the street speeds up by the limits' ratio on the road; predicted at constant speed it
comes ~3 s early. Found on Bad Hersfeld's OSM import in traffic (PET 0.79 s); on this
network the CAV kept 0.49 s and 0.00 s on seeds 2 and 4 at 600 veh/h/lane before the
prediction knew the road ahead."""

from __future__ import annotations

from pathlib import Path

import pytest
from tests.conftest import assert_envelope_kept, plain_net, scenario_on

from leftturn.config import ScenarioSpec
from leftturn.experiment.episode import run_episode
from leftturn.planning.conflicts import lane_windows, occupation_window
from leftturn.scenario.geometry import read_junction_map


@pytest.fixture(scope="module")
def rise(tmp_path_factory) -> ScenarioSpec:
    net = plain_net(tmp_path_factory.mktemp("rise"), "rise")
    return scenario_on(net, opposing="M2C")


def test_a_car_speeding_up_ahead_enters_as_early_as_that_brings_it() -> None:
    """Known answer: 100 m before its line at 8 m/s, its area 10 m past it; 20 m on it
    speeds up at 2 m/s^2 to 12 m/s: 2.5 s, then 2 s over 20 m, then 70 m at 12 m/s."""
    args = (100.0, 8.0, 0.0, 10.0, 12.0, 5.0, 0.0, 0.0)
    flat = occupation_window(*args)
    up = occupation_window(*args, speed_up=(20.0, 12.0, 2.0))
    assert flat is not None and up is not None
    assert flat.start_s == pytest.approx(110.0 / 8.0)
    assert up.start_s == pytest.approx(2.5 + 2.0 + 70.0 / 12.0)
    # It leaves no sooner than at constant speed (the cautious side of a gap after it).
    assert up.end_s == flat.end_s
    # A faster road beyond its area changes nothing; nor one it is already as fast as.
    assert occupation_window(*args, speed_up=(115.0, 12.0, 2.0)) == flat
    assert occupation_window(*args, speed_up=(20.0, 8.0, 2.0)) == flat


@pytest.mark.sumo
def test_the_map_reads_the_rise_from_the_network(rise) -> None:
    j = read_junction_map(Path(rise.network.net_file), rise)
    (lane,) = (c.opposing_lane for c in j.conflicts)
    assert lane in j.rising_limits
    back = 20.0
    # On the street, 100 m out: the road begins where the opposing edge does, 50 over
    # 30 km/h.
    ahead, ratio = j.speed_up(lane, 100.0, 120.0, back)
    assert ahead == pytest.approx(100.0 - j.opposing_edge_m, abs=1.0)
    assert ratio == pytest.approx(13.89 / 8.33)
    # Just onto the road it may still be on its way up: its present limit is the street's.
    ahead, ratio = j.speed_up(lane, 50.0, 70.0, back)
    assert ahead <= 0.0 and ratio == pytest.approx(13.89 / 8.33)
    # Well past the rise, and on the Table I network (one limit throughout): nothing.
    assert j.speed_up(lane, 20.0, 40.0, back) is None


@pytest.mark.sumo
def test_no_opposing_car_enters_before_its_prediction(rise, tmp_path) -> None:
    """From SUMO's recorded opposing cars (600 veh/h/lane, seed 2): every time a car is
    seen on its way, at its speed and acceleration then, its front reaches its area no
    sooner than predicted (a car can come later, stopping for its red or behind another;
    never earlier). Only cars seen moving at a steady speed are checked: one slowing for
    its red that then pulls away on green is a different prediction's question. At
    constant speed the cars that sped up on the road came up to 3 s sooner."""
    spec = rise.with_volume(600.0)
    run_episode(spec, strategy="base1", seed=2, out_dir=tmp_path)
    import pandas as pd

    j = read_junction_map(Path(spec.network.net_file), spec)
    (conflict,) = j.conflicts
    opp = pd.read_csv(tmp_path / "opposing.csv")
    rows = []
    for r in opp.itertuples():
        place = j.opposing_to_stop_line(r.edge, int(r.lane), r.lane_pos_m)
        if place is not None:
            rows.append((r.vid, r.time_s, place[1], r.speed_mps))
    frame = pd.DataFrame(rows, columns=["vid", "t", "d", "v"]).sort_values(["vid", "t"])
    checked = sped = 0
    for _, car in frame.groupby("vid"):
        t, d, v = (car[k].to_numpy() for k in ("t", "d", "v"))
        inside = d <= -conflict.opposing_in_m
        if not inside.any() or inside[0]:
            continue
        arrival = t[inside.argmax()]
        accel = [0.0, *((v[1:] - v[:-1]) / (t[1:] - t[:-1]))]
        for k in range(len(t)):
            steady = abs(accel[k]) <= 1e-6 and v[k] >= 1.0
            if not steady or d[k] <= -conflict.opposing_in_m or d[k] > 150.0:
                continue  # at its own pace, on its way
            (_, _, w), = lane_windows(
                [(conflict.opposing_lane, d[k], v[k], accel[k])], j, 0.0, 0.0,
                top_speed_mps=j.opposing_road_speed_mps * spec.demand.speed_factor_max,
                t_ref_s=t[k],
            )  # fmt: skip
            # One step's resolution of the recorded arrival.
            step = spec.simulation.step_length_s
            assert arrival >= w.start_s - step - 1e-6, (car.vid.iloc[0], t[k])
            checked += 1
        sped += v.max() > 1.2 * v[0] and v[0] > 5.0
    assert checked > 100 and sped > 3


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base2", "situation-aware"])
def test_controllers_keep_the_envelope_before_a_faster_road(rise, network_dir, strategy) -> None:
    """Seeds 2 and 4 at 600 veh/h/lane (the CAV's 0.49 s and 0.00 s at constant speed)."""
    for seed in (2, 4):
        s = run_episode(
            rise.with_volume(600.0), strategy=strategy, seed=seed, network_dir=network_dir
        ).summary
        assert s["completed"] and s["safety_ok"], (seed, s["safety_violation"])
        assert s["leader_min_pet_s"] >= rise.safety.pet_margin_s


@pytest.mark.sumo
@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["base1", "base2", "situation-aware"])
def test_every_controller_keeps_the_envelope_on_the_rise(rise, network_dir, strategy) -> None:
    """Seeds 2201-2210 at 600 and 900 veh/h/lane (20 episodes per strategy, none used
    while building): safe by the bodies, and the PET at or above the margin."""
    assert_envelope_kept(rise, strategy, (600.0, 900.0), range(2201, 2211), network_dir)
