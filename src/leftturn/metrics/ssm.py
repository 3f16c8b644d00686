"""Surrogate safety measures from SUMO's SSM device output (min TTC, max DRAC)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path


def _value(el: ET.Element | None) -> float:
    if el is None:
        return math.nan
    try:
        return float(el.get("value", "nan"))
    except ValueError:  # SUMO writes "NA" where a measure does not apply
        return math.nan


def ssm_pair(
    path: Path, ego: str, foe: str | None = None, foe_prefix: str | None = None
) -> tuple[float, float]:
    """(minimum TTC in s, maximum DRAC in m/s^2) of ``ego`` against ``foe`` (or any foe
    whose id starts with ``foe_prefix``) over the episode; NaN where none was recorded."""
    if not path.is_file():
        return math.nan, math.nan
    ttc, drac = math.inf, -math.inf
    for conflict in ET.parse(path).getroot().iter("conflict"):
        if conflict.get("ego") != ego:
            continue
        other = conflict.get("foe", "")
        if foe is not None and other != foe:
            continue
        if foe_prefix is not None and not other.startswith(foe_prefix):
            continue
        t = _value(conflict.find("minTTC"))
        d = _value(conflict.find("maxDRAC"))
        if not math.isnan(t):
            ttc = min(ttc, t)
        if not math.isnan(d):
            drac = max(drac, d)
    return (ttc if math.isfinite(ttc) else math.nan, drac if math.isfinite(drac) else math.nan)


COLLISION_TYPE = "111"
"""SSM's encounter type "collision" (its own conflict-area model, not SUMO's collision
detection)."""


def collision_typed(path: Path, ego: str, foe_prefix: str) -> int:
    """How many of ``ego``'s encounters with foes whose id starts with ``foe_prefix`` the
    SSM device typed as collisions (type 111 at its minimum TTC).

    At a crossing SSM takes the whole stretch where the two paths' lanes meet as one
    conflict area: for a left turn across two opposing lanes it begins at the far lane,
    so a turner entering it while an oncoming car in the near lane is still leaving it
    reads as both inside at once, TTC 0 (sumo#7411, "SSM conflict area definition leads
    to collision false positives"). The bodies' PET (``metrics.bodies``) is the truth."""
    if not path.is_file():
        return 0
    n = 0
    for conflict in ET.parse(path).getroot().iter("conflict"):
        if conflict.get("ego") != ego or not conflict.get("foe", "").startswith(foe_prefix):
            continue
        ttc = conflict.find("minTTC")
        if ttc is not None and ttc.get("type") == COLLISION_TYPE:
            n += 1
    return n
