"""The 65k grid's report: its table, Rank2Reward against GAIL, how quickly, the README's claims and the figures."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from docs_block import BENCHMARKS_PAGE, write_docs_block

from grid.cells import finished, kept_cell
from sb3_rank2reward.envs.metaworld import DEFAULT_EPISODE_STEPS as EPISODE_STEPS  # Meta-World episodes in `train`

README = Path("README.md")  # where the learning claims are summed up
GRID_HEADING = "####"  # sections under "### The grid", the last of the page


def mean_std(values: np.ndarray, digits: int = 2) -> str:
    return f"{values.mean():.{digits}f} ± {values.std():.{digits}f}"


def finished_seeds(results: Path, steps: int, task: str, method: str, seeds: list[int]) -> list[int]:
    """The seeds, of ``seeds``, whose kept cell of ``method`` on ``task`` has finished its ``steps``."""
    return [s for s in seeds if finished(kept_cell(results, steps, task, method, s), steps)]


def read_cells(results: Path, steps: int, tasks: list[str], methods: list[str], seeds: list[int]) -> dict:
    """The evaluation curves of the finished cells, per (task, method), in the order of :func:`finished_seeds`."""
    from sb3_rank2reward.training.policy_eval import read_eval_csv

    return {(task, method): [read_eval_csv(kept_cell(results, steps, task, method, s) / "eval.csv")
                             for s in finished_seeds(results, steps, task, method, seeds)]
            for task in tasks for method in methods}


def at_budget(curve: list[dict], budget: int) -> list[dict]:
    """The evaluations up to ``budget`` steps: what a run of ``budget`` steps reports (a longer run's prefix)."""
    return [row for row in curve if row["timesteps"] <= budget]


def report(args: argparse.Namespace, write: bool = True) -> None:
    """
    The table of the kept cells of ``args``' tasks, methods and seeds; with ``write``, also its json, figures and
    docs block. A grid run in pieces prints its piece's table only: written, it would replace the whole grid's.
    """
    budget = args.at or args.steps
    cells = read_cells(args.results, args.steps, args.tasks, args.methods, args.seeds)
    cells = {key: [at_budget(c, budget) for c in curves] for key, curves in cells.items()}
    results = []
    prefix = "" if budget == args.steps else (f" (the evaluation at {budget} steps of runs of {args.steps}: no run "
                                              "reaches a full replay buffer, so it is what a run of that length gives)")
    lines = [f"SAC from state, {budget} environment steps{prefix}, 150-step episodes, 10 evaluation episodes from "
             "fixed start states. Mean ± std over seeds, per-seed values in brackets. "
             "Success at any step is Meta-World's convention; the paper reports return; last 3 evals is its mean over "
             "the last three evaluations (10k steps), steadier than one. D's accuracies are those "
             "of its last update (training batches); D term is the discriminator's part of the learned return "
             "(learned minus ranking return) per step of the evaluation episodes, so a D that has gone flat "
             "shows as 0; corr is the Pearson correlation of learned and true return over each run's "
             "evaluations (mean over seeds).", "",
             "| task | method | seeds | success (any step) | last 3 evals | success (final step) | true return | "
             "D acc expert / policy | D term | corr(learned, true) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for (task, method), curves in cells.items():
        seeds = finished_seeds(args.results, args.steps, task, method, args.seeds)  # read_cells' order
        if not curves:
            row = missing_row(task, method, bool(cells.get((task, f"{method}+horizon"))))
            if row:
                lines.append(row)
            continue
        last = [c[-1] for c in curves]
        anyst = np.array([r["success_any"] for r in last])
        # success at one evaluation swings by 0.3 between neighbours: the mean of the last three is steadier
        last3 = np.array([np.mean([r["success_any"] for r in c[-3:]]) for c in curves])
        final = np.array([r["success_final"] for r in last])
        ret = np.array([r["true_return"] for r in last])
        acc_e = np.array([r.get("disc_acc_expert", np.nan) for r in last])
        acc_p = np.array([r.get("disc_acc_policy", np.nan) for r in last])
        corr = np.array([np.corrcoef([r["learned_return"] for r in c], [r["true_return"] for r in c])[0, 1]
                         if len(c) > 2 and method != "env" else np.nan for c in curves])
        disc = "—" if np.isnan(acc_e).all() else f"{np.nanmean(acc_e):.2f} / {np.nanmean(acc_p):.2f}"
        d_term = np.array([(r["learned_return"] - r.get("ranking_return", 0.0)) / EPISODE_STEPS for r in last])
        speed = [r["timesteps"] / r["wall_seconds"] for r in last if r.get("wall_seconds", 0) > 0]
        # how quickly, as the paper's learning curves show it: the return over the whole run (the area under its
        # curve, per evaluation) and the first evaluation with any success (None: none within the budget)
        over_run = np.array([np.mean([r["true_return"] for r in c]) for c in curves])
        first = [next((int(r["timesteps"]) for r in c if r["success_any"] > 0), None) for c in curves]
        lines.append(f"| {task} | {method} | {len(curves)} | {mean_std(anyst)} [{', '.join(f'{v:.1f}' for v in anyst)}]"
                     f" | {mean_std(last3)} | {mean_std(final)} | {mean_std(ret, 0)} | {disc} | "
                     f"{'—' if np.isnan(acc_e).all() else mean_std(d_term)} | "
                     f"{'—' if np.isnan(corr).all() else f'{np.nanmean(corr):.2f}'} |")
        results.append({"task": task, "method": method, "seeds": len(curves), "seed_ids": seeds,
                        "success_any": anyst.tolist(),
                        "success_any_last3": last3.tolist(),
                        "success_final": final.tolist(), "true_return": ret.tolist(),
                        "disc_acc_expert": acc_e.tolist(), "disc_acc_policy": acc_p.tolist(),
                        "disc_term_per_step": d_term.tolist(),
                        "corr_learned_true": corr.tolist(), "steps_per_second": speed,
                        "true_return_over_run": over_run.tolist(), "first_success_step": first})
    table = "\n".join([*lines, "", *against_gail(results, args.tasks), "", *how_quickly(results, budget), "",
                       wall_clock(results)])
    print(table)
    if not write:
        print("(printed only: --report writes the table, figures and json of the tasks, methods and seeds given)")
        return
    out = args.results.parent / f"metaworld_steps{args.steps}_at{budget}.json"
    out.write_text(json.dumps({"run_steps": args.steps, "budget": budget, "cells": results}, indent=2))
    figures = [(task, plot_task(cells, task, args, budget)) for task in args.tasks
               if any(cells[(task, m)] for m in args.methods)]
    block = table + "".join(f"\n\n![{task}](images/{name})" for task, name in figures)
    # one generated block per (run length, budget), so that reports of other budgets and the analysis written
    # around them stay as they are
    mark = f"metaworld-grid-steps{args.steps}-at{budget}"
    write_docs_block(f"<!-- {mark}:start -->", f"<!-- {mark}:end -->", block, f"{GRID_HEADING} {budget} steps")
    claimed = {m for _, _, variants, oracle in CLAIMS for m in (f"rank2reward+{variants}", f"gail+{variants}", oracle)}
    if (args.steps == budget == CLAIMS_BUDGET and {task for task, *_ in CLAIMS} <= set(args.tasks)
            and claimed <= set(args.methods)):  # the whole grid's report, not a piece's
        table = claims_table(results)
        write_docs_block(*CLAIMS_MARKS, table, "## Where the learning claims stand", README)
        write_docs_block(*CLAIMS_MARKS, table, "### 65000 steps: Rank2Reward against GAIL", BENCHMARKS_PAGE)


def missing_row(task: str, method: str, horizon_ran: bool) -> str | None:
    """
    The table's row for a method with no finished seed of ``task``: the grid's own methods show what is missing, a
    variant not run is left out. A method whose ``+horizon`` cells ran says so: ``train``'s default gives D the
    videos to the horizon, so the cells without it are superseded, not pending.
    """
    if "+" in method:
        return None
    if horizon_ran:
        return f"| {task} | {method} | 0 | not run: `train`'s default is {method}+horizon (below) | | | | | | |"
    return f"| {task} | {method} | 0 | not run yet | | | | | | |"


def verdict(ours: np.ndarray, theirs: np.ndarray) -> str:
    """``ahead`` / ``behind`` when the means differ by more than the two seed spreads (std) together."""
    if ours.mean() - ours.std() > theirs.mean() + theirs.std():
        return "ahead"
    if ours.mean() + ours.std() < theirs.mean() - theirs.std():
        return "behind"
    return "within the spread"


def against_gail(results: list[dict], tasks: list[str]) -> list[str]:
    """
    Each rank2reward cell against gail with the same variants (same videos, same D): the grid's second target,
    rank2reward ahead of gail beyond the seed spread, checked per task for success at any step and true return.
    """
    lines = ["Rank2Reward against GAIL with the same variants (same videos, same D), at least 2 seeds each; "
             "ahead / behind: the means differ by more than the two stds together.", "",
             "| task | variants | seeds | success (any step) | | true return | |", "|---|---|---|---|---|---|---|"]
    ahead: dict[str, set[str]] = {"success": set(), "return": set()}
    for task, variants, ours, theirs in gail_pairs(results):
        cols = []
        for key, digits, target in (("success_any", 2, "success"), ("true_return", 0, "return")):
            a, b = np.array(ours[key]), np.array(theirs[key])
            outcome = verdict(a, b)
            cols += [f"{mean_std(a, digits)} vs {mean_std(b, digits)}", outcome]
            if outcome == "ahead":
                ahead[target].add(task)
        lines.append(f"| {task} | {variants} | {ours['seeds']} / {theirs['seeds']} | {' | '.join(cols)} |")
    compared = sorted({line.split(" | ")[0].strip("| ") for line in lines[4:]})

    def listed(found: set[str]) -> str:
        return f"{len(found)} ({', '.join(sorted(found))})" if found else "0"

    counted = f"{len(compared)} task{'' if len(compared) == 1 else 's'}"
    lines += ["", f"Ahead beyond the spread, with some variant, of the {counted} compared here: on success "
              f"at any step on {listed(ahead['success'])}, on true return on {listed(ahead['return'])} (the grid's "
              "target: 3 of 4 tasks). A variant found after the default failed is a finding to confirm on new seeds, "
              "not a test passed."]
    # a task the env reward does not learn at this budget cannot tell two learned rewards apart
    # env+VARIANT (e.g. env+fixed) is the oracle for the learned rewards trained with that variant's videos
    def scale(r: dict) -> str:
        named = "" if r["method"] == "env" else f" ({r['method']})"
        return (f"{r['task']}{named} {mean_std(np.array(r['success_any']))} / "
                f"{mean_std(np.array(r['true_return']), 0)} ({r['seeds']} seed{'s' if r['seeds'] > 1 else ''})")

    oracle = [scale(r) for task in tasks for r in results
              if r["task"] == task and r["method"].partition("+")[0] == "env" and r["seeds"]]
    if oracle:
        lines += ["", "For scale, SAC on the task's own reward (env), success at any step / true return: "
                  + "; ".join(oracle) + "."]
    return lines


def gail_pairs(results: list[dict]) -> Iterator[tuple[str, str, dict, dict]]:
    """Each rank2reward cell and gail's with the same variants (same videos, same D), both of at least 2 seeds."""
    by_key = {(r["task"], r["method"]): r for r in results}
    for (task, method), ours in by_key.items():
        name, _, variants = method.partition("+")
        theirs = by_key.get((task, f"gail+{variants}" if variants else "gail"))
        if name == "rank2reward" and theirs is not None and min(ours["seeds"], theirs["seeds"]) >= 2:
            yield task, variants or "default", ours, theirs


def how_quickly(results: list[dict], budget: int) -> list[str]:
    """
    The paper's other claim, that Rank2Reward learns quickly, from the same cells: the true return over the whole
    run (mean over its evaluations, the area under the return curve) and the step of the first evaluation with any
    success, per seed. Not one of the grid's targets, which are judged at the budget.
    """
    def first(steps: list) -> str:
        return ", ".join("never" if s is None else f"{s // 1000}k" for s in steps)

    lines = ["How quickly, the same pairs: true return over the whole run (the mean over its evaluations, the area "
             "under the return curve) and the first evaluation with any success, per seed (never: none up to "
             f"{budget // 1000}k). Reported beside the targets, not counted for them.", "",
             "| task | variants | return over the run | | first success, rank2reward | first success, gail |",
             "|---|---|---|---|---|---|"]
    firsts = {"rank2reward": 0, "gail": 0, "tied": 0}
    compared: set[str] = set()
    ahead: set[str] = set()
    for task, variants, ours, theirs in gail_pairs(results):
        if "true_return_over_run" not in ours or "true_return_over_run" not in theirs:
            continue
        a, b = np.array(ours["true_return_over_run"]), np.array(theirs["true_return_over_run"])
        outcome = verdict(a, b)
        if outcome == "ahead":
            ahead.add(task)
        lines.append(f"| {task} | {variants} | {mean_std(a, 0)} vs {mean_std(b, 0)} | {outcome} | "
                     f"{first(ours['first_success_step'])} | {first(theirs['first_success_step'])} |")
        compared.add(task)
        # seed by seed, the seeds both cells ran: who succeeds first, never counting as last
        gail_first = dict(zip(theirs["seed_ids"], theirs["first_success_step"], strict=True))
        for seed, mine in zip(ours["seed_ids"], ours["first_success_step"], strict=True):
            if seed not in gail_first or (mine is None and gail_first[seed] is None):
                continue
            gails = gail_first[seed]
            mine, gails = (budget + 1 if v is None else v for v in (mine, gails))
            firsts["rank2reward" if mine < gails else "gail" if gails < mine else "tied"] += 1
    if not compared:
        return []
    return [*lines, "", f"Ahead over the run beyond the spread, with some variant: on {len(ahead)} of the "
            f"{len(compared)} tasks ({', '.join(sorted(ahead)) or 'none'}). Of the {sum(firsts.values())} seed pairs "
            f"where either method succeeds at some evaluation, rank2reward succeeds first on {firsts['rank2reward']}, "
            f"gail on {firsts['gail']}, both at once on {firsts['tied']}."]


# the README's table of the learning claims: (task, setting as the README names it, the variants of the
# rank2reward / gail pair, the env oracle of those videos)
CLAIMS = [
    ("drawer-open-v3", "default", "horizon", "env"),
    ("door-close-v3", "default", "horizon", "env"),
    ("reach-v3", "default (a new goal each episode)", "horizon", "env"),
    ("reach-v3", "one goal", "fixed+noise+horizon", "env+fixed"),
    ("reach-v3", "one goal, the fingertip expert's videos", "fingertips+fixed+noise+horizon", "env+fixed"),
    ("reach-v3", "one goal, fingertips, `--disc-policy-window 5000`", "fingertips+fixed+noise+horizon+window5000",
     "env+fixed"),
    ("button-press-v3", "default", "horizon", "env"),
    ("button-press-v3", "`--disc-policy-window 5000`", "horizon+window5000", "env"),
    ("push-v3", "default", "horizon", "env"),
]
CLAIMS_MARKS = ("<!-- claims-table:start -->", "<!-- claims-table:end -->")
CLAIMS_BUDGET = 65000  # the budget the README reports


def claims_table(results: list[dict]) -> str:
    """
    The README's table: each of :data:`CLAIMS` with at least 2 seeds of both methods, success at any step and true
    return of rank2reward / gail, the side ahead beyond the spread in bold, and the env oracle.
    """
    by_key = {(r["task"], r["method"]): r for r in results if r["seeds"]}
    lines = ["| task | setting | seeds | success at any step, Rank2Reward / GAIL | true return, Rank2Reward / GAIL "
             "| SAC on the task's own reward |", "|---|---|---|---|---|---|"]
    oracle_shown = set()
    for task, setting, variants, oracle in CLAIMS:
        ours, theirs = by_key.get((task, f"rank2reward+{variants}")), by_key.get((task, f"gail+{variants}"))
        if ours is None or theirs is None or min(ours["seeds"], theirs["seeds"]) < 2:
            continue
        cols = []
        for key, digits in (("success_any", 2), ("true_return", 0)):
            a, b = np.array(ours[key]), np.array(theirs[key])
            outcome = verdict(a, b)  # the side ahead beyond the spread in bold
            cols.append(f"**{mean_std(a, digits)}**" if outcome == "ahead" else mean_std(a, digits))
            cols[-1] += f" / **{mean_std(b, digits)}**" if outcome == "behind" else f" / {mean_std(b, digits)}"
        seeds = str(ours["seeds"]) if ours["seeds"] == theirs["seeds"] else f"{ours['seeds']} / {theirs['seeds']}"
        env = by_key.get((task, oracle))
        scale = "—" if env is None else (
            "(as above)" if (task, oracle) in oracle_shown else
            f"{mean_std(np.array(env['success_any']))} / {mean_std(np.array(env['true_return']), 0)}")
        oracle_shown.add((task, oracle))
        lines.append(f"| {task} | {setting} | {seeds} | {' | '.join(cols)} | {scale} |")
    return "\n".join(lines)


def wall_clock(results: list[dict]) -> str:
    """What a cell costs: median env steps per second of the oracle's cells and of the learned rewards' cells."""
    groups: dict[str, list[float]] = {"env": [], "learned": []}
    for r in results:
        groups["env" if r["method"].partition("+")[0] == "env" else "learned"] += r["steps_per_second"]
    if not all(groups.values()):
        return "Wall clock: no timed cells of both kinds yet."
    env, learned = (float(np.median(groups[k])) for k in ("env", "learned"))
    return (f"Wall clock of a whole cell, evaluations included, as the grid runs them (one torch thread, two cells at "
            f"once on 2 cores): SAC on the env's reward {env:.1f} steps/s (median of {len(groups['env'])} cells), "
            f"on a learned camera reward {learned:.1f} (median of {len(groups['learned'])}): a ratio of "
            f"{learned / env:.2f}.")


def plot_task(cells: dict, task: str, args: argparse.Namespace, budget: int) -> str:
    """One figure per task: success at any step and true return against steps, mean and min-max over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_success, ax_return) = plt.subplots(1, 2, figsize=(9, 3.2))
    # the grid's own methods, and variants with 2 or more seeds: one-seed variants are in the table
    shown = [m for m in args.methods if cells[(task, m)] and ("+" not in m or len(cells[(task, m)]) >= 2)]
    if all(m.startswith("env") for m in shown):  # no learned reward qualifies: show the one-seed variants too
        shown = [m for m in args.methods if cells[(task, m)]]
    colors = plt.get_cmap("tab10" if len(shown) <= 10 else "tab20")
    for index, method in enumerate(shown):
        curves = cells[(task, method)]
        for ax, key in ((ax_success, "success_any"), (ax_return, "true_return")):
            plot_seed_band(ax, curves, key, marker=".", color=colors(index),
                           label=f"{method} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
    ax_success.set(title=task, xlabel="environment steps", ylabel="success at any step", ylim=(-0.05, 1.05))
    ax_return.set(title=task, xlabel="environment steps", ylabel="true return")
    ax_success.legend(fontsize=7)
    return save_figure(fig, f"metaworld_{task}_steps{budget}.png")


def save_figure(fig: Any, name: str) -> str:
    """Write ``fig`` to docs/images/``name`` and close it; the name, for the docs' image links."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(Path("docs/images") / name, dpi=100)
    plt.close(fig)
    return name


def plot_seed_band(ax: Any, curves: list[list[dict]], key: str, **style: Any) -> None:
    """
    One method's curve of ``key`` over training: the mean over seeds, with their min-max as a band.

    :param ax: the matplotlib axes
    :param curves: each seed's evaluations (rows of eval.csv), cut to the shortest seed's
    :param key: the eval.csv column
    :param style: passed to ``ax.plot`` (label, colour, line style)
    """
    n = min(len(c) for c in curves)
    steps = [r["timesteps"] for r in curves[0][:n]]
    values = np.array([[r[key] for r in c[:n]] for c in curves])
    (line,) = ax.plot(steps, values.mean(0), **style)
    ax.fill_between(steps, values.min(0), values.max(0), alpha=0.15, color=line.get_color())
