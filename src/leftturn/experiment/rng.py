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
    approach: np.random.Generator | None = None
    """The approach traffic of ``[traffic]``: arrivals, movements, kinds."""
    vehicles: np.random.SeedSequence | None = None
    """Each controlled vehicle's own sensors and radio in traffic (:meth:`of_vehicle`)."""
    pedestrians: np.random.Generator | None = None
    """The people on the crosswalks of ``[pedestrians]``: arrivals, directions, speeds."""
    people_sensors: np.random.Generator | None = None
    """A front camera's errors on people (their own: the vehicles' errors are drawn as
    without people)."""

    @classmethod
    def from_seed(cls, seed: int) -> EpisodeRandom:
        # spawn(n) gives the first children spawn(n - 1) gave: older streams unchanged.
        children = np.random.SeedSequence(seed).spawn(8)
        traffic, sensors, v2i, cooperation, approach, vehicles, pedestrians, seeing = children
        return cls(
            seed=seed,
            traffic=np.random.default_rng(traffic),
            sensors=np.random.default_rng(sensors),
            v2i=np.random.default_rng(v2i),
            cooperation=cooperation,
            approach=np.random.default_rng(approach),
            vehicles=vehicles,
            pedestrians=np.random.default_rng(pedestrians),
            people_sensors=np.random.default_rng(seeing),
        )

    def of_vehicle(self, vid: str) -> EpisodeRandom:
        """The streams of one controlled vehicle of the approach traffic, keyed by its name:
        what one CAV's sensors draw does not depend on which other vehicles are CAVs."""
        assert self.vehicles is not None  # from_seed sets it
        key = int.from_bytes(hashlib.sha256(vid.encode()).digest()[:8], "little")
        child = np.random.SeedSequence(self.vehicles.entropy, spawn_key=(5, key))
        sensors, v2i = child.spawn(2)
        return EpisodeRandom(
            seed=self.seed,
            traffic=self.traffic,
            sensors=np.random.default_rng(sensors),
            v2i=np.random.default_rng(v2i),
            cooperation=self.cooperation,
        )

    def connected_draw(self, vid: str) -> float:
        """A uniform draw in [0, 1) for vehicle ``vid``: it is connected when the draw is
        below the share."""
        key = int.from_bytes(hashlib.sha256(vid.encode()).digest()[:8], "little")
        child = np.random.SeedSequence(self.cooperation.entropy, spawn_key=(3, key))
        return float(np.random.default_rng(child).random())
