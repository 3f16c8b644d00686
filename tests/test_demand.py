"""The opposing stream SUMO actually runs: volumes and speed factors over a long hour."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
import sumolib

from leftturn.config import validate_scenario
from leftturn.experiment.rng import EpisodeRandom
from leftturn.scenario.build import build_scenario
from leftturn.scenario.demand import opposing_stream, truncated_normal
from leftturn.scenario.tools import sumo_binary


def test_truncated_normal_stays_in_its_cut() -> None:
    x = truncated_normal(np.random.default_rng(0), 0.9, 0.1, 0.7, 1.1, 5000)
    assert x.min() >= 0.7 and x.max() <= 1.1
    assert x.mean() == pytest.approx(0.9, abs=0.01)


def test_stream_is_a_function_of_the_seed(spec) -> None:
    a = opposing_stream(spec, EpisodeRandom.from_seed(5).traffic, (0, 1))
    b = opposing_stream(spec, EpisodeRandom.from_seed(5).traffic, (0, 1))
    c = opposing_stream(spec, EpisodeRandom.from_seed(6).traffic, (0, 1))
    assert a == b
    assert a != c


def test_headways_are_random_not_even(spec) -> None:
    veh = [
        v for v in opposing_stream(spec, EpisodeRandom.from_seed(1).traffic, (0, 1)) if v.lane == 0
    ]
    h = np.diff([v.depart_s for v in veh])
    assert h.min() >= spec.demand.min_headway_s - 1e-9
    # Shifted exponential: the spread is the exponential part's mean.
    mean = 3600 / spec.demand.opposing_volume_vphpl
    assert h.std() == pytest.approx(mean - spec.demand.min_headway_s, rel=0.25)


@pytest.mark.sumo
@pytest.mark.parametrize("volume", [600.0, 1000.0])
def test_sumo_runs_the_asked_volume_per_lane(volume: float, tmp_path: Path) -> None:
    spec = validate_scenario(
        {
            "demand": {"opposing_volume_vphpl": volume, "duration_s": 4400.0},
            "simulation": {"time_limit_s": 4300.0},
        }
    )
    files = build_scenario(spec, tmp_path, 11, EpisodeRandom.from_seed(11).traffic)
    trip = tmp_path / "tripinfo.xml"
    subprocess.run(
        [
            sumo_binary("sumo"),
            "-c",
            str(files.sumocfg),
            "--tripinfo-output",
            str(trip),
            "--end",
            "4400",
        ],
        check=True,
        capture_output=True,
    )
    arrivals: dict[str, list[float]] = {"E2C_0": [], "E2C_1": []}
    factors = []
    for ti in sumolib.xml.parse(str(trip), "tripinfo"):
        if ti.id.startswith("opp"):
            arrivals[ti.departLane].append(float(ti.arrival))
            factors.append(float(ti.speedFactor))
    # One simulated hour measured at the far end, after the stream has filled the road.
    for lane, times in arrivals.items():
        t = np.array(times)
        measured = ((t >= 600.0) & (t < 4200.0)).sum()
        assert measured == pytest.approx(volume, rel=0.10), lane
    f = np.array(factors)
    assert ((f >= 0.7) & (f <= 1.1)).mean() >= 0.95
    assert f.mean() == pytest.approx(0.9, abs=0.02)
