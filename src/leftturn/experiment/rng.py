"""Every random draw of an episode comes from generators derived from its one seed."""

from __future__ import annotations

import hashlib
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
    cooperation: np.random.SeedSequence
    """Which opposing vehicles are connected: one draw per vehicle name
    (:meth:`connected_draw`), so the draw does not depend on the order vehicles are seen."""

    @classmethod
    def from_seed(cls, seed: int) -> EpisodeRandom:
        # spawn(4) gives the first three children spawn(3) gave: older streams unchanged.
        traffic, sensors, v2i, cooperation = np.random.SeedSequence(seed).spawn(4)
        return cls(
            seed=seed,
            traffic=np.random.default_rng(traffic),
            sensors=np.random.default_rng(sensors),
            v2i=np.random.default_rng(v2i),
            cooperation=cooperation,
        )

    def connected_draw(self, vid: str) -> float:
        """A uniform draw in [0, 1) for vehicle ``vid``: it is connected when the draw is
        below the share."""
        key = int.from_bytes(hashlib.sha256(vid.encode()).digest()[:8], "little")
        child = np.random.SeedSequence(self.cooperation.entropy, spawn_key=(3, key))
        return float(np.random.default_rng(child).random())
