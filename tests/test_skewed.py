"""A junction nobody here tuned: the minor road at 60 degrees, 3.3 m lanes, netconvert's own
signal program (``tests/data/skew60.*``, built with netconvert). The envelope's areas come
from the bodies swept along its lanes, and the truth from the recorded bodies: a turner
whose planner took centre-line strips at the crossing angle kept 0.31-0.81 s of PET by the
bodies on seeds 1-4 at 800 veh/h/lane."""

from __future__ import annotations

from pathlib import Path

import pytest
from tests.conftest import plain_net, scenario_on

from leftturn.config import ScenarioSpec
from leftturn.experiment.episode import run_episode


@pytest.fixture(scope="module")
def skewed(tmp_path_factory) -> ScenarioSpec:
    net = plain_net(tmp_path_factory.mktemp("skew60"), "skew60")
    return scenario_on(net)


@pytest.mark.sumo
def test_the_areas_are_longer_than_the_strips_at_60_degrees(skewed) -> None:
    from leftturn.scenario.geometry import read_junction_map

    j = read_junction_map(Path(skewed.network.net_file), skewed)
    for c in j.conflicts:
        # The paper's w_car / 2 either side of the crossing: 0.9 m; the bodies: more.
        assert c.leader_in_m < c.leader_s_m - 0.9 - 1.0
        assert c.opposing_out_m > c.opposing_s_m + 0.9


@pytest.mark.sumo
def test_the_cav_keeps_its_margin_by_the_bodies_on_a_skewed_junction(skewed, network_dir):
    """Seeds 2 and 3 at 800 veh/h/lane (0.31 and 0.42 s by the bodies with strips)."""
    margin = skewed.safety.pet_margin_s
    for seed in (2, 3):
        s = run_episode(
            skewed.with_volume(800.0), strategy="situation-aware", seed=seed,
            network_dir=network_dir,
        ).summary  # fmt: skip
        assert s["completed"] and s["safety_ok"], (seed, s["safety_violation"])
        assert s["leader_min_pet_s"] >= margin


@pytest.mark.sumo
@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["base1", "base2", "situation-aware"])
def test_every_controller_keeps_the_envelope_on_the_skewed_junction(skewed, network_dir, strategy):
    """Seeds 2101-2115 at 600 and 900 veh/h/lane (30 episodes per strategy, none used while
    building): no collision, no forced yield, PET by the bodies at or above the margin;
    and at 600 no time-out. (At 900 a base AV may wait out the limit for a 5 s camera gap
    on this junction's long areas: seed 2102, where SUMO's own driver turns in 49 s and
    the CAV in 132 s; the envelope is the invariant, the wait is the baseline's.)"""
    for volume in (600.0, 900.0):
        for seed in range(2101, 2116):
            s = run_episode(
                skewed.with_volume(volume), strategy=strategy, seed=seed, network_dir=network_dir
            ).summary
            assert s["safety_ok"], (volume, seed, s["safety_violation"])
            assert s["completed"] or volume > 600.0, (volume, seed)
