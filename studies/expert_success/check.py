"""
Do Meta-World's scripted experts succeed on the paper's tasks the grid had not used yet (hammer, assembly,
door-open)? Each expert runs 30 episodes of 150 steps from state (no rendering), on the task variations
`record-demos` draws (one per episode seed).

    python studies/expert_success/check.py --out studies/expert_success/result.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sb3_rank2reward.envs.metaworld import make_metaworld_env
from sb3_rank2reward.experts.metaworld import aimed_expert

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--tasks", nargs="+", default=["hammer-v3", "assembly-v3", "door-open-v3"])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    rows = {}
    for task in args.tasks:
        first_success = []
        for seed in range(args.episodes):
            env = make_metaworld_env(task, seed=seed, max_episode_steps=150)
            obs, _ = env.reset(seed=seed)
            expert = aimed_expert(task, env.unwrapped)
            step, done, success_step = 0, False, None
            while not done:
                obs, _reward, terminated, truncated, info = env.step(np.clip(expert.get_action(obs), -1, 1))
                step += 1
                if success_step is None and info["success"]:
                    success_step = step
                done = terminated or truncated
            env.close()
            first_success.append(success_step)
        steps = [s for s in first_success if s is not None]
        rows[task] = {"episodes": args.episodes, "successes": len(steps),
                      "first_success_step": {"min": min(steps, default=None), "median": float(np.median(steps)) if
                                             steps else None, "max": max(steps, default=None)}}
        print(task, rows[task], flush=True)
    args.out.write_text(json.dumps(rows, indent=2))
