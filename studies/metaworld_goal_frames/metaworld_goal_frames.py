"""
A goal image per Meta-World episode, as `train` makes them for goal-conditioned rewards: checked and timed, no RL.

At each reset of the task env, `ExpertGoalFrames` gives a second ("shadow") env the episode's task variation
(Meta-World's ``_last_rand_vec``, frozen), and the scripted expert drives it to the end of its video: 10 steps
after its first success (the ranker's videos), or to the 150-step horizon (D's videos of `record-demos
--horizon`). The check: the shadow starts where the task env starts, and its goal image equals the frame of the
task env driven by the expert the same number of steps; and the milliseconds per episode.

    python studies/metaworld_goal_frames/metaworld_goal_frames.py --task reach-v3 --episodes 10
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.envs.metaworld import DEFAULT_EPISODE_STEPS
from sb3_rank2reward.experts.metaworld import ExpertGoalFrames, expert_policy
from sb3_rank2reward.training.envs import make_task_env

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--task", default="reach-v3")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("studies/metaworld_goal_frames/metaworld_goal_frames.json"))
    args = parser.parse_args()
    env = make_task_env(args.task, seed=5, render=True, max_episode_steps=300)
    expert = expert_policy(args.task)
    # both made before either renders: an env collected while another renders blanks its frames
    shadows = {horizon: ExpertGoalFrames(args.task, horizon=horizon) for horizon in (0, DEFAULT_EPISODE_STEPS)}
    result: dict[str, Any] = {"task": args.task}
    for horizon, goals in shadows.items():
        episodes = []
        for _episode in range(args.episodes):
            obs = env.reset()[0]
            start = time.perf_counter()
            goal_frame = goals(env)
            seconds = time.perf_counter() - start
            assert goals.last_success_step is not None
            steps = max(goals.last_success_step + 10, horizon)
            # the same frame after as many expert steps from the task env's own start: the same start and variation
            for _step in range(steps):
                obs = env.step(expert.get_action(obs))[0]
            difference = np.abs(np.asarray(env.render()).astype(int) - goal_frame.astype(int)).mean()
            episodes.append({"expert_steps": steps, "success_step": goals.last_success_step, "seconds": seconds,
                             "mean_abs_pixel_difference": float(difference)})
        result[f"horizon{horizon}"] = {
            "episodes": episodes,
            "median_ms_per_episode": 1000 * float(np.median([e["seconds"] for e in episodes])),
            "ms_per_step_of_a_150_step_episode": 1000 * float(np.median([e["seconds"] for e in episodes])) / 150,
            "all_equal": all(e["mean_abs_pixel_difference"] == 0 for e in episodes)}
    print(json.dumps({k: v if k == "task" else {n: x for n, x in v.items() if n != "episodes"}
                      for k, v in result.items()}, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(result, indent=1) + "\n")
    tmp.replace(args.out)
