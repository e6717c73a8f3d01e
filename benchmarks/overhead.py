"""
Overhead of the learned reward: SAC with Rank2RewardWrapper + DiscriminatorCallback vs. plain SAC on the
environment's reward, side by side in one run (alternating, so drift of the machine hits both), and the speed
of a full relabel of a 1M-transition replay buffer of state vectors.

    python benchmarks/overhead.py --steps 4000 --repeats 2   # writes benchmarks/results/overhead.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback

from sb3_rank2reward import Discriminator, DiscriminatorCallback, LearnedReward, Rank2RewardWrapper, fit_ranker
from sb3_rank2reward.buffers import RankingCache, relabel
from sb3_rank2reward.experts import collect_pendulum_demos


def steps_per_second(env: gym.Env, steps: int, callback: BaseCallback | None = None) -> float:
    model = SAC("MlpPolicy", env, seed=0)  # SB3 defaults: the learner most users run
    start = time.perf_counter()
    model.learn(steps, callback=callback)
    return steps / (time.perf_counter() - start)


def relabel_speed(reward_fn: LearnedReward, n_transitions: int, n_envs: int, cached: bool, repeats: int = 3
                  ) -> float:
    """Best time of a full relabel; ``cached``: with the ranking terms kept beside the buffer, as the callback does."""
    space = gym.make("Pendulum-v1").observation_space
    assert isinstance(space, gym.spaces.Box)
    # SB3 divides buffer_size by n_envs: this buffer holds n_transitions in all
    buffer = ReplayBuffer(n_transitions, space, gym.make("Pendulum-v1").action_space, n_envs=n_envs)
    rng = np.random.default_rng(0)
    buffer.next_observations[:] = rng.uniform(space.low, space.high, buffer.next_observations.shape)
    buffer.full = True
    ranking = RankingCache(buffer) if cached else None
    relabel(buffer, reward_fn, ranking=ranking)  # warm-up (and, cached, the one-off ranking terms)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        relabel(buffer, reward_fn, ranking=ranking)
        best = min(best, time.perf_counter() - start)
    return best


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--steps", type=int, default=4000, help="SAC steps per measurement")
    parser.add_argument("--repeats", type=int, default=2, help="alternating pairs of measurements")
    parser.add_argument("--train-freq", type=int, default=2000, help="k: env steps between D updates (default)")
    parser.add_argument("--relabel-size", type=int, default=1_000_000)
    parser.add_argument("--relabel-only", action="store_true", help="skip the SAC measurement")
    parser.add_argument("--out", default="benchmarks/results/overhead.json", help="result file (JSON)")
    parser.add_argument("--ranker-steps", type=int, default=500, help=argparse.SUPPRESS)  # a smoke run's size
    args = parser.parse_args()
    result: dict = {"command": "python benchmarks/overhead.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k in ("steps", "repeats", "train_freq")),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {torch.get_num_threads()} torch threads",
        "torch": torch.__version__, "load_average_at_start": os.getloadavg()}
    print(f"machine: {platform.machine()}, {torch.get_num_threads()} torch threads, torch {torch.__version__}")

    demos = collect_pendulum_demos(20, seed=1000)
    ranker = fit_ranker(demos["states"], n_steps=args.ranker_steps, progress_bar=False)[0]
    plain, wrapped = [], []
    for _ in range(0 if args.relabel_only else args.repeats):
        plain.append(steps_per_second(gym.make("Pendulum-v1"), args.steps))
        disc = Discriminator.like(ranker)
        callback = DiscriminatorCallback(demos["states"], train_freq=args.train_freq)
        env = Rank2RewardWrapper(gym.make("Pendulum-v1"), ranker, disc)
        wrapped.append(steps_per_second(env, args.steps, callback))
        print(f"  plain {plain[-1]:.1f} steps/s, wrapper + callback {wrapped[-1]:.1f} steps/s "
              f"({callback.n_updates} D updates)")
    if plain:
        ratio = np.mean(wrapped) / np.mean(plain)
        print(f"SAC on Pendulum-v1, {args.steps} steps x {args.repeats}: plain {np.mean(plain):.1f} steps/s, "
              f"with Rank2Reward {np.mean(wrapped):.1f} steps/s, ratio {ratio:.3f} (k = {args.train_freq})")
        result["sac_steps_per_second"] = {"plain": plain, "rank2reward": wrapped, "ratio": float(ratio)}
    result["relabel"] = []

    reward_fn = LearnedReward(ranker, Discriminator.like(ranker))
    for cached in (True, False):
        for n_envs in (1, 4):
            seconds = relabel_speed(reward_fn, args.relabel_size, n_envs, cached)
            what = "ranking terms cached (the callback)" if cached else "both networks evaluated"
            print(f"full relabel of {args.relabel_size:,} state transitions, n_envs={n_envs}, {what}: "
                  f"{seconds:.3f} s, {args.relabel_size / seconds / 1e6:.2f} M transitions/s")
            result["relabel"].append({"transitions": args.relabel_size, "n_envs": n_envs, "ranking_cached": cached,
                                      "best_seconds_of_3": seconds})
    result["load_average_at_end"] = os.getloadavg()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(out)
    print(f"wrote {out}")
