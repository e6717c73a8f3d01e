"""
Does a goal-conditioned reward point the policy at its goal, on the states the policy visits? For finished
reach-v3 runs of `sb3-r2r train` with a goal image per episode: the run's final policy acts (deterministic, and
with Gaussian action noise to visit more states) from new goals, and each step's reward terms, from the run's
ranker and final D with the episode's goal image, are set against minus the hand's distance to the goal.
Spearman's rank correlation over all steps ("pooled") and within each episode (mean): near 1, the reward
rises as the hand nears its goal; near 0, it does not tell the policy where the goal is.

    python benchmarks/metaworld_goal_reward_on_policy.py RUN [RUN ...]   # writes benchmarks/results/...json
"""

from __future__ import annotations

import argparse
import gc
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC

from sb3_rank2reward import Discriminator, Ranker
from sb3_rank2reward.data import read_ranker_expert
from sb3_rank2reward.metrics import spearman
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.training.config import TrainConfig
from sb3_rank2reward.training.envs import expert_goal_images, make_task_env, wrap_reward
from sb3_rank2reward.training.run import goal_horizon
from sb3_rank2reward.video import Recording
from sb3_rank2reward.wrappers import DISC_KEY, RANKING_KEY

GOAL_SEED = 20_000  # start states used by neither training nor the runs' own evaluations


def reward_on_policy(run: Path, episodes: int, noise: float) -> dict:
    """Reward terms and hand-goal distances along ``episodes`` episodes of the run's final policy."""
    config = TrainConfig(**json.loads((run / "config.json").read_text()))
    assert config.ranker is not None
    ranker = Ranker.load(config.ranker)
    disc = Discriminator.load(run / "final" / "disc")
    reward = LearnedReward(ranker, disc, method=config.method, alpha=config.alpha)
    expert, _ = read_ranker_expert(config.ranker, ranker, config.expert)
    recording = Recording.load(config.ranker)  # the videos' camera and frame size, as the run rendered
    env = wrap_reward(make_task_env(config.env, seed=GOAL_SEED, render=True, recording=recording,
                                    max_episode_steps=150), reward,
                      goal_fn=expert_goal_images(config.env, reward, recording, goal_horizon(expert, 150)))
    model = SAC.load(run / "final" / "model.zip", device="cpu")
    rng = np.random.default_rng(0)
    rows: dict[str, list[list[float]]] = {"ranking": [], "disc": [], "minus_distance": []}
    for episode in range(episodes):
        obs, _ = env.reset(seed=GOAL_SEED + episode)
        base: Any = env.unwrapped  # a Meta-World SawyerXYZEnv: its attributes are not on gym.Env
        ranking, disc_terms, minus_distance = [], [], []
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            action = np.clip(action + rng.normal(0, noise, action.shape), -1, 1) if noise else action
            obs, _, terminated, truncated, info = env.step(action)
            ranking.append(info[RANKING_KEY])
            disc_terms.append(info[DISC_KEY])
            minus_distance.append(-float(np.linalg.norm(base.tcp_center - base._target_pos)))
            done = terminated or truncated
        for name, values in (("ranking", ranking), ("disc", disc_terms), ("minus_distance", minus_distance)):
            rows[name].append(values)
    env.close()
    del env
    gc.collect()
    pooled = {name: np.concatenate(values) for name, values in rows.items()}
    result: dict[str, Any] = {"run": str(run), "cell": f"{run.parent.name}/{run.name}", "episodes": episodes,
                              "action_noise": noise, "final_distance_m": -float(np.mean(
                                  [values[-1] for values in rows["minus_distance"]]))}
    for term in ("ranking", "disc"):
        result[f"{term}_pooled_spearman"] = spearman(pooled[term], pooled["minus_distance"])
        result[f"{term}_within_episode_spearman"] = float(np.mean(
            [spearman(np.array(t), np.array(d)) for t, d in zip(rows[term], rows["minus_distance"], strict=True)]))
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("runs", type=Path, nargs="+", help="run folders of `sb3-r2r train` with a goal image")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.5], help="action noise std per pass")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/metaworld_goal_reward_on_policy.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = [reward_on_policy(run, args.episodes, noise) for run in args.runs for noise in args.noise]
    for row in results:
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items() if k != "run"}))
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(args.out)
