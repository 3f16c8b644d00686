"""Base AVs #1 and #2 on real SUMO, over seeds (counts stated in each test)."""

from __future__ import annotations

import pandas as pd
import pytest

from leftturn.config import SweepSpec
from leftturn.experiment.episode import run_episode
from leftturn.experiment.sweep import run_sweep
from leftturn.planning.travel_time import stopping_distance_m
from leftturn.store.sqlite import ResultsStore

pytestmark = pytest.mark.sumo

SEEDS = range(1, 21)  # 20 seeds per (strategy, volume): the statistical checks, marked slow
QUICK_SEEDS = (21, 22)  # the default suite's look at the same invariants
VOLUMES = (600.0, 800.0, 1000.0)


def _dstop_time_s(traj: pd.DataFrame, spec) -> float:
    lead = traj[traj["vid"] == "leader"]
    b = spec.base_av
    d_stop = stopping_distance_m(spec.network.major_speed_mps, b.reaction_time_s, b.decel_mps2)
    at = lead[lead["route_pos_m"] >= spec.network.approach_length_m - d_stop]
    return float(at["time_s"].iloc[0] - lead["time_s"].iloc[0])


def _grid(spec, directory, seeds) -> pd.DataFrame:
    """Through the sweep machinery, on both cores."""
    sweep = SweepSpec(
        volumes_vphpl=VOLUMES, seeds=tuple(seeds), strategies=("base1", "base2"), scenario=spec
    )
    with ResultsStore(directory / "base.sqlite") as store:
        run_sweep(sweep, store, workers=2)
        episodes = store.episodes()
        traj = store.trajectories()
    times = {k: _dstop_time_s(g, spec) for k, g in traj.groupby("key")}
    return episodes.assign(dstop_time_s=episodes["key"].map(times))


@pytest.fixture(scope="module")
def grid(spec, tmp_path_factory) -> pd.DataFrame:
    return _grid(spec, tmp_path_factory.mktemp("base"), SEEDS)


def _invariants(grid, spec, n: int) -> None:
    assert len(grid) == 2 * 3 * n
    assert (grid["collisions"] == 0).all()
    assert grid["completed"].astype(bool).all()
    assert (grid["leader_forced_commits"] == 0).all()
    # Measured from the recorded truth at the step before the leader crosses its stop line,
    # and from the AV's own camera at its decision.
    assert (grid["leader_entry_gap_true_s"] >= spec.base_av.accepted_gap_s).all()
    assert (grid["leader_entry_gap_s"] >= spec.base_av.accepted_gap_s).all()


def test_base_avs_keep_their_rules_on_a_few_seeds(spec, tmp_path) -> None:
    """2 seeds (21-22) x 3 volumes x 2 base AVs: the invariants the slow grid checks."""
    _invariants(_grid(spec, tmp_path, QUICK_SEEDS), spec, len(QUICK_SEEDS))


@pytest.mark.slow
def test_no_collision_and_every_run_completes(grid, spec) -> None:
    _invariants(grid, spec, len(SEEDS))


@pytest.mark.slow
def test_never_enter_on_a_gap_under_5_s(grid, spec) -> None:
    # Measured from the recorded truth at the step before the leader crosses its stop line.
    assert (grid["leader_entry_gap_true_s"] >= spec.base_av.accepted_gap_s).all()
    # And from the AV's own camera at its decision.
    assert (grid["leader_entry_gap_s"] >= spec.base_av.accepted_gap_s).all()


@pytest.mark.slow
def test_base2_reaches_dstop_no_later_than_base1(grid) -> None:
    b1 = grid[grid["strategy"] == "base1"].set_index(["volume_vphpl", "seed"])
    b2 = grid[grid["strategy"] == "base2"].set_index(["volume_vphpl", "seed"])
    assert (b2["dstop_time_s"] <= b1["dstop_time_s"] + 1e-9).all()
    assert (b2["dstop_time_s"] < b1["dstop_time_s"]).mean() == 1.0
    assert b2["leader_plan_success"].all()


@pytest.mark.slow
def test_followers_behind_a_leader_that_stops(grid, spec, network_dir) -> None:
    """Seeds where base #1 stops at the stop line with the follower behind it: the
    aggressive follower brakes >= 3 m/s^2, the normal one stays under it."""
    stopped = grid[
        (grid["strategy"] == "base1")
        & (grid["volume_vphpl"] == 1000.0)
        & (grid["leader_stops"] > 0)
        & (grid["follower_stops"] > 0)
    ]
    assert len(stopped) >= 10
    assert (stopped["follower_max_decel_mps2"] >= 3.0).all()
    vspec = spec.with_volume(1000.0)
    for seed in stopped["seed"]:
        res = run_episode(
            vspec, strategy="base1", follower="normal", seed=int(seed), network_dir=network_dir
        )
        assert res.summary["follower_max_decel_mps2"] < 3.0, seed
        assert res.summary["follower_abrupt_brakes"] == 0
        assert res.summary["collisions"] == 0


def test_paired_opposing_traffic_across_strategies(spec, network_dir) -> None:
    """One seed, one opposing stream, whatever the leader does."""
    a = run_episode(spec, strategy="base1", seed=7, network_dir=network_dir).opposing
    b = run_episode(spec, strategy="base2", seed=7, network_dir=network_dir).opposing

    # Over the time both episodes ran (each ends when its two vehicles are through).
    t_end = min(a["time_s"].max(), b["time_s"].max())

    def far(o: pd.DataFrame) -> pd.DataFrame:
        # Far upstream, where no leader can influence them.
        keep = (o["edge"] == "E2C") & (o["lane_pos_m"] < 250.0) & (o["time_s"] <= t_end)
        return o[keep].reset_index(drop=True)

    # Recorded from the end of the warm-up on (the state both episodes start from).
    assert a["time_s"].min() == b["time_s"].min() == pytest.approx(spec.demand.warmup_s)
    assert len(far(a)) > 500
    pd.testing.assert_frame_equal(far(a), far(b))


def test_traci_and_libsumo_agree_with_controllers(spec, network_dir) -> None:
    a = run_episode(spec, strategy="base2", seed=5, network_dir=network_dir)
    b = run_episode(spec, strategy="base2", seed=5, backend="traci", network_dir=network_dir)
    pd.testing.assert_frame_equal(a.trajectories, b.trajectories, check_exact=True)
