"""On-board sensors: GPS (with odometry), rear camera, front camera.

A sensor takes the simulator's ground truth and the map and returns a reading, or nothing
when its target is out of range. Controllers only ever see readings. Noise is Gaussian
with a given deviation, drawn from the episode's sensor generator; a deviation of zero
(the paper's perfect sensors) draws nothing and returns the truth exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from leftturn.config import SensorSpec
from leftturn.scenario.geometry import JunctionMap
from leftturn.sensing.v2i import Insertion, RoadBeyond, Upstream, last_in_network
from leftturn.state import CrosswalkSignal, PersonSighting, VehicleState


@dataclass(frozen=True)
class GaussianNoise:
    """Additive zero-mean Gaussian noise, std in the measured quantity's unit."""

    std: float
    rng: np.random.Generator

    def __call__(self, value: float) -> float:
        if self.std == 0.0:
            return value
        return float(value + self.rng.normal(0.0, self.std))


@dataclass(frozen=True, slots=True)
class EgoReading:
    """The vehicle's own state: GPS position map-matched onto its route, odometry."""

    t_s: float
    route_pos_m: float
    """Distance along the route from the corridor start."""
    x_m: float
    y_m: float
    speed_mps: float
    accel_mps2: float


@dataclass(frozen=True, slots=True)
class RearReading:
    """The vehicle behind in the same lane, as the rear camera sees it."""

    t_s: float
    relative_position_m: float
    """Front of the vehicle behind minus own front, along the road (negative), m."""


class Detection(NamedTuple):
    """One opposing vehicle seen ahead across the intersection (a tuple: a frame has a few
    dozen)."""

    lane: int
    """Opposing lane index (SUMO's: 0 = outermost)."""
    range_m: float
    """Straight-line distance from the sensor, m."""
    to_stop_line_m: float
    """Distance of its front to the opposing stop line along its lane (negative past it)."""
    speed_mps: float
    accel_mps2: float = 0.0
    """Not measured: a frame gives a position and a speed (0, so a camera's prediction is
    at constant speed)."""


@dataclass(frozen=True, slots=True)
class FrontReading:
    t_s: float
    detections: tuple[Detection, ...]
    covered_m: float = 0.0
    """How far before the opposing stop line the frame is complete past the network's
    edge, m (0: no further than the modelled approach)."""
    people: tuple[PersonSighting, ...] = ()
    """The people on foot it sees (``[pedestrians]``)."""
    walks: tuple[tuple[str, CrosswalkSignal], ...] = ()
    """The walk signals it reads (crossing edge, state and timing)."""


class Gps:
    def __init__(self, spec: SensorSpec, rng: np.random.Generator) -> None:
        self._pos = GaussianNoise(spec.gps_std_m, rng)
        self._speed = GaussianNoise(spec.speed_std_mps, rng)

    def measure(self, t_s: float, own: VehicleState) -> EgoReading:
        err = self._pos(0.0)
        return EgoReading(
            t_s=t_s,
            route_pos_m=own.odometer_m + err,
            x_m=own.x_m,
            y_m=own.y_m,
            speed_mps=max(0.0, self._speed(own.speed_mps)),
            accel_mps2=own.accel_mps2,
        )


class RearCamera:
    """Sees the nearest vehicle behind in the same lane within its range."""

    def __init__(self, spec: SensorSpec, junction: JunctionMap, rng: np.random.Generator):
        self.range_m = spec.rear_camera_range_m
        self._noise = GaussianNoise(spec.rear_camera_std_m, rng)
        self._junction = junction
        j = junction
        self._corridor = j.approach_lanes or {f"{j.roads.approach_edge}_{j.approach_lane_index}"}
        self._edges = {lane.rsplit("_", 1)[0] for lane in self._corridor}

    def _same_lane_behind(self, own: VehicleState, other: VehicleState) -> bool:
        if other.edge == own.edge and other.lane_index == own.lane_index:
            return other.odometer_m < own.odometer_m
        # Along the corridor's lanes, and turning inside the junction, the camera sees the
        # vehicle on the lanes it came along.
        own_lane = f"{own.edge}_{own.lane_index}"
        corridor = self._corridor
        return (own_lane in corridor or own_lane in self._junction.leader_via) and (
            f"{other.edge}_{other.lane_index}" in corridor
        )

    def measure(
        self, t_s: float, own: VehicleState, others: dict[str, VehicleState]
    ) -> RearReading | None:
        best: float | None = None
        # Only a vehicle on its own edge or on the corridor can be behind it in its lane.
        edges = self._edges | {own.edge}
        for other in others.values():
            if other.edge not in edges or other.vid == own.vid:
                continue
            if not self._same_lane_behind(own, other):
                continue
            # Both vehicles enter the corridor at the same point: odometers share an origin.
            rel = other.odometer_m - own.odometer_m
            if -self.range_m <= rel < 0 and (best is None or rel > best):
                best = rel
        if best is None:
            return None
        return RearReading(t_s, min(0.0, self._noise(best)))


class FrontCamera:
    """Sees opposing vehicles ahead across the intersection within its range.

    Where the modelled opposing approach ends within its range (a network cut off short),
    the road goes on beyond the network's edge and the camera sees it, as the roadside
    unit does (:class:`~leftturn.sensing.v2i.RoadsideUnit`): a vehicle of ``upstream`` not
    yet in the network is seen where it is on that road, coming at its entry speed. It
    sees that far along the road as its range reaches past the farthest lane's head
    (the triangle inequality: never further than it could), and says so in
    :attr:`FrontReading.covered_m`."""

    def __init__(
        self,
        spec: SensorSpec,
        junction: JunctionMap,
        rng: np.random.Generator,
        upstream: tuple[Upstream, ...] = (),
        insertion: Insertion | None = None,
    ):
        self.range_m = spec.front_camera_range_m
        self._dist = GaussianNoise(spec.front_camera_distance_std_m, rng)
        self._speed = GaussianNoise(spec.front_camera_speed_std_mps, rng)
        self._junction = junction
        self._beyond = RoadBeyond(upstream if junction.opposing_heads_xy else (), insertion)

    def measure(
        self, t_s: float, own: VehicleState, others: dict[str, VehicleState]
    ) -> FrontReading:
        found = []
        x0, y0, reach = own.x_m, own.y_m, self.range_m
        exact = self._dist.std == 0.0 and self._speed.std == 0.0
        hypot = math.hypot
        for other, lane, to_stop in self._junction.opposing_view(others):
            rng_m = hypot(other.x_m - x0, other.y_m - y0)
            if rng_m > reach:
                continue
            if exact:  # the paper's perfect camera: nothing to draw
                found.append(Detection(lane, rng_m, to_stop, other.speed_mps))
                continue
            err = self._dist(0.0)
            found.append(
                Detection(
                    lane=lane,
                    range_m=rng_m + err,
                    to_stop_line_m=to_stop + err,
                    speed_mps=max(0.0, self._speed(other.speed_mps)),
                )
            )
        if not self._beyond:
            return FrontReading(t_s, tuple(found))
        # Past the network's edge: the road it sees beyond the farthest lane's head.
        head_m = max(hypot(hx - x0, hy - y0) for hx, hy in self._junction.opposing_heads_xy)
        extra_m = reach - head_m
        if extra_m <= 0.0:
            return FrontReading(t_s, tuple(found))
        start = self._junction.opposing_approach_m
        # As the roadside unit reports it (a frame without a car held at the edge let a
        # base AV take the step before its insertion, at 13 m/s 30 m out, for a gap).
        last_in = last_in_network(
            ((d.lane, d.to_stop_line_m, d.speed_mps) for d in found),
            start,
            self._junction.vehicle_length_m,
        )
        for lane, ahead_m, speed in self._beyond.coming(t_s, others, extra_m, last_in):
            if exact:
                found.append(Detection(lane, head_m + ahead_m, start + ahead_m, speed))
                continue
            err = self._dist(0.0)
            found.append(
                Detection(
                    lane=lane,
                    range_m=head_m + ahead_m + err,
                    to_stop_line_m=start + ahead_m + err,
                    speed_mps=max(0.0, self._speed(speed)),
                )
            )
        return FrontReading(t_s, tuple(found), start + extra_m)
