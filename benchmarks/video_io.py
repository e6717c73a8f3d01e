"""
Video input throughput, side by side in one run on the same files:
  1. frames per second decoded by the package's reader vs. PyAV decoding the same files directly;
  2. ranker training pairs per second (84x84 frames, default CNN encoder);
  3. peak memory when fitting a ranker on 100k frames (measured in a fresh subprocess).

    python benchmarks/video_io.py --videos 1000 --frames 100   # writes benchmarks/results/video_io.json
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


def make_corpus(folder: Path, n_videos: int, n_frames: int, size: int = 84) -> None:
    """Synthetic videos: a bright square moving across a noisy background."""
    rng = np.random.default_rng(0)
    for i in range(n_videos):
        frames = rng.integers(40, 80, size=(n_frames, size, size, 3), dtype=np.uint8)
        for t in range(n_frames):
            x = t * (size - 12) // n_frames
            frames[t, 30:42, x : x + 12] = 230
        write_video(folder / f"video_{i:05d}.mp4", frames, fps=20)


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
    parser.add_argument("--out", default="benchmarks/results/video_io.json", help="result file (JSON)")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, PyAV {av.__version__}")
    result: dict = {"command": f"python benchmarks/video_io.py --videos {args.videos} --frames {args.frames}",
                    "machine": f"{platform.machine()}, {os.cpu_count()} cores", "pyav": av.__version__,
                    "load_average_at_start": os.getloadavg()}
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
    out_file = Path(args.out)
    out_file.parent.mkdir(parents=True, exist_ok=True)
    tmp_file = out_file.with_name(f".{out_file.name}.tmp")
    tmp_file.write_text(json.dumps(result, indent=2) + "\n")
    tmp_file.replace(out_file)
    print(f"wrote {out_file}")
