"""
Learning check on Pendulum: SAC trained on rewards learned from 20 expert demos, scored by the TRUE return.

For each (method, seed): expert demos -> ranker -> SAC with Rank2RewardWrapper + DiscriminatorCallback -> mean
true return over 10 evaluation episodes, and the share of the random-to-expert gap it closes.

    python benchmarks/pendulum_learning.py --methods rank2reward ranking_only gail --seeds 0 1 2 --steps 8000
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import time
from pathlib import Path

import numpy as np
import torch

from sb3_rank2reward.demo import reference_returns, result_row, train_pendulum


def run_cell(cell: tuple[str, int, int, str, float, dict]) -> dict:
    method, seed, steps, ranker_loss, alpha, sizes = cell
    torch.set_num_threads(1)  # one process per core is faster than two threads per process here
    result = train_pendulum(method, seed=seed, steps=steps, ranker_loss=ranker_loss, alpha=alpha, **sizes)
    return {**result_row(result, REFERENCE), "ranker_loss": ranker_loss, "alpha": alpha}


REFERENCE = reference_returns()

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--methods", nargs="+", default=["rank2reward", "ranking_only", "gail"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=8000)
    parser.add_argument("--ranker-loss", nargs="+", default=["bce"], help="one or more of bce, bt")
    parser.add_argument("--alpha", nargs="+", type=float, default=[1.0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/pendulum_learning.json"))
    # sizes for a smoke run (tests/test_benchmarks.py); the defaults are the learning check's
    parser.add_argument("--demos", type=int, default=20, help=argparse.SUPPRESS)
    parser.add_argument("--ranker-steps", type=int, default=3000, help=argparse.SUPPRESS)
    parser.add_argument("--eval-episodes", type=int, default=10, help=argparse.SUPPRESS)
    parser.add_argument("--disc-train-freq", type=int, default=1000, help=argparse.SUPPRESS)
    args = parser.parse_args()

    sizes = {"n_demos": args.demos, "ranker_steps": args.ranker_steps, "n_eval_episodes": args.eval_episodes,
             "disc_train_freq": args.disc_train_freq}
    cells = [(m, s, args.steps, loss, alpha, sizes) for m in args.methods for loss in args.ranker_loss
             for alpha in args.alpha for s in args.seeds]
    start = time.perf_counter()
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = pool.map(run_cell, cells)
    print(f"machine: {platform.processor() or platform.machine()}, {mp.cpu_count()} cores; "
          f"{time.perf_counter() - start:.0f} s in all")
    print(f"reference true returns: random {REFERENCE['random']:.1f}, expert {REFERENCE['expert']:.1f}")
    print("| method | ranker loss | alpha | seeds | true return, mean ± std over seeds | gap closed per seed |")
    print("|---|---|---|---|---|---|")
    for method in args.methods:
        for loss in args.ranker_loss:
            for alpha in args.alpha:
                group = [r for r in rows if (r["method"], r["ranker_loss"], r["alpha"]) == (method, loss, alpha)]
                returns = np.array([r["mean_return"] for r in group])
                gaps = ", ".join(f"{r['gap_closed']:.2f}" for r in group)
                print(f"| {method} | {loss} | {alpha:g} | {len(group)} | {returns.mean():.1f} ± {returns.std():.1f} "
                      f"| {gaps} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"reference": REFERENCE, "rows": rows}, indent=2))
