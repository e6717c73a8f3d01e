"""
Where do the trained policies end? For runs of `sb3-r2r train` on reach-v3: the hand's final position in 20
deterministic episodes from new goals, against the goal of each episode. A policy that reaches for its goal
has final positions that follow the goals (a high correlation, a small distance); one that has learned to
reach out to the same place every time has final positions that stay put whatever the goal (the distance is
then close to that of a fixed point: the mean final position, scored against every goal).

    python studies/metaworld_policy_ends/metaworld_policy_ends.py RUN [RUN ...]   # writes metaworld_policy_ends.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC

from sb3_rank2reward.envs.metaworld import make_metaworld_env

GOAL_SEED = 20_000  # start states used by neither training nor the runs' own evaluations


def policy_ends(run: Path, episodes: int) -> dict:
    """Final hand positions and goals of ``episodes`` deterministic episodes of the run's final policy."""
    config = json.loads((run / "config.json").read_text())
    model = SAC.load(run / "final" / "model.zip", device="cpu")
    env = make_metaworld_env(config["env"], seed=GOAL_SEED, max_episode_steps=150)
    hands, goals, successes = [], [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=GOAL_SEED + episode)
        done, success = False, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            success = success or bool(info["success"])
            done = terminated or truncated
        base: Any = env.unwrapped  # a Meta-World SawyerXYZEnv: its attributes are not on gym.Env
        hands.append(np.array(base.tcp_center))
        goals.append(np.array(base._target_pos))
        successes.append(success)
    env.close()
    hand, goal = np.stack(hands), np.stack(goals)
    distance = np.linalg.norm(hand - goal, axis=1)
    fixed_point = np.linalg.norm(hand.mean(0) - goal, axis=1)  # one place for every goal
    return {"run": str(run), "cell": f"{run.parent.name}/{run.name}", "method": config["method"],
            "alpha": config.get("alpha"), "disc_mixup": config.get("disc_mixup"), "seed": config["seed"],
            "steps": config["steps"], "episodes": episodes, "success_any": float(np.mean(successes)),
            "final_distance_m": float(distance.mean()), "fixed_point_distance_m": float(fixed_point.mean()),
            "goal_spread_m": float(np.linalg.norm(goal - goal.mean(0), axis=1).mean()),
            "hand_spread_m": float(np.linalg.norm(hand - hand.mean(0), axis=1).mean()),
            # does the final x (y) follow the goal's x (y)?
            "correlation_x": float(np.corrcoef(hand[:, 0], goal[:, 0])[0, 1]),
            "correlation_y": float(np.corrcoef(hand[:, 1], goal[:, 1])[0, 1])}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("runs", type=Path, nargs="+", help="run folders of `sb3-r2r train` (with final/model.zip)")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path("studies/metaworld_policy_ends/metaworld_policy_ends.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = [policy_ends(run, args.episodes) for run in args.runs]
    for row in rows:
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items() if k != "run"}))
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(rows, indent=1) + "\n")
    tmp.replace(args.out)
