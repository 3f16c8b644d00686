"""Traffic on the study approach (``[traffic]``): the episode's roles are every approach
vehicle, and this is their per-step work and what the recording measures.

Who drives whom (docs/traffic.md):

- a left-turning CAV: the episode's strategy, inside its own sensors (its rear camera sees
  whoever is behind; a CAV behind says so over V2V). While the vehicle ahead of it on its
  lane still stands on its path into the junction, its stop line is closed to it (it is
  shown a red without an end): it never plans into a gap the vehicle ahead will use.
  Whatever its controller commands is capped by a safe following speed behind the vehicle
  ahead (SUMO's Krauss rule at the CAV's comfort deceleration);
- a human on the study lane (``human_model = "models"``): the follower models, the
  aggressive or the careful one as drawn, behind whatever SUMO finds ahead of it; a
  left-turner among them yields at the junction by SUMO's rules once it is first in line
  (as the pair's follower turning from a bay);
- any other CAV on the study lane: the plain automated policy, the careful model;
- everyone else (other lanes, right-turners, every human with ``human_model = "sumo"``):
  SUMO's driver with its class's type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import pandas as pd

from leftturn.config import ScenarioSpec
from leftturn.control.follower import (
    AggressiveDriver,
    DriverObservation,
    NormalDriver,
    SpectrumDriver,
    next_speed,
)
from leftturn.control.situation_aware import SituationAwareCAV
from leftturn.experiment.agents import (
    Agent,
    Commandable,
    FollowsThrough,
    HearsWhoIsBehind,
    SharesCourse,
    SituationAwareAgent,
    TimesDecisions,
    make_leader_agent,
)
from leftturn.experiment.rng import EpisodeRandom
from leftturn.metrics import bodies, safety
from leftturn.metrics import episode as m
from leftturn.metrics import traffic as tm
from leftturn.planning.following import following_cap_mps
from leftturn.registry import sweep_dimensions
from leftturn.scenario.geometry import JunctionMap
from leftturn.scenario.traffic import ApproachVehicle
from leftturn.sensing.perception import LeadPerception, nearest, perceive_signal
from leftturn.sensing.v2i import Insertion, RoadsideUnit, Upstream
from leftturn.sensing.v2v import CourseAhead
from leftturn.sim.backend import Collision, SumoBackend
from leftturn.state import LinkSignal, VehicleState

UNSIGNALLED = LinkSignal("?", math.inf, "?")
"""What the recorder writes for a vehicle whose signal link the study does not read."""
CLOSED = LinkSignal("r", math.inf, "r")
"""A stop line closed to a controlled turner until the vehicle ahead is off its path."""

LEADER_RANGE_M = 150.0
"""How far ahead SUMO's leader search looks for a driver on the study lane, m."""
TURN_CLEAR_M = 10.0
"""A left-turner ahead is off a CAV's path once its rear is this far onto the turn road, m."""
TTC_THRESHOLD_S = 1.5
"""A rear-end conflict: time to collision with the vehicle ahead below this, s."""
PET_WINDOW_S = 30.0
"""A controlled turn's PET is measured against the opposing vehicles recorded within this
of its own recorded span, s: a smallest PET above it may read larger (or NaN)."""


@dataclass
class LaneDriver:
    """A driver model on the study lane behind whatever SUMO finds ahead of it."""

    driver: Any
    junction: JunctionMap
    limit_mps: float
    yellow_decel_mps2: float
    dt_s: float

    def speed(
        self, t_s: float, own: VehicleState, lead: LeadPerception | None, signal: LinkSignal
    ) -> float:
        ahead = nearest(lead, perceive_signal(own, signal, self.junction, self.yellow_decel_mps2))
        obs = DriverObservation(t_s, own.speed_mps, self.limit_mps, ahead, self.dt_s)
        return next_speed(own.speed_mps, self.driver.accel(obs), self.dt_s)


class TrafficLoop:
    """Per-step work over the approach traffic, and the measures of its recording."""

    def __init__(
        self,
        spec: ScenarioSpec,
        sim: SumoBackend,
        vehicles: tuple[ApproachVehicle, ...],
        exits: dict[str, str],
        strategy: str,
        rnd: EpisodeRandom,
        junction: JunctionMap,
        truth: JunctionMap,
        upstream: tuple[Upstream, ...],
        recorder: Any,
    ) -> None:
        self.spec, self.sim, self.truth, self.junction = spec, sim, truth, junction
        self.strategy, self.rnd, self.upstream = strategy, rnd, upstream
        self.vehicles = {v.vid: v for v in vehicles}
        self.targets = {v.vid: exits[v.movement] for v in vehicles}
        self.rec = recorder
        self.dt = spec.simulation.step_length_s
        self.t0 = spec.demand.warmup_s
        self.arrivals_end = self.t0 + spec.traffic.duration_s
        self.t_end = self.arrivals_end + spec.traffic.clearance_s
        # One roadside unit broadcasts to every CAV (its message computed once a step).
        v = spec.vehicle
        self.rsu = RoadsideUnit(
            spec.v2i, junction, upstream, Insertion(v.length_m, v.min_gap_m, v.comfort_decel_mps2)
        )
        roads = truth.roads
        self.links = (roads.leader_link, roads.follower_link, *roads.opposing_links)
        self.turners: dict[str, Agent] = {}
        self.drivers: dict[str, LaneDriver] = {}
        self.yielding: set[str] = set()
        self.reached: set[str] = set()
        self.departed: set[str] = set()
        self.collisions: list[Collision] = []
        self.completed = False
        self.t = math.nan
        self.states: dict[str, VehicleState] = {}
        self.closed_steps: dict[str, int] = {}
        """Steps each turner was held by the vehicle ahead (its stop line closed)."""
        self.capped_steps: dict[str, int] = {}
        """Steps each turner's command was cut by its safe following speed."""
        self.following_steps: dict[str, int] = {}
        """Steps each turner had the committed course of a CAV ahead to follow."""
        self.turner_can: dict[str, _Can] = {}
        """What each turner hears from the loop and tells it."""
        self.off_course: set[str] = set()
        """Turners whose command was cut while they told a CAV behind their course."""
        self._first_cav: SituationAwareCAV | None = None
        self.greens = 0
        """Onsets of the study lane's through green within the traffic period."""
        self._was_green: bool | None = None
        # What the Episode's seam reads of a loop.
        self.agents = self.turners
        self.sumo_driven: set[str] = set()

    # -- who drives ------------------------------------------------------------------
    def _on_departure(self, vid: str) -> None:
        v = self.vehicles[vid]
        spec, sim = self.spec, self.sim
        sim.track(vid)
        sim.forbid_lane_changes(vid)
        self.departed.add(vid)
        if v.kind == "cav" and v.movement == "left":
            agent = make_leader_agent(
                spec,
                self.strategy,
                self.rnd.of_vehicle(vid),
                self.junction,
                self.upstream,
                vid,
                self.rsu,
            )
            if agent is not None:
                controller = agent.controller if isinstance(agent, SituationAwareAgent) else None
                if isinstance(controller, SituationAwareCAV):
                    # Built alike, hearing one roadside unit: one prediction a message.
                    if self._first_cav is None:
                        self._first_cav = controller
                    else:
                        controller.share_predictions(self._first_cav)
                self.turners[vid] = agent
                # What it can hear and tell, asked once (a protocol's isinstance is slow).
                self.turner_can[vid] = _Can(
                    agent if isinstance(agent, FollowsThrough) else None,
                    agent if isinstance(agent, HearsWhoIsBehind) else None,
                    agent if isinstance(agent, Commandable) else None,
                    controller if isinstance(controller, SharesCourse) else None,
                )
                sim.take_control(vid)
            return
        if not v.lane_is_study or v.movement == "right":
            return  # SUMO's driver
        if v.kind == "hv" and spec.traffic.human_model == "sumo":
            return
        if v.kind == "cav":
            model: Any = NormalDriver(spec.normal)  # the plain automated policy
        elif spec.traffic.aggressiveness == "spectrum":
            model = SpectrumDriver(spec.normal, spec.aggressive, v.level)
        elif v.aggressive:
            model = AggressiveDriver(spec.aggressive)
        else:
            model = NormalDriver(spec.normal)
        limit = self.junction.major_speed_mps * (1.0 if v.kind == "cav" else v.speed_factor)
        self.drivers[vid] = LaneDriver(
            model, self.junction, limit, spec.vehicle.yellow_stop_decel_mps2, self.dt
        )
        sim.take_control(vid)

    def _lead(self, vid: str, nearby: dict[str, VehicleState]) -> tuple[str, LeadPerception] | None:
        """The vehicle ahead as a driver (or a CAV's ranging sensor) perceives it: SUMO's
        leader along the route, its speed and acceleration (0 where not tracked)."""
        best: tuple[str, LeadPerception] | None = None
        found = self.sim.leader(vid, LEADER_RANGE_M)
        if found is not None:
            lid, gap = found
            s = self.states.get(lid) or nearby.get(lid)
            if s is not None:  # else beyond what is reported: far enough to ignore
                accel = 0.0 if math.isnan(s.accel_mps2) else s.accel_mps2
                best = lid, LeadPerception(gap, s.speed_mps, accel)
        # Along the study lane the odometers share their origin (every vehicle on it
        # enters at the corridor's start and keeps its lane), and the distance driven is
        # the gap the paths give: SUMO's search misses a vehicle ahead that turned off onto
        # another internal lane while its body still stands where the two paths overlap (a
        # through driver ran into a left-turner 2 m into the junction), and on a curved
        # internal lane of an upstream node it reported 2.5 m where the odometers said
        # -0.7 m (a careful driver crept into the one ahead). A vehicle ahead on the same
        # movement is in the way all along; on the other, until its rear is clear of this
        # one's path (the pair's follower perceives its leader so).
        own = self.states[vid]
        mine = self.vehicles[vid]
        if not mine.lane_is_study:
            return best
        j = self.truth
        for oid, o in self.states.items():
            other = self.vehicles[oid]
            if oid == vid or not other.lane_is_study or o.odometer_m <= own.odometer_m:
                continue
            gap = o.odometer_m - j.vehicle_length_m - own.odometer_m
            if best is not None and gap >= best[1].gap_m:
                continue
            if gap > LEADER_RANGE_M:
                continue
            if other.movement != mine.movement and (
                o.odometer_m - j.vehicle_length_m - j.stop_line_route_m >= j.clear_s_m
            ):
                continue
            accel = 0.0 if math.isnan(o.accel_mps2) else o.accel_mps2
            best = oid, LeadPerception(gap, o.speed_mps, accel)
        return best

    def _course_to_follow(self, lid: str, t_s: float) -> CourseAhead | None:
        """The committed course of the vehicle ahead, if it is a CAV a turner may follow
        through its gap (``[traffic] follow_through``): turning left under the
        situation-aware strategy, and never slowed below its course since it committed."""
        if not self.spec.traffic.follow_through or lid in self.off_course:
            return None
        can = self.turner_can.get(lid)
        return can.tells.course_for_behind(t_s) if can is not None and can.tells else None

    def _blocks(self, lid: str) -> bool:
        """Does the vehicle ahead still stand on a turner's path into the junction?"""
        lead = self.states.get(lid)
        v = self.vehicles.get(lid)
        if lead is None or v is None:
            return False
        j = self.truth
        rear_s = lead.odometer_m - j.vehicle_length_m - j.stop_line_route_m
        if v.movement == "left":
            return rear_s < j.turn_length_m + TURN_CLEAR_M
        return rear_s < j.clear_s_m

    # -- the step ------------------------------------------------------------------------
    def step(self) -> tuple[float, bool]:
        spec, sim = self.spec, self.sim
        sim.step()
        t = self.t = sim.time_s()
        for vid in sim.departed():
            if vid in self.vehicles:
                self._on_departure(vid)
        states = self.states = sim.tracked()
        nearby = sim.nearby()
        roads = self.truth.roads
        left_sig, through_sig, *opp_sig = sim.signal(roads.tls, self.links)
        left_sig = left_sig._replace(foes=tuple(opp_sig))
        green = through_sig.green
        if self.t0 <= t < self.arrivals_end and green and not self._was_green:
            self.greens += 1  # the first step of the period counts a green already on
        self._was_green = green
        signals: dict[str, LinkSignal] = {}
        for vid in states:
            v = self.vehicles[vid]
            if v.movement == "left":
                signals[vid] = left_sig
            elif v.movement == "through" and v.lane_is_study:
                signals[vid] = through_sig
            else:
                signals[vid] = UNSIGNALLED
        opposing_signal = {
            lane: x.state for lane, x in zip(roads.opposing_lanes, opp_sig, strict=True)
        }
        self.rec.record(
            t, states, nearby, spec.simulation.record_range_m, signals, opposing_signal, {}
        )
        for c in sim.collisions():
            if c.collider in self.vehicles or c.victim in self.vehicles:
                self.collisions.append(c)
        for vid, s in states.items():
            if s.edge == self.targets[vid]:
                self.reached.add(vid)
        for vid in sim.arrived():
            if vid in self.vehicles:
                self.reached.add(vid)
        self._drive_turners(t, states, nearby, left_sig)
        self._drive_lane(t, states, nearby, signals)
        if t >= self.arrivals_end - 1e-9 and len(self.reached) >= len(self.vehicles):
            self.completed = True
            return t, True
        return t, t >= self.t_end - 1e-9

    def _drive_turners(self, t, states, nearby, left_sig: LinkSignal) -> None:
        v_spec = self.spec.vehicle
        for vid, agent in self.turners.items():
            own = states.get(vid)
            if own is None:
                continue
            ahead = self._lead(vid, nearby)
            sig = left_sig
            course = None
            if ahead is not None and self._blocks(ahead[0]):
                course = self._course_to_follow(ahead[0], t)
                if course is None:
                    sig = CLOSED._replace(foes=left_sig.foes)
                    self.closed_steps[vid] = self.closed_steps.get(vid, 0) + 1
                else:
                    self.following_steps[vid] = self.following_steps.get(vid, 0) + 1
            can = self.turner_can[vid]
            if can.follows is not None:
                can.follows.course_ahead = course
            if can.hears_behind is not None:
                behind = _behind(own, states, self.vehicles)
                can.hears_behind.rear_automated = (
                    behind is not None and self.vehicles[behind].kind == "cav"
                )
            cmd = agent.act(t, states, nearby, sig)
            if cmd is None:
                continue
            if ahead is not None:
                lead = ahead[1]
                cap = following_cap_mps(
                    own.speed_mps,
                    lead.speed_mps,
                    lead.gap_m,
                    v_spec.comfort_decel_mps2,
                    v_spec.emergency_decel_mps2,
                    v_spec.min_gap_m,
                    self.dt,
                )
                if cap < cmd:
                    cmd = cap
                    self.capped_steps[vid] = self.capped_steps.get(vid, 0) + 1
                    if can.tells is not None and can.tells.course_for_behind(t) is not None:
                        # Off the course it tells a CAV behind it: told no more.
                        self.off_course.add(vid)
                    if can.commandable is not None:
                        can.commandable.commanded(cmd)
            self.sim.set_speed(vid, cmd)

    def _drive_lane(self, t, states, nearby, signals) -> None:
        stop_line = self.truth.stop_line_route_m
        for vid, driver in self.drivers.items():
            own = states.get(vid)
            if own is None:
                continue
            ahead = self._lead(vid, nearby)
            v = self.vehicles[vid]
            if v.movement == "left" and vid not in self.yielding:
                lead_state = states.get(ahead[0]) if ahead is not None else None
                first = ahead is None or (
                    lead_state is not None and lead_state.odometer_m >= stop_line
                )
                if first:
                    # First in line: its own gap acceptance at the junction is SUMO's.
                    self.sim.yield_at_junctions(vid)
                    self.yielding.add(vid)
            cmd = driver.speed(t, own, ahead[1] if ahead is not None else None, signals[vid])
            self.sim.set_speed(vid, cmd)

    def decision_times_s(self) -> list[float]:
        """Every controlled turner's decisions' wall times, s."""
        return [
            x
            for a in self.turners.values()
            if isinstance(a, TimesDecisions)
            for x in a.decision_times_s
        ]

    # -- the measures ----------------------------------------------------------------
    def summary(self, traj: pd.DataFrame, opp: pd.DataFrame, trip: pd.DataFrame) -> dict[str, Any]:
        """The approach's measures (docs/traffic.md, "what is measured")."""
        spec, truth = self.spec, self.truth
        size = (spec.vehicle.length_m, spec.vehicle.width_m)
        vehicles = self.vehicles
        kinds = {vid: v.kind for vid, v in vehicles.items()}
        moves = {vid: v.movement for vid, v in vehicles.items()}
        out: dict[str, Any] = {
            "volume_vphpl": spec.demand.opposing_volume_vphpl,
            "approach_volume_vphpl": spec.traffic.approach_volume_vphpl,
            "traffic_cav_share": spec.traffic.cav_share,
            "vehicles": len(vehicles),
            "vehicles_departed": len(self.departed),
            "controlled_turns": len(self.turners),
            "vehicles_unfinished": len(self.departed - self.reached),
            "vehicles_not_inserted": len(self.vehicles) - len(self.departed),
        }
        trip = trip[trip["vid"].isin(vehicles)].copy()
        trip["delay_s"] = tm.delay_s(trip)
        trip["kind"] = trip["vid"].map(kinds)
        trip["movement"] = trip["vid"].map(moves)
        # Every vehicle that entered: one still on its way at the end with its delay so
        # far (a lower bound); one that never got in is counted, not averaged.
        done = trip
        out["mean_delay_s"] = float(done["delay_s"].mean()) if len(done) else math.nan
        out["p95_delay_s"] = tm.quantile(done["delay_s"], 0.95)
        for (kind, move), g in done.groupby(["kind", "movement"]):
            out[f"mean_delay_{move}_{kind}_s"] = float(g["delay_s"].mean())
            out[f"p95_delay_{move}_{kind}_s"] = tm.quantile(g["delay_s"], 0.95)
        for move, g in done.groupby("movement"):
            out[f"mean_delay_{move}_s"] = float(g["delay_s"].mean())
        for kind, g in done.groupby("kind"):
            out[f"mean_delay_{kind}_s"] = float(g["delay_s"].mean())
            out[f"p95_delay_{kind}_s"] = tm.quantile(g["delay_s"], 0.95)
        lefts = traj[traj["vid"].map(moves) == "left"]
        out["left_turn_throughput_vph"] = tm.throughput_vph(
            tm.first_on_edge_s(lefts, truth.roads.turn_edge), self.t0, spec.traffic.duration_s
        )
        study = traj[traj["vid"].map(lambda x: vehicles[x].lane_is_study)]
        cross = tm.first_time_over_s(study, truth.stop_line_route_m)
        out["shared_lane_throughput_vph"] = tm.throughput_vph(
            cross, self.t0, spec.traffic.duration_s
        )
        in_period = int(((cross >= self.t0) & (cross < self.arrivals_end)).sum())
        out["shared_lane_greens"] = self.greens
        out["shared_lane_per_green"] = in_period / self.greens if self.greens else math.nan
        thr = spec.metrics
        humans = [vid for vid in vehicles if kinds[vid] == "hv" and vid in self.departed]
        brakes = 0
        for _vid, g in traj[traj["vid"].isin(humans)].groupby("vid"):
            brakes += m.abrupt_braking_events(
                g["accel_mps2"].to_numpy(),
                thr.abrupt_decel_mps2,
                g["speed_mps"].to_numpy(),
                self.dt,
                thr.abrupt_min_duration_s,
                thr.abrupt_min_speed_mps,
            )
        out["humans"] = len(humans)
        out["abrupt_brakes"] = brakes
        out["abrupt_brakes_per_100_human"] = 100.0 * brakes / len(humans) if humans else math.nan
        pairs, min_ttc = tm.rear_end_pairs(traj, spec.vehicle.length_m, TTC_THRESHOLD_S)
        out["rear_end_conflicts"] = pairs
        out["min_rear_ttc_s"] = min_ttc if math.isfinite(min_ttc) else math.nan
        out["opposing_delay_s"] = m.opposing_delay_s(opp, truth.major_speed_mps, self.dt)
        # Safety of every controlled turn, from the recorded bodies.
        opp_paths = safety.opposing_paths(opp, truth)
        opp_tracks = bodies.tracks(safety.merged_cut(opp, truth), *size)
        spans = {
            k: (float(tr.t_s[0]), float(tr.t_s[-1])) for k, tr in opp_tracks.items() if len(tr)
        }
        pets, yields, reds = [], 0, 0
        worst_vid, worst_foe = None, None
        for vid in self.turners:
            lead = traj[traj["vid"] == vid]
            if lead.empty:
                continue
            # Only opposing vehicles recorded within PET_WINDOW_S of its own span can come
            # closer than that (a PET lies between the two bodies' recorded times).
            t0, t1 = float(lead["time_s"].iloc[0]), float(lead["time_s"].iloc[-1])
            near = {
                k: tr
                for k, tr in opp_tracks.items()
                if k in spans
                and spans[k][0] <= t1 + PET_WINDOW_S
                and spans[k][1] >= t0 - PET_WINDOW_S
            }
            pet, enc = bodies.min_pet(bodies.encounters(bodies.Track.of(lead, *size), near))
            if not math.isnan(pet):
                if not pets or pet < min(pets):
                    worst_vid, worst_foe = vid, (enc.other if enc is not None else None)
                pets.append(pet)
            areas = safety.area_occupations(lead, opp_paths, truth)
            yields += safety.forced_yields(
                areas,
                opp_paths,
                truth,
                thr.forced_yield_decel_mps2,
                thr.forced_yield_horizon_s,
                thr.forced_yield_range_m,
            )
            reds += safety.red_entries(lead, truth.stop_line_route_m)
        out["min_pet_s"] = min(pets) if pets else math.nan
        out["min_pet_vehicle"] = worst_vid
        out["min_pet_foe"] = worst_foe
        out["forced_yields"] = yields
        out["red_entries"] = reds
        out["collisions"] = len(self.collisions)
        out["controlled_collisions"] = sum(
            1 for c in self.collisions if c.collider in self.turners or c.victim in self.turners
        )
        if self.collisions:
            c = self.collisions[0]
            out["collision_detail"] = f"{c.collider} hit {c.victim} on {c.lane}"
        out["turners_held_steps"] = sum(self.closed_steps.values())
        out["turners_following_steps"] = sum(self.following_steps.values())
        out["turners_off_course"] = len(self.off_course)
        tallies = [
            a.controller.tally
            for a in self.turners.values()
            if isinstance(a, SituationAwareAgent) and isinstance(a.controller, SituationAwareCAV)
        ]
        out["turns_followed_through"] = sum(x.followed_through for x in tallies)
        out["plans_too_close"] = sum(x.plans_too_close for x in tallies)
        out["turners_capped_steps"] = sum(self.capped_steps.values())
        out["completed"] = self.completed
        out["sim_end_s"] = self.t
        out["opposing_seen"] = int(opp["vid"].nunique()) if not opp.empty else 0
        times = self.decision_times_s()
        if times:
            out["turner_decision_median_s"] = float(pd.Series(times).median())
            out["turner_decision_p99_s"] = tm.quantile(pd.Series(times), 0.99)
        margin = spec.safety.pet_margin_s
        broken = []
        if out["controlled_collisions"]:
            broken.append(f"a controlled turner collided ({out.get('collision_detail')})")
        if yields:
            broken.append(f"{yields} opposing vehicle(s) forced to brake for a controlled turner")
        if pets and min(pets) < margin - 1e-9:
            broken.append(
                f"post-encroachment time {min(pets):.2f} s ({worst_vid}) below the "
                f"{margin:g} s margin"
            )
        if reds:
            broken.append(f"{reds} controlled turner(s) crossed the stop line on red")
        # Every sweep dimension's value, as a column of every episode.
        for name in sweep_dimensions.names():
            dim = sweep_dimensions.get(name)
            out.setdefault(dim.column, dim.read(spec) if dim.read is not None else math.nan)
        out["safety_ok"] = not broken
        out["safety_violation"] = "; ".join(broken) or None
        return out


def _behind(
    own: VehicleState, states: dict[str, VehicleState], vehicles: dict[str, ApproachVehicle]
) -> str | None:
    """The approach vehicle just behind ``own`` on its lane (the study lane's vehicles
    share the corridor's origin: their odometers compare)."""
    best, best_d = None, math.inf
    for vid, s in states.items():
        if vid == own.vid or not vehicles[vid].lane_is_study:
            continue
        d = own.odometer_m - s.odometer_m
        if 0.0 < d < best_d and s.edge == own.edge and s.lane_index == own.lane_index:
            best, best_d = vid, d
    return best


@dataclass(frozen=True, slots=True)
class _Can:
    """What a controlled turner hears from the traffic loop and tells it."""

    follows: FollowsThrough | None
    """The turner, if it is told the course of a CAV ahead."""
    hears_behind: HearsWhoIsBehind | None
    """The turner, if it is told whether the vehicle behind is automated."""
    commandable: Commandable | None
    """The turner, if it hears a command cut by the safe following speed."""
    tells: SharesCourse | None
    """Its controller, if it tells a CAV behind its committed course."""
