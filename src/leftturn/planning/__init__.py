"""Planning: conflict geometry, gaps, speed profiles (problem -> result objects)."""

from leftturn.planning.profiles import (
    JerkProblem,
    ProfileResult,
    inflow_problem,
    outflow_problem,
    plan_inflow,
    plan_outflow,
)

__all__ = [
    "JerkProblem",
    "ProfileResult",
    "inflow_problem",
    "outflow_problem",
    "plan_inflow",
    "plan_outflow",
]
