"""``sb3-r2r demo`` (the built-in Pendulum job) and ``sb3-r2r record-demos`` (scripted expert videos)."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from sb3_rank2reward.cli.options import check_option
from sb3_rank2reward.demo import reference_returns, result_row, train_pendulum
from sb3_rank2reward.envs.camera import CameraJitter, ViewSampler, parse_offset
from sb3_rank2reward.envs.metaworld import DEFAULT_EPISODE_STEPS, DEFAULT_FRAME_SIZE
from sb3_rank2reward.experts import collect_pendulum_demos
from sb3_rank2reward.experts.metaworld import EXPERT_AIMS, check_expert_aim
from sb3_rank2reward.reward import METHODS
from sb3_rank2reward.serialization import check_writable_folder
from sb3_rank2reward.video import FramePreprocessing, Recording, write_video
from sb3_rank2reward.video.recording import HORIZON_FOLDER, RECORDING_FILE

MAX_FRAME_SIZE = 2048
"""The largest ``record-demos --size``, pixels a side: an episode of 200 such frames is 2.5 GB already."""


def cmd_demo(args: argparse.Namespace) -> int:
    """``sb3-r2r demo``: the built-in Pendulum job."""
    for name in ("steps", "demos", "eval_episodes"):  # checked before any episode runs
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be at least 1, not {getattr(args, name)}")
    for seed in args.seeds:
        check_option("--seeds", seed, seed >= 0, "at least 0 each")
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
    """``sb3-r2r record-demos``: scripted expert videos (and states)."""
    out = Path(args.out)
    _check_recording_options(args, out)
    n_test = round(args.test_fraction * args.episodes)
    viewpoints = _viewpoints(args, n_train=args.episodes - n_test)
    if args.env == "pendulum":
        if args.fixed_variation is not None:
            raise ValueError("--fixed-variation: Meta-World tasks only, not pendulum")
        if args.action_noise:
            raise ValueError("--action-noise: Meta-World tasks only, not pendulum")
        if args.steps_after_success is not None:
            raise ValueError("--steps-after-success: Meta-World tasks only, not pendulum")
        if args.horizon is not None:
            raise ValueError("--horizon: Meta-World tasks only, not pendulum (its videos run the whole episode)")
        if viewpoints is not None:
            raise ValueError("--camera-jitter, --camera-offset and --views: Meta-World tasks only, not pendulum")
        recording = Recording(env="Pendulum-v1", frame_size=args.size)
        demos = collect_pendulum_demos(args.episodes, seed=args.seed, render=True)
        resize = FramePreprocessing(size=(args.size, args.size))
        episodes: Iterable[dict] = [{"frames": resize.batch(f), "states": s}
                                    for f, s in zip(demos["frames"], demos["states"], strict=True)]
    else:
        from sb3_rank2reward.experts.metaworld import iter_metaworld_demos  # needs metaworld: imported on use

        horizon = DEFAULT_EPISODE_STEPS if args.horizon is None else args.horizon
        episodes = iter_metaworld_demos(args.env, args.episodes, seed=args.seed, camera=args.camera,
                                        size=args.size, max_steps=args.max_steps,
                                        steps_after_success=(10 if args.steps_after_success is None
                                                             else args.steps_after_success),
                                        fixed_variation=args.fixed_variation, action_noise=args.action_noise,
                                        horizon=horizon, aim=args.expert_aim, viewpoints=viewpoints)
        jitter = None if viewpoints is None else (
            viewpoints.jitter.to_json() if viewpoints.jitter else {"fixed_offset": viewpoints.fixed_offset})
        recording = Recording(env=args.env, camera=args.camera, frame_size=args.size,
                              fixed_variation=args.fixed_variation,
                              expert_action_noise=args.action_noise or None, horizon=horizon or None,
                              expert_aim=None if args.expert_aim == "wrist" else args.expert_aim,
                              camera_jitter=jitter, views=None if args.views == 1 else args.views)
    _write_episodes(episodes, out, recording, args.env, n_train=args.episodes - n_test, fps=args.video_fps,
                    save_states=args.save_states)
    views = f" ({args.views} views of each episode)" if args.views > 1 else ""
    print(f"wrote {args.episodes - n_test} train and {n_test} test episodes{views} of {args.env} to {out}")
    if recording.horizon:
        print(f"wrote the same episodes run on to {recording.horizon} steps, the discriminator's expert videos, to "
              f"{out / HORIZON_FOLDER} (train uses them by default)")
    return 0


def _viewpoints(args: argparse.Namespace, n_train: int) -> ViewSampler | None:
    """The viewpoints of ``--camera-jitter``, ``--camera-offset``, ``--held-out-azimuth`` and ``--views``
    (``None``: every episode from ``--camera`` itself)."""
    if args.held_out_azimuth is not None and args.camera_jitter is None:
        raise ValueError("--held-out-azimuth: needs --camera-jitter (it holds a band of the jitter's azimuths out)")
    if args.camera_jitter is None and args.camera_offset is None and args.views == 1:
        return None
    jitter = None if args.camera_jitter is None else CameraJitter.parse(
        args.camera_jitter, None if args.held_out_azimuth is None else tuple(args.held_out_azimuth))
    offset = None if args.camera_offset is None else parse_offset(args.camera_offset)
    return ViewSampler(jitter, offset, views=args.views, seed=args.seed, n_train=n_train)


def _check_recording_options(args: argparse.Namespace, out: Path) -> None:
    """Refuse, before anything is recorded, counts no recording can have and an ``--out`` with a recording or
    with any of the files this one would write."""
    if args.episodes < 1:
        raise ValueError(f"--episodes must be at least 1, not {args.episodes}")
    if not 0 <= args.test_fraction < 1:  # nan too
        raise ValueError(f"--test-fraction must lie in [0, 1), not {args.test_fraction}")
    if args.episodes - round(args.test_fraction * args.episodes) < 1:
        raise ValueError(f"--test-fraction {args.test_fraction} of {args.episodes} episodes leaves none to train on")
    for name in ("size", "video_fps"):
        if not getattr(args, name) > 0:
            raise ValueError(f"--{name.replace('_', '-')} must be positive, not {getattr(args, name)}")
    check_option("--video-fps", args.video_fps, math.isfinite(args.video_fps), "a finite frame rate")
    check_option("--size", args.size, args.size <= MAX_FRAME_SIZE, f"at most {MAX_FRAME_SIZE} pixels")
    check_option("--seed", args.seed, args.seed >= 0, "at least 0")
    if args.env != "pendulum":  # Meta-World's episode lengths (pendulum's episodes run their own 200 steps)
        check_option("--max-steps", args.max_steps, args.max_steps >= 1, "at least 1")
        for flag, value in (("--steps-after-success", args.steps_after_success), ("--horizon", args.horizon)):
            if value is not None:
                check_option(flag, value, value >= 0, "at least 0")
    check_expert_aim(args.env, args.expert_aim)
    check_writable_folder(out, "recording", beside=True)  # written beside --out, then moved in
    if (out / RECORDING_FILE).exists():
        # new episodes would replace some of the old ones' files and leave the rest, mixing two recordings
        raise FileExistsError(f"--out {out} holds a recording already ({RECORDING_FILE}): record into a new folder, "
                              "or remove this one")
    _check_env(args.env)
    check_option("--views", args.views, args.views >= 1, "at least 1")
    n_train = args.episodes - round(args.test_fraction * args.episodes)
    horizon = args.env != "pendulum" and args.horizon != 0  # Meta-World writes horizon/ unless --horizon 0
    _refuse_taken([out / file for file in _recording_files(args.env, args.episodes, n_train, horizon,
                                                            args.save_states, args.views)])


def _check_env(env: str) -> None:
    """Refuse an ``--env`` without a scripted expert, saying that Pendulum-v1 is ``pendulum`` here."""
    if env == "pendulum":
        return
    from sb3_rank2reward.experts.metaworld import expert_policy  # needs metaworld: imported on use

    try:
        expert_policy(env)
    except ValueError as error:
        raise ValueError(f"--env {env!r}: record-demos records 'pendulum' (Pendulum-v1) or a Meta-World v3 task "
                         f"with a scripted expert; {error}") from None


def _episode_folders(i: int, n_train: int, horizon: bool) -> list[Path]:
    """The folders, relative to ``--out``, that episode ``i`` is written into (``train`` or ``test``, and
    ``horizon/`` with a horizon)."""
    split = "train" if i < n_train else "test"
    return [Path(split), *([Path(HORIZON_FOLDER) / split] if horizon else [])]


def _video_files(name: str, i: int, views: int) -> list[str]:
    """The video files of episode ``i`` of a recording named ``name``: one, or one per view
    (``NAME_IIII.viewV.mp4``, views of one episode sharing its name)."""
    if views == 1:
        return [f"{name}_{i:04d}.mp4"]
    return [f"{name}_{i:04d}.view{v}.mp4" for v in range(views)]


def _episode_files(name: str, i: int, save_states: bool, views: int = 1) -> list[str]:
    """The file names of episode ``i`` of a recording named ``name``: its videos, and its states if saved."""
    return [*_video_files(name, i, views), *([f"{name}_{i:04d}.states.npy"] if save_states else [])]


def _recording_files(name: str, n_episodes: int, n_train: int, horizon: bool, save_states: bool,
                     views: int = 1) -> list[Path]:
    """Every episode file a recording writes, relative to its ``--out`` (``recording.json`` aside)."""
    return [folder / file for i in range(n_episodes) for folder in _episode_folders(i, n_train, horizon)
            for file in _episode_files(name, i, save_states, views)]


def _refuse_taken(files: list[Path]) -> None:
    """Refuse a recording whose files exist already (new episodes would replace some of them)."""
    taken = [str(file) for file in files if file.exists()]
    if taken:
        raise FileExistsError(f"{taken[0]} exists already ({len(taken)} of the recording's files do): record "
                              "into a new folder")


def _write_episodes(episodes: Iterable[dict], out: Path, recording: Recording, name: str, n_train: int,
                    fps: float, save_states: bool) -> None:
    """
    Write each episode as it comes (only one is held in memory) into a folder beside ``out``, and move the files
    into ``out`` once all are written: a recording that fails or is stopped leaves nothing in ``out``.

    :param episodes: dicts with ``frames``, ``states`` and, for Meta-World, ``ranker_frames`` (and ``views`` and
        ``poses`` where filmed from other viewpoints: their poses go into ``recording.json``)
    :param out: the recording's folder (``train``, ``test``, ``horizon`` and ``recording.json`` go in it)
    :param recording: how the videos were made (its ``horizon`` decides whether ``horizon/`` is written)
    :param name: the file names' prefix
    :param n_train: the first ``n_train`` episodes go to ``train``, the rest to ``test``
    :param fps: the videos' frame rate
    :param save_states: also write each episode's states (``.states.npy``)
    """
    partial = out.with_name(f".{out.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    poses: dict[str, dict] = {}
    try:
        for i, episode in enumerate(episodes):
            end = episode.get("ranker_frames", len(episode["frames"]))
            views = episode.get("views", [episode["frames"]])
            videos = _video_files(name, i, len(views))
            poses.update({video: pose.to_json() for video, pose in zip(videos, episode.get("poses", []),
                                                                        strict=False)})
            for folder in _episode_folders(i, n_train, bool(recording.horizon)):
                stop = len(episode["frames"]) if folder.parts[0] == HORIZON_FOLDER else end
                for video, frames in zip(videos, views, strict=True):
                    write_video(partial / folder / video, frames[:stop], fps=fps)
                if save_states:
                    np.save(partial / folder / f"{name}_{i:04d}.states.npy", episode["states"][:stop])
        if poses:
            recording = dataclasses.replace(recording, camera_poses=poses)
        recording.save(partial)  # how to render live frames like these: read by fit-ranker, kept with the ranker
        moves = [(file, out / file.relative_to(partial)) for file in sorted(partial.rglob("*")) if file.is_file()]
        _refuse_taken([target for _, target in moves])  # again, before any file moves: all of it goes in, or none
        for file, target in moves:
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(file, target)
    finally:
        shutil.rmtree(partial, ignore_errors=True)


def add_demo_command(commands: argparse._SubParsersAction) -> None:
    """``demo``: Pendulum demos -> ranker -> SAC."""
    demo = commands.add_parser("demo", help="the built-in default job: Pendulum demos -> ranker -> SAC, "
                               "compared with a random policy and the expert")
    demo.add_argument("--methods", nargs="+", default=["rank2reward", "ranking_only"], choices=METHODS,
                      metavar="METHOD", help=f"rewards to train on ({', '.join(METHODS)})")
    demo.add_argument("--seeds", nargs="+", type=int, default=[0])
    demo.add_argument("--steps", type=int, default=8000, help="SAC environment steps")
    demo.add_argument("--demos", type=int, default=20, help="expert demos to learn the reward from")
    demo.add_argument("--alpha", type=float, default=1.0, help="weight of the discriminator term")
    demo.add_argument("--eval-episodes", type=int, default=10)
    demo.set_defaults(run=cmd_demo)


def add_record_demos_command(commands: argparse._SubParsersAction) -> None:
    """``record-demos``."""
    record = commands.add_parser("record-demos", help="record scripted expert videos (Meta-World v3 or pendulum)")
    record.add_argument("--env", default="pendulum", help="a Meta-World v3 task (reach-v3, ...) or 'pendulum'")
    record.add_argument("--episodes", type=int, default=20, help="successful episodes to record")
    record.add_argument("--out", required=True, help="folder; videos go to OUT/train and OUT/test")
    record.add_argument("--test-fraction", type=float, default=0.2, help="share of episodes for OUT/test")
    record.add_argument("--camera", default="corner2", help="Meta-World camera name")
    record.add_argument("--size", type=int, default=DEFAULT_FRAME_SIZE, help="frame size in pixels")
    record.add_argument("--max-steps", type=int, default=200, help="Meta-World: longest episode")
    record.add_argument("--steps-after-success", type=int, metavar="N",
                        help="Meta-World: steps recorded after the first success (default: 10). As many as "
                        "--max-steps records every episode to the full --max-steps")
    record.add_argument("--horizon", type=int, metavar="N",
                        help="Meta-World: also write each episode run on to N steps into OUT/horizon/, the "
                        "discriminator's expert videos, which `train` takes by default: holding the goal after "
                        "success is then an expert state (default: 150, the length of train's episodes; 0: none)")
    record.add_argument("--seed", type=int, default=1000)
    record.add_argument("--fixed-variation", type=int, metavar="SEED",
                        help="Meta-World: start every episode from the one task variation (goal and object "
                        "positions) this seed draws; `train` then uses it too (default: drawn at every reset)")
    record.add_argument("--action-noise", type=float, default=0.0, metavar="STD",
                        help="Meta-World: Gaussian noise of this standard deviation on each expert action (actions "
                        "range over [-1, 1]), so that episodes from one --fixed-variation differ (default: 0)")
    record.add_argument("--expert-aim", choices=EXPERT_AIMS, default="wrist",
                        help="Meta-World reach tasks: what the scripted expert moves onto the goal. Meta-World's own "
                        "expert moves its wrist there, and its fingertips, which success measures, stop 4.5 cm from "
                        "the goal, just inside the 5 cm success needs; `fingertips` brings them to the goal "
                        "(default: wrist)")
    view = record.add_argument_group("viewpoints (Meta-World's fixed world cameras: corner, corner2, ...)")
    view.add_argument("--camera-jitter", nargs="?", const="", metavar="RANGES",
                      help="film each episode from a random viewpoint around --camera, drawn per episode from the "
                      "seed: 'azimuth=30,elevation=20,distance=0.3,lookat=0.1' (the defaults, any subset): degrees, "
                      "degrees, a fraction of the distance to the look-at point, metres on the table. The expert's "
                      "episodes are those of a recording without it; each video's pose goes into recording.json")
    view.add_argument("--held-out-azimuth", type=float, nargs=2, metavar=("LOW", "HIGH"),
                      help="with --camera-jitter: azimuth offsets in [LOW, HIGH] degrees film only the test "
                      "episodes, never the training ones (a range of viewpoints held out)")
    view.add_argument("--camera-offset", metavar="OFFSET",
                      help="film every episode from one viewpoint moved from --camera, e.g. "
                      "'azimuth=25,elevation=-5,distance=0.1,lookat=0.02:-0.03' (a pose held out for testing)")
    view.add_argument("--views", type=int, default=1, metavar="N",
                      help="with --camera-jitter: film each episode from N random viewpoints at once, one video each "
                      "(NAME_IIII.viewV.mp4): the pairs fit-ranker --tcn-weight pulls together (default: 1)")
    record.add_argument("--video-fps", type=float, default=20.0)
    record.add_argument("--save-states", action="store_true", help="also save each episode's states (.npy)")
    record.set_defaults(run=cmd_record_demos)
