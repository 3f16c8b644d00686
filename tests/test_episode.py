"""One episode on real SUMO: completion, recording, determinism and paired seeds."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from leftturn.experiment.episode import opposing_on_approach, run_episode
from leftturn.scenario.roads import Roads

ROADS = Roads("C", "W2C", "C2N", "C2E", "E2C", "C2W", 1, (0, 1), "C", 3, 2)

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def first(spec, network_dir):
    return run_episode(spec.with_volume(800), seed=3, network_dir=network_dir)


def test_episode_completes_and_measures(first) -> None:
    s = first.summary
    assert s["completed"] is True
    assert s["collisions"] == 0
    # Leader covers at least the 337 m approach plus the turn, at no more than the limit.
    assert s["leader_travel_time_s"] >= 337.0 / 13.4
    assert s["follower_travel_time_s"] >= 337.0 / 13.4
    traj = first.trajectories
    assert set(traj["vid"]) == {"leader", "follower"}
    lead = traj[traj["vid"] == "leader"]
    assert lead["route_pos_m"].iloc[0] == pytest.approx(0.0)
    assert (lead["route_pos_m"].diff().dropna() >= -1e-9).all()
    assert lead["edge"].iloc[-1] == "C2N"
    assert traj[traj["vid"] == "follower"]["edge"].iloc[-1] == "C2E"
    fol = traj[traj["vid"] == "follower"]
    assert fol["time_s"].iloc[0] - lead["time_s"].iloc[0] == pytest.approx(8.0)
    assert not first.opposing.empty


def test_same_seed_same_bits(first, spec, network_dir) -> None:
    again = run_episode(spec.with_volume(800), seed=3, network_dir=network_dir)
    pd.testing.assert_frame_equal(first.trajectories, again.trajectories, check_exact=True)
    pd.testing.assert_frame_equal(first.opposing, again.opposing, check_exact=True)


def test_other_seed_other_traffic(first, spec, network_dir) -> None:
    other = run_episode(spec.with_volume(800), seed=4, network_dir=network_dir)
    a = opposing_on_approach(first.opposing, ROADS).drop_duplicates("vid")
    b = opposing_on_approach(other.opposing, ROADS).drop_duplicates("vid")
    assert not a[["time_s", "vid", "lane_pos_m"]].equals(b[["time_s", "vid", "lane_pos_m"]])


def test_traci_gives_the_same_results(first, spec, network_dir) -> None:
    via_traci = run_episode(spec.with_volume(800), seed=3, backend="traci", network_dir=network_dir)
    pd.testing.assert_frame_equal(first.trajectories, via_traci.trajectories, check_exact=True)


def test_out_writes_trajectories_and_sumo_outputs(spec, tmp_path: Path) -> None:
    res = run_episode(spec.with_volume(600), seed=1, out_dir=tmp_path)
    for name in (
        "trajectories.csv",
        "opposing.csv",
        "tripinfo.xml",
        "fcd.xml",
        "scenario.sumocfg",
        "net.net.xml",
        "routes.rou.xml",
        "summary.json",
    ):
        assert (tmp_path / name).is_file(), name
    back = pd.read_csv(tmp_path / "trajectories.csv")
    assert len(back) == len(res.trajectories)


def test_time_limit_is_reported(spec, network_dir) -> None:
    from leftturn.config import validate_scenario

    short = validate_scenario({"simulation": {"time_limit_s": 15.0}})
    res = run_episode(short, seed=1, network_dir=network_dir)
    assert res.summary["completed"] is False
    assert res.summary["sim_end_s"] == pytest.approx(short.demand.warmup_s + 15.0)
