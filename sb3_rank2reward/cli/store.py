"""``sb3-r2r index-videos``, and ``sb3-r2r fit-ranker STORE`` (alone or under ``torchrun``)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from sb3_rank2reward.analysis.reward_curves import plot_reward_curves, reward_curves
from sb3_rank2reward.cli.options import (
    RANKER_DIR_FILES,
    add_dataset_options,
    add_preprocessing_options,
    dataset_selection,
    encoder_from_args,
    preprocessing_from_args,
    set_torch_threads,
)
from sb3_rank2reward.data import split_trajectories
from sb3_rank2reward.distributed import DistInfo, init_distributed, shutdown
from sb3_rank2reward.serialization import check_model_dir_replaceable, check_writable_folder
from sb3_rank2reward.store.features import encode_store, features_path, load_store_encoder
from sb3_rank2reward.store.fit import fit_ranker_from_store
from sb3_rank2reward.store.format import INDEX_FILE, FrameStore, LazyTrajectories, read_index
from sb3_rank2reward.store.indexing import DEFAULT_SHARD_MB, check_preprocessing, index_videos
from sb3_rank2reward.video import FrozenEncoder
from sb3_rank2reward.video.preprocess import FramePreprocessing
from sb3_rank2reward.video.recording import RECORDING_FILE, Recording


def is_store(path: Path) -> bool:
    """Whether ``path`` is a store folder (frames or features)."""
    return path.is_dir() and (path / INDEX_FILE).is_file()


def fit_checkpoint(out: Path, resume: bool, check: bool = True) -> Path:
    """
    Where ``fit-ranker --out OUT`` keeps its training state; one left by an interrupted fit is continued with
    ``--resume`` and otherwise refused, never deleted.

    :param out: the ranker directory to write
    :param resume: ``--resume`` was given
    :param check: refuse an interrupted fit's state without ``--resume`` (the process that writes it does)
    """
    checkpoint = out.with_name(f".{out.name}.checkpoint.pt")
    if check and checkpoint.exists() and not resume:
        raise FileExistsError(f"{checkpoint} holds an interrupted fit of {out}: pass --resume to continue it, or "
                              "remove it to start again")
    return checkpoint


def cmd_index_videos(args: argparse.Namespace) -> int:
    """``sb3-r2r index-videos``: decode and preprocess a corpus once into a store."""
    check_writable_folder(args.out, "frame store")  # before any video is decoded
    report = index_videos(args.videos, args.out, preprocessing_from_args(args), skip_bad=args.skip_bad,
                          shard_mb=args.shard_mb, selection=dataset_selection(args))
    recording = Recording.find(args.videos)
    if recording is not None and not (Path(args.out) / RECORDING_FILE).exists():
        recording.save(args.out)  # the camera settings travel with the store, as with a video folder
    for problem in report.skipped:
        print(f"warning: skipped: {problem}", file=sys.stderr)
    store = FrameStore(args.out)
    rate = report.new_frames / max(report.seconds, 1e-9)
    status = ("up to date: " if not report.new_trajectories else "resumed: ") if report.resumed else ""
    print(f"{status}added {report.new_trajectories} trajectories, "
          f"{report.new_frames} frames ({rate:.0f} frames/s); {args.out} holds {len(store.trajectories)} "
          f"trajectories, {store.n_frames} frames of {tuple(store.shape)} in {len(store.index['shards'])} shards")
    return 0


def _asked_preprocessing(args: argparse.Namespace) -> FramePreprocessing | None:
    """The preprocessing the options ask for, or ``None`` where none was given (take the store's)."""
    asked = preprocessing_from_args(args)
    return None if asked == FramePreprocessing() else asked


def _open_input(args: argparse.Namespace, info: DistInfo) -> tuple[FrameStore, FrozenEncoder | None]:
    """The store to train on (frames, or the encoder's features, computed first if needed) and its encoder."""
    root = Path(args.input)
    asked = _asked_preprocessing(args)
    if asked is not None:
        check_preprocessing(root, read_index(root).get("preprocessing"), asked.to_json())
    encoder = encoder_from_args(args)
    if encoder is None:
        store = FrameStore(root)
        return store, load_store_encoder(store)
    features = features_path(root, encoder)
    if not (is_store(features) and read_index(features).get("complete")):
        features = encode_store(FrameStore(root), encoder, info)
    return FrameStore(features), encoder


def cmd_fit_ranker_store(args: argparse.Namespace) -> int:
    """``sb3-r2r fit-ranker STORE``: train from a store; data-parallel when started by ``torchrun``."""
    set_torch_threads(args.threads)
    out = Path(args.out)
    writes = int(os.environ.get("RANK", "0")) == 0  # rank 0 writes the ranker; others may see another disk
    if writes:
        check_model_dir_replaceable(out, "ranker", RANKER_DIR_FILES)  # before the training, not after it
    checkpoint = fit_checkpoint(out, args.resume, check=writes)
    info = init_distributed(args.dist_timeout, device=None if args.device == "auto" else args.device)
    try:
        store, encoder = _open_input(args, info)
        names = store.sources
        train_idx, val_idx = split_trajectories(len(store.trajectories), args.val_fraction, args.seed, names)
        ranker, metrics = fit_ranker_from_store(
            store, train_idx, val_idx, loss=args.loss, use_mixup=not args.no_mixup, n_steps=args.steps,
            batch_size=args.batch_size, learning_rate=args.lr, goal=args.goal, frame_preprocessing=store.preprocessing,
            checkpoint_path=checkpoint, checkpoint_every=args.checkpoint_every, seed=args.seed, workers=args.workers,
            info=info)
        if not info.is_main:
            return 0
        ranker.input_encoder = encoder
        metrics["input"] = str(Path(args.input).resolve())
        metrics["train_videos"] = [names[i] for i in train_idx]
        metrics["val_videos"] = [names[i] for i in val_idx]
        files: dict = {"metrics.json": metrics}
        recording = Recording.find(args.input)
        if recording is not None:
            files[RECORDING_FILE] = recording.to_json()
        if val_idx:
            curves = reward_curves(ranker, LazyTrajectories(store, val_idx), [names[i] for i in val_idx])
            files["val_curves.png"] = plot_reward_curves(curves, title="held-out videos")
        ranker.save(out, extra_files=files, replaces=RANKER_DIR_FILES)  # rank 0 only, atomically
        summary = {k: v for k, v in metrics.items() if k not in ("history", "train_videos", "val_videos", "input")}
        print(json.dumps(summary, indent=2))
        print(f"wrote {out}")
        return 0
    finally:
        shutdown(info)


def add_index_videos_command(commands: argparse._SubParsersAction) -> None:
    """``index-videos``."""
    index = commands.add_parser("index-videos", help="decode and preprocess videos once into a frame store "
                                "(shards on disk) that fit-ranker reads with bounded memory")
    index.add_argument("videos", help="folder of videos / frame folders (nested)")
    index.add_argument("--out", required=True, help="store folder; an interrupted run resumes, new videos are added")
    index.add_argument("--skip-bad", action="store_true", help="warn about bad files and go on without them")
    index.add_argument("--shard-mb", type=float, default=DEFAULT_SHARD_MB,
                       help="close a shard once it holds this many MiB (whole trajectories)")
    add_preprocessing_options(index)
    add_dataset_options(index)
    index.set_defaults(run=cmd_index_videos)
