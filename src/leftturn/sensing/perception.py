"""What a human driver perceives of the vehicle ahead (drivers have no sensor model)."""

from __future__ import annotations

from dataclasses import dataclass

from leftturn.scenario.geometry import JunctionMap
from leftturn.scenario.network import LEADER_TARGET_EDGE
from leftturn.sim.backend import VehicleState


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
    through path (``JunctionMap.clear_s_m``).
    """
    if leader.edge == LEADER_TARGET_EDGE:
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
