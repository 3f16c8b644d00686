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


# -- the seam: an Episode its caller steps ------------------------------------------------
MACHINE = {
    "wall_time_s",
    "leader_decision_median_s",
    "leader_decision_p99_s",
    "leader_plan_solve_median_s",
    "leader_plan_solve_p99_s",
}


def test_an_episode_stepped_by_hand_is_run_episode_to_the_bit(spec, network_dir) -> None:
    """reset, step until done, close: the same episode as run_episode gives (the CAV at
    1000 veh/h/lane, seed 7), one step of the scenario's length at a time; the roles are
    the paper's pair; a second reset on the same Episode runs the next seed afresh."""
    from leftturn.experiment.episode import Episode

    scen = spec.with_volume(1000)
    whole = run_episode(scen, "situation-aware", seed=7, network_dir=network_dir)
    dt = scen.simulation.step_length_s
    with Episode(scen, "situation-aware", network_dir=network_dir) as episode:
        with pytest.raises(Exception, match="reset"):
            episode.step()
        assert episode.close() is None  # nothing ran
        for seed in (4, 7):
            episode.reset(seed)
            assert [r.vid for r in episode.roles] == ["leader", "follower"]
            assert episode.roles[0].agent is not None and episode.roles[1].agent is not None
            times = []
            while not (info := episode.step()).done:
                times.append(info.t_s)
            with pytest.raises(Exception, match="done"):
                episode.step()
            got = episode.close()
    assert got is not None and got.summary["seed"] == 7
    assert times[0] == pytest.approx(scen.demand.warmup_s, abs=dt)
    assert all(b - a == pytest.approx(dt) for a, b in zip(times, times[1:], strict=False))
    pd.testing.assert_frame_equal(whole.trajectories, got.trajectories, check_exact=True)
    pd.testing.assert_frame_equal(whole.opposing, got.opposing, check_exact=True)
    mine = {k: v for k, v in got.summary.items() if k not in MACHINE}
    assert mine == {k: v for k, v in whole.summary.items() if k not in MACHINE}


def test_an_episode_stopped_early_is_measured_as_far_as_it_went(spec, network_dir) -> None:
    """A caller may stop before the end (a Gymnasium episode truncated): close measures
    what was recorded and removes its temporary folder."""
    from leftturn.experiment.episode import Episode

    episode = Episode(spec.with_volume(600), "base2", network_dir=network_dir)
    episode.reset(3)
    work = episode.work
    for _ in range(50):
        episode.step()
    result = episode.close()
    assert result is not None and result.summary["completed"] is False
    lead = result.trajectories[result.trajectories["vid"] == "leader"]
    assert 0 < len(lead) <= 50
    assert not work.exists()
