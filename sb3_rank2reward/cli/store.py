"""``sb3-r2r index-videos``: a frame store from videos (``fit-ranker STORE`` fits from it)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sb3_rank2reward.cli.options import (
    add_dataset_options,
    add_preprocessing_options,
    dataset_selection,
    preprocessing_from_args,
)
from sb3_rank2reward.serialization import check_writable_folder
from sb3_rank2reward.store.format import FrameStore
from sb3_rank2reward.store.indexing import DEFAULT_SHARD_MB, index_videos
from sb3_rank2reward.video.recording import RECORDING_FILE, Recording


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
