"""Each task's budget, from its calibration cell: SBX's SAC on the env's reward up to 300k steps."""

from __future__ import annotations

from pathlib import Path

from grid.cells import CALIBRATION_TARGET, cell_name, finished, in_progress_dir

BUDGET_TASKS = ["hammer-v3", "drawer-open-v3", "button-press-v3", "assembly-v3", "reach-v3", "door-close-v3",
                "push-v3", "door-open-v3"]  # the paper's eight (its button task is button-press-topdown)
# the calibration: SBX's SAC on the env's reward, up to 300k steps, stopped at the first evaluation at the target
BUDGET_MAX, BUDGET_METHOD = 300_000, "env+sbx+stop0.8"
BUDGET_START, BUDGET_END = "<!-- metaworld-budgets:start -->", "<!-- metaworld-budgets:end -->"


def task_budgets(results: Path) -> dict[str, dict]:
    """
    Each task's budget from its calibration cell (finished, or its evaluations so far): the first evaluation whose
    any-step success reaches the calibration target (where the run stops), or ``BUDGET_MAX`` where a run that
    never reaches it ends (``None`` while a run that has not reached it is still going, or has not started).
    """
    from sb3_rank2reward.training.policy_eval import read_eval_csv

    budgets = {}
    for task in BUDGET_TASKS:
        kept = results / cell_name(BUDGET_MAX, task, BUDGET_METHOD, 0)
        done = finished(kept, BUDGET_MAX)
        csv = kept / "eval.csv" if done else in_progress_dir(kept) / "eval.csv"
        rows = read_eval_csv(csv) if csv.is_file() else []
        first = next((r for r in rows if r["success_any"] >= CALIBRATION_TARGET), None)
        budget = int(first["timesteps"]) if first else (BUDGET_MAX if done else None)
        at = first or (rows[-1] if rows else None)
        budgets[task] = {
            "budget": budget, "reached": first is not None, "finished": done,
            "evaluated_to": int(rows[-1]["timesteps"]) if rows else 0,
            "success_any_at_budget": None if at is None else at["success_any"],
            "true_return_at_budget": None if at is None else at["true_return"],
            "best_success_any": max((r["success_any"] for r in rows), default=None)}
    return budgets
