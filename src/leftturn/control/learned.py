"""A learned (or any outside) policy at the CAV's wheel, behind a safety shield.

The policy sees what the CAV knows, never the truth: its own state from its localiser, the
follower from its rear camera and the belief over it (step A), the roadside unit's report
of the opposing traffic (step B) and its signal's SPaT. It answers with a longitudinal
acceleration. The :class:`Shield` lets that through wherever the vehicle can still stop at
its stop line; an action that would take that away is a decision to enter, and it passes
only if the CAV's own envelope (:meth:`SituationAwareCAV.proves_entry`) proves every
crossing the shield will still allow safe. Otherwise the stop profile replaces it.

:class:`PolicyController` is the strategy ``policy`` (``[strategy.policy]``) and the
controller ``leftturn.env.LeftTurnEnv`` drives.
"""

from __future__ import annotations

import functools
import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from leftturn.config import CAVSpec, EnvSpec, VehicleSpec
from leftturn.control.situation_aware import CAVObservation, SituationAwareCAV, within_limits
from leftturn.errors import InputError
from leftturn.planning.conflicts import Interval
from leftturn.scenario.geometry import JunctionMap
from leftturn.state import is_green, may_enter_to_wait

# -- the observation -----------------------------------------------------------------------

OWN_FIELDS: tuple[tuple[str, str, float, float], ...] = (
    # (name, unit, low, high)
    (
        "to_stop_line_m",
        "m, its front to its stop line (localiser; negative past it)",
        -500.0,
        5000.0,
    ),
    ("speed_mps", "m/s (localiser)", 0.0, 60.0),
    ("accel_mps2", "m/s^2 (localiser)", -20.0, 20.0),
    ("committed", "1 once the shield let it commit to the turn, else 0", 0.0, 1.0),
    ("follower_seen", "1 if the rear camera sees a vehicle behind, else 0", 0.0, 1.0),
    ("follower_gap_m", "m, front to front (rear camera; 0 unseen)", 0.0, 500.0),
    ("follower_speed_mps", "m/s (its estimate, eq. 1; 0 unknown)", 0.0, 60.0),
    ("follower_accel_mps2", "m/s^2 (its estimate, eq. 1; 0 unknown)", -20.0, 20.0),
    ("follower_headway_s", "s, front to front over its speed (0 unknown; clipped)", 0.0, 60.0),
    ("p_aggressive", "P(aggressive), the Bayes posterior of eqs. 2-6", 0.0, 1.0),
    ("signal_green", "1 if its own movement shows green (g or G)", 0.0, 1.0),
    ("signal_protected", "1 if that green is protected (G)", 0.0, 1.0),
    ("signal_yellow", "1 on yellow", 0.0, 1.0),
    ("signal_change_s", "s, to its signal's next change (SPaT; clipped)", 0.0, 600.0),
    ("signal_next_green", "1 if the next state is green", 0.0, 1.0),
    ("opposing_green", "1 if any opposing through movement shows green (SPaT)", 0.0, 1.0),
    ("v2i_received", "1 once a roadside unit's message came in", 0.0, 1.0),
    ("v2i_age_s", "s, since that message was sent (clipped)", 0.0, 600.0),
)
"""The first entries of the observation, in order."""

SLOT_FIELDS: tuple[tuple[str, str, float, float], ...] = (
    ("present", "1 for a reported vehicle, 0 for padding", 0.0, 1.0),
    (
        "to_area_m",
        "m, its front to where its body meets the CAV's path (negative: in it)",
        -100.0,
        5000.0,
    ),
    ("speed_mps", "m/s (reported)", 0.0, 60.0),
    ("time_to_area_s", "s, at its reported speed (clipped at the horizon)", 0.0, 600.0),
)
"""Each opposing vehicle's entries: per opposing lane in the order the CAV crosses them,
the nearest ones first, from the roadside unit's report."""


@dataclass(frozen=True)
class ObservationLayout:
    """The observation's shape: :data:`OWN_FIELDS`, then for each of ``lanes`` opposing
    lanes (the first the CAV crosses first) a lane flag (1: the junction has it) and
    ``per_lane`` slots of :data:`SLOT_FIELDS`."""

    lanes: int
    per_lane: int
    horizon_s: float

    @classmethod
    def of(cls, env: EnvSpec, junction: JunctionMap) -> ObservationLayout:
        n = len(junction.conflicts)
        if n > env.max_opposing_lanes:
            raise InputError(
                f"env.max_opposing_lanes: the junction has {n} opposing lanes to cross; "
                f"allowed: at least {n} (got {env.max_opposing_lanes})"
            )
        return cls(env.max_opposing_lanes, env.nearest_per_lane, env.horizon_s)

    @property
    def size(self) -> int:
        return len(OWN_FIELDS) + self.lanes * (1 + self.per_lane * len(SLOT_FIELDS))

    def names(self) -> list[str]:
        """One name per entry (``lane1_slot2_speed_mps``: the second-nearest vehicle of the
        first lane crossed)."""
        out = [name for name, *_ in OWN_FIELDS]
        for lane in range(1, self.lanes + 1):
            out.append(f"lane{lane}_exists")
            for slot in range(1, self.per_lane + 1):
                out += [f"lane{lane}_slot{slot}_{name}" for name, *_ in SLOT_FIELDS]
        return out

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of every entry; times never above the horizon (copies)."""
        low, high = self._bounds
        return low.copy(), high.copy()

    @functools.cached_property
    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = [low for _, _, low, _ in OWN_FIELDS]
        hi = [high for _, _, _, high in OWN_FIELDS]
        slot_lo = [low for _, _, low, _ in SLOT_FIELDS]
        slot_hi = [high for _, _, _, high in SLOT_FIELDS]
        for _ in range(self.lanes):
            lo.append(0.0)
            hi.append(1.0)
            for _ in range(self.per_lane):
                lo += slot_lo
                hi += slot_hi
        low, high = np.array(lo, dtype=np.float32), np.array(hi, dtype=np.float32)
        timed = [i for i, n in enumerate(self.names()) if n.endswith("_s")]
        high[timed] = np.minimum(high[timed], np.float32(self.horizon_s))
        return low, high

    def encode(
        self,
        obs: CAVObservation,
        junction: JunctionMap,
        controller: SituationAwareCAV,
        committed: bool,
    ) -> np.ndarray:
        """The observation at ``obs``: what the CAV's sensors, belief and radio hold."""
        h = self.horizon_s
        ego = obs.ego
        est = controller.belief.last
        rear = obs.rear
        sig = obs.signal

        def clipped_s(x: float) -> float:
            return min(max(x, 0.0), h) if math.isfinite(x) else h

        def known(x: float | None) -> float:
            return 0.0 if x is None or not math.isfinite(x) else x

        msg = obs.v2i
        row = [
            junction.stop_line_route_m - ego.route_pos_m,
            ego.speed_mps,
            ego.accel_mps2,
            float(committed),
            float(rear is not None),
            -rear.relative_position_m if rear is not None else 0.0,
            known(est.speed_mps) if est is not None else 0.0,
            known(est.accel_mps2) if est is not None else 0.0,
            clipped_s(est.headway_s) if est is not None and est.headway_s is not None else 0.0,
            _posterior(controller),
            float(is_green(sig.state)),
            float(sig.state == "G"),
            float(sig.state in ("y", "Y")),
            clipped_s(sig.time_to_change_s),
            float(is_green(sig.next_state)),
            float(any(is_green(f.state) for f in sig.foes)),
            float(msg is not None),
            clipped_s(ego.t_s - msg.sent_s) if msg is not None else 0.0,
        ]
        by_lane: dict[int, list[tuple[float, float]]] = {}
        crossing = sorted(junction.conflicts, key=lambda c: c.order)
        if msg is not None:
            length = junction.vehicle_length_m
            area = {c.opposing_lane: c for c in crossing}
            for rep in msg.vehicles:
                c = area.get(rep.lane)
                if c is None:
                    continue
                to_area = rep.to_stop_line_m + c.opposing_in_m
                if to_area < -(c.opposing_out_m - c.opposing_in_m + length):
                    continue  # its body has left the area
                by_lane.setdefault(rep.lane, []).append((to_area, rep.speed_mps))
        for i in range(self.lanes):
            if i >= len(crossing):
                row += [0.0] * (1 + self.per_lane * len(SLOT_FIELDS))
                continue
            row.append(1.0)
            near = sorted(by_lane.get(crossing[i].opposing_lane, ()))[: self.per_lane]
            for to_area, speed in near:
                row += [1.0, to_area, speed, clipped_s(max(to_area, 0.0) / max(speed, 0.1))]
            row += [0.0] * ((self.per_lane - len(near)) * len(SLOT_FIELDS))
        low, high = self._bounds
        vec = np.array(row, dtype=np.float32)
        vec[np.isnan(vec)] = 0.0
        return np.clip(vec, low, high)


def _posterior(controller: SituationAwareCAV) -> float:
    """P(aggressive) now: the prior before any evidence."""
    p = controller.belief.recogniser.posterior
    return controller.intent.prior if p is None or not math.isfinite(p) else p


# -- the shield ----------------------------------------------------------------------------


class Shield:
    """The safety envelope around an outside policy's accelerations.

    - Before its stop line, an action is let through while the vehicle can still stop
      short of the line braking at ``vehicle.comfort_decel_mps2`` from where the action
      takes it.
    - An action that takes that away commits it to the turn. The shield then looks at
      every way on it still allows: no faster than full acceleration
      (``vehicle.max_accel_mps2``, up to the approach's top speed), no slower than the
      floor (``env.shield_min_speed_mps``). The earliest entry into each conflict area and
      the latest exit from it bound its occupation; the commitment passes only if the CAV's
      envelope proves that window and the stop-line crossing safe
      (:meth:`SituationAwareCAV.proves_entry`: the margin to every occupation the
      roadside unit's report and the front camera predict, the signal's red). Otherwise
      the stop profile replaces the action (a veto).
    - Once committed, every action is held between those two ways until its rear has left
      the last area; then it drives as it likes, within the speed limits.

    Speeds are m/s, times s; ``dt_s`` is the step.
    """

    def __init__(
        self,
        envelope: SituationAwareCAV,
        junction: JunctionMap,
        vehicle: VehicleSpec,
        cav: CAVSpec,
        env: EnvSpec,
        dt_s: float,
    ) -> None:
        self.envelope = envelope
        self.junction = junction
        self.vehicle = vehicle
        self.cav = cav
        self.env = env
        self.dt_s = dt_s
        self.top_mps = junction.major_speed_mps + cav.peak_margin_mps
        """The fastest it lets the vehicle go before the turn (the CAV's own bound)."""
        self.committed = False
        self.cleared = False
        self.vetoes = 0
        self.clips = 0
        """Steps where a committed vehicle's action was held inside its proven band."""
        self.committed_s: float | None = None
        self.inside = False
        """Allowed past its stop line to wait short of the first area (``cav.enter_to_wait``)."""
        self.entered_to_wait = 0
        self._band: tuple[np.ndarray, np.ndarray] | None = None
        self._k = 0

    def command(self, obs: CAVObservation, wish_mps: float, now_mps: float) -> tuple[float, bool]:
        """The speed for the next step given the policy's ``wish_mps`` and the speed it
        drives now, ``now_mps``: (command, vetoed)."""
        dt, veh = self.dt_s, self.vehicle
        d = self.junction.stop_line_route_m - obs.ego.route_pos_m
        wish = min(within_limits(wish_mps, now_mps, veh, dt), self.top_mps)
        if self.cleared:
            return wish, False
        if self.committed:
            assert self._band is not None  # set with committed
            slow, fast = self._band
            k = min(self._k, slow.size - 1)
            self._k += 1
            cmd = min(max(wish, slow[k]), fast[k])
            self.clips += cmd != wish
            if -d >= self.envelope.clear_m:
                self.committed, self.cleared = False, True
            return cmd, False
        stop_room = d - self.cav.stop_margin_m
        if (
            not self.inside
            and self.cav.enter_to_wait
            and stop_room <= 0.5
            and now_mps <= 0.5
            and self.envelope.hold_m > 0.5
            and may_enter_to_wait(obs.signal)
        ):
            # Standing at its line with the opposing red to come no later than its own:
            # it may wait inside the junction, short of the first area (as the CAV does).
            self.inside = True
            self.entered_to_wait += 1
        room = stop_room if d > 0.0 and not self.inside else d + self.envelope.hold_m
        if self._can_stop(wish, room):
            return wish, False
        if self._prove(obs, d, now_mps):
            self.committed, self.committed_s, self._k = True, obs.ego.t_s, 1
            slow, fast = self._band  # type: ignore[misc]
            cmd = min(max(wish, slow[0]), fast[0])
            self.clips += cmd != wish
            return cmd, False
        self.vetoes += 1
        return self._stop(room, now_mps), True

    def _can_stop(self, cmd: float, room: float) -> bool:
        b = self.vehicle.comfort_decel_mps2
        return cmd * self.dt_s + cmd * cmd / (2.0 * b) <= room + 1e-9

    def _stop(self, room: float, now_mps: float) -> float:
        """The fastest speed from which it still stops within ``room`` at the comfortable
        deceleration (braking harder only where that is no longer enough), m/s."""
        b, dt = self.vehicle.comfort_decel_mps2, self.dt_s
        v = b * (-dt + math.sqrt(dt * dt + 2.0 * room / b)) if room > 0.0 else 0.0
        return max(v, now_mps - self.vehicle.emergency_decel_mps2 * dt, 0.0)

    def band(self, d_m: float, v_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """The slowest and fastest speeds it will allow at each coming step once committed
        (index 0: the next step's), from ``d_m`` before the stop line at ``v_mps``."""
        env, veh, dt = self.env, self.vehicle, self.dt_s
        t = dt * np.arange(1, int(math.ceil(env.horizon_s / dt)) + 1)
        fast = np.minimum(v_mps + veh.max_accel_mps2 * t, max(v_mps, self.top_mps))
        floor = env.shield_min_speed_mps
        if v_mps >= floor:
            slow = np.maximum(v_mps - veh.comfort_decel_mps2 * t, floor)
        else:
            slow = np.minimum(v_mps + env.shield_floor_accel_mps2 * t, floor)
        return np.minimum(slow, fast), fast

    def _prove(self, obs: CAVObservation, d: float, v: float) -> bool:
        slow, fast = self._band = self.band(d, v)
        dt = self.dt_s
        # Where it is past its stop line after each step on either way (SUMO moves a step
        # at the step's new speed).
        past_slow = np.cumsum(slow) * dt - d
        past_fast = np.cumsum(fast) * dt - d
        b_in, b_out = self.envelope.own_buffers_m
        length = self.junction.vehicle_length_m

        def earliest(past: np.ndarray, target: float) -> float:
            # It may get there any time after the last step before the fastest way does.
            i = int(np.searchsorted(past, target, side="left"))
            return i * dt if i < past.size else math.inf

        def latest(past: np.ndarray, target: float) -> float:
            # It is there by the step the slowest way is.
            i = int(np.searchsorted(past, target, side="left"))
            return (i + 1) * dt if i < past.size else math.inf

        offsets = {
            c.opposing_lane: Interval(
                earliest(past_fast, c.leader_in_m - b_in),
                latest(past_slow, c.leader_out_m + b_out + length),
            )
            for c in self.junction.conflicts
        }
        if any(math.isinf(iv.end_s) for iv in offsets.values()):
            return False
        t = obs.ego.t_s
        # Past its stop line already (for sure: waiting inside, or further than its own
        # position error), the signal has no say: it clears the junction.
        past = self.inside or self.envelope.surely_past(d)
        crossing = (
            None if past else Interval(t + earliest(past_fast, 0.0), t + latest(past_slow, 0.0))
        )
        return self.envelope.proves_entry(obs, offsets, crossing)


# -- the controller ------------------------------------------------------------------------


class PolicyParams(BaseModel):
    """``[strategy.policy]``: which policy drives. One of ``callable`` (``module:attr``, a
    function of the observation returning the acceleration, m/s^2) or ``model`` (a saved
    stable-baselines3 model, ``.zip``; needs the ``rl`` extra), or ``external`` (each
    command comes from ``leftturn.env``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    callable: str = ""
    model: str = ""
    algorithm: str = "PPO"
    """The stable-baselines3 class that saved ``model``."""
    deterministic: bool = True
    """A stable-baselines3 model acts on its mean, not a sample."""
    normalization: str = ""
    """The observation statistics a model was trained with (stable-baselines3's
    ``VecNormalize``, saved by ``examples/train_ppo.py``); empty: none."""
    external: bool = False


def load_policy(params: PolicyParams) -> Callable[[np.ndarray], Any]:
    """The policy ``params`` name, as a function of the observation."""
    if params.callable and params.model:
        raise InputError("strategy.policy: give callable or model, not both")
    if params.callable:
        module, _, attr = params.callable.partition(":")
        if not module or not attr:
            raise InputError(
                f"strategy.policy.callable: must be 'module:attr' (got {params.callable!r})"
            )
        try:
            fn = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            raise InputError(
                f"strategy.policy.callable: cannot load {params.callable!r}: {err}"
            ) from None
        if not callable(fn):
            raise InputError(f"strategy.policy.callable: {params.callable!r} is not callable")
        return fn
    if params.model:
        path = Path(params.model)
        if not path.is_file():
            raise InputError(f"strategy.policy.model: no such file {params.model!r}")
        try:
            sb3 = importlib.import_module("stable_baselines3")
        except ImportError:
            raise InputError(
                "strategy.policy.model: stable-baselines3 is not installed (pip install -e '.[rl]')"
            ) from None
        algo = getattr(sb3, params.algorithm, None)
        if algo is None:
            raise InputError(
                f"strategy.policy.algorithm: stable-baselines3 has no {params.algorithm!r}"
            )
        model = algo.load(str(path), device="cpu")
        scale = _normalizer(params.normalization)
        return lambda obs: model.predict(scale(obs), deterministic=params.deterministic)[0]
    raise InputError(
        "strategy.policy: give callable = 'module:attr' or model = 'path.zip' in "
        "[strategy.policy] (or drive it from leftturn.env)"
    )


def _normalizer(path_text: str) -> Callable[[np.ndarray], np.ndarray]:
    """The observation scaling a ``VecNormalize`` file holds (identity without one)."""
    if not path_text:
        return lambda obs: obs
    path = Path(path_text)
    if not path.is_file():
        raise InputError(f"strategy.policy.normalization: no such file {path_text!r}")
    import pickle

    with path.open("rb") as f:
        stats = pickle.load(f)  # stable-baselines3's VecNormalize, saved by train_ppo.py
    mean = np.asarray(stats.obs_rms.mean, dtype=np.float64)
    std = np.sqrt(np.asarray(stats.obs_rms.var, dtype=np.float64) + stats.epsilon)
    clip = float(stats.clip_obs)
    return lambda obs: np.clip((obs - mean) / std, -clip, clip).astype(np.float32)


class PolicyController:
    """A CAV controller whose every command comes from a policy through the shield.

    ``policy`` None: the caller gives each step's command (:meth:`command`, after
    :meth:`act` has observed); ``act`` then returns the speed it drives now, which the
    caller's command replaces. ``shield`` None: the action goes through as it is, within
    the vehicle's limits.
    """

    def __init__(
        self,
        layout: ObservationLayout,
        envelope: SituationAwareCAV,
        junction: JunctionMap,
        vehicle: VehicleSpec,
        accel_bounds_mps2: tuple[float, float],
        dt_s: float,
        shield: Shield | None = None,
        policy: Callable[[np.ndarray], Any] | None = None,
    ) -> None:
        self.layout = layout
        self.envelope = envelope
        self.junction = junction
        self.vehicle = vehicle
        self.accel_bounds_mps2 = accel_bounds_mps2
        self.dt_s = dt_s
        self.shield = shield
        self.policy = policy
        self.obs: CAVObservation | None = None
        self.vector: np.ndarray | None = None
        """The last observation, encoded (:class:`ObservationLayout`)."""
        self.last_cmd: float | None = None
        self.vetoed = False
        """Did the shield replace the last action?"""

    @property
    def recogniser(self):
        return self.envelope.belief.recogniser

    @property
    def committed(self) -> bool:
        return self.shield is not None and self.shield.committed

    def act(self, obs: CAVObservation) -> float:
        self.obs = obs
        self.envelope.belief.update(obs.ego.t_s, obs.ego.route_pos_m, obs.rear)
        self.vector = self.layout.encode(obs, self.junction, self.envelope, self.committed)
        if self.policy is None:
            return self._now_mps()
        action = np.asarray(self.policy(self.vector), dtype=float).reshape(-1)
        return self.command(float(action[0]))

    def _now_mps(self) -> float:
        # SUMO drives it at the last command (its speed mode takes no liberties); before
        # the first, at what the localiser says.
        if self.last_cmd is not None:
            return self.last_cmd
        assert self.obs is not None
        return self.obs.ego.speed_mps

    def command(self, accel_mps2: float) -> float:
        """The speed for the next step for an acceleration ``accel_mps2`` (clipped to the
        action's bounds), through the shield, m/s."""
        if self.obs is None:
            raise InputError("policy: command() needs an observation first")
        if not math.isfinite(accel_mps2):
            raise InputError(f"action: must be a finite acceleration (got {accel_mps2})")
        lo, hi = self.accel_bounds_mps2
        a = min(max(accel_mps2, lo), hi)
        now = self._now_mps()
        wish = now + a * self.dt_s
        if self.shield is not None:
            cmd, self.vetoed = self.shield.command(self.obs, wish, now)
        else:
            cmd, self.vetoed = within_limits(wish, now, self.vehicle, self.dt_s), False
        self.last_cmd = cmd
        return cmd

    def summary(self) -> dict[str, Any]:
        s = self.shield
        rec = self.envelope.belief.recogniser
        return {
            "shield_vetoes": s.vetoes if s is not None else 0,
            "shield_clips": s.clips if s is not None else 0,
            "shield_entered_to_wait": s.entered_to_wait if s is not None else 0,
            "shield_committed_s": (
                s.committed_s if s is not None and s.committed_s is not None else math.nan
            ),
            "intent_posterior_last": rec.posterior,
        }
