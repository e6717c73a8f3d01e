"""
What ``train --video`` costs: the reward video of one evaluation episode (its recording, drawing and H.264 encoding),
in ms per evaluation that records one, and as a share of a run's time at the default rate (``--video``: every 5th
evaluation of the default ``--eval-freq 5000 --eval-episodes 10``). Pendulum-v1 (its 500x500 render is the frame:
the ranker reads states), SAC, ``rank2reward``, a ranker fitted on 4 expert demos.

Two measurements, each interleaved with its baseline so that drift of a shared machine hits both, each in wall
seconds and in this process's CPU seconds (all its threads; the encoder's too). On a shared machine the CPU
seconds are the measurement: they count the work done, not the waiting for a core.

- per evaluation: a 10-episode evaluation (``evaluate_policy_success``) with the first episode recorded and its
  video written, against the same evaluation without;
- side by side runs: ``sb3-r2r train`` runs with a video at every evaluation (``--video-every 1``, every
  ``--eval-freq`` steps: far denser than the default), against the same runs without; their steps/s ratio.

    python benchmarks/reward_video_cost.py --repeats 3   # writes benchmarks/results/reward_video_cost.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC

from sb3_rank2reward import Discriminator, LearnedReward, Ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.experts import collect_pendulum_demos
from sb3_rank2reward.training import TrainConfig, train
from sb3_rank2reward.training.envs import make_task_env, wrap_reward
from sb3_rank2reward.training.policy_eval import DEFAULT_VIDEO_EVERY, EpisodeRecording, evaluate_policy_success

ENV = "Pendulum-v1"
DEFAULTS = TrainConfig(env=ENV, out="", method="env")  # the default settings (eval_freq, eval_episodes)


def spread(values: list[float]) -> dict[str, float]:
    """Median, min and max of repeated measurements."""
    return {"median": float(np.median(values)), "min": float(np.min(values)), "max": float(np.max(values))}


def per_evaluation(reward: LearnedReward, episodes: int, repeats: int, folder: Path) -> dict[str, Any]:
    """Seconds of an evaluation of ``episodes`` episodes with and without the first one's reward video."""
    env = wrap_reward(make_task_env(ENV, seed=0, render=True), reward)
    model = SAC("MlpPolicy", env, seed=0)  # an untrained policy acts as fast as a trained one
    plain, video, write, plain_cpu, video_cpu, write_cpu = [], [], [], [], [], []
    for i in range(repeats + 1):  # the first pair warms up (imports, codec)
        start, cpu = time.perf_counter(), time.process_time()
        evaluate_policy_success(model.predict, env, episodes)
        t_plain, c_plain = time.perf_counter() - start, time.process_time() - cpu
        start, cpu = time.perf_counter(), time.process_time()
        recording = EpisodeRecording(env)
        evaluate_policy_success(model.predict, env, episodes, recording=recording)
        t_record, c_record = time.perf_counter() - start, time.process_time() - cpu
        start, cpu = time.perf_counter(), time.process_time()
        recording.write(folder / f"video_{i}.mp4", 5000)
        t_write, c_write = time.perf_counter() - start, time.process_time() - cpu
        if i:
            plain.append(t_plain)
            video.append(t_record + t_write)
            write.append(t_write)
            plain_cpu.append(c_plain)
            video_cpu.append(c_record + c_write)
            write_cpu.append(c_write)
    env.close()
    cost = [v - p for v, p in zip(video, plain, strict=True)]
    cost_cpu = [v - p for v, p in zip(video_cpu, plain_cpu, strict=True)]
    return {"episodes": episodes, "frames": len(recording.frames), "evaluation_s": spread(plain),
            "evaluation_with_video_s": spread(video), "video_write_s": spread(write), "video_cost_s": spread(cost),
            "evaluation_cpu_s": spread(plain_cpu), "evaluation_with_video_cpu_s": spread(video_cpu),
            "video_write_cpu_s": spread(write_cpu), "video_cost_cpu_s": spread(cost_cpu)}


def run_seconds(ranker: Path, folder: Path, steps: int, eval_freq: int, eval_episodes: int,
                video_every: int | None) -> tuple[float, float]:
    """Wall seconds and this process's CPU seconds of one ``train`` run."""
    out = folder / f"run_{time.monotonic_ns()}"
    config = TrainConfig(env=ENV, ranker=str(ranker), out=str(out), steps=steps, eval_freq=eval_freq,
                         eval_episodes=eval_episodes, learning_starts=min(1000, steps // 4), checkpoint_freq=steps,
                         verbose=0, video_every=video_every)
    cpu = time.process_time()
    wall = float(train(config)["seconds_this_session"])
    return wall, time.process_time() - cpu


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--repeats", type=int, default=3, help="interleaved pairs of each measurement")
    parser.add_argument("--steps", type=int, default=2000, help="steps of each side-by-side run")
    parser.add_argument("--eval-freq", type=int, default=500, help="evaluation (and video) period of those runs")
    parser.add_argument("--eval-episodes", type=int, default=2, help="episodes per evaluation of those runs")
    parser.add_argument("--out", default="benchmarks/results/reward_video_cost.json")
    parser.add_argument("--episodes", type=int, default=DEFAULTS.eval_episodes, help=argparse.SUPPRESS)  # CI: tiny
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        demos = collect_pendulum_demos(4, seed=1000)["states"]
        np.savez(folder / "demos.npz", **{f"t{i}": s for i, s in enumerate(demos)})  # train's D reads them
        assert main(["fit-ranker", str(folder / "demos.npz"), "--out", str(folder / "ranker"), "--steps", "200",
                     "--val-fraction", "0"]) == 0
        ranker = Ranker.load(folder / "ranker")
        reward = LearnedReward(ranker, Discriminator.like(ranker, seed=0), method="rank2reward")
        evaluation = per_evaluation(reward, args.episodes, args.repeats, folder)
        base, with_video, base_cpu, with_video_cpu = [], [], [], []
        for _ in range(args.repeats):
            wall, cpu = run_seconds(folder / "ranker", folder, args.steps, args.eval_freq, args.eval_episodes, None)
            base.append(wall)
            base_cpu.append(cpu)
            wall, cpu = run_seconds(folder / "ranker", folder, args.steps, args.eval_freq, args.eval_episodes, 1)
            with_video.append(wall)
            with_video_cpu.append(cpu)
    n_evaluations = args.steps // args.eval_freq
    ratio = [b / v for b, v in zip(base, with_video, strict=True)]  # steps/s with videos over steps/s without
    ratio_cpu = [b / v for b, v in zip(base_cpu, with_video_cpu, strict=True)]  # CPU seconds per step, inverted
    per_video_runs = [(v - b) / n_evaluations for b, v in zip(base, with_video, strict=True)]
    # the run's time between two videos at the default rate: DEFAULT_VIDEO_EVERY evaluation periods of the default
    # eval_freq, from the baseline runs' seconds per training step (their evaluations taken out) plus the default
    # evaluations themselves
    episode_s = evaluation["evaluation_s"]["median"] / args.episodes
    train_step_s = (float(np.median(base)) - n_evaluations * args.eval_episodes * episode_s) / args.steps
    period_s = DEFAULT_VIDEO_EVERY * (DEFAULTS.eval_freq * train_step_s + DEFAULTS.eval_episodes * episode_s)
    cost_s = evaluation["video_cost_s"]["median"]
    # the same in CPU seconds (robust to the machine's load): what a run pays between two videos, and per video
    episode_cpu = evaluation["evaluation_cpu_s"]["median"] / args.episodes
    train_step_cpu = (float(np.median(base_cpu)) - n_evaluations * args.eval_episodes * episode_cpu) / args.steps
    period_cpu = DEFAULT_VIDEO_EVERY * (DEFAULTS.eval_freq * train_step_cpu + DEFAULTS.eval_episodes * episode_cpu)
    cost_cpu = evaluation["video_cost_cpu_s"]["median"]
    result = {
        "command": "python benchmarks/reward_video_cost.py " + " ".join(
            f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k not in ("out", "episodes")),
        "env": ENV, "algo": "sac", "method": "rank2reward", "threads": 1,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "load_average": os.getloadavg()},
        "per_evaluation": evaluation,
        "side_by_side": {"steps": args.steps, "eval_freq": args.eval_freq, "eval_episodes": args.eval_episodes,
                         "video_every": 1, "videos_per_run": n_evaluations,
                         "seconds_without": base, "seconds_with": with_video,
                         "cpu_seconds_without": base_cpu, "cpu_seconds_with": with_video_cpu,
                         "steps_per_s_ratio": spread(ratio), "steps_per_cpu_s_ratio": spread(ratio_cpu),
                         "cost_per_video_s": spread(per_video_runs)},
        "default_rate": {"video_every": DEFAULT_VIDEO_EVERY, "eval_freq": DEFAULTS.eval_freq,
                         "eval_episodes": DEFAULTS.eval_episodes, "seconds_between_videos": period_s,
                         "video_cost_s": cost_s, "share_of_run_time": cost_s / (period_s + cost_s),
                         "share_at_every_evaluation": cost_s / (period_s / DEFAULT_VIDEO_EVERY + cost_s),
                         "cpu_seconds_between_videos": period_cpu, "video_cost_cpu_s": cost_cpu,
                         "cpu_share_of_run_time": cost_cpu / (period_cpu + cost_cpu),
                         "cpu_share_at_every_evaluation": cost_cpu / (period_cpu / DEFAULT_VIDEO_EVERY + cost_cpu)},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("per_evaluation", "side_by_side", "default_rate")}, indent=2))
