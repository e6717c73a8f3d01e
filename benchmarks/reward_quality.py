"""
Reward quality without RL: VOC of rankers trained on scripted-expert Meta-World videos (84x84, default CNN
encoder), measured on held-out test videos of the same camera and of a camera never trained on.

Each step is a CLI command, printed as it runs, so that any cell can be reproduced by hand:

    python benchmarks/reward_quality.py --tasks reach-v3 push-v3 drawer-open-v3 button-press-v3
"""

from __future__ import annotations

import argparse
import json
import shlex
import time
from pathlib import Path

from sb3_rank2reward.cli import main


def run(args: list[str]) -> None:
    print("$ sb3-r2r " + shlex.join(args), flush=True)
    assert main(args) == 0, f"command failed: {args}"


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--tasks", nargs="+", default=["reach-v3", "push-v3", "drawer-open-v3", "button-press-v3"])
    parser.add_argument("--episodes", type=int, default=40, help="episodes recorded per task (20%% held out)")
    parser.add_argument("--steps", type=int, default=3000, help="ranker training steps")
    parser.add_argument("--loss", default="bce")
    parser.add_argument("--camera", default="corner2")
    parser.add_argument("--other-camera", default="corner3")
    parser.add_argument("--root", type=Path, default=Path("runs/reward_quality"))
    parser.add_argument("--other-episodes", type=int, default=10, help=argparse.SUPPRESS)  # a smoke run's size
    args = parser.parse_args()

    rows = []
    for task in args.tasks:
        videos, other = args.root / "videos" / task, args.root / "videos" / f"{task}-{args.other_camera}"
        if not (videos / "test").exists():
            run(["record-demos", "--env", task, "--episodes", str(args.episodes), "--camera", args.camera,
                 "--horizon", "0", "--out", str(videos)])
        if not (other / "train").exists():  # all 10 for testing: none is trained on
            run(["record-demos", "--env", task, "--episodes", str(args.other_episodes), "--test-fraction", "0",
                 "--seed", "5000",
                 "--camera", args.other_camera, "--horizon", "0", "--out", str(other)])
        ranker = args.root / "rankers" / f"{task}-{args.loss}"
        start = time.perf_counter()
        run(["fit-ranker", str(videos / "train"), "--out", str(ranker), "--steps", str(args.steps),
             "--loss", args.loss, "--val-fraction", "0.1", "--resume"])
        seconds = time.perf_counter() - start
        row = {"task": task, "loss": args.loss, "steps": args.steps, "fit_seconds": seconds}
        for name, folder in (("test", videos / "test"), (args.other_camera, other / "train")):
            out = ranker / f"eval-{name}"
            run(["eval-ranker", str(ranker), str(folder), "--out", str(out)])
            summary = json.loads((out / "summary.json").read_text())["summary"]
            row[name] = {k: summary[k] for k in ("n_videos", "voc_mean", "voc_std", "pearson_t_mean",
                                                 "increasing_mean")}
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(f"| task | loss | test videos | VOC (test, {args.camera}) | Pearson(p_RF, t/T) | "
          f"VOC ({args.other_camera}, never trained on) | fit seconds |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        t, o = r["test"], r[args.other_camera]
        print(f"| {r['task']} | {r['loss']} | {t['n_videos']} | {t['voc_mean']:.3f} ± {t['voc_std']:.3f} | "
              f"{t['pearson_t_mean']:.3f} | {o['voc_mean']:.3f} ± {o['voc_std']:.3f} | {r['fit_seconds']:.0f} |")
    (args.root / f"results-{args.loss}.json").write_text(json.dumps(rows, indent=2))
