"""
Camera transfer without RL: VOC of rankers fitted on one camera, on many jittered viewpoints (with colour and
rotation augmentation, or a multi-view time-contrastive term), or on both together (`mix+long`, the recipe
docs/video.md gives), on held-out videos of (a) the training camera, (b) jittered viewpoints from an azimuth
band never trained on and (c) named Meta-World cameras never trained on.

Each step is a CLI command, printed as it runs, so that any cell can be reproduced by hand. Every (task,
variant, seed) cell is written to ROOT/cells/ as it ends, and a cell found there, or in the committed result
file, is not run again: an interrupted run loses at most the cell it was in (whose fit resumes from its
checkpoint), and a machine whose ROOT is gone reruns only the cells the result file lacks.

    python benchmarks/camera_transfer.py --tasks drawer-open-v3 reach-v3 button-press-v3 --seeds 0 1 2
    python benchmarks/camera_transfer.py --tasks drawer-open-v3 reach-v3 button-press-v3 --variants mix+long
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sb3_rank2reward.cli import main
from sb3_rank2reward.serialization import write_file_atomically

CAMERA = "corner2"
OTHER_CAMERAS = ("corner3", "corner4")
HELD_OUT_AZIMUTH = ("10", "20")  # degrees of azimuth offset only the test episodes are filmed from
AUGMENT = ["--color-jitter", "0.3", "--rotation", "5"]
WIDE_JITTER = "azimuth=30,elevation=35,distance=0.45,lookat=0.1"
"""Ranges that hold corner3's elevation and corner4's distance (record-demos' default: elevation 20, distance 0.3)."""
LONG_FIT = 3
"""How many times the shared fit's steps the ``+long`` variants take: the jittered fits underfit at 2000."""
VARIANTS: dict[str, tuple[str, list[str]]] = {  # name: (the recording trained on, fit-ranker options)
    "corner2": ("plain", []),
    "corner2+augment": ("plain", AUGMENT),
    "jitter": ("jitter", []),
    "jitter+augment": ("jitter", AUGMENT),
    "jitter+tcn": ("jitter", ["--tcn-weight", "0.25"]),
    "jitter+long": ("jitter", []),
    "wide+long": ("wide", []),  # 4 views an episode from the wide ranges, the same azimuths held out
    "mix+long": ("mix", []),  # the training camera's videos and the jittered ones together
    # without Adam's L2 weight decay (fit-ranker's 1e-4): while the loss sits at ln 2 its gradient is the decay's
    # alone, which Adam scales to about lr a step and which can zero every weight (a ranker of one score)
    "jitter+nowd+long": ("jitter", ["--weight-decay", "0"]),
    "wide+nowd+long": ("wide", ["--weight-decay", "0"]),
    "mix+nowd+long": ("mix", ["--weight-decay", "0"]),
}
EVALS = {"a_training_camera": ("plain", "test"), "b_held_out_jitter": ("jitter", "test"),
         **{f"c_{camera}": (camera, "train") for camera in OTHER_CAMERAS}}
"""Each evaluation: the recording and its folder (the named cameras' recordings are all for testing)."""
HEADERS = {"a_training_camera": f"(a) {CAMERA}, the training camera", "b_held_out_jitter": "(b) held-out azimuths",
           **{f"c_{camera}": f"(c) {camera}, never trained on" for camera in OTHER_CAMERAS}}
TARGETS = {"a_training_camera": 0.98, "b_held_out_jitter": 0.9, **{f"c_{camera}": 0.8 for camera in OTHER_CAMERAS}}


def run(args: list[str]) -> None:
    """Run one ``sb3-r2r`` command, printed first."""
    print("$ sb3-r2r " + shlex.join(args), flush=True)
    if main(args) != 0:
        raise RuntimeError(f"command failed: sb3-r2r {shlex.join(args)}")


def record(task: str, videos: Path, episodes: int, wide: bool) -> None:
    """The task's recordings, those missing: the training camera, jittered views (2 per episode), jittered views
    from wider ranges (4 per episode, where ``wide``), both of the first two together, the other named cameras."""
    common = ["record-demos", "--env", task, "--horizon", "0"]
    if not (videos / "plain" / "recording.json").exists():
        run([*common, "--episodes", str(episodes), "--camera", CAMERA, "--seed", "1000", "--out",
             str(videos / "plain")])
    if not (videos / "jitter" / "recording.json").exists():
        run([*common, "--episodes", str(episodes), "--camera", CAMERA, "--seed", "2000", "--camera-jitter",
             "--views", "2", "--held-out-azimuth", *HELD_OUT_AZIMUTH, "--out", str(videos / "jitter")])
    if wide and not (videos / "wide" / "recording.json").exists():
        run([*common, "--episodes", str(episodes), "--camera", CAMERA, "--seed", "3000", "--camera-jitter",
             WIDE_JITTER, "--views", "4", "--held-out-azimuth", *HELD_OUT_AZIMUTH, "--out", str(videos / "wide")])
    mix = videos / "mix" / "train"
    if not mix.is_dir():  # hard links to both training folders (their file names differ: .viewV)
        partial = mix.with_name("train.partial")
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        for source in ("plain", "jitter"):
            for video in sorted((videos / source / "train").glob("*.mp4")):
                os.link(video, partial / video.name)
        partial.rename(mix)
    for camera in OTHER_CAMERAS:  # all of them for testing: none is trained on
        if not (videos / camera / "recording.json").exists():
            run([*common, "--episodes", str(max(episodes // 5, 2)), "--test-fraction", "0", "--camera", camera,
                 "--seed", "5000", "--out", str(videos / camera)])


def cell(task: str, variant: str, seed: int, root: Path, fit: list[str]) -> dict[str, Any]:
    """
    Fit one ranker and evaluate it on every held-out set; the cell's row.

    :param fit: the fit-ranker options all cells share (steps, batch size, frame size)
    """
    videos = root / "videos" / task
    source, options = VARIANTS[variant]
    ranker = root / "rankers" / task / f"{variant}-seed{seed}"
    start = time.perf_counter()
    steps = list(fit)  # the shared fit, its steps multiplied for a +long variant
    if variant.endswith("+long"):
        at = steps.index("--steps") + 1
        steps[at] = str(int(steps[at]) * LONG_FIT)
    run(["fit-ranker", str(videos / source / "train"), "--out", str(ranker), *steps, "--seed", str(seed),
         "--val-fraction", "0", "--threads", "1", "--resume", *options])
    row: dict[str, Any] = {"task": task, "variant": variant, "seed": seed, "fit": fit, "fit_options": steps,
                           "fit_seconds": time.perf_counter() - start}
    for name, (recording, folder) in EVALS.items():
        out = ranker / f"eval-{name}"
        if not (out / "summary.json").exists():
            run(["eval-ranker", str(ranker), str(videos / recording / folder), "--out", str(out)])
        summary = json.loads((out / "summary.json").read_text())["summary"]
        row[name] = {k: summary[k] for k in ("n_videos", "voc_mean", "voc_std", "pearson_t_mean")}
    return row


def committed_cells(result: Path, fit: list[str]) -> tuple[dict[tuple[str, str, int], dict[str, Any]], list[str]]:
    """
    The cells of an earlier run's result file, by (task, variant, seed), and the commands that made them.

    :raise SystemExit: where the file's cells were fitted with other shared settings than ``fit``
    """
    if not result.exists():
        return {}, []
    earlier = json.loads(result.read_text())
    if earlier.get("fit", fit) != fit:
        raise SystemExit(f"error: {result} holds cells fitted with {earlier['fit']}, not {fit}: pass its settings "
                         "or another --result")
    commands = earlier.get("commands", [earlier["command"]] if "command" in earlier else [])
    return {(r["task"], r["variant"], r["seed"]): r for r in earlier.get("cells", [])}, commands


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per task and variant: each evaluation's VOC, mean and standard deviation over seeds, and the targets met."""
    table = []
    for task, variant in dict.fromkeys((r["task"], r["variant"]) for r in rows):
        cells = [r for r in rows if r["task"] == task and r["variant"] == variant]
        entry: dict[str, Any] = {"task": task, "variant": variant, "seeds": [r["seed"] for r in cells],
                                 "fit_seconds_mean": float(np.mean([r["fit_seconds"] for r in cells]))}
        for name in EVALS:
            vocs = np.array([r[name]["voc_mean"] for r in cells])
            entry[name] = {"voc_mean_over_seeds": float(vocs.mean()), "voc_std_over_seeds": float(vocs.std()),
                           "per_seed": vocs.tolist(), "n_videos": cells[0][name]["n_videos"],
                           "target": TARGETS[name], "target_met": bool(vocs.mean() >= TARGETS[name])}
        table.append(entry)
    return table


def markdown(table: list[dict[str, Any]]) -> str:
    """The table of :func:`aggregate` in Markdown: VOC mean ± standard deviation over seeds, in bold where the
    target is met."""
    names = list(EVALS)
    lines = ["| task | variant | seeds | " + " | ".join(HEADERS[n] for n in names) + " |",
             "|---|---|---|" + "---|" * len(names)]
    for e in table:
        cells = [f"{'**' if e[n]['target_met'] else ''}{e[n]['voc_mean_over_seeds']:.3f} ± "
                 f"{e[n]['voc_std_over_seeds']:.3f}{'**' if e[n]['target_met'] else ''}" for n in names]
        lines.append(f"| {e['task']} | {e['variant']} | {len(e['seeds'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--tasks", nargs="+", default=["drawer-open-v3", "reach-v3", "button-press-v3"])
    parser.add_argument("--variants", nargs="+", default=["corner2", "corner2+augment", "jitter", "jitter+tcn"],
                        choices=list(VARIANTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=40, help="episodes of each training recording (20%% test)")
    parser.add_argument("--steps", type=int, default=2000, help="ranker training steps")
    parser.add_argument("--batch-size", type=int, default=32, help="ranker training pairs per step (fit-ranker's "
                        "default is 96: a third of it keeps the benchmark to minutes a fit on one core)")
    parser.add_argument("--size", type=int, default=84, help="the rankers' frame size, pixels (recorded at 84)")
    parser.add_argument("--root", type=Path, default=Path("runs/camera_transfer"))
    parser.add_argument("--result", type=Path, default=Path("benchmarks/results/camera_transfer.json"))
    parser.add_argument("--report", action="store_true", help="only gather the cells found in ROOT/cells")
    args = parser.parse_args()
    torch.set_num_threads(1)  # eval-ranker's scoring too: the benchmark keeps to one core

    fit = ["--steps", str(args.steps), "--batch-size", str(args.batch_size), "--size", str(args.size)]
    cells = [(task, seed, variant) for task in args.tasks for seed in args.seeds for variant in args.variants]
    committed, commands = committed_cells(args.result, fit)
    command = "python benchmarks/camera_transfer.py " + shlex.join(a for a in sys.argv[1:] if a != "--report")
    commands += [command] if command not in commands and not args.report else []
    wide = any(VARIANTS[v][0] == "wide" for v in args.variants)
    rows, missing = [], []
    for task, seed, variant in cells:  # a task's every variant and seed before the next task's, seed by seed
        path = args.root / "cells" / task / f"{variant}-seed{seed}.json"
        if not path.exists() and (task, variant, seed) in committed:  # kept in the repository, its ROOT gone
            path.parent.mkdir(parents=True, exist_ok=True)
            write_file_atomically(path, json.dumps(committed[task, variant, seed], indent=2))
        if not path.exists() and not args.report:
            record(task, args.root / "videos" / task, args.episodes, wide)
            path.parent.mkdir(parents=True, exist_ok=True)
            write_file_atomically(path, json.dumps(cell(task, variant, seed, args.root, fit), indent=2))
        if not path.exists():
            missing.append(f"{task} {variant} seed {seed}")
            continue
        row = json.loads(path.read_text())
        if row["fit"] != fit:
            raise SystemExit(f"error: {path} was fitted with {row['fit']}, not {fit}: remove it or pass its settings")
        rows.append(row)
        committed[task, variant, seed] = row
        kept = list(committed.values())  # this run's cells and every earlier one: nothing saved is dropped
        write_file_atomically(args.result, json.dumps(  # the cells so far, after each one
            {"commands": commands, "fit": fit,  # how the cells are made
             "episodes": args.episodes, "camera": CAMERA, "held_out_azimuth": [float(a) for a in HELD_OUT_AZIMUTH],
             "wide_jitter": WIDE_JITTER, "variants": VARIANTS, "targets": TARGETS, "table": aggregate(kept),
             "cells": kept, "missing": missing}, indent=2))
    print(markdown(aggregate(rows)))
    if missing:
        print(f"not run ({len(missing)} cells): {'; '.join(missing)}")
