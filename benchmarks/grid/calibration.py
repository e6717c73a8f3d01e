"""The 65k grid's calibration of its budget: the env oracle on reach-v3 over seeds, run and reported."""

from __future__ import annotations

import argparse
import json
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from docs_block import write_docs_block

from grid.cells import CALIBRATION_TARGET, CALIBRATION_TASK, finished, keep_result, sb3_r2r, take_lock

CAL_START, CAL_END = "<!-- metaworld-calibration:start -->", "<!-- metaworld-calibration:end -->"


def calibration(args: argparse.Namespace) -> None:
    """The env oracle on reach-v3 over the seeds; the budget is its first evaluation at >= 80% any-step success."""
    name = Path("calibration") / CALIBRATION_TASK / "env"
    if not args.report:
        with ThreadPoolExecutor(args.workers) as pool:
            for future in [pool.submit(run_calibration_seed, name / f"seed{s}", s, args) for s in args.seeds]:
                future.result()
    from sb3_rank2reward.training.policy_eval import read_eval_csv

    curves = [read_eval_csv(args.results / name / f"seed{s}" / "eval.csv") for s in args.seeds]
    curves = [c for c in curves if c]
    if not curves:
        print("no calibration run has evaluated yet")
        return
    n = min(len(c) for c in curves)
    rows = ["| steps | " + " | ".join(f"seed {s}" for s in args.seeds[: len(curves)]) + " | mean |",
            "|---|" + "---|" * (len(curves) + 1)]
    budget = None
    for i in range(n):
        values = np.array([c[i]["success_any"] for c in curves])
        steps = int(curves[0][i]["timesteps"])
        rows.append(f"| {steps} | " + " | ".join(f"{v:.1f}" for v in values) + f" | {values.mean():.2f} |")
        if budget is None and len(curves) == len(args.seeds) and values.mean() >= CALIBRATION_TARGET:
            budget = steps
    verdict = (f"Budget: **{budget} steps**, the first evaluation at which the mean any-step success over the "
               f"{len(curves)} seeds reaches {CALIBRATION_TARGET:.0%}." if budget else
               f"No evaluation so far reaches {CALIBRATION_TARGET:.0%} mean any-step success.")
    text = (f"SAC with the environment's own reward on {CALIBRATION_TASK} from state, success at any step over 10 "
            "evaluation episodes:\n\n" + "\n".join(rows) + "\n\n" + verdict)
    print(text)
    (args.results.parent / "metaworld_calibration.json").write_text(json.dumps(
        {"task": CALIBRATION_TASK, "target": CALIBRATION_TARGET, "budget": budget,
         "success_any": [[r["success_any"] for r in c] for c in curves],
         "timesteps": [r["timesteps"] for r in curves[0]]}, indent=2))
    write_docs_block(CAL_START, CAL_END, text, "### Calibration of the budget")


def run_calibration_seed(name: Path, seed: int, args: argparse.Namespace) -> None:
    run, kept = args.root / name, args.results / name
    if finished(kept, args.steps) or not take_lock(run):
        return
    try:
        sb3_r2r(["train", "--env", CALIBRATION_TASK, "--method", "env", "--seed", str(seed), "--steps",
                 str(args.steps), "--eval-freq", "5000", "--eval-episodes", "10", "--checkpoint-freq", "5000",
                 "--threads", "1", "--out", str(run), "--resume"], log=run / "train.log")
        keep_result(run, kept)
    except subprocess.CalledProcessError:
        print(f"calibration seed {seed}: FAILED, see {run / 'train.log'}", flush=True)
    finally:
        (run / ".lock").unlink(missing_ok=True)
