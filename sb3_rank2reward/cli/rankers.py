"""``sb3-r2r fit-ranker`` (from videos or arrays; a frame store goes to :mod:`~sb3_rank2reward.cli.store`) and
``sb3-r2r eval-ranker``."""

from __future__ import annotations

import argparse
import json
import math
import os
from functools import partial
from pathlib import Path

from sb3_rank2reward.analysis.reward_curves import plot_reward_curves, reward_curves
from sb3_rank2reward.analysis.reward_video import VIDEO_FPS, write_ranker_videos
from sb3_rank2reward.cli.options import (
    EVAL_FILES,
    RANKER_DIR_FILES,
    add_preprocessing_options,
    check_fit_options,
    check_option,
    encoder_from_args,
    preprocessing_from_args,
    read_videos,
    set_torch_threads,
)
from sb3_rank2reward.cli.store import cmd_fit_ranker_store, fit_checkpoint, is_store
from sb3_rank2reward.data import (
    as_trajectories,
    expected_frame_shape,
    is_array_input,
    load_named_trajectory_arrays,
    split_trajectories,
)
from sb3_rank2reward.distributed import launched_by_torchrun
from sb3_rank2reward.ranker import Ranker, fit_ranker
from sb3_rank2reward.serialization import check_model_dir_replaceable, check_replaceable, write_directory_atomically
from sb3_rank2reward.video.recording import HORIZON_FOLDER, RECORDING_FILE, Recording
from sb3_rank2reward.video.sources import VIDEO_SUFFIXES


def cmd_fit_ranker(args: argparse.Namespace) -> int:
    """``sb3-r2r fit-ranker``: a ranker from videos or arrays."""
    set_torch_threads(args.threads)
    check_fit_options(args)  # (a store's fit too: it is dispatched below)
    path, out = Path(args.input), Path(args.out)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if is_store(path):
        return cmd_fit_ranker_store(args)
    check_out_outside_input(out, path)
    check_not_a_recording_root(path, "train")
    check_model_dir_replaceable(out, "ranker", RANKER_DIR_FILES)  # before the training, not after it
    checkpoint = fit_checkpoint(out, args.resume)
    if launched_by_torchrun():
        raise ValueError(f"{path}: data-parallel fit-ranker reads a frame store; make one first with "
                         "sb3-r2r index-videos")
    preprocessing, encoder, recording = None, None, None
    reports: list[dict] = []
    if is_array_input(path):
        trajectories, names = load_named_trajectory_arrays(path)
        if path.is_dir() and any(f.suffix.lower() in VIDEO_SUFFIXES for f in path.iterdir()):
            print(f"note: {path} holds .npy arrays beside videos: the ranker learns from the arrays (states)")
    else:
        preprocessing = preprocessing_from_args(args, path)
        encoder = encoder_from_args(args)
        trajectories, names = read_videos(path, preprocessing, args.skip_bad, encoder, args.cache,
                                           training_batch=args.batch_size, memory_limit=args.memory_limit,
                                           reports=reports)
        recording = Recording.find(path)
    trajectories, _ = as_trajectories(trajectories, names=names)  # all checked, each named by its file
    train_idx, val_idx = split_trajectories(len(trajectories), args.val_fraction, args.seed, names)
    ranker, metrics = fit_ranker(
        [trajectories[i] for i in train_idx], loss=args.loss, use_mixup=not args.no_mixup, n_steps=args.steps,
        batch_size=args.batch_size, learning_rate=args.lr, seed=args.seed,
        val_trajectories=[trajectories[i] for i in val_idx] or None, goal=args.goal,
        frame_preprocessing=None if preprocessing is None else preprocessing.to_json(),
        checkpoint_path=checkpoint, checkpoint_every=args.checkpoint_every)
    ranker.input_encoder = encoder
    # the training input, relative to the ranker directory (so that the two can move together), and as it was
    metrics["input"] = os.path.relpath(path.resolve(), out.resolve())
    metrics["input_absolute"] = str(path.resolve())
    metrics["input_trajectories"] = len(trajectories)
    metrics["train_videos"] = [names[i] for i in train_idx]
    metrics["val_videos"] = [names[i] for i in val_idx]
    if reports:
        metrics["videos"] = {r["name"]: {k: v for k, v in r.items() if k != "name"} for r in reports}
    files: dict = {"metrics.json": metrics}
    if recording is not None:
        files[RECORDING_FILE] = recording.to_json()
    if val_idx and preprocessing is not None:
        curves = reward_curves(ranker, [trajectories[i] for i in val_idx], [names[i] for i in val_idx])
        files["val_curves.png"] = plot_reward_curves(curves, title="held-out videos")
    ranker.save(out, extra_files=files, replaces=RANKER_DIR_FILES)
    summary = {k: v for k, v in metrics.items() if k not in ("history", "train_videos", "val_videos", "input",
                                                             "input_absolute", "input_trajectories", "videos")}
    print(json.dumps(summary, indent=2))
    print(f"wrote {out}")
    return 0


def check_out_outside_input(out: Path, path: Path) -> None:
    """
    Refuse a ranker directory ``out`` inside the input folder ``path``: its files would be read as input by the
    next fit from that folder (``weights.pt`` as a video, say).

    :param out: ``--out``
    :param path: the input folder (or file: nothing is refused)
    """
    if path.is_dir() and path.resolve() in out.resolve().parents:
        raise ValueError(f"--out {out} lies inside the input folder {path}: the ranker's files would then be read "
                         "as input; choose a folder outside it")


def check_not_a_recording_root(path: Path, split: str) -> None:
    """
    Refuse the top folder of a ``record-demos`` recording as input: its ``train/``, ``test/`` and ``horizon/``
    together would mix the held-out episodes into a fit and count ``horizon/``'s copies of each episode twice.

    :param path: the input folder
    :param split: the subfolder the command should read (``"train"`` to fit, ``"test"`` to evaluate)
    """
    if path.is_dir() and Recording.load(path) is not None and (path / split).is_dir():
        raise ValueError(f"{path} is a record-demos recording, whose train/, test/ and {HORIZON_FOLDER}/ hold "
                         f"different or repeated episodes: pass {path / split}")


def cmd_eval_ranker(args: argparse.Namespace) -> int:
    """``sb3-r2r eval-ranker``: per-frame rewards, VOC and curves of held-out videos."""
    ranker = Ranker.load(args.ranker)
    path = Path(args.videos)
    if is_store(path):
        raise ValueError(f"{path} is a frame store: eval-ranker reads videos or arrays (those the store was made "
                         "from, say)")
    out = Path(args.out) if args.out else Path(args.ranker) / "eval"
    check_eval = partial(check_replaceable, names=EVAL_FILES, what="ranker evaluation")
    check_eval(out)
    check_not_a_recording_root(path, "test")
    arrays = is_array_input(path)
    if args.video:
        check_option("--video-fps", args.video_fps, math.isfinite(args.video_fps) and args.video_fps > 0,
                     "a positive number of frames per second")
        if arrays and not (ranker.spec.kind == "image" and ranker.input_encoder is None):
            raise ValueError(f"--video draws the frames beside their rewards: {path} holds arrays of "
                             f"{'features' if ranker.input_encoder is not None else 'states'}, not frames; pass the "
                             "videos instead")
    if arrays:
        trajectories, names = load_named_trajectory_arrays(path)
    else:
        preprocessing = ranker.preprocessing
        frame_shape, hint = expected_frame_shape(ranker)
        trajectories, names = read_videos(path, preprocessing, args.skip_bad, ranker.input_encoder, args.cache,
                                          frame_shape=frame_shape, frame_shape_hint=hint)
    result = reward_curves(ranker, trajectories, names)
    frames = trajectories
    if args.video and ranker.input_encoder is not None:  # the ranker read features: the videos' frames are shown
        frames, frame_names = read_videos(path, ranker.preprocessing, args.skip_bad)
        if frame_names != names:
            raise ValueError(f"{path}: the videos changed while they were read: read them again")

    def fill(folder: Path) -> None:
        (folder / EVAL_FILES[0]).write_text(json.dumps(result, indent=2))
        (folder / EVAL_FILES[1]).write_bytes(plot_reward_curves(result, title=path.name))
        if args.video:
            write_ranker_videos(folder / EVAL_FILES[2], result, frames, fps=args.video_fps)

    write_directory_atomically(out, fill, check=check_eval)
    summary = result["summary"]
    print(f"{summary['n_videos']} videos: VOC {summary['voc_mean']:.3f} ± {summary['voc_std']:.3f}, "
          f"Pearson(p_RF, t/T) {summary['pearson_t_mean']:.3f}, increasing steps {summary['increasing_mean']:.2f}"
          + (f", goal AUC {summary['goal_auc']:.3f}" if "goal_auc" in summary else ""))
    videos = f", and {len(frames)} reward videos in {out}/{EVAL_FILES[2]}" if args.video else ""
    print(f"wrote {out}/summary.json and {out}/curves.png{videos}")
    return 0


def add_fit_ranker_command(commands: argparse._SubParsersAction) -> None:
    """``fit-ranker``."""
    fit = commands.add_parser("fit-ranker", help="train a ranker on expert videos (or arrays, or a frame store; "
                              "data-parallel under torchrun)")
    fit.add_argument("input", help="folder of videos / frame folders (nested), .npz / .npy arrays, or a store")
    fit.add_argument("--out", required=True, help="ranker directory to write (config.json, weights.pt, metrics.json)")
    fit.add_argument("--loss", choices=["bce", "bt"], default="bce")
    fit.add_argument("--steps", type=int, default=5000)
    fit.add_argument("--batch-size", type=int, default=96)
    fit.add_argument("--lr", type=float, default=1e-4)
    fit.add_argument("--no-mixup", action="store_true")
    fit.add_argument("--val-fraction", type=float, default=0.1, help="share of trajectories held out")
    fit.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    fit.add_argument("--checkpoint-every", type=int, default=500)
    fit.add_argument("--skip-bad", action="store_true", help="warn about bad files and go on without them")
    fit.add_argument("--goal", choices=["last-frame"], default=None,
                     help="condition the ranker on each video's last frame (the paper's Ego4D setting)")
    fit.add_argument("--seed", type=int, default=0)
    fit.add_argument("--threads", type=int, default=None,
                     help="torch threads (default: torch's choice; use 1 when other jobs share the cores)")
    fit.add_argument("--memory-limit", type=float, default=None, metavar="GIB",
                     help="refuse a corpus whose decoded frames and training would need more than this (default: "
                     "80%% of the memory available)")
    add_preprocessing_options(fit)
    scale = fit.add_argument_group("frame store and torchrun (input a store from index-videos)")
    scale.add_argument("--workers", type=int, default=1, help="data-loader processes gathering pairs, per rank")
    scale.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                       help="where to train (auto: the GPU of LOCAL_RANK if there is one; NCCL then, else gloo)")
    scale.add_argument("--dist-timeout", type=float, default=300.0,
                       help="seconds a rank waits for the others before stopping with an error")
    enc = fit.add_argument_group("frozen pretrained encoder (default: a small CNN trained with the ranker)")
    enc.add_argument("--encoder", help="local file: a TorchScript module, or a state dict (see --encoder-kind)")
    enc.add_argument("--encoder-kind", choices=["torchscript", "export", "small_cnn"], default="torchscript")
    enc.add_argument("--encoder-mean", type=float, nargs=3, default=[0.0, 0.0, 0.0],
                     help="per-channel mean of its input, pixels scaled to [0, 1]")
    enc.add_argument("--encoder-std", type=float, nargs=3, default=[1.0, 1.0, 1.0])
    enc.add_argument("--encoder-arch", default="{}", help='small_cnn only, JSON: {"shape": [H, W, 3], ...}')
    enc.add_argument("--cache", help="folder to cache encoder features in, so repeated training skips encoding")
    fit.set_defaults(run=cmd_fit_ranker)


def add_eval_ranker_command(commands: argparse._SubParsersAction) -> None:
    """``eval-ranker``."""
    evaluate = commands.add_parser("eval-ranker", help="reward of each frame of held-out videos, VOC and curves")
    evaluate.add_argument("ranker", help="ranker directory")
    evaluate.add_argument("videos", help="folder of videos (preprocessed with the ranker's settings) or arrays")
    evaluate.add_argument("--out", help="output folder (default RANKER/eval)")
    evaluate.add_argument("--skip-bad", action="store_true")
    evaluate.add_argument("--cache", help="folder for cached encoder features (rankers with --encoder)")
    evaluate.add_argument("--video", action="store_true",
                          help="also write, per video, OUT/videos/NAME.mp4: each frame beside its reward curve, a "
                          "cursor at the frame (goal-conditioned rankers: and the curve under another video's goal)")
    evaluate.add_argument("--video-fps", type=float, default=VIDEO_FPS,
                          help="frames per second of those videos (default: %(default)s)")
    evaluate.set_defaults(run=cmd_eval_ranker)
