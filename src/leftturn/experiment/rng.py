"""Every random draw of an episode comes from generators derived from its one seed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EpisodeRandom:
    """Independent streams spawned from ``numpy.random.SeedSequence(seed)``.

    The opposing traffic has a stream of its own, so that whatever a strategy's sensors or
    messages draw, one seed gives every strategy the same opposing traffic.
    """

    seed: int
    traffic: np.random.Generator
    sensors: np.random.Generator
    v2i: np.random.Generator

    @classmethod
    def from_seed(cls, seed: int) -> EpisodeRandom:
        traffic, sensors, v2i = np.random.SeedSequence(seed).spawn(3)
        return cls(
            seed=seed,
            traffic=np.random.default_rng(traffic),
            sensors=np.random.default_rng(sensors),
            v2i=np.random.default_rng(v2i),
        )
