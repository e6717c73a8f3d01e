"""
Scaling up: the frame store and data-parallel fit-ranker, each measured in fresh processes.

  format   random single-frame reads within trajectories: .npy + pread (the store), .npy memory map, zarr
  index    index-videos frames/s against the reader's plain decode rate, on the same files
  rss      peak RSS of fit-ranker from a synthetic store of 100k and 1M 84x84 frames
  ddp      training pairs/s with 1 and 2 processes (torchrun, gloo, one thread each), and 2 independent ones
  voc      held-out VOC on reach-v3 from the store, 2 processes vs 1, the same total number of pairs

    python benchmarks/scale.py --only format index rss ddp voc --out benchmarks/results/scale.json

Every part records ``uptime`` beside its numbers: the machine may be shared, and throughput ratios suffer.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.store.format import STORE_FORMAT, STORE_VERSION, shard_name, write_index
from sb3_rank2reward.store.indexing import write_shard

ROOT = Path(__file__).resolve().parents[1]
SIZE = 84
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def synthetic_pool(n: int = 40, length: int = 200, seed: int = 0) -> list[np.ndarray]:
    """Trajectories of a bright square moving over noise (84x84 uint8), reused to fill large stores."""
    rng = np.random.default_rng(seed)
    pool = []
    for i in range(n):
        frames = rng.integers(40, 80, size=(length, SIZE, SIZE, 3), dtype=np.uint8)
        for t in range(length):
            x = (i + t * (SIZE - 12) // length) % (SIZE - 12)
            frames[t, 30:42, x : x + 12] = 230
        pool.append(frames)
    return pool


def write_synthetic_store(root: Path, n_frames: int, length: int = 200, shard_mb: float = 256.0) -> float:
    """A complete store of ``n_frames`` frames written directly (no decoding); :return: seconds taken."""
    start = time.perf_counter()
    pool = synthetic_pool(length=length)
    root.mkdir(parents=True, exist_ok=True)
    per_shard = max(1, int(shard_mb * 2**20 // pool[0].nbytes))
    n_traj = n_frames // length
    shards: list[dict[str, Any]] = []
    trajectories: list[dict[str, Any]] = []
    for first in range(0, n_traj, per_shard):
        members = list(range(first, min(first + per_shard, n_traj)))
        path = root / shard_name(len(shards))
        size, crc = write_shard(path, [pool[i % len(pool)] for i in members])
        for k, i in enumerate(members):
            trajectories.append({"source": f"synthetic_{i:06d}", "shard": len(shards), "start": k * length,
                                 "length": length})
        shards.append({"file": path.name, "n_frames": len(members) * length, "bytes": size, "crc32": crc})
    write_index(root, {"format": STORE_FORMAT, "version": STORE_VERSION, "kind": "frames",
                       "shape": [SIZE, SIZE, 3], "dtype": "uint8", "preprocessing": {}, "shards": shards,
                       "trajectories": trajectories, "skipped": [], "complete": True})
    return time.perf_counter() - start


# ---------------------------------------------------------------- format
def bench_format(scratch: Path, n_frames: int = 40_000, reads: int = 20_000) -> dict:
    store = scratch / "format"
    write_synthetic_store(store, n_frames)
    script = r"""
import json, sys, time
import numpy as np
from sb3_rank2reward.store import FrameStore
def rss_mib():
    line = next(l for l in open("/proc/self/status") if l.startswith("VmRSS:"))
    return int(line.split()[1]) / 1024
how, root, reads = sys.argv[1], sys.argv[2], int(sys.argv[3])
store = FrameStore(root)
rng = np.random.default_rng(0)
traj = rng.integers(0, len(store.trajectories), reads)
times = rng.integers(0, 200, reads)
rss0 = rss_mib()
if how == "pread":
    read = lambda i, t: store.gather(np.array([i]), np.array([t]))[0]
elif how == "mmap":
    maps = [np.load(store.root / s["file"], mmap_mode="r") for s in store.index["shards"]]
    read = lambda i, t: np.array(maps[store.trajectories[i].shard][store.trajectories[i].start + t])
else:
    import zarr
    chunk = 1 if how == "zarr-frame" else 64
    arrays = []
    for s in store.index["shards"]:
        data = np.load(store.root / s["file"], mmap_mode="r")
        z = zarr.create_array(store=f"{root}/../{how}/{s['file']}.zarr", shape=data.shape, dtype="uint8",
                              chunks=(chunk, 84, 84, 3), compressors=None, overwrite=True)
        z[:] = data
        arrays.append(z)
    del data
    rss0 = rss_mib()
    read = lambda i, t: arrays[store.trajectories[i].shard][store.trajectories[i].start + t]
for k in range(200):
    read(int(traj[k]), int(times[k]))
start = time.perf_counter()
for i, t in zip(traj, times):
    read(int(i), int(t))
seconds = time.perf_counter() - start
print(json.dumps({"frames_per_s": reads / seconds, "rss_growth_mib": rss_mib() - rss0}))
"""
    rows = {}
    for how in ("pread", "mmap", "zarr-frame", "zarr-64"):
        env = dict(ENV)
        if how.startswith("zarr"):
            env["PYTHONPATH"] = f"{ROOT}:{os.environ.get('ZARR_PATH', '')}"
        result = subprocess.run([sys.executable, "-c", script, how, str(store), str(reads)], env=env,
                                capture_output=True, text=True)
        if result.returncode != 0:
            rows[how] = {"error": result.stderr.strip().splitlines()[-1]}
        else:
            rows[how] = json.loads(result.stdout.strip().splitlines()[-1])
        print(how, rows[how], flush=True)
    shutil.rmtree(store)
    shutil.rmtree(scratch / "zarr-frame", ignore_errors=True)
    shutil.rmtree(scratch / "zarr-64", ignore_errors=True)
    return {"n_frames": n_frames, "random_reads": reads, "methods": rows, "uptime": uptime()}


# ---------------------------------------------------------------- index
def bench_index(scratch: Path, n_videos: int = 60, n_frames: int = 100) -> dict:
    from video_io import make_corpus  # run as a script: benchmarks/ is on the path

    videos = scratch / "videos"
    make_corpus(videos, n_videos, n_frames)
    script = r"""
import json, shutil, sys, time
from sb3_rank2reward.store import index_videos
from sb3_rank2reward.video import FramePreprocessing, read_trajectories
which, videos, out = sys.argv[1:4]
start = time.perf_counter()
if which == "reader":
    frames, _, _ = read_trajectories(videos, FramePreprocessing())
    n = sum(len(f) for f in frames)
else:
    shutil.rmtree(out, ignore_errors=True)
    n = index_videos(videos, out, FramePreprocessing(), progress=False).new_frames
print(json.dumps({"frames": n, "frames_per_s": n / (time.perf_counter() - start)}))
"""
    runs: dict[str, list[float]] = {"reader": [], "index": []}
    for _ in range(3):  # alternate, so that a change in the background load hits both
        for which in ("reader", "index"):
            result = subprocess.run([sys.executable, "-c", script, which, str(videos), str(scratch / "istore")],
                                    env=ENV, capture_output=True, text=True, check=True)
            runs[which].append(json.loads(result.stdout.strip().splitlines()[-1])["frames_per_s"])
    shutil.rmtree(videos)
    shutil.rmtree(scratch / "istore", ignore_errors=True)
    best = {k: max(v) for k, v in runs.items()}
    return {"videos": n_videos, "frames_per_video": n_frames, "runs_frames_per_s": runs, "best_frames_per_s": best,
            "ratio_index_to_reader": best["index"] / best["reader"], "uptime": uptime()}


# ---------------------------------------------------------------- rss, ddp
def _tree_rss_kib(pid: int) -> int:
    """Resident memory of a process and all its descendants, KiB."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue
    return total


def run_measured(command: list[str]) -> dict:
    """Run a command, polling the resident memory of its process tree; :return: exit code, peaks, seconds."""
    start = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:  # a pipe could fill and block
        process = subprocess.Popen(command, env=ENV, stdout=out, stderr=err, text=True)
        peak = 0
        while process.poll() is None:
            peak = max(peak, _tree_rss_kib(process.pid))
            time.sleep(0.2)
        out.seek(0)
        err.seek(0)
        if process.returncode != 0:
            raise RuntimeError(f"{command} failed:\n{err.read()[-3000:]}")
        return {"peak_rss_tree_gib": peak / 2**20, "seconds": time.perf_counter() - start, "stdout": out.read()}


def fit_command(store: Path, out: Path, steps: int, nproc: int = 0, extra: tuple[str, ...] = ()) -> list[str]:
    cli = ["-m", "sb3_rank2reward.cli", "fit-ranker", str(store), "--out", str(out), "--steps", str(steps),
           "--threads", "1", *extra]
    if nproc:
        return [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", str(nproc), *cli]
    return [sys.executable, *cli]


def bench_rss(scratch: Path, sizes: list[int], steps: int) -> dict:
    rows = []
    for n in sizes:
        store = scratch / f"rss-{n}"
        free = shutil.disk_usage(scratch).free
        if n * SIZE * SIZE * 3 > free - 5 * 2**30:
            rows.append({"n_frames": n, "skipped": f"needs {n * SIZE * SIZE * 3 / 2**30:.1f} GiB, "
                         f"{free / 2**30:.1f} GiB free"})
            continue
        write_seconds = write_synthetic_store(store, n)
        out = scratch / f"ranker-{n}"
        result = run_measured(fit_command(store, out, steps, extra=("--val-fraction", "0", "--workers", "1")))
        metrics = json.loads((out / "metrics.json").read_text())
        row = {"n_frames": n, "store_gib": n * SIZE * SIZE * 3 / 2**30, "write_seconds": write_seconds,
               "steps": steps, "peak_rss_tree_gib": result["peak_rss_tree_gib"], "fit_seconds": result["seconds"],
               "pairs_per_second": metrics["pairs_per_second"], "uptime": uptime()}
        print(row, flush=True)
        rows.append(row)
        shutil.rmtree(store)
        shutil.rmtree(out)
    return {"rows": rows, "note": "peak RSS summed over fit-ranker and its data-loader worker (one)"}


def _fit_metrics(store: Path, out: Path, steps: int, nproc: int) -> dict:
    """One fit-ranker run on ``store``; :return: its metrics (pairs/s, seconds, rank 0's CPU seconds)."""
    run_measured(fit_command(store, out, steps, nproc, ("--val-fraction", "0", "--workers", "0")))
    metrics = json.loads((out / "metrics.json").read_text())
    shutil.rmtree(out)
    return metrics


def _independent_pair(store: Path, scratch: Path, steps: int) -> list[dict]:
    """Two single-process fits at once, sharing nothing: what the machine gives two processes without DDP."""
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(lambda k: _fit_metrics(store, scratch / f"ddp-alone-{k}", steps, 0), (0, 1)))


def bench_ddp(scratch: Path, steps: int, n_frames: int = 40_000, repeats: int = 5) -> dict:
    """
    Rounds of: 1 process; 2 independent processes at once; 2 DDP processes. This machine's speed drifts by
    20-40% over minutes, so each round's ratios are taken within the round, and the medians over rounds reported.
    """
    store = scratch / "ddp-store"
    write_synthetic_store(store, n_frames)
    pairs = steps * 96
    rounds = []
    for _ in range(repeats):
        before = uptime()
        alone = _fit_metrics(store, scratch / "ddp-1", steps, 0)
        independent = _independent_pair(store, scratch, steps)
        ddp = _fit_metrics(store, scratch / "ddp-2", steps, 2)
        row = {"pairs_per_second_1": alone["pairs_per_second"],
               "pairs_per_second_2_independent": [m["pairs_per_second"] for m in independent],
               "pairs_per_second_2_ddp": ddp["pairs_per_second"],
               # rank 0's CPU time: the pairs each CPU-second buys, whatever share of the cores the ranks got
               "pairs_per_cpu_second_1": pairs / alone["train_cpu_seconds"],
               "pairs_per_cpu_second_2_ddp": pairs / (2 * ddp["train_cpu_seconds"]),
               "uptime_before": before, "uptime_after": uptime()}
        row["speedup_ddp"] = row["pairs_per_second_2_ddp"] / row["pairs_per_second_1"]
        row["speedup_independent"] = sum(row["pairs_per_second_2_independent"]) / row["pairs_per_second_1"]
        print(row, flush=True)
        rounds.append(row)
    shutil.rmtree(store)

    def median(key: str) -> float:
        return float(np.median([r[key] for r in rounds]))

    def spread(key: str) -> list[float]:
        return [min(r[key] for r in rounds), max(r[key] for r in rounds)]

    return {"steps": steps, "batch_size": 96, "rounds": rounds,
            "speedup_2_vs_1": median("speedup_ddp"), "speedup_2_vs_1_range": spread("speedup_ddp"),
            # two processes that never communicate: the most 2 processes can get here
            "speedup_independent": median("speedup_independent"),
            "speedup_independent_range": spread("speedup_independent"),
            "parallel_efficiency": float(np.median([r["pairs_per_cpu_second_2_ddp"] / r["pairs_per_cpu_second_1"]
                                                    for r in rounds]))}


# ---------------------------------------------------------------- voc
def bench_voc(scratch: Path, steps: int, root: Path, episodes: int = 40) -> dict:
    videos = root / "videos" / "reach-v3"
    cli = [sys.executable, "-m", "sb3_rank2reward.cli"]
    if not (videos / "test").exists():
        subprocess.run([*cli, "record-demos", "--env", "reach-v3", "--episodes", str(episodes), "--camera", "corner2",
                        "--horizon", "0", "--out", str(videos)], env=ENV, check=True)
    store = root / "store" / "reach-v3"
    subprocess.run([*cli, "index-videos", str(videos / "train"), "--out", str(store)], env=ENV, check=True)
    # Both fits run at once: their reward quality does not depend on speed, and on a shared machine two
    # processes at a time get done sooner. Their pairs/s are therefore not a speed measurement (see "ddp").
    before = uptime()
    rankers = {n: root / "rankers" / f"reach-v3-{n}proc" for n in (1, 2)}
    with contextlib.ExitStack() as stack:
        logs = {n: stack.enter_context(open(root / f"fit-{n}proc.log", "w")) for n in (1, 2)}
        extra = ("--val-fraction", "0.1", "--workers", "0")
        fits = {n: subprocess.Popen(fit_command(store, rankers[n], steps, n, extra), env=ENV, stdout=logs[n],
                                    stderr=subprocess.STDOUT) for n in (1, 2)}
        for n, process in fits.items():
            if process.wait() != 0:
                raise RuntimeError(f"fit with {n} processes failed, see {logs[n].name}")
    rows = []
    for nproc, ranker in rankers.items():
        subprocess.run([*cli, "eval-ranker", str(ranker), str(videos / "test")], env=ENV, check=True,
                       capture_output=True)
        summary = json.loads((ranker / "eval" / "summary.json").read_text())["summary"]
        metrics = json.loads((ranker / "metrics.json").read_text())
        rows.append({"nproc": nproc, "steps": steps, "batch_size": 96, "total_pairs": steps * 96,
                     "test_voc_mean": summary["voc_mean"], "test_voc_std": summary["voc_std"],
                     "val_voc_mean": metrics.get("val_voc_mean"), "n_test_videos": summary["n_videos"],
                     "uptime_before": before, "uptime_after": uptime()})
        print(rows[-1], flush=True)
    return {"rows": rows, "voc_difference": abs(rows[1]["test_voc_mean"] - rows[0]["test_voc_mean"])}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--only", nargs="+", default=["format", "index", "rss", "ddp", "voc"])
    parser.add_argument("--scratch", type=Path, default=Path("/tmp/sb3-r2r-scale"), help="for big temporary files")
    parser.add_argument("--rss-sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    parser.add_argument("--rss-steps", type=int, default=200)
    parser.add_argument("--ddp-steps", type=int, default=150)
    parser.add_argument("--ddp-repeats", type=int, default=5, help="rounds of 1, 2 independent and 2 DDP processes")
    parser.add_argument("--voc-steps", type=int, default=1000)
    parser.add_argument("--root", type=Path, default=Path("runs/scale"), help="reach-v3 videos, store and rankers")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/scale.json"))
    # sizes for a smoke run (tests/test_benchmarks.py); the defaults are the benchmark's
    for option, default in (("--format-frames", 40_000), ("--format-reads", 20_000), ("--index-videos", 60),
                            ("--index-frames", 100), ("--ddp-frames", 40_000), ("--voc-episodes", 40)):
        parser.add_argument(option, type=int, default=default, help=argparse.SUPPRESS)
    args = parser.parse_args()
    args.scratch.mkdir(parents=True, exist_ok=True)
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    results["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()}
    parts = {"format": lambda: bench_format(args.scratch, args.format_frames, args.format_reads),
             "index": lambda: bench_index(args.scratch, args.index_videos, args.index_frames),
             "rss": lambda: bench_rss(args.scratch, args.rss_sizes, args.rss_steps),
             "ddp": lambda: bench_ddp(args.scratch, args.ddp_steps, args.ddp_frames, repeats=args.ddp_repeats),
             "voc": lambda: bench_voc(args.scratch, args.voc_steps, args.root, args.voc_episodes)}
    for name in args.only:
        print(f"== {name}  ({uptime()})", flush=True)
        part = parts[name]()
        results = json.loads(args.out.read_text()) if args.out.exists() else results  # another run may have added
        results[name] = part
        tmp = args.out.with_name(f".{args.out.name}.tmp")
        tmp.write_text(json.dumps(results, indent=2))
        os.replace(tmp, args.out)  # a result file is there complete or not at all
    print(json.dumps(results, indent=2))
