"""Agents: a sensor suite plus a controller, one per controlled vehicle.

The agent is where ground truth stops: it hands the vehicle's sensors the simulator's
states, and its controller only ever sees what the sensors return.
"""

from __future__ import annotations

from typing import Any, Protocol

from leftturn.config import ScenarioSpec
from leftturn.errors import InputError
from leftturn.experiment.rng import EpisodeRandom
from leftturn.sim.backend import VehicleState

STRATEGIES: tuple[str, ...] = ("sumo",)
FOLLOWERS: tuple[str, ...] = ("sumo",)


class Agent(Protocol):
    def act(
        self, t_s: float, states: dict[str, VehicleState], nearby: dict[str, VehicleState]
    ) -> float | None:
        """Speed command for the next step, m/s; ``None`` leaves the vehicle to SUMO."""
        ...

    def summary(self, prefix: str) -> dict[str, Any]: ...


def check_choice(field: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise InputError(f"{field}: unknown {value!r}; allowed: {', '.join(allowed)}")


def make_agents(
    spec: ScenarioSpec, strategy: str, follower: str, rnd: EpisodeRandom
) -> dict[str, Agent]:
    """The agents of one episode, keyed by vehicle id (empty: SUMO drives everyone)."""
    check_choice("strategy", strategy, STRATEGIES)
    check_choice("follower", follower, FOLLOWERS)
    return {}
