"""
A strip of stills from a reward video (``train --video`` or ``eval-ranker --video``), for the docs: ``--stills``
frames spread evenly over the video, side by side with a gap, as one PNG.

    python benchmarks/reward_video_stills.py RUN/videos/step_000002000.mp4 --out docs/images/reward_video_stills.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from sb3_rank2reward.serialization import write_file_atomically


def stills(video: np.ndarray, n: int, gap: int = 6) -> np.ndarray:
    """
    ``n`` frames of ``video`` at evenly spaced times (the first and the last included), stacked vertically.

    :param video: ``(T, H, W, 3)`` frames
    :param n: how many stills
    :param gap: white pixels between two stills
    """
    picks = np.linspace(0, len(video) - 1, n).round().astype(int)
    rows: list[np.ndarray] = []
    for i in picks:
        if rows:
            rows.append(np.full((gap, video.shape[2], 3), 255, np.uint8))
        rows.append(video[i])
    return np.concatenate(rows, axis=0)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("video", help="a reward video (mp4)")
    parser.add_argument("--out", required=True, help="the PNG to write")
    parser.add_argument("--stills", type=int, default=3)
    args = parser.parse_args()
    frames = iio.imread(args.video, plugin="pyav")
    write_file_atomically(Path(args.out), iio.imwrite("<bytes>", stills(frames, args.stills), extension=".png"))
    print(f"wrote {args.out}: {args.stills} stills of {args.video} ({len(frames)} frames)")
