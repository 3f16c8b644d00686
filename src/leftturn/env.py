"""The left turn as a Gymnasium environment: ``leftturn/LeftTurn-v0``.

::

    import gymnasium, leftturn.env
    env = gymnasium.make("leftturn/LeftTurn-v0", spec="my.toml", strategy_observation="cav")
    obs, info = env.reset(seed=7)          # the traffic of `leftturn run --seed 7`
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The agent drives the left-turning leader: one step is one simulation step
(``simulation.step_length_s``). It sees what the situation-aware CAV sees
(:mod:`leftturn.control.learned`, every entry documented there and in
``docs/env.md``) and answers with a longitudinal acceleration in m/s^2. With
``env.safety_shield`` (default) the CAV's envelope vetoes an entry into the conflict areas
it cannot prove safe; ``info["shield_vetoes"]`` counts the vetoes.

The reward (weights in ``[env]``) charges each second until the leader, and until the
follower, reaches its road, each onset of the follower's abrupt braking, the leader's
squared jerk, and once a safety violation measured from the truth (the episode's own
metrics: bodies, not beliefs). The episode terminates when the leader reaches its target
road; the follower is then simulated to its own (driving the leader on at full
acceleration), and the last reward carries what that adds. It is truncated at the time
limit. ``info["summary"]`` at the end is the episode's summary (``leftturn run --json``).
Without the shield a collision ends the episode at once; the violations the recorded
bodies show (PET, forced yields) are charged at the end.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from leftturn.config import MAX_SEED, ScenarioSpec, load_scenario
from leftturn.control.learned import ObservationLayout, PolicyController, PolicyParams
from leftturn.errors import InputError
from leftturn.experiment.agents import action_bounds_mps2
from leftturn.experiment.episode import Episode, EpisodeResult
from leftturn.registry import followers
from leftturn.scenario.demand import FOLLOWER_ID, LEADER_ID

ENV_ID = "leftturn/LeftTurn-v0"


def external(spec: ScenarioSpec) -> ScenarioSpec:
    """``spec`` with the ``policy`` strategy driven from outside (each command from
    :meth:`LeftTurnEnv.step`)."""
    params = PolicyParams(external=True).model_dump(mode="json")
    return spec.model_copy(update={"strategy": {**spec.strategy, "policy": params}})


class LeftTurnEnv(gym.Env):
    """The left-turning CAV's longitudinal control, with the aggressive follower behind.

    Parameters
    ----------
    spec
        The scenario (a :class:`ScenarioSpec`, a TOML path, or None for Table I's).
    strategy_observation
        What the agent sees: ``"cav"``, the CAV's sensors and V2I.
    follower
        The follower's model (a registered name, as ``leftturn run --follower``).
    safety_shield
        Overrides ``env.safety_shield``.
    volume_vphpl
        Overrides the opposing volume (``reset(options={"volume_vphpl": ...})`` too).
    backend
        ``libsumo`` (one environment per process) or ``traci``.
    network_dir
        A folder where built networks and warm-ups are cached between episodes.
    volumes_vphpl
        Each reset without a ``volume_vphpl`` option draws one of these (from the
        environment's generator; training over volumes).
    seed_range
        ``(first, last)``: a reset without a seed draws the episode's seed from these
        (training on seeds kept apart from the ones it is evaluated on); default all.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        spec: ScenarioSpec | str | Path | None = None,
        strategy_observation: str = "cav",
        follower: str = "aggressive",
        safety_shield: bool | None = None,
        volume_vphpl: float | None = None,
        backend: str = "libsumo",
        network_dir: str | Path | None = None,
        volumes_vphpl: tuple[float, ...] | None = None,
        seed_range: tuple[int, int] | None = None,
    ) -> None:
        if strategy_observation != "cav":
            raise InputError(f"strategy_observation: allowed: cav (got {strategy_observation!r})")
        followers.check(follower, "follower")
        if backend not in ("libsumo", "traci"):
            raise InputError(f"backend: allowed: libsumo, traci (got {backend!r})")
        base = spec if isinstance(spec, ScenarioSpec) else load_scenario(spec)
        if safety_shield is not None:
            base = base.model_copy(
                update={"env": base.env.model_copy(update={"safety_shield": bool(safety_shield)})}
            )
        if volume_vphpl is not None:
            base = base.with_volume(volume_vphpl)
        self.scenario = external(base)
        self.volumes_vphpl = tuple(float(v) for v in volumes_vphpl) if volumes_vphpl else ()
        lo_seed, hi_seed = seed_range if seed_range is not None else (0, MAX_SEED)
        if not 0 <= lo_seed <= hi_seed <= MAX_SEED:
            raise InputError(
                f"seed_range: must be 0 <= first <= last <= {MAX_SEED} (got {seed_range})"
            )
        self.seed_range = (int(lo_seed), int(hi_seed))
        self.follower = follower
        self.backend = backend
        self.network_dir = Path(network_dir) if network_dir is not None else None
        env = self.scenario.env
        lo, hi = action_bounds_mps2(self.scenario)
        self.action_space = gym.spaces.Box(
            np.float32(lo), np.float32(hi), shape=(1,), dtype=np.float32
        )
        # The layout's shape (the junction's lane count is checked when an episode builds
        # its controller: ObservationLayout.of).
        self.layout = ObservationLayout(env.max_opposing_lanes, env.nearest_per_lane, env.horizon_s)
        low, high = self.layout.bounds()
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self._episode: Episode | None = None
        self._controller: PolicyController | None = None
        self._last_accel: float | None = None
        self._fol_braking = False
        self.episode_seed: int | None = None
        self.result: EpisodeResult | None = None
        self._spec_now = self.scenario
        self._t = math.nan

    # -- gymnasium ------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        lo_seed, hi_seed = self.seed_range
        episode_seed = (
            seed if seed is not None else int(self.np_random.integers(lo_seed, hi_seed + 1))
        )
        if not 0 <= episode_seed <= MAX_SEED:
            raise InputError(f"seed: must be in 0..{MAX_SEED} (got {episode_seed})")
        spec = self.scenario
        if options and "volume_vphpl" in options:
            spec = spec.with_volume(float(options["volume_vphpl"]))
        elif self.volumes_vphpl:
            pick = int(self.np_random.integers(len(self.volumes_vphpl)))
            spec = spec.with_volume(self.volumes_vphpl[pick])
        self._close_episode()
        self.episode_seed = episode_seed
        self.result = None
        self._episode = Episode(
            spec, "policy", self.follower, self.backend, network_dir=self.network_dir
        )
        ep = self._episode
        ep.reset(episode_seed)
        self._last_accel, self._fol_braking = None, False
        self._spec_now = spec
        self._t = math.nan
        # On until the leader is its agent's: the observation is its first.
        while not ep.controls(LEADER_ID):
            self._t = ep.step().t_s
            if ep.done:
                raise InputError(
                    f"episode {episode_seed}: the leader never came under control before the "
                    "time limit"
                )
        leader = ep.roles[0].agent
        self._controller = leader.controller  # type: ignore[union-attr]
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        ep, ctl = self._episode, self._controller
        if ep is None or ctl is None or ep.done:
            raise InputError("step(): call reset() first (and again after the episode ends)")
        a = float(np.asarray(action, dtype=float).reshape(-1)[0])
        if ep.controls(LEADER_ID):
            ep.command(LEADER_ID, ctl.command(a))
        spec = self._spec_now
        dt = spec.simulation.step_length_s
        lead_before, fol_before = ep.reached(LEADER_ID), ep.reached(FOLLOWER_ID)
        info_step = ep.step()
        self._t = info_step.t_s
        reward = self._step_reward(dt, lead_before, fol_before)
        w = spec.env
        hit = bool(ep.collisions) and not spec.env.safety_shield
        terminated = ep.reached(LEADER_ID) or hit
        truncated = info_step.done and not terminated
        info: dict[str, Any] = {}
        if terminated or truncated or info_step.done:
            if terminated and not hit:
                reward += self._finish(dt)
            result = self._close_episode()
            summary = result.summary if result is not None else {}
            if hit or (summary and not summary.get("safety_ok", True)):
                reward -= w.violation  # once, measured from the truth
            info = self._info()
            info["summary"] = summary
        else:
            info = self._info()
        return self._observation(), float(reward), bool(terminated), bool(truncated), info

    def close(self) -> None:
        self._close_episode()

    # -- the parts ------------------------------------------------------------------------
    def _observation(self) -> np.ndarray:
        ctl = self._controller
        if ctl is None or ctl.vector is None:
            return np.zeros(self.layout.size, dtype=np.float32)
        return ctl.vector.copy()

    def _info(self) -> dict[str, Any]:
        ctl = self._controller
        shield = ctl.shield if ctl is not None else None
        return {
            "t_s": self._t,
            "episode_seed": self.episode_seed,
            "shield_vetoed": bool(ctl.vetoed) if ctl is not None else False,
            "shield_vetoes": shield.vetoes if shield is not None else 0,
            "committed": bool(ctl.committed) if ctl is not None else False,
        }

    def _step_reward(self, dt: float, lead_done: bool, fol_done: bool) -> float:
        """This step's reward from the truth (a step's time is charged to a vehicle not at
        its road before it)."""
        ep = self._episode
        assert ep is not None
        spec = self._spec_now
        w = spec.env
        r = 0.0
        if not lead_done:
            r -= w.leader_time_per_s * dt
        if not fol_done:
            r -= w.follower_time_per_s * dt
        states = ep.states
        lead = states.get(LEADER_ID)
        if lead is not None:
            if self._last_accel is not None:
                jerk = (lead.accel_mps2 - self._last_accel) / dt
                r -= w.jerk_per_m2ps5 * jerk * jerk * dt
            self._last_accel = lead.accel_mps2
        r -= w.abrupt_brake * self._follower_brake_onset(states.get(FOLLOWER_ID))
        return r

    def _follower_brake_onset(self, fol: Any) -> int:
        m = self._spec_now.metrics
        braking = (
            fol is not None
            and fol.accel_mps2 <= -m.abrupt_decel_mps2
            and fol.speed_mps >= m.abrupt_min_speed_mps
        )
        onset = braking and not self._fol_braking
        self._fol_braking = bool(braking)
        return int(onset)

    def _finish(self, dt: float) -> float:
        """Simulate the follower to its road once the leader is at its own (the leader on
        at full acceleration, through the shield); the reward that adds."""
        ep, ctl = self._episode, self._controller
        assert ep is not None and ctl is not None
        hi = self.action_space.high[0]
        r = 0.0
        while not ep.done:
            if ep.controls(LEADER_ID):
                ep.command(LEADER_ID, ctl.command(float(hi)))
            fol_before = ep.reached(FOLLOWER_ID)
            ep.step()
            r += self._step_reward(dt, True, fol_before)
            if ep.collisions and not self._spec_now.env.safety_shield:
                break
        return r

    def _close_episode(self) -> EpisodeResult | None:
        ep = self._episode
        if ep is None:
            return self.result
        self._episode = None
        self.result = ep.close()
        return self.result


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="leftturn.env:LeftTurnEnv")
