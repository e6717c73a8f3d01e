"""
Does the 2-core grid get more steps done with one overlapped camera-reward run, or with two plain ones at once?

Side by side in one invocation, on one of the budget grid's tasks (button-press-v3 by default), rank2reward on
the ranker's trunk, SBX's SAC (`--algo sbx-sac`, one XLA thread), `benchmarks/step_cost.py`'s throughput run (no
evaluation, no checkpoint):

1. one run with `--vec-env subproc --overlap` (its learner and its sub-environment: both cores);
2. ``--processes`` runs at once, each a plain one-process run of its own (one core each);
3. ``--processes`` overlapped runs at once (two processes each, on the same two cores): the overlap's learning
   (the policy that acts one gradient step behind) with the cores kept as busy as in 2;
4. layouts 1 and 2 with SB3's SAC, the grid's other learner.

    python studies/grid_throughput/throughput.py --ranker ~/sb3-r2r-runs/rankers/button-press-v3-bce \
        --expert ~/sb3-r2r-runs/videos/button-press-v3-horizon/train --out studies/grid_throughput/result.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("NPROC", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import step_cost  # type: ignore[import-not-found, unused-ignore]  # in benchmarks/, on the path above
import torch


def at_once(args: argparse.Namespace, algo: str, overlap: bool = False) -> dict[str, Any]:
    """Steps/s of ``--processes`` runs started together, each its own process(es) on one thread."""
    command = [sys.executable, __file__, "--task", args.task, "--ranker", str(args.ranker),
               "--expert", str(args.expert), "--steps", str(args.steps), "--learning-starts", str(args.learning_starts),
               "--worker", algo, *(["--worker-overlap"] if overlap else [])]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "LP_NUM_THREADS": "1", "NPROC": "1"}
    procs = [subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env) for _ in range(args.processes)]
    runs = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    if any(p.returncode for p in procs):
        raise SystemExit(f"a worker failed: return codes {[p.returncode for p in procs]}")
    return {"runs": runs, "learning_steps_per_second_total": sum(r["learning_steps_per_second"] for r in runs),
            "steps_per_second_total": sum(r["steps_per_second"] for r in runs)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    step_cost.add_run_options(parser, "a ranker of --task fitted on 84x84 corner2 videos", "its training videos")
    parser.add_argument("--task", default="button-press-v3", help="the Meta-World task the runs learn")
    parser.add_argument("--processes", type=int, default=2, help="plain runs at once (one per core)")
    parser.add_argument("--worker", choices=["sac", "sbx-sac"], help=argparse.SUPPRESS)  # one run of at_once's
    parser.add_argument("--worker-overlap", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=Path("studies/grid_throughput/result.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    step_cost.TASK = args.task  # the task of step_cost's runs (its config reads the module's TASK)
    if args.worker:
        print(json.dumps(step_cost.throughput(args, "rank2reward", "trunk", args.worker_overlap, args.worker)))
        return
    result: dict[str, Any] = {"task": args.task, "steps": args.steps, "learning_starts": args.learning_starts,
                              "processes": args.processes, "load_average_before": os.getloadavg()}
    for algo in ("sbx-sac", "sac"):
        overlapped = step_cost.throughput(args, "rank2reward", "trunk", True, algo)
        print(f"{algo} overlapped: {overlapped['learning_steps_per_second']:.1f} steps/s", flush=True)
        together = at_once(args, algo)
        print(f"{algo} {args.processes} at once: {together['learning_steps_per_second_total']:.1f} steps/s",
              flush=True)
        result[algo] = {"overlapped": overlapped, "at_once": together,
                        "ratio_at_once_to_overlapped": together["learning_steps_per_second_total"]
                        / overlapped["learning_steps_per_second"]}
        if algo == "sbx-sac":
            both = at_once(args, algo, overlap=True)
            print(f"{algo} {args.processes} overlapped at once: {both['learning_steps_per_second_total']:.1f} "
                  "steps/s", flush=True)
            result[algo]["overlapped_at_once"] = both
            result[algo]["ratio_overlapped_at_once_to_overlapped"] = (both["learning_steps_per_second_total"]
                                                                      / overlapped["learning_steps_per_second"])
    result["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
