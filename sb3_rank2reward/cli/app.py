"""The ``sb3-r2r`` parser, made of every command's options, and its entry point."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence

from sb3_rank2reward.cli.demos import add_demo_command, add_record_demos_command
from sb3_rank2reward.cli.options import format_warning
from sb3_rank2reward.cli.rankers import add_eval_ranker_command, add_fit_ranker_command
from sb3_rank2reward.cli.store import add_index_videos_command
from sb3_rank2reward.cli.train import add_train_command
from sb3_rank2reward.distributed import DistributedError
from sb3_rank2reward.training.workers import EnvWorkerError
from sb3_rank2reward.video import VideoError

USER_ERRORS = (ValueError, OSError, VideoError, EnvWorkerError, DistributedError)
"""What bad input raises: the CLI prints these as one ``error:`` line (exit code 2), never a traceback. ``OSError``
(a file or folder that cannot be read or written: ``FileNotFoundError``, ``PermissionError``, ...) names the path
and the reason."""
INTERRUPTED = 130
"""The exit code of a command stopped by Ctrl-C (SIGINT), as a shell gives."""
RESUME_HINTS = {
    "fit-ranker": "the same command with --resume continues from the last checkpoint (every --checkpoint-every "
                  "steps)",
    "train": "the same command with --resume continues from the last checkpoint (every --checkpoint-freq steps)",
    "index-videos": "the same command again resumes, keeping the trajectories stored so far",
}
"""What a command stopped by Ctrl-C can pick up again, and how (said in its ``interrupted:`` line)."""


def build_parser() -> argparse.ArgumentParser:
    """The parser of every ``sb3-r2r`` command (the docs' CLI reference is generated from it)."""
    parser = argparse.ArgumentParser(prog="sb3-r2r", description="Rank2Reward: shaped rewards from passive video "
                                     "for Stable-Baselines3.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (add_demo_command, add_record_demos_command, add_index_videos_command, add_fit_ranker_command,
                add_eval_ranker_command, add_train_command):
        add(commands)
    return parser


def error_message(error: BaseException) -> str:
    """
    The text of an ``error:`` line: an ``OSError`` raised by the system as ``PATH: reason`` (not
    ``[Errno 13] Permission denied: 'PATH'``), any other error as its message.

    >>> error_message(PermissionError(13, "Permission denied", "/sys/x"))
    '/sys/x: Permission denied'
    """
    if isinstance(error, OSError) and error.strerror and error.filename is not None:
        names = [error.filename] + ([error.filename2] if error.filename2 is not None else [])
        return f"{' -> '.join(str(name) for name in names)}: {error.strerror}"
    return str(error)


def main(argv: Sequence[str] | None = None) -> int:
    """
    Run ``sb3-r2r``; bad input ends with a message and exit code 2, Ctrl-C with one ``interrupted:`` line and
    exit code 130; warnings are printed as ``warning:`` lines.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    :return: the exit code
    """
    args = build_parser().parse_args(argv)
    formatter = warnings.formatwarning
    warnings.formatwarning = format_warning  # what warnings.showwarning prints (caught warnings stay as they are)
    try:
        return args.run(args)
    except USER_ERRORS as error:
        print(f"sb3-r2r {args.command}: error: {error_message(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = RESUME_HINTS.get(args.command)
        print(f"sb3-r2r {args.command}: interrupted" + (f": {hint}" if hint else ""), file=sys.stderr)
        return INTERRUPTED
    finally:
        warnings.formatwarning = formatter
