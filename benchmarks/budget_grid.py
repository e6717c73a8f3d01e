"""
Meta-World at each task's budget: the report of the budget grid (benchmarks/metaworld_budget_queue.txt), made
from its committed cells alone, so that it can be rerun on any machine as the cells land.

    python benchmarks/budget_grid.py

Writes each task's budget (its calibration: SBX's SAC on the env's reward, seed 0, the first evaluation with
any-step success >= 0.8, or 300k) to benchmarks/results/metaworld_budgets.json, and the grid at those budgets to
benchmarks/results/metaworld_budget_grid.json: per task and method, true return and success at any step at the
last evaluation, the best evaluation of each run (keeping the goal), Rank2Reward against GAIL and against the
authors' recipe beside the paper's verdict, and the issue's three targets. Figures of true return over training
(mean and min-max over seeds, the env oracle beside) go to docs/images/. The tables go into docs/benchmarks.md
and the verdict table into the README.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from docs_block import write_docs_block
from grid.budgets import BUDGET_END, BUDGET_MAX, BUDGET_METHOD, BUDGET_START, task_budgets
from grid.cells import CALIBRATION_TARGET, cell_name, finished
from grid.report import README, at_budget, mean_std, plot_seed_band, save_figure, verdict

R2R, GAIL, ENV = "rank2reward+horizon+sbx+overlap", "gail+horizon+sbx+overlap", "env+sbx"
AUTHORS = "rank2reward+horizon+sbx+authors+overlap"
# D's heads 32 x 256 and 16 x 256: fresh rewards at 1M in a fifth and a sixth of the default's time
NARROW_D = ("rank2reward+horizon+sbx+overlap+dhead32x256", "rank2reward+horizon+sbx+overlap+dhead16x256")
METHODS = (R2R, GAIL, AUTHORS, *NARROW_D, ENV)
SEEDS = (0, 1, 2)
JUDGED_SEEDS = 2  # a comparison of two methods (ahead, level, behind; the oracle's share) needs this many of each
PAPER_VERDICT = {  # Rank2Reward against GAIL in the paper's figure of the eight tasks
    "hammer-v3": "ahead", "drawer-open-v3": "ahead", "button-press-v3": "ahead", "assembly-v3": "ahead",
    "reach-v3": "level", "door-close-v3": "level", "push-v3": "behind", "door-open-v3": "behind"}
PAPER_WINS = [task for task, said in PAPER_VERDICT.items() if said == "ahead"]
ORACLE_SHARE, KEEP_SHARE, MIN_WINS = 0.8, 0.8, 3  # the targets: fixed before the cells ran
GRID_START, GRID_END = "<!-- metaworld-budget-grid:start -->", "<!-- metaworld-budget-grid:end -->"
CLAIMS_START, CLAIMS_END = "<!-- budget-claims:start -->", "<!-- budget-claims:end -->"
WORDS = {"ahead": "ahead", "behind": "behind", "within the spread": "level"}


def runs(results: Path, task: str, method: str, budget: int) -> dict[int, list[dict]]:
    """
    The evaluations of each finished seed of ``method`` on ``task`` at ``budget``, by seed. The env oracle's seed 0
    is the task's calibration run up to the budget: the same command, whose prefix is what a run of the budget gives.
    """
    from sb3_rank2reward.training.policy_eval import read_eval_csv

    found = {}
    for seed in SEEDS:
        cell = results / cell_name(budget, task, method, seed)
        if method == ENV and seed == 0:
            cell = results / cell_name(BUDGET_MAX, task, BUDGET_METHOD, 0)
            if finished(cell, BUDGET_MAX):
                found[seed] = at_budget(read_eval_csv(cell / "eval.csv"), budget)
        elif finished(cell, budget):
            found[seed] = read_eval_csv(cell / "eval.csv")
    return found


def summary(curves: dict[int, list[dict]]) -> dict[str, Any]:
    """A method's seeds on one task: the last evaluation's return and success, each run's best, keeping the goal."""
    last = [c[-1] for c in curves.values()]
    best = [max(r["success_any"] for r in c) for c in curves.values()]
    return {"seeds": list(curves), "true_return": [r["true_return"] for r in last],
            "success_any": [r["success_any"] for r in last], "success_final": [r["success_final"] for r in last],
            "best_success_any": best,
            "best_step": [int(max(c, key=lambda r: r["success_any"])["timesteps"]) for c in curves.values()],
            # D's accuracy on held-out expert frames and on the policy's (NaN for the env oracle, which has no D)
            "disc_acc_expert": [r.get("disc_acc_expert", float("nan")) for r in last],
            "disc_acc_policy": [r.get("disc_acc_policy", float("nan")) for r in last]}


def keeps_goal(s: dict[str, Any]) -> bool | None:
    """Success at the last evaluation >= KEEP_SHARE x the best (means over seeds); None where it never succeeds."""
    best = float(np.mean(s["best_success_any"]))
    return None if best == 0 else float(np.mean(s["success_any"])) >= KEEP_SHARE * best


def task_report(results: Path, task: str, budget: int) -> dict[str, Any]:
    """Every method's summary on ``task`` at ``budget``, and the verdicts where both sides have JUDGED_SEEDS seeds
    or more."""
    methods = {m: summary(c) for m in METHODS if (c := runs(results, task, m, budget))}
    entry: dict[str, Any] = {"task": task, "budget": budget, "paper": PAPER_VERDICT[task], "methods": methods}

    def judged(other: str) -> bool:
        return all(m in methods and len(methods[m]["seeds"]) >= JUDGED_SEEDS for m in (R2R, other))

    for other, key in ((GAIL, "against_gail"), (AUTHORS, "against_authors")):
        if judged(other):
            entry[key] = WORDS[verdict(np.array(methods[R2R]["true_return"]), np.array(methods[other]["true_return"]))]
    if judged(ENV):
        ours, oracle = (float(np.mean(methods[m]["success_any"])) for m in (R2R, ENV))
        entry["oracle_share_met"] = ours >= ORACLE_SHARE * oracle
    if R2R in methods:
        entry["keeps_goal"] = keeps_goal(methods[R2R])
    return entry


def targets(entries: list[dict[str, Any]]) -> list[str]:
    """The three targets on the paper's four winning tasks (keeping the goal: on every task), as far as measured."""
    wins = [e for e in entries if e["task"] in PAPER_WINS]
    ahead = [e["task"] for e in wins if e.get("against_gail") == "ahead"]
    judged = [e["task"] for e in wins if "against_gail" in e]
    share = [e["task"] for e in wins if e.get("oracle_share_met")]
    share_judged = [e["task"] for e in wins if "oracle_share_met" in e]
    kept = [e for e in entries if e.get("keeps_goal") is not None]
    lost = [e["task"] for e in kept if not e["keeps_goal"]]
    # a task whose Rank2Reward cells are not all in yet may still change its verdict
    partial = {e["task"]: n for e in kept if (n := len(e["methods"][R2R]["seeds"])) < len(SEEDS)}
    lost_where = ", ".join(f"{task} ({partial[task]} of {len(SEEDS)} seeds)" if task in partial else task
                           for task in lost)

    def state(count: int, judged_count: int) -> str:
        if count >= MIN_WINS:
            return "**met**"
        return "missed" if judged_count - count > len(PAPER_WINS) - MIN_WINS else "open"

    return [
        f"- Ahead of GAIL on true return beyond the spread on >= {MIN_WINS} of the paper's four: {len(ahead)} of "
        f"{len(judged)} judged ({', '.join(ahead) or 'none'}): {state(len(ahead), len(judged))}.",
        f"- Success at any step at the budget >= {ORACLE_SHARE}x the oracle's on >= {MIN_WINS} of the four: "
        f"{len(share)} of {len(share_judged)} judged ({', '.join(share) or 'none'}): "
        f"{state(len(share), len(share_judged))}.",
        f"- Keeping the goal (last evaluation >= {KEEP_SHARE}x the best, means over seeds) on every task where "
        f"Rank2Reward succeeds: {len(kept) - len(lost)} of {len(kept)} "
        + (f"(lost on {lost_where}): missed{' so far' if set(lost) <= set(partial) else ''}." if lost
           else "so far." if kept else "(none judged yet)."),
    ]


def tables(entries: list[dict[str, Any]], budgets: dict[str, dict]) -> tuple[str, str]:
    """The docs' tables (every method, then the verdicts and targets) and the README's verdict table."""
    waiting = [t for t, b in budgets.items() if b["budget"] is None]
    if not entries:
        known = [f"{t} {b['budget']:,}" for t, b in budgets.items() if b["budget"] is not None]
        text = (f"No task has its cells yet. Budgets set: {', '.join(known) or 'none'}; not set yet (calibration "
                f"running or not started): {', '.join(waiting) or 'none'}.")
        return text, text
    lines = ["Each task at its budget, SBX's SAC from state, `train`'s defaults otherwise; 10 evaluation episodes "
             "every 5000 steps. Mean ± std over seeds at the last evaluation; best: each run's best evaluation "
             "(success at any step), whose share the last keeps is *keeping the goal*; D's accuracy at the last "
             "evaluation, mean over seeds.", "",
             "| task | budget | method | seeds | true return | success at any step | at the final step | best "
             "evaluation | kept | D's accuracy, expert / policy |", "|---|---|---|---|---|---|---|---|---|---|"]
    for e in entries:
        for method, s in e["methods"].items():
            best = float(np.mean(s["best_success_any"]))
            kept = "—" if best == 0 else f"{np.mean(s['success_any']) / best:.2f}"
            accuracy = np.array([s["disc_acc_expert"], s["disc_acc_policy"]], float)
            disc = "—" if np.isnan(accuracy).all() else " / ".join(f"{np.nanmean(a):.2f}" for a in accuracy)
            lines.append(f"| {e['task']} | {e['budget']:,} | {method} | {len(s['seeds'])} | "
                         f"{mean_std(np.array(s['true_return']), 0)} | {mean_std(np.array(s['success_any']))} | "
                         f"{mean_std(np.array(s['success_final']))} | {mean_std(np.array(s['best_success_any']))} | "
                         f"{kept} | {disc} |")
    if waiting:
        lines += ["", f"Budget not set yet (calibration running or not started): {', '.join(waiting)}."]
    verdicts = ["| task | budget | the paper | ours: Rank2Reward against GAIL, true return | Rank2Reward / GAIL / "
                "env oracle, true return | against the authors' recipe |", "|---|---|---|---|---|---|"]
    for e in entries:
        returns = " / ".join(mean_std(np.array(e["methods"][m]["true_return"]), 0) if m in e["methods"] else "—"
                             for m in (R2R, GAIL, ENV))
        verdicts.append(f"| {e['task']} | {e['budget']:,} | {e['paper']} | {e.get('against_gail', 'not judged')} | "
                        f"{returns} | {e.get('against_authors', 'not judged')} |")
    judged = "\n".join([*verdicts, "", "Targets, fixed before the cells ran:", *targets(entries)])
    not_run = [t for t in PAPER_VERDICT if t not in {e["task"] for e in entries}]
    readme = judged + ("" if not not_run else f"\n\nNot run yet: {', '.join(not_run)}.")
    heading = (f"Against GAIL and the authors' recipe (judged with {JUDGED_SEEDS} seeds or more of each, as the "
               "oracle's share is; ahead / behind: the means differ by more than the two stds together):")
    return "\n".join([*lines, "", heading, "", judged]), readme


def plot(entry: dict[str, Any], results: Path) -> str:
    """
    Over training, mean and min-max over seeds, each method with the env oracle beside it: true return (the
    paper's figure), success at any step (finding the goal and keeping it) and D's accuracy on the policy's states
    (a D near 1 there has saturated: its term no longer tells the policy's states apart).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13.5, 3.2))
    for index, method in enumerate(entry["methods"]):
        curves = list(runs(results, entry["task"], method, entry["budget"]).values())
        style = {"label": f"{method} ({len(curves)} seeds)", "linestyle": "--" if method == ENV else "-",
                 "color": f"C{index}"}
        plot_seed_band(axes[0], curves, "true_return", **style)
        plot_seed_band(axes[1], curves, "success_any", **style)
        if method != ENV and all("disc_acc_policy" in r for c in curves for r in c):  # the oracle has no D
            plot_seed_band(axes[2], curves, "disc_acc_policy", **style)
    title = f"{entry['task']}, budget {entry['budget']:,}"
    axes[0].set(title=title, xlabel="environment steps", ylabel="true return")
    axes[1].set(title=title, xlabel="environment steps", ylabel="success at any step", ylim=(-0.05, 1.05))
    axes[2].set(title=title, xlabel="environment steps", ylabel="D's accuracy on the policy's states",
                ylim=(0.45, 1.02))
    axes[0].legend(fontsize=7)
    return save_figure(fig, f"metaworld_budget_{entry['task']}.png")


def budgets_table(budgets: dict[str, dict]) -> str:
    """The calibration's table: each task's budget, how it was set, and the success and return there."""
    def shown(value: float | None, form: str) -> str:
        return "—" if value is None else form.format(value)

    lines = [f"SBX's SAC on the env's own reward from state, seed 0, up to {BUDGET_MAX:,} steps, 10 evaluation "
             f"episodes every 5000 steps. A task's budget is its first evaluation with success at any step >= "
             f"{CALIBRATION_TARGET}, or {BUDGET_MAX:,} where the run ends without one.", "",
             "| task | budget | how it was set | success at any step there (unfinished: at the last evaluation) | "
             "true return there | evaluated to |",
             "|---|---|---|---|---|---|"]
    for task, b in budgets.items():
        how = ("first evaluation >= 0.8" if b["reached"] else "never reached: the cap" if b["finished"]
               else "unfinished, not reached yet" if b["evaluated_to"] else "not run yet")
        cells = [shown(b["budget"], "{:,}"), how, shown(b["success_any_at_budget"], "{:.1f}"),
                 shown(b["true_return_at_budget"], "{:.0f}"), f"{b['evaluated_to']:,}"]
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(results: Path) -> None:
    budgets = task_budgets(results)
    calibration = budgets_table(budgets)
    (results.parent / "metaworld_budgets.json").write_text(json.dumps(
        {"target": CALIBRATION_TARGET, "max_steps": BUDGET_MAX, "method": BUDGET_METHOD, "tasks": budgets}, indent=2))
    write_docs_block(BUDGET_START, BUDGET_END, calibration, "### Calibration: each task's budget")
    entries = [task_report(results, task, b["budget"]) for task, b in budgets.items() if b["budget"] is not None]
    entries = [e for e in entries if any(m != ENV for m in e["methods"])]  # a task with a learned reward's cells
    grid, readme = tables(entries, budgets)
    figures = "".join(f"\n\n![{e['task']}](images/{plot(e, results)})" for e in entries)
    (results.parent / "metaworld_budget_grid.json").write_text(json.dumps(
        {"methods": METHODS, "seeds": SEEDS, "targets": {"oracle_share": ORACLE_SHARE, "keep_share": KEEP_SHARE,
                                                         "min_wins": MIN_WINS}, "tasks": entries}, indent=2))
    write_docs_block(GRID_START, GRID_END, grid + figures, "### The grid at each task's budget")
    if entries:  # the README's learning claims become this grid's once a task has its cells
        write_docs_block(CLAIMS_START, CLAIMS_END, readme, "## Where the learning claims stand", README)
    print(calibration, grid, sep="\n\n")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--results", type=Path, default=Path("benchmarks/results/metaworld"),
                        help="the committed cells (the grid's --results)")
    main(parser.parse_args().results.resolve())
