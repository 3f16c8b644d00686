"""The follower's aggressiveness level in [0, 1], estimated from its launch.

The paper classifies the follower (aggressive or not, eqs. 5-6). Between its two classes
lies a spectrum (the ``spectrum`` follower model): the level says how far a driver is from
the careful end towards the aggressive one. The CAV reads it from how briskly the follower
accelerates: the ``q``-quantile of the follower's estimated accelerations while it moves,
placed on the line from the launch the CAV takes a careful driver to show (level 0) to an
aggressive driver's (level 1), and clipped to [0, 1]. The launch is the follower's clearest
trait on the approach: headway there mostly says how far behind it started
(docs/interpretation.md compares the two).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

from leftturn.config import IntentSpec


def quantile(ordered: list[float], q: float) -> float:
    """``numpy.quantile(ordered, q)`` (linear interpolation) of a sorted list."""
    pos = q * (len(ordered) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(ordered) - 1)
    return ordered[lo] + (pos - lo) * (ordered[hi] - ordered[lo])


def level_of(launch_mps2: float, careful_mps2: float, aggressive_mps2: float) -> float:
    """Where ``launch_mps2`` lies from ``careful_mps2`` (0) to ``aggressive_mps2`` (1),
    clipped to [0, 1]."""
    return min(max((launch_mps2 - careful_mps2) / (aggressive_mps2 - careful_mps2), 0.0), 1.0)


@dataclass
class LevelEstimator:
    """Keeps the follower's estimated accelerations (sorted) and reads the level off them."""

    spec: IntentSpec
    _accels: list[float] = field(default_factory=list, init=False)

    def update(self, accel_mps2: float) -> None:
        bisect.insort(self._accels, accel_mps2)

    @property
    def level(self) -> float | None:
        """The estimate now; None before any evidence."""
        if not self._accels:
            return None
        s = self.spec
        launch = quantile(self._accels, s.level_accel_quantile)
        return level_of(launch, s.level_accel_careful_mps2, s.level_accel_aggressive_mps2)
