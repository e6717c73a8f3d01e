"""
The maintained benchmarks: the scripts behind the figures docs/benchmarks.md promises, one row each.

    python -m benchmarks --list            # what each one runs, its result file and the docs block it rewrites
    python -m benchmarks --quick           # rerun the quick ones (minutes at most) and rewrite their docs blocks
    python -m benchmarks NAME [NAME ...]   # rerun the named ones, quick or not

Run from the repository root: the commands write their result files under benchmarks/results/ and their docs
blocks into docs/benchmarks.md (and the README's claims table), as each script's own docstring says. One-off
investigations are in studies/, not here.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import time
from typing import NamedTuple


class Benchmark(NamedTuple):
    """One maintained benchmark: the command that reruns it, what it writes, and whether it is quick."""

    name: str
    command: str
    result: str
    block: str  # the docs block it rewrites ("" where its table in the docs is written by hand)
    quick: bool  # minutes at most on the development machine (2 cores), and nothing outside the repository needed


PY = "python"  # replaced by the running interpreter when a command is run
SUITE = (
    Benchmark("learning", f"{PY} benchmarks/pendulum_learning.py --methods rank2reward ranking_only gail airl "
              "--seeds 0 1 2 --steps 8000 --out benchmarks/results/pendulum_learning_bce.json",
              "benchmarks/results/pendulum_learning_bce.json", "", False),
    Benchmark("overhead", f"{PY} benchmarks/overhead.py --steps 4000 --repeats 2",
              "benchmarks/results/overhead.json", "", False),
    Benchmark("reward-quality", f"{PY} benchmarks/reward_quality.py --tasks reach-v3 push-v3 drawer-open-v3 "
              "button-press-v3 --steps 2000", "runs/reward_quality/results-bce.json "
              "(committed as benchmarks/results/reward_quality_bce.json)", "", False),
    Benchmark("video-io", f"{PY} benchmarks/video_io.py --videos 1000 --frames 100",
              "benchmarks/results/video_io.json", "", False),
    Benchmark("video-io-lerobot", f"{PY} benchmarks/video_io.py --lerobot --videos 50 --frames 100",
              "benchmarks/results/video_io_lerobot.json", "", False),
    Benchmark("reward-video-cost", f"{PY} benchmarks/reward_video_cost.py --repeats 3",
              "benchmarks/results/reward_video_cost.json", "", False),
    Benchmark("reward-video-stills", f"{PY} benchmarks/reward_video_stills.py RUN/videos/step_000002000.mp4 --out "
              "docs/images/reward_video_stills.png", "docs/images/reward_video_stills.png", "", False),
    Benchmark("camera-transfer", f"{PY} benchmarks/camera_transfer.py --tasks drawer-open-v3 reach-v3 button-press-v3 "
              "--variants mix+long --seeds 0 1 2", "benchmarks/results/camera_transfer.json", "", False),
    Benchmark("phone-clips", f"{PY} benchmarks/phone_clips.py", "benchmarks/results/phone_clips.json", "", False),
    Benchmark("step-cost", f"{PY} benchmarks/step_cost.py --ranker ~/sb3-r2r-runs/rankers/reach-v3-bce "
              "--expert ~/sb3-r2r-runs/videos/reach-v3/train --concurrent 2",
              "benchmarks/results/step_cost.json", "step-cost", False),
    Benchmark("scale", f"{PY} benchmarks/scale.py --only format index rss ddp voc --out benchmarks/results/scale.json",
              "benchmarks/results/scale.json", "", False),
    Benchmark("maze", f"{PY} benchmarks/maze.py --methods rank2reward ranking_only gail env --seeds 0 1 2 3 4 "
              "--steps 15000", "benchmarks/results/maze.json", "", False),
    Benchmark("grid-report", "bash benchmarks/grid_in_background.sh report",
              "benchmarks/results/metaworld_steps65000_at65000.json",
              "metaworld-grid-steps65000-at65000, README's claims-table", True),
    Benchmark("grid-budgets", f"{PY} benchmarks/budget_grid.py", "benchmarks/results/metaworld_budget_grid.json",
              "metaworld-budgets, metaworld-budget-grid, README's budget-claims", True),
)


def table() -> str:
    """The suite as a Markdown table."""
    rows = ["| name | quick | command | result file | docs block |", "|---|---|---|---|---|"]
    rows += [f"| {b.name} | {'yes' if b.quick else 'no'} | `{b.command}` | `{b.result}` | {b.block or '—'} |"
             for b in SUITE]
    return "\n".join(rows)


def run(benchmarks: list[Benchmark]) -> int:
    """Run each command in turn from the repository root; the first that fails stops the rest."""
    for bench in benchmarks:
        command = bench.command.replace(f"{PY} ", f"{shlex.quote(sys.executable)} ", 1)
        print(f"== {bench.name}: {bench.command}", flush=True)
        start = time.perf_counter()
        # PYTHON: the interpreter grid_in_background.sh runs the grid with
        code = subprocess.run(command, shell=True, env={**os.environ, "PYTHON": sys.executable}).returncode
        print(f"== {bench.name}: exit {code} after {time.perf_counter() - start:.0f} s, wrote {bench.result}",
              flush=True)
        if code:
            return code
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line: ``--list``, ``--quick`` or names."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[1])
    parser.add_argument("names", nargs="*", help="benchmarks to run: " + ", ".join(b.name for b in SUITE))
    parser.add_argument("--list", action="store_true", help="print the suite and run nothing")
    parser.add_argument("--quick", action="store_true", help="run the quick ones")
    args = parser.parse_args(argv)
    by_name = {b.name: b for b in SUITE}
    unknown = [n for n in args.names if n not in by_name]
    if unknown:
        parser.error(f"unknown benchmark {', '.join(unknown)}; one of {', '.join(by_name)}")
    if args.list or not (args.quick or args.names):
        print(table())
        return 0
    chosen = [b for b in SUITE if (args.quick and b.quick) or b.name in args.names]
    return run(chosen)


if __name__ == "__main__":
    sys.exit(main())
