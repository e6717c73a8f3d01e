"""The ``sb3-r2r`` command line: ``demo``, ``record-demos``, ``index-videos``, ``fit-ranker``, ``eval-ranker`` and
``train``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sb3_rank2reward.distributed import DistributedError
from sb3_rank2reward.video.reader import VideoError, natural_key
from sb3_rank2reward.video.recording import RECORDING_FILE, Recording

ARRAY_SUFFIXES = (".npz", ".npy")


def load_trajectory_arrays(path: Path) -> list[np.ndarray]:
    """
    Trajectories stored as arrays: an ``.npz`` file (one array per trajectory, in natural key order, or one
    stacked array ``(N, T, ...)``), an ``.npy`` file, or a folder of ``.npy`` files (one per trajectory).

    :param path: the file or folder
    """
    if path.is_dir():
        files = sorted(path.glob("*.npy"), key=lambda p: natural_key(p.name))
        if not files:
            raise ValueError(f"{path}: no .npy files in this folder")
        return [_load_npy(file) for file in files]
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if path.suffix == ".npy":
        array = _load_npy(path)
        return list(array) if array.ndim >= 3 else [array]
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = [archive[k] for k in sorted(archive.files, key=natural_key)]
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


def _is_array_input(path: Path) -> bool:
    return path.suffix in ARRAY_SUFFIXES or (path.is_dir() and any(path.glob("*.npy")))


def _preprocessing(args: argparse.Namespace, path: Path | None = None):
    """The frame preprocessing of the options; with no ``--size``, large frames get the default size."""
    from sb3_rank2reward.video import FramePreprocessing, discover
    from sb3_rank2reward.video.memory import DEFAULT_SIZE, LARGE_FRAME, output_size, probe

    preprocessing = FramePreprocessing(every=args.every, fps=args.fps, crop=tuple(args.crop) if args.crop else None,
                                       size=(args.size, args.size) if args.size else None, flip=args.flip,
                                       autorotate=not args.no_autorotate, trim_idle=args.trim_idle)
    if args.size is None and path is not None and not getattr(args, "encoder", None):
        width = height = 0
        for source in discover(path)[0]:  # the first readable one; the bad ones are reported when read
            try:
                width, height = output_size(probe(source.path, source.kind, preprocessing.autorotate), preprocessing)
                break
            except VideoError:
                continue
        if max(width, height) > LARGE_FRAME:
            preprocessing = FramePreprocessing(**{**preprocessing.to_json(), "size": (DEFAULT_SIZE, DEFAULT_SIZE)})
            print(f"note: no --size given: frames of {width}x{height} pixels are resized to "
                  f"{DEFAULT_SIZE}x{DEFAULT_SIZE} (the CNN is built for small frames; pass --size to choose)")
    return preprocessing


def _read_videos(path: Path, preprocessing, skip_bad: bool, encoder=None, cache_dir: str | None = None,
                 training_batch: int | None = None, memory_limit: float | None = None,
                 reports: list[dict] | None = None) -> tuple[list[np.ndarray], list[str]]:
    from sb3_rank2reward.video import FeatureCache, read_trajectories

    cache = FeatureCache(cache_dir) if cache_dir and encoder is not None else None
    limit = None if memory_limit is None else int(memory_limit * 1024**3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames, sources, problems = read_trajectories(path, preprocessing, skip_bad=skip_bad, encoder=encoder,
                                                      cache=cache, memory_limit=limit,
                                                      training_batch=training_batch, reports=reports)
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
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


def _split(n: int, fraction: float, seed: int, names: list[str]) -> tuple[list[int], list[int]]:
    if fraction <= 0:
        return list(range(n)), []
    if n < 2:
        raise ValueError(f"{names[0]}: only one trajectory; a validation split needs two (or --val-fraction 0)")
    order = np.random.default_rng(seed).permutation(n)
    n_val = min(max(1, round(fraction * n)), n - 1)
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())


def cmd_demo(args: argparse.Namespace) -> int:
    """``sb3-r2r demo``: the built-in Pendulum job."""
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
    """``sb3-r2r record-demos``: scripted expert videos (and states)."""
    from sb3_rank2reward.video import write_video

    out = Path(args.out)
    if args.env == "pendulum":
        recording = Recording(env="Pendulum-v1", frame_size=args.size)
        from sb3_rank2reward.experts import collect_pendulum_demos

        demos = collect_pendulum_demos(args.episodes, seed=args.seed, render=True)
        from sb3_rank2reward.video import FramePreprocessing

        resize = FramePreprocessing(size=(args.size, args.size))
        episodes = [{"frames": resize.batch(f), "states": s} for f, s in zip(demos["frames"], demos["states"],
                                                                             strict=True)]
    else:
        from sb3_rank2reward.experts.metaworld import record_metaworld_demos

        episodes = record_metaworld_demos(args.env, args.episodes, seed=args.seed, camera=args.camera,
                                          size=args.size, max_steps=args.max_steps)
        recording = Recording(env=args.env, camera=args.camera, frame_size=args.size)
    n_test = round(args.test_fraction * len(episodes))
    for i, episode in enumerate(episodes):
        split = "test" if i >= len(episodes) - n_test else "train"
        write_video(out / split / f"{args.env}_{i:04d}.mp4", episode["frames"], fps=args.video_fps)
        if args.save_states:
            np.save(out / split / f"{args.env}_{i:04d}.states.npy", episode["states"])
    recording.save(out)  # how to render live frames like these: read by fit-ranker, kept with the ranker
    print(f"wrote {len(episodes) - n_test} train and {n_test} test videos of {args.env} to {out}")
    return 0


def cmd_fit_ranker(args: argparse.Namespace) -> int:
    """``sb3-r2r fit-ranker``: a ranker from videos or arrays."""
    import torch

    from sb3_rank2reward.evaluation import plot_reward_curves, reward_curves
    from sb3_rank2reward.ranker import fit_ranker

    if args.threads:
        torch.set_num_threads(args.threads)
    path, out = Path(args.input), Path(args.out)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    from sb3_rank2reward.distributed import launched_by_torchrun
    from sb3_rank2reward.store.commands import cmd_fit_ranker_store, is_store

    if is_store(path):
        return cmd_fit_ranker_store(args)
    if launched_by_torchrun():
        raise ValueError(f"{path}: data-parallel fit-ranker reads a frame store; make one first with "
                         "sb3-r2r index-videos")
    preprocessing, encoder, recording = None, None, None
    reports: list[dict] = []
    if _is_array_input(path):
        trajectories = load_trajectory_arrays(path)
        names = [f"{path}[{i}]" for i in range(len(trajectories))]
    else:
        preprocessing = _preprocessing(args, path)
        if args.encoder:
            from sb3_rank2reward.video import FrozenEncoder

            encoder = FrozenEncoder.from_file(args.encoder, kind=args.encoder_kind, mean=args.encoder_mean,
                                              std=args.encoder_std, architecture=json.loads(args.encoder_arch))
        trajectories, names = _read_videos(path, preprocessing, args.skip_bad, encoder, args.cache,
                                           training_batch=args.batch_size, memory_limit=args.memory_limit,
                                           reports=reports)
        recording = Recording.find(path)
    train_idx, val_idx = _split(len(trajectories), args.val_fraction, args.seed, names)
    checkpoint = out.with_name(f".{out.name}.checkpoint.pt")
    if checkpoint.exists() and not args.resume:
        print(f"note: discarding the checkpoint of an earlier run, {checkpoint} (use --resume to continue it)")
        checkpoint.unlink()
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
    ranker.save(out, extra_files=files)
    summary = {k: v for k, v in metrics.items() if k not in ("history", "train_videos", "val_videos", "input",
                                                             "input_absolute", "input_trajectories", "videos")}
    print(json.dumps(summary, indent=2))
    print(f"wrote {out}")
    return 0


def cmd_eval_ranker(args: argparse.Namespace) -> int:
    """``sb3-r2r eval-ranker``: per-frame rewards, VOC and curves of held-out videos."""
    from sb3_rank2reward.evaluation import plot_reward_curves, reward_curves
    from sb3_rank2reward.ranker import Ranker
    from sb3_rank2reward.serialization import write_directory_atomically
    from sb3_rank2reward.video import FramePreprocessing

    ranker = Ranker.load(args.ranker)
    path = Path(args.videos)
    if _is_array_input(path):
        trajectories = load_trajectory_arrays(path)
        names = [f"{path}[{i}]" for i in range(len(trajectories))]
    else:
        preprocessing = FramePreprocessing.from_json(ranker.frame_preprocessing)
        trajectories, names = _read_videos(path, preprocessing, args.skip_bad, ranker.input_encoder, args.cache)
    result = reward_curves(ranker, trajectories, names)
    out = Path(args.out) if args.out else Path(args.ranker) / "eval"

    def fill(folder: Path) -> None:
        (folder / "summary.json").write_text(json.dumps(result, indent=2))
        (folder / "curves.png").write_bytes(plot_reward_curves(result, title=path.name))

    write_directory_atomically(out, fill)
    summary = result["summary"]
    print(f"{summary['n_videos']} videos: VOC {summary['voc_mean']:.3f} ± {summary['voc_std']:.3f}, "
          f"Pearson(p_RF, t/T) {summary['pearson_t_mean']:.3f}, increasing steps {summary['increasing_mean']:.2f}"
          + (f", goal AUC {summary['goal_auc']:.3f}" if "goal_auc" in summary else ""))
    print(f"wrote {out}/summary.json and {out}/curves.png")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    """``sb3-r2r train``: an SB3 agent on a learned reward."""
    import torch

    from sb3_rank2reward.training import TrainConfig, train

    torch.set_num_threads(args.threads)
    config = TrainConfig(
        env=args.env, out=args.out, ranker=args.ranker, method=args.method, algo=args.algo, steps=args.steps,
        seed=args.seed, n_envs=args.n_envs, alpha=args.alpha, expert=args.expert,
        max_episode_steps=args.max_episode_steps, eval_freq=args.eval_freq, eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq, disc_train_freq=args.disc_train_freq,
        disc_gradient_steps=args.disc_gradient_steps, disc_learning_starts=args.disc_learning_starts,
        disc_batch_size=args.disc_batch_size, disc_input=args.disc_input, disc_mixup=args.disc_mixup,
        learning_starts=args.learning_starts, learning_rate=args.lr, batch_size=args.batch_size,
        buffer_size=args.buffer_size, net_arch=args.net_arch, camera=args.camera, frame_size=args.frame_size,
        verbose=args.verbose, fixed_horizon=args.fixed_horizon, vec_env=args.vec_env)
    result = train(config, resume=args.resume)
    final = result["final"]
    print(f"{args.env} {args.method} seed {args.seed}, {int(final['timesteps'])} steps: success at the final step "
          f"{final['success_final']:.2f}, at any step {final['success_any']:.2f}, true return "
          f"{final['true_return']:.1f}, learned return {final['learned_return']:.1f}")
    print(f"wrote {args.out}/eval.csv, learning_curve.png, tb/, checkpoint/, final/ and result.json")
    return 0


def _add_preprocessing_options(parser: argparse.ArgumentParser) -> None:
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


def build_parser() -> argparse.ArgumentParser:
    """The parser of every ``sb3-r2r`` command (the docs' CLI reference is generated from it)."""
    parser = argparse.ArgumentParser(prog="sb3-r2r", description="Rank2Reward: shaped rewards from passive video "
                                     "for Stable-Baselines3.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = commands.add_parser("demo", help="the built-in default job: Pendulum demos -> ranker -> SAC, "
                               "compared with a random policy and the expert")
    from sb3_rank2reward.reward import METHODS

    demo.add_argument("--methods", nargs="+", default=["rank2reward", "ranking_only"], choices=METHODS,
                      metavar="METHOD", help=f"rewards to train on ({', '.join(METHODS)})")
    demo.add_argument("--seeds", nargs="+", type=int, default=[0])
    demo.add_argument("--steps", type=int, default=8000, help="SAC environment steps")
    demo.add_argument("--demos", type=int, default=20, help="expert demos to learn the reward from")
    demo.add_argument("--alpha", type=float, default=1.0, help="weight of the discriminator term")
    demo.add_argument("--eval-episodes", type=int, default=10)
    demo.set_defaults(run=cmd_demo)

    record = commands.add_parser("record-demos", help="record scripted expert videos (Meta-World v3 or pendulum)")
    record.add_argument("--env", default="pendulum", help="a Meta-World v3 task (reach-v3, ...) or 'pendulum'")
    record.add_argument("--episodes", type=int, default=20, help="successful episodes to record")
    record.add_argument("--out", required=True, help="folder; videos go to OUT/train and OUT/test")
    record.add_argument("--test-fraction", type=float, default=0.2, help="share of episodes for OUT/test")
    record.add_argument("--camera", default="corner2", help="Meta-World camera name")
    record.add_argument("--size", type=int, default=84, help="frame size in pixels")
    record.add_argument("--max-steps", type=int, default=200, help="Meta-World: longest episode")
    record.add_argument("--seed", type=int, default=1000)
    record.add_argument("--video-fps", type=float, default=20.0)
    record.add_argument("--save-states", action="store_true", help="also save each episode's states (.npy)")
    record.set_defaults(run=cmd_record_demos)

    from sb3_rank2reward.store.commands import cmd_index_videos
    from sb3_rank2reward.store.indexing import DEFAULT_SHARD_MB

    index = commands.add_parser("index-videos", help="decode and preprocess videos once into a frame store "
                                "(shards on disk) that fit-ranker reads with bounded memory")
    index.add_argument("videos", help="folder of videos / frame folders (nested)")
    index.add_argument("--out", required=True, help="store folder; an interrupted run resumes, new videos are added")
    index.add_argument("--skip-bad", action="store_true", help="warn about bad files and go on without them")
    index.add_argument("--shard-mb", type=float, default=DEFAULT_SHARD_MB,
                       help="close a shard once it holds this many MiB (whole trajectories)")
    _add_preprocessing_options(index)
    index.set_defaults(run=cmd_index_videos)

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
    _add_preprocessing_options(fit)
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

    evaluate = commands.add_parser("eval-ranker", help="reward of each frame of held-out videos, VOC and curves")
    evaluate.add_argument("ranker", help="ranker directory")
    evaluate.add_argument("videos", help="folder of videos (preprocessed with the ranker's settings) or arrays")
    evaluate.add_argument("--out", help="output folder (default RANKER/eval)")
    evaluate.add_argument("--skip-bad", action="store_true")
    evaluate.add_argument("--cache", help="folder for cached encoder features (rankers with --encoder)")
    evaluate.set_defaults(run=cmd_eval_ranker)

    from sb3_rank2reward.training.run import ALGOS
    from sb3_rank2reward.trunk import DISC_INPUTS

    train = commands.add_parser("train", help="train an SB3 agent on a learned reward (Meta-World or any "
                                "gymnasium env), with periodic evaluation, checkpoints and resumption")
    train.add_argument("--env", required=True, help="a Meta-World v3 task (reach-v3, ...) or a gymnasium id "
                       "('module:Id' imports the module first)")
    train.add_argument("--ranker", help="ranker directory from fit-ranker (all methods but env); a ranker "
                       "trained on video makes the reward read camera frames, one trained on arrays the observation")
    train.add_argument("--method", choices=METHODS, default="rank2reward")
    train.add_argument("--algo", choices=ALGOS, default="sac", help="tqc needs sb3-contrib")
    train.add_argument("--steps", type=int, default=50_000, help="total environment steps")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--n-envs", type=int, default=1, help="sub-environments")
    train.add_argument("--vec-env", choices=["dummy", "subproc"], default="dummy",
                       help="run the sub-environments in this process (DummyVecEnv) or one process each "
                       "(SubprocVecEnv; pays off for slow environments only)")
    train.add_argument("--fixed-horizon", action="store_true",
                       help="episodes last their full length even when the env terminates (the final state is "
                       "scored until the time limit), so that ending early is not rewarded")
    train.add_argument("--out", required=True, help="run directory (eval.csv, learning_curve.png, tb/, checkpoints)")
    train.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    train.add_argument("--alpha", type=float, default=1.0, help="weight of the discriminator term (rank2reward)")
    train.add_argument("--expert", help="expert videos or arrays for the discriminator (default: the ranker's input)")
    train.add_argument("--max-episode-steps", type=int, help="episode length (default 150 for Meta-World)")
    train.add_argument("--eval-freq", type=int, default=5000, help="environment steps between evaluations")
    train.add_argument("--eval-episodes", type=int, default=10)
    train.add_argument("--checkpoint-freq", type=int, default=10_000, help="environment steps between checkpoints")
    disc = train.add_argument_group("discriminator")
    disc.add_argument("--disc-train-freq", type=int, default=2000, help="environment steps between updates of D")
    disc.add_argument("--disc-gradient-steps", type=int, default=20)
    disc.add_argument("--disc-learning-starts", type=int, default=0, help="no update of D before this step")
    disc.add_argument("--disc-batch-size", type=int, default=256, help="expert and policy states per step (each)")
    disc.add_argument("--disc-input", choices=DISC_INPUTS, default="trunk",
                      help="rankers of camera frames: D reads the ranker's cached conv features (trunk) or has a "
                      "CNN of its own on the frames (frames)")
    disc.add_argument("--disc-mixup", action="store_true",
                      help="train D on mixup of expert and policy states, so its logits stay graded")
    learner = train.add_argument_group("learner")
    learner.add_argument("--learning-starts", type=int, default=1000, help="off-policy: random steps first")
    learner.add_argument("--lr", type=float, default=3e-4, help="learning rate")
    learner.add_argument("--batch-size", type=int, default=256)
    learner.add_argument("--buffer-size", type=int, help="replay buffer size (default: min(steps, 1M))")
    learner.add_argument("--net-arch", type=int, nargs="+", default=[256, 256], help="hidden layer sizes")
    learner.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for small networks)")
    cam = train.add_argument_group("camera (default: the recording the ranker's videos came from)")
    cam.add_argument("--camera", help="Meta-World camera name")
    cam.add_argument("--frame-size", type=int, help="rendered frame size before the ranker's preprocessing")
    train.add_argument("--verbose", type=int, default=1)
    train.set_defaults(run=cmd_train)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """
    Run ``sb3-r2r``; bad input ends with a message and exit code 2.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    :return: the exit code
    """
    from sb3_rank2reward.training.workers import EnvWorkerError

    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError, VideoError, EnvWorkerError, DistributedError) as error:
        print(f"sb3-r2r {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
