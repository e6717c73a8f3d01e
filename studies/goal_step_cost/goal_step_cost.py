"""
What a goal-conditioned camera-reward step costs, with D on the ranker's trunk features or with a CNN of its own.

The runs of `step_cost.py` (one process, one torch thread, reach-v3, 84x84 corner2, SAC from state), side by side,
for a ranker fitted with `fit-ranker --goal last-frame`; each episode gets its goal image from the scripted expert:

1. throughput of `sb3-r2r train` for `env` (the baseline), `rank2reward --disc-input trunk` (the ranker split at
   its trunk, D an MLP on the cached features of frame and goal) and `--disc-input frames` (D's own CNN on both);
2. per step: the seconds of one D update (20 gradient steps) and the bytes kept beside the buffer per transition;
3. seconds of one full relabel of buffers of 10k and 65k transitions (the grid's budget), 300k for trunk.

    python studies/goal_step_cost/goal_step_cost.py --ranker ~/sb3-r2r-runs/rankers/reach-v3-goal-bce \
        --expert ~/sb3-r2r-runs/videos/reach-v3-horizon/train

Writes studies/goal_step_cost/goal_step_cost.json and prints its table.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))  # step_cost, a suite script

from step_cost import (  # type: ignore[import-not-found, unused-ignore]
    _train_disc_only,
    add_run_options,
    config,
    relabel_seconds,
    throughput,
    timed,
)

from sb3_rank2reward import Ranker
from sb3_rank2reward.training.run import TrainingRun


def write_result(out: Path, result: dict, table: str) -> None:
    """Write the result file and print its table (a study writes no docs page)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(table)


def update_cost(args: argparse.Namespace, disc_input: str) -> dict[str, float]:
    """Seconds of one D update (its gradient steps, no relabel) and the reward input kept per transition."""
    with tempfile.TemporaryDirectory() as out:
        run = TrainingRun(config(args, out, "rank2reward", disc_input))
        try:
            callback = run._disc_callback()
            assert callback is not None  # rank2reward trains D
            run.model.learn(2100, callback=callback)  # past learning_starts and D's first update
            assert callback.reward_inputs is not None
            per_transition = callback.reward_inputs.transition_bytes
            update_s = timed(lambda: _train_disc_only(callback), 3)
        finally:
            run.close()
            del run
            gc.collect()
    return {"disc_update_s": update_s, "disc_update_ms_per_step_at_k2000": 1e3 * update_s / 2000,
            "reward_input_bytes": int(per_transition)}


def markdown(result: dict) -> str:
    """The table of docs/benchmarks.md."""
    t, u, r = result["throughput"], result["update"], result["relabel_seconds"]
    base = t["env"]["learning_steps_per_second"]
    lines = ["| reach-v3, goal image per episode | `env` | D on trunk features | D with its own CNN |",
             "|---|---|---|---|",
             "| steps/s after the random steps (ratio to `env`) | " + " | ".join(
                 f"{t[k]['learning_steps_per_second']:.1f}"
                 + ("" if k == "env" else f" ({t[k]['learning_steps_per_second'] / base:.2f})")
                 for k in ("env", "trunk", "frames")) + " |",
             "| D update (20 steps) | — | " + " | ".join(f"{u[k]['disc_update_s']:.2f} s" for k in ("trunk", "frames"))
             + " |",
             "| kept beside the buffer per transition | — | "
             + " | ".join(f"{u[k]['reward_input_bytes']:,} B" for k in ("trunk", "frames")) + " |"]
    for n in sorted({int(n) for d in r.values() for n in d}):
        lines.append(f"| full relabel of {n:,} transitions | — | "
                     + " | ".join(f"{r[k][str(n)]:.2f} s" if str(n) in r[k] else "—" for k in ("trunk", "frames"))
                     + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    add_run_options(parser, "a goal-conditioned reach-v3 ranker (84x84 corner2)",
                    "D's expert videos (e.g. recorded to the horizon)")
    parser.add_argument("--out", type=Path, default=Path("studies/goal_step_cost/goal_step_cost.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    if not Ranker.load(args.ranker).spec.goal:
        raise SystemExit(f"error: {args.ranker} is not goal-conditioned (fit-ranker --goal last-frame)")
    result: dict = {"task": "reach-v3", "ranker": str(args.ranker), "expert": str(args.expert), "torch_threads": 1,
                    "load_average_before": os.getloadavg(), "throughput": {}}
    for name, method, disc_input in (("env", "env", "trunk"), ("trunk", "rank2reward", "trunk"),
                                     ("frames", "rank2reward", "frames")):
        result["throughput"][name] = throughput(args, method, disc_input)
        print(f"{name}: {result['throughput'][name]['learning_steps_per_second']:.1f} steps/s", flush=True)
    result["update"] = {d: update_cost(args, d) for d in ("trunk", "frames")}
    result["relabel_seconds"] = {"trunk": relabel_seconds(args, "trunk", [10_000, 65_000, 300_000]),
                                 "frames": relabel_seconds(args, "frames", [10_000, 65_000])}
    result["load_average_after"] = os.getloadavg()
    write_result(args.out, result, markdown(result))


if __name__ == "__main__":
    main()
