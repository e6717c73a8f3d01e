"""
Stand-in for a folder of phone clips of the task: 1080x1920 portrait H.264 at 30 fps, stored sideways with a
display matrix (as phones record), still for a while at both ends (before the recording person's "go" and
after the task is done). Run ``python make_phone_clips.py --out clips``; your own clips replace these.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from dot_task import DotToTarget, expert_action

from sb3_rank2reward.video import write_video


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="clips", help="folder; clips go to OUT/train and OUT/test")
    parser.add_argument("--train", type=int, default=16, help="clips to learn from")
    parser.add_argument("--test", type=int, default=4, help="held-out clips")
    parser.add_argument("--idle", type=float, default=1.0, help="seconds of stillness at each end")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env, rng = DotToTarget(render_mode="rgb_array", width=1080, height=1920), np.random.default_rng(args.seed)
    idle = round(args.idle * 30)
    for i in range(args.train + args.test):
        obs, _ = env.reset(seed=args.seed + i)
        frames = [env.render()] * idle  # the phone is recording, nothing happens yet
        for _ in range(40):  # the whole episode: to the target, then staying on it
            obs, _, _, _, _ = env.step(expert_action(obs, rng))
            frames.append(env.render())
        frames += [frames[-1]] * idle  # done; the recording goes on a little
        split = "train" if i < args.train else "test"
        # stored sideways with a display matrix, as a phone records portrait video
        write_video(Path(args.out) / split / f"clip_{i:03d}.mp4", np.stack(frames), fps=30, rotation=90)
    print(f"wrote {args.train} train and {args.test} test clips (1080x1920, rotated 90 degrees) to {args.out}")


if __name__ == "__main__":
    main()
