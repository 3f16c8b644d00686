"""When people occupy the part of a crosswalk the left turn drives over (``[pedestrians]``):
the one place that predicts a person on foot, for every controller's envelope.

A person is seen at a point, walking at a speed and heading (:class:`PersonSighting`). In
the crosswalk's own frame (:class:`~leftturn.scenario.geometry.CrosswalkArea`) the leader's
body covers ``band_m`` of it; a person occupies the band, widened by its own half size and
the position error, from when it can first step into it until it has surely left it:

- on the crosswalk, walking (faster than ``STANDING_MPS`` even less the speed error): over
  the distance to the band's near side at its speed plus ``speed_change_mps`` (and the
  speed error), until the far side at its speed less that (at least the slowest walking
  speed), never if it walks away from it;
- standing, or beside the crosswalk (a walking area, a sidewalk) and not walking away
  from it (off the band, even by the position error):
  from the time it takes to reach the band at the fastest walking speed (or its own plus
  ``speed_change_mps``, if faster), on without end
  (a person at the kerb may step off at any moment: it is in the way until seen walking);
- at its red: as standing, but not before the walk signal turns green (people never yield
  to a turning vehicle, and start on their green), unless the scenario has late starters
  (``late_share``) and the walk ended less than ``late_window_s`` ago: then at once;
- unseen beyond ``sensing_range_m``: one may come at the fastest walking speed, from then on.

Each occupation is widened on both sides by the pedestrians' margin over the vehicles'
(``pedestrians.pet_margin_s - safety.pet_margin_s``), so the one gap test with the vehicles'
margin keeps the pedestrians' from people.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import shapely

from leftturn.config import PedestrianSpec, ScenarioSpec
from leftturn.planning.conflicts import Interval
from leftturn.scenario.geometry import CrosswalkArea
from leftturn.state import WALKING, CrosswalkSignal, PersonSighting

PERSON_RADIUS_M = 0.35
"""Half a person's size, m: SUMO's pedestrian is 0.215 m long and 0.478 m wide; with the
arms' swing, a body 0.7 m across."""
STANDING_MPS = 0.3
"""Slower than this a person counts as standing (it may step off at any moment), m/s."""


@dataclass(frozen=True)
class PersonEnvelope:
    """How people are predicted: their speeds, the margin and the sensing reach."""

    spec: PedestrianSpec
    vehicle_margin_s: float
    position_std_m: float = 0.0
    speed_std_mps: float = 0.0
    sigmas: float = 0.0

    @property
    def widen_s(self) -> float:
        return max(self.spec.pet_margin_s - self.vehicle_margin_s, 0.0)


def person_envelope(
    spec: ScenarioSpec, camera_std: tuple[float, float] | None = None, camera: bool = False
) -> PersonEnvelope | None:
    """How a controller predicts people as a scenario configures it (None: no people):
    from the roadside unit's exact report, or with ``camera_std`` (distance, speed error)
    or ``camera`` from a front camera's (the raw sensor spec), times the envelope's sigmas."""
    if not spec.pedestrians.enabled:
        return None
    if camera_std is None and not camera:
        return PersonEnvelope(spec.pedestrians, spec.safety.pet_margin_s)
    pos, speed = camera_std or (
        spec.sensors.front_camera_distance_std_m,
        spec.sensors.front_camera_speed_std_mps,
    )
    return PersonEnvelope(
        spec.pedestrians, spec.safety.pet_margin_s, pos, speed, spec.safety.noise_sigmas
    )


def occupations(
    people: Iterable[PersonSighting],
    crosswalks: tuple[CrosswalkArea, ...],
    t_ref_s: float,
    env: PersonEnvelope,
    signals: dict[str, CrosswalkSignal] | None = None,
    unseen: bool = True,
) -> dict[int, list[Interval]]:
    """Absolute occupation intervals of each crosswalk's band (by its key), from people
    seen at ``t_ref_s``. ``signals``: each crossing edge's walk signal (absent: walking);
    ``unseen``: add the person who may come from beyond the sensing range."""
    p = env.spec
    out: dict[int, list[Interval]] = {c.key: [] for c in crosswalks}
    if not crosswalks:
        return out
    wide = env.widen_s
    v_max = p.walk_speed_max_mps + env.sigmas * env.speed_std_mps
    v_min = p.walk_speed_min_mps
    # Each person's error: its tracker's, or the sensor's own.
    people = tuple(
        (
            s,
            env.sigmas * (env.position_std_m if s.position_std_m is None else s.position_std_m),
            env.sigmas * (env.speed_std_mps if s.speed_std_mps is None else s.speed_std_mps),
        )
        for s in people
    )
    for c in crosswalks:
        sig = (signals or {}).get(c.edge, WALKING)
        # Until its green a person at the kerb waits (a person on it walks on), unless
        # a late starter may still step off on the walk signal's end.
        late = p.late_share > 0.0 and sig.red_for_s < p.late_window_s
        not_before = 0.0 if sig.green or late else sig.green_in_s
        ivs = out[c.key]
        # To a walking area: every person's distance in one call (GEOS's, as one by one).
        to_area = _to_area_m(people, c.covered_xy) if c.covered_xy and people else ()
        for i, (s, err, speed_err) in enumerate(people):
            lo, hi = c.band_m[0] - PERSON_RADIUS_M - err, c.band_m[1] + PERSON_RADIUS_M + err
            half_w = 0.5 * c.width_m + PERSON_RADIUS_M + err
            faster = p.speed_change_mps + speed_err
            u, w = c.along(s.x_m, s.y_m)
            dist = (
                max(to_area[i] - (PERSON_RADIUS_M + err), 0.0)
                if c.covered_xy
                else _to_band_m(u, w, lo, hi, half_w)
            )
            if dist > p.sensing_range_m:
                continue
            heading = math.radians(s.angle_deg)
            vx, vy = s.speed_mps * math.sin(heading), s.speed_mps * math.cos(heading)
            v_u = vx * c.axis[0] + vy * c.axis[1]
            on_it = abs(w) <= half_w and s.on_crossing == c.edge and not c.walking_area
            # Walking, even slowed by the speed error: a person read as walking at 1 m/s
            # by a camera 0.5 m/s off (3 sigmas) may be standing.
            walking = s.speed_mps - speed_err >= STANDING_MPS
            if on_it and walking and abs(v_u) - speed_err >= STANDING_MPS:
                # Walking over it: along the axis, at its speed give or take.
                near, far = (lo, hi) if v_u > 0 else (hi, lo)
                to_near = (near - u) / v_u
                to_far = (far - u) / v_u
                if to_far <= 0.0:
                    continue  # past the band, walking away
                speed = abs(v_u)
                enter = max(to_near, 0.0) * speed / (speed + faster)
                if s.speed_std_mps is not None:
                    # A track lags a person who has just started or sped up (SUMO's
                    # people change speed at once): its entry at the fastest walk.
                    enter = min(enter, max(to_near, 0.0) * speed / max(v_max, speed + faster))
                leave = to_far * speed / max(speed - faster, v_min)
                ivs.append(Interval(t_ref_s + enter - wide, t_ref_s + leave + wide))
                continue
            if walking and not on_it and dist > 0.0 and _walks_away(s, vx, vy, c, lo, hi):
                # Away from it, and off the band even by the position error: it cannot come
                # back unseen. (On it, by the error, a heading read from a misplaced point
                # says nothing: a base AV's camera put a person stepping onto the crosswalk
                # 1.2 m south of where it was, "walking away", and the car went.)
                continue
            # At the fastest walk (or faster, one seen faster than that).
            fastest = max(v_max, s.speed_mps + faster)
            start = dist / fastest
            if not on_it:
                start = max(start, not_before + dist / fastest)
            ivs.append(Interval(t_ref_s + start - wide, math.inf))
        if unseen:
            ivs.append(Interval(t_ref_s + p.sensing_range_m / v_max - wide, math.inf))
        ivs.sort()
    return out


def _to_area_m(people: tuple, polygon: tuple[tuple[float, float], ...]) -> list[float]:
    """Distance from each person ((sighting, ...) pairs) to a (convex) polygon, m."""
    xy = np.array([(s.x_m, s.y_m) for s, *_ in people], dtype=float)
    return shapely.distance(shapely.points(xy), _polygon(polygon)).tolist()


@functools.lru_cache(maxsize=64)
def _polygon(vertices: tuple[tuple[float, float], ...]) -> shapely.Polygon:
    # Built once per walking area, not for every person at every step.
    return shapely.Polygon(vertices)


def _to_band_m(u: float, w: float, lo: float, hi: float, half_w: float) -> float:
    """Distance from a point (crosswalk frame) to the band's rectangle, m."""
    du = lo - u if u < lo else (u - hi if u > hi else 0.0)
    dw = max(abs(w) - half_w, 0.0)
    return math.hypot(du, dw)


AWAY_COS = math.cos(math.radians(120.0))
"""A person beside the crosswalk walks away from the band only when heading at least 120
degrees off the way to its centre. Across it (90 degrees), on a walking area, is how a
person rounds the corner onto the crossing: SUMO's ``ped167`` (seed 1096, 600 veh/h/lane,
1200 people/h), heading 91 degrees off it, turned onto the crosswalk a second later and
was hit by the CAV that had let it go."""


def _walks_away(
    s: PersonSighting, vx: float, vy: float, c: CrosswalkArea, lo: float, hi: float
) -> bool:
    """Is a walking person beside the crosswalk heading clearly away from the band's
    centre (:data:`AWAY_COS`)?"""
    mid = 0.5 * (lo + hi)
    dx = c.origin_xy[0] + c.axis[0] * mid - s.x_m
    dy = c.origin_xy[1] + c.axis[1] * mid - s.y_m
    norm = math.hypot(dx, dy) * math.hypot(vx, vy)
    return norm > 0.0 and dx * vx + dy * vy < AWAY_COS * norm
