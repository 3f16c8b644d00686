"""Safety and delay of people on foot (``[pedestrians]``), from the recorded truth: the
people's recorded poses (``pedestrians.csv``) and the studied vehicles' bodies, never a
controller's model.

- ``leader_min_pet_pedestrian_s``: the smallest post-encroachment time between the leader's
  body and a person's, over the area where what the two covered overlaps
  (:func:`leftturn.metrics.bodies.encounters`, a person a rectangle of SUMO's pedestrian
  size);
- ``pedestrian_collisions``: people whose body overlapped a studied vehicle's at one step;
- ``pedestrian_forced_yields``: people who reached the area they share with the leader
  after it, and on the crosswalk within ``FORCED_WINDOW_S`` before went slower than their
  own pace by more than ``FORCED_SLOWDOWN_MPS`` (stopped or slowed for it);
- ``pedestrian_delay_s``: the mean time lost per recorded person, against walking at its
  own speed all the way (as SUMO's ``timeLoss``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd
import shapely

from leftturn.metrics import bodies

PERSON_LENGTH_M = 0.215
PERSON_WIDTH_M = 0.478
"""SUMO's default pedestrian type's size, m (``DEFAULT_PEDTYPE``)."""
FORCED_WINDOW_S = 3.0
FORCED_SLOWDOWN_MPS = 0.5
PED_COLUMNS = ["time_s", "vid", "edge", "x_m", "y_m", "speed_mps", "angle_deg"]
"""``pedestrians.csv``'s columns (``vid`` the person's id)."""

NONE = {
    "pedestrians_seen": 0,
    "leader_min_pet_pedestrian_s": math.nan,
    "leader_min_pet_pedestrian_foe": None,
    "pedestrian_collisions": 0,
    "pedestrian_forced_yields": 0,
    "pedestrian_delay_s": math.nan,
}
"""The summary's pedestrian keys of an episode without people."""


def on_crossing(edge: str) -> bool:
    """Is a person's edge a crossing (SUMO's ``:<junction>_c<k>``)?"""
    return edge.startswith(":") and edge.rsplit("_", 1)[-1].startswith("c")


def person_tracks(people: pd.DataFrame) -> dict[str, bodies.Track]:
    return bodies.tracks(people, PERSON_LENGTH_M, PERSON_WIDTH_M)


def summary(
    people: pd.DataFrame,
    vehicles: Mapping[str, bodies.Track],
    leader: str,
    desired_mps: Mapping[str, float],
    dt_s: float,
) -> dict:
    """The pedestrian keys of one episode's summary. ``vehicles``: the studied vehicles'
    tracks by id (the leader's among them); ``desired_mps``: each person's own walking
    speed (the demand's)."""
    if people.empty:
        return dict(NONE)
    tracks = person_tracks(people)
    out = dict(NONE)
    out["pedestrians_seen"] = len(tracks)
    lead = vehicles.get(leader)
    encounters = bodies.encounters(lead, tracks) if lead is not None and len(lead) else []
    pet, worst = bodies.min_pet(encounters)
    out["leader_min_pet_pedestrian_s"] = pet
    out["leader_min_pet_pedestrian_foe"] = worst.other if worst is not None else None
    out["pedestrian_collisions"] = collisions(tracks, vehicles)
    out["pedestrian_forced_yields"] = forced_yields(people, encounters, desired_mps)
    out["pedestrian_delay_s"] = delay_s(people, desired_mps, dt_s)
    return out


def collisions(people: Mapping[str, bodies.Track], vehicles: Mapping[str, bodies.Track]) -> int:
    """People whose body overlapped a vehicle's at a step both were recorded."""
    hit = set()
    for vt in vehicles.values():
        if not len(vt):
            continue
        v_index = {round(t, 6): k for k, t in enumerate(vt.t_s)}
        v_corners = bodies.corners(vt.x_m, vt.y_m, vt.angle_deg, vt.length_m, vt.width_m)
        # Only near the vehicle's path: its bodies' bounding box and a metre more.
        lo = v_corners.reshape(-1, 2).min(axis=0) - 1.0
        hi = v_corners.reshape(-1, 2).max(axis=0) + 1.0
        for pid, pt in people.items():
            if pid in hit:
                continue
            near = (pt.x_m >= lo[0]) & (pt.x_m <= hi[0]) & (pt.y_m >= lo[1]) & (pt.y_m <= hi[1])
            if not near.any():
                continue
            idx = np.flatnonzero(near)
            pairs = [(i, v_index.get(round(pt.t_s[i], 6))) for i in idx]
            pairs = [(i, k) for i, k in pairs if k is not None]
            if not pairs:
                continue
            pi, vk = (np.array(x) for x in zip(*pairs, strict=True))
            pc = bodies.corners(pt.x_m[pi], pt.y_m[pi], pt.angle_deg[pi], pt.length_m, pt.width_m)
            a, b = shapely.polygons(pc), shapely.polygons(v_corners[vk])
            if shapely.intersects(a, b).any():
                hit.add(pid)
    return len(hit)


def forced_yields(
    people: pd.DataFrame, encounters: list[bodies.Encounter], desired_mps: Mapping[str, float]
) -> int:
    """People who came to the area they shared with the leader after it had entered, at
    most ``FORCED_WINDOW_S`` after it had left, and on the crosswalk in the
    ``FORCED_WINDOW_S`` before their own entry (from no earlier than that before the
    leader's) went slower than their own pace by more than ``FORCED_SLOWDOWN_MPS``:
    stopped or slowed for it. (One who crossed first and slowed afterwards, stepping aside
    on the far kerb, did not yield; nor did one who slowed in a crowd on the crosswalk
    long after the car had gone: on a Bad Hersfeld import a person jostled to 0.8 m/s
    came to the car's path 43 s after it.)"""
    if not encounters:
        return 0
    count = 0
    by_pid = {pid: g for pid, g in people.groupby("vid", sort=False)}
    for e in encounters:
        rows = by_pid.get(e.other)
        if rows is None or e.foe[0] < e.subject[0] or e.foe[0] > e.subject[1] + FORCED_WINDOW_S:
            continue
        t = rows["time_s"]
        lo = max(e.foe[0], e.subject[0]) - FORCED_WINDOW_S
        window = rows[(t >= lo) & (t <= e.foe[0])]
        on = window[window["edge"].astype(str).map(on_crossing)]
        if on.empty:
            continue
        pace = desired_mps.get(e.other, float(rows["speed_mps"].max()))
        if float(on["speed_mps"].min()) < pace - FORCED_SLOWDOWN_MPS:
            count += 1
    return count


def delay_s(people: pd.DataFrame, desired_mps: Mapping[str, float], dt_s: float) -> float:
    """Mean time lost per recorded person against walking at its own speed throughout, s
    (each step's share of the speed not walked)."""
    if people.empty:
        return math.nan
    pace = people["vid"].map(desired_mps).astype(float)
    pace = pace.fillna(people.groupby("vid")["speed_mps"].transform("max"))
    lost = (1.0 - (people["speed_mps"] / pace.clip(lower=1e-3)).clip(upper=1.0)) * dt_s
    return float(lost.groupby(people["vid"]).sum().mean())


def violations(summary: dict, pet_margin_s: float) -> list[str]:
    """What broke the safety invariant towards people in one episode (empty: none)."""
    out = []
    if summary.get("pedestrian_collisions", 0):
        out.append(f"{summary['pedestrian_collisions']} person(s) hit")
    if summary.get("pedestrian_forced_yields", 0):
        out.append(f"{summary['pedestrian_forced_yields']} person(s) forced to slow for the leader")
    pet = summary.get("leader_min_pet_pedestrian_s", math.nan)
    if pet is not None and not math.isnan(pet) and pet < pet_margin_s - 1e-9:
        out.append(
            f"post-encroachment time to a person {pet:.2f} s below the {pet_margin_s:g} s margin"
        )
    return out
