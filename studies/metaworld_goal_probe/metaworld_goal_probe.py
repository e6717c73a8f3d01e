"""
Does the learned reward know where the goal is? A probe with no RL, on the final states of the scripted expert.

For every pair of expert episodes (i, j), the frame with the hand where episode j ended but the goal marker at
episode i's goal is scored against two frames where the hand is at the marker: episode i's own end (the same
marker, "hand_at_marker") and episode j's own end (the same arm pose, "marker_under_hand"). A reward that reads
the goal prefers those; one that ignores the marker cannot tell the second pair apart (a fraction of exactly 0.5
in the first: the comparison is then antisymmetric). Reported per reward term: the fraction of pairs ordered the
right way and the mean difference. The distance of hand and goal (the environment's reward) gives the reference.
The hand is moved by restoring the simulator's state at episode j's end, then the marker is moved; nothing else
changes. "distance_correlation" asks the question that needs no own frame: over the frames of the other episodes'
ends (j != i), how well the score orders them by the hand's distance to episode i's goal (Spearman's rank
correlation with minus the distance, mean over i; 1 for the environment's reward).

A goal-conditioned ranker (``fit-ranker --goal last-frame``) is given episode i's own end frame as the goal, as
a run would give it the last frame of an expert video to that episode's goal. ``--fit-disc VIDEOS`` trains a
goal-conditioned D here, with no RL: expert frames with their own video's goal against the same frames with
another video's goal (the counterfactual negatives a run's D also gets), and probes it; ``--disc-input trunk``
makes that D an MLP on the ranker's trunk features of frame and goal, as ``train`` does by default.

    python studies/metaworld_goal_probe/metaworld_goal_probe.py --task reach-v3 --ranker RANKER \
        --disc RUN/final/disc --episodes 12
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from sb3_rank2reward import Discriminator, Ranker
from sb3_rank2reward.data import read_expert
from sb3_rank2reward.discriminator import DiscriminatorTrainer, ExpertSampler
from sb3_rank2reward.experts.metaworld import expert_policy
from sb3_rank2reward.metrics import spearman
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.reward_input import CameraFrames
from sb3_rank2reward.training.envs import make_task_env
from sb3_rank2reward.trunk import can_split, split_ranker
from sb3_rank2reward.video import Recording


def expert_end_states(env: gym.Env, task: str, episodes: int) -> list[dict]:
    """Run the scripted expert; keep each episode's final simulator state, goal and hand position."""
    expert = expert_policy(task)
    base: Any = env.unwrapped  # a Meta-World SawyerXYZEnv: its attributes are not on gym.Env
    ends = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=900 + episode)
        for _ in range(150):
            obs, _, terminated, truncated, info = env.step(expert.get_action(obs))
            if terminated or truncated:
                break
        ends.append({"qpos": base.data.qpos.copy(), "qvel": base.data.qvel.copy(),
                     "mocap_pos": base.data.mocap_pos.copy(), "mocap_quat": base.data.mocap_quat.copy(),
                     "goal": base._target_pos.copy(), "hand": base.tcp_center.copy(), "success": info["success"]})
    return ends


def ordering(own: np.ndarray, other: np.ndarray) -> dict:
    """How often a score is higher with the hand at the marker than elsewhere (0.5: blind to the goal)."""
    return {"right_order": float(np.mean(own > other)), "mean_difference": float(np.mean(own - other)),
            "std_over_frames": float(np.std(np.concatenate([own, other])))}


def frame_at(env: gym.Env, end: dict, goal: np.ndarray) -> np.ndarray:
    """The camera frame with the hand as at ``end`` and the goal marker at ``goal``."""
    import mujoco

    base: Any = env.unwrapped  # a Meta-World SawyerXYZEnv: its attributes are not on gym.Env
    base.data.qpos[:], base.data.qvel[:] = end["qpos"], end["qvel"]
    base.data.mocap_pos[:], base.data.mocap_quat[:] = end["mocap_pos"], end["mocap_quat"]
    mujoco.mj_forward(base.model, base.data)
    base._set_pos_site("goal", goal)  # after the forward pass, which would put it back
    frame = env.render()
    assert isinstance(frame, np.ndarray)  # render_mode="rgb_array": one frame
    return frame


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--task", default="reach-v3")
    parser.add_argument("--ranker", type=Path, required=True)
    parser.add_argument("--disc", type=Path, help="a trained D (a run's final/disc); without it, the ranking term only")
    parser.add_argument("--episodes", type=int, default=12)
    parser.add_argument("--out", type=Path, default=Path("studies/metaworld_goal_probe/metaworld_goal_probe.json"))
    parser.add_argument("--save-frames", type=Path, help="write the first pair's frames here (.npz)")
    parser.add_argument("--fit-disc", type=Path, metavar="VIDEOS",
                        help="goal-conditioned rankers: train D on these expert videos' counterfactual goals")
    parser.add_argument("--fit-disc-steps", type=int, default=500, help="gradient steps of --fit-disc (batches of 64)")
    parser.add_argument("--disc-input", choices=("frames", "trunk"), default="frames",
                        help="--fit-disc: D's input, the frames (a CNN of its own) or the ranker's trunk features")
    parser.add_argument("--label", help="the result's key in --out (default: 'TASK CAMERA SIZE')")
    args = parser.parse_args()
    torch.set_num_threads(1)
    ranker = Ranker.load(args.ranker)
    disc = Discriminator.load(args.disc) if args.disc else None
    disc_fit: dict[str, float] = {}
    if args.fit_disc:
        if disc is not None or not ranker.spec.goal:
            raise SystemExit("error: --fit-disc trains a goal-conditioned D: give a goal-conditioned ranker, no --disc")
        if args.disc_input == "trunk":
            ranker = split_ranker(ranker)
        disc = Discriminator.like(ranker)  # as train makes it: a head as wide as the (unsplit) ranker's
        sampler, trainer = ExpertSampler(read_expert(args.fit_disc, ranker), disc.spec), DiscriminatorTrainer(disc)
        rng = np.random.default_rng(0)
        for _ in range(args.fit_disc_steps):
            disc_fit = trainer.step(sampler.positives(64, rng), sampler.counterfactuals(64, rng))
    if disc is not None and disc.input_encoder is not None and can_split(ranker):
        ranker = split_ranker(ranker)  # D reads the ranker's trunk: score both through it
    reward = LearnedReward(ranker, disc, "rank2reward" if disc is not None else "ranking_only")
    camera = CameraFrames.for_model(ranker)  # the reward's input model: both methods use the ranker
    recording = Recording.load(args.ranker)  # the camera and frame size the ranker's videos were recorded with
    assert recording is not None, f"{args.ranker} has no recording of its videos"
    env = make_task_env(args.task, seed=321, render=True, recording=recording, max_episode_steps=150)
    ends = expert_end_states(env, args.task, args.episodes)
    n = len(ends)
    goal_conditioned = ranker.spec.goal
    # scores[term][i, j]: the frame with the hand where episode j ended and the marker at episode i's goal
    scores = {"ranking_term": np.zeros((n, n)), "disc_logit": np.zeros((n, n)), "true_distance": np.zeros((n, n))}
    frames: dict[str, Any] = {}  # Any: with ndarray values, mypy matches np.savez(**frames) against allow_pickle
    for i, target in enumerate(ends):
        inputs = [camera.preprocessing(frame_at(env, ends[j], target["goal"])) for j in range(n)]
        if camera.encoder is not None:
            inputs = list(camera.encoder(np.stack(inputs)))
        if goal_conditioned:  # the goal: episode i's own end frame (inputs[i]: hand and marker at its goal)
            inputs = [np.stack([frame, inputs[i]]) for frame in inputs]
        terms = reward(np.stack(inputs), check=False)
        scores["ranking_term"][i] = terms.ranking_term
        scores["disc_logit"][i] = terms.disc_term if disc is not None else np.nan
        # the env's reach reward falls with the distance to the goal: the reference
        scores["true_distance"][i] = [-np.linalg.norm(ends[j]["hand"] - target["goal"]) for j in range(n)]
        if i == 0 and args.save_frames:
            frames = {"own": frame_at(env, ends[0], target["goal"]), "other": frame_at(env, ends[1], target["goal"])}
    marker, hand = np.nonzero(~np.eye(n, dtype=bool))  # every pair (i, j) with i != j
    result = {"task": args.task, "camera": recording.camera, "frame_size": recording.frame_size,
              "episodes": n, "pairs": len(marker), "ranker": str(args.ranker),
              "disc": str(args.disc) if args.disc else None, "goal_conditioned": bool(goal_conditioned),
              "disc_fit": {"videos": str(args.fit_disc), "steps": args.fit_disc_steps, "input": args.disc_input,
                           **disc_fit} if args.fit_disc
              else None,
              "expert_success": float(np.mean([e["success"] for e in ends]))}
    for term, score in scores.items():
        if term == "disc_logit" and disc is None:
            continue
        result[term] = {
            # the same marker: the hand at it against the hand at another episode's goal
            "hand_at_marker": ordering(score[marker, marker], score[marker, hand]),
            # the same arm pose: the marker under the hand against the marker at another episode's goal
            "marker_under_hand": ordering(score[hand, hand], score[marker, hand]),
            # the other episodes' ends (j != i) ordered by their hand's distance to episode i's goal
            "distance_correlation": float(np.mean([
                spearman(np.delete(score[i], i), np.delete(scores["true_distance"][i], i)) for i in range(n)])),
        }
    print(json.dumps(result, indent=1))
    if args.save_frames:
        np.savez(args.save_frames, **frames)
    # one entry per task, camera and frame size: the file keeps those of other calls
    kept = json.loads(args.out.read_text()) if args.out.is_file() else {}
    kept[args.label or f"{args.task} {recording.camera} {recording.frame_size}"] = result
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(kept, indent=1) + "\n")
    tmp.replace(args.out)
