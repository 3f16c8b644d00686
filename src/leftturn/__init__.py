"""leftturn: a situation-aware left-turning CAV and its baselines on Eclipse SUMO."""

__version__ = "0.1.0"
