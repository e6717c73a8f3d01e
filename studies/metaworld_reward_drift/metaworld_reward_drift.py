"""
How far does the reward move under the critic at each update of D? For runs of `sb3-r2r train` (off-policy, with
D), read from the run's TensorBoard log at each relabel: the mean reward over the buffer (`r2r/reward`) and the
spread of each term over it (`r2r/ranking_term_std`, `r2r/disc_term_std`), and SAC's critic loss. A reward whose
mean jumps by a large part of its spread at every D update asks the critic to chase a target that moves as fast
as it can learn it; the ratio, not the raw size, is what tells rank2reward's `logit D` (in about [-11.5, 11.5])
and gail's `D` (in [0, 1]) apart.

    python studies/metaworld_reward_drift/metaworld_reward_drift.py RUN [RUN ...]   # writes metaworld_reward_drift.json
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
    logs = list((run / "tb").glob("*_*/events.out.tfevents.*"))
    if not logs:
        raise FileNotFoundError(f"{run}: no TensorBoard log under tb/")
    out: dict[str, list[tuple[int, float]]] = {}
    # a resumed run writes a new log file (in SB3's run folder name_N, or a new one) and repeats the steps since its
    # last checkpoint: a later file's rows replace the earlier ones from its first step on
    def order(path: Path) -> tuple[int, int]:  # run folder number, then the file's start time
        return int(path.parent.name.rsplit("_", 1)[-1]), int(path.name.split(".")[3])

    for log in sorted(logs, key=order):
        events = EventAccumulator(str(log), size_guidance={"scalars": 0})
        events.Reload()
        for tag in events.Tags()["scalars"]:
            rows = [(e.step, e.value) for e in events.Scalars(tag)]
            if rows:
                first = min(step for step, _ in rows)
                out[tag] = [row for row in out.get(tag, []) if row[0] < first] + rows
    return {tag: np.array(sorted(rows)) for tag, rows in out.items()}


def drift(run: Path) -> dict:
    """The reward's drift per D update against its spread, and the critic's loss against the spread squared."""
    config = json.loads((run / "config.json").read_text())
    logged = scalars(run)
    if len(logged.get("r2r/reward", [])) < 2:
        raise ValueError(f"{run}: fewer than two relabels in the log (a run with D, off-policy, long enough)")
    mean_reward = logged["r2r/reward"][:, 1]
    # SB3's logger keeps the last value recorded before each dump: where D was updated more often than the log
    # was written, one logged shift spans several updates, counted by r2r/disc_updates at the same steps
    updates = logged["r2r/disc_updates"]
    updates_at = dict(zip(updates[:, 0], updates[:, 1], strict=True))
    count = np.array([updates_at[step] for step in logged["r2r/reward"][:, 0]])
    alpha = float(config.get("alpha", 1.0))
    # the spread of the reward over the buffer, the two terms taken as independent (their covariance is not logged)
    spread = np.hypot(logged["r2r/ranking_term_std"][:, 1], alpha * logged["r2r/disc_term_std"][:, 1])
    spanned = np.diff(count)
    moved = spanned > 0  # a resumed run relabels its buffer once more before its next D update: no shift to count
    shift = np.abs(np.diff(mean_reward))[moved] / spanned[moved]
    critic = logged["train/critic_loss"]
    late = critic[critic[:, 0] > critic[-1, 0] / 2, 1]  # the second half of the run
    return {"run": str(run), "name": run.parent.name, "task": config["env"], "method": config["method"],
            "alpha": alpha, "seed": config["seed"], "updates_logged": int(count[-1]),
            "relabels_logged": len(mean_reward),
            "mean_reward_range": [float(mean_reward.min()), float(mean_reward.max())],
            "shift_per_update_median": float(np.median(shift)), "spread_median": float(np.median(spread)),
            "shift_over_spread_median": float(np.median(shift / spread[1:][moved])),
            "critic_loss_late_median": float(np.median(late)),
            "critic_loss_over_spread2": float(np.median(late) / np.median(spread) ** 2)}


def table(results: list[dict]) -> str:
    lines = ["| task | run | D updates to the last log (relabels logged) | mean reward over the buffer, range "
             "| its shift per D update (median) | reward spread over the buffer (median) | shift / spread "
             "| critic loss, second half (median) | critic loss / spread² |", "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        low, high = r["mean_reward_range"]
        lines.append(f"| {r['task']} | {r['name']} seed {r['seed']} | {r['updates_logged']} ({r['relabels_logged']}) "
                     f"| {low:.2f} to {high:.2f} | "
                     f"{r['shift_per_update_median']:.3f} | {r['spread_median']:.2f} | "
                     f"{r['shift_over_spread_median']:.2f} | {r['critic_loss_late_median']:.2f} | "
                     f"{r['critic_loss_over_spread2']:.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories of `sb3-r2r train` (with tb/)")
    parser.add_argument("--out", type=Path, default=Path("studies/metaworld_reward_drift/metaworld_reward_drift.json"))
    args = parser.parse_args()
    results = [drift(run) for run in args.runs]
    print(table(results))
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(results, indent=2))
    os.replace(tmp, args.out)
