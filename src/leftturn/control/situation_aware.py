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

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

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
from leftturn.intent.estimation import KalmanEstimator, RawEstimator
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
from leftturn.planning.conflicts import QueueStart, sightings
from leftturn.planning.gaps import (
    EXACT,
    Interval,
    Uncertainty,
    camera_uncertainty,
    earliest_gap_s,
    following_step_s,
    is_gap,
    keep_promises,
    occupation_offsets,
    opposing_top_speed_mps,
    predicted_occupations,
    queue_start,
    queue_under,
    signal_blocks,
)
from leftturn.planning.profiles import ProfileResult
from leftturn.scenario.geometry import JunctionMap
from leftturn.sensing.sensors import EgoReading, FrontReading, RearReading
from leftturn.sensing.v2i import V2IMessage
from leftturn.sensing.v2v import LaneWindow, YieldPromise
from leftturn.state import ALWAYS_PERMISSIVE, LinkSignal

_NEAR_CRUISE_MPS = 0.2
"""Each re-plan also solves the fine grid's cruise speeds this close to the last plan's."""
_FINE_CRUISE_STEP_MPS = 0.01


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


@dataclass
class SituationAwareCAV:
    """The paper's controller; returns a speed command every step."""

    spec: CAVSpec
    junction: JunctionMap
    vehicle: VehicleSpec
    conflict: ConflictSpec
    intent: IntentSpec
    v2i: V2ISpec
    camera_range_m: float
    opposing_max_speed_mps: float
    """Top speed assumed for an opposing vehicle nobody has seen yet."""
    follower_position_std_m: float = 0.05
    """Error of eq. (1)'s follower position (GPS and rear camera together), m."""
    safety: SafetySpec = SafetySpec()
    rsu_uncertainty: Uncertainty = EXACT
    """How far the roadside unit's constant-speed prediction may be off."""
    camera_uncertainty: Uncertainty = EXACT
    """The same for its own front camera's detections."""
    own_position_std_m: float = 0.0
    """Error of its own position estimate (after the localiser), m."""
    queue: QueueStart | None = None
    """How it predicts standing opposing vehicles (a queue pulling away)."""
    follow_step_s: float | None = None
    """The least time between two opposing vehicles of a lane leaving its conflict area
    (planning.gaps.following_step_s); None: each predicted as if alone."""
    recogniser: Recogniser = field(init=False)
    level: LevelEstimator = field(init=False)
    """Its estimate of the follower's aggressiveness level (``intent.level``)."""
    level_at_entry: float | None = field(default=None, init=False)
    plan: ApproachPlan | None = field(default=None, init=False)
    mode: str = field(default="approach", init=False)
    crossed_s: float | None = field(default=None, init=False)
    outflow: ProfileResult | None = field(default=None, init=False)
    aggressive_at_entry: bool | None = field(default=None, init=False)
    posterior_at_entry: float | None = field(default=None, init=False)
    plans_made: int = field(default=0, init=False)
    camera_aborts: int = field(default=0, init=False)
    held_in_junction: int = field(default=0, init=False)
    """Times it crossed the stop line without a confirmed gap and held short of the
    first conflict area instead."""
    hurried: bool = field(default=False, init=False)
    solve_times_s: list[float] = field(default_factory=list, init=False)
    _last_plan_s: float = field(default=-math.inf, init=False)
    _pull_s: float | None = field(default=None, init=False)
    _pull_lead_m: float = field(default=0.0, init=False)
    request_gaps: bool = False
    """Ask connected opposing vehicles (V2V) to keep out of the conflict areas while it
    needs them (``[cooperation]``, beyond the paper)."""
    windows: tuple[LaneWindow, ...] = field(default=(), init=False)
    """What it asks for after its latest decision."""
    _wanted: tuple[float, float, ProfileResult] | None = field(default=None, init=False)
    cooperator_min_speed_mps: float = CooperationSpec.model_fields["min_speed_mps"].default
    """The slowest a connected opposing vehicle drives while it keeps a promise
    (``cooperation.min_speed_mps``), m/s."""
    _promises: tuple[YieldPromise, ...] = field(default=(), init=False)
    _offset_cache: dict[tuple[ProfileResult, float], dict[int, Interval]] = field(
        default_factory=dict, init=False
    )
    _planned_class: bool | float | None = field(default=None, init=False)
    _aim_cruise_mps: float | None = field(default=None, init=False)
    """The cruise speed of the last plan chosen (or tried): where the next re-plan looks
    closely."""
    _grid_cache: dict = field(default_factory=dict, init=False)
    _occ_memo: dict[tuple, tuple[object, dict[int, list[Interval]]]] = field(
        default_factory=dict, init=False
    )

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
            request_gaps=spec.cooperation.cav_share > 0.0,
            cooperator_min_speed_mps=spec.cooperation.min_speed_mps,
        )

    def __post_init__(self) -> None:
        self._blocked: tuple = ()  # arrival times the signal forbids (set each step)
        self._queue_now = self.queue  # the queue prediction under this step's signal
        self.recogniser = Recogniser(self.intent)
        self.level = LevelEstimator(self.intent)
        self._estimator = (
            KalmanEstimator(
                jerk_psd=self.intent.kalman_jerk_psd,
                position_std_m=max(self.follower_position_std_m, 0.05),
            )
            if self.intent.estimator == "kalman"
            else RawEstimator()
        )
        self._bounds = ProfileBounds.from_spec(self.spec)
        self._hurry_bounds = ProfileBounds.from_spec(
            self.spec, inflow_max_duration_s=self.spec.aggressive_inflow_max_duration_s
        )
        self._buffers = self.conflict.buffers_m()
        # Its own occupations widen by its own position error: it may be further on, or
        # further back, than it believes.
        own_err = self.safety.noise_sigmas * self.own_position_std_m
        self._own_buffers = (self._buffers[0] + own_err, self._buffers[1] + own_err)
        self._margin = self.safety.pet_margin_s
        # Past the stop line this far (its own error included), its rear has left every
        # conflict area (ConflictPoint.leader_out_m is the leaving rear's position).
        self._clear_m = (
            max(c.leader_out_m for c in self.junction.conflicts)
            + self.junction.vehicle_length_m
            + self._own_buffers[1]
        )
        first = min(c.leader_in_m for c in self.junction.conflicts)
        # Past the stop line unconfirmed, it stops this far on: short of the first area.
        self._hold_m = max(first - self._own_buffers[0] - self.spec.stop_margin_m, 0.0)
        # A plan must survive the camera's confirmation later, so it keeps the camera's
        # error as slack even on the roadside unit's exact report.
        self._camera_plan_uncertainty = replace(self.camera_uncertainty, drift_mps2=0.0)
        self._rsu_plan_uncertainty = replace(
            self._camera_plan_uncertainty,
            position_std_m=max(
                self.rsu_uncertainty.position_std_m, self.camera_uncertainty.position_std_m
            ),
            speed_std_mps=max(
                self.rsu_uncertainty.speed_std_mps, self.camera_uncertainty.speed_std_mps
            ),
        )
        # What every re-plan reuses is solved now, before the first decision is timed: the
        # cruise grids' distance-free inflows and the check that every inflow end speed
        # has an outflow.
        # _make_plan pairs the hurry bounds with the hurried cruise grid, and only them.
        shares = (0.0, 0.25, 0.5, 0.75, 1.0) if self.spec.hurry_by == "level" else (0.0, 1.0)
        for share in shares:
            _, both = self._grids(self._cruise_bounds(share))
            warm_plan_grid(both, self._profile_bounds(share))

    # -- A: intent ------------------------------------------------------------------------
    def _update_intent(self, obs: CAVObservation) -> None:
        if obs.rear is None:
            return
        est = self._estimator.update(obs.ego.t_s, obs.ego.route_pos_m, obs.rear.relative_position_m)
        moving = est.speed_mps is not None and est.speed_mps >= self.intent.min_speed_mps
        if moving and (est.accel_mps2 is not None or est.headway_s is not None):
            self.recogniser.update(obs.ego.t_s, est.accel_mps2, est.headway_s)
        if moving and est.accel_mps2 is not None:
            self.level.update(est.accel_mps2)

    # -- B: prediction --------------------------------------------------------------------
    def _sighted(self, observed, t_ref_s: float):
        """The observed vehicles as predictions take them, with the promises kept."""
        vehicles = sightings(observed)
        if not self._promises:
            return vehicles
        return keep_promises(
            vehicles,
            t_ref_s,
            self._promises,
            self.junction,
            self._buffers[0],
            self.cooperator_min_speed_mps,
        )

    def _memo(self, reading: object, commit: bool, make) -> dict[int, list[Interval]]:
        """One prediction per reading, envelope, queue rule and promises: a step asks
        several times (the plan, the confirmation), and a delayed message is the same for
        many steps."""
        key = (id(reading), commit, self._queue_now, self._promises)
        hit = self._occ_memo.get(key)
        if hit is not None and hit[0] is reading:
            return hit[1]
        if len(self._occ_memo) >= 8:
            self._occ_memo.clear()
        occ = make()
        self._occ_memo[key] = (reading, occ)
        return occ

    def _v2i_occupations(self, msg: V2IMessage, commit: bool = False) -> dict[int, list[Interval]]:
        """Predicted occupations from the roadside unit's report. ``commit``: for the
        decision to enter, with the drivers' possible speed changes over the horizon too
        (a plan made far ahead is re-checked all the way, so it need not carry them)."""
        return self._memo(
            msg,
            commit,
            lambda: predicted_occupations(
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
                queue=self._queue_now,
                follow_step_s=self.follow_step_s,
            ),
        )

    def _camera_occupations(
        self, front: FrontReading, commit: bool = False
    ) -> dict[int, list[Interval]]:
        # The camera confirms what it sees; what lies beyond its range is the roadside
        # unit's to report.
        return self._memo(
            front,
            commit,
            lambda: predicted_occupations(
                self._sighted(front.detections, front.t_s),
                front.t_s,
                self.junction,
                *self._buffers,
                uncertainty=self.camera_uncertainty if commit else self._camera_plan_uncertainty,
                queue=self._queue_now,
                follow_step_s=self.follow_step_s,
            ),
        )

    def _offsets(self, outflow: ProfileResult, lead_m: float = 0.0) -> dict[int, Interval]:
        """Occupations relative to the stop-line crossing (or to now, ``lead_m`` short).

        They depend on the outflow (and the lead) alone, and plans share a few cached
        outflows, so the root finding runs once per outflow, not several times every step.
        """
        key = (outflow, lead_m)
        cached = self._offset_cache.get(key)
        if cached is None:
            if len(self._offset_cache) >= 512:
                self._offset_cache.clear()  # bounded: waiting at the line makes new leads
            cached = self._offset_cache[key] = occupation_offsets(
                (lambda t: outflow.position(t) - lead_m) if lead_m else outflow.position,
                self.junction,
                *self._own_buffers,
            )
        return cached

    # -- C + D: the plan ------------------------------------------------------------------
    def _hurry_share(self) -> float:
        """How much of ``peak_margin_mps`` it may use now: by the class (all or nothing,
        the paper) or by the estimated level, in quarters (a few cruise grids, each solved
        once)."""
        if self.spec.hurry_by == "level":
            lvl = self.level.level
            return 0.0 if lvl is None else round(lvl * 4.0) / 4.0
        return 1.0 if self.recogniser.aggressive is True else 0.0

    def _cruise_bounds(self, share: float | None = None) -> tuple[float, float]:
        limit = self.junction.major_speed_mps
        if share is None:
            share = self._hurry_share()
        return self.spec.min_cruise_mps, limit + share * self.spec.peak_margin_mps

    def _profile_bounds(self, share: float) -> ProfileBounds:
        return self._hurry_bounds if share >= 0.5 else self._bounds

    def _make_plan(self, t: float, v: float, d: float, occ) -> ApproachPlan | None:
        share = self._hurry_share()
        bounds = self._profile_bounds(share)
        coarse, both = self._grids(self._cruise_bounds(share))
        # Re-plan incrementally: the gap last aimed at is most likely the one to aim at
        # again, so the fine grid's cruise speeds close around the last choice are solved
        # in the same pass (the refinement toward the aim then rarely needs its own).
        rows = np.arange(coarse)
        if self._aim_cruise_mps is not None:
            near = np.abs(both[coarse:] - self._aim_cruise_mps) <= _NEAR_CRUISE_MPS
            rows = np.concatenate([rows, coarse + np.flatnonzero(near)])
        grid = plan_grid(t, v, d, both, self.spec.accel_mps2, bounds, rows=rows)
        # The earliest and latest crossings are the coarse grid's, as without the extras.
        fits = np.flatnonzero(grid.fits[:coarse])
        if fits.size == 0:
            return None
        first = int(fits[np.argmin(grid.arrival_s[fits])])
        offsets = self._offsets(grid.plan(first).outflow)
        # Its fastest crossing: what it asks connected opposing vehicles for, with no gap.
        self._wanted = (t, float(grid.arrival_s[first]), grid.plan(first).outflow)
        target = earliest_gap_s(
            occ,
            offsets,
            float(grid.arrival_s[first]),
            float(grid.arrival_s[fits].max()),
            self._margin,
            self._blocked,
        )
        if target is None:
            return None
        chosen = plan_for_arrival_grid(grid, target, coarse)
        if chosen is None:
            return None
        self._aim_cruise_mps = chosen.cruise_mps
        if not self._gap(chosen.arrival_s, self._offsets(chosen.outflow), occ):
            return None
        self.plans_made += 1
        self.hurried |= chosen.cruise_mps > self.junction.major_speed_mps + 1e-6
        return chosen

    def _grids(self, bounds: tuple[float, float]) -> tuple[int, np.ndarray]:
        """The coarse cruise grid's size and the coarse grid followed by the fine one."""
        hit = self._grid_cache.get(bounds)
        if hit is None:
            coarse = cruise_grid(bounds)
            fine = cruise_grid(bounds, step_mps=_FINE_CRUISE_STEP_MPS)
            hit = self._grid_cache[bounds] = (coarse.size, np.concatenate([coarse, fine]))
        return hit

    def _plan_still_good(self, occ) -> bool:
        p = self.plan
        return p is not None and self._gap(p.arrival_s, self._offsets(p.outflow), occ)

    def _gap(self, arrival_s: float, offsets: dict[int, Interval], *occupations) -> bool:
        """A stop-line crossing at ``arrival_s`` keeps the margin to every predicted
        occupation (of each source: V2I, camera) and falls where the signal allows."""
        return all(
            is_gap(occ, offsets, arrival_s, self._margin, self._blocked) for occ in occupations
        )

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
        if self.mode == "turn" and self.crossed_s is not None and self.outflow is not None:
            lead = self._pull_lead_m if self._pull_s is not None else 0.0
            start, offsets = self.crossed_s, self._offsets(self.outflow, lead)
        elif self.mode == "pulling" and self.outflow is not None and self._pull_s is not None:
            start, offsets = self._pull_s, self._offsets(self.outflow, self._pull_lead_m)
        elif self.plan is not None:
            start, offsets = self.plan.arrival_s, self._offsets(self.plan.outflow)
        else:
            # No gap it can reach: it asks for its soonest crossing, anew each step. The
            # request slides with the clock, so the vehicles that agree slow down early and
            # for long enough that the gap opens; a request that cannot be met as a whole
            # (an unconnected vehicle in the way) is met by nobody.
            return self._fresh_ask(t, v, d)
        return _lane_windows(start, offsets, after_s=t)

    def _fresh_ask(self, t: float, v: float, d: float) -> tuple[LaneWindow, ...]:
        if d <= self.spec.stop_margin_m + 1.0 and v <= 0.5:
            pull = outflow_for(round(v, 6), self._bounds)
            # From standing at the line: the soonest it could go is a second from now, or
            # when its signal next lets it.
            start = self._signal_allows(t + 1.0)
            if not pull.success or start is None:
                return ()
            offsets = self._offsets(pull, lead_m=max(d, 0.0))
        elif self._wanted is not None and t - self._wanted[0] <= self.spec.replan_s + 1e-9:
            start, offsets = self._wanted[1], self._offsets(self._wanted[2])
            if self._signal_allows(start) != start:
                return ()  # its fastest crossing falls on red: nothing to ask for
        else:
            return ()
        return _lane_windows(start, offsets)

    def _signal_allows(self, arrival_s: float) -> float | None:
        """The first stop-line arrival from ``arrival_s`` on that its signal allows
        (None: none it knows of). Asking for a gap it could not use on red would only
        spend the opposing vehicles' patience before its green."""
        moved = True
        while moved:
            moved = False
            for lo, hi in self._blocked:
                if lo <= arrival_s < hi:
                    if math.isinf(hi):
                        return None
                    arrival_s, moved = hi + 1e-6, True
        return arrival_s

    def _decide(self, obs: CAVObservation) -> float:
        self._promises = obs.promises
        ego, dt = obs.ego, obs.dt_s
        t, v = ego.t_s, ego.speed_mps
        d = self.junction.stop_line_route_m - ego.route_pos_m
        sig = obs.signal
        self._blocked = signal_blocks(sig.state, sig.time_to_change_s, sig.next_state, t)
        self._queue_now = queue_under(self.queue, sig.state, sig.time_to_change_s, sig.foes)
        self._update_intent(obs)
        if self.mode != "turn" and d <= 0.0 and (self.plan is not None or self.mode == "pulling"):
            self._enter(t, v)
        elif self.mode not in ("turn", "held") and d <= 0.0 and v > 0.5:
            # Over the line without a confirmed gap: hold before the first conflict area.
            self.mode = "held"
            self.held_in_junction += 1
        if self.mode == "turn":
            if -d >= self._clear_m:
                # Every conflict area behind it: on to the road's limit, as any driver
                # (its outflow's end speed was for the areas; a joined junction's turn
                # path runs on for 40-60 m past them).
                cruise = min(v + self.spec.accel_mps2 * dt, self.junction.minor_speed_mps)
                return self._limit(v, max(cruise, self._turn_speed(t + dt)), dt)
            return self._limit(v, self._turn_speed(t + dt), dt)
        if self.mode == "pulling" and self.outflow is not None:
            # Committed: pulling away from the stop line on the outflow profile.
            return self._limit(v, self.outflow.speed(t + dt - self._pull_s), dt)
        if obs.v2i is None:
            # Not yet in radio range: get going, within the limit.
            cruise = min(v + self.spec.accel_mps2 * dt, self.junction.major_speed_mps)
            return self._limit(v, cruise, dt)
        # Where it can still stop, a plan must hold with the full envelope: that is where
        # the decision to enter is taken.
        commit = self._within_check(v, d)
        occ = self._v2i_occupations(obs.v2i, commit=commit)
        cls = self.recogniser.aggressive if self.spec.hurry_by == "class" else self._hurry_share()
        good = self._plan_still_good(occ)
        replan = (
            not good or cls != self._planned_class or t - self._last_plan_s >= self.spec.replan_s
        )
        if replan and d > self.spec.stop_margin_m + 1.0:
            t_solve = time.perf_counter()
            fresh = self._make_plan(t, v, d, occ)
            self.solve_times_s.append(time.perf_counter() - t_solve)
            if fresh is not None:
                self.plan, good = fresh, True  # _make_plan returns only gaps
            self._last_plan_s, self._planned_class = t, cls
        if not good:
            self.plan = None
        if self.plan is not None and commit:
            cam = self._camera_occupations(obs.front, commit=True)
            if not self._gap(self.plan.arrival_s, self._offsets(self.plan.outflow), cam):
                self.plan = None
                self.camera_aborts += 1
        if self.plan is not None:
            self.mode = "approach"
            # Track the plan's position, not just its speed: SUMO integrates each step at
            # the commanded speed, and the timing at the conflict areas is the plan's point.
            cmd = (self.plan.position(t + dt) + d) / dt
            if d <= max(cmd, 0.0) * dt + 1e-6 and not self._entry_confirmed(obs, occ, t, d, cmd):
                self.plan = None
                self.camera_aborts += 1
            else:
                return self._limit(v, cmd, dt)
        return self._stop_line(obs, occ, t, v, d, dt)

    def _entry_confirmed(self, obs: CAVObservation, occ, t: float, d: float, cmd: float) -> bool:
        """About to cross the stop line this step: is it a gap now, by the latest V2I
        prediction and by the camera, for the crossing as it will really happen?"""
        if self.plan is None:
            return False
        arrival = t + d / max(cmd, 1e-3)
        offsets = self._offsets(self.plan.outflow)
        occ = self._v2i_occupations(obs.v2i, commit=True) if obs.v2i is not None else occ
        cam = self._camera_occupations(obs.front, commit=True)
        return self._gap(arrival, offsets, occ, cam)

    def _within_check(self, v: float, d: float) -> bool:
        return d <= v * v / (2.0 * self.spec.check_decel_mps2) + 2.0 * v + 2.0

    def _stop_line(self, obs: CAVObservation, occ, t: float, v: float, d: float, dt: float):
        """No gap it can reach: be at the stop line, go the first moment one opens."""
        if self.mode != "held":
            self.mode = "stopline"
        room = d - self.spec.stop_margin_m
        if self.mode == "held":
            room = d + self._hold_m
        if room <= 0.5 and v <= 0.5:
            pull = outflow_for(round(v, 6), self._bounds)
            if pull.success:
                offsets = self._offsets(pull, lead_m=d)
                if obs.v2i is not None:
                    occ = self._v2i_occupations(obs.v2i, commit=True)
                cam = self._camera_occupations(obs.front, commit=True)
                if self._gap(t, offsets, occ, cam):
                    self.mode = "pulling"
                    self.outflow = pull
                    self._pull_s = t
                    self._pull_lead_m = d
                    return self._limit(v, pull.speed(dt), dt)
            return self._limit(v, 0.0, dt)
        allowed = math.sqrt(2.0 * self.vehicle.comfort_decel_mps2 * max(room, 0.0))
        cruise = min(v + self.spec.accel_mps2 * dt, self.junction.major_speed_mps)
        return self._limit(v, min(cruise, allowed), dt)

    def _enter(self, t: float, v: float) -> None:
        self.mode = "turn"
        self.crossed_s = t
        self.aggressive_at_entry = self.recogniser.aggressive
        self.posterior_at_entry = self.recogniser.posterior
        self.level_at_entry = self.level.level
        if self.outflow is not None and self._pull_s is not None:
            self.crossed_s = self._pull_s  # the outflow started when it pulled away
        elif self.plan is not None:
            self.outflow = self.plan.outflow
        else:
            self.outflow = outflow_for(round(v, 6), self._bounds)

    def _turn_speed(self, t: float) -> float:
        out = self.outflow
        if out is None or not out.success or self.crossed_s is None:
            return self.junction.minor_speed_mps
        return min(out.speed(t - self.crossed_s), self.junction.minor_speed_mps)

    def _limit(self, v: float, cmd: float, dt: float) -> float:
        lo = v - self.vehicle.emergency_decel_mps2 * dt
        hi = v + self.vehicle.max_accel_mps2 * dt
        return max(0.0, min(max(cmd, lo), hi))

    def summary(self) -> dict[str, Any]:
        return {
            "intent_aggressive": self.aggressive_at_entry,
            "intent_posterior": self.posterior_at_entry,
            "intent_latched": self.recogniser.latched,
            "intent_level": math.nan if self.level_at_entry is None else self.level_at_entry,
            "plans": self.plans_made,
            "camera_aborts": self.camera_aborts,
            "held_in_junction": self.held_in_junction,
            "hurried": self.hurried,
            "plan_solve_median_s": float(np.median(self.solve_times_s))
            if self.solve_times_s
            else math.nan,
            "plan_solve_p99_s": float(np.quantile(self.solve_times_s, 0.99))
            if self.solve_times_s
            else math.nan,
        }
