"""leftturn: a situation-aware left-turning CAV and its baselines on Eclipse SUMO.

The public API (imported on first use; importing ``leftturn`` does nothing else)::

    from leftturn import ScenarioSpec, load_scenario, run_episode, run_sweep, ResultsStore
    from leftturn import SweepSpec, load_sweep, strategies, followers, episode_metrics

``strategies``, ``followers`` and ``episode_metrics`` are the registries new controllers, driver
models and metrics plug into (docs/extending.md).
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_API = {
    "ScenarioSpec": "leftturn.config",
    "SweepSpec": "leftturn.config",
    "load_scenario": "leftturn.config",
    "load_sweep": "leftturn.config",
    "run_episode": "leftturn.experiment.episode",
    "Episode": "leftturn.experiment.episode",
    "EpisodeResult": "leftturn.experiment.episode",
    "EpisodeData": "leftturn.experiment.episode",
    "run_sweep": "leftturn.experiment.sweep",
    "ResultsStore": "leftturn.store.sqlite",
    "strategies": "leftturn.registry",
    "followers": "leftturn.registry",
    "episode_metrics": "leftturn.registry",
    "StrategyContext": "leftturn.experiment.agents",
    "AVObservation": "leftturn.control.base_av",
    "CAVObservation": "leftturn.control.situation_aware",
    "InputError": "leftturn.errors",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'leftturn' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
