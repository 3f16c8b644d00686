"""Train PPO (stable-baselines3) on ``leftturn/LeftTurn-v0`` with the safety shield on.

    make install-rl                       # stable-baselines3 and a CPU torch (the rl extra)
    .venv/bin/python examples/train_ppo.py --steps 300000 --out results/ppo

It writes ``results/ppo/model.zip`` (the policy), ``results/ppo/vecnormalize.pkl`` (the
observation statistics it was trained with) and ``results/ppo/policy.toml``, a scenario
that runs the learned policy as the ``policy`` strategy, so it is swept, stored and
reported like the paper's strategies::

    .venv/bin/leftturn sweep results/ppo/sweep.toml --db results/ppo/eval.sqlite

Training draws its episodes' seeds from 100000-199999 and its volume from 600 / 800 / 1000
veh/h/lane, so an evaluation on other seeds is on traffic it never saw. Each of the
``--workers`` environments runs its own SUMO (a process each).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor, VecNormalize

TRAIN_SEEDS = (100000, 199999)
VOLUMES = (600.0, 800.0, 1000.0)


def make_env(rank: int, network_dir: str):
    def build():
        # "module:id" imports leftturn.env (which registers the id) in the worker.
        return gym.make(
            "leftturn.env:leftturn/LeftTurn-v0",
            volumes_vphpl=VOLUMES,
            seed_range=TRAIN_SEEDS,
            network_dir=network_dir,
        )

    return build


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300_000, help="environment steps in all")
    ap.add_argument("--workers", type=int, default=2, help="environments, one SUMO each")
    ap.add_argument("--seed", type=int, default=0, help="PPO's own seed")
    ap.add_argument("--out", type=Path, default=Path("results/ppo"))
    args = ap.parse_args()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    nets = str((out / "networks").resolve())
    venv = SubprocVecEnv([make_env(i, nets) for i in range(args.workers)])
    venv.seed(args.seed)
    venv = VecNormalize(VecMonitor(venv), norm_obs=True, norm_reward=True, clip_obs=10.0)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=2048,
        batch_size=256,
        gamma=0.999,  # one step is 0.1 s: a long horizon
        learning_rate=3e-4,
        ent_coef=0.0,
        seed=args.seed,
        device="cpu",
        verbose=1,
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    venv.save(str(out / "vecnormalize.pkl"))
    venv.close()
    model_path, norm_path = (out / "model.zip").resolve(), (out / "vecnormalize.pkl").resolve()
    (out / "policy.toml").write_text(
        "# The learned policy as the `policy` strategy (examples/train_ppo.py).\n"
        "[strategy.policy]\n"
        f'model = "{model_path}"\n'
        f'normalization = "{norm_path}"\n'
    )
    (out / "sweep.toml").write_text(
        "# The learned policy against the situation-aware CAV and base #2 on held-out seeds.\n"
        "volumes_vphpl = [600.0, 800.0, 1000.0]\n"
        "seeds = [" + ", ".join(str(s) for s in range(20001, 20101)) + "]\n"
        'strategies = ["policy", "situation-aware", "base2"]\n'
        'followers = ["aggressive"]\n\n'
        "[scenario.strategy.policy]\n"
        f'model = "{model_path}"\n'
        f'normalization = "{norm_path}"\n'
    )
    (out / "training.json").write_text(
        json.dumps({"steps": args.steps, "workers": args.workers, "wall_s": wall}, indent=2)
    )
    print(f"trained {args.steps} steps in {wall:.0f} s on {args.workers} workers -> {out}")


if __name__ == "__main__":
    main()
