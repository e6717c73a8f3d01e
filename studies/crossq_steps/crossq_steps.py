"""
Do SBX's CrossQ and TQC pay on this CPU? A learner pays where it reaches the calibration's success (any-step
success >= 0.8 at an evaluation) in fewer steps than SBX's SAC by more than its step costs over SAC's. From the
budget grid's committed calibration cells (``env+sbx+stop0.8`` to 300k; ``env+crossq+stop0.8`` and
``env+tqc+stop0.8`` capped at SAC's budget) and the steps/s of the learners measured side by side in
``studies/sbx_learners/result.json``.

    python studies/crossq_steps/crossq_steps.py   # writes studies/crossq_steps/result.json
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

TASKS = {"reach-v3": 95_000, "door-close-v3": 50_000}  # each learner's cap: SBX SAC's budget there
LEARNERS = {"crossq": "sbx-crossq", "tqc": "sbx-tqc"}  # the grid's variant -> train's --algo (sbx_learners' run)
SUCCESS = 0.8


def evaluations(eval_csv: Path) -> list[tuple[int, float, float]]:
    """Each evaluation's steps, any-step success and true return."""
    with open(eval_csv) as f:
        return [(int(float(r["timesteps"])), float(r["success_any"]), float(r["true_return"]))
                for r in csv.DictReader(f)]


def first_success(rows: list[tuple[int, float, float]]) -> int | None:
    """The first evaluation (in steps) with any-step success >= 0.8; ``None``: none."""
    return next((steps for steps, success, _ in rows if success >= SUCCESS), None)


def learner_entry(sac_rows: list[tuple[int, float, float]], rows: list[tuple[int, float, float]],
                  cost: float) -> dict[str, Any]:
    """
    One run of a learner against SAC's: when each reaches success, both true returns at its last evaluation.

    :param sac_rows: SAC's evaluations (:func:`evaluations`) on the task
    :param rows: the learner's
    :param cost: the learner's step cost over SAC's (seconds a step, on this CPU)
    """
    sac_at, its_at, its_last = first_success(sac_rows), first_success(rows), rows[-1][0]
    entry: dict[str, Any] = {"first_success": its_at, "last_evaluation": its_last,
                             "true_return_last": rows[-1][2],
                             "sac_true_return_there": next(r for steps, _, r in sac_rows if steps == its_last)}
    if its_at is None or sac_at is None:
        entry["verdict"] = f"does not pay: no success >= {SUCCESS} by SAC's budget ({its_last:,} steps)"
    else:
        entry["steps_ratio_sac_over_learner"] = sac_at / its_at
        entry["verdict"] = (f"{'pays' if sac_at / its_at > cost else 'does not pay'}: {sac_at / its_at:.2f}x "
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
    out: dict[str, Any] = {"success": SUCCESS, "learners": {}}
    for variant, algo in LEARNERS.items():
        cost = learning_steps_per_second(learners, "sbx-sac") / learning_steps_per_second(learners, algo)
        found: dict[str, Any] = {"algo": algo, "step_cost_over_sac": cost, "tasks": {}}
        out["learners"][variant] = found
        for task, cap in TASKS.items():
            sac = args.results / "steps300000" / task / "env+sbx+stop0.8" / "seed0" / "eval.csv"
            seeds = sorted((args.results / f"steps{cap}" / task / f"env+{variant}+stop0.8").glob("seed*/result.json"))
            if not (sac.is_file() and seeds):
                found["tasks"][task] = "not run"
                continue
            sac_rows = evaluations(sac)
            found["tasks"][task] = {"sac_first_success": first_success(sac_rows), "runs": {}}
            for seed in seeds:  # each finished seed against SAC's seed 0 (its budget)
                entry = learner_entry(sac_rows, evaluations(seed.parent / "eval.csv"), cost)
                found["tasks"][task]["runs"][seed.parent.name] = entry
                print(variant, task, seed.parent.name, entry, flush=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    tmp.replace(args.out)
