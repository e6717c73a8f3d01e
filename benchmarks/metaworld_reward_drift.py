"""
How far does the reward move under the critic at each update of D? For runs of `sb3-r2r train` (off-policy, with
D), read from the run's TensorBoard log at each relabel: the mean reward over the buffer (`r2r/reward`) and the
spread of each term over it (`r2r/ranking_term_std`, `r2r/disc_term_std`), and SAC's critic loss. A reward whose
mean jumps by a large part of its spread at every D update asks the critic to chase a target that moves as fast
as it can learn it; the ratio, not the raw size, is what tells rank2reward's `logit D` (in about [-11.5, 11.5])
and gail's `D` (in [0, 1]) apart.

    python benchmarks/metaworld_reward_drift.py RUN [RUN ...]   # writes benchmarks/results/metaworld_reward_drift.json
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def scalars(run: Path) -> dict[str, np.ndarray]:
    """Each logged scalar of the run's TensorBoard log as an array of (step, value) rows."""
    logs = sorted((run / "tb").glob("*/events.out.tfevents.*"))
    if not logs:
        raise FileNotFoundError(f"{run}: no TensorBoard log under tb/")
    out: dict[str, list[tuple[int, float]]] = {}
    for log in logs:  # a resumed run may have written more than one
        events = EventAccumulator(str(log), size_guidance={"scalars": 0})
        events.Reload()
        for tag in events.Tags()["scalars"]:
            out.setdefault(tag, []).extend((e.step, e.value) for e in events.Scalars(tag))
    return {tag: np.array(sorted(rows)) for tag, rows in out.items()}


def drift(run: Path) -> dict:
    """The reward's drift per D update against its spread, and the critic's loss against the spread squared."""
    config = json.loads((run / "config.json").read_text())
    logged = scalars(run)
    mean_reward = logged["r2r/reward"][:, 1]
    alpha = float(config.get("alpha", 1.0))
    # the spread of the reward over the buffer, the two terms taken as independent (their covariance is not logged)
    spread = np.hypot(logged["r2r/ranking_term_std"][:, 1], alpha * logged["r2r/disc_term_std"][:, 1])
    shift = np.abs(np.diff(mean_reward))
    critic = logged["train/critic_loss"]
    late = critic[critic[:, 0] > critic[-1, 0] / 2, 1]  # the second half of the run
    return {"run": str(run), "name": run.parent.name, "task": config["env"], "method": config["method"],
            "alpha": alpha, "seed": config["seed"], "relabels": len(mean_reward),
            "mean_reward_range": [float(mean_reward.min()), float(mean_reward.max())],
            "shift_per_update_median": float(np.median(shift)), "spread_median": float(np.median(spread)),
            "shift_over_spread_median": float(np.median(shift / spread[1:])),
            "critic_loss_late_median": float(np.median(late)),
            "critic_loss_over_spread2": float(np.median(late) / np.median(spread) ** 2)}


def table(results: list[dict]) -> str:
    lines = ["| task | run | relabels | mean reward over the buffer, range | its shift per D update (median) "
             "| reward spread over the buffer (median) | shift / spread | critic loss, second half (median) "
             "| critic loss / spread² |", "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        low, high = r["mean_reward_range"]
        lines.append(f"| {r['task']} | {r['name']} seed {r['seed']} | {r['relabels']} | {low:.2f} to {high:.2f} | "
                     f"{r['shift_per_update_median']:.3f} | {r['spread_median']:.2f} | "
                     f"{r['shift_over_spread_median']:.2f} | {r['critic_loss_late_median']:.2f} | "
                     f"{r['critic_loss_over_spread2']:.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories of `sb3-r2r train` (with tb/)")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/metaworld_reward_drift.json"))
    args = parser.parse_args()
    results = [drift(run) for run in args.runs]
    print(table(results))
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(results, indent=2))
    os.replace(tmp, args.out)
