"""The ``sb3-r2r`` command line: ``demo``, ``record-demos`` and ``fit-ranker``."""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def load_trajectory_arrays(path: Path) -> list[np.ndarray]:
    """
    Trajectories stored as arrays: an ``.npz`` file (one array per trajectory, in key order, or one stacked
    array ``(N, T, ...)``), or a folder of ``.npy`` files (one per trajectory, natural order of names).

    :param path: the file or folder
    """
    if path.is_dir():
        files = sorted(path.glob("*.npy"), key=lambda p: _natural_key(p.name))
        if not files:
            raise ValueError(f"{path}: no .npy files in this folder")
        return [_load_npy(file) for file in files]
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if path.suffix == ".npy":
        array = _load_npy(path)
        return list(array) if array.ndim >= 3 else [array]
    if path.suffix != ".npz":
        raise ValueError(f"{path}: expected an .npz file or a folder of .npy files")
    try:
        with np.load(path, allow_pickle=False) as archive:
            keys = sorted(archive.files, key=_natural_key)
            arrays = [archive[k] for k in keys]
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: cannot be read as an .npz archive ({error})") from error
    if len(arrays) == 1 and arrays[0].ndim >= 3:
        return list(arrays[0])
    return arrays


def _load_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: cannot be read as an .npy array ({error})") from error


def _natural_key(name: str) -> list:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def cmd_demo(args: argparse.Namespace) -> int:
    import torch

    from sb3_rank2reward.demo import reference_returns, result_row, train_pendulum

    torch.set_num_threads(1)
    reference = reference_returns(args.eval_episodes)
    print(f"Pendulum-v1, true return over {args.eval_episodes} evaluation episodes:")
    print(f"  random policy    {reference['random']:8.1f}")
    print(f"  scripted expert  {reference['expert']:8.1f}")
    for method in args.methods:
        for seed in args.seeds:
            result = train_pendulum(method, seed=seed, steps=args.steps, n_demos=args.demos, alpha=args.alpha,
                                    n_eval_episodes=args.eval_episodes)
            row = result_row(result, reference)
            print(f"  SAC + {method:<12} seed {seed}: {row['mean_return']:8.1f} ± {row['std_return']:.1f}  "
                  f"(gap closed {row['gap_closed']:.2f}, {row['seconds']:.0f} s)", flush=True)
    return 0


def cmd_record_demos(args: argparse.Namespace) -> int:
    from sb3_rank2reward.experts import collect_pendulum_demos

    if args.env != "pendulum":
        raise ValueError(f"--env {args.env!r}: only 'pendulum' is available")
    demos = collect_pendulum_demos(args.episodes, seed=args.seed)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.npz")
    np.savez_compressed(tmp, **{f"trajectory_{i}": s for i, s in enumerate(demos["states"])})
    tmp.replace(out)
    print(f"wrote {len(demos['states'])} expert trajectories to {out} "
          f"(mean return {np.mean(demos['returns']):.1f})")
    return 0


def cmd_fit_ranker(args: argparse.Namespace) -> int:
    from sb3_rank2reward.ranker import fit_ranker

    trajectories = load_trajectory_arrays(Path(args.input))
    ranker, metrics = fit_ranker(trajectories, loss=args.loss, use_mixup=not args.no_mixup, n_steps=args.steps,
                                 batch_size=args.batch_size, learning_rate=args.lr, seed=args.seed)
    ranker.save(args.out, extra_json={"metrics.json": metrics})
    summary = {k: v for k, v in metrics.items() if k != "history"}
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-r2r", description="Rank2Reward: shaped rewards from passive video "
                                     "for Stable-Baselines3.")
    commands = parser.add_subparsers(dest="command", required=True)

    demo = commands.add_parser("demo", help="the built-in default job: Pendulum demos -> ranker -> SAC, "
                               "compared with a random policy and the expert")
    demo.add_argument("--methods", nargs="+", default=["rank2reward", "ranking_only"],
                      help="rewards to train on (rank2reward, ranking_only, gail, airl, env)")
    demo.add_argument("--seeds", nargs="+", type=int, default=[0])
    demo.add_argument("--steps", type=int, default=8000, help="SAC environment steps")
    demo.add_argument("--demos", type=int, default=20, help="expert demos to learn the reward from")
    demo.add_argument("--alpha", type=float, default=1.0, help="weight of the discriminator term")
    demo.add_argument("--eval-episodes", type=int, default=10)
    demo.set_defaults(run=cmd_demo)

    record = commands.add_parser("record-demos", help="record scripted expert trajectories")
    record.add_argument("--env", default="pendulum", help="which expert (pendulum)")
    record.add_argument("--episodes", type=int, default=20)
    record.add_argument("--seed", type=int, default=1000)
    record.add_argument("--out", required=True, help="output .npz file, one array per trajectory")
    record.set_defaults(run=cmd_record_demos)

    fit = commands.add_parser("fit-ranker", help="train a ranker on expert trajectories")
    fit.add_argument("input", help=".npz file or folder of .npy files, one array (T, ...) per trajectory")
    fit.add_argument("--out", required=True, help="ranker directory to write (config.json, weights.pt, metrics.json)")
    fit.add_argument("--loss", choices=["bce", "bt"], default="bce")
    fit.add_argument("--steps", type=int, default=5000)
    fit.add_argument("--batch-size", type=int, default=96)
    fit.add_argument("--lr", type=float, default=1e-4)
    fit.add_argument("--no-mixup", action="store_true")
    fit.add_argument("--seed", type=int, default=0)
    fit.set_defaults(run=cmd_fit_ranker)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError) as error:
        print(f"sb3-r2r {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
