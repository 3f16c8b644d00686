"""The paper's parabolic left-turn path (Section III-C, eq. 7). The junction map owns the
formula (it builds the parabolic picture of the junction); planning uses it from here."""

from __future__ import annotations

from leftturn.scenario.geometry import paper_turn_length_m, parabolic_arc_length

__all__ = ["paper_turn_length_m", "parabolic_arc_length"]
