"""``sb3-r2r fit-ranker`` (videos, arrays, a LeRobot dataset or a frame store; the work is
:func:`~sb3_rank2reward.fitting.fit_ranker_run`) and ``sb3-r2r eval-ranker``."""

from __future__ import annotations

import argparse
import json
import math
from functools import partial
from pathlib import Path

from sb3_rank2reward.analysis.reward_curves import plot_reward_curves, reward_curves, viewpoint_line, voc_per_viewpoint
from sb3_rank2reward.analysis.reward_video import VIDEO_FPS, write_ranker_videos
from sb3_rank2reward.cli.options import (
    add_dataset_options,
    add_preprocessing_options,
    add_settings_options,
    check_fit_options,
    check_option,
    dataset_selection,
    encoder_from_args,
    preprocessing_from_args,
    set_torch_threads,
    settings_from_args,
)
from sb3_rank2reward.data import expected_frame_shape, is_array_input, load_named_trajectory_arrays
from sb3_rank2reward.fit_config import STORE_GROUP, FitConfig
from sb3_rank2reward.fitting import (
    EVAL_FILES,
    check_not_a_recording_root,
    fit_ranker_run,
    is_store,
    read_videos,
)
from sb3_rank2reward.ranker import Ranker
from sb3_rank2reward.serialization import check_replaceable, write_directory_atomically
from sb3_rank2reward.video.recording import Recording


def cmd_fit_ranker(args: argparse.Namespace) -> int:
    """``sb3-r2r fit-ranker``: a ranker from videos, arrays or a frame store (data-parallel under torchrun)."""
    set_torch_threads(args.threads)
    check_fit_options(args)
    config = settings_from_args(FitConfig, args)  # before any data are read
    run = fit_ranker_run(args.input, args.out, config, preprocessing=preprocessing_from_args(args),
                         encoder=encoder_from_args(args), resume=args.resume, skip_bad=args.skip_bad,
                         cache=args.cache, memory_limit=args.memory_limit, selection=dataset_selection(args),
                         device=args.device, dist_timeout=args.dist_timeout)
    if run.wrote is not None:  # rank 0 of a data-parallel fit, or a fit alone
        print(json.dumps(run.summary, indent=2))
        print(f"wrote {run.wrote}")
    return 0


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
                                          frame_shape=frame_shape, frame_shape_hint=hint,
                                          selection=dataset_selection(args))
    result = reward_curves(ranker, trajectories, names)
    frames = trajectories
    if args.video and ranker.input_encoder is not None:  # the ranker read features: the videos' frames are shown
        frames, frame_names = read_videos(path, ranker.preprocessing, args.skip_bad,
                                          selection=dataset_selection(args))
        if frame_names != names:
            raise ValueError(f"{path}: the videos changed while they were read: read them again")
    recording = Recording.find(path)
    viewpoints = voc_per_viewpoint(result, recording.camera_poses) if recording and recording.camera_poses else []
    if viewpoints:
        result["summary"]["viewpoints"] = viewpoints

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
    if viewpoints:
        print(viewpoint_line(viewpoints))
    videos = f", and {len(frames)} reward videos in {out}/{EVAL_FILES[2]}" if args.video else ""
    print(f"wrote {out}/summary.json and {out}/curves.png{videos}")
    return 0


def add_fit_ranker_command(commands: argparse._SubParsersAction) -> None:
    """``fit-ranker``."""
    fit = commands.add_parser("fit-ranker", help="train a ranker on expert videos (or arrays, or a frame store; "
                              "data-parallel under torchrun)")
    fit.add_argument("input", help="folder of videos / frame folders (nested), .npz / .npy arrays, or a store")
    fit.add_argument("--out", required=True, help="ranker directory to write (config.json, weights.pt, metrics.json)")
    groups = add_settings_options(fit, FitConfig)
    fit.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    fit.add_argument("--skip-bad", action="store_true", help="warn about bad files and go on without them")
    fit.add_argument("--threads", type=int, default=None,
                     help="torch threads (default: torch's choice; use 1 when other jobs share the cores)")
    fit.add_argument("--memory-limit", type=float, default=None, metavar="GIB",
                     help="refuse a corpus whose decoded frames and training would need more than this (default: "
                     "80%% of the memory available)")
    add_preprocessing_options(fit)
    add_dataset_options(fit)
    scale = groups[STORE_GROUP]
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
    add_dataset_options(evaluate)
    evaluate.set_defaults(run=cmd_eval_ranker)
