"""Agents: a sensor suite plus a controller, one per controlled vehicle.

The agent is where ground truth stops: it hands the vehicle's sensors the simulator's
states, and its controller only ever sees what the sensors return.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from leftturn.config import ScenarioSpec
from leftturn.control.base_av import AVObservation, BaseAV1, BaseAV2, stop_line_rule
from leftturn.control.cooperative import OpposingFleet
from leftturn.control.follower import (
    AggressiveDriver,
    DriverObservation,
    NormalDriver,
    SpectrumDriver,
    next_speed,
)
from leftturn.control.learned import (
    ObservationLayout,
    PolicyController,
    PolicyParams,
    Shield,
    load_policy,
)
from leftturn.control.situation_aware import CAVObservation, SituationAwareCAV
from leftturn.errors import InputError
from leftturn.experiment.rng import EpisodeRandom
from leftturn.registry import Strategy, followers, strategies
from leftturn.scenario.demand import FOLLOWER_ID, LEADER_ID
from leftturn.scenario.geometry import JunctionMap
from leftturn.sensing.localisation import Localiser
from leftturn.sensing.pedestrians import PeopleCamera, PeopleEyes, roadside_people
from leftturn.sensing.perception import nearest, perceive_lead, perceive_signal
from leftturn.sensing.sensors import FrontCamera, Gps, RearCamera
from leftturn.sensing.tracking import DetectionTracker, PeopleTracker
from leftturn.sensing.v2i import Insertion, RoadsideUnit, Upstream, V2IReceiver
from leftturn.sensing.v2v import CourseAhead, GapRequest, LaneWindow, YieldPromise
from leftturn.state import LinkSignal, VehicleState


class Agent(Protocol):
    def act(
        self,
        t_s: float,
        states: dict[str, VehicleState],
        nearby: dict[str, VehicleState],
        signal: LinkSignal,
    ) -> float | None:
        """Speed command for the next step, m/s; ``None`` leaves the vehicle to SUMO.
        ``signal``: what the vehicle's own movement's signal shows."""
        ...

    def summary(self, prefix: str) -> dict[str, Any]: ...

    def reach_m(self, own: VehicleState) -> float:
        """How far from the junction's centre its sensors may see at the next step, m,
        from where it is now (0: it sees only what ``states`` holds)."""
        ...


def _sensor_reach_m(own: VehicleState, center_xy: tuple[float, float], range_m: float) -> float:
    """Everything a sensor with ``range_m`` of ``own`` sees lies this close to the centre
    (the triangle inequality), one step of travel included, m."""
    return math.hypot(own.x_m - center_xy[0], own.y_m - center_xy[1]) + range_m + _STEP_TRAVEL_M


# More than any vehicle covers in one step: the reach is set a step before it is used.
_STEP_TRAVEL_M = 10.0


@runtime_checkable
class AsksForGaps(Protocol):
    """An agent that asks connected opposing vehicles over V2V to keep out of its conflict
    areas, and hears their replies (``[cooperation]``)."""

    promises: tuple[YieldPromise, ...]
    """The replies to its last request, for its next decision."""

    def v2v_request(self, t_s: float, own: VehicleState) -> GapRequest | None: ...


@runtime_checkable
class ReportsIntent(Protocol):
    """An agent whose controller estimates the follower's intent (for the episode's
    intent frame)."""

    def intent_history(self) -> list[tuple[float, float]]: ...


@runtime_checkable
class HearsWhoIsBehind(Protocol):
    """An agent told over V2V whether the vehicle behind it is automated (traffic)."""

    rear_automated: bool


@runtime_checkable
class FollowsThrough(Protocol):
    """An agent the traffic loop tells the committed course of the CAV ahead on its path
    (V2V), which it may follow through the same gap."""

    course_ahead: CourseAhead | None


@runtime_checkable
class SharesCourse(Protocol):
    """A controller that tells a CAV behind it its committed course (V2V)."""

    def course_for_behind(self, t_s: float) -> CourseAhead | None: ...


@runtime_checkable
class SeesPeople(Protocol):
    """An agent that sees people on foot (``[pedestrians]``): the episode loop gives its
    eyes the people and the walk signals of each step."""

    eyes: PeopleEyes | None


@runtime_checkable
class TimesDecisions(Protocol):
    """An agent that keeps the wall time of each of its controller's decisions, s."""

    decision_times_s: list[float]


@runtime_checkable
class Commandable(Protocol):
    """An agent whose command of a step may be replaced from outside
    (:meth:`~leftturn.experiment.episode.Episode.command`): it hears the command applied."""

    def commanded(self, speed_mps: float) -> None: ...


@runtime_checkable
class NeedsWindows(Protocol):
    """A controller that says when it needs each conflict area (the V2V request) and
    whether it is committed to crossing."""

    windows: tuple[LaneWindow, ...]
    committed: bool


@runtime_checkable
class Recognising(Protocol):
    """A controller with an intent recogniser (its ``history`` of P(aggressive))."""

    recogniser: Any


class AVController(Protocol):
    """A leader controller that sees what a base AV sees."""

    def act(self, obs: AVObservation) -> float:
        """The speed command for the next step, m/s."""
        ...

    def summary(self) -> dict[str, Any]: ...


class CAVController(Protocol):
    """A leader controller that also has the rear camera and V2I."""

    def act(self, obs: CAVObservation) -> float: ...
    def summary(self) -> dict[str, Any]: ...


@dataclass
class BaseAVAgent:
    """A base AV: GPS and front camera in, speed out."""

    vid: str
    controller: AVController
    gps: Gps
    localiser: Localiser
    front: FrontCamera
    tracker: DetectionTracker
    dt_s: float
    center_xy: tuple[float, float]
    """The junction's centre (what :meth:`reach_m` measures from), m."""
    decision_times_s: list[float] = field(default_factory=list)
    eyes: PeopleEyes | None = None
    """Its front camera for people (``[pedestrians]``; None: there are none)."""
    _last_cmd: float | None = field(default=None, init=False)

    def act(self, t_s, states, nearby, signal) -> float | None:
        own = states[self.vid]
        # The sensors draw from one generator: in this order, always (GPS, then camera).
        ego = self.localiser.update(self.gps.measure(t_s, own), self._last_cmd)
        front = self.tracker.update(self.front.measure(t_s, own, nearby))
        if self.eyes is not None:
            front = replace(front, people=self.eyes.see(t_s, own), walks=self.eyes.walks)
        obs = AVObservation(
            ego=ego,
            front=front,
            dt_s=self.dt_s,
            signal=signal,
        )
        self._last_cmd = _timed(self.controller.act, obs, self.decision_times_s)
        return self._last_cmd

    def summary(self, prefix: str) -> dict[str, Any]:
        return _prefixed(prefix, self.controller.summary(), self.decision_times_s)

    def reach_m(self, own: VehicleState) -> float:
        return _sensor_reach_m(own, self.center_xy, self.front.range_m)

    def commanded(self, speed_mps: float) -> None:
        """The command applied at this step, replacing its controller's (its localiser's
        next prediction uses it)."""
        self._last_cmd = speed_mps


@dataclass
class SituationAwareAgent:
    """The CAV: GPS, rear and front cameras, and the V2I radio in; speed out."""

    vid: str
    controller: CAVController
    gps: Gps
    localiser: Localiser
    rear: RearCamera
    front: FrontCamera
    tracker: DetectionTracker
    rsu: RoadsideUnit
    radio: V2IReceiver
    center_xy: tuple[float, float]
    dt_s: float
    decision_times_s: list[float] = field(default_factory=list)
    promises: tuple[YieldPromise, ...] = ()
    """The connected opposing vehicles' latest V2V replies (set by the episode loop)."""
    rear_automated: bool = False
    """The vehicle behind is a CAV that says so over V2V (set by the traffic loop)."""
    course_ahead: CourseAhead | None = None
    """The committed course of the CAV ahead it may follow (set by the traffic loop)."""
    eyes: PeopleEyes | None = None
    """Its front camera for people, and the roadside unit's reach for them
    (``[pedestrians]``; None: there are none)."""
    _last_cmd: float | None = field(default=None, init=False)
    _needs_windows: bool = field(default=False, init=False)
    """Does its controller say when it needs the areas (asked once, not every step)?"""

    def __post_init__(self) -> None:
        self._needs_windows = isinstance(self.controller, NeedsWindows)

    def act(self, t_s, states, nearby, signal) -> float | None:
        own = states[self.vid]
        others = {**nearby, **states}
        dist = math.hypot(own.x_m - self.center_xy[0], own.y_m - self.center_xy[1])
        # The sensors draw from one generator: in this order, always (GPS, rear camera,
        # front camera).
        ego = self.localiser.update(self.gps.measure(t_s, own), self._last_cmd)
        rear = self.rear.measure(t_s, own, others)
        front = self.tracker.update(self.front.measure(t_s, own, nearby))
        if self.eyes is not None:
            eyes = self.eyes
            front = replace(front, people=eyes.see(t_s, own), walks=eyes.walks)
            seen = roadside_people(eyes.people, self.center_xy, eyes.range_m, eyes.camera.crossings)
            message = self.rsu.broadcast(t_s, nearby, seen, eyes.walks)
        else:
            message = self.rsu.broadcast(t_s, nearby)
        obs = CAVObservation(
            ego=ego,
            rear=rear,
            front=front,
            v2i=self.radio.step(t_s, message, dist),
            dt_s=self.dt_s,
            signal=signal,
            promises=self.promises,
            rear_automated=self.rear_automated,
            ahead=self.course_ahead,
        )
        self._last_cmd = _timed(self.controller.act, obs, self.decision_times_s)
        return self._last_cmd

    def summary(self, prefix: str) -> dict[str, Any]:
        out = _prefixed(prefix, self.controller.summary(), self.decision_times_s)
        out[f"{prefix}_v2i_received"] = self.radio.received
        out[f"{prefix}_v2i_lost"] = self.radio.lost
        return out

    def reach_m(self, own: VehicleState) -> float:
        cameras = max(self.front.range_m, self.rear.range_m)
        return max(_sensor_reach_m(own, self.center_xy, cameras), self.rsu.reach_m)

    def commanded(self, speed_mps: float) -> None:
        """The command applied at this step, replacing its controller's (its localiser's
        next prediction uses it)."""
        self._last_cmd = speed_mps

    def v2v_request(self, t_s: float, own: VehicleState) -> GapRequest | None:
        """Its gap request after this step's decision, sent from where it is; None when it
        needs no conflict area (or does not ask)."""
        if not self._needs_windows:
            return None
        windows, committed = self.controller.windows, bool(self.controller.committed)
        return GapRequest(t_s, own.x_m, own.y_m, windows, committed) if windows else None

    def intent_history(self) -> list[tuple[float, float]]:
        if not isinstance(self.controller, Recognising):
            return []
        return list(self.controller.recogniser.history)


def _timed(act: Callable[[Any], float], obs: Any, times: list[float]) -> float:
    """One controller decision, its wall time appended to ``times``."""
    t0 = time.perf_counter()
    cmd = act(obs)
    times.append(time.perf_counter() - t0)
    return cmd


def _prefixed(prefix: str, summary: dict[str, Any], times: list[float]) -> dict[str, Any]:
    out = {f"{prefix}_{k}": v for k, v in summary.items()}
    if times:
        d = np.array(times)
        out[f"{prefix}_decision_median_s"] = float(np.median(d))
        out[f"{prefix}_decision_p99_s"] = float(np.quantile(d, 0.99))
    return out


class DriverModel(Protocol):
    def accel(self, obs: DriverObservation) -> float: ...


@dataclass
class FollowerAgent:
    """A human driver model behind the leader; it perceives the leader directly."""

    vid: str
    leader_vid: str
    driver: DriverModel
    junction: JunctionMap
    dt_s: float
    yellow_decel_mps2: float
    """The hardest it brakes for a yellow (``vehicle.yellow_stop_decel_mps2``), m/s^2."""

    def act(self, t_s, states, nearby, signal) -> float | None:
        own = states[self.vid]
        lead = nearest(
            perceive_lead(own, states.get(self.leader_vid), self.junction),
            perceive_signal(own, signal, self.junction, self.yellow_decel_mps2),
        )
        obs = DriverObservation(
            t_s=t_s,
            speed_mps=own.speed_mps,
            speed_limit_mps=self.junction.major_speed_mps,
            lead=lead,
            dt_s=self.dt_s,
        )
        return next_speed(own.speed_mps, self.driver.accel(obs), self.dt_s)

    def reach_m(self, own: VehicleState) -> float:
        return 0.0  # it perceives the leader (in ``states``) and its signal only

    def summary(self, prefix: str) -> dict[str, Any]:
        # Its true level on the spectrum (0 careful, 1 aggressive); NaN for a model that
        # has none.
        return {f"{prefix}_aggressiveness": float(getattr(self.driver, "aggressiveness", math.nan))}


def make_fleet(
    spec: ScenarioSpec, rnd: EpisodeRandom, junction: JunctionMap
) -> OpposingFleet | None:
    """The connected opposing vehicles of an episode; None when there are none."""
    if spec.cooperation.cav_share <= 0.0:
        return None
    return OpposingFleet(
        spec.cooperation,
        junction,
        rnd.connected_draw,
        spec.conflict.buffers_m()[0],
        spec.simulation.step_length_s,
        spec.safety.queue_speed_mps,
    )


@dataclass(frozen=True)
class StrategyContext:
    """What a strategy's controller is built from, for one episode."""

    spec: ScenarioSpec
    junction: JunctionMap
    own_position_std_m: float
    """Its localiser's settled position error, m."""
    camera_std: tuple[float, float]
    """Its front camera tracker's settled (distance m, speed m/s) error."""
    strategy: str
    params: Any = None
    """The strategy's own parameters (its registered model, from ``[strategy.<name>]``),
    or None."""


def _base_controller(decision_field: str, cls: type):
    def build(ctx: StrategyContext):
        spec = ctx.spec
        rule = stop_line_rule(
            spec,
            ctx.junction,
            ctx.own_position_std_m,
            ctx.camera_std,
            getattr(spec.base_av, decision_field),
        )
        return cls(spec.base_av, ctx.junction, spec.vehicle, rule)

    return build


def _situation_aware(ctx: StrategyContext) -> SituationAwareCAV:
    return SituationAwareCAV.from_scenario(
        ctx.spec, ctx.junction, ctx.own_position_std_m, ctx.camera_std
    )


def _policy(ctx: StrategyContext) -> PolicyController:
    """An outside policy (``[strategy.policy]``) behind the shield (``env.safety_shield``),
    seeing what the CAV sees."""
    spec, junction = ctx.spec, ctx.junction
    params = ctx.params if ctx.params is not None else PolicyParams()
    envelope = SituationAwareCAV.from_scenario(
        spec, junction, ctx.own_position_std_m, ctx.camera_std
    )
    dt = spec.simulation.step_length_s
    shield = (
        Shield(envelope, junction, spec.vehicle, spec.cav, spec.env, dt)
        if spec.env.safety_shield
        else None
    )
    return PolicyController(
        ObservationLayout.of(spec.env, junction),
        envelope,
        junction,
        spec.vehicle,
        action_bounds_mps2(spec),
        dt,
        shield,
        None if params.external else load_policy(params),
    )


def action_bounds_mps2(spec: ScenarioSpec) -> tuple[float, float]:
    """The acceleration an outside policy may ask for: (-its brake limit, the vehicle's
    top acceleration), m/s^2 (``env.brake_limit``)."""
    v = spec.vehicle
    brake = v.comfort_decel_mps2 if spec.env.brake_limit == "comfort" else v.emergency_decel_mps2
    return -brake, v.max_accel_mps2


SUMO_STRATEGY = Strategy(None)
BASE1 = Strategy(_base_controller("base1_decision", BaseAV1), "av")
BASE2 = Strategy(_base_controller("base2_decision", BaseAV2), "av")
SITUATION_AWARE = Strategy(_situation_aware, "cav")
POLICY = Strategy(_policy, "cav", params=PolicyParams, label="learned policy")


def aggressive_driver(spec: ScenarioSpec) -> DriverModel:
    return AggressiveDriver(spec.aggressive)


def normal_driver(spec: ScenarioSpec) -> DriverModel:
    return NormalDriver(spec.normal)


def spectrum_driver(spec: ScenarioSpec) -> DriverModel:
    return SpectrumDriver(spec.normal, spec.aggressive, spec.spectrum.level)


def sumo_driver(spec: ScenarioSpec) -> None:
    return None


def check_names(strategy: str, follower: str) -> None:
    strategies.check(strategy, "strategy")
    followers.check(follower, "follower")


@dataclass(frozen=True)
class LeaderParts:
    """What a controlled leader's agent is built from: its controller, the sensors every
    leader carries (GPS and the localiser over it, the front camera and the tracker over
    that), and what more sensors are made from."""

    controller: Any
    gps: Gps
    localiser: Localiser
    tracker: DetectionTracker
    front: FrontCamera
    spec: ScenarioSpec
    junction: JunctionMap
    rnd: EpisodeRandom
    upstream: tuple[Upstream, ...]
    insertion: Insertion
    """How SUMO puts the opposing drivers in from the road beyond (their type's)."""
    vid: str = LEADER_ID
    rsu: RoadsideUnit | None = None
    """The roadside unit it hears (None: one of its own; traffic's CAVs share one)."""

    def every_leaders(self) -> dict[str, Any]:
        """The agent fields every leader has."""
        return {
            "vid": self.vid,
            "controller": self.controller,
            "gps": self.gps,
            "localiser": self.localiser,
            "tracker": self.tracker,
            "dt_s": self.spec.simulation.step_length_s,
            "front": self.front,
            "center_xy": self.junction.center_xy,
        }


def _av_agent(p: LeaderParts) -> Agent:
    """An AV's agent: GPS, front camera, its signal (:class:`AVObservation`)."""
    return BaseAVAgent(**p.every_leaders())


def _cav_agent(p: LeaderParts) -> Agent:
    """A CAV's agent: an AV's sensors, the rear camera and V2I from the roadside unit
    (:class:`CAVObservation`)."""
    return SituationAwareAgent(
        **p.every_leaders(),
        rear=RearCamera(p.spec.sensors, p.junction, p.rnd.sensors),
        rsu=p.rsu or RoadsideUnit(p.spec.v2i, p.junction, p.upstream, p.insertion),
        radio=V2IReceiver(p.spec.v2i, p.rnd.v2i),
    )


LEADER_AGENTS = {"av": _av_agent, "cav": _cav_agent}
"""A strategy's ``observation`` -> what builds its leader's agent around its controller."""


def make_agents(
    spec: ScenarioSpec,
    strategy: str,
    follower: str,
    rnd: EpisodeRandom,
    junction: JunctionMap,
    upstream: tuple[Upstream, ...] = (),
) -> dict[str, Agent]:
    """The agents of one episode, keyed by vehicle id (absent: SUMO drives it). The
    strategy and the follower model come from their registries. ``upstream``: the opposing
    vehicles still to enter the network, for a roadside unit or a front camera that sees
    past the network's edge (:class:`~leftturn.sensing.v2i.RoadsideUnit`,
    :class:`~leftturn.sensing.sensors.FrontCamera`)."""
    check_names(strategy, follower)
    dt = spec.simulation.step_length_s
    agents: dict[str, Agent] = {}
    leader = make_leader_agent(spec, strategy, rnd, junction, upstream)
    if leader is not None:
        agents[LEADER_ID] = leader
    driver = followers.get(follower)(spec)
    if driver is not None:
        agents[FOLLOWER_ID] = FollowerAgent(
            FOLLOWER_ID, LEADER_ID, driver, junction, dt, spec.vehicle.yellow_stop_decel_mps2
        )
    return agents


def make_leader_agent(
    spec: ScenarioSpec,
    strategy: str,
    rnd: EpisodeRandom,
    junction: JunctionMap,
    upstream: tuple[Upstream, ...] = (),
    vid: str = LEADER_ID,
    rsu: RoadsideUnit | None = None,
) -> Agent | None:
    """The agent of a left-turner that ``strategy`` drives (None: SUMO drives it): its
    controller from the registry, inside the sensors its observation names."""
    strategies.check(strategy, "strategy")
    dt = spec.simulation.step_length_s
    sens = spec.sensors
    localiser = Localiser(sens.gps_std_m, sens.speed_std_mps)
    tracker = DetectionTracker(sens.front_camera_distance_std_m, sens.front_camera_speed_std_mps)
    entry = strategies.get(strategy)
    if entry.controller is None:
        return None
    ctx = StrategyContext(
        spec,
        junction,
        localiser.steady_position_std_m(dt),
        tracker.steady_std(dt),
        strategy,
        spec.strategy_params(strategy),
    )
    if entry.observation not in LEADER_AGENTS:
        raise InputError(
            f"strategy {strategy!r}: observation {entry.observation!r}; allowed: "
            f"{', '.join(LEADER_AGENTS)}"
        )
    v = spec.vehicle
    insertion = Insertion(v.length_m, v.min_gap_m, v.comfort_decel_mps2)
    parts = LeaderParts(
        entry.controller(ctx),
        Gps(sens, rnd.sensors),
        localiser,
        tracker,
        FrontCamera(sens, junction, rnd.sensors, upstream, insertion),
        spec,
        junction,
        rnd,
        upstream,
        insertion,
        vid,
        rsu,
    )
    agent = LEADER_AGENTS[entry.observation](parts)
    if spec.pedestrians.enabled and junction.crosswalks:
        see_people(agent, spec, junction, rnd)
    return agent


def see_people(agent: Agent, spec: ScenarioSpec, junction: JunctionMap, rnd: EpisodeRandom) -> None:
    """Give a leader's agent its front camera for people, and the roadside unit's reach
    for them: the sensing range around every crosswalk it drives over."""
    sens = spec.sensors
    assert rnd.people_sensors is not None  # from_seed makes it
    crossings = frozenset(c.edge for c in junction.crosswalks if not c.walking_area)
    cx, cy = junction.center_xy
    reach = max(
        math.hypot(c.origin_xy[0] - cx, c.origin_xy[1] - cy) + c.length_m
        for c in junction.crosswalks
    )
    camera = PeopleCamera(
        sens.front_camera_range_m,
        sens.front_camera_distance_std_m,
        sens.front_camera_speed_std_mps,
        rnd.people_sensors,
        crossings,
    )
    if isinstance(agent, SeesPeople):
        tracker = PeopleTracker(sens.front_camera_distance_std_m, sens.front_camera_speed_std_mps)
        agent.eyes = PeopleEyes(camera, tracker, reach + spec.pedestrians.sensing_range_m)
