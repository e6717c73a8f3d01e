"""
Can D's first layer on the ranker's trunk features be narrower, so that scoring a batch costs less, and keep
D's accuracy? No RL: D heads of several widths are trained on one task's expert videos against noisy-expert
and random rollouts, then scored on held-out ones (AUC), and timed on batches of 256 (SAC's batch).

    python studies/disc_width/probe.py --ranker ~/sb3-r2r-runs/rankers/reach-v3-bce \
        --videos ~/sb3-r2r-runs/videos/reach-v3 --out studies/disc_width/result.json
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch

from sb3_rank2reward import Discriminator, DiscriminatorTrainer, Ranker
from sb3_rank2reward.data import read_expert
from sb3_rank2reward.experts.metaworld import aimed_expert
from sb3_rank2reward.reward_input import CameraFrames
from sb3_rank2reward.training.envs import make_task_env
from sb3_rank2reward.trunk import split_ranker
from sb3_rank2reward.video import Recording

BATCH = 256


def rollouts(task: str, recording: Recording, camera: CameraFrames, kind: str, seeds: range) -> list[np.ndarray]:
    """Trunk features of the frames of 150-step episodes: the scripted expert with action noise 0.5, or random."""
    episodes = []
    for seed in seeds:
        env = make_task_env(task, seed=seed, render=True, recording=recording, max_episode_steps=150)
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        expert = aimed_expert(task, env.unwrapped, recording.expert_aim) if kind == "noisy" else None
        features, done = [camera.from_frame(env.render())], False
        while not done:
            if expert is not None:
                action = np.clip(expert.get_action(obs) + rng.normal(0, 0.5, 4), -1, 1)
            else:
                action = rng.uniform(-1, 1, 4)
            obs, _, terminated, truncated, _ = env.step(action)
            features.append(camera.from_frame(env.render()))
            done = terminated or truncated
        env.close()
        del env, expert
        gc.collect()  # an old rendering env collected after a new one renders blanks the new one's frames
        episodes.append(np.stack(features))
    return episodes


def auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(score of a positive > score of a negative), ties counted half (Mann-Whitney)."""
    scores = np.concatenate([positive, negative])
    order = scores.argsort(kind="stable")
    ranks = np.empty(len(scores))
    ranks[order] = np.arange(1, len(scores) + 1)
    for value in np.unique(scores):  # average ranks of ties
        tied = scores == value
        if tied.sum() > 1:
            ranks[tied] = ranks[tied].mean()
    return float((ranks[: len(positive)].sum() - len(positive) * (len(positive) + 1) / 2)
                 / (len(positive) * len(negative)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--ranker", type=Path, required=True)
    parser.add_argument("--videos", type=Path, required=True, help="the ranker's videos (train/ and test/)")
    parser.add_argument("--widths", nargs="+", default=["256", "128", "64", "32", "32,256"],
                        help="D's hidden layers, comma-separated (256: the default, the ranker's head)")
    parser.add_argument("--steps", type=int, default=600, help="D's gradient steps")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=16, help="rollouts of each kind to train on (8 more tested)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    split = split_ranker(Ranker.load(args.ranker))
    recording = Recording.load(args.ranker)
    if recording is None:
        raise SystemExit(f"error: {args.ranker} has no recording.json: this probe takes a ranker of recorded videos")
    camera = CameraFrames.for_model(split)
    task = recording.env
    expert_train = np.concatenate(read_expert(args.videos / "train", split))
    expert_test = np.concatenate(read_expert(args.videos / "test", split))
    n = args.episodes + 8
    negatives = {kind: rollouts(task, recording, camera, kind, range(1000 * (i + 1), 1000 * (i + 1) + n))
                 for i, kind in enumerate(("noisy", "random"))}
    train_neg = np.concatenate([e for kind in negatives for e in negatives[kind][: args.episodes]])
    test_neg = {kind: np.concatenate(negatives[kind][args.episodes:]) for kind in negatives}
    print(f"{task}: {len(expert_train)} expert frames to train on, {len(expert_test)} held out; {len(train_neg)} "
          f"rollout frames to train on, {', '.join(f'{len(v)} {k}' for k, v in test_neg.items())} held out")
    rows = {}
    for width in args.widths:
        hidden = tuple(int(w) for w in width.split(","))
        result: dict[str, list[float]] = {"noisy": [], "random": [], "expert_accuracy": []}
        for seed in args.seeds:
            disc = Discriminator.like(split, hidden_sizes=hidden, seed=seed)
            trainer = DiscriminatorTrainer(disc, seed=seed)
            rng = np.random.default_rng(seed)
            for _ in range(args.steps):
                trainer.step(expert_train[rng.integers(0, len(expert_train), BATCH)],
                             train_neg[rng.integers(0, len(train_neg), BATCH)])
            expert_logits = disc.score(expert_test).numpy()
            result["expert_accuracy"].append(float((expert_logits > 0).mean()))
            for kind in ("noisy", "random"):
                result[kind].append(auc(expert_logits, disc.score(test_neg[kind]).numpy()))
        # a batch as the learner draws it: 256 random rows of a large fp16 feature array
        pool = np.concatenate([expert_train, train_neg])
        batches = [pool[np.random.default_rng(i).integers(0, len(pool), BATCH)] for i in range(201)]
        disc.score(batches[0])
        start = time.perf_counter()
        for batch in batches[1:]:
            disc.score(batch)
        ms = 1000 * (time.perf_counter() - start) / 200
        rows[width] = {"hidden_sizes": list(hidden), "ms_per_batch_of_256": ms,
                       **{k: {"mean": float(np.mean(v)), "std": float(np.std(v)), "seeds": v}
                          for k, v in result.items()}}
        print(f"D {hidden}: AUC noisy {np.mean(result['noisy']):.3f} ± {np.std(result['noisy']):.3f}, random "
              f"{np.mean(result['random']):.3f} ± {np.std(result['random']):.3f}, expert accuracy "
              f"{np.mean(result['expert_accuracy']):.2f}; {ms:.2f} ms a batch of {BATCH}", flush=True)
    args.out.write_text(json.dumps({"task": task, "ranker": str(args.ranker), "steps": args.steps,
                                    "seeds": args.seeds, "feature_dim": int(expert_train.shape[1]),
                                    "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
