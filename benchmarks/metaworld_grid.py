"""
Meta-World from video: SAC on Rank2Reward against the baselines, a grid of tasks x methods x seeds.

Each cell is one `sb3-r2r train` run (printed as it starts, so it can be reproduced by hand) in its own process,
resumed from its checkpoint if it was interrupted and skipped once finished: the grid can be stopped at any
point and run again. A finished cell's result.json, eval.csv and config.json are copied into
benchmarks/results/metaworld/ (a few KB, committed), so finished cells outlive the run folders and the grid
grows across sessions and machines; checkpoints and logs stay in --root.
`--workers 2` runs two cells at once (a lock file per cell keeps two launches of this script from running the
same cell). `--report` only reads what is finished and writes the
table into docs/benchmarks.md, the figure docs/images/metaworld_curves.png and benchmarks/results/metaworld.json.

The rewards read 84x84 corner2 camera frames through the rankers of benchmarks/reward_quality.py (recorded and
fitted by the same commands if missing); the policy acts from Meta-World's 39-d state.

    python benchmarks/metaworld_grid.py --steps 15000 --workers 2
    python benchmarks/metaworld_grid.py --steps 15000 --report
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

TASKS = ["reach-v3", "drawer-open-v3", "push-v3", "button-press-v3"]
METHODS = ["rank2reward", "gail", "airl", "ranking_only", "env"]
KEPT_FILES = ("config.json", "eval.csv", "result.json")  # what a finished cell leaves in the repository
MARK_START, MARK_END = "<!-- metaworld-grid:start -->", "<!-- metaworld-grid:end -->"


def sb3_r2r(args: list[str], log: Path | None = None) -> None:
    command = [sys.executable, "-m", "sb3_rank2reward.cli", *args]
    print("$ sb3-r2r " + shlex.join(args), flush=True)
    with (open(log, "a") if log else open(os.devnull, "w")) as out:
        subprocess.run(command, check=True, stdout=out if log else None, stderr=subprocess.STDOUT if log else None)


def ensure_ranker(task: str, args: argparse.Namespace) -> tuple[Path, Path]:
    videos, ranker = args.videos_root / task, args.rankers_root / f"{task}-bce"
    if not (videos / "train").exists():
        sb3_r2r(["record-demos", "--env", task, "--episodes", "40", "--camera", "corner2", "--out", str(videos)])
    if not (ranker / "weights.pt").exists():
        sb3_r2r(["fit-ranker", str(videos / "train"), "--out", str(ranker), "--steps", "2000", "--val-fraction", "0.1",
                 "--resume"])
    return videos / "train", ranker


def cell_name(args: argparse.Namespace, task: str, method: str, seed: int) -> Path:
    return Path(f"steps{args.steps}") / task / method / f"seed{seed}"


def finished(run: Path, steps: int) -> bool:
    result = run / "result.json"
    return result.is_file() and json.loads(result.read_text())["final"]["timesteps"] >= steps


def keep_result(run: Path, kept: Path) -> None:
    """Copy a finished cell's small files into the repository's results folder (each file replaced atomically)."""
    kept.mkdir(parents=True, exist_ok=True)
    for name in KEPT_FILES:
        tmp = kept / f".{name}.tmp"
        tmp.write_bytes((run / name).read_bytes())
        os.replace(tmp, kept / name)


def take_lock(run: Path) -> bool:
    """Create run/.lock unless a live process holds it (a stale lock of a killed process is taken over)."""
    run.mkdir(parents=True, exist_ok=True)
    lock = run / ".lock"
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        try:
            os.kill(int(lock.read_text() or 0), 0)
            return False
        except (ProcessLookupError, ValueError):
            lock.unlink(missing_ok=True)
            return take_lock(run)
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    return True


def run_cell(task: str, method: str, seed: int, args: argparse.Namespace) -> None:
    name = cell_name(args, task, method, seed)
    run, kept = args.root / name, args.results / name
    if finished(kept, args.steps):
        return
    if finished(run, args.steps):  # finished before its files were kept (killed in between)
        keep_result(run, kept)
        return
    if not take_lock(run):
        return
    try:
        expert, ranker = ensure_ranker(task, args)
        start = time.perf_counter()
        sb3_r2r(["train", "--env", task, "--ranker", str(ranker), "--expert", str(expert), "--method", method,
                 "--seed", str(seed), "--steps", str(args.steps), "--eval-freq", str(args.eval_freq),
                 "--eval-episodes", "10", "--checkpoint-freq", str(args.eval_freq), "--camera", "corner2",
                 "--frame-size", "84", "--out", str(run), "--resume"], log=run / "train.log")
        keep_result(run, kept)
        final = json.loads((run / "result.json").read_text())["final"]
        print(f"{task} {method} seed {seed}: success {final['success_final']:.2f} "
              f"({time.perf_counter() - start:.0f} s)", flush=True)
    except subprocess.CalledProcessError:
        print(f"{task} {method} seed {seed}: FAILED, see {run / 'train.log'}", flush=True)
    finally:
        (run / ".lock").unlink(missing_ok=True)


def steps_to(rows: list[dict], threshold: float) -> float | None:
    return next((r["timesteps"] for r in rows if r["success_final"] >= threshold), None)


def report(args: argparse.Namespace) -> None:
    from sb3_rank2reward.training.evaluation import read_eval_csv

    cells = {}
    for task in args.tasks:
        for method in args.methods:
            runs = [args.results / cell_name(args, task, method, s) for s in args.seeds]
            done = [run for run in runs if finished(run, args.steps)]
            cells[(task, method)] = [read_eval_csv(run / "eval.csv") for run in done]
    results = []
    lines = [f"SAC, {args.steps} environment steps, 150-step episodes, success at the final step over 10 evaluation "
             "episodes (mean ± std over seeds; per-seed values in brackets). Steps to 50% / 80%: the first "
             "evaluation at or above it, median over the seeds that got there (how many in brackets).", "",
             "| task | method | seeds | final success | success at any step | steps to 50% | steps to 80% | "
             "true return |", "|---|---|---|---|---|---|---|---|"]
    for (task, method), curves in cells.items():
        if not curves:
            lines.append(f"| {task} | {method} | 0 | not run yet | | | | |")
            continue
        final = np.array([c[-1]["success_final"] for c in curves])
        anyst = np.array([c[-1]["success_any"] for c in curves])
        ret = np.array([c[-1]["true_return"] for c in curves])
        reach = {t: [s for s in (steps_to(c, t) for c in curves) if s is not None] for t in (0.5, 0.8)}
        fmt = {t: f"{np.median(v):.0f} ({len(v)}/{len(curves)})" if v else f"— (0/{len(curves)})"
               for t, v in reach.items()}
        lines.append(f"| {task} | {method} | {len(curves)} | {final.mean():.2f} ± {final.std():.2f} "
                     f"[{', '.join(f'{v:.1f}' for v in final)}] | {anyst.mean():.2f} ± {anyst.std():.2f} | "
                     f"{fmt[0.5]} | {fmt[0.8]} | {ret.mean():.0f} ± {ret.std():.0f} |")
        results.append({"task": task, "method": method, "seeds": len(curves), "final_success": final.tolist(),
                        "success_any": anyst.tolist(), "true_return": ret.tolist(),
                        "steps_to_50": reach[0.5], "steps_to_80": reach[0.8]})
    table = "\n".join(lines)
    print(table)
    Path("benchmarks/results").mkdir(parents=True, exist_ok=True)
    Path("benchmarks/results/metaworld.json").write_text(json.dumps({"steps": args.steps, "cells": results},
                                                                    indent=2))
    figure = ""
    if results:  # no figure before the first cell has finished
        plot(cells, args)
        figure = "\n\n![Meta-World learning curves](images/metaworld_curves.png)"
    docs = Path("docs/benchmarks.md")
    text = docs.read_text()
    block = f"{MARK_START}\n{table}{figure}\n{MARK_END}"
    if MARK_START in text:
        text = text[: text.index(MARK_START)] + block + text[text.index(MARK_END) + len(MARK_END):]
    else:
        text += f"\n## Meta-World from video: SAC on the learned rewards\n\n{block}\n"
    docs.write_text(text)


def plot(cells: dict, args: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(args.tasks), figsize=(4 * len(args.tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], args.tasks, strict=True):
        for method in args.methods:
            curves = cells[(task, method)]
            if not curves:
                continue
            n = min(len(c) for c in curves)
            steps = [r["timesteps"] for r in curves[0][:n]]
            success = np.array([[r["success_final"] for r in c[:n]] for c in curves])
            ax.plot(steps, success.mean(0), marker=".", label=f"{method} ({len(curves)})")
            ax.fill_between(steps, success.min(0), success.max(0), alpha=0.15)
        ax.set(title=task, xlabel="environment steps", ylabel="success at final step", ylim=(-0.05, 1.05))
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig("docs/images/metaworld_curves.png", dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--tasks", nargs="+", default=TASKS)
    parser.add_argument("--methods", nargs="+", default=METHODS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=15_000, help="environment steps per run")
    parser.add_argument("--eval-freq", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=1, help="cells run at once (one core each)")
    parser.add_argument("--report", action="store_true", help="only write the table and figure")
    parser.add_argument("--root", type=Path, default=Path("runs/metaworld"), help="run folders (checkpoints, logs)")
    parser.add_argument("--results", type=Path, default=Path("benchmarks/results/metaworld"),
                        help="where finished cells' small files are kept (committed)")
    parser.add_argument("--videos-root", type=Path, default=Path("runs/reward_quality/videos"))
    parser.add_argument("--rankers-root", type=Path, default=Path("runs/reward_quality/rankers"))
    args = parser.parse_args()
    if not args.report:
        # task-major: each task's methods and seeds complete before the next task starts
        cells = [(t, m, s) for t in args.tasks for s in args.seeds for m in args.methods]
        with ThreadPoolExecutor(args.workers) as pool:
            for future in [pool.submit(run_cell, *cell, args) for cell in cells]:
                future.result()
    report(args)
