"""
A new user's first command on phone clips: three 5-second 1080p portrait clips (150 frames each, rotated by a
display matrix, still for a second at both ends) given to ``sb3-r2r fit-ranker`` with no ``--size``; peak memory
and time in a fresh process. Then the same with ``--size 1080``, which must be refused before decoding.

    python benchmarks/phone_clips.py --out benchmarks/results/phone_clips.json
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

import numpy as np

# VmHWM, not ru_maxrss: on Linux a child inherits its parent's ru_maxrss through fork and exec
MEASURE = """
import runpy, sys, time
start = time.perf_counter()
sys.argv = ["sb3-r2r", *sys.argv[1:]]
code = 0
try:
    runpy.run_module("sb3_rank2reward.cli", run_name="__main__")
except SystemExit as done:
    code = done.code
peak = next(int(line.split()[1]) * 1024 for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print("MEASURED", code, time.perf_counter() - start, peak)
"""
WRITE = """
import sys
sys.path.insert(0, sys.argv[2])
from phone_clips import phone_clip
from sb3_rank2reward.video import write_video
write_video(sys.argv[1], phone_clip(int(sys.argv[4]), int(sys.argv[4]) // 5, int(sys.argv[3])), fps=30, rotation=90)
"""


def phone_clip(length: int, idle: int, offset: int) -> np.ndarray:
    """Upright 1080x1920 frames: a bright block moving down a grey frame, still for ``idle`` frames at each end."""
    frames = np.full((length, 1920, 1080, 3), 70, np.uint8)
    frames[:, :190] = (200, 40, 40)
    for t in range(length):
        progress = min(max(t - idle, 0), length - 2 * idle - 1) / (length - 2 * idle - 1)
        y = int(240 + progress * 1300)
        frames[t, y : y + 320, 200 + offset : 520 + offset] = 230
    return frames


def run(args: list[str]) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", MEASURE, *args], capture_output=True, text=True, env=env)
    line = next(line for line in out.stdout.splitlines() if line.startswith("MEASURED"))
    _, code, seconds, peak = line.split()
    errors = [line for line in out.stderr.splitlines() if "error:" in line]
    notes = [line for line in out.stdout.splitlines() if line.startswith("note:") or "display matrix" in line]
    return {"command": "sb3-r2r " + " ".join(args), "exit_code": int(code), "seconds": float(seconds),
            "peak_rss_gib": int(peak) / 2**30, "peak_memory": "VmHWM of the fit-ranker process", "printed": notes,
            "error": errors[0] if errors else None}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--out", default="benchmarks/results/phone_clips.json")
    parser.add_argument("--steps", type=int, default=20)
    # a smoke run's size (tests/test_benchmarks.py): frames per clip, a fifth of them still at each end
    parser.add_argument("--clip-frames", type=int, default=150, help=argparse.SUPPRESS)
    args = parser.parse_args()
    results: dict = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "clips": f"3 x {args.clip_frames} "
                     "frames, 1080x1920 portrait at 30 fps, rotated 90 degrees, "
                     f"{args.clip_frames // 5} still frames at each end",
                     "load_average_at_start": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        clips = Path(tmp) / "clips"
        start = time.perf_counter()
        for i in range(3):  # each in its own process, so that this one stays small
            subprocess.run([sys.executable, "-c", WRITE, str(clips / f"clip_{i}.mp4"), str(Path(__file__).parent),
                            str(100 * i), str(args.clip_frames)], check=True)
        print(f"wrote 3 clips in {time.perf_counter() - start:.0f} s")
        common = ["fit-ranker", str(clips), "--steps", str(args.steps), "--threads", "1", "--val-fraction", "0"]
        results["no_size"] = run([*common, "--out", str(Path(tmp) / "r1")])
        results["no_size_trimmed"] = run([*common, "--out", str(Path(tmp) / "r2"), "--trim-idle", "0.1"])
        results["size_1080"] = run([*common, "--out", str(Path(tmp) / "r3"), "--size", "1080"])
    results["load_average_at_end"] = os.getloadavg()
    text = json.dumps(results, indent=2).replace(tmp, "TMP")
    print(text)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    tmp_out = Path(args.out).with_name(f".{Path(args.out).name}.tmp")
    tmp_out.write_text(text + "\n")
    tmp_out.replace(args.out)
