"""Agents: a sensor suite plus a controller, one per controlled vehicle.

The agent is where ground truth stops: it hands the vehicle's sensors the simulator's
states, and its controller only ever sees what the sensors return.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, Protocol

import numpy as np

from leftturn.config import CooperationSpec, ScenarioSpec
from leftturn.control.base_av import AVObservation, BaseAV1, BaseAV2, stop_line_rule
from leftturn.control.cooperative import latest_entry_s, yielding_speed_mps
from leftturn.control.follower import (
    AggressiveDriver,
    DriverObservation,
    NormalDriver,
    SpectrumDriver,
    next_speed,
)
from leftturn.control.situation_aware import CAVObservation, SituationAwareCAV
from leftturn.errors import InputError
from leftturn.experiment.rng import EpisodeRandom
from leftturn.registry import Strategy, followers, strategies
from leftturn.scenario.demand import FOLLOWER_ID, LEADER_ID
from leftturn.scenario.geometry import JunctionMap
from leftturn.sensing.localisation import Localiser
from leftturn.sensing.perception import nearest, perceive_lead, perceive_signal
from leftturn.sensing.sensors import FrontCamera, Gps, RearCamera
from leftturn.sensing.tracking import DetectionTracker
from leftturn.sensing.v2i import Insertion, RoadsideUnit, Upstream, V2IReceiver
from leftturn.sensing.v2v import GapRequest, LaneWindow, YieldPromise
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
    _last_cmd: float | None = field(default=None, init=False)

    def act(self, t_s, states, nearby, signal) -> float | None:
        own = states[self.vid]
        obs = AVObservation(
            ego=self.localiser.update(self.gps.measure(t_s, own), self._last_cmd),
            front=self.tracker.update(self.front.measure(t_s, own, nearby)),
            dt_s=self.dt_s,
            signal=signal,
        )
        self._last_cmd = _timed(self.controller.act, obs, self.decision_times_s)
        return self._last_cmd

    def summary(self, prefix: str) -> dict[str, Any]:
        return _prefixed(prefix, self.controller.summary(), self.decision_times_s)

    def reach_m(self, own: VehicleState) -> float:
        return _sensor_reach_m(own, self.center_xy, self.front.range_m)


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
    _last_cmd: float | None = field(default=None, init=False)

    def act(self, t_s, states, nearby, signal) -> float | None:
        own = states[self.vid]
        others = {**nearby, **states}
        dist = math.hypot(own.x_m - self.center_xy[0], own.y_m - self.center_xy[1])
        obs = CAVObservation(
            ego=self.localiser.update(self.gps.measure(t_s, own), self._last_cmd),
            rear=self.rear.measure(t_s, own, others),
            front=self.tracker.update(self.front.measure(t_s, own, nearby)),
            v2i=self.radio.step(t_s, self.rsu.broadcast(t_s, nearby), dist),
            dt_s=self.dt_s,
            signal=signal,
            promises=self.promises,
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

    def v2v_request(self, t_s: float, own: VehicleState) -> GapRequest | None:
        """Its gap request after this step's decision, sent from where it is; None when it
        needs no conflict area (or does not ask)."""
        windows = getattr(self.controller, "windows", ())
        committed = getattr(self.controller, "mode", None) in ("turn", "pulling")
        return GapRequest(t_s, own.x_m, own.y_m, windows, committed) if windows else None

    def intent_history(self) -> list[tuple[float, float]]:
        recogniser = getattr(self.controller, "recogniser", None)
        return list(recogniser.history) if recogniser is not None else []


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


@dataclass
class OpposingFleet:
    """The connected vehicles of the opposing stream (``[cooperation]``). Each step the
    CAV's gap request is met, or not, as a whole (:meth:`_agreements`): if every vehicle
    that would otherwise be in a requested conflict area during its window can keep out
    of it (connected, in radio range, able to slow at most ``comfort_decel_mps2``, never
    below ``min_speed_mps``, and delayed by at most ``max_delay_s`` in all), or is held
    back behind one that does, those vehicles slow so that they enter only ``margin_s``
    after the window; otherwise nobody does, and the CAV waits as it would. A vehicle
    that agreed never speeds up until it is released: once it is in the area, or its
    time has come and the CAV no longer needs its lane's area (held until then at no more
    than the speed it slowed to), or once something else (a red light, its leader) has
    slowed it below the queue speed, unless the CAV is turning on its promise.

    Each vehicle knows its own position and speed; whether it is connected is one draw
    per vehicle from the episode's seed."""

    spec: CooperationSpec
    junction: JunctionMap
    draw: Callable[[str], float]
    buffer_in_m: float
    dt_s: float
    queue_speed_mps: float
    """Below this the CAV predicts a vehicle as a queue that may launch at any moment
    (``safety.queue_speed_mps``), m/s."""
    _connected: dict[str, bool] = field(default_factory=dict, init=False)
    _not_before: dict[str, float] = field(default_factory=dict, init=False)
    _free_entry: dict[str, float] = field(default_factory=dict, init=False)
    """When each vehicle would have entered, at the speed it had when it first agreed."""
    cooperated: set[str] = field(default_factory=set, init=False)
    """Vehicles that slowed for the CAV at least once."""
    requests: int = field(default=0, init=False)
    yielded_s: float = field(default=0.0, init=False)
    """The delay the cooperating vehicles agreed to, summed, s (each vehicle's latest
    entry time it accepted against its entry at the speed it had when it agreed)."""

    @cached_property
    def _entry_m(self) -> dict[int, float]:
        """Where each opposing lane's area begins for a vehicle's front, m past the stop
        line."""
        return {
            p.opposing_lane: p.opposing_in_m - self.buffer_in_m for p in self.junction.conflicts
        }

    @cached_property
    def _span_m(self) -> dict[int, float]:
        """How far a front drives from the start of its lane's area (:attr:`_entry_m`)
        until its rear leaves it, less the length, m: the area's own extent and twice the
        buffer before it (the way in, and the same again past the way out)."""
        return {
            p.opposing_lane: p.opposing_out_m - p.opposing_in_m + 2.0 * self.buffer_in_m
            for p in self.junction.conflicts
        }

    def is_connected(self, vid: str) -> bool:
        hit = self._connected.get(vid)
        if hit is None:
            hit = self._connected[vid] = self.draw(vid) < self.spec.cav_share
        return hit

    def act(
        self, t_s: float, nearby: dict[str, VehicleState], request: GapRequest | None
    ) -> tuple[dict[str, float], list[str], tuple[YieldPromise, ...]]:
        """(speed commands, vehicles released back to their own driving, the promises of
        the vehicles that keep out: the V2V reply) for this step."""
        c = self.spec
        if request is not None:
            self.requests += 1
        windows = {w.lane: w for w in request.windows} if request is not None else {}
        entry = self._entry_m
        for vid in [v for v in self._not_before if v not in nearby]:
            del self._not_before[vid]  # out of range: long past the junction
        # Every vehicle on the opposing through path, by lane, nearest first.
        lanes: dict[int, list[tuple[float, str, VehicleState]]] = {}
        for s, lane, to_stop in self.junction.opposing_view(nearby):
            if lane in entry:
                lanes.setdefault(lane, []).append((to_stop + entry[lane], s.vid, s))
        for cars in lanes.values():
            cars.sort()
        if request is not None:
            agreed = self._agreements(t_s, request, windows, lanes)
            for vid, (not_before, free) in (agreed or {}).items():
                before = self._not_before.get(vid)
                self._free_entry.setdefault(vid, free)
                self.yielded_s += not_before - (free if before is None else before)
                self._not_before[vid] = not_before  # later than before: see _agreements
                self.cooperated.add(vid)
        commands: dict[str, float] = {}
        releases: list[str] = []
        promises: list[YieldPromise] = []
        for lane, cars in lanes.items():
            w = windows.get(lane)
            for to_entry, vid, s in cars:
                if vid not in self._not_before:
                    continue
                v = s.speed_mps
                needed = w is not None and self._hears(request, s) and t_s < w.end_s + c.margin_s
                # Stopped or crawling (a red light, its leader), the CAV reads it as a
                # queue that may launch at any moment: its prediction already covers it
                # speeding up, and holding it there would block its lane for good. Not
                # while the CAV turns on its promise, though: it is kept to the end.
                crawling = v < self.queue_speed_mps and not (
                    needed and request is not None and request.committed
                )
                if to_entry <= 0.0 or crawling or (t_s >= self._not_before[vid] and not needed):
                    del self._not_before[vid]
                    releases.append(vid)
                    continue
                # Released, it would speed up again: not while the CAV still needs its
                # lane's area (the CAV predicted it at the speed it slowed to).
                u = yielding_speed_mps(
                    t_s, v, to_entry, self._not_before[vid], c.comfort_decel_mps2, c.min_speed_mps
                )
                commands[vid] = min(v, max(v - c.comfort_decel_mps2 * self.dt_s, u))
                promises.append(
                    YieldPromise(lane, to_entry - entry[lane], v, t_s, self._not_before[vid])
                )
        return commands, releases, tuple(promises)

    def _hears(self, request: GapRequest | None, s: VehicleState) -> bool:
        return request is not None and (
            math.hypot(s.x_m - request.x_m, s.y_m - request.y_m) <= self.spec.v2v_range_m
        )

    def _agreements(
        self,
        t_s: float,
        request: GapRequest,
        windows: dict[int, LaneWindow],
        lanes: dict[int, list[tuple[float, str, VehicleState]]],
    ) -> dict[str, tuple[float, float]] | None:
        """Who slows for the request, and to when: {vehicle: (enter no earlier than, when
        it would have entered)}; None when the request cannot be met.

        It is met only if, in every requested lane, each vehicle that would be in the
        area during its window (widened by ``margin_s``) can keep out of it, or is held
        back behind one that does (opposing vehicles keep their lanes). Otherwise nobody
        slows for it: a vehicle slowing for a gap that cannot open only closes others."""
        c = self.spec
        length = self.junction.vehicle_length_m
        out: dict[str, tuple[float, float]] = {}
        for lane, w in windows.items():
            until = w.end_s + c.margin_s
            held = False
            for to_entry, vid, s in lanes.get(lane, ()):
                v = max(s.speed_mps, 0.1)
                leave = t_s + (to_entry + length + self._span_m[lane]) / v
                if leave <= w.start_s - c.margin_s:
                    continue  # through before the window
                enter = t_s + max(to_entry, 0.0) / v
                if enter >= until:
                    break  # after it, and so is everyone behind (no overtaking)
                if held:
                    continue  # behind one that keeps out: it cannot pass it
                if self._not_before.get(vid, -math.inf) >= until:
                    held = True  # it has agreed already
                    continue
                can = (
                    to_entry > 0.0
                    and s.speed_mps >= self.queue_speed_mps
                    and self.is_connected(vid)
                    and self._hears(request, s)
                    and latest_entry_s(t_s, v, to_entry, c.comfort_decel_mps2, c.min_speed_mps)
                    >= until
                    and until - self._free_entry.get(vid, enter) <= c.max_delay_s
                )
                if not can:
                    return None
                out[vid] = (until, enter)
                held = True
        return out

    NOBODY: ClassVar[dict[str, Any]] = {
        "opposing_connected_seen": 0,
        "opposing_cooperated": 0,
        "v2v_requests": 0,
        "opposing_yield_delay_s": 0.0,
    }
    """The summary of an episode without connected opposing vehicles."""

    def summary(self) -> dict[str, Any]:
        return {
            "opposing_connected_seen": sum(self._connected.values()),
            "opposing_cooperated": len(self.cooperated),
            "v2v_requests": self.requests,
            "opposing_yield_delay_s": self.yielded_s,
        }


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


SUMO_STRATEGY = Strategy(None)
BASE1 = Strategy(_base_controller("base1_decision", BaseAV1), "av")
BASE2 = Strategy(_base_controller("base2_decision", BaseAV2), "av")
SITUATION_AWARE = Strategy(_situation_aware, "cav")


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


    def every_leaders(self) -> dict[str, Any]:
        """The agent fields every leader has."""
        return {
            "vid": LEADER_ID,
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
        rsu=RoadsideUnit(p.spec.v2i, p.junction, p.upstream, p.insertion),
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
    sens = spec.sensors
    localiser = Localiser(sens.gps_std_m, sens.speed_std_mps)
    tracker = DetectionTracker(sens.front_camera_distance_std_m, sens.front_camera_speed_std_mps)
    entry = strategies.get(strategy)
    if entry.controller is not None:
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
        )
        agents[LEADER_ID] = LEADER_AGENTS[entry.observation](parts)
    driver = followers.get(follower)(spec)
    if driver is not None:
        agents[FOLLOWER_ID] = FollowerAgent(
            FOLLOWER_ID, LEADER_ID, driver, junction, dt, spec.vehicle.yellow_stop_decel_mps2
        )
    return agents
