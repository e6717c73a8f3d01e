"""
What each learner's step costs on this CPU: `sb3-r2r train` on the env's own reward (no rendering), one process,
one thread, reach-v3, SB3's SAC beside SBX's SAC, TQC and CrossQ, side by side in one invocation (each run is
`step_cost.py`'s throughput run with another `--algo`), in rounds so that a change of load reaches every
learner alike.

    python studies/sbx_learners/sbx_learners.py   # writes studies/sbx_learners/result.json

Their sample efficiency is the budget grid's `+crossq` calibration cells (benchmarks/metaworld_budget_queue.txt).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))  # step_cost, a suite script

from step_cost import throughput  # type: ignore[import-not-found, unused-ignore]

ALGOS = ("sac", "sbx-sac", "sbx-tqc", "sbx-crossq")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--learning-starts", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("studies/sbx_learners/result.json"))
    args = parser.parse_args()
    args.ranker = args.expert = None  # the env's reward: no ranker, no expert videos
    torch.set_num_threads(1)
    result: dict = {"task": "reach-v3", "threads": 1, "steps": args.steps, "learning_starts": args.learning_starts,
                    "load_average_before": os.getloadavg(), "runs": {algo: [] for algo in ALGOS}}
    for _ in range(args.rounds):
        for algo in ALGOS:
            run = throughput(args, "env", algo=algo)
            result["runs"][algo].append(run)
            print(f"{algo}: {run['learning_steps_per_second']:.1f} steps/s after the random steps", flush=True)
    result["load_average_after"] = os.getloadavg()
    base = np.median([r["learning_steps_per_second"] for r in result["runs"]["sac"]])
    result["median_learning_steps_per_second"] = {
        algo: float(np.median([r["learning_steps_per_second"] for r in runs])) for algo, runs in result["runs"].items()}
    result["ratio_to_sb3_sac"] = {algo: v / base for algo, v in result["median_learning_steps_per_second"].items()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["ratio_to_sb3_sac"], indent=2))


if __name__ == "__main__":
    main()
