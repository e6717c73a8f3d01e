"""
Meta-World from video: SAC on Rank2Reward against the baselines, a grid of tasks x methods x seeds.

Each cell is one `sb3-r2r train` run (printed as it starts, so it can be reproduced by hand) in its own process
with one torch and one renderer thread, resumed from its checkpoint if it was interrupted and skipped once
finished: the grid can be stopped at any point and run again, on any machine. A finished cell's result.json,
eval.csv and config.json are copied into benchmarks/results/metaworld/ (a few KB, committed), so finished cells
outlive the run folders; checkpoints, logs, videos and rankers stay in --root (outside the repository).
`--workers 2` runs two cells at once (a lock file per cell keeps two launches from running the same cell);
`--shard I/N` runs every N-th cell from the I-th (0-based), so N machines (or a job array) share a grid.
`--queue FILE` runs the cells a file lists, in its order: the committed `benchmarks/metaworld_queue.txt` is the
grid's plan, so that what runs next survives the machine. Each worker reads the file again before it takes a cell,
so the plan can be edited while the grid runs; a line's fourth word is the cell's own budget, a number or `budget`
(the task's, from its calibration: the cell waits until that has landed). `touch ROOT/STOP` lets the running cells
finish and starts no new one (remove it before the next launch).

A method may carry variants after '+' signs: `rank2reward+frames` is rank2reward with a discriminator that has a
CNN of its own on the frames (`--disc-input frames`) instead of an MLP on the ranker's cached conv features;
`rank2reward+fixed+alpha0.1` starts every episode, recorded or in RL, from one task variation (one goal and
object position; its own videos and ranker) and weights D by 0.1; `+topview` records with the topview camera;
`+noise` records the expert with action noise (std 0.5), so that one-variation videos are not one episode repeated;
`+fingertips` records reach's expert aiming its fingertips at the goal (Meta-World's aims its wrist, and its
fingertips stop 4.5 cm from the goal, where success needs < 5);
`+horizon` gives D expert videos recorded to the RL episodes' 150 steps (the ranker's end 10 steps after success);
`+jitter` films each expert episode from a random viewpoint around corner2 (`record-demos --camera-jitter`), and
`+corner4` and `+corner3` render the reward in RL from corner4 or corner3, cameras the videos were not filmed
from (offline, a jitter+nowd+long ranker scores corner4's held-out videos at VOC 0.91, corner3's at 0.57);
`+goal` fits a goal-conditioned ranker and gives each episode its goal image, with a D of its own CNN on frame
and goal (`+goal+trunk`: D on the ranker's trunk features of both).

    python benchmarks/metaworld_grid.py --calibrate --steps 60000          # env oracle on reach-v3, 3 seeds
    python benchmarks/metaworld_grid.py --steps 30000 --workers 2            # runs the cells, prints their table
    python benchmarks/metaworld_grid.py --steps 30000 --report             # table, figures, json from the kept cells
    python benchmarks/metaworld_grid.py --steps 65000 --extend-from 30000  # the same cells, on to 65000 steps
    python benchmarks/metaworld_grid.py --steps 65000 --snapshot           # evaluations so far of unfinished cells
    python benchmarks/metaworld_grid.py --steps 65000 --queue benchmarks/metaworld_queue.txt --workers 2

The rewards read 84x84 corner2 camera frames through a ranker fitted on 40 recorded scripted-expert episodes
(32 train, 8 test; 2000 steps; recorded and fitted by the printed commands if missing); the policy acts from
Meta-World's 39-d state with the goal visible.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from functools import partial
from pathlib import Path
from typing import IO, Any

import numpy as np
from docs_block import BENCHMARKS_PAGE, write_docs_block

import sb3_rank2reward
from sb3_rank2reward.envs.metaworld import DEFAULT_EPISODE_STEPS as EPISODE_STEPS  # Meta-World episodes in `train`

TASKS = ["reach-v3", "button-press-v3", "drawer-open-v3", "push-v3"]
METHODS = ["rank2reward", "gail", "ranking_only", "env"]
VARIANTS = {  # method+variant -> extra train options
    "frames": ["--disc-input", "frames"],
    "trunk": ["--disc-input", "trunk"],  # the default, named: +goal cells take frames unless +trunk (below)
    "alpha0.1": ["--alpha", "0.1"],
    "alpha0.3": ["--alpha", "0.3"],
    "mixup": ["--disc-mixup"],
    # D's update frequency (default: 20 gradient steps every 2000 env steps, as the authors' code)
    "dfreq500": ["--disc-train-freq", "500"],
    "dfreq5000": ["--disc-train-freq", "5000"],
    # D's negatives from the policy's last 5000 states, not the whole buffer: the paper's d^pi is the policy's now
    "window5000": ["--disc-policy-window", "5000"],
    # logit D floored at -2 (D >= 0.12): the states D calls the policy's are ordered by the ranking term alone
    "floor-2": ["--disc-logit-floor", "-2"],
    # WGAN-GP's gradient penalty on D, weight 10 as DAC's: logit D kept about 1-Lipschitz in the trunk features
    "gp10": ["--disc-grad-penalty", "10"],
    # D as a positive-unlabeled classifier (nnPU), a quarter of the policy's states taken to look like the expert's
    "pu0.25": ["--disc-pu-prior", "0.25"],
    # a tenth: firmer offline than 0.25 (more of the policy's late states called the policy's), nearer a plain D
    "pu0.1": ["--disc-pu-prior", "0.1"],
    # SBX's SAC (JAX), the fastest learner on this CPU: the budget grid's learner
    "sbx": ["--algo", "sbx-sac"],
    "crossq": ["--algo", "sbx-crossq"],
    # the learner's gradient steps beside the sub-environment's render and reward, in two processes: a camera
    # reward's step at 1.45x the steps/s of one process (step_cost.json, SBX), on both cores (SB3's holds both
    # locks; SBX's one, two such cells at once making 1.29x the steps of one alone: studies/grid_throughput)
    "overlap": ["--vec-env", "subproc", "--overlap"],
    # the paper's authors' recipe: each reward computed once, at collection, never refreshed; D trained with mixup
    "authors": ["--disc-freshness", "collection", "--disc-mixup"],
    # D's head on the trunk features with a first layer 8x or 16x narrower than train's 256: fresh rewards at a 1M
    # buffer in 1.17 or 0.95 ms a step instead of 6.3 (step_cost.json); does RL learn as well with them?
    "dhead32x256": ["--disc-hidden-sizes", "32", "256"],
    "dhead16x256": ["--disc-hidden-sizes", "16", "256"],
    # the calibration: stop at the first evaluation with success at any step >= 0.8, the task's budget
    "stop0.8": ["--stop-success", "0.8"],
    # the reward rendered from a camera the videos were not filmed from (with +jitter: around corner2): corner4,
    # along corner2's direction from closer, to which a ranker of jittered views transfers offline (VOC 0.91), or
    # corner3, steeper, to which it does not (0.57; camera_transfer.json)
    "corner4": ["--camera", "corner4"],
    "corner3": ["--camera", "corner3"],
}
# variants of the recording: options of both record-demos and train, so videos, ranker and RL env agree; a
# method with one has videos and a ranker of its own
RECORDING_VARIANTS = {
    "topview": ["--camera", "topview"],
    "fixed": ["--fixed-variation", "0"],  # every episode from one task variation: one goal and object position
}
# variants of the expert videos only (record-demos options): own videos and ranker, the RL env unchanged
DEMO_VARIANTS = {
    "noise": ["--action-noise", "0.5"],  # the scripted expert is deterministic: vary the episodes of one variation
    # reach: the expert's fingertips, which success measures, to the goal (Meta-World's expert aims its wrist)
    "fingertips": ["--expert-aim", "fingertips"],
    "demos10": ["--episodes", "12"],  # fewer demos: 12 episodes, 10 of them to train on (default: 40, 32)
    "demos100": ["--episodes", "125"],  # the paper's 100 demos: 125 episodes, 100 of them to train on
    # each episode filmed from a random viewpoint around corner2 (record-demos' default ranges): a ranker of views
    "jitter": ["--camera-jitter"],
}
# variants of D's expert videos only (record-demos options): the default videos' ranker, D's positives recorded anew
EXPERT_VARIANTS = {
    # to the RL horizon: the default videos end 10 steps after success (about 70 of 150 steps on button-press), so
    # the policy's time at the goal after success is a state D never sees in the expert's data
    "horizon": ["--max-steps", "150", "--steps-after-success", "150"],
    # D's expert filmed from the RL camera itself, a few episodes (10: 8 to train on) and not from the ranker's
    # viewpoints: what a user with a few videos from the robot's camera gives D (`train --expert`), while the
    # ranker learns from the others. Offline, such a D calls the expert's held-out corner4 frames the expert's
    # where D of the ranker's viewpoints calls them the policy's (studies/metaworld_disc_camera)
    "d10corner4": ["--camera", "corner4", "--episodes", "10"],
}
# variants of the ranker only (fit-ranker options): the default videos, a ranker of its own
RANKER_VARIANTS = {
    # goal-conditioned: the ranker and D take each frame with the goal, the last frame of its video; in RL, the
    # scripted expert renders each episode's goal (random goals on reach: the goal is not otherwise in the frame)
    "goal": ["--goal", "last-frame"],
    # no weight decay: on jittered views Adam's L2 zeroed the conv weights in 4 of 6 fits (camera_transfer.json)
    "nowd": ["--weight-decay", "0"],
    "long": ["--steps", "6000"],  # 3x the steps (the last --steps counts): many views learn more slowly
}
KNOWN_VARIANTS = {*VARIANTS, *RECORDING_VARIANTS, *DEMO_VARIANTS, *EXPERT_VARIANTS, *RANKER_VARIANTS}
RECORD_DEMOS_OPTIONS = {**RECORDING_VARIANTS, **DEMO_VARIANTS}  # every variant's record-demos options
KEPT_FILES = ("config.json", "eval.csv", "result.json")  # what a finished cell leaves in the repository
README = Path("README.md")  # where the learning claims are summed up
GRID_HEADING = "####"  # sections under "### The grid", the last of the page
CAL_START, CAL_END = "<!-- metaworld-calibration:start -->", "<!-- metaworld-calibration:end -->"
CALIBRATION_TASK, CALIBRATION_TARGET = "reach-v3", 0.8
HOME = Path.home() / "sb3-r2r-runs"
# one thread each for torch, BLAS and Mesa's llvmpipe: two cells on two cores must not oversubscribe them
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "LP_NUM_THREADS": "1",
              "MUJOCO_GL": "egl"}


PACKAGE_PARENT = Path(sb3_rank2reward.__file__).resolve().parents[1]


def sb3_r2r(args: list[str], log: Path | None = None) -> None:
    """Run ``sb3-r2r ARGS`` in a subprocess (its paths absolute: it runs in another folder)."""
    command = [sys.executable, "-m", "sb3_rank2reward.cli", *args]
    print("$ sb3-r2r " + shlex.join(args), flush=True)
    env = {**os.environ, **THREAD_ENV}
    with (open(log, "a") if log else open(os.devnull, "w")) as out:
        # `python -m` puts its working directory first on the path: run from the folder of the package this
        # script imported, so that a lane's copy of the repository runs its own code, not the work tree's
        subprocess.run(command, check=True, env=env, stdout=out if log else None, cwd=PACKAGE_PARENT,
                       stderr=subprocess.STDOUT if log else None)


@contextmanager
def preparing(root: Path, name: str) -> Iterator[None]:
    """Hold ``root/locks/name.lock``: two launches (or workers) that need the same videos or ranker make it once."""
    (root / "locks").mkdir(parents=True, exist_ok=True)
    with open(root / "locks" / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, or when a killed holder's process ends
        yield


def cores_needed(method: str) -> int:
    """
    The core locks a cell holds: two for SB3's ``+overlap`` (learner and sub-environment in two processes), else
    one. Two overlapped SBX cells at once make 1.29x the steps of one alone (studies/grid_throughput), so an
    overlapped SBX cell takes one lane's core and shares both with the other lane's cell.
    """
    options = split_method(method)[1]
    algo = options[options.index("--algo") + 1] if "--algo" in options else "sac"
    return 2 if "--overlap" in options and not algo.startswith("sbx-") else 1


@contextmanager
def holding_cores(root: Path, n: int, poll_seconds: float = 5.0) -> Iterator[None]:
    """
    Hold ``n`` of the machine's core locks (``root/locks/coreI.lock``, one per core) while a cell runs, so that
    lanes started apart share the cores: a two-core cell waits for both (taken in order, blocking, so that it is
    first in line when one is freed), a one-core cell for any one (polled, so that it never holds one while
    waiting for another: no deadlock).
    """
    (root / "locks").mkdir(parents=True, exist_ok=True)
    cores = max(os.cpu_count() or 1, 1)
    with ExitStack() as stack:  # closing the files releases what this process holds
        files = [stack.enter_context(open(root / "locks" / f"core{i}.lock", "w")) for i in range(cores)]
        if n >= 2:
            for lock in files[:min(n, cores)]:
                fcntl.flock(lock, fcntl.LOCK_EX)
        else:
            while not any(_try_lock(lock) for lock in files):
                time.sleep(poll_seconds)
        yield


def _try_lock(lock: IO[str]) -> bool:
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False


def ensure_videos(name: str, task: str, options: list[str], args: argparse.Namespace) -> Path:
    """Record the expert videos ``name`` (40 episodes) unless they exist; return their folder."""
    videos = args.root / "videos" / name
    with preparing(args.root, f"videos-{name}"):
        if not (videos / "train").exists():
            partial = videos.with_name(f"{name}.partial")  # renamed when complete: a stopped recording is redone
            shutil.rmtree(partial, ignore_errors=True)
            # --horizon 0: the grid passes D's expert videos explicitly (variant +horizon records its own)
            sb3_r2r(["record-demos", "--env", task, "--episodes", "40", "--camera", "corner2", "--horizon", "0",
                     *options, "--out", str(partial)])
            partial.replace(videos)
    return videos


def ensure_ranker(task: str, args: argparse.Namespace, recording: tuple[str, ...] = (),
                  ranker_variants: tuple[str, ...] = ()) -> tuple[Path, Path]:
    name = "-".join([task, *recording])
    options = [option for variant in recording for option in RECORD_DEMOS_OPTIONS[variant]]
    ranker_name = "-".join([name, *ranker_variants])
    videos, ranker = ensure_videos(name, task, options, args), args.root / "rankers" / f"{ranker_name}-bce"
    fit_options = [option for variant in ranker_variants for option in RANKER_VARIANTS[variant]]
    with preparing(args.root, f"ranker-{ranker_name}"):
        if not (ranker / "weights.pt").exists():
            sb3_r2r(["fit-ranker", str(videos / "train"), "--out", str(ranker), "--steps", "2000",
                     "--val-fraction", "0.1", "--resume", "--threads", "1", *fit_options])
    return videos / "train", ranker


def ensure_expert_videos(task: str, args: argparse.Namespace, recording: tuple[str, ...],
                         expert: tuple[str, ...]) -> Path:
    """
    D's own expert videos (variants ``expert``), recorded like the ranker's (variants ``recording``), but from
    one camera where an expert variant names it (no ``jitter`` around the ranker's).
    """
    own_camera = any("--camera" in EXPERT_VARIANTS[variant] for variant in expert)
    options = [option for variant in recording if not (own_camera and variant == "jitter")
               for option in RECORD_DEMOS_OPTIONS[variant]]
    options += [option for variant in expert for option in EXPERT_VARIANTS[variant]]
    return ensure_videos("-".join([task, *recording, *expert]), task, options, args) / "train"


def split_method(method: str) -> tuple[str, list[str], tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """
    ``"rank2reward+fixed+alpha0.1"`` -> the base method, its extra train options, its recording variants, its
    variants of D's expert videos and its ranker variants.
    """
    name, *variants = method.split("+")
    extra, recording, expert, ranker = [], [], [], []
    for variant in variants:
        if variant in RANKER_VARIANTS:
            ranker.append(variant)
        elif variant in EXPERT_VARIANTS:
            expert.append(variant)
        elif variant in RECORDING_VARIANTS:
            recording.append(variant)
            extra += RECORDING_VARIANTS[variant]
        elif variant in DEMO_VARIANTS:
            recording.append(variant)
        elif variant in VARIANTS:
            extra += VARIANTS[variant]
        else:
            raise SystemExit(f"error: unknown variant {variant!r} of {method!r} (known: {sorted(KNOWN_VARIANTS)})")
    if "goal" in ranker and "--disc-input" not in extra:
        # the grid's first +goal cells ran when a goal-conditioned ranker was not split: D had a CNN of its own.
        # They keep that meaning; +goal+trunk is D on the trunk features of frame and goal (train's default now)
        extra += VARIANTS["frames"]
    return name, extra, tuple(sorted(recording)), tuple(sorted(expert)), tuple(sorted(ranker))


def cell_name(steps: int, task: str, method: str, seed: int) -> Path:
    return Path(f"steps{steps}") / task / method / f"seed{seed}"


def kept_cell(results: Path, steps: int, task: str, method: str, seed: int) -> Path:
    """
    Where a cell's kept files are: its own folder, or for the env oracle on the calibration task its calibration
    run where that has reached ``steps`` (the same command with a larger ``--steps``, which changes nothing up to
    ``steps``: SAC's learning rate is constant and no run fills its buffer), so that it is not run twice.
    """
    kept = results / cell_name(steps, task, method, seed)
    calibration = results / "calibration" / task / method / f"seed{seed}"
    if (task, method) == (CALIBRATION_TASK, "env") and not finished(kept, steps) and finished(calibration, steps):
        return calibration
    return kept


def finished(run: Path, steps: int) -> bool:
    """Whether the run has its ``steps``, or stopped early at the success it was to stop at (``+stop``)."""
    result = run / "result.json"
    if not result.is_file():
        return False
    data = json.loads(result.read_text())
    return data["final"]["timesteps"] >= steps or data.get("stopped_at_success") is not None


def copy_files(run: Path, kept: Path, names: tuple[str, ...]) -> None:
    """Copy ``names`` from ``run`` into ``kept``, each file replaced atomically."""
    kept.mkdir(parents=True, exist_ok=True)
    for name in names:
        tmp = kept / f".{name}.tmp"
        tmp.write_bytes((run / name).read_bytes())
        os.replace(tmp, kept / name)


def keep_result(run: Path, kept: Path) -> None:
    """Copy a finished cell's small files into the repository's results folder; drop its in-progress copy."""
    copy_files(run, kept, KEPT_FILES)
    in_progress = in_progress_dir(kept)
    if in_progress.is_dir():
        shutil.rmtree(in_progress)
    # and the method's, task's and budget's folders it leaves empty (git ignores them, a reader does not)
    for folder in in_progress.parents[:3]:
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()


def in_progress_dir(kept: Path) -> Path:
    """``RESULTS/stepsN/task/method/seedS`` -> ``RESULTS/in_progress/stepsN/task/method/seedS``."""
    cell = kept.parts[-4:]
    return kept.parents[3] / "in_progress" / Path(*cell)


def evaluation_count(csv: Path) -> int:
    """The rows of an eval.csv below its header; 0 where there is none."""
    return max(len(csv.read_text().splitlines()) - 1, 0) if csv.is_file() else 0


def snapshot(task: str, method: str, seed: int, args: argparse.Namespace) -> None:
    """Copy an unfinished cell's evaluations so far (eval.csv, config.json) into RESULTS/in_progress/."""
    name = cell_name(args.steps, task, method, seed)
    run, kept = args.root / "metaworld" / name, args.results / name
    if finished(kept, args.steps) or finished(run, args.steps) or not (run / "eval.csv").is_file():
        return
    evaluations, in_progress = evaluation_count(run / "eval.csv"), in_progress_dir(kept)
    # a cell restarted from zero on a new machine must not replace a longer record of an earlier one
    if evaluation_count(in_progress / "eval.csv") > evaluations:
        print(f"{name}: kept the committed in_progress/ record (it has more evaluations than {evaluations})")
        return
    copy_files(run, in_progress, ("config.json", "eval.csv"))
    print(f"{name}: {evaluations} evaluations copied to in_progress/")


def last_evaluation(csv: Path) -> int:
    """The step count of an eval.csv's last row; 0 where there is none."""
    from sb3_rank2reward.training.policy_eval import read_eval_csv

    rows = read_eval_csv(csv)
    return int(rows[-1]["timesteps"]) if rows else 0


def pending(task: str, method: str, seed: int, args: argparse.Namespace) -> tuple[str, int] | None:
    """
    A cell not yet kept, as one line (running, stopped with a checkpoint to resume from, or not started) and the
    steps its checkpoint holds; None where the cell is finished.
    """
    name = cell_name(args.steps, task, method, seed)
    run = args.root / "metaworld" / name
    if finished(kept_cell(args.results, args.steps, task, method, seed), args.steps):
        return None
    done = last_evaluation(run / "eval.csv") if (run / "checkpoint").is_dir() else 0
    line = f"{task} {method} {seed}: " + ("running" if lock_is_live(run) else "stopped" if done else "not started")
    if done:
        line += f", checkpoint at {done} of {args.steps} steps"
    earlier = last_evaluation(in_progress_dir(args.results / name) / "eval.csv")
    if earlier > done:  # a record of another machine, whose checkpoint is not here
        line += f" (in_progress/ holds {earlier} steps of a run elsewhere)"
    return line, done


def take_lock(run: Path) -> bool:
    """Create run/.lock unless a live process holds it (a stale lock of a killed process is taken over)."""
    run.mkdir(parents=True, exist_ok=True)
    lock = run / ".lock"
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        if lock_is_live(run):
            return False
        lock.unlink(missing_ok=True)
        return take_lock(run)
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    return True


def lock_is_live(run: Path) -> bool:
    """Whether ``run/.lock`` names a process that is still running."""
    try:
        os.kill(int((run / ".lock").read_text() or 0), 0)
        return True
    except (FileNotFoundError, ProcessLookupError, ValueError):
        return False


def extend_run(shorter: Path, run: Path) -> None:
    """Start ``run`` as a copy of a run of a smaller budget, so that it resumes from that run's last checkpoint."""
    if run.exists() or not (shorter / "checkpoint").is_dir() or lock_is_live(shorter):
        return
    tmp = run.with_name(f".{run.name}.{os.getpid()}.tmp")
    shutil.copytree(shorter, tmp, ignore=shutil.ignore_patterns(".lock"))
    try:
        tmp.rename(run)  # whole or not at all: a copy stopped midway is never taken for a run
    except OSError:  # another launch copied it first
        shutil.rmtree(tmp)


def run_cell(task: str, method: str, seed: int, args: argparse.Namespace) -> None:
    name = cell_name(args.steps, task, method, seed)
    run, kept = args.root / "metaworld" / name, args.results / name
    if finished(kept_cell(args.results, args.steps, task, method, seed), args.steps):
        return
    if args.extend_from:
        extend_run(args.root / "metaworld" / cell_name(args.extend_from, task, method, seed), run)
    if finished(run, args.steps):  # finished before its files were kept (killed in between)
        keep_result(run, kept)
        return
    if not take_lock(run):
        return
    try:
        with holding_cores(args.root, cores_needed(method)):
            _run_locked_cell(task, method, seed, args, run, kept)
    except subprocess.CalledProcessError:
        print(f"{task} {method} seed {seed}: FAILED, see {run / 'train.log'}", flush=True)
    finally:
        (run / ".lock").unlink(missing_ok=True)


def _run_locked_cell(task: str, method: str, seed: int, args: argparse.Namespace, run: Path, kept: Path) -> None:
    """The cell's videos and ranker where missing, its ``train`` run, and its files kept (its lock held)."""
    base, extra, recording, expert_variants, ranker_variants = split_method(method)
    reward = []
    if base != "env":
        expert, ranker = ensure_ranker(task, args, recording, ranker_variants)
        if expert_variants:
            expert = ensure_expert_videos(task, args, recording, expert_variants)
        reward = ["--ranker", str(ranker), "--expert", str(expert)]
    start = time.perf_counter()
    sb3_r2r(["train", "--env", task, *reward, "--method", base, *extra, "--seed", str(seed),
             "--steps", str(args.steps), "--eval-freq", str(args.eval_freq), "--eval-episodes", "10",
             "--checkpoint-freq", str(args.eval_freq), "--threads", "1", "--out", str(run), "--resume"],
            log=run / "train.log")
    keep_result(run, kept)
    final = json.loads((run / "result.json").read_text())["final"]
    print(f"{task} {method} seed {seed}: success any {final['success_any']:.2f} final "
          f"{final['success_final']:.2f}, return {final['true_return']:.0f} "
          f"({time.perf_counter() - start:.0f} s)", flush=True)


def mean_std(values: np.ndarray, digits: int = 2) -> str:
    return f"{values.mean():.{digits}f} ± {values.std():.{digits}f}"


def finished_seeds(results: Path, steps: int, task: str, method: str, seeds: list[int]) -> list[int]:
    """The seeds, of ``seeds``, whose kept cell of ``method`` on ``task`` has finished its ``steps``."""
    return [s for s in seeds if finished(kept_cell(results, steps, task, method, s), steps)]


def read_cells(results: Path, steps: int, tasks: list[str], methods: list[str], seeds: list[int]) -> dict:
    """The evaluation curves of the finished cells, per (task, method), in the order of :func:`finished_seeds`."""
    from sb3_rank2reward.training.policy_eval import read_eval_csv

    return {(task, method): [read_eval_csv(kept_cell(results, steps, task, method, s) / "eval.csv")
                             for s in finished_seeds(results, steps, task, method, seeds)]
            for task in tasks for method in methods}


def at_budget(curve: list[dict], budget: int) -> list[dict]:
    """The evaluations up to ``budget`` steps: what a run of ``budget`` steps reports (a longer run's prefix)."""
    return [row for row in curve if row["timesteps"] <= budget]


def report(args: argparse.Namespace, write: bool = True) -> None:
    """
    The table of the kept cells of ``args``' tasks, methods and seeds; with ``write``, also its json, figures and
    docs block. A grid run in pieces prints its piece's table only: written, it would replace the whole grid's.
    """
    budget = args.at or args.steps
    cells = read_cells(args.results, args.steps, args.tasks, args.methods, args.seeds)
    cells = {key: [at_budget(c, budget) for c in curves] for key, curves in cells.items()}
    results = []
    prefix = "" if budget == args.steps else (f" (the evaluation at {budget} steps of runs of {args.steps}: no run "
                                              "reaches a full replay buffer, so it is what a run of that length gives)")
    lines = [f"SAC from state, {budget} environment steps{prefix}, 150-step episodes, 10 evaluation episodes from "
             "fixed start states. Mean ± std over seeds, per-seed values in brackets. "
             "Success at any step is Meta-World's convention; the paper reports return; last 3 evals is its mean over "
             "the last three evaluations (10k steps), steadier than one. D's accuracies are those "
             "of its last update (training batches); D term is the discriminator's part of the learned return "
             "(learned minus ranking return) per step of the evaluation episodes, so a D that has gone flat "
             "shows as 0; corr is the Pearson correlation of learned and true return over each run's "
             "evaluations (mean over seeds).", "",
             "| task | method | seeds | success (any step) | last 3 evals | success (final step) | true return | "
             "D acc expert / policy | D term | corr(learned, true) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for (task, method), curves in cells.items():
        seeds = finished_seeds(args.results, args.steps, task, method, args.seeds)  # read_cells' order
        if not curves:
            row = missing_row(task, method, bool(cells.get((task, f"{method}+horizon"))))
            if row:
                lines.append(row)
            continue
        last = [c[-1] for c in curves]
        anyst = np.array([r["success_any"] for r in last])
        # success at one evaluation swings by 0.3 between neighbours: the mean of the last three is steadier
        last3 = np.array([np.mean([r["success_any"] for r in c[-3:]]) for c in curves])
        final = np.array([r["success_final"] for r in last])
        ret = np.array([r["true_return"] for r in last])
        acc_e = np.array([r.get("disc_acc_expert", np.nan) for r in last])
        acc_p = np.array([r.get("disc_acc_policy", np.nan) for r in last])
        corr = np.array([np.corrcoef([r["learned_return"] for r in c], [r["true_return"] for r in c])[0, 1]
                         if len(c) > 2 and method != "env" else np.nan for c in curves])
        disc = "—" if np.isnan(acc_e).all() else f"{np.nanmean(acc_e):.2f} / {np.nanmean(acc_p):.2f}"
        d_term = np.array([(r["learned_return"] - r.get("ranking_return", 0.0)) / EPISODE_STEPS for r in last])
        speed = [r["timesteps"] / r["wall_seconds"] for r in last if r.get("wall_seconds", 0) > 0]
        # how quickly, as the paper's learning curves show it: the return over the whole run (the area under its
        # curve, per evaluation) and the first evaluation with any success (None: none within the budget)
        over_run = np.array([np.mean([r["true_return"] for r in c]) for c in curves])
        first = [next((int(r["timesteps"]) for r in c if r["success_any"] > 0), None) for c in curves]
        lines.append(f"| {task} | {method} | {len(curves)} | {mean_std(anyst)} [{', '.join(f'{v:.1f}' for v in anyst)}]"
                     f" | {mean_std(last3)} | {mean_std(final)} | {mean_std(ret, 0)} | {disc} | "
                     f"{'—' if np.isnan(acc_e).all() else mean_std(d_term)} | "
                     f"{'—' if np.isnan(corr).all() else f'{np.nanmean(corr):.2f}'} |")
        results.append({"task": task, "method": method, "seeds": len(curves), "seed_ids": seeds,
                        "success_any": anyst.tolist(),
                        "success_any_last3": last3.tolist(),
                        "success_final": final.tolist(), "true_return": ret.tolist(),
                        "disc_acc_expert": acc_e.tolist(), "disc_acc_policy": acc_p.tolist(),
                        "disc_term_per_step": d_term.tolist(),
                        "corr_learned_true": corr.tolist(), "steps_per_second": speed,
                        "true_return_over_run": over_run.tolist(), "first_success_step": first})
    table = "\n".join([*lines, "", *against_gail(results, args.tasks), "", *how_quickly(results, budget), "",
                       wall_clock(results)])
    print(table)
    if not write:
        print("(printed only: --report writes the table, figures and json of the tasks, methods and seeds given)")
        return
    out = args.results.parent / f"metaworld_steps{args.steps}_at{budget}.json"
    out.write_text(json.dumps({"run_steps": args.steps, "budget": budget, "cells": results}, indent=2))
    figures = [(task, plot_task(cells, task, args, budget)) for task in args.tasks
               if any(cells[(task, m)] for m in args.methods)]
    block = table + "".join(f"\n\n![{task}](images/{name})" for task, name in figures)
    # one generated block per (run length, budget), so that reports of other budgets and the analysis written
    # around them stay as they are
    mark = f"metaworld-grid-steps{args.steps}-at{budget}"
    write_docs_block(f"<!-- {mark}:start -->", f"<!-- {mark}:end -->", block, f"{GRID_HEADING} {budget} steps")
    claimed = {m for _, _, variants, oracle in CLAIMS for m in (f"rank2reward+{variants}", f"gail+{variants}", oracle)}
    if (args.steps == budget == CLAIMS_BUDGET and {task for task, *_ in CLAIMS} <= set(args.tasks)
            and claimed <= set(args.methods)):  # the whole grid's report, not a piece's
        table = claims_table(results)
        write_docs_block(*CLAIMS_MARKS, table, "## Where the learning claims stand", README)
        write_docs_block(*CLAIMS_MARKS, table, "### 65000 steps: Rank2Reward against GAIL", BENCHMARKS_PAGE)


def missing_row(task: str, method: str, horizon_ran: bool) -> str | None:
    """
    The table's row for a method with no finished seed of ``task``: the grid's own methods show what is missing, a
    variant not run is left out. A method whose ``+horizon`` cells ran says so: ``train``'s default gives D the
    videos to the horizon, so the cells without it are superseded, not pending.
    """
    if "+" in method:
        return None
    if horizon_ran:
        return f"| {task} | {method} | 0 | not run: `train`'s default is {method}+horizon (below) | | | | | | |"
    return f"| {task} | {method} | 0 | not run yet | | | | | | |"


def verdict(ours: np.ndarray, theirs: np.ndarray) -> str:
    """``ahead`` / ``behind`` when the means differ by more than the two seed spreads (std) together."""
    if ours.mean() - ours.std() > theirs.mean() + theirs.std():
        return "ahead"
    if ours.mean() + ours.std() < theirs.mean() - theirs.std():
        return "behind"
    return "within the spread"


def against_gail(results: list[dict], tasks: list[str]) -> list[str]:
    """
    Each rank2reward cell against gail with the same variants (same videos, same D): the grid's second target,
    rank2reward ahead of gail beyond the seed spread, checked per task for success at any step and true return.
    """
    lines = ["Rank2Reward against GAIL with the same variants (same videos, same D), at least 2 seeds each; "
             "ahead / behind: the means differ by more than the two stds together.", "",
             "| task | variants | seeds | success (any step) | | true return | |", "|---|---|---|---|---|---|---|"]
    ahead: dict[str, set[str]] = {"success": set(), "return": set()}
    for task, variants, ours, theirs in gail_pairs(results):
        cols = []
        for key, digits, target in (("success_any", 2, "success"), ("true_return", 0, "return")):
            a, b = np.array(ours[key]), np.array(theirs[key])
            outcome = verdict(a, b)
            cols += [f"{mean_std(a, digits)} vs {mean_std(b, digits)}", outcome]
            if outcome == "ahead":
                ahead[target].add(task)
        lines.append(f"| {task} | {variants} | {ours['seeds']} / {theirs['seeds']} | {' | '.join(cols)} |")
    compared = sorted({line.split(" | ")[0].strip("| ") for line in lines[4:]})

    def listed(found: set[str]) -> str:
        return f"{len(found)} ({', '.join(sorted(found))})" if found else "0"

    counted = f"{len(compared)} task{'' if len(compared) == 1 else 's'}"
    lines += ["", f"Ahead beyond the spread, with some variant, of the {counted} compared here: on success "
              f"at any step on {listed(ahead['success'])}, on true return on {listed(ahead['return'])} (the grid's "
              "target: 3 of 4 tasks). A variant found after the default failed is a finding to confirm on new seeds, "
              "not a test passed."]
    # a task the env reward does not learn at this budget cannot tell two learned rewards apart
    # env+VARIANT (e.g. env+fixed) is the oracle for the learned rewards trained with that variant's videos
    def scale(r: dict) -> str:
        named = "" if r["method"] == "env" else f" ({r['method']})"
        return (f"{r['task']}{named} {mean_std(np.array(r['success_any']))} / "
                f"{mean_std(np.array(r['true_return']), 0)} ({r['seeds']} seed{'s' if r['seeds'] > 1 else ''})")

    oracle = [scale(r) for task in tasks for r in results
              if r["task"] == task and r["method"].partition("+")[0] == "env" and r["seeds"]]
    if oracle:
        lines += ["", "For scale, SAC on the task's own reward (env), success at any step / true return: "
                  + "; ".join(oracle) + "."]
    return lines


def gail_pairs(results: list[dict]) -> Iterator[tuple[str, str, dict, dict]]:
    """Each rank2reward cell and gail's with the same variants (same videos, same D), both of at least 2 seeds."""
    by_key = {(r["task"], r["method"]): r for r in results}
    for (task, method), ours in by_key.items():
        name, _, variants = method.partition("+")
        theirs = by_key.get((task, f"gail+{variants}" if variants else "gail"))
        if name == "rank2reward" and theirs is not None and min(ours["seeds"], theirs["seeds"]) >= 2:
            yield task, variants or "default", ours, theirs


def how_quickly(results: list[dict], budget: int) -> list[str]:
    """
    The paper's other claim, that Rank2Reward learns quickly, from the same cells: the true return over the whole
    run (mean over its evaluations, the area under the return curve) and the step of the first evaluation with any
    success, per seed. Not one of the grid's targets, which are judged at the budget.
    """
    def first(steps: list) -> str:
        return ", ".join("never" if s is None else f"{s // 1000}k" for s in steps)

    lines = ["How quickly, the same pairs: true return over the whole run (the mean over its evaluations, the area "
             "under the return curve) and the first evaluation with any success, per seed (never: none up to "
             f"{budget // 1000}k). Reported beside the targets, not counted for them.", "",
             "| task | variants | return over the run | | first success, rank2reward | first success, gail |",
             "|---|---|---|---|---|---|"]
    firsts = {"rank2reward": 0, "gail": 0, "tied": 0}
    compared: set[str] = set()
    ahead: set[str] = set()
    for task, variants, ours, theirs in gail_pairs(results):
        if "true_return_over_run" not in ours or "true_return_over_run" not in theirs:
            continue
        a, b = np.array(ours["true_return_over_run"]), np.array(theirs["true_return_over_run"])
        outcome = verdict(a, b)
        if outcome == "ahead":
            ahead.add(task)
        lines.append(f"| {task} | {variants} | {mean_std(a, 0)} vs {mean_std(b, 0)} | {outcome} | "
                     f"{first(ours['first_success_step'])} | {first(theirs['first_success_step'])} |")
        compared.add(task)
        # seed by seed, the seeds both cells ran: who succeeds first, never counting as last
        gail_first = dict(zip(theirs["seed_ids"], theirs["first_success_step"], strict=True))
        for seed, mine in zip(ours["seed_ids"], ours["first_success_step"], strict=True):
            if seed not in gail_first or (mine is None and gail_first[seed] is None):
                continue
            gails = gail_first[seed]
            mine, gails = (budget + 1 if v is None else v for v in (mine, gails))
            firsts["rank2reward" if mine < gails else "gail" if gails < mine else "tied"] += 1
    if not compared:
        return []
    return [*lines, "", f"Ahead over the run beyond the spread, with some variant: on {len(ahead)} of the "
            f"{len(compared)} tasks ({', '.join(sorted(ahead)) or 'none'}). Of the {sum(firsts.values())} seed pairs "
            f"where either method succeeds at some evaluation, rank2reward succeeds first on {firsts['rank2reward']}, "
            f"gail on {firsts['gail']}, both at once on {firsts['tied']}."]


# the README's table of the learning claims: (task, setting as the README names it, the variants of the
# rank2reward / gail pair, the env oracle of those videos)
CLAIMS = [
    ("drawer-open-v3", "default", "horizon", "env"),
    ("door-close-v3", "default", "horizon", "env"),
    ("reach-v3", "default (a new goal each episode)", "horizon", "env"),
    ("reach-v3", "one goal", "fixed+noise+horizon", "env+fixed"),
    ("reach-v3", "one goal, the fingertip expert's videos", "fingertips+fixed+noise+horizon", "env+fixed"),
    ("reach-v3", "one goal, fingertips, `--disc-policy-window 5000`", "fingertips+fixed+noise+horizon+window5000",
     "env+fixed"),
    ("button-press-v3", "default", "horizon", "env"),
    ("button-press-v3", "`--disc-policy-window 5000`", "horizon+window5000", "env"),
    ("push-v3", "default", "horizon", "env"),
]
CLAIMS_MARKS = ("<!-- claims-table:start -->", "<!-- claims-table:end -->")
CLAIMS_BUDGET = 65000  # the budget the README reports


def claims_table(results: list[dict]) -> str:
    """
    The README's table: each of :data:`CLAIMS` with at least 2 seeds of both methods, success at any step and true
    return of rank2reward / gail, the side ahead beyond the spread in bold, and the env oracle.
    """
    by_key = {(r["task"], r["method"]): r for r in results if r["seeds"]}
    lines = ["| task | setting | seeds | success at any step, Rank2Reward / GAIL | true return, Rank2Reward / GAIL "
             "| SAC on the task's own reward |", "|---|---|---|---|---|---|"]
    oracle_shown = set()
    for task, setting, variants, oracle in CLAIMS:
        ours, theirs = by_key.get((task, f"rank2reward+{variants}")), by_key.get((task, f"gail+{variants}"))
        if ours is None or theirs is None or min(ours["seeds"], theirs["seeds"]) < 2:
            continue
        cols = []
        for key, digits in (("success_any", 2), ("true_return", 0)):
            a, b = np.array(ours[key]), np.array(theirs[key])
            outcome = verdict(a, b)  # the side ahead beyond the spread in bold
            cols.append(f"**{mean_std(a, digits)}**" if outcome == "ahead" else mean_std(a, digits))
            cols[-1] += f" / **{mean_std(b, digits)}**" if outcome == "behind" else f" / {mean_std(b, digits)}"
        seeds = str(ours["seeds"]) if ours["seeds"] == theirs["seeds"] else f"{ours['seeds']} / {theirs['seeds']}"
        env = by_key.get((task, oracle))
        scale = "—" if env is None else (
            "(as above)" if (task, oracle) in oracle_shown else
            f"{mean_std(np.array(env['success_any']))} / {mean_std(np.array(env['true_return']), 0)}")
        oracle_shown.add((task, oracle))
        lines.append(f"| {task} | {setting} | {seeds} | {' | '.join(cols)} | {scale} |")
    return "\n".join(lines)


def wall_clock(results: list[dict]) -> str:
    """What a cell costs: median env steps per second of the oracle's cells and of the learned rewards' cells."""
    groups: dict[str, list[float]] = {"env": [], "learned": []}
    for r in results:
        groups["env" if r["method"].partition("+")[0] == "env" else "learned"] += r["steps_per_second"]
    if not all(groups.values()):
        return "Wall clock: no timed cells of both kinds yet."
    env, learned = (float(np.median(groups[k])) for k in ("env", "learned"))
    return (f"Wall clock of a whole cell, evaluations included, as the grid runs them (one torch thread, two cells at "
            f"once on 2 cores): SAC on the env's reward {env:.1f} steps/s (median of {len(groups['env'])} cells), "
            f"on a learned camera reward {learned:.1f} (median of {len(groups['learned'])}): a ratio of "
            f"{learned / env:.2f}.")


def plot_task(cells: dict, task: str, args: argparse.Namespace, budget: int) -> str:
    """One figure per task: success at any step and true return against steps, mean and min-max over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_success, ax_return) = plt.subplots(1, 2, figsize=(9, 3.2))
    # the grid's own methods, and variants with 2 or more seeds: one-seed variants are in the table
    shown = [m for m in args.methods if cells[(task, m)] and ("+" not in m or len(cells[(task, m)]) >= 2)]
    if all(m.startswith("env") for m in shown):  # no learned reward qualifies: show the one-seed variants too
        shown = [m for m in args.methods if cells[(task, m)]]
    colors = plt.get_cmap("tab10" if len(shown) <= 10 else "tab20")
    for index, method in enumerate(shown):
        curves = cells[(task, method)]
        for ax, key in ((ax_success, "success_any"), (ax_return, "true_return")):
            plot_seed_band(ax, curves, key, marker=".", color=colors(index),
                           label=f"{method} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
    ax_success.set(title=task, xlabel="environment steps", ylabel="success at any step", ylim=(-0.05, 1.05))
    ax_return.set(title=task, xlabel="environment steps", ylabel="true return")
    ax_success.legend(fontsize=7)
    return save_figure(fig, f"metaworld_{task}_steps{budget}.png")


def save_figure(fig: Any, name: str) -> str:
    """Write ``fig`` to docs/images/``name`` and close it; the name, for the docs' image links."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(Path("docs/images") / name, dpi=100)
    plt.close(fig)
    return name


def plot_seed_band(ax: Any, curves: list[list[dict]], key: str, **style: Any) -> None:
    """
    One method's curve of ``key`` over training: the mean over seeds, with their min-max as a band.

    :param ax: the matplotlib axes
    :param curves: each seed's evaluations (rows of eval.csv), cut to the shortest seed's
    :param key: the eval.csv column
    :param style: passed to ``ax.plot`` (label, colour, line style)
    """
    n = min(len(c) for c in curves)
    steps = [r["timesteps"] for r in curves[0][:n]]
    values = np.array([[r[key] for r in c[:n]] for c in curves])
    (line,) = ax.plot(steps, values.mean(0), **style)
    ax.fill_between(steps, values.min(0), values.max(0), alpha=0.15, color=line.get_color())


def calibration(args: argparse.Namespace) -> None:
    """The env oracle on reach-v3 over the seeds; the budget is its first evaluation at >= 80% any-step success."""
    name = Path("calibration") / CALIBRATION_TASK / "env"
    if not args.report:
        with ThreadPoolExecutor(args.workers) as pool:
            for future in [pool.submit(run_calibration_seed, name / f"seed{s}", s, args) for s in args.seeds]:
                future.result()
    from sb3_rank2reward.training.policy_eval import read_eval_csv

    curves = [read_eval_csv(args.results / name / f"seed{s}" / "eval.csv") for s in args.seeds]
    curves = [c for c in curves if c]
    if not curves:
        print("no calibration run has evaluated yet")
        return
    n = min(len(c) for c in curves)
    rows = ["| steps | " + " | ".join(f"seed {s}" for s in args.seeds[: len(curves)]) + " | mean |",
            "|---|" + "---|" * (len(curves) + 1)]
    budget = None
    for i in range(n):
        values = np.array([c[i]["success_any"] for c in curves])
        steps = int(curves[0][i]["timesteps"])
        rows.append(f"| {steps} | " + " | ".join(f"{v:.1f}" for v in values) + f" | {values.mean():.2f} |")
        if budget is None and len(curves) == len(args.seeds) and values.mean() >= CALIBRATION_TARGET:
            budget = steps
    verdict = (f"Budget: **{budget} steps**, the first evaluation at which the mean any-step success over the "
               f"{len(curves)} seeds reaches {CALIBRATION_TARGET:.0%}." if budget else
               f"No evaluation so far reaches {CALIBRATION_TARGET:.0%} mean any-step success.")
    text = (f"SAC with the environment's own reward on {CALIBRATION_TASK} from state, success at any step over 10 "
            "evaluation episodes:\n\n" + "\n".join(rows) + "\n\n" + verdict)
    print(text)
    (args.results.parent / "metaworld_calibration.json").write_text(json.dumps(
        {"task": CALIBRATION_TASK, "target": CALIBRATION_TARGET, "budget": budget,
         "success_any": [[r["success_any"] for r in c] for c in curves],
         "timesteps": [r["timesteps"] for r in curves[0]]}, indent=2))
    write_docs_block(CAL_START, CAL_END, text, "### Calibration of the budget")


def run_calibration_seed(name: Path, seed: int, args: argparse.Namespace) -> None:
    run, kept = args.root / name, args.results / name
    if finished(kept, args.steps) or not take_lock(run):
        return
    try:
        sb3_r2r(["train", "--env", CALIBRATION_TASK, "--method", "env", "--seed", str(seed), "--steps",
                 str(args.steps), "--eval-freq", "5000", "--eval-episodes", "10", "--checkpoint-freq", "5000",
                 "--threads", "1", "--out", str(run), "--resume"], log=run / "train.log")
        keep_result(run, kept)
    except subprocess.CalledProcessError:
        print(f"calibration seed {seed}: FAILED, see {run / 'train.log'}", flush=True)
    finally:
        (run / ".lock").unlink(missing_ok=True)


Cell = tuple[str, str, int] | tuple[str, str, int, int]
"""A queued cell: ``(task, method, seed)``, or with its own budget ``(task, method, seed, steps)``."""
QueuedCell = Cell | tuple[str, str, int, str]
"""A queue file's line: a :data:`Cell`, or one whose budget is :data:`AT_BUDGET`, the task's, not yet looked up."""
AT_BUDGET = "budget"
"""A queue line's STEPS that names the task's budget: the cell waits until the task's calibration has set it."""


BUDGET_TASKS = ["hammer-v3", "drawer-open-v3", "button-press-v3", "assembly-v3", "reach-v3", "door-close-v3",
                "push-v3", "door-open-v3"]  # the paper's eight (its button task is button-press-topdown)
# the calibration: SBX's SAC on the env's reward, up to 300k steps, stopped at the first evaluation at the target
BUDGET_MAX, BUDGET_METHOD = 300_000, "env+sbx+stop0.8"
BUDGET_START, BUDGET_END = "<!-- metaworld-budgets:start -->", "<!-- metaworld-budgets:end -->"


def task_budgets(results: Path) -> dict[str, dict]:
    """
    Each task's budget from its calibration cell (finished, or its evaluations so far): the first evaluation whose
    any-step success reaches the calibration target (where the run stops), or ``BUDGET_MAX`` where a run that
    never reaches it ends (``None`` while a run that has not reached it is still going, or has not started).
    """
    from sb3_rank2reward.training.policy_eval import read_eval_csv

    budgets = {}
    for task in BUDGET_TASKS:
        kept = results / cell_name(BUDGET_MAX, task, BUDGET_METHOD, 0)
        done = finished(kept, BUDGET_MAX)
        csv = kept / "eval.csv" if done else in_progress_dir(kept) / "eval.csv"
        rows = read_eval_csv(csv) if csv.is_file() else []
        first = next((r for r in rows if r["success_any"] >= CALIBRATION_TARGET), None)
        budget = int(first["timesteps"]) if first else (BUDGET_MAX if done else None)
        at = first or (rows[-1] if rows else None)
        budgets[task] = {
            "budget": budget, "reached": first is not None, "finished": done,
            "evaluated_to": int(rows[-1]["timesteps"]) if rows else 0,
            "success_any_at_budget": None if at is None else at["success_any"],
            "true_return_at_budget": None if at is None else at["true_return"],
            "best_success_any": max((r["success_any"] for r in rows), default=None)}
    return budgets


def unknown_variants(method: str) -> list[str]:
    """The variants of ``method`` this copy of the grid does not know."""
    return [variant for variant in method.split("+")[1:] if variant not in KNOWN_VARIANTS]


_NOTED_UNKNOWN: set[tuple[Path, str]] = set()  # queue lines of unknown variants a worker has noted


def read_queue(path: Path, pass_over_unknown: bool = False) -> list[QueuedCell]:
    """
    The cells a queue file lists: one ``TASK METHOD SEED [STEPS]`` per line (STEPS: the cell's own budget, default
    the grid's ``--steps``; ``budget``: the task's, once its calibration has set it); blank lines and ``#`` comments
    skipped.

    :param pass_over_unknown: keep, with a note (once per line), the cells of variants this copy does not know
        instead of stopping, for the caller to pass over: a running worker is a copy of the grid taken at its
        start, and the queue file may since have been given cells of a variant added later (a worker started
        after that runs them). They stay in the list so that every copy deals the same cells to each ``--shard``.
    """
    if not path.is_file():
        raise SystemExit(f"error: queue file {path} does not exist")
    cells: list[QueuedCell] = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        if len(words) not in (3, 4) or not words[2].isdigit() or not (len(words) == 3 or words[3].isdigit()
                                                                     or words[3] == AT_BUDGET):
            raise SystemExit(f"error: {path}:{number}: expected 'TASK METHOD SEED [STEPS or {AT_BUDGET}]', "
                             f"got {line.strip()!r}")
        if words[3:] == [AT_BUDGET] and words[0] not in BUDGET_TASKS:
            raise SystemExit(f"error: {path}:{number}: {words[0]} has no calibration to take its budget from "
                             f"(calibrated: {', '.join(BUDGET_TASKS)})")
        if pass_over_unknown and (unknown := unknown_variants(words[1])):
            if (path, line) not in _NOTED_UNKNOWN:
                _NOTED_UNKNOWN.add((path, line))
                print(f"{path}:{number}: passed over, variant {', '.join(unknown)} unknown to this worker (a "
                      "worker started later runs it)", flush=True)
        else:
            split_method(words[1])  # an unknown variant stops the queue before anything runs
        task, method, seed = words[0], words[1], int(words[2])
        if len(words) == 3:
            cells.append((task, method, seed))
        elif words[3] == AT_BUDGET:
            cells.append((task, method, seed, AT_BUDGET))
        else:
            cells.append((task, method, seed, int(words[3])))
    if not cells:
        raise SystemExit(f"error: queue file {path} lists no cells")
    return cells


def resolve_budget(cell: QueuedCell, results: Path) -> Cell | None:
    """``cell`` with the task's budget in place of :data:`AT_BUDGET`; ``None`` while that budget is not known."""
    if len(cell) == 4 and cell[3] == AT_BUDGET:
        budget = task_budgets(results)[cell[0]]["budget"]
        return None if budget is None else (cell[0], cell[1], cell[2], budget)
    return cell  # type: ignore[return-value]  # no AT_BUDGET in it


def cell_args(cell: Cell, args: argparse.Namespace) -> tuple[str, str, int, argparse.Namespace]:
    """A cell's task, method and seed, and the grid's settings with the cell's own budget where it has one."""
    task, method, seed, *steps = cell
    return task, method, seed, (argparse.Namespace(**{**vars(args), "steps": steps[0]}) if steps else args)


def next_queued(path: Path, tried: set, args: argparse.Namespace) -> Cell | None:
    """
    The first cell of the queue file, read afresh, that is neither finished nor in ``tried`` and whose budget is
    known: the plan may be edited while the grid runs, and a cell at a task's budget waits for its calibration. A
    file made invalid meanwhile stops the worker with its ``error:`` line; a cell of a variant this worker's copy
    does not know is passed over.
    """
    index, count = args.shard
    for queued in read_queue(path, pass_over_unknown=True)[index::count]:
        if unknown_variants(queued[1]):
            continue  # a cell for a later copy of the grid (noted by read_queue)
        cell = resolve_budget(queued, args.results)
        if cell is None:
            continue
        task, method, seed, its = cell_args(cell, args)
        if cell not in tried and not finished(kept_cell(its.results, its.steps, task, method, seed), its.steps):
            return cell
    return None


STOP_FILE = "STOP"
"""While ``ROOT/STOP`` exists, queue workers take no new cell: the cells running finish, then the workers end."""


def run_queue(path: Path, tried: set, args: argparse.Namespace) -> None:
    """One worker of a queue: take the next cell until none is left (a cell another worker holds is passed over)."""
    while not (args.root / STOP_FILE).exists() and (cell := next_queued(path, tried, args)) is not None:
        tried.add(cell)  # shared by the workers of one launch: each cell is tried once, failed or not
        run_cell(*cell_args(cell, args))
    if (args.root / STOP_FILE).exists():
        print(f"{args.root / STOP_FILE} exists: no new cell taken (remove it to go on)", flush=True)


def parse_shard(text: str) -> tuple[int, int]:
    index, _, count = text.partition("/")
    try:
        shard = int(index), int(count)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard takes I/N, e.g. 0/4, not {text!r}") from None
    if not 0 <= shard[0] < shard[1]:
        raise argparse.ArgumentTypeError(f"--shard {text}: need 0 <= I < N")
    return shard


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--tasks", nargs="+", default=TASKS)
    parser.add_argument("--methods", nargs="+", default=METHODS, help="methods, e.g. rank2reward+frames for a variant")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=30_000, help="environment steps per run")
    parser.add_argument("--extend-from", type=int, metavar="STEPS",
                        help="start each cell not yet begun as a copy of its run of this smaller budget (in --root), "
                        "resumed from that run's last checkpoint: a longer budget without rerunning the first steps")
    parser.add_argument("--queue", type=Path, metavar="FILE",
                        help="run the cells listed in FILE, in its order (one 'TASK METHOD SEED' per line, "
                        "# comments), instead of every --tasks x --methods x --seeds cell")
    parser.add_argument("--eval-freq", type=int, default=5000)
    parser.add_argument("--workers", type=int, default=1, help="cells run at once (one core each)")
    parser.add_argument("--shard", type=parse_shard, default=(0, 1), help="I/N: run every N-th cell from the I-th")
    parser.add_argument("--calibrate", action="store_true", help="run (or report) the budget's calibration")
    parser.add_argument("--report", action="store_true", help="only write the table and figures")
    parser.add_argument("--at", type=int, help="report the evaluation at this many steps (default: --steps)")
    parser.add_argument("--prepare", action="store_true", help="only record the videos and fit the rankers")
    parser.add_argument("--pending", action="store_true",
                        help="only list the cells not finished, in order: running, stopped (steps done) or not started")
    parser.add_argument("--snapshot", action="store_true",
                        help="only copy the evaluations so far of the cells not finished into RESULTS/in_progress/")
    parser.add_argument("--root", type=Path, default=HOME, help="run folders, videos, rankers (outside the repo)")
    parser.add_argument("--results", type=Path, default=Path("benchmarks/results/metaworld"),
                        help="where finished cells' small files are kept (committed)")
    args = parser.parse_args()
    args.root, args.results = args.root.resolve(), args.results.resolve()  # the subprocesses run elsewhere
    own_budgets = False
    cells: list[Cell]
    waiting: list[QueuedCell] = []  # cells at a task's budget that is not known yet
    if args.queue:
        queued = read_queue(args.queue)
        resolved = [(q, resolve_budget(q, args.results)) for q in queued]
        cells = [c for _, c in resolved if c is not None]
        waiting = [q for q, c in resolved if c is None]
        # the table printed at the end covers the queue's tasks, methods and seeds
        args.tasks, args.methods, args.seeds = ([*dict.fromkeys(c[i] for c in queued)] for i in range(3))
        own_budgets = any(len(c) == 4 for c in queued)  # then each budget's report is made apart
    else:  # task-major: each task's methods and seeds complete before the next task starts
        cells = [(t, m, s) for t in args.tasks for s in args.seeds for m in args.methods]
    if args.prepare or not (args.queue or args.report or args.snapshot or args.pending or args.calibrate):
        # videos and rankers before the workers start (a queue's cells make theirs as they come, under a lock)
        learned = sorted({(cell[0], *split_method(cell[1])[2:]) for cell in cells
                          if split_method(cell[1])[0] != "env"})
        for task, recording, expert, ranker_variants in learned:
            ensure_ranker(task, args, recording, ranker_variants)
            if expert:
                ensure_expert_videos(task, args, recording, expert)
    if args.prepare:
        raise SystemExit(0)
    if args.calibrate:
        calibration(args)
        raise SystemExit(0)
    if args.pending:
        left = []
        for cell in cells:
            task, method, seed, its = cell_args(cell, args)
            if (found := pending(task, method, seed, its)) is not None:
                left.append((found[0], its.steps - found[1]))
        print("\n".join([line for line, _ in left]))
        print("\n".join(f"{q[0]} {q[1]} {q[2]}: waiting for {q[0]}'s budget (its calibration)" for q in waiting))
        print(f"{len(left)} cells left, {sum(steps for _, steps in left)} steps"
              + (f", and {len(waiting)} waiting for their task's budget" if waiting else ""))
        raise SystemExit(0)
    if args.snapshot:
        for cell in cells:
            snapshot(*cell_args(cell, args))
        raise SystemExit(0)
    if not args.report:
        index, count = args.shard
        # a queue's workers each take its next cell in turn; otherwise the shard's cells are handed out up front
        # (one set of tried cells, shared by the queue's workers)
        jobs: list[Callable[[], None]] = (
            [partial(run_queue, args.queue, set(), args)] * args.workers if args.queue
            else [partial(run_cell, *cell_args(cell, args)) for cell in cells[index::count]])
        with ThreadPoolExecutor(args.workers) as pool:
            for future in [pool.submit(job) for job in jobs]:
                future.result()
    if not own_budgets:
        report(args, write=args.report)
