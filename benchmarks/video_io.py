"""
Video input throughput, side by side in one run on the same files:
  1. frames per second decoded by the package's reader vs. PyAV decoding the same files directly;
  2. ranker training pairs per second (84x84 frames, default CNN encoder);
  3. peak memory when fitting a ranker on 100k frames (measured in a fresh subprocess).

    python benchmarks/video_io.py --videos 1000 --frames 100   # writes benchmarks/results/video_io.json

With ``--lerobot``, only the LeRobot dataset reader instead, against loose mp4 files of the same frames: the same
episodes encoded once (h264, then AV1), read as a folder of loose mp4 files, as a v2.1 dataset (those files) and
as a v3.0 dataset (the same frames, encoded alike, concatenated into one file, each episode cut out by its
timestamps).

    python benchmarks/video_io.py --lerobot --videos 100 --frames 100  # benchmarks/results/video_io_lerobot.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import av
import numpy as np

from sb3_rank2reward.video import FramePreprocessing, read_trajectories, write_video
from tests.lerobot_datasets import write_dataset


def moving_square(seed: int, n_frames: int, size: int = 84) -> np.ndarray:
    """Synthetic frames: a bright square moving across a noisy background."""
    rng = np.random.default_rng(seed)
    frames = rng.integers(40, 80, size=(n_frames, size, size, 3), dtype=np.uint8)
    for t in range(n_frames):
        x = t * (size - 12) // n_frames
        frames[t, 30:42, x : x + 12] = 230
    return frames


def make_corpus(folder: Path, n_videos: int, n_frames: int, size: int = 84) -> None:
    """Synthetic videos of :func:`moving_square` frames."""
    for i in range(n_videos):
        write_video(folder / f"video_{i:05d}.mp4", moving_square(i, n_frames, size), fps=20)


def lerobot_rows(folder: Path, n_episodes: int, n_frames: int, rounds: int = 2) -> list[dict]:
    """
    The reader's frames/s on the same episodes as loose mp4 files, a v2.1 dataset and a v3.0 dataset, per codec
    (the best of ``rounds`` alternating rounds).
    """
    rows = []
    for codec in ("h264", "libsvtav1"):
        def frames_of(episode: int, length: int, size: int, camera: int) -> np.ndarray:
            return moving_square(episode, length, size)

        lengths = (n_frames,) * n_episodes
        v21 = write_dataset(folder / f"v2.1-{codec}", "v2.1", lengths, fps=20, size=84, codec=codec,
                            frames_of=frames_of)
        v30 = write_dataset(folder / f"v3.0-{codec}", "v3.0", lengths, fps=20, size=84, codec=codec,
                            frames_of=frames_of)
        loose = v21 / "videos"  # the v2.1 dataset's own episode files, read as a folder of videos
        inputs = {"loose mp4 files": loose, "LeRobot v2.1": v21, "LeRobot v3.0": v30}
        best: dict[str, list[float]] = {name: [] for name in inputs}
        for _ in range(rounds):  # alternate, so that drift of the machine hits all
            for name, path in inputs.items():
                best[name].append(reader_fps(path))
        for name in inputs:
            rows.append({"codec": codec.removeprefix("lib"), "input": name, "frames_per_second": best[name],
                         "ratio_to_loose_best": max(best[name]) / max(best["loose mp4 files"])})
            print(f"{codec:9s} {name:16s} {max(best[name]):8,.0f} frames/s "
                  f"({rows[-1]['ratio_to_loose_best']:.2f} of loose files)")
    return rows


def pyav_fps(files: list[Path]) -> float:
    start, n = time.perf_counter(), 0
    for file in files:
        with av.open(str(file)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            for frame in container.decode(stream):
                frame.to_ndarray(format="rgb24")
                n += 1
    return n / (time.perf_counter() - start)


def reader_fps(folder: Path) -> float:
    start = time.perf_counter()
    frames, _, _ = read_trajectories(folder, FramePreprocessing())
    return sum(len(f) for f in frames) / (time.perf_counter() - start)


def write_result(out_file: Path, result: dict) -> None:
    """Write the result JSON atomically."""
    out_file.parent.mkdir(parents=True, exist_ok=True)
    tmp_file = out_file.with_name(f".{out_file.name}.tmp")
    tmp_file.write_text(json.dumps(result, indent=2) + "\n")
    tmp_file.replace(out_file)
    print(f"wrote {out_file}")


PEAK_MEMORY_SCRIPT = """
import json, sys
from sb3_rank2reward import fit_ranker
from sb3_rank2reward.video import read_trajectories
frames, _, _ = read_trajectories(sys.argv[1])
n = sum(len(f) for f in frames)
_, metrics = fit_ranker(frames, n_steps=int(sys.argv[2]), progress_bar=False)
print(json.dumps({"frames": n, "frame_bytes": sum(f.nbytes for f in frames), "steps": int(sys.argv[2]),
                  "pairs_per_second": metrics["pairs_per_second"],
                  # VmHWM, not ru_maxrss, which a child inherits from its parent through fork and exec
                  "peak_rss_bytes": next(int(line.split()[1]) * 1024 for line in open("/proc/self/status")
                                         if line.startswith("VmHWM:"))}))
"""

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--videos", type=int, default=1000, help="videos in the corpus")
    parser.add_argument("--frames", type=int, default=100, help="frames per video")
    parser.add_argument("--decode-videos", type=int, default=200, help="videos used for the decoding comparison")
    parser.add_argument("--fit-steps", type=int, default=100)
    parser.add_argument("--lerobot", action="store_true", help="measure the LeRobot dataset reader instead "
                        "(--videos episodes of --frames frames)")
    parser.add_argument("--out", default=None, help="result file (JSON; default benchmarks/results/video_io.json, "
                        "with --lerobot video_io_lerobot.json)")
    args = parser.parse_args()
    args.out = args.out or f"benchmarks/results/video_io{'_lerobot' if args.lerobot else ''}.json"
    print(f"machine: {platform.machine()}, PyAV {av.__version__}")
    result: dict = {"command": f"python benchmarks/video_io.py {'--lerobot ' if args.lerobot else ''}--videos "
                    f"{args.videos} --frames {args.frames}",
                    "machine": f"{platform.machine()}, {os.cpu_count()} cores", "pyav": av.__version__,
                    "load_average_at_start": os.getloadavg()}
    if args.lerobot:
        with tempfile.TemporaryDirectory() as tmp:
            result["episodes"], result["frames_per_episode"], result["frame_size"] = args.videos, args.frames, 84
            result["rows"] = lerobot_rows(Path(tmp), args.videos, args.frames)
        result["load_average_at_end"] = os.getloadavg()
        write_result(Path(args.out), result)
        sys.exit(0)
    with tempfile.TemporaryDirectory() as tmp:
        corpus = Path(tmp) / "corpus"
        start = time.perf_counter()
        make_corpus(corpus, args.videos, args.frames)
        print(f"wrote {args.videos} videos x {args.frames} frames (84x84 H.264) in {time.perf_counter() - start:.0f} s")
        subset = Path(tmp) / "subset"
        subset.mkdir()
        files = sorted(corpus.glob("*.mp4"))[: args.decode_videos]
        for file in files:
            (subset / file.name).symlink_to(file)
        results: dict[str, list[float]] = {"pyav": [], "reader": []}
        for _ in range(2):  # alternate, so that drift of the machine hits both
            results["pyav"].append(pyav_fps(files))
            results["reader"].append(reader_fps(subset))
        pyav, ours = max(results["pyav"]), max(results["reader"])
        print(f"decoding {len(files)} videos: PyAV directly {pyav:,.0f} frames/s, reader {ours:,.0f} frames/s "
              f"(with checks), ratio {ours / pyav:.2f}")
        out = subprocess.run([sys.executable, "-c", PEAK_MEMORY_SCRIPT, str(corpus), str(args.fit_steps)],
                             capture_output=True, text=True, check=True)
        memory = json.loads(out.stdout.strip().splitlines()[-1])
        pairs = memory["pairs_per_second"]
        print(f"fit_ranker on {memory['frames']:,} frames: peak RSS {memory['peak_rss_bytes'] / 2**30:.2f} GiB "
              f"(the uint8 frames alone: {memory['frame_bytes'] / 2**30:.2f} GiB); "
              f"{pairs:,.0f} training pairs/s ({memory['steps']} steps of 96 pairs)")
    result.update({"decode_videos": len(files), "pyav_frames_per_second": results["pyav"],
                   "reader_frames_per_second": results["reader"], "ratio_best": ours / pyav, "fit": memory,
                   "load_average_at_end": os.getloadavg()})
    write_result(Path(args.out), result)
