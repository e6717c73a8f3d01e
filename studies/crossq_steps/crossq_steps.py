"""
Does SBX's CrossQ pay on this CPU? It pays where it reaches the calibration's success (any-step success >= 0.8
at an evaluation) in fewer steps than SBX's SAC by more than its step costs over SAC's. From the budget grid's
committed calibration cells (``env+sbx+stop0.8`` to 300k, ``env+crossq+stop0.8`` capped at SAC's budget) and
the steps/s of both learners measured side by side in ``studies/sbx_learners/result.json``.

    python studies/crossq_steps/crossq_steps.py   # writes studies/crossq_steps/result.json
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

TASKS = {"reach-v3": 95_000, "door-close-v3": 50_000}  # CrossQ's cap: SBX SAC's budget there
SUCCESS = 0.8


def evaluations(eval_csv: Path) -> list[tuple[int, float, float]]:
    """Each evaluation's steps, any-step success and true return."""
    with open(eval_csv) as f:
        return [(int(float(r["timesteps"])), float(r["success_any"]), float(r["true_return"]))
                for r in csv.DictReader(f)]


def first_success(rows: list[tuple[int, float, float]]) -> int | None:
    """The first evaluation (in steps) with any-step success >= 0.8; ``None``: none."""
    return next((steps for steps, success, _ in rows if success >= SUCCESS), None)


def crossq_entry(sac_rows: list[tuple[int, float, float]], crossq_rows: list[tuple[int, float, float]],
                 cost: float) -> dict[str, Any]:
    """One CrossQ run against SAC's: when each reaches success, both true returns at CrossQ's last evaluation."""
    sac_at, crossq_at, crossq_last = first_success(sac_rows), first_success(crossq_rows), crossq_rows[-1][0]
    entry: dict[str, Any] = {"crossq_first_success": crossq_at, "crossq_last_evaluation": crossq_last,
                             "crossq_true_return_last": crossq_rows[-1][2],
                             "sac_true_return_there": next(r for steps, _, r in sac_rows if steps == crossq_last)}
    if crossq_at is None or sac_at is None:
        entry["verdict"] = f"does not pay: no success >= {SUCCESS} by SAC's budget ({crossq_last:,} steps)"
    else:
        entry["steps_ratio_sac_over_crossq"] = sac_at / crossq_at
        entry["verdict"] = (f"{'pays' if sac_at / crossq_at > cost else 'does not pay'}: {sac_at / crossq_at:.2f}x "
                            f"fewer steps, against a step {cost:.2f}x as costly")
    return entry


def learning_steps_per_second(learners: dict, algo: str) -> float:
    return float(np.mean([run["learning_steps_per_second"] for run in learners["runs"][algo]]))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--results", type=Path, default=Path("benchmarks/results/metaworld"))
    parser.add_argument("--learners", type=Path, default=Path("studies/sbx_learners/result.json"))
    parser.add_argument("--out", type=Path, default=Path("studies/crossq_steps/result.json"))
    args = parser.parse_args()
    learners = json.loads(args.learners.read_text())
    cost = learning_steps_per_second(learners, "sbx-sac") / learning_steps_per_second(learners, "sbx-crossq")
    out: dict[str, Any] = {"crossq_step_cost_over_sac": cost, "success": SUCCESS, "tasks": {}}
    for task, cap in TASKS.items():
        sac = args.results / "steps300000" / task / "env+sbx+stop0.8" / "seed0" / "eval.csv"
        seeds = sorted((args.results / f"steps{cap}" / task / "env+crossq+stop0.8").glob("seed*/result.json"))
        if not (sac.is_file() and seeds):
            out["tasks"][task] = "not run"
            continue
        sac_rows = evaluations(sac)
        out["tasks"][task] = {"sac_first_success": first_success(sac_rows), "crossq": {}}
        for seed in seeds:  # each finished CrossQ seed against SAC's seed 0 (its budget)
            crossq_rows = evaluations(seed.parent / "eval.csv")
            entry = crossq_entry(sac_rows, crossq_rows, cost)
            out["tasks"][task]["crossq"][seed.parent.name] = entry
            print(task, seed.parent.name, entry, flush=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    tmp.replace(args.out)
