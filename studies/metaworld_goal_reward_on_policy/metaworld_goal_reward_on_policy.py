"""
Does a goal-conditioned reward point the policy at its goal, on the states the policy visits? For finished
reach-v3 runs of `sb3-r2r train` with a goal image per episode (or with one goal, `--fixed-variation`, whose
reward needs none): the run's final policy acts (deterministic, and
with Gaussian action noise to visit more states) from new goals, and each step's reward terms, from the run's
ranker and final D with the episode's goal image, are set against minus the hand's distance to the goal.
Spearman's rank correlation over all steps ("pooled") and within each episode (mean): near 1, the reward
rises as the hand nears its goal; near 0, it does not tell the policy where the goal is.

``--expert-after STEP`` asks whether the reward would pay the policy for going the rest of the way: each
deterministic episode is run again from the same start, the policy acting up to ``STEP`` and the scripted expert
(the videos' own, which drives the hand onto the goal) after it. The reward terms of the last 10 steps of both
are compared: if they are higher where the expert ends (at the goal) than where the policy stays, the reward
points at the goal and the policy has not found it; if not, the reward itself does not ask for the last
centimetres.

    python studies/metaworld_goal_reward_on_policy/metaworld_goal_reward_on_policy.py RUN [RUN ...]
        # writes its json beside it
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
from sb3_rank2reward.experts.metaworld import aimed_expert
from sb3_rank2reward.metrics import spearman
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.training.config import TrainConfig
from sb3_rank2reward.training.envs import expert_goal_images, make_task_env, wrap_reward
from sb3_rank2reward.training.run import goal_horizon
from sb3_rank2reward.trunk import can_split, split_ranker
from sb3_rank2reward.video import Recording
from sb3_rank2reward.wrappers import DISC_KEY, RANKING_KEY

GOAL_SEED = 20_000  # start states used by neither training nor the runs' own evaluations


def run_env(run: Path) -> tuple[Any, SAC]:
    """The run's reward (its ranker, split like the run's if its D reads the trunk, and final D) on a fresh env
    with a goal image per episode, and its final policy."""
    config = TrainConfig(**json.loads((run / "config.json").read_text()))
    assert config.ranker is not None
    ranker = Ranker.load(config.ranker)
    disc = Discriminator.load(run / "final" / "disc")
    if disc.input_encoder is not None and can_split(ranker):
        ranker = split_ranker(ranker)  # D reads the ranker's trunk: both score through it, as in the run
    reward = LearnedReward(ranker, disc, method=config.method, alpha=config.alpha)
    expert, _ = read_ranker_expert(config.ranker, ranker, config.expert)
    recording = Recording.load(config.ranker)  # the videos' camera and frame size, as the run rendered
    env = wrap_reward(make_task_env(config.env, seed=GOAL_SEED, render=True, recording=recording,
                                    max_episode_steps=150), reward,
                      goal_fn=expert_goal_images(config.env, reward, recording, goal_horizon(expert, 150)))
    return env, SAC.load(run / "final" / "model.zip", device="cpu")


def run_episode(env: Any, model: SAC, seed: int, noise: float, rng: np.random.Generator,
                expert: Any = None, expert_after: int = 0) -> dict[str, list[float]]:
    """
    One episode's reward terms and minus the hand-goal distance per step.

    :param expert: a scripted expert that acts from step ``expert_after`` on (``None``: the policy throughout)
    """
    obs, _ = env.reset(seed=seed)
    base: Any = env.unwrapped  # a Meta-World SawyerXYZEnv: its attributes are not on gym.Env
    rows: dict[str, list[float]] = {"ranking": [], "disc": [], "reward": [], "minus_distance": []}
    done = False
    while not done:
        if expert is not None and len(rows["ranking"]) >= expert_after:
            action = np.clip(expert.get_action(obs), -1, 1)
        else:
            action, _ = model.predict(obs, deterministic=True)
            action = np.clip(action + rng.normal(0, noise, action.shape), -1, 1) if noise else action
        obs, reward, terminated, truncated, info = env.step(action)
        rows["reward"].append(float(reward))  # the learned reward, as the learner is given it
        rows["ranking"].append(info[RANKING_KEY])
        rows["disc"].append(info[DISC_KEY])
        rows["minus_distance"].append(-float(np.linalg.norm(base.tcp_center - base._target_pos)))
        done = terminated or truncated
    return rows


def expert_takes_over(run: Path, episodes: int, expert_after: int) -> dict:
    """The reward terms of the last 10 steps where the policy stays against where the expert ends (the goal)."""
    env, model = run_env(run)
    rng = np.random.default_rng(0)
    config = json.loads((run / "config.json").read_text())
    recording = Recording.load(config["ranker"])
    scripted = aimed_expert(config["env"], env, recording.expert_aim if recording else None)  # the videos' expert
    last = slice(-10, None)
    per_episode: dict[str, list[float]] = {k: [] for k in (
        "policy_distance_m", "expert_distance_m", "ranking_gain", "disc_gain", "reward_gain", "expert_leg_spearman")}
    for episode in range(episodes):
        policy = run_episode(env, model, GOAL_SEED + episode, 0.0, rng)
        expert = run_episode(env, model, GOAL_SEED + episode, 0.0, rng, scripted, expert_after)
        per_episode["policy_distance_m"].append(-float(np.mean(policy["minus_distance"][last])))
        per_episode["expert_distance_m"].append(-float(np.mean(expert["minus_distance"][last])))
        for term in ("ranking", "disc", "reward"):
            per_episode[f"{term}_gain"].append(float(np.mean(expert[term][last]) - np.mean(policy[term][last])))
        # on the expert's way from where the policy was to the goal: does the reward rise step by step?
        leg = slice(expert_after, None)
        per_episode["expert_leg_spearman"].append(spearman(np.array(expert["reward"][leg]),
                                                           np.array(expert["minus_distance"][leg])))
    env.close()
    del env
    gc.collect()
    result: dict[str, Any] = {"run": str(run), "cell": f"{run.parent.name}/{run.name}", "episodes": episodes,
                              "expert_after": expert_after, "per_episode": per_episode}
    for key, values in per_episode.items():
        result[f"{key}_mean"] = float(np.mean(values))
    for term in ("ranking", "disc", "reward"):  # episodes where it is higher at the goal than where the policy stays
        result[f"{term}_prefers_goal"] = float(np.mean(np.array(per_episode[f"{term}_gain"]) > 0))
    return result


def reward_on_policy(run: Path, episodes: int, noise: float) -> dict:
    """Reward terms and hand-goal distances along ``episodes`` episodes of the run's final policy."""
    env, model = run_env(run)
    rng = np.random.default_rng(0)
    rows: dict[str, list[list[float]]] = {"ranking": [], "disc": [], "reward": [], "minus_distance": []}
    for episode in range(episodes):
        episode_rows = run_episode(env, model, GOAL_SEED + episode, noise, rng)
        for name, values in episode_rows.items():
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
    parser.add_argument("runs", type=Path, nargs="+", help="run folders of `sb3-r2r train` on reach-v3")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.5], help="action noise std per pass")
    parser.add_argument("--expert-after", type=int, metavar="STEP",
                        help="instead: the policy acts to STEP, then the scripted expert (see above)")
    parser.add_argument("--out", type=Path, help="default: studies/metaworld_goal_reward_on_policy/"
                        "metaworld_goal_reward_on_policy.json, "
                        "or ..._expert_after.json with --expert-after")
    args = parser.parse_args()
    torch.set_num_threads(1)
    name = "metaworld_goal_reward_on_policy" + ("_expert_after" if args.expert_after is not None else "")
    args.out = args.out or Path(f"studies/metaworld_goal_reward_on_policy/{name}.json")
    results = ([expert_takes_over(run, args.episodes, args.expert_after) for run in args.runs]
               if args.expert_after is not None else
               [reward_on_policy(run, args.episodes, noise) for run in args.runs for noise in args.noise])
    for row in results:
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()
                          if k not in ("run", "per_episode")}))
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(args.out)
