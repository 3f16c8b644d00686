"""Issue 13 on real SUMO: the spectrum, cooperative opposing CAVs, weather, and the named
studies end to end. Seeds 41-49 and 501-720 are not the paper's 1-30; each statistical
check states its seed count."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from tests.test_cli import _one_line_error, run

from leftturn.config import GRAVITY_MPS2, WEATHER_PRESETS, CAVSpec, ScenarioSpec
from leftturn.experiment.episode import run_episode

pytestmark = pytest.mark.sumo


def _at(volume: float, **point) -> ScenarioSpec:
    return ScenarioSpec().with_volume(volume).with_dimensions(point)


def test_the_cav_reads_a_higher_level_behind_a_bolder_driver(network_dir: Path) -> None:
    for seed in (41, 42):
        levels = {}
        for level in (0.0, 1.0):
            spec = _at(800.0, aggressiveness_levels=level)
            r = run_episode(spec, "situation-aware", "spectrum", seed, network_dir=network_dir)
            assert r.summary["follower_aggressiveness"] == level
            levels[level] = r.summary["leader_intent_level"]
        assert 0.0 <= levels[0.0] < levels[1.0] <= 1.0, (seed, levels)


def test_hurrying_by_level_stays_within_the_limit_behind_a_careful_driver(
    network_dir: Path,
) -> None:
    spec = _at(800.0, aggressiveness_levels=0.0)
    spec = spec.model_copy(update={"cav": CAVSpec(hurry_by="level")})
    r = run_episode(spec, "situation-aware", "spectrum", 43, network_dir=network_dir)
    lead = r.trajectories[r.trajectories["vid"] == "leader"]
    assert r.summary["leader_intent_level"] == pytest.approx(0.0, abs=0.125)
    assert lead["speed_mps"].max() <= 13.4 + 1e-6
    assert not r.summary["leader_hurried"]


def test_connected_opposing_vehicles_cooperate_safely(network_dir: Path) -> None:
    none = run_episode(_at(1000.0, cav_shares=0.0), "situation-aware", seed=44,
                       network_dir=network_dir)  # fmt: skip
    every = run_episode(_at(1000.0, cav_shares=1.0), "situation-aware", seed=44,
                        network_dir=network_dir)  # fmt: skip
    assert none.summary["opposing_cooperated"] == 0 and none.summary["v2v_requests"] == 0
    assert every.summary["v2v_requests"] > 0
    assert every.summary["opposing_cooperated"] > 0
    assert every.summary["opposing_cav_share"] == 1.0
    for r in (none, every):
        assert r.summary["safety_ok"], r.summary["safety_violation"]
        assert r.summary["collisions"] == 0


def test_the_base_avs_ask_nobody(network_dir: Path) -> None:
    r = run_episode(_at(1000.0, cav_shares=1.0), "base2", seed=44, network_dir=network_dir)
    assert r.summary["v2v_requests"] == 0 and r.summary["opposing_cooperated"] == 0


def test_in_snow_nobody_brakes_harder_than_friction_allows(network_dir: Path) -> None:
    cap = WEATHER_PRESETS["snow"]["friction"] * GRAVITY_MPS2
    r = run_episode(_at(800.0, weathers="snow"), "situation-aware", seed=45,
                    network_dir=network_dir)  # fmt: skip
    assert r.summary["safety_ok"], r.summary["safety_violation"]
    assert r.summary["weather"] == "snow"
    assert r.summary["follower_max_decel_mps2"] <= cap + 1e-6
    lead = r.trajectories[r.trajectories["vid"] == "leader"]
    assert -lead["accel_mps2"].min() <= cap + 1e-6
    # SUMO drives the opposing stream with the capped vehicle parameters.
    opp = r.opposing.sort_values(["vid", "time_s"])
    dv = opp.groupby("vid")["speed_mps"].diff() / 0.1
    assert -dv.min() <= cap + 1e-6


@pytest.mark.slow  # 18 s: the default suite keeps under 5 minutes on 2 cores
def test_a_named_study_runs_and_writes_its_page(tmp_path: Path) -> None:
    proc = run("study", "spectrum", "--seeds", "1", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    page = tmp_path / "spectrum" / "index.html"
    text = page.read_text()
    assert "Spearman rank correlation" in text
    for img in ("part0_metrics.png", "part0_level.png"):
        assert (tmp_path / "spectrum" / img).stat().st_size > 10_000
    cells = (tmp_path / "spectrum" / "cells.csv").read_text().splitlines()
    assert len(cells) == 1 + 5 * 3  # five levels, three strategies
    # Again: everything is already there (resumed, not recomputed).
    again = run("study", "spectrum", "--seeds", "1", "--out", str(tmp_path))
    assert again.returncode == 0 and "15 already done" in again.stdout


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (("study", "hurricane"), ("study", "unknown", "spectrum")),
        (("study", "spectrum", "--seeds", "0"), ("--seeds",)),
        (("study", "weather", "--volumes", "5000"), ("--volumes",)),
        (("sweep", "--aggressiveness", "2"), ("spectrum.level",)),
        (("sweep", "--weather", "fog"), ("weather.preset",)),
        (("sweep", "--cav-share", "lots"), ("--cav-share",)),
    ],
)
def test_bad_study_and_dimension_input(tmp_path: Path, args, needles) -> None:
    _one_line_error(run(*args, *(("--db", str(tmp_path / "x.sqlite")) if args[0] == "sweep"
                                 else ("--out", str(tmp_path)))), *needles)  # fmt: skip
    assert not (tmp_path / "x.sqlite").exists()


# -- statistical checks over seeds (slow) ----------------------------------------------


@pytest.mark.slow
def test_the_level_estimate_tracks_the_true_level(network_dir: Path) -> None:
    """5 levels x 12 seeds (501-512) at 900 veh/h/lane: Spearman >= 0.7."""
    from scipy import stats

    true, est = [], []
    for level in (0.0, 0.25, 0.5, 0.75, 1.0):
        spec = _at(900.0, aggressiveness_levels=level)
        for seed in range(501, 513):
            r = run_episode(spec, "situation-aware", "spectrum", seed, network_dir=network_dir)
            assert r.summary["safety_ok"], r.summary["safety_violation"]
            true.append(level)
            est.append(r.summary["leader_intent_level"])
    assert not any(math.isnan(x) for x in est)
    assert stats.spearmanr(true, est).statistic >= 0.7


@pytest.mark.slow
def test_with_every_opposing_vehicle_cooperative_the_cav_waits_less(network_dir: Path) -> None:
    """15 seeds (601-615) at 1000 veh/h/lane, shares 0, 0.5 and 1; every episode safe."""
    waits = {}
    for share in (0.0, 0.5, 1.0):
        w = []
        for seed in range(601, 616):
            r = run_episode(_at(1000.0, cav_shares=share), "situation-aware", seed=seed,
                            network_dir=network_dir)  # fmt: skip
            assert r.summary["safety_ok"], (share, seed, r.summary["safety_violation"])
            assert r.summary["completed"]
            w.append(r.summary["leader_waiting_time_s"])
        waits[share] = float(np.mean(w))
    assert waits[1.0] < waits[0.0], waits


@pytest.mark.slow
def test_the_safety_envelope_holds_in_every_weather(network_dir: Path) -> None:
    """3 presets x 3 strategies x 5 seeds (701-705) at 1000 veh/h/lane."""
    for preset in ("dry", "wet", "snow"):
        for strategy in ("base1", "base2", "situation-aware"):
            for seed in range(701, 706):
                r = run_episode(_at(1000.0, weathers=preset), strategy, seed=seed,
                                network_dir=network_dir)  # fmt: skip
                assert r.summary["safety_ok"], (preset, strategy, seed, r.summary)
                assert r.summary["collisions"] == 0
