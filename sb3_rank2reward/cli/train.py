"""``sb3-r2r train``: its options are made from :class:`~sb3_rank2reward.training.TrainConfig`, declared once."""

from __future__ import annotations

import argparse

from sb3_rank2reward.cli.options import add_settings_options, set_torch_threads, settings_from_args
from sb3_rank2reward.serialization import check_writable_folder
from sb3_rank2reward.training import TrainConfig, train
from sb3_rank2reward.training.envs import check_action_space
from sb3_rank2reward.training.learners import SBX_ALGOS, set_jax_threads


def cmd_train(args: argparse.Namespace) -> int:
    """``sb3-r2r train``: an SB3 agent on a learned reward."""
    set_torch_threads(args.threads)
    config = settings_from_args(TrainConfig, args)
    if config.algo in SBX_ALGOS:  # before JAX starts: XLA sizes its thread pool once
        set_jax_threads(args.threads)
    check_writable_folder(config.out, "run")  # before the ranker and the expert data are read
    check_action_space(config.env, config.algo)  # SB3 would assert it once the run is built
    result = train(config, resume=args.resume)
    final = result["final"]
    print(f"{config.env} {config.method} seed {config.seed}, {int(final['timesteps'])} steps: success at the final "
          f"step {final['success_final']:.2f}, at any step {final['success_any']:.2f}, true return "
          f"{final['true_return']:.1f}, learned return {final['learned_return']:.1f}")
    videos = " videos/," if config.video_rate is not None else ""
    print(f"wrote {config.out}/eval.csv, learning_curve.png, tb/,{videos} checkpoint/, final/ and result.json")
    return 0


def add_train_command(commands: argparse._SubParsersAction) -> None:
    """``train``: every :class:`TrainConfig` field is an option, plus ``--resume`` and ``--threads``."""
    parser = commands.add_parser("train", help="train an SB3 agent on a learned reward (Meta-World or any "
                                 "gymnasium env), with periodic evaluation, checkpoints and resumption")
    add_settings_options(parser, TrainConfig)
    parser.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads, and JAX's for --algo sbx-... (1 is fastest for small networks)")
    parser.set_defaults(run=cmd_train)
