"""What a human driver perceives of the vehicle ahead (drivers have no sensor model)."""

from __future__ import annotations

from dataclasses import dataclass

from leftturn.scenario.geometry import JunctionMap
from leftturn.state import LinkSignal, VehicleState


@dataclass(frozen=True, slots=True)
class LeadPerception:
    """The vehicle ahead on the driver's path."""

    gap_m: float
    """Bumper to bumper, m."""
    speed_mps: float
    accel_mps2: float


def leader_blocks_through_path(leader: VehicleState, junction: JunctionMap) -> bool:
    """Whether the left-turning leader still stands on the follower's through path.

    It does until its rear is past the point of its turn where it is beside, not on, the
    through path (``JunctionMap.clear_s_m``). A follower that turns left behind it drives
    the same path: the leader stays ahead of it.
    """
    if junction.follower_turns:
        return True
    if leader.edge == junction.roads.turn_edge:
        return False
    rear_s = leader.odometer_m - junction.vehicle_length_m - junction.stop_line_route_m
    return rear_s < junction.clear_s_m


def perceive_lead(
    follower: VehicleState, leader: VehicleState | None, junction: JunctionMap
) -> LeadPerception | None:
    """The leader as the follower sees it, or ``None`` when it is no longer in the way.

    Both vehicles enter the corridor at the same point, so their odometers share an origin
    and the gap is their difference less the leader's length.
    """
    if leader is None or not leader_blocks_through_path(leader, junction):
        return None
    gap = leader.odometer_m - junction.vehicle_length_m - follower.odometer_m
    if leader.odometer_m <= follower.odometer_m:
        return None
    return LeadPerception(gap_m=gap, speed_mps=leader.speed_mps, accel_mps2=leader.accel_mps2)


def perceive_signal(
    driver: VehicleState, signal: LinkSignal, junction: JunctionMap, yellow_decel_mps2: float
) -> LeadPerception | None:
    """The stop line as a standing obstacle when the driver's signal tells it to stop: on
    red, and on yellow if it can stop at ``yellow_decel_mps2`` or less."""
    to_line = junction.stop_line_route_m - driver.odometer_m
    if to_line < 0.0 or signal.green:
        return None
    if signal.state == "y":
        v = driver.speed_mps
        if v * v / (2.0 * max(to_line, 1e-3)) > yellow_decel_mps2:
            return None  # too close to stop: it goes on through the yellow
    return LeadPerception(gap_m=max(to_line, 0.0), speed_mps=0.0, accel_mps2=0.0)


def nearest(*leads: LeadPerception | None) -> LeadPerception | None:
    """The closest of several things ahead (None if there is none)."""
    present = [x for x in leads if x is not None]
    return min(present, key=lambda x: x.gap_m) if present else None
