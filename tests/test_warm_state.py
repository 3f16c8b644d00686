"""The warm-up shared through SUMO's saved state (issue 12), on real SUMO and real files."""

from __future__ import annotations

import pandas as pd
import pytest

from leftturn.experiment.episode import run_episode, warm_up_until_s
from leftturn.experiment.rng import EpisodeRandom
from leftturn.scenario.build import build_scenario
from leftturn.sim.backend import SumoBackend, warm_up

pytestmark = pytest.mark.sumo


def _states(sim: SumoBackend) -> dict:
    conn = sim._conn
    return {
        v: (
            conn.vehicle.getLaneID(v),
            conn.vehicle.getLanePosition(v),
            conn.vehicle.getSpeed(v),
            conn.vehicle.getAcceleration(v),
        )
        for v in conn.vehicle.getIDList()
    }


@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_a_run_continued_from_the_state_is_the_run_itself(
    spec, network_dir, tmp_path, backend
) -> None:
    """Bit for bit: every vehicle's lane, position, speed and acceleration 60 s after the
    warm-up, simulated through, and started from the state saved at its end."""
    scen = spec.with_volume(1000.0)
    files = build_scenario(scen, tmp_path, 11, EpisodeRandom.from_seed(11).traffic, network_dir)
    until = warm_up_until_s(scen)
    state = tmp_path / "warm.xml"
    warm_up(files.sumocfg, until, state, backend)
    j = "C"
    with SumoBackend(files.sumocfg, j, 300.0, backend=backend) as sim:
        sim._conn.simulationStep(until + 60.0)
        through = _states(sim)
    with SumoBackend(files.sumocfg, j, 300.0, backend=backend, state=state) as sim:
        assert sim.time_s() == pytest.approx(until)
        sim._conn.simulationStep(until + 60.0)
        resumed = _states(sim)
    assert len(through) > 20
    assert resumed == through


def test_strategies_of_a_seed_share_one_warm_state(spec, network_dir) -> None:
    """The first episode of a seed saves the state, the next ones (another strategy, another
    follower) load it; another seed gets its own."""
    scen = spec.with_volume(600.0)
    folder = network_dir / "states"
    before = set(folder.glob("state-*.xml")) if folder.is_dir() else set()
    a = run_episode(scen, strategy="base1", seed=4242, network_dir=network_dir)
    made = set(folder.glob("state-*.xml")) - before
    assert len(made) == 1
    (state,) = made
    # Never written again (a rewrite renames a new file into place: a new inode); its
    # time is touched on each use, for the cache's least-recently-used bound.
    stamp = (state.stat().st_ino, state.read_bytes())
    b = run_episode(scen, strategy="situation-aware", seed=4242, network_dir=network_dir)
    c = run_episode(scen, strategy="base2", follower="normal", seed=4242, network_dir=network_dir)
    assert set(folder.glob("state-*.xml")) - before == made
    assert (state.stat().st_ino, state.read_bytes()) == stamp
    run_episode(scen, strategy="base1", seed=4243, network_dir=network_dir)
    assert len(set(folder.glob("state-*.xml")) - before) == 2
    # The same opposing stream far upstream, whatever each leader does.
    for other in (b, c):
        far = [
            o[(o["edge"] == "E2C") & (o["lane_pos_m"] < 250.0)]
            for o in (a.opposing, other.opposing)
        ]
        t = min(f["time_s"].max() for f in far)
        x, y = (f[f["time_s"] <= t].reset_index(drop=True) for f in far)
        assert len(x) > 100
        pd.testing.assert_frame_equal(x, y)
