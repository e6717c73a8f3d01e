"""
What does an evaluation of a camera-reward run cost, and how much of it is the learned reward? One evaluation of
`train`'s (10 episodes of 150 steps, deterministic policy) on button-press-v3 with rank2reward on the ranker's
trunk and SBX's SAC, timed with the learned reward computed in every episode (`train`'s default) and in the first
only (`--eval-reward-episodes 1`), the two alternated over rounds in one process. The policy is a new one: an
evaluation's cost is its renders, rewards, env steps and the policy's forward passes, whatever the policy knows.

    python studies/eval_cost/eval_cost.py --ranker ~/sb3-r2r-runs/rankers/button-press-v3-bce \\
        --expert ~/sb3-r2r-runs/videos/button-press-v3-horizon/train --out studies/eval_cost/result.json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("NPROC", "1")

import numpy as np
import torch

from sb3_rank2reward.training import TrainConfig
from sb3_rank2reward.training.policy_eval import evaluate_policy_success
from sb3_rank2reward.training.run import EVAL_SEED, TrainingRun

SETTINGS = {"every episode (default)": None, "first episode only": 1}

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--ranker", type=Path, required=True, help="a button-press-v3 ranker of camera frames")
    parser.add_argument("--expert", type=Path, required=True, help="D's expert videos")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    load_before = os.getloadavg()[0]
    seconds: dict[str, list[float]] = {name: [] for name in SETTINGS}
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as out:
        run = TrainingRun(TrainConfig(env="button-press-v3", out=out, ranker=str(args.ranker),
                                      expert=str(args.expert), algo="sbx-sac", verbose=0))
        try:
            evaluate_policy_success(run.model.predict, run.eval_env, 1, seed=EVAL_SEED)  # JIT compile, first render
            for _ in range(args.rounds):
                for name, reward_episodes in SETTINGS.items():
                    start = time.perf_counter()
                    results[name] = evaluate_policy_success(run.model.predict, run.eval_env, 10, seed=EVAL_SEED,
                                                            reward_episodes=reward_episodes)
                    seconds[name].append(time.perf_counter() - start)
                    print(name, f"{seconds[name][-1]:.1f} s", flush=True)
        finally:
            run.close()
    default, first = (float(np.median(seconds[name])) for name in SETTINGS)
    same = all(results[name][key] == results["every episode (default)"][key]
               for name in SETTINGS for key in ("success_any", "success_final", "true_return"))
    summary = {"task": "button-press-v3", "episodes": 10, "episode_steps": 150, "rounds": args.rounds,
               "load_average_before": load_before, "load_average_after": os.getloadavg()[0],
               "seconds": seconds, "median_seconds": {"every episode (default)": default, "first episode only": first},
               "saved_share_of_an_evaluation": 1 - first / default,
               "same_success_and_true_return": same,
               "ms_per_step": {name: 1000 * float(np.median(s)) / 1500 for name, s in seconds.items()}}
    print(json.dumps(summary, indent=1))
    args.out.write_text(json.dumps(summary, indent=1))
