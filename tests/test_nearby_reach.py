"""The radius the simulation reports vehicles within follows what its readers can use
(issue 12): narrowed and widened on real SUMO, and results that do not depend on it."""

from __future__ import annotations

import math

import pytest

from leftturn.experiment import episode
from leftturn.experiment.episode import nearby_range_m, nearby_reach_m, run_episode
from leftturn.experiment.rng import EpisodeRandom
from leftturn.scenario.build import build_scenario
from leftturn.sim.backend import SumoBackend
from leftturn.state import VehicleState


def _at(vid: str, x: float, y: float) -> VehicleState:
    return VehicleState(vid, "W2C", 1, 0.0, x, y, 10.0, 0.0, 0.0)


class _Eye:
    """An agent whose sensors see ``range_m`` around it."""

    def __init__(self, range_m: float) -> None:
        self.range_m = range_m

    def reach_m(self, own: VehicleState) -> float:
        return math.hypot(own.x_m, own.y_m) + self.range_m


def test_the_reach_covers_the_recorder_and_every_agent_and_waits_for_departures(spec) -> None:
    full = nearby_range_m(spec)
    record = spec.simulation.record_range_m
    # Nobody reads beyond the recorder: its range and a margin, in 25 m steps.
    assert nearby_reach_m(spec, {}, {}, full, set()) == pytest.approx(225.0)
    agents = {"leader": _Eye(200.0)}
    near = nearby_reach_m(spec, agents, {"leader": _at("leader", 30.0, 40.0)}, full, set())
    assert near == 250.0  # 50 m out, 200 m of sight
    assert near >= 50.0 + 200.0 and near >= record
    far = nearby_reach_m(spec, agents, {"leader": _at("leader", 400.0, 0.0)}, full, set())
    assert far == full  # never more than the whole range
    # An agent not on the road yet may appear anywhere at the next step.
    assert nearby_reach_m(spec, agents, {}, full, {"leader"}) == full


@pytest.mark.sumo
@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_the_radius_narrows_and_widens(spec, network_dir, tmp_path, backend) -> None:
    """After ``look_within(r)`` every vehicle within r of the junction is reported and none
    outside the square SUMO takes; the whole range again brings them all back."""
    scen = spec.with_volume(1000.0)
    files = build_scenario(scen, tmp_path, 17, EpisodeRandom.from_seed(17).traffic, network_dir)
    full = nearby_range_m(scen)
    with SumoBackend(files.sumocfg, "C", full, backend=backend) as sim:
        conn = sim._conn
        cx, cy = conn.junction.getPosition("C")
        conn.simulationStep(120.0)

        def truth() -> dict[str, float]:
            return {
                v: math.hypot(
                    conn.vehicle.getPosition(v)[0] - cx, conn.vehicle.getPosition(v)[1] - cy
                )
                for v in conn.vehicle.getIDList()
            }

        sim.step()
        everyone = truth()
        assert set(sim.nearby()) == {v for v, d in everyone.items() if d <= full}
        for radius in (150.0, 60.0, full):
            sim.look_within(radius)
            sim.step()
            seen, dist = set(sim.nearby()), truth()
            assert {v for v, d in dist.items() if d <= radius} <= seen
            assert all(dist[v] <= radius * math.sqrt(2.0) + 1e-6 for v in seen)
            if radius < full:
                assert len(seen) < len([d for d in dist.values() if d <= full])
        assert len(seen) > 30


@pytest.mark.sumo
@pytest.mark.parametrize("strategy", ["base1", "situation-aware"])
def test_results_do_not_depend_on_the_radius(spec, network_dir, monkeypatch, strategy) -> None:
    """The same episode reading the whole range at every step, bit for bit, with noisy
    sensors (whose draws would shift with one vehicle more or less in view); and the
    radius did narrow."""
    scen = spec.with_volume(900.0).with_dimensions({"sensor_noise_scales": 1.0})
    radii: list[float] = []
    reach = episode.nearby_reach_m

    def spy(*args):
        radii.append(reach(*args))
        return radii[-1]

    monkeypatch.setattr(episode, "nearby_reach_m", spy)
    narrowed = run_episode(scen, strategy=strategy, seed=913, network_dir=network_dir)
    assert min(radii) < 0.7 * nearby_range_m(scen)
    monkeypatch.setattr(episode, "nearby_reach_m", lambda spec, agents, states, full, w: full)
    whole = run_episode(scen, strategy=strategy, seed=913, network_dir=network_dir)
    for frame in ("trajectories", "opposing"):
        assert getattr(narrowed, frame).equals(getattr(whole, frame)), frame
    timing = ("wall_time_s", "decision", "solve")
    keys = [k for k in whole.summary if not any(t in k for t in timing)]
    assert {k: narrowed.summary[k] for k in keys} == {k: whole.summary[k] for k in keys}
