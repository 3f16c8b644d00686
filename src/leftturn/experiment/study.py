"""The main job behind ``make reproduce``: every implemented strategy over the paper's volumes."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import pandas as pd

from leftturn.config import ScenarioSpec
from leftturn.experiment.episode import run_episode

PAPER_VOLUMES_VPHPL = (600.0, 800.0, 1000.0)


def run_grid(
    spec: ScenarioSpec,
    strategies: Iterable[str],
    followers: Iterable[str],
    volumes: Iterable[float],
    seeds: Iterable[int],
    network_dir: Path,
    progress: Callable[[], None] | None = None,
) -> pd.DataFrame:
    """Run every combination sequentially; one row per episode."""
    rows = []
    for volume in volumes:
        vspec = spec.with_volume(volume)
        for strategy in strategies:
            for follower in followers:
                for seed in seeds:
                    res = run_episode(
                        vspec,
                        strategy=strategy,
                        follower=follower,
                        seed=seed,
                        network_dir=network_dir,
                    )
                    rows.append(res.summary)
                    if progress is not None:
                        progress()
    return pd.DataFrame(rows)
