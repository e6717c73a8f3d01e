"""One cell of the grid: its videos and ranker where missing, its ``train`` run (resumed, under its lock and the
machine's core locks) and its small files kept in the repository."""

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
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import IO

import sb3_rank2reward
from grid.variants import EXPERT_VARIANTS, RANKER_VARIANTS, RECORD_DEMOS_OPTIONS, cores_needed, split_method

KEPT_FILES = ("config.json", "eval.csv", "result.json")  # what a finished cell leaves in the repository
EVERY_EPISODE_SCORED_STEPS = 65000  # the 65k grid's cells compute the learned reward in every evaluation episode
# the 65k grid's calibration task (its env cells are the calibration's runs) and the success a budget needs
CALIBRATION_TASK, CALIBRATION_TARGET = "reach-v3", 0.8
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


def prune_finished(root: Path, results: Path, dry_run: bool = False) -> int:
    """
    Remove the ``checkpoint/`` of every run in ``root/metaworld`` that has finished and whose files the repository
    keeps (its ``result.json`` the same in both): a checkpoint holds the replay buffer and D's cached inputs, about
    2 GB at 300k steps, and a finished cell needs it only to be extended to a larger budget (``--extend-from``).
    The run's ``final/`` model, logs and evaluations stay.

    :param root: the grid's run folders' root (``--root``)
    :param results: the repository's kept cells (``--results``)
    :param dry_run: only count what would be removed
    :return: the bytes removed (or that would be)
    """
    freed = 0
    for result in sorted((root / "metaworld").glob("steps*/*/*/seed*/result.json")):
        run = result.parent
        kept = results / run.relative_to(root / "metaworld") / "result.json"
        checkpoint = run / "checkpoint"
        if not checkpoint.is_dir() or lock_is_live(run) or not kept.is_file():
            continue
        if kept.read_bytes() != result.read_bytes():  # kept from another run of the cell: not this one's record
            continue
        size = sum(f.stat().st_size for f in checkpoint.rglob("*") if f.is_file())
        freed += size
        print(f"{'would remove' if dry_run else 'removed'} {checkpoint} ({size / 1e9:.2f} GB)", flush=True)
        if not dry_run:
            shutil.rmtree(checkpoint)
    return freed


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


def steps_per_second(csv: Path) -> float | None:
    """A run's environment steps per second of wall clock, evaluations included, to its last evaluation."""
    from sb3_rank2reward.training.policy_eval import read_eval_csv

    rows = read_eval_csv(csv)
    seconds = rows[-1].get("wall_seconds", 0.0) if rows else 0.0
    return rows[-1]["timesteps"] / seconds if seconds > 0 else None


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
        rate = steps_per_second(run / "eval.csv")
        if rate:
            line += f" ({rate:.1f} steps/s so far: about {(args.steps - done) / rate / 3600:.1f} h to go)"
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
    # the learned return of the first evaluation episode only: 87% of an evaluation's renders and rewards, some
    # 12% of a camera cell's wall clock, saved; success and true return stay every episode's (studies/eval_cost).
    # Not at the 65k grid's budget, whose report reads each evaluation's learned return (its D term, its corr)
    scored = [] if args.steps == EVERY_EPISODE_SCORED_STEPS else ["--eval-reward-episodes", "1"]
    sb3_r2r(["train", "--env", task, *reward, "--method", base, *extra, "--seed", str(seed),
             "--steps", str(args.steps), "--eval-freq", str(args.eval_freq), "--eval-episodes", "10", *scored,
             "--checkpoint-freq", str(args.eval_freq), "--threads", "1", "--out", str(run), "--resume"],
            log=run / "train.log")
    keep_result(run, kept)
    final = json.loads((run / "result.json").read_text())["final"]
    print(f"{task} {method} seed {seed}: success any {final['success_any']:.2f} final "
          f"{final['success_final']:.2f}, return {final['true_return']:.0f} "
          f"({time.perf_counter() - start:.0f} s)", flush=True)
