"""The situation-aware left-turning CAV (Section III, steps A to D).

Every step it (A) updates its estimate of the follower from the rear camera and its GPS and
classifies it with Bayes' theorem; (B) takes the roadside unit's latest report of the
opposing traffic and predicts each vehicle's occupation of its conflict area; (C) finds the
earliest stop-line arrival at which its own occupations, on its outflow profile, overlap
none; and (D) follows a trapezoid to the initial point of deceleration, the inflow profile
to the stop line and the outflow profile into the minor road.

Behind an aggressive follower it may cruise up to the limit + 2.24 m/s to catch the
earliest gap and clear the shared lane; behind a careful one (or before it knows) it stays
within the limit. With no gap it can reach, it approaches to stop at the stop line and
turns at the first moment one opens. Whatever the plan says, near the stop line its own
front camera must confirm the gap, or it stops; it re-plans when the prediction changes.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field, replace
from typing import Any, Generic, TypeVar

import numpy as np

from leftturn.config import (
    CAVSpec,
    ConflictSpec,
    CooperationSpec,
    IntentSpec,
    SafetySpec,
    ScenarioSpec,
    V2ISpec,
    VehicleSpec,
)
from leftturn.intent.bayes import Recogniser
from leftturn.intent.estimation import FollowerEstimate, KalmanEstimator, RawEstimator
from leftturn.intent.level import LevelEstimator
from leftturn.planning.approach import (
    ApproachPlan,
    ProfileBounds,
    cruise_grid,
    outflow_for,
    plan_for_arrival_grid,
    plan_grid,
    warm_plan_grid,
)
from leftturn.planning.conflicts import (
    EXACT,
    CarFollowing,
    Interval,
    QueueStart,
    Uncertainty,
    sightings,
)
from leftturn.planning.crosswalk import PersonEnvelope, person_envelope
from leftturn.planning.crosswalk import occupations as person_occupations
from leftturn.planning.following import CAV_REACTION_S, keeps_behind
from leftturn.planning.gaps import (
    camera_uncertainty,
    earliest_gap_s,
    first_outside_s,
    first_time_at_s,
    following_step_s,
    hold_point_m,
    is_gap,
    keep_promises,
    occupation_offsets,
    opposing_following,
    opposing_top_speed_mps,
    own_areas,
    predicted_occupations,
    queue_start,
    queue_under,
    signal_blocks,
)
from leftturn.planning.profiles import ProfileResult, briskest_launch
from leftturn.scenario.geometry import JunctionMap
from leftturn.sensing.sensors import EgoReading, FrontReading, RearReading
from leftturn.sensing.v2i import V2IMessage
from leftturn.sensing.v2v import CourseAhead, LaneWindow, YieldPromise
from leftturn.state import (
    ALWAYS_PERMISSIVE,
    CrosswalkSignal,
    LinkSignal,
    PersonSighting,
    may_enter_to_wait,
)

_NEAR_CRUISE_MPS = 0.2
"""Each re-plan also solves the fine grid's cruise speeds this close to the last plan's."""
_FINE_CRUISE_STEP_MPS = 0.01
_FOLLOW_SLACK_M = 0.5
"""Following a CAV ahead through a gap, its plan keeps this much more room than the safe
following speed needs (SUMO integrates the commanded speed a step at a time), m."""


def within_limits(wish_mps: float, now_mps: float, vehicle: VehicleSpec, dt_s: float) -> float:
    """The speed for the next step nearest ``wish_mps`` that the vehicle can reach from
    ``now_mps`` (its top acceleration, its emergency deceleration, never backwards), m/s."""
    lo = now_mps - vehicle.emergency_decel_mps2 * dt_s
    hi = now_mps + vehicle.max_accel_mps2 * dt_s
    return max(0.0, min(max(wish_mps, lo), hi))


def _lane_windows(
    start_s: float, offsets: dict[int, Interval], after_s: float = -math.inf
) -> tuple[LaneWindow, ...]:
    """The absolute windows of occupations ``offsets`` relative to ``start_s``, by lane,
    those ending after ``after_s``."""
    return tuple(
        LaneWindow(lane, start_s + iv.start_s, start_s + iv.end_s)
        for lane, iv in sorted(offsets.items())
        if start_s + iv.end_s > after_s
    )


@dataclass(frozen=True, slots=True)
class CAVObservation:
    """What the CAV knows at one step: GPS, both cameras and the latest V2I message."""

    ego: EgoReading
    rear: RearReading | None
    front: FrontReading
    v2i: V2IMessage | None
    dt_s: float
    signal: LinkSignal = ALWAYS_PERMISSIVE
    """Its own movement's signal state and timing (SPaT from the roadside unit)."""
    promises: tuple[YieldPromise, ...] = ()
    """Connected opposing vehicles' replies to its gap request (V2V, beyond the paper)."""
    rear_automated: bool = False
    """The vehicle behind told it over V2V that it is automated (traffic with CAVs): no
    human to classify, it plans as for a careful follower."""
    ahead: CourseAhead | None = None
    """The committed course of a CAV ahead on its path (V2V, traffic): it may follow it
    through the same gap, behind it at every conflict area by the margin and never faster
    than the safe following speed (None: nothing ahead it may follow; a vehicle ahead it
    may not follow closes its stop line instead)."""


class Mode(enum.Enum):
    """What the CAV is doing (its plan's state)."""

    APPROACH = "approach"
    """On a plan that reaches the stop line in a gap."""
    STOPLINE = "stopline"
    """No gap it can reach: to the stop line, to go the first moment one opens."""
    HELD = "held"
    """Over the stop line without a confirmed gap: holding short of the first area."""
    PULLING = "pulling"
    """Committed from standing: pulling away from the stop line on the outflow."""
    TURN = "turn"
    """Past the stop line, turning on its outflow."""

    @property
    def committed(self) -> bool:
        """It will cross the conflict areas whatever comes (V2V requests say so)."""
        return self in (Mode.TURN, Mode.PULLING)


K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class BoundedMemo(Generic[K, V]):
    """A named cache of at most ``bound`` results of a pure computation, emptied when full
    (what it holds never changes a result, only how soon it comes)."""

    def __init__(self, name: str, bound: int) -> None:
        self.name = name
        self.bound = bound
        self._held: dict[K, V] = {}

    def get(self, key: K, make: Callable[[], V]) -> V:
        hit = self._held.get(key)
        if hit is None:
            if len(self._held) >= self.bound:
                self._held.clear()
            hit = self._held[key] = make()
        return hit

    def __len__(self) -> int:
        return len(self._held)


class FollowerBelief:
    """Step A: what the CAV believes of the vehicle behind it, from its rear camera and
    GPS: the estimate of eq. (1) (Kalman or raw differences), the Bayes classifier of eqs.
    2-6 and the aggressiveness level."""

    def __init__(self, intent: IntentSpec, position_std_m: float) -> None:
        self.intent = intent
        self.recogniser = Recogniser(intent)
        self.level = LevelEstimator(intent)
        self.estimator = (
            KalmanEstimator(
                jerk_psd=intent.kalman_jerk_psd, position_std_m=max(position_std_m, 0.05)
            )
            if intent.estimator == "kalman"
            else RawEstimator()
        )
        self.last: FollowerEstimate | None = None
        """The latest estimate (None before the rear camera saw anything)."""

    def update(self, t_s: float, own_route_pos_m: float, rear: RearReading | None) -> None:
        """One step's rear-camera reading (None: nothing seen) at its own position."""
        if rear is None:
            return
        est = self.last = self.estimator.update(t_s, own_route_pos_m, rear.relative_position_m)
        moving = est.speed_mps is not None and est.speed_mps >= self.intent.min_speed_mps
        if moving and (est.accel_mps2 is not None or est.headway_s is not None):
            self.recogniser.update(t_s, est.accel_mps2, est.headway_s)
        if moving and est.accel_mps2 is not None:
            self.level.update(est.accel_mps2)

    def hurry_share(self, hurry_by: str) -> float:
        """How much of ``peak_margin_mps`` it may use now: by the class (all or nothing,
        the paper) or by the estimated level, in quarters (a few cruise grids, each solved
        once)."""
        if hurry_by == "level":
            lvl = self.level.level
            return 0.0 if lvl is None else round(lvl * 4.0) / 4.0
        return 1.0 if self.recogniser.aggressive is True else 0.0

    def planning_class(self, hurry_by: str) -> bool | float | None:
        """What a plan was made for: a change re-plans."""
        return self.recogniser.aggressive if hurry_by == "class" else self.hurry_share(hurry_by)


@dataclass
class Course:
    """Steps C and D as they stand: the mode, the plan in force and the outflow it turns
    on, and what the next re-plan starts from."""

    mode: Mode = Mode.APPROACH
    plan: ApproachPlan | None = None
    outflow: ProfileResult | None = None
    crossed_s: float | None = None
    """When it crossed the stop line (when it pulled away, for a pull from standing)."""
    pull_s: float | None = None
    """When it pulled away from standing at the line (None: it did not)."""
    pull_lead_m: float = 0.0
    """How far short of the stop line it stood when it pulled away, m."""
    waiting_inside: bool = False
    """It entered the junction to wait for the end of the opposing green."""
    last_plan_s: float = -math.inf
    planned_class: bool | float | None = None
    """The follower's class (or hurry share) the last plan was made for."""
    aim_cruise_mps: float | None = None
    """The cruise speed of the last plan chosen (or tried): where the next re-plan looks
    closely."""
    wanted: tuple[float, float, ProfileResult] | None = None
    """(when, arrival s, outflow) of its fastest crossing at the last plan: what it asks
    connected opposing vehicles for, with no gap."""


@dataclass
class Tally:
    """The bookkeeping for the summary: counts, solve times and the belief at entry."""

    plans_made: int = 0
    camera_aborts: int = 0
    held_in_junction: int = 0
    """Times it crossed the stop line without a confirmed gap and held short of the
    first conflict area instead."""
    entered_to_wait: int = 0
    """Times it entered the junction from its stop line to wait for the end of the
    opposing green (``cav.enter_to_wait``)."""
    hurried: bool = False
    followed_through: int = 0
    """Times it pulled away behind the CAV ahead, through the same gap (traffic)."""
    plans_too_close: int = 0
    """Plans into a gap dropped because they would have closed on the CAV ahead it follows
    faster than its safe following speed allows (traffic)."""
    solve_times_s: list[float] = field(default_factory=list)
    aggressive_at_entry: bool | None = None
    posterior_at_entry: float | None = None
    level_at_entry: float | None = None

    def at_entry(self, belief: FollowerBelief) -> None:
        self.aggressive_at_entry = belief.recogniser.aggressive
        self.posterior_at_entry = belief.recogniser.posterior
        self.level_at_entry = belief.level.level

    def summary(self, belief: FollowerBelief) -> dict[str, Any]:
        times = self.solve_times_s
        return {
            "intent_aggressive": self.aggressive_at_entry,
            "intent_posterior": self.posterior_at_entry,
            "intent_latched": belief.recogniser.latched,
            "intent_level": math.nan if self.level_at_entry is None else self.level_at_entry,
            "plans": self.plans_made,
            "camera_aborts": self.camera_aborts,
            "held_in_junction": self.held_in_junction,
            "entered_to_wait": self.entered_to_wait,
            "hurried": self.hurried,
            "plan_solve_median_s": float(np.median(times)) if times else math.nan,
            "plan_solve_p99_s": float(np.quantile(times, 0.99)) if times else math.nan,
        }


@dataclass(frozen=True)
class _Moment:
    """What this step's signal and V2V replies make of the predictions."""

    blocked: tuple = ()
    """Stop-line arrival times the signal forbids."""
    queue: QueueStart | None = None
    """The queue prediction under this step's signal."""
    promises: tuple[YieldPromise, ...] = ()
    ahead: CourseAhead | None = None
    """The committed course of the CAV ahead it follows."""
    ahead_occ: dict[int, list[Interval]] | None = None
    """That CAV's occupations of the conflict areas: its own need the margin to them."""


class SituationAwareCAV:
    """The paper's controller; returns a speed command every step.

    Its parts, each with one owner: the configuration (set here, never changed), its
    ``belief`` of the follower (step A), its ``course`` (steps C and D: the mode, the plan
    and the outflow), its ``tally`` for the summary, and two named, bounded caches.
    """

    def __init__(
        self,
        spec: CAVSpec,
        junction: JunctionMap,
        vehicle: VehicleSpec,
        conflict: ConflictSpec,
        intent: IntentSpec,
        v2i: V2ISpec,
        camera_range_m: float,
        opposing_max_speed_mps: float,
        follower_position_std_m: float = 0.05,
        safety: SafetySpec | None = None,
        rsu_uncertainty: Uncertainty = EXACT,
        camera_uncertainty: Uncertainty = EXACT,
        own_position_std_m: float = 0.0,
        queue: QueueStart | None = None,
        follow_step_s: float | None = None,
        follow: CarFollowing | None = None,
        request_gaps: bool = False,
        cooperator_min_speed_mps: float | None = None,
        people: PersonEnvelope | None = None,
        camera_people: PersonEnvelope | None = None,
    ) -> None:
        """``opposing_max_speed_mps``: top speed assumed for an opposing vehicle nobody has
        seen yet. ``follower_position_std_m``: error of eq. (1)'s follower position (GPS
        and rear camera together), m. ``rsu_uncertainty`` / ``camera_uncertainty``: how
        far the roadside unit's / its front camera's constant-speed prediction may be off.
        ``own_position_std_m``: error of its own position estimate (after the localiser),
        m. ``queue``: how it predicts standing opposing vehicles (a queue pulling away).
        ``follow_step_s``: the least time between two opposing vehicles of a lane leaving
        its conflict area (``planning.gaps.following_step_s``; None: each predicted as if
        alone). ``follow``: how opposing drivers follow the one ahead
        (``planning.gaps.opposing_following``; None: each at its own speed).
        ``request_gaps``: ask connected opposing vehicles (V2V) to keep out of the
        conflict areas while it needs them (``[cooperation]``, beyond the paper).
        ``cooperator_min_speed_mps``: the slowest a connected opposing vehicle drives
        while it keeps a promise (``cooperation.min_speed_mps``; None: its default), m/s.
        ``people`` / ``camera_people``: how it predicts people on the crosswalks it drives
        over from the roadside unit's report / its front camera (``[pedestrians]``; None:
        there are none).
        """
        self.spec = spec
        self.junction = junction
        self.vehicle = vehicle
        self.conflict = conflict
        self.intent = intent
        self.v2i = v2i
        self.camera_range_m = camera_range_m
        self.opposing_max_speed_mps = opposing_max_speed_mps
        self.follower_position_std_m = follower_position_std_m
        self.safety = safety if safety is not None else SafetySpec()
        self.rsu_uncertainty = rsu_uncertainty
        self.camera_uncertainty = camera_uncertainty
        self.own_position_std_m = own_position_std_m
        self.queue = queue
        self.follow_step_s = follow_step_s
        self.follow = follow
        self.request_gaps = request_gaps
        self.people = people
        self.camera_people = camera_people if camera_people is not None else people
        self.cooperator_min_speed_mps = (
            CooperationSpec().min_speed_mps
            if cooperator_min_speed_mps is None
            else cooperator_min_speed_mps
        )

        self.belief = FollowerBelief(intent, follower_position_std_m)
        self.course = Course()
        self.tally = Tally()
        self.windows: tuple[LaneWindow, ...] = ()
        """What it asks for after its latest decision."""
        self._dt_s = math.nan
        """The step, s (from each observation)."""
        self._samples_key: tuple | None = None
        self._samples: tuple[tuple[float, ...], ...] = ((), (), ())
        """Its committed course sampled for a CAV behind it, and what it was sampled for."""
        self._now = _Moment(queue=queue)

        # Eq. (16): the outflow goes up to the minor road's speed (the turn path's own
        # cap included), read from the network unless the spec fixes the bounds.
        top = (
            min(junction.turn_speed_mps, junction.minor_speed_mps)
            if spec.outflow_speed_from == "network"
            else None
        )
        self._bounds = ProfileBounds.from_spec(spec, outflow_top_mps=top)
        self._hurry_bounds = ProfileBounds.from_spec(
            spec, inflow_max_duration_s=spec.aggressive_inflow_max_duration_s, outflow_top_mps=top
        )
        self._buffers = conflict.buffers_m()
        # Its own occupations widen by its own position error: it may be further on, or
        # further back, than it believes.
        own_err = self._own_err_m = self.safety.noise_sigmas * own_position_std_m
        self._own_buffers = (self._buffers[0] + own_err, self._buffers[1] + own_err)
        self._margin = self.safety.pet_margin_s
        # An actuated red may run on past its earliest end: an arrival planned for it comes
        # this much later, so that at that end it can still stop at the line (from the
        # inflow's top arrival speed at the camera check's deceleration: v / (2 b), the
        # time its stopping distance takes at that speed), s.
        self._unsure_red_s = spec.inflow_speed_max_mps / (2.0 * spec.check_decel_mps2)
        # Coming to its line at the inflow's end speed, how far before its stopping point
        # it may still go on without stopping (cav.go_rolling): what braking from that
        # speed at the comfortable deceleration takes, m.
        self._rolling_room_m = spec.inflow_speed_max_mps**2 / (2.0 * vehicle.comfort_decel_mps2)
        # Past the stop line this far (its own error included), its rear has left every
        # conflict area (ConflictPoint.leader_out_m is the leaving rear's position).
        # Every crosswalk it drives over too: past them all it speeds up to the road's limit.
        self._clear_m = (
            max(out for _, _, out in own_areas(junction))
            + junction.vehicle_length_m
            + self._own_buffers[1]
        )
        # Past the stop line unconfirmed, it stops this far on: short of the first area.
        self._hold_m = hold_point_m(
            junction, self._own_buffers[0], spec.stop_margin_m, people=people is not None
        )
        # A plan must survive the camera's confirmation later, so it keeps the camera's
        # error as slack even on the roadside unit's exact report.
        self._camera_plan_uncertainty = replace(camera_uncertainty, drift_mps2=0.0)
        self._rsu_plan_uncertainty = replace(
            self._camera_plan_uncertainty,
            position_std_m=max(rsu_uncertainty.position_std_m, camera_uncertainty.position_std_m),
            speed_std_mps=max(rsu_uncertainty.speed_std_mps, camera_uncertainty.speed_std_mps),
        )

        # Its own occupations of each conflict area relative to the stop-line crossing, by
        # (outflow, lead): plans share a few outflows; waiting at the line makes new leads.
        self._offset_memo: BoundedMemo[tuple[ProfileResult, float], dict[int, Interval]] = (
            BoundedMemo("own occupations by outflow", 512)
        )
        # The opposing occupations predicted from one reading, by (reading, envelope, queue
        # rule, promises): a step asks several times (the plan, the confirmation), and a
        # delayed message is the same for many steps.
        self._occupation_memo: BoundedMemo[tuple, tuple[object, dict[int, list[Interval]]]] = (
            BoundedMemo("opposing occupations by reading", 8)
        )
        # The same for the roadside unit's messages alone: CAVs built alike that hear one
        # unit may share it (:meth:`share_predictions`), one prediction a message for all.
        self._v2i_memo: BoundedMemo[tuple, tuple[object, dict[int, list[Interval]]]] = BoundedMemo(
            "opposing occupations by V2I message", 32
        )
        # The coarse and fine cruise grids, by cruise bounds (one per hurry share).
        shares = (0.0, 0.25, 0.5, 0.75, 1.0) if spec.hurry_by == "level" else (0.0, 1.0)
        self._grid_memo: BoundedMemo[tuple[float, float], tuple[int, np.ndarray]] = BoundedMemo(
            "cruise grids by bounds", 2 * len(shares)
        )
        # What every re-plan reuses is solved now, before the first decision is timed: the
        # cruise grids' distance-free inflows and the check that every inflow end speed
        # has an outflow. _make_plan pairs the hurry bounds with the hurried cruise grid.
        for share in shares:
            _, both = self._grids(self._cruise_bounds(share))
            warm_plan_grid(both, self._profile_bounds(share))

    @classmethod
    def from_scenario(
        cls,
        spec: ScenarioSpec,
        junction: JunctionMap,
        own_position_std_m: float = 0.0,
        camera_std: tuple[float, float] | None = None,
    ) -> SituationAwareCAV:
        """The CAV as a scenario configures it. ``camera_std``: the front camera's distance
        and speed error after its tracker (the raw sensor spec if None)."""
        safety = spec.safety
        return cls(
            spec=spec.cav,
            junction=junction,
            vehicle=spec.vehicle,
            conflict=spec.conflict,
            intent=spec.intent,
            v2i=spec.v2i,
            camera_range_m=spec.sensors.front_camera_range_m,
            opposing_max_speed_mps=opposing_top_speed_mps(spec, junction),
            follower_position_std_m=math.hypot(
                spec.sensors.gps_std_m, spec.sensors.rear_camera_std_m
            ),
            safety=safety,
            rsu_uncertainty=Uncertainty(drift_mps2=safety.opposing_speed_change_mps2),
            camera_uncertainty=camera_uncertainty(safety, spec.sensors, camera_std),
            own_position_std_m=own_position_std_m,
            queue=queue_start(spec, junction),
            follow_step_s=following_step_s(spec, junction),
            follow=opposing_following(spec),
            request_gaps=spec.cooperation.cav_share > 0.0,
            cooperator_min_speed_mps=spec.cooperation.min_speed_mps,
            people=person_envelope(spec),
            camera_people=person_envelope(spec, camera=True),
        )

    # -- what the episode reads -------------------------------------------------------------
    @property
    def mode(self) -> Mode:
        return self.course.mode

    @property
    def committed(self) -> bool:
        return self.course.mode.committed

    @property
    def plan(self) -> ApproachPlan | None:
        return self.course.plan

    @property
    def outflow(self) -> ProfileResult | None:
        return self.course.outflow

    @property
    def recogniser(self) -> Recogniser:
        return self.belief.recogniser

    # -- B: prediction --------------------------------------------------------------------
    def _sighted(self, observed, t_ref_s: float):
        """The observed vehicles as predictions take them, with the promises kept."""
        vehicles = sightings(observed)
        if not self._now.promises:
            return vehicles
        return keep_promises(
            vehicles,
            t_ref_s,
            self._now.promises,
            self.junction,
            self._buffers[0],
            self.cooperator_min_speed_mps,
        )

    def _predicted(
        self, reading: object, commit: bool, make, memo: BoundedMemo | None = None
    ) -> dict[int, list[Interval]]:
        """One prediction per reading, envelope, queue rule and promises. The memo keeps
        the reading itself, so its ``id`` is no other object's while it is held."""
        key = (id(reading), commit, self._now.queue, self._now.promises)
        # ``is None``, not ``or``: an empty memo has no length, and ``or`` would pass it
        # over, so a shared memo was never filled and each CAV predicted every message.
        held = self._occupation_memo if memo is None else memo
        return held.get(key, lambda: (reading, make()))[1]

    def share_predictions(self, other: SituationAwareCAV) -> None:
        """Use ``other``'s memo of predictions from V2I messages (and of its cruise grids
        and own occupations): for CAVs of one episode built from one spec (every input of
        those predictions is then the same), each message is predicted once for all."""
        self._v2i_memo = other._v2i_memo
        self._grid_memo = other._grid_memo
        self._offset_memo = other._offset_memo

    def _v2i_occupations(self, msg: V2IMessage, commit: bool = False) -> dict[int, list[Interval]]:
        """Predicted occupations from the roadside unit's report. ``commit``: for the
        decision to enter, with the drivers' possible speed changes over the horizon too
        (a plan made far ahead is re-checked all the way, so it need not carry them)."""
        return self._predicted(
            msg,
            commit,
            lambda: self._with_people(
                msg.people,
                msg.walks,
                msg.sent_s,
                self.people,
                commit,
                predicted_occupations(
                    self._sighted(msg.vehicles, msg.sent_s),
                    msg.sent_s,
                    self.junction,
                    *self._buffers,
                    # A plan may look past what the report covers (re-planning covers it);
                    # the decision to enter may not: beyond it a vehicle may come unseen (on
                    # a network cut short, one appears where the approach begins).
                    coverage_m=(
                        None
                        if self.spec.plan_beyond_coverage and not commit
                        else min(self.v2i.coverage_m, msg.covered_m)
                    ),
                    max_speed_mps=self.opposing_max_speed_mps,
                    uncertainty=self.rsu_uncertainty if commit else self._rsu_plan_uncertainty,
                    queue=self._now.queue,
                    follow_step_s=self.follow_step_s,
                    follow=self.follow,
                ),
            ),
            self._v2i_memo,
        )

    def _camera_occupations(
        self, front: FrontReading, commit: bool = False
    ) -> dict[int, list[Interval]]:
        # The camera confirms what it sees; what lies beyond its range is the roadside
        # unit's to report.
        return self._predicted(
            front,
            commit,
            lambda: self._with_people(
                front.people,
                front.walks,
                front.t_s,
                self.camera_people,
                commit,
                predicted_occupations(
                    self._sighted(front.detections, front.t_s),
                    front.t_s,
                    self.junction,
                    *self._buffers,
                    uncertainty=self.camera_uncertainty
                    if commit
                    else self._camera_plan_uncertainty,
                    queue=self._now.queue,
                    follow_step_s=self.follow_step_s,
                    follow=self.follow,
                ),
            ),
        )

    def _with_people(
        self,
        people: tuple[PersonSighting, ...],
        walks: tuple[tuple[str, CrosswalkSignal], ...],
        t_ref_s: float,
        envelope: PersonEnvelope | None,
        commit: bool,
        occ: dict[int, list[Interval]],
    ) -> dict[int, list[Interval]]:
        """The opposing occupations and, with people on the crosswalks, theirs of each
        crosswalk it drives over (:mod:`~leftturn.planning.crosswalk`; one unseen beyond
        the sensing range is reckoned with in the decision to enter)."""
        if envelope is None or not self.junction.crosswalks:
            return occ
        return {
            **occ,
            **person_occupations(
                people, self.junction.crosswalks, t_ref_s, envelope, dict(walks), unseen=commit
            ),
        }

    def _offsets(self, outflow: ProfileResult, lead_m: float = 0.0) -> dict[int, Interval]:
        """Occupations relative to the stop-line crossing (or to now, ``lead_m`` short).
        They depend on the outflow (and the lead) alone: the root finding runs once per
        outflow, not several times every step."""
        return self._offset_memo.get(
            (outflow, lead_m),
            lambda: occupation_offsets(
                outflow.position_fn(lead_m),
                self.junction,
                *self._own_buffers,
                reach=outflow.reach_fn(lead_m),
            ),
        )

    # -- C + D: the plan ------------------------------------------------------------------
    def _cruise_bounds(self, share: float | None = None) -> tuple[float, float]:
        limit = self.junction.major_speed_mps
        if share is None:
            share = self.belief.hurry_share(self.spec.hurry_by)
        return self.spec.min_cruise_mps, limit + share * self.spec.peak_margin_mps

    def _profile_bounds(self, share: float) -> ProfileBounds:
        return self._hurry_bounds if share >= 0.5 else self._bounds

    def _make_plan(self, t: float, v: float, d: float, occ) -> ApproachPlan | None:
        course = self.course
        blocked = self._now.blocked
        if blocked and blocked[0].start_s == -math.inf and blocked[0].end_s == math.inf:
            # A red with no end in sight (an actuated phase waiting for its call; a stop
            # line closed while the vehicle ahead is in the way): no arrival it could plan
            # is allowed, and the grid would be solved for nothing.
            return None
        share = self.belief.hurry_share(self.spec.hurry_by)
        bounds = self._profile_bounds(share)
        coarse, both = self._grids(self._cruise_bounds(share))
        # Re-plan incrementally: the gap last aimed at is most likely the one to aim at
        # again, so the fine grid's cruise speeds close around the last choice are solved
        # in the same pass (the refinement toward the aim then rarely needs its own).
        rows = np.arange(coarse)
        if course.aim_cruise_mps is not None:
            near = np.abs(both[coarse:] - course.aim_cruise_mps) <= _NEAR_CRUISE_MPS
            rows = np.concatenate([rows, coarse + np.flatnonzero(near)])
        grid = plan_grid(t, v, d, both, self.spec.accel_mps2, bounds, rows=rows)
        # The earliest and latest crossings are the coarse grid's, as without the extras.
        fits = np.flatnonzero(grid.fits[:coarse])
        if fits.size == 0:
            return None
        first = int(fits[np.argmin(grid.arrival_s[fits])])
        offsets = self._offsets(grid.plan(first).outflow)
        # Its fastest crossing: what it asks connected opposing vehicles for, with no gap.
        course.wanted = (t, float(grid.arrival_s[first]), grid.plan(first).outflow)
        ahead = self._now.ahead_occ
        target = earliest_gap_s(
            _merged(occ, ahead) if ahead else occ,
            offsets,
            float(grid.arrival_s[first]),
            float(grid.arrival_s[fits].max()),
            self._margin,
            self._now.blocked,
        )
        if target is None:
            return None
        chosen = plan_for_arrival_grid(grid, target, coarse)
        if chosen is None:
            return None
        course.aim_cruise_mps = chosen.cruise_mps
        if not self._gap(chosen.arrival_s, self._offsets(chosen.outflow), occ):
            return None
        if not self._follows(chosen.position, chosen.speed, t, chosen.arrival_s, chosen.outflow):
            self.tally.plans_too_close += 1
            return None
        self.tally.plans_made += 1
        self.tally.hurried |= chosen.cruise_mps > self.junction.major_speed_mps + 1e-6
        return chosen

    def _grids(self, bounds: tuple[float, float]) -> tuple[int, np.ndarray]:
        """The coarse cruise grid's size and the coarse grid followed by the fine one."""

        def make() -> tuple[int, np.ndarray]:
            coarse = cruise_grid(bounds)
            fine = cruise_grid(bounds, step_mps=_FINE_CRUISE_STEP_MPS)
            return coarse.size, np.concatenate([coarse, fine])

        return self._grid_memo.get(bounds, make)

    def _plan_still_good(self, occ, t: float) -> bool:
        p = self.course.plan
        return (
            p is not None
            and self._gap(p.arrival_s, self._offsets(p.outflow), occ)
            and self._follows(p.position, p.speed, t, p.arrival_s, p.outflow)
        )

    def _follows(
        self,
        position: Callable[[float], float],
        speed: Callable[[float], float],
        t_s: float,
        start_s: float,
        outflow: ProfileResult,
        lead_m: float = 0.0,
    ) -> bool:
        """Does a course (front position from the stop line, m, and speed, m/s, at absolute
        times) from now until its rear leaves the last area keep it behind the CAV ahead it
        follows, never needing more than the safe following speed? ``start_s``: when the
        outflow starts (its stop-line crossing, or now pulling away ``lead_m`` short of
        it). True with nothing ahead to follow."""
        ahead = self._now.ahead
        if ahead is None:
            return True
        offsets = self._offsets(outflow, lead_m)
        end = start_s + max((iv.end_s for iv in offsets.values()), default=0.0)
        return keeps_behind(
            position,
            speed,
            t_s,
            end,
            ahead,
            self.junction.vehicle_length_m,
            self.vehicle.min_gap_m,
            self.vehicle.comfort_decel_mps2,
            CAV_REACTION_S,
            self._dt_s,
            _FOLLOW_SLACK_M + 2.0 * self._own_err_m,
        )

    def course_for_behind(self, t_s: float) -> CourseAhead | None:
        """Its committed course for a CAV behind it on its path (V2V): its occupations of
        the areas it has still to leave (none once clear of them) and where it will be,
        from its outflow (None: not committed)."""
        c = self.course
        if c.outflow is None:
            return None
        if c.mode is Mode.TURN and c.crossed_s is not None:
            start, lead = c.crossed_s, (c.pull_lead_m if c.pull_s is not None else 0.0)
        elif c.mode is Mode.PULLING and c.pull_s is not None:
            start, lead = c.pull_s, c.pull_lead_m
        else:
            return None
        windows = _lane_windows(start, self._offsets(c.outflow, lead), after_s=t_s)
        ts, pos, spd = self._course_samples(start, c.outflow, lead)
        return CourseAhead(t_s, windows, ts, pos, spd)

    def _course_samples(
        self, start_s: float, outflow: ProfileResult, lead_m: float
    ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """Its course on an outflow, sampled every step from its start until past the
        areas (once per committed outflow): the speed capped by the road's limit as it
        drives it, the position its integral."""
        key = (start_s, outflow, lead_m)
        if self._samples_key != key:
            ends = self._offsets(outflow, lead_m).values()
            horizon = max((iv.end_s for iv in ends), default=0.0) + 2.0
            n = int(math.ceil(max(horizon, self._dt_s) / self._dt_s)) + 1
            tau = self._dt_s * np.arange(n)
            limit = self.junction.minor_speed_mps
            speed = np.array([min(outflow.speed(x), limit) for x in tau])
            pos = -lead_m + np.concatenate(
                [[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * self._dt_s)]
            )
            self._samples_key = key
            self._samples = (
                tuple((start_s + tau).tolist()),
                tuple(pos.tolist()),
                tuple(speed.tolist()),
            )
        return self._samples

    def _gap(
        self, arrival_s: float, offsets: dict[int, Interval], *occupations, signal: bool = True
    ) -> bool:
        """A stop-line crossing at ``arrival_s`` keeps the margin to every predicted
        occupation (of each source: V2I, camera) and falls where the signal allows
        (``signal`` False: past the stop line already, the signal has no say)."""
        blocked = self._now.blocked if signal else ()
        ahead = self._now.ahead_occ
        if ahead and not is_gap(ahead, offsets, arrival_s, self._margin):
            return False  # the CAV ahead on its path is there then
        return all(is_gap(occ, offsets, arrival_s, self._margin, blocked) for occ in occupations)

    # -- the step -------------------------------------------------------------------------
    def act(self, obs: CAVObservation) -> float:
        cmd = self._decide(obs)
        if self.request_gaps:
            d = self.junction.stop_line_route_m - obs.ego.route_pos_m
            self.windows = self._needed_windows(obs.ego.t_s, obs.ego.speed_mps, d)
        return cmd

    # -- beyond the paper: asking connected opposing vehicles for a gap -------------------
    def _needed_windows(self, t: float, v: float, d: float) -> tuple[LaneWindow, ...]:
        """When it needs each conflict area: on the outflow it is turning on, on its plan,
        or, with no gap it can reach, on the earliest crossing it could make (pulling
        away from the stop line, or its fastest approach). Empty once it has left them
        all."""
        c = self.course
        if c.mode is Mode.TURN and c.crossed_s is not None and c.outflow is not None:
            lead = c.pull_lead_m if c.pull_s is not None else 0.0
            start, offsets = c.crossed_s, self._offsets(c.outflow, lead)
        elif c.mode is Mode.PULLING and c.outflow is not None and c.pull_s is not None:
            start, offsets = c.pull_s, self._offsets(c.outflow, c.pull_lead_m)
        elif c.plan is not None:
            start, offsets = c.plan.arrival_s, self._offsets(c.plan.outflow)
        else:
            # No gap it can reach: it asks for its soonest crossing, anew each step. The
            # request slides with the clock, so the vehicles that agree slow down early and
            # for long enough that the gap opens; a request that cannot be met as a whole
            # (an unconnected vehicle in the way) is met by nobody.
            return self._fresh_ask(t, v, d)
        return _lane_windows(start, offsets, after_s=t)

    def _fresh_ask(self, t: float, v: float, d: float) -> tuple[LaneWindow, ...]:
        wanted = self.course.wanted
        if d <= self.spec.stop_margin_m + 1.0 and v <= 0.5:
            pull = self._pull_away(v)
            # From standing at the line: the soonest it could go is a second from now, or
            # when its signal next lets it.
            start = self._signal_allows(t + 1.0)
            if not pull.success or start is None:
                return ()
            offsets = self._offsets(pull, lead_m=max(d, 0.0))
        elif wanted is not None and t - wanted[0] <= self.spec.replan_s + 1e-9:
            start, offsets = wanted[1], self._offsets(wanted[2])
            if self._signal_allows(start) != start:
                return ()  # its fastest crossing falls on red: nothing to ask for
        else:
            return ()
        return _lane_windows(start, offsets)

    def _signal_allows(self, arrival_s: float) -> float | None:
        """The first stop-line arrival from ``arrival_s`` on that its signal allows
        (None: none it knows of). Asking for a gap it could not use on red would only
        spend the opposing vehicles' patience before its green."""
        t = first_outside_s(sorted(self._now.blocked), arrival_s)
        return None if math.isinf(t) else t

    def _decide(self, obs: CAVObservation) -> float:
        c = self.course
        ego, dt = obs.ego, obs.dt_s
        t, v = ego.t_s, ego.speed_mps
        d = self.junction.stop_line_route_m - ego.route_pos_m
        self._dt_s = dt
        self._now = self._moment(obs)
        self.belief.update(ego.t_s, ego.route_pos_m, obs.rear)
        if c.mode is not Mode.TURN and d <= 0.0 and (c.plan is not None or c.mode is Mode.PULLING):
            self._enter(t, v)
        elif c.mode not in (Mode.TURN, Mode.HELD) and d <= 0.0 and v > 0.5:
            # Over the line without a confirmed gap: hold before the first conflict area.
            c.mode = Mode.HELD
            self.tally.held_in_junction += 1
        if c.mode is Mode.TURN:
            if -d >= self._clear_m:
                # Every conflict area behind it: on to the road's limit, as any driver
                # (its outflow's end speed was for the areas; a joined junction's turn
                # path runs on for 40-60 m past them).
                cruise = min(v + self.spec.accel_mps2 * dt, self.junction.minor_speed_mps)
                return self._limit(v, max(cruise, self._turn_speed(t + dt)), dt)
            return self._limit(v, self._turn_speed(t + dt), dt)
        if c.mode is Mode.PULLING and c.outflow is not None:
            # Committed: pulling away from the stop line on the outflow profile.
            return self._limit(v, c.outflow.speed(t + dt - c.pull_s), dt)
        if obs.v2i is None:
            # Not yet in radio range: get going, within the limit.
            cruise = min(v + self.spec.accel_mps2 * dt, self.junction.major_speed_mps)
            return self._limit(v, cruise, dt)
        # Where it can still stop, a plan must hold with the full envelope: that is where
        # the decision to enter is taken.
        commit = self._within_check(v, d)
        occ = self._v2i_occupations(obs.v2i, commit=commit)
        cls = self.belief.planning_class(self.spec.hurry_by)
        if obs.rear_automated:
            # A CAV behind keeps its own distance: nothing to hurry for.
            cls = False if self.spec.hurry_by == "class" else 0.0
        good = self._plan_still_good(occ, t)
        replan = not good or cls != c.planned_class or t - c.last_plan_s >= self.spec.replan_s
        if replan and d > self.spec.stop_margin_m + 1.0:
            t_solve = time.perf_counter()
            fresh = self._make_plan(t, v, d, occ)
            self.tally.solve_times_s.append(time.perf_counter() - t_solve)
            if fresh is not None:
                c.plan, good = fresh, True  # _make_plan returns only gaps
            c.last_plan_s, c.planned_class = t, cls
        if not good:
            c.plan = None
        if c.plan is not None and commit:
            cam = self._camera_occupations(obs.front, commit=True)
            if not self._gap(c.plan.arrival_s, self._offsets(c.plan.outflow), cam):
                c.plan = None
                self.tally.camera_aborts += 1
        if c.plan is not None:
            c.mode = Mode.APPROACH
            # Track the plan's position, not just its speed: SUMO integrates each step at
            # the commanded speed, and the timing at the conflict areas is the plan's point.
            cmd = (c.plan.position(t + dt) + d) / dt
            if d <= max(cmd, 0.0) * dt + 1e-6 and not self._entry_confirmed(obs, occ, t, d, cmd):
                c.plan = None
                self.tally.camera_aborts += 1
            else:
                return self._limit(v, cmd, dt)
        return self._stop_line(obs, occ, t, v, d, dt)

    def _moment(self, obs: CAVObservation) -> _Moment:
        sig = obs.signal
        ahead_occ = None
        if obs.ahead is not None:
            ahead_occ = {}
            for w in obs.ahead.windows:
                ahead_occ.setdefault(w.lane, []).append(Interval(w.start_s, w.end_s))
        return _Moment(
            signal_blocks(
                sig.state,
                sig.time_to_change_s,
                sig.next_state,
                obs.ego.t_s,
                sig.promised,
                self._unsure_red_s + obs.dt_s,
                sig.green_ends_s,
            ),
            queue_under(self.queue, sig.state, sig.time_to_change_s, sig.foes),
            obs.promises,
            obs.ahead,
            ahead_occ,
        )

    # -- the envelope, for a caller that drives the vehicle itself (leftturn.env's shield) --
    @property
    def own_buffers_m(self) -> tuple[float, float]:
        """How far before and after each conflict area its own occupation reaches, its own
        position error included, m."""
        return self._own_buffers

    @property
    def clear_m(self) -> float:
        """Past the stop line this far (its front), its rear has left every area, m."""
        return self._clear_m

    def surely_past(self, to_stop_line_m: float) -> bool:
        """Is it past its stop line whatever its position error (``to_stop_line_m``: its
        estimate of the distance to the line, m), or waiting inside the junction?"""
        return self.course.waiting_inside or to_stop_line_m < -self._own_err_m

    @property
    def hold_m(self) -> float:
        """Past the stop line unconfirmed, it stops this far on: short of the first area, m."""
        return self._hold_m

    def proves_entry(
        self, obs: CAVObservation, offsets: dict[int, Interval], crossing: Interval | None
    ) -> bool:
        """Is an entry safe by the envelope of its own decision to enter? Its occupations
        of the conflict areas relative to now are ``offsets`` (s, by opposing lane) and its
        stop-line crossing falls within ``crossing`` (absolute s; None: it is past its
        stop line already). Safe: the signal allows every crossing in that window, and
        the occupations keep ``pet_margin_s`` to every opposing occupation the roadside
        unit's report and the front camera predict with the full envelope. Never without a
        report: beyond the camera anything may come."""
        self._now = self._moment(obs)
        if obs.v2i is None:
            return False
        if crossing is not None and any(
            s <= crossing.end_s and crossing.start_s < e for s, e in self._now.blocked
        ):
            return False
        t = obs.ego.t_s
        occ = self._v2i_occupations(obs.v2i, commit=True)
        cam = self._camera_occupations(obs.front, commit=True)
        return is_gap(occ, offsets, t, self._margin) and is_gap(cam, offsets, t, self._margin)

    def _entry_confirmed(self, obs: CAVObservation, occ, t: float, d: float, cmd: float) -> bool:
        """About to cross the stop line this step: is it a gap now, by the latest V2I
        prediction and by the camera, for the crossing as it will really happen?"""
        plan = self.course.plan
        if plan is None:
            return False
        arrival = t + d / max(cmd, 1e-3)
        offsets = self._offsets(plan.outflow)
        occ = self._v2i_occupations(obs.v2i, commit=True) if obs.v2i is not None else occ
        cam = self._camera_occupations(obs.front, commit=True)
        return self._gap(arrival, offsets, occ, cam)

    def _within_check(self, v: float, d: float) -> bool:
        return d <= v * v / (2.0 * self.spec.check_decel_mps2) + 2.0 * v + 2.0

    def _stop_line(self, obs: CAVObservation, occ, t: float, v: float, d: float, dt: float):
        """No gap it can reach: be at the stop line, go the first moment one opens."""
        c = self.course
        if c.mode is not Mode.HELD:
            c.mode = Mode.STOPLINE
        room = d - self.spec.stop_margin_m
        if c.mode is Mode.HELD:
            room = d + self._hold_m
        standing = room <= 0.5 and v <= 0.5
        # Rolling in to wait, it may go on the moment a gap opens (stopping first at its
        # hold point would only lose the gap).
        rolling_in = c.waiting_inside and v <= self.spec.inflow_speed_max_mps
        # Coming to its line at no more than the inflow's end speed, it may go on the
        # moment a gap opens: that is the paper's uninterrupted profile's end ("reaching
        # the intersection at a minimum speed"); stopping first would only lose the gap (a
        # Hamburg CAV braked to its line through a 4.6 s arrow and waited a cycle).
        arriving = (
            self.spec.go_rolling
            and c.mode is Mode.STOPLINE
            and not standing
            # Within what braking from the inflow's end speed takes (2.08 m by default).
            and 0.0 < room <= self._rolling_room_m
            and v <= self.spec.inflow_speed_max_mps
        )
        # Queued behind a committed CAV it may follow, it may pull away from where it is,
        # through the same gap (it would lose it stopping at the line first).
        following = (
            self._now.ahead is not None and room > 0.5 and v <= self.spec.inflow_speed_max_mps
        )
        if standing or rolling_in or following or arriving:
            pull = self._pull_away(v)
            if pull.success:
                offsets = self._offsets(pull, lead_m=d)
                if obs.v2i is not None:
                    occ = self._v2i_occupations(obs.v2i, commit=True)
                cam = self._camera_occupations(obs.front, commit=True)
                # Past its stop line the signal is behind it: it clears the junction.
                # Past it for sure, that is: in the junction to wait, or further than its
                # own position error (a noisy estimate creeps over the line at a red).
                at_line = not self.surely_past(d)
                signal_ok = True
                if following or arriving:
                    # It crosses its line later than now: the signal must allow it then.
                    cross = t + first_time_at_s(pull.position, d)
                    signal_ok, at_line = self._signal_allows(cross) == cross, False
                if (
                    signal_ok
                    and self._gap(t, offsets, occ, cam, signal=at_line)
                    and self._follows(
                        lambda x: pull.position(x - t) - d,
                        lambda x: pull.speed(x - t),
                        t,
                        t,
                        pull,
                        lead_m=d,
                    )
                ):
                    self.tally.followed_through += following
                    c.mode = Mode.PULLING
                    c.outflow = pull
                    c.pull_s = t
                    c.pull_lead_m = d
                    return self._limit(v, pull.speed(dt), dt)
        if standing:
            if (
                c.mode is Mode.STOPLINE
                and self.spec.enter_to_wait
                and self._hold_m > 0.5
                and may_enter_to_wait(obs.signal, within_s=self.spec.enter_to_wait_within_s)
            ):
                # No gap before its green ends, and the opposing stream's red comes no
                # later: into the junction, to wait short of the first area.
                c.mode = Mode.HELD
                c.waiting_inside = True
                self.tally.entered_to_wait += 1
            return self._limit(v, 0.0, dt)
        allowed = math.sqrt(2.0 * self.vehicle.comfort_decel_mps2 * max(room, 0.0))
        cruise = min(v + self.spec.accel_mps2 * dt, self.junction.major_speed_mps)
        if c.waiting_inside:
            cruise = min(cruise, self.spec.inflow_speed_max_mps)  # rolling in, ready to go
        return self._limit(v, min(cruise, allowed), dt)

    def _pull_away(self, v: float) -> ProfileResult:
        """The outflow from standing (or rolling in) at ``v`` m/s: eq. (16), its T_max by
        ``spec.launch``."""
        v0 = round(v, 6)
        if self.spec.launch == "briskest":
            return outflow_for(v0, briskest_launch(v0, self._bounds))
        return outflow_for(v0, self._bounds)

    def _enter(self, t: float, v: float) -> None:
        c = self.course
        c.mode = Mode.TURN
        c.crossed_s = t
        self.tally.at_entry(self.belief)
        if c.outflow is not None and c.pull_s is not None:
            c.crossed_s = c.pull_s  # the outflow started when it pulled away
        elif c.plan is not None:
            c.outflow = c.plan.outflow
        else:
            c.outflow = outflow_for(round(v, 6), self._bounds)

    def _turn_speed(self, t: float) -> float:
        c = self.course
        if c.outflow is None or not c.outflow.success or c.crossed_s is None:
            return self.junction.minor_speed_mps
        return min(c.outflow.speed(t - c.crossed_s), self.junction.minor_speed_mps)

    def _limit(self, v: float, cmd: float, dt: float) -> float:
        return within_limits(cmd, v, self.vehicle, dt)

    def summary(self) -> dict[str, Any]:
        return self.tally.summary(self.belief)


def _merged(
    occ: dict[int, list[Interval]], more: dict[int, list[Interval]]
) -> dict[int, list[Interval]]:
    """Two sources' occupations of the areas as one."""
    out = {k: list(v) for k, v in occ.items()}
    for k, v in more.items():
        out.setdefault(k, []).extend(v)
    return out
