"""
Is the learned reward informative in the RL environment itself? The ranking term `log p_RF(s')` summed over an
episode for the scripted expert, the expert with Gaussian action noise (std 0.5) and a uniformly random policy,
in the environment `sb3-r2r train` builds (live camera frames through the ranker's preprocessing, goal and
object positions drawn at each reset). No RL: it separates "the reward is wrong" from "RL needs more steps".
The results file keeps the rows of tasks not run in this call, so tasks can be checked one call at a time.

    python studies/metaworld_reward_check/metaworld_reward_check.py \
        --tasks reach-v3 drawer-open-v3 push-v3 button-press-v3
"""

from __future__ import annotations

import argparse
import gc
import json
import os
from pathlib import Path

import numpy as np
import torch

from sb3_rank2reward import Ranker
from sb3_rank2reward.experts.metaworld import expert_policy
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.training.envs import make_task_env, wrap_reward
from sb3_rank2reward.video import Recording

POLICIES = ("expert", "noisy expert", "random")

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--tasks", nargs="+", default=["reach-v3", "drawer-open-v3", "push-v3", "button-press-v3"])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--rankers-root", type=Path, default=Path("runs/reward_quality/rankers"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    rows = []
    for task in args.tasks:
        ranker = Ranker.load(args.rankers_root / f"{task}-bce")
        env = wrap_reward(make_task_env(task, seed=123, render=True, recording=Recording(task, "corner2", 84),
                                        max_episode_steps=150), LearnedReward(ranker, None, "ranking_only"))
        expert = expert_policy(task)
        for name in POLICIES:
            returns, successes = [], []
            for episode in range(args.episodes):
                obs, _ = env.reset(seed=500 + episode)  # the same start states for every policy
                total, success, done = 0.0, False, False
                while not done:
                    if name == "random":
                        action = env.action_space.sample()
                    else:
                        action = expert.get_action(obs)
                        if name == "noisy expert":
                            action = np.clip(action + rng.normal(0, 0.5, action.shape), -1, 1)
                    obs, reward, terminated, truncated, info = env.step(action)
                    total += float(reward)
                    success = success or bool(info["success"])
                    done = terminated or truncated
                returns.append(total)
                successes.append(success)
            rows.append({"task": task, "policy": name, "learned_return": returns, "success_any": successes})
            print(f"{task:16s} {name:13s} sum of log p_RF {np.mean(returns):8.1f} ± {np.std(returns):5.1f}   "
                  f"success {np.mean(successes):.1f}", flush=True)
        env.close()
        del env
        gc.collect()  # an old rendering context collected later would blank the next env's frames
    out = Path("studies/metaworld_reward_check/metaworld_reward_check.json")
    kept = [r for r in json.loads(out.read_text()) if r["task"] not in args.tasks] if out.exists() else []
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(kept + rows, indent=2))
    os.replace(tmp, out)
