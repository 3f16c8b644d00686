"""Planning: conflict geometry, gaps, speed profiles (problem -> result objects)."""

from leftturn.planning.path import paper_turn_length_m, parabolic_arc_length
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
    "paper_turn_length_m",
    "parabolic_arc_length",
    "plan_inflow",
    "plan_outflow",
]
