"""
The grid's rankers at a glance: for each ranker under ROOT/rankers, how it was recorded (recording.json) and
what fit-ranker measured (metrics.json: VOC on training and held-out videos, progress of the first and last
frames), with the lengths of its training videos.

    python studies/metaworld_rankers/metaworld_rankers.py --root ~/sb3-r2r-runs   # writes metaworld_rankers.json
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

KEPT = ("n_trajectories", "n_frames", "n_steps", "train_voc_mean", "val_voc_mean", "val_voc_std",
        "val_progress_first_frame", "val_progress_last_frame")

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--root", type=Path, default=Path.home() / "sb3-r2r-runs")
    parser.add_argument("--out", type=Path, default=Path("studies/metaworld_rankers/metaworld_rankers.json"))
    args = parser.parse_args()
    rows = {}
    for metrics_file in sorted((args.root / "rankers").glob("*/metrics.json")):
        metrics = json.loads(metrics_file.read_text())
        recording = metrics_file.with_name("recording.json")
        lengths = [v["frames"] for v in metrics.get("videos", {}).values()]
        rows[metrics_file.parent.name] = {
            "recording": json.loads(recording.read_text()) if recording.is_file() else None,
            **{k: metrics.get(k) for k in KEPT},
            "video_frames_min": min(lengths, default=None), "video_frames_max": max(lengths, default=None)}
        print(f"{metrics_file.parent.name:32s} val VOC {metrics.get('val_voc_mean', float('nan')):.3f}  "
              f"videos {min(lengths, default=0)}-{max(lengths, default=0)} frames")
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(rows, indent=2))
    os.replace(tmp, args.out)
