"""The two baseline AVs of Section IV.

Both approach on their own policy (base #1: up to the limit and hold it; base #2: the
travel-time optimum of eq. 19), then share one stop-line rule: turn when the front camera
shows every approaching opposing vehicle at least the accepted gap (5 s) from its conflict
area at the moment the AV reaches the stop line; otherwise brake comfortably to a stop at
the stop line and wait for such a gap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from leftturn.config import BaseAVSpec, SafetySpec, ScenarioSpec, VehicleSpec
from leftturn.planning.conflicts import (
    EXACT,
    CarFollowing,
    QueueStart,
    Uncertainty,
    first_occupation_s,
    sightings,
    time_to_travel_s,
)
from leftturn.planning.crosswalk import PersonEnvelope, person_envelope
from leftturn.planning.crosswalk import occupations as person_occupations
from leftturn.planning.gaps import (
    camera_uncertainty,
    following_step_s,
    hold_point_m,
    is_gap,
    kinematic_offsets,
    opposing_following,
    opposing_top_speed_mps,
    predicted_occupations,
    queue_start,
    queue_under,
)
from leftturn.planning.travel_time import TravelTimeProblem, TravelTimeResult, stopping_distance_m
from leftturn.scenario.geometry import JunctionMap
from leftturn.sensing.sensors import EgoReading, FrontReading
from leftturn.state import ALWAYS_PERMISSIVE, LinkSignal, is_green, may_enter_to_wait


@dataclass(frozen=True, slots=True)
class AVObservation:
    """What a base AV knows at one step: its own state and its front camera."""

    ego: EgoReading
    front: FrontReading
    dt_s: float
    signal: LinkSignal = ALWAYS_PERMISSIVE
    """Its own movement's signal, as its camera reads the signal head."""


def time_to_conflict_s(
    front: FrontReading,
    junction: JunctionMap,
    buffer_in_m: float,
    buffer_out_m: float,
    queue: QueueStart | None = None,
) -> float:
    """Time until the first opposing vehicle the camera sees occupies its conflict area, s."""
    return first_occupation_s(
        sightings(front.detections),
        junction,
        buffer_in_m,
        buffer_out_m,
        queue,
    )


@dataclass
class StopLineRule:
    """The base AVs' gap acceptance and stop-line behaviour (shared by composition)."""

    spec: BaseAVSpec
    junction: JunctionMap
    emergency_decel_mps2: float
    buffers_m: tuple[float, float]
    """(before, after) a crossing point that a conflict area spans, m."""
    safety: SafetySpec = SafetySpec()
    camera_uncertainty: Uncertainty = EXACT
    """How far its front camera's constant-speed prediction may be off."""
    own_position_std_m: float = 0.0
    enter_to_wait: bool = False
    """Stopped at its line on a permissive green that ends, with the opposing greens
    ending no later, it waits inside the junction (``base_av.enter_to_wait``)."""
    inside_speed_up_mps2: float = 0.0
    """Waiting inside the junction, every car its camera sees may also be speeding up at
    this rate up to ``appear_speed_mps`` (``base_av.inside_speed_up``), m/s^2; 0: none."""
    decision: str = "rolling"
    """When it decides to turn: ``rolling`` (at every step of the approach), ``d_stop``
    (once, on reaching d_stop: pass without stopping or stop, Fig. 5 a/b) or ``stop``
    (only once stopped at the stop line)."""
    queue: QueueStart | None = None
    """How it predicts standing opposing vehicles (a queue pulling away)."""
    appear_speed_mps: float | None = None
    """The fastest an opposing vehicle may come from where the opposing approach begins
    (``junction.opposing_approach_m`` before its stop line), where one can appear before
    the camera could have seen it; None: none is reckoned with."""
    follow_step_s: float | None = None
    """The least time between two opposing vehicles of a lane leaving its conflict area
    (planning.gaps.following_step_s); None: each predicted as if alone."""
    follow: CarFollowing | None = None
    """How opposing drivers follow the one ahead (None: each at its own speed)."""
    people: PersonEnvelope | None = None
    """How it predicts the people on the crosswalks it drives over from its front camera
    (``[pedestrians]``; None: there are none)."""
    committed: bool = False
    inside: bool = False
    """Waiting inside the junction, past its stop line (``base_av.enter_to_wait``)."""
    entered_to_wait: int = 0
    entry_gap_s: float | None = None
    forced_commits: int = 0
    envelope_vetoes: int = 0
    """Steps at which the 5 s rule said go and the safety envelope said wait."""
    _last_gap_s: float = field(default=math.inf, init=False)
    _passing: bool | None = field(default=None, init=False)
    """The d_stop decision: None before d_stop, True to pass, False to stop."""
    _queue_now: QueueStart | None = field(default=None, init=False)
    """``queue`` under this step's signal (:func:`~leftturn.planning.gaps.queue_under`)."""

    def summary(self) -> dict[str, Any]:
        return {
            "entry_gap_s": self.entry_gap_s,
            "forced_commits": self.forced_commits,
            "envelope_vetoes": self.envelope_vetoes,
            "entered_to_wait": self.entered_to_wait,
        }

    @property
    def hold_m(self) -> float:
        """Waiting inside the junction, its front stops this far past its stop line:
        short of the first conflict area by its buffer, its own error and its margin, m."""
        return hold_point_m(
            self.junction,
            self.buffers_m[0] + self.own_error_m,
            self.spec.stop_margin_m,
            people=self.people is not None,
        )

    @property
    def own_error_m(self) -> float:
        """Its own position error, as the envelope reckons it (sigmas x settled error), m."""
        return self.safety.noise_sigmas * self.own_position_std_m

    @property
    def turn_speed_mps(self) -> float:
        """The speed it turns at: the turn lane's, capped by the minor road's."""
        return min(self.junction.turn_speed_mps, self.junction.minor_speed_mps)

    def gap_s(self, front: FrontReading) -> float:
        return time_to_conflict_s(front, self.junction, *self.buffers_m, self._queue_now)

    def within_envelope(
        self, front: FrontReading, to_line_s: float, v_line_mps: float, past_m: float = 0.0
    ) -> bool:
        """Would a turn that crosses the stop line ``to_line_s`` from now at ``v_line_mps``
        keep every opposing vehicle the camera sees ``pet_margin_s`` away, with the camera's
        and its own uncertainty? ``past_m``: it starts that far past the line (waiting
        inside the junction; ``to_line_s`` 0)."""
        own_err = self.own_error_m
        b_in, b_out = self.buffers_m
        offsets = kinematic_offsets(
            self.junction,
            v_line_mps,
            self.spec.turn_accel_mps2,
            self.turn_speed_mps,
            b_in + own_err,
            b_out + own_err,
            past_m,
        )
        occ = predicted_occupations(
            sightings(front.detections),
            front.t_s,
            self.junction,
            b_in,
            b_out,
            # As far as the frame is complete: the modelled approach, or past the
            # network's edge as far as the camera sees the road beyond.
            coverage_m=(
                max(self.junction.opposing_approach_m, front.covered_m)
                if self.appear_speed_mps
                else None
            ),
            max_speed_mps=self.appear_speed_mps,
            uncertainty=self.camera_uncertainty,
            queue=self._queue_now,
            follow_step_s=self.follow_step_s,
            follow=self.follow,
        )
        if self.inside and self.inside_speed_up_mps2 > 0.0:
            # A frame gives a speed, not a speed change: each car may as well be speeding
            # up (from a signal upstream, to make the yellow), which comes earlier and
            # leaves sooner. Both predictions are reckoned.
            a_up = self.inside_speed_up_mps2
            up = predicted_occupations(
                ((lane, d, v, max(a, a_up)) for lane, d, v, a in sightings(front.detections)),
                front.t_s,
                self.junction,
                b_in,
                b_out,
                max_speed_mps=self.appear_speed_mps or self.junction.opposing_speed_mps,
                uncertainty=self.camera_uncertainty,
                queue=self._queue_now,
                follow_step_s=self.follow_step_s,
            )
            occ = {lane: sorted(ivs + up.get(lane, [])) for lane, ivs in occ.items()}
        if self.people is not None and self.junction.crosswalks:
            occ = {
                **occ,
                **person_occupations(
                    front.people, self.junction.crosswalks, front.t_s, self.people,
                    dict(front.walks),
                ),
            }  # fmt: skip
        return is_gap(occ, offsets, front.t_s + to_line_s, self.safety.pet_margin_s)

    def line_speed_mps(self, d_m: float, v_mps: float, v_turn_mps: float) -> float:
        """Its speed at the stop line if it goes (the go profile of :meth:`speed`)."""
        if v_mps >= v_turn_mps:
            return v_turn_mps
        return min(v_turn_mps, math.sqrt(v_mps * v_mps + 2.0 * self.spec.turn_accel_mps2 * d_m))

    def time_to_stop_line_s(self, d_m: float, v_mps: float, v_turn_mps: float) -> float:
        """When it will be at the stop line if it goes: speeding up to, or braking towards,
        the turning speed."""
        if v_mps >= v_turn_mps:
            return d_m / (0.5 * (v_mps + v_turn_mps))
        return time_to_travel_s(d_m, v_mps, self.spec.turn_accel_mps2, v_turn_mps)

    def _turning(self, route_pos_m: float, v: float, dt: float) -> float:
        """Committed: up to the turning speed on the turn, the minor road's after it."""
        s, j = self.spec, self.junction
        on_turn = route_pos_m < j.stop_line_route_m + j.turn_length_m
        target = self.turn_speed_mps if on_turn else j.minor_speed_mps
        if v < target:
            return min(target, v + s.turn_accel_mps2 * dt)
        return max(target, v - s.decel_mps2 * dt)

    def speed(self, obs: AVObservation, approach_speed_mps: float) -> float:
        """Speed command given the approach policy's wish for this step."""
        s, j = self.spec, self.junction
        ego, dt = obs.ego, obs.dt_s
        v = ego.speed_mps
        d = j.stop_line_route_m - ego.route_pos_m
        sig = obs.signal
        self._queue_now = queue_under(self.queue, sig.state, sig.time_to_change_s, sig.foes)
        if self.committed:
            return self._turning(ego.route_pos_m, v, dt)
        v_turn = self.turn_speed_mps
        gap = self.gap_s(obs.front)
        self._last_gap_s = gap
        d_go = max(d, 0.0)
        to_line = self.time_to_stop_line_s(d_go, v, v_turn)
        go = gap - to_line >= s.accepted_gap_s
        sig = obs.signal
        # It stops on red and on yellow, and enters on green only if it gets there before
        # the signal changes to something else. Waiting inside the junction, the signal is
        # behind it: it clears the junction.
        if not self.inside and (
            not sig.green or (to_line >= sig.time_to_change_s and not is_green(sig.next_state))
        ):
            go = False
        if go and not self.within_envelope(
            obs.front, to_line, self.line_speed_mps(d_go, v, v_turn), max(-d, 0.0)
        ):
            go = False
            self.envelope_vetoes += 1
        # It stops short of the line by its margin plus its own position error: a turn
        # starts when it decides to go, never because its estimate crept over the line.
        # Inside the junction: short of the first conflict area.
        if self.inside:
            room = max(d + self.hold_m, 0.0)
        else:
            room = max(d - s.stop_margin_m - self.own_error_m, 0.0)
        stopped_at_line = v <= 0.1 and room <= 0.5
        if (
            not go
            and stopped_at_line
            and not self.inside
            and self.enter_to_wait
            and self.hold_m > 0.5
            and may_enter_to_wait(sig)
        ):
            # No gap before its green ends, and the opposing red comes no later: into
            # the junction, to wait short of the first area.
            self.inside = True
            self.entered_to_wait += 1
            room = max(d + self.hold_m, 0.0)
            stopped_at_line = False
        if self.decision == "stop":
            go = go and stopped_at_line
        elif self.decision == "d_stop" and not stopped_at_line:
            if self._passing is None:
                if d > stopping_distance_m(j.major_speed_mps, s.reaction_time_s, s.decel_mps2):
                    go = False  # not there yet: nothing is decided
                else:
                    self._passing = go
            # Passing stays passing only while the gap and the envelope hold; a stop, once
            # chosen, is carried out (the envelope always wins over the plan).
            if self._passing is False or not go:
                self._passing = False
                go = False
        v_line = v_turn if go else 0.0
        if go and (room <= 0.0 or d <= 0.0):
            # Pulling away from the stop line: the decision is taken, it will not stop again.
            self.committed = True
            self.entry_gap_s = gap
            return self._turning(ego.route_pos_m, v, dt)
        allowed = math.sqrt(v_line**2 + 2.0 * s.decel_mps2 * room)
        if go:
            # Pulling away into the turn is not the approach policy's business.
            approach_speed_mps = max(approach_speed_mps, min(v + s.turn_accel_mps2 * dt, v_turn))
        cmd = min(approach_speed_mps, allowed)
        if (
            not go
            and cmd < v - self.emergency_decel_mps2 * dt
            and v * v / (2.0 * self.emergency_decel_mps2) > max(d, 0.0)
        ):
            # It cannot stop before the stop line any more, even braking as hard as it can:
            # it has to go on (counted: a well-tuned approach never gets here). Short of
            # its margin but still able to stop before the line itself, it brakes instead
            # (on a low-friction road the hardest braking may be a step short of the
            # command, at a walking pace).
            self.forced_commits += 1
            self.committed = True
            self.entry_gap_s = gap
            return v
        # Never brake beyond what the vehicle can (the go profile may ask for more when the
        # approach arrives too fast; it then enters the turn a little faster).
        return max(cmd, v - self.emergency_decel_mps2 * dt, 0.0)


def stop_line_rule(
    spec: ScenarioSpec,
    junction: JunctionMap,
    own_position_std_m: float = 0.0,
    camera_std: tuple[float, float] | None = None,
    decision: str = "rolling",
) -> StopLineRule:
    """The stop-line rule as a scenario configures it: the paper's 5 s camera gap inside
    the safety envelope, widened by the front camera's error (``camera_std``: distance
    and speed after its tracker; the raw sensor spec if None) and its own position error."""
    return StopLineRule(
        spec.base_av,
        junction,
        spec.vehicle.emergency_decel_mps2,
        spec.conflict.buffers_m(),
        safety=spec.safety,
        camera_uncertainty=camera_uncertainty(spec.safety, spec.sensors, camera_std),
        own_position_std_m=own_position_std_m,
        decision=decision,
        enter_to_wait=spec.base_av.enter_to_wait,
        inside_speed_up_mps2=spec.vehicle.max_accel_mps2 if spec.base_av.inside_speed_up else 0.0,
        queue=queue_start(spec, junction),
        appear_speed_mps=opposing_top_speed_mps(spec, junction),
        follow_step_s=following_step_s(spec, junction),
        follow=opposing_following(spec),
        people=person_envelope(spec, camera=True),
    )


@dataclass
class BaseAV1:
    """Base AV #1: up to the speed limit at a comfortable acceleration, no optimisation."""

    spec: BaseAVSpec
    junction: JunctionMap
    vehicle: VehicleSpec
    rule: StopLineRule

    def act(self, obs: AVObservation) -> float:
        v = obs.ego.speed_mps
        v_lim = self.junction.major_speed_mps
        approach = min(v_lim, v + self.spec.accel_mps2 * obs.dt_s)
        return self.rule.speed(obs, approach)

    def summary(self) -> dict[str, Any]:
        return self.rule.summary()


@dataclass
class BaseAV2:
    """Base AV #2: eq. (19)'s (v_in, a_in), solved once on entering the corridor."""

    spec: BaseAVSpec
    junction: JunctionMap
    vehicle: VehicleSpec
    rule: StopLineRule
    plan: TravelTimeResult | None = field(default=None, init=False)
    _v_in_reached: bool = field(default=False, init=False)

    def problem(self, route_pos_m: float) -> TravelTimeProblem:
        s, j = self.spec, self.junction
        v_max = j.major_speed_mps
        d_stop = stopping_distance_m(v_max, s.reaction_time_s, s.decel_mps2)
        return TravelTimeProblem(
            d_in_m=j.stop_line_route_m - route_pos_m - d_stop,
            v_max_mps=v_max,
            # The paper's bounds, cut at the road's own limit (a slower road than the
            # paper's 13.4 m/s may be below them both: v_in is then the limit).
            v_in_bounds_mps=(min(s.v_in_min_mps, v_max), min(s.v_in_max_mps, v_max)),
            a_in_bounds_mps2=(s.a_in_min_mps2, s.a_in_max_mps2),
            t_max_s=s.t_max_s,
        )

    def act(self, obs: AVObservation) -> float:
        v = obs.ego.speed_mps
        v_lim = self.junction.major_speed_mps
        if self.plan is None:
            self.plan = self.problem(obs.ego.route_pos_m).solve()
        if not self.plan.success:
            approach = min(v_lim, v + self.spec.accel_mps2 * obs.dt_s)
        elif not self._v_in_reached and v < self.plan.v_in_mps - 1e-6:
            # "Proceeds forward with v_in": take it at once (bounded by the vehicle's limit).
            approach = min(self.plan.v_in_mps, v + self.vehicle.max_accel_mps2 * obs.dt_s)
        else:
            self._v_in_reached = True
            approach = min(v_lim, v + self.plan.a_in_mps2 * obs.dt_s)
        return self.rule.speed(obs, approach)

    def summary(self) -> dict[str, Any]:
        out = self.rule.summary()
        if self.plan is not None:
            out.update(
                plan_success=self.plan.success,
                plan_v_in_mps=self.plan.v_in_mps,
                plan_a_in_mps2=self.plan.a_in_mps2,
                plan_t_stop_s=self.plan.t_stop_s,
            )
        return out
