"""Intent of the follower: state estimation (eqs. 1-4) and Bayes classification (eqs. 5-6)."""

from leftturn.intent.bayes import Recogniser, posterior_aggressive, posterior_not_aggressive
from leftturn.intent.estimation import FollowerEstimate, KalmanEstimator, RawEstimator

__all__ = [
    "FollowerEstimate",
    "KalmanEstimator",
    "RawEstimator",
    "Recogniser",
    "posterior_aggressive",
    "posterior_not_aggressive",
]
