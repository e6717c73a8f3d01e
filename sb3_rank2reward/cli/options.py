"""What the commands share: options made from a settings dataclass, frame preprocessing options, reading videos."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import types
import typing
import warnings
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sb3_rank2reward.serialization import check_writable_folder
from sb3_rank2reward.video import FeatureCache, FramePreprocessing, FrozenEncoder, read_trajectories
from sb3_rank2reward.video.encoders import ENCODER_FILE
from sb3_rank2reward.video.memory import with_default_size
from sb3_rank2reward.video.recording import RECORDING_FILE

_PARAM = re.compile(r"^\s*:param (\w+):\s*(.*)$")
_FIELD = re.compile(r"^:\w+(\s+\w+)?:(\s|$)")  # :return:, :raises X: (not roles such as :class:`X`)
_ROLE = re.compile(r":[a-z]+:`~?(?:[\w.]+\.)?([\w]+)`")  # :class:`~a.b.C` -> C


EVAL_FILES = ("summary.json", "curves.png", "videos/")
"""What ``eval-ranker`` writes into its folder (by default ``RANKER/eval``); ``videos/`` with ``--video``."""
RANKER_DIR_FILES = ("metrics.json", RECORDING_FILE, "val_curves.png", ENCODER_FILE,
                    *(f"eval/{name}" for name in EVAL_FILES))
"""What ``fit-ranker`` and ``eval-ranker`` write into a ranker directory besides its weights: a refit replaces
them (the evaluation is of the ranker replaced), and nothing else."""


def format_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                   line: str | None = None) -> str:
    """
    A warning as one ``warning: ...`` line, as every command prints them (``main`` makes it
    ``warnings.formatwarning``), not Python's ``file:line: Category`` form with the source line.

    >>> format_warning(UserWarning("short videos"), UserWarning, "run.py", 269)
    'warning: short videos\\n'
    """
    return f"warning: {message}\n"


def set_torch_threads(threads: int | None) -> None:
    """
    Set torch's thread count from ``--threads`` (``None``: torch's own choice).

    :param threads: threads for torch's operations, at least 1
    """
    if threads is None:
        return
    if threads < 1:
        raise ValueError(f"--threads must be at least 1, not {threads}")
    torch.set_num_threads(threads)


def check_option(flag: str, value: Any, ok: bool, what: str) -> None:
    """
    Refuse an option's value, naming the option: ``ValueError("FLAG must be WHAT, not VALUE")`` unless ``ok``.

    >>> check_option("--seed", -1, -1 >= 0, "at least 0")
    Traceback (most recent call last):
    ...
    ValueError: --seed must be at least 0, not -1

    :param flag: the option (``"--seed"``)
    :param value: its value
    :param ok: whether the value is acceptable (comparisons with NaN are false: write them so that NaN fails)
    :param what: what it must be (``"at least 0"``)
    """
    if not ok:
        raise ValueError(f"{flag} must be {what}, not {value}")


def check_fit_options(args: argparse.Namespace) -> None:
    """Refuse, before any data are read, ``fit-ranker`` option values no fit can have (naming the option)."""
    for flag, value in (("--steps", args.steps), ("--batch-size", args.batch_size),
                        ("--checkpoint-every", args.checkpoint_every)):
        check_option(flag, value, value >= 1, "at least 1")
    check_option("--lr", args.lr, math.isfinite(args.lr) and args.lr > 0, "a positive number")
    check_option("--seed", args.seed, args.seed >= 0, "at least 0")
    check_option("--workers", args.workers, args.workers >= 0, "at least 0 (0: gather pairs in the training process)")
    check_option("--dist-timeout", args.dist_timeout, math.isfinite(args.dist_timeout) and args.dist_timeout > 0,
                 "a positive number of seconds")
    if args.memory_limit is not None:
        check_option("--memory-limit", args.memory_limit, math.isfinite(args.memory_limit) and args.memory_limit > 0,
                     "a positive number of GiB")


def param_help(cls: type) -> dict[str, str]:
    """
    The ``:param name:`` lines of a class docstring (continuation lines joined), as plain text for ``--help``.

    Example:
        >>> class Job:
        ...     '''
        ...     :param steps: how many
        ...         environment steps
        ...     '''
        >>> param_help(Job)
        {'steps': 'how many environment steps'}

    :param cls: a documented class
    """
    found: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in (cls.__doc__ or "").splitlines():
        match = _PARAM.match(line)
        if match:
            current = found.setdefault(match.group(1), [match.group(2)])
        elif current is not None and line.strip() and not _FIELD.match(line.strip()):
            current.append(line.strip())
        else:
            current = None
    return {name: _ROLE.sub(r"\1", " ".join(text)).replace("``", "") for name, text in found.items()}


def add_settings_options(parser: argparse.ArgumentParser, cls: type) -> None:
    """
    One option per field of the dataclass ``cls``: ``--field-name`` (or ``metadata["flag"]``), typed from its
    annotation, with its default, ``metadata["choices"]``, its ``:param:`` line as help and ``metadata["group"]``
    as the help section. Fields without a default are required; booleans (default ``False``) are flags.

    :param parser: the command's parser
    :param cls: the settings dataclass
    """
    docs = param_help(cls)
    hints = typing.get_type_hints(cls)
    groups: dict[str, Any] = {}
    for f in fields(cls):
        group = f.metadata.get("group")
        target = parser if group is None else groups.setdefault(group, parser.add_argument_group(group))
        flag = f.metadata.get("flag", "--" + f.name.replace("_", "-"))
        kind = hints[f.name]
        args = [a for a in typing.get_args(kind) if a is not type(None)]
        base = args[0] if typing.get_origin(kind) in (typing.Union, types.UnionType) else kind
        kwargs: dict[str, Any] = {"dest": f.name, "help": docs.get(f.name, "")}
        if f.default is MISSING and f.default_factory is MISSING:
            kwargs["required"] = True
        else:
            # one of the two is set; mypy cannot narrow default_factory by `f.default is not MISSING`
            kwargs["default"] = f.default if f.default is not MISSING else f.default_factory()  # type: ignore[operator]
        if base is bool:
            kwargs["action"] = "store_true"
        elif typing.get_origin(base) is list:
            kwargs.update(nargs="+", type=typing.get_args(base)[0])
        else:
            kwargs["type"] = base
        if "choices" in f.metadata:
            kwargs["choices"] = f.metadata["choices"]
        if kwargs.get("default") is not None and kwargs.get("default") is not False:
            kwargs["help"] += " (default: %(default)s)"
        target.add_argument(flag, **kwargs)


def settings_from_args(cls: type, args: argparse.Namespace) -> Any:
    """The dataclass ``cls`` filled from the options :func:`add_settings_options` made."""
    return cls(**{f.name: getattr(args, f.name) for f in fields(cls)})


def add_preprocessing_options(parser: argparse.ArgumentParser) -> None:
    """The frame preprocessing options (``--every``, ``--fps``, ``--size``, ...), saved with the ranker."""
    group = parser.add_argument_group("frame preprocessing (videos only; saved with the ranker)")
    group.add_argument("--every", type=int, default=1, help="keep every n-th frame")
    group.add_argument("--fps", type=float, default=None, help="resample videos to this frame rate instead")
    group.add_argument("--size", type=int, default=None, help="resize frames to SIZE x SIZE pixels (default: "
                       "84 for frames over 128 pixels on a side, with a note; smaller frames keep their size)")
    group.add_argument("--crop", type=int, nargs=4, metavar=("X", "Y", "W", "H"), help="crop before resizing")
    group.add_argument("--flip", action="store_true", help="flip frames on both axes")
    group.add_argument("--trim-idle", type=float, default=None, metavar="SHARE",
                       help="drop still frames at the start and end of each video: those whose change to the next "
                       "frame is below SHARE (0-1) of the video's largest change (try 0.1)")
    group.add_argument("--no-autorotate", action="store_true",
                       help="keep frames as stored, ignoring the display matrix (phone videos: rotation)")


def preprocessing_from_args(args: argparse.Namespace, path: Path | None = None) -> FramePreprocessing:
    """The frame preprocessing of the options; with no ``--size`` (and no encoder), large frames get the default."""
    preprocessing = FramePreprocessing(every=args.every, fps=args.fps, crop=tuple(args.crop) if args.crop else None,
                                       size=None if args.size is None else (args.size, args.size), flip=args.flip,
                                       autorotate=not args.no_autorotate, trim_idle=args.trim_idle)
    if path is not None and not getattr(args, "encoder", None):
        preprocessing, note = with_default_size(preprocessing, path)
        if note:
            print(f"note: {note}")
    return preprocessing


def encoder_from_args(args: argparse.Namespace) -> FrozenEncoder | None:
    """The frozen encoder of ``--encoder`` and its options, or ``None`` without one."""
    if not args.encoder:
        return None
    try:
        architecture = json.loads(args.encoder_arch)
    except json.JSONDecodeError as error:
        raise ValueError(f"--encoder-arch is not JSON ({error}): {args.encoder_arch!r}") from error
    if not isinstance(architecture, dict):
        raise ValueError(f'--encoder-arch must be a JSON object such as {{"shape": [84, 84, 3]}}, not '
                         f"{args.encoder_arch!r}")
    if not all(math.isfinite(v) for v in args.encoder_mean):  # NaN features otherwise, found only in training
        raise ValueError(f"--encoder-mean must be finite numbers, not {' '.join(map(str, args.encoder_mean))}")
    if not all(math.isfinite(v) and v > 0 for v in args.encoder_std):
        raise ValueError(f"--encoder-std must be positive finite numbers, not {' '.join(map(str, args.encoder_std))}")
    return FrozenEncoder.from_file(args.encoder, kind=args.encoder_kind, mean=args.encoder_mean, std=args.encoder_std,
                                   architecture=architecture)


def read_videos(path: Path, preprocessing: FramePreprocessing, skip_bad: bool,
                encoder: FrozenEncoder | None = None, cache_dir: str | None = None,
                training_batch: int | None = None, memory_limit: float | None = None,
                reports: list[dict] | None = None, frame_shape: tuple[int, ...] | None = None,
                frame_shape_hint: str = "") -> tuple[list[np.ndarray], list[str]]:
    """
    Read a folder of videos for a command, printing warnings, skipped files and what was done to each video.
    ``frame_shape`` and ``frame_shape_hint`` are :func:`read_trajectories`'.

    :return: the trajectories and their source files
    """
    if cache_dir and encoder is not None:
        check_writable_folder(cache_dir, "feature cache (--cache)")  # before any video is encoded
    cache = FeatureCache(cache_dir) if cache_dir and encoder is not None else None
    limit = None if memory_limit is None else int(memory_limit * 1024**3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames, sources, problems = read_trajectories(path, preprocessing, skip_bad=skip_bad, encoder=encoder,
                                                      cache=cache, memory_limit=limit,
                                                      training_batch=training_batch, reports=reports,
                                                      frame_shape=frame_shape, frame_shape_hint=frame_shape_hint)
    for warning in caught:  # every one, also repeats (one per bad file)
        sys.stderr.write(format_warning(warning.message, warning.category, warning.filename, warning.lineno))
    if problems:
        print(f"skipped {len(problems)} bad file(s) of {len(problems) + len(frames)}", file=sys.stderr)
    for report in reports or []:
        done = [f"turned {report['rotation']} degrees (display matrix)"] if report.get("rotation") else []
        if "trimmed" in report:
            start, end = report["trimmed"]
            done.append(f"trimmed {start} idle frames at the start, {end} at the end")
        if done:
            print(f"{report['name']}: {', '.join(done)}; {report['frames']} frames kept")
    return frames, [str(s.path) for s in sources]
