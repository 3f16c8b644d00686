"""leftturn.env: the Gymnasium environment, the shield and the policy strategy.

The shield's mechanism is pinned on pure logic (a hand-made junction and an envelope that
proves or refuses); the environment itself runs real SUMO on the Table I network."""

from __future__ import annotations

import math
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.conftest import cli, hand_built_junction

from leftturn.config import ScenarioSpec
from leftturn.control.learned import ObservationLayout, PolicyParams, Shield, load_policy
from leftturn.control.situation_aware import CAVObservation
from leftturn.errors import InputError
from leftturn.sensing.sensors import EgoReading, FrontReading

# -- the shield, on pure logic -------------------------------------------------------------


class Envelope:
    """An envelope that proves every entry (or none), recording what it was asked."""

    def __init__(self, proves: bool) -> None:
        self.proves = proves
        self.asked: list[tuple[dict, object]] = []
        self.own_buffers_m = (1.8, 0.6)
        self.clear_m = 20.0
        self.hold_m = 4.0

    def surely_past(self, to_stop_line_m: float) -> bool:
        return to_stop_line_m < 0.0

    def proves_entry(self, obs, offsets, crossing) -> bool:
        self.asked.append((offsets, crossing))
        return self.proves


def _obs(t: float, pos: float, v: float) -> CAVObservation:
    return CAVObservation(
        EgoReading(t, pos, 0.0, 0.0, v, 0.0), None, FrontReading(t, ()), None, 0.1
    )


def _shield(proves: bool) -> tuple[Shield, object]:
    spec = ScenarioSpec()
    junction = hand_built_junction()
    return Shield(Envelope(proves), junction, spec.vehicle, spec.cav, spec.env, 0.1), junction


@settings(max_examples=60, deadline=None)
@given(
    start_m=st.floats(40.0, 300.0),
    v0=st.floats(0.0, 13.0),
    wishes=st.lists(st.floats(-3.0, 6.0), min_size=50, max_size=400),
)
def test_a_refusing_envelope_never_lets_it_over_the_stop_line(start_m, v0, wishes):
    """Whatever the policy wishes, a vehicle that starts able to stop comfortably stays
    short of its stop line while no entry is proven, and never brakes harder than the
    emergency deceleration."""
    shield, junction = _shield(proves=False)
    spec = ScenarioSpec()
    b = spec.vehicle.comfort_decel_mps2
    d = start_m
    v = min(v0, math.sqrt(2.0 * b * max(d - 1.0, 0.0)))
    t = 0.0
    for dv in wishes:
        obs = _obs(t, junction.stop_line_route_m - d, v)
        cmd, _ = shield.command(obs, v + dv * 0.1, v)
        assert cmd >= 0.0
        assert cmd >= v - spec.vehicle.emergency_decel_mps2 * 0.1 - 1e-9
        assert cmd <= v + spec.vehicle.max_accel_mps2 * 0.1 + 1e-9
        d -= cmd * 0.1
        v, t = cmd, t + 0.1
        assert d >= spec.cav.stop_margin_m - 1e-6
    assert not shield.committed


@settings(max_examples=40, deadline=None)
@given(wishes=st.lists(st.floats(-3.0, 6.0), min_size=50, max_size=300))
def test_at_the_end_of_a_green_it_may_wait_inside_but_never_enter_an_area_unproven(wishes):
    """Standing at its line on a permissive green that ends with the opposing one, the
    shield lets the vehicle into the junction (as the CAV enters to wait), never further
    than its hold point short of the first area while nothing is proven."""
    from leftturn.state import LinkSignal

    shield, junction = _shield(proves=False)
    ends = LinkSignal("g", 6.0, "y", foes=(LinkSignal("G", 6.0, "y"),))
    d, v, t = 0.3, 0.0, 0.0
    for dv in wishes:
        obs = CAVObservation(
            EgoReading(t, junction.stop_line_route_m - d, 0.0, 0.0, v, 0.0),
            None,
            FrontReading(t, ()),
            None,
            0.1,
            ends,
        )
        cmd, _ = shield.command(obs, v + dv * 0.1, v)
        d -= cmd * 0.1
        v, t = cmd, t + 0.1
        assert -d <= shield.envelope.hold_m + 1e-6
    assert shield.inside and shield.entered_to_wait == 1 and not shield.committed


def test_an_action_it_can_still_stop_after_goes_through_and_a_refused_entry_is_vetoed():
    shield, junction = _shield(proves=False)
    far = _obs(0.0, junction.stop_line_route_m - 200.0, 10.0)
    assert shield.command(far, 10.2, 10.0) == (10.2, False)
    near = _obs(0.0, junction.stop_line_route_m - 20.0, 10.0)  # 33 m to stop at 1.5 m/s^2
    cmd, vetoed = shield.command(near, 10.2, 10.0)
    assert vetoed and shield.vetoes == 1
    assert cmd < 10.0  # the stop profile brakes
    assert shield.envelope.asked  # it asked for the proof first


@settings(max_examples=40, deadline=None)
@given(v0=st.floats(0.0, 13.0), wishes=st.lists(st.floats(-3.0, 6.0), min_size=300, max_size=300))
def test_once_committed_it_stays_inside_the_band_its_proof_covered(v0, wishes):
    """The proof covers every way between the band's slowest and fastest speeds; a
    committed vehicle's commands stay inside it, whatever the policy wishes, so it enters
    no area earlier and leaves none later than the offsets it proved."""
    shield, junction = _shield(proves=True)
    d = 0.3  # standing (or rolling) at the line: any motion needs the proof
    obs = _obs(0.0, junction.stop_line_route_m - d, v0)
    slow, fast = shield.band(d, v0)
    assert np.all(slow <= fast + 1e-12)
    cmd, vetoed = shield.command(obs, v0 + 0.26, v0)
    assert not vetoed and shield.committed
    offsets, crossing = shield.envelope.asked[-1]
    v, pos, k = cmd, junction.stop_line_route_m - d + cmd * 0.1, 0
    assert slow[0] - 1e-9 <= cmd <= fast[0] + 1e-9
    past_fast = np.cumsum(fast) * 0.1 - d
    past_slow = np.cumsum(slow) * 0.1 - d
    for dv in wishes:
        if not shield.committed:
            break
        k += 1
        cmd, _ = shield.command(_obs(k * 0.1, pos, v), v + dv * 0.1, v)
        assert slow[k] - 1e-9 <= cmd <= fast[k] + 1e-9
        pos += cmd * 0.1
        v = cmd
        past = pos - junction.stop_line_route_m
        assert past_slow[k] - 1e-6 <= past <= past_fast[k] + 1e-6
    # The proof's offsets: entry no later than the fastest way's, exit no earlier than
    # the slowest's, for every area.
    b_in, b_out = shield.envelope.own_buffers_m
    for c in junction.conflicts:
        iv = offsets[c.opposing_lane]
        reach_in = np.searchsorted(past_fast, c.leader_in_m - b_in)
        reach_out = np.searchsorted(past_slow, c.leader_out_m + b_out + junction.vehicle_length_m)
        assert iv.start_s <= (reach_in + 1) * 0.1 + 1e-9
        assert iv.end_s >= (reach_out + 1) * 0.1 - 1e-9
    assert crossing.start_s <= crossing.end_s


def test_the_observation_layout_names_every_entry_and_bounds_times_by_the_horizon():
    layout = ObservationLayout(lanes=3, per_lane=2, horizon_s=30.0)
    names = layout.names()
    assert len(names) == layout.size == len(set(names))
    low, high = layout.bounds()
    assert low.shape == high.shape == (layout.size,)
    assert np.all(low < high)
    assert all(high[i] <= 30.0 for i, n in enumerate(names) if n.endswith("_s"))


def test_a_junction_with_more_lanes_than_the_layout_is_refused(spec):
    env = spec.env.model_copy(update={"max_opposing_lanes": 1})
    with pytest.raises(InputError, match="env.max_opposing_lanes"):
        ObservationLayout.of(env, hand_built_junction())


def test_policy_parameters_name_what_is_wrong(tmp_path):
    with pytest.raises(InputError, match="give callable"):
        load_policy(PolicyParams())
    with pytest.raises(InputError, match="module:attr"):
        load_policy(PolicyParams(callable="nocolon"))
    with pytest.raises(InputError, match="cannot load"):
        load_policy(PolicyParams(callable="no_such_module_xyz:f"))
    with pytest.raises(InputError, match="no such file"):
        load_policy(PolicyParams(model=str(tmp_path / "missing.zip")))


# -- the environment on SUMO ---------------------------------------------------------------

gym = pytest.importorskip("gymnasium")


def _env(**kw):
    import leftturn.env  # noqa: F401  (registers leftturn/LeftTurn-v0)

    return gym.make("leftturn/LeftTurn-v0", **kw).unwrapped


def _rollout(env, seed: int, actions=None, volume=None):
    opts = {"volume_vphpl": volume} if volume is not None else None
    obs, info = env.reset(seed=seed, options=opts)
    rng = np.random.default_rng(seed)
    seen, rewards = [obs], []
    while True:
        a = actions(obs) if actions is not None else rng.uniform(-1.5, 2.6, size=1)
        obs, r, term, trunc, info = env.step(np.asarray(a, dtype=np.float32))
        seen.append(obs)
        rewards.append(r)
        if term or trunc:
            return np.array(seen), np.array(rewards), info, term, trunc


@pytest.mark.sumo
def test_check_env_passes(network_dir):
    from gymnasium.utils.env_checker import check_env

    env = _env(network_dir=network_dir)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.sumo
def test_same_seed_and_actions_give_the_same_observations_and_rewards(network_dir):
    env = _env(network_dir=network_dir, volume_vphpl=1000)
    try:
        a = _rollout(env, 31)
        b = _rollout(env, 31)
        c = _rollout(env, 32)
    finally:
        env.close()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert a[2]["summary"]["leader_travel_time_s"] == b[2]["summary"]["leader_travel_time_s"]
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])


@pytest.mark.sumo
def test_the_env_is_the_policy_strategy_step_for_step(tmp_path, monkeypatch, network_dir):
    """The same policy run as ``--strategy policy`` and stepped through the environment
    drives the same episode, bit for bit; and the env's reset(seed) has the traffic of
    ``run --seed``."""
    from leftturn.experiment.episode import run_episode

    (tmp_path / "toy_policy.py").write_text(
        textwrap.dedent(
            """
            def act(obs):
                # Up to 9 m/s, then hold; the shield decides where it may enter.
                return [1.0 if obs[1] < 9.0 else 0.0]
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("toy_policy", None)
    import toy_policy

    spec = ScenarioSpec.model_validate(
        {"strategy": {"policy": {"callable": "toy_policy:act"}}}
    ).with_volume(800)
    ran = run_episode(spec, "policy", "aggressive", 12, network_dir=network_dir)
    env = _env(spec=spec.model_copy(update={"strategy": {}}), network_dir=network_dir)
    try:
        _, _, info, term, _ = _rollout(env, 12, actions=toy_policy.act)
        stepped = env.result
    finally:
        env.close()
    assert term and stepped is not None
    assert ran.summary["completed"] and ran.summary["safety_ok"]
    # Up to the leader's arrival at its road: past it the env drives it on at full
    # acceleration (to finish the follower's part), the policy at its own.
    t_end = info["t_s"]

    def leader(r):
        traj = r.trajectories
        return traj[(traj["vid"] == "leader") & (traj["time_s"] <= t_end)].reset_index(drop=True)

    assert len(leader(ran)) > 100
    assert leader(ran).equals(leader(stepped))
    assert info["summary"]["leader_travel_time_s"] == ran.summary["leader_travel_time_s"]
    cav = run_episode(spec, "situation-aware", "aggressive", 12, network_dir=network_dir)
    first_seen = lambda r: r.opposing.groupby("vid")["time_s"].min()  # noqa: E731
    common = first_seen(cav).index.intersection(first_seen(stepped).index)
    assert len(common) > 10
    assert first_seen(cav)[common].equals(first_seen(stepped)[common])


@pytest.mark.sumo
def test_a_random_policy_behind_the_shield_keeps_every_invariant(network_dir):
    """4 seeds x 1000 veh/h/lane here (the slow suite has more): no collision, no forced
    yield, PET at or above the margin, by the recorded bodies."""
    env = _env(network_dir=network_dir, volume_vphpl=1000)
    try:
        for seed in (41, 42, 43, 44):
            *_, info, term, trunc = _rollout(env, seed)
            s = info["summary"]
            assert s["safety_ok"], s["safety_violation"]
            assert s["collisions"] == 0 and s["opposing_forced_yields"] == 0
            assert s["leader_min_pet_s"] >= ScenarioSpec().safety.pet_margin_s
            assert term or trunc
    finally:
        env.close()


@pytest.mark.sumo
def test_without_the_shield_a_violation_costs_the_penalty(network_dir):
    """Full throttle, no shield: some of these episodes break the envelope by the bodies,
    and each that does ends on the violation's penalty."""
    env = _env(network_dir=network_dir, volume_vphpl=1000, safety_shield=False)
    penalty = ScenarioSpec().env.violation
    broken = 0
    try:
        for seed in (51, 52, 53, 54, 55, 56):
            _, rewards, info, term, _ = _rollout(env, seed, actions=lambda o: [2.6])
            s = info["summary"]
            if not s["safety_ok"]:
                broken += 1
                assert rewards[-1] <= -penalty
            else:
                assert rewards[-1] > -penalty
    finally:
        env.close()
    assert broken >= 1


@pytest.mark.sumo
def test_vector_envs_run_one_sumo_per_worker(network_dir):
    import leftturn.env  # noqa: F401

    envs = gym.vector.AsyncVectorEnv(
        # "module:id" imports leftturn.env in each spawned worker (it registers the id).
        [lambda: gym.make("leftturn.env:leftturn/LeftTurn-v0", network_dir=str(network_dir))] * 2,
        context="spawn",
    )
    try:
        obs, infos = envs.reset(seed=[61, 62])
        assert obs.shape == (2, envs.single_observation_space.shape[0])
        assert list(infos["episode_seed"]) == [61, 62]  # two seeds, two SUMOs
        for _ in range(30):
            obs, reward, term, trunc, infos = envs.step(np.full((2, 1), 1.0, dtype=np.float32))
        assert np.all(np.isfinite(reward)) and np.all(reward < 0.0)
        assert np.all(infos["t_s"] == infos["t_s"][0])  # in step with each other
    finally:
        envs.close()


@pytest.mark.sumo
def test_the_policy_strategy_without_a_policy_is_one_line_exit_2():
    r = cli("run", "--strategy", "policy", "--seed", "1")
    assert r.returncode == 2
    assert "strategy.policy" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.sumo
@pytest.mark.slow
def test_a_random_policy_behind_the_shield_over_200_seeded_episodes(network_dir):
    """200 held-out seeds (9001-9200), 600 / 800 / 1000 veh/h/lane in turn, a uniform
    random acceleration every step, perfect sensors: 0 collisions, 0 forced yields, PET
    >= margin and no red entry, by the recorded bodies."""
    env = _env(network_dir=network_dir)
    margin = ScenarioSpec().safety.pet_margin_s
    bad = []
    try:
        for i in range(200):
            seed = 9001 + i
            *_, info, _, _ = _rollout(env, seed, volume=(600.0, 800.0, 1000.0)[i % 3])
            s = info["summary"]
            if not (
                s["safety_ok"]
                and s["collisions"] == 0
                and s["opposing_forced_yields"] == 0
                and s["leader_min_pet_s"] >= margin
                and s["leader_red_entries"] == 0
            ):
                bad.append((seed, s["safety_violation"], s["collisions"]))
    finally:
        env.close()
    assert not bad
