"""
Can a Meta-World run be given each episode's goal as an image? A check for goal-conditioned rewards, no RL.

At each reset of the task env, a second ("shadow") env takes the same task variation (Meta-World's
``_last_rand_vec``, frozen), the scripted expert drives it to its first success, and its frame there is the goal
image. The check: the shadow starts where the task env starts, and its goal image equals the frame of the task
env driven by the expert the same number of steps; and what it costs per episode.

    python benchmarks/metaworld_goal_frames.py --task reach-v3 --episodes 10
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.experts.metaworld import expert_policy
from sb3_rank2reward.training.envs import make_task_env

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--task", default="reach-v3")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/metaworld_goal_frames.json"))
    args = parser.parse_args()
    env = make_task_env(args.task, seed=5, render=True, max_episode_steps=150)
    shadow = make_task_env(args.task, seed=99, render=True, max_episode_steps=150)  # its own seed: not shared
    expert = expert_policy(args.task)
    base: Any = env.unwrapped  # Meta-World SawyerXYZEnvs: their attributes are not on gym.Env
    shadow_base: Any = shadow.unwrapped
    episodes = []
    for _episode in range(args.episodes):
        obs = env.reset()[0]
        start = time.perf_counter()
        shadow_base._last_rand_vec = base._last_rand_vec.copy()
        shadow_base._freeze_rand_vec = True
        shadow_obs = shadow.reset()[0]
        same_start = bool(np.array_equal(shadow_obs, obs))
        steps = 0
        info: dict[str, Any] = {"success": 0.0}
        while steps < 150 and not info["success"]:
            shadow_obs, _reward, _terminated, _truncated, info = shadow.step(expert.get_action(shadow_obs))
            steps += 1
        goal_frame = np.asarray(shadow.render())
        seconds = time.perf_counter() - start
        for _step in range(steps):
            obs = env.step(expert.get_action(obs))[0]
        frame = np.asarray(env.render())
        episodes.append({"same_start": same_start, "expert_steps": steps, "success": float(info["success"]),
                         "seconds": seconds,
                         "mean_abs_pixel_difference": float(np.abs(frame.astype(int) - goal_frame.astype(int)).mean())})
    result = {"task": args.task, "episodes": episodes,
              "median_seconds_per_episode": float(np.median([e["seconds"] for e in episodes])),
              "all_same": all(e["same_start"] and e["mean_abs_pixel_difference"] == 0 for e in episodes)}
    print(json.dumps(result, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(result, indent=1) + "\n")
    tmp.replace(args.out)
