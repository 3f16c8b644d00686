"""Bayes' theorem on the follower's acceleration and time headway (eqs. 5-6).

Likelihoods (interpretation.md): acceleration, aggressive N(2, 4/3) with certainty at and
above 2 m/s^2, non-aggressive N(-2, 4/3) with certainty at and below -2 m/s^2; headway,
aggressive N(1, 0.5) s, non-aggressive N(2, 0.5) s; independent evidence, prior 0.5.
Computed in log space, so that far tails neither underflow nor divide 0 by 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from leftturn.config import IntentSpec


def _log_normal(x: float, mean: float, std: float) -> float:
    return -0.5 * ((x - mean) / std) ** 2 - math.log(std)


def log_likelihoods(
    accel_mps2: float | None, headway_s: float | None, spec: IntentSpec
) -> tuple[float, float]:
    """(log P(Att|A), log P(Att|NA)) up to a shared constant; -inf where impossible."""
    la = lna = 0.0
    if accel_mps2 is not None:
        if accel_mps2 >= spec.accel_aggressive_mean_mps2:
            la, lna = 0.0, -math.inf  # "always considered aggressive"
        elif accel_mps2 <= spec.accel_normal_mean_mps2:
            la, lna = -math.inf, 0.0  # "always considered non-aggressive"
        else:
            la = _log_normal(accel_mps2, spec.accel_aggressive_mean_mps2, spec.accel_std_mps2)
            lna = _log_normal(accel_mps2, spec.accel_normal_mean_mps2, spec.accel_std_mps2)
    if headway_s is not None:
        la += _log_normal(headway_s, spec.headway_aggressive_mean_s, spec.headway_std_s)
        lna += _log_normal(headway_s, spec.headway_normal_mean_s, spec.headway_std_s)
    return la, lna


def posterior_aggressive(
    accel_mps2: float | None,
    headway_s: float | None,
    prior: float = 0.5,
    spec: IntentSpec | None = None,
) -> float:
    """Eq. (5): P(A | acceleration, headway).

    Parameters
    ----------
    accel_mps2
        The follower's acceleration, m/s^2 (None: not known).
    headway_s
        Its time headway to the CAV, s (None: not known, e.g. standing still).
    prior
        P(A); the paper's 0.5.
    """
    if not 0.0 <= prior <= 1.0:
        raise ValueError(f"prior must be in [0, 1] (got {prior})")
    spec = spec or IntentSpec()
    la, lna = log_likelihoods(accel_mps2, headway_s, spec)
    if prior == 0.0 or la == -math.inf:
        return 0.0
    if prior == 1.0 or lna == -math.inf:
        return 1.0
    log_odds = la - lna + math.log(prior) - math.log1p(-prior)
    return 1.0 / (1.0 + math.exp(-log_odds)) if log_odds > -700 else 0.0


def posterior_not_aggressive(
    accel_mps2: float | None,
    headway_s: float | None,
    prior: float = 0.5,
    spec: IntentSpec | None = None,
) -> float:
    """Eq. (6): P(NA | acceleration, headway) = 1 - eq. (5)."""
    return 1.0 - posterior_aggressive(accel_mps2, headway_s, prior, spec)


@dataclass
class Recogniser:
    """Updates P(aggressive) every step from the current estimates (eq. 5, prior 0.5).

    A certainty (an acceleration at or beyond a class mean, so the posterior is exactly 1 or
    0) held for ``latch_s`` settles the class for good: the paper's "always considered".
    Until then the class is the current posterior's side of 0.5.
    """

    spec: IntentSpec
    history: list[tuple[float, float]] = field(default_factory=list)
    latched: bool | None = None
    _certain_since: tuple[float, bool] | None = field(default=None, init=False)

    def update(self, t_s: float, accel_mps2: float | None, headway_s: float | None) -> float:
        p = posterior_aggressive(accel_mps2, headway_s, self.spec.prior, self.spec)
        self.history.append((t_s, p))
        if self.latched is None:
            if p in (0.0, 1.0):
                side = p == 1.0
                if self._certain_since is None or self._certain_since[1] != side:
                    self._certain_since = (t_s, side)
                elif t_s - self._certain_since[0] >= self.spec.latch_s - 1e-9:
                    self.latched = side
            else:
                self._certain_since = None
        return p

    @property
    def posterior(self) -> float | None:
        return self.history[-1][1] if self.history else None

    @property
    def aggressive(self) -> bool | None:
        """The class now: True, False, or None before any evidence."""
        if self.latched is not None:
            return self.latched
        p = self.posterior
        return None if p is None else p > 0.5
