"""A user's own videos: rotated phone clips, idle ends, 1080p corpora within memory, portable ranker directories."""

import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from sb3_rank2reward import Ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.data import read_ranker_expert
from sb3_rank2reward.experts import collect_pendulum_demos
from sb3_rank2reward.reward_input import CameraFrames
from sb3_rank2reward.video import (
    FramePreprocessing,
    MemoryBudgetError,
    VideoError,
    read_trajectories,
    write_video,
)
from sb3_rank2reward.video import reader as reader_module
from sb3_rank2reward.video.memory import available_memory
from tests.phone_clips import portrait_task

ROOT = Path(__file__).resolve().parents[1]


def red_top(frame: np.ndarray) -> bool:
    """Whether the red band is at the top of the frame, as in every upright frame of :func:`portrait_task`."""
    band = frame[: max(frame.shape[0] // 12, 1)].reshape(-1, 3).mean(0)
    return band[0] > 150 and band[1] < 90


@pytest.mark.parametrize("rotation", [90, 180, 270])
def test_a_rotated_clip_gives_upright_frames(tmp_path, rotation):
    upright = portrait_task(8)
    write_video(tmp_path / "videos" / "phone.mp4", upright, fps=30, rotation=rotation)
    reports = []
    (frames,), _, _ = read_trajectories(tmp_path / "videos", reports=reports)
    assert frames.shape == upright.shape, "portrait, as a player shows it"
    assert all(red_top(f) for f in frames)
    assert np.abs(frames.astype(int) - upright).mean() < 6
    assert reports[0]["rotation"] == rotation
    (stored,), _, _ = read_trajectories(tmp_path / "videos", FramePreprocessing(autorotate=False))
    assert not red_top(stored[0]), "without autorotate the frames come out as stored"
    if rotation != 180:
        assert stored.shape[1:3] == upright.shape[2:0:-1]


def test_crop_is_in_a_players_coordinates_and_live_frames_are_not_rotated(tmp_path):
    upright = portrait_task(6, width=54, height=96)
    write_video(tmp_path / "v" / "a.mp4", upright, fps=30, rotation=90)
    crop = FramePreprocessing(crop=(0, 0, 54, 6))  # the red band, where a player shows it
    (frames,), _, _ = read_trajectories(tmp_path / "v", crop)
    assert frames.shape == (6, 6, 54, 3) and all(red_top(f) for f in frames)
    live = upright[0]  # a camera frame of an env that renders upright
    np.testing.assert_array_equal(CameraFrames(FramePreprocessing(autorotate=True)).preprocessing(live), live)


def test_rankers_saved_before_autorotate_keep_reading_frames_as_stored():
    assert FramePreprocessing.from_json({"every": 1, "size": [8, 8]}).autorotate is False
    assert FramePreprocessing.from_json(FramePreprocessing().to_json()).autorotate is True


def test_idle_ends_are_trimmed_and_reported(tmp_path, capsys):
    for i in range(3):
        frames = portrait_task(22, idle_start=5, idle_end=7, offset=4 * i)
        write_video(tmp_path / "v" / f"c{i}.mp4", frames, fps=30, rotation=90)
    reports = []
    frames, _, _ = read_trajectories(tmp_path / "v", FramePreprocessing(trim_idle=0.1), reports=reports)
    assert [len(f) for f in frames] == [10, 10, 10]
    assert [r["trimmed"] for r in reports] == [[5, 7]] * 3
    untrimmed, _, _ = read_trajectories(tmp_path / "v")
    assert np.abs(frames[0].astype(int) - untrimmed[0][5:15]).max() == 0, "the moving part is kept as it was"
    out = tmp_path / "ranker"
    assert main(["fit-ranker", str(tmp_path / "v"), "--out", str(out), "--steps", "3", "--batch-size", "8",
                 "--val-fraction", "0", "--trim-idle", "0.1"]) == 0
    printed = capsys.readouterr().out
    assert "c1.mp4: turned 90 degrees (display matrix), trimmed 5 idle frames at the start, 7 at the end" in printed
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["videos"][str(tmp_path / "v" / "c0.mp4")] == {"rotation": 90, "trimmed": [5, 7], "frames": 10}
    ranker = Ranker.load(out)
    assert ranker.frame_preprocessing["trim_idle"] == 0.1, "eval-ranker trims the same"
    expert, _ = read_ranker_expert(out, ranker)
    assert [len(e) for e in expert] == [22, 22, 22], "D's expert keeps the still ends: the expert holding the goal"
    np.testing.assert_array_equal(expert[0], untrimmed[0])


def test_trimming_a_video_where_nothing_moves_names_it(tmp_path):
    still = tmp_path / "v" / "still"
    still.mkdir(parents=True)
    for t in range(6):
        iio.imwrite(still / f"{t}.png", portrait_task(1)[0])  # lossless: the frames are identical
    with pytest.raises(VideoError, match=r"still: cannot trim idle ends, no two consecutive frames differ"):
        read_trajectories(tmp_path / "v", FramePreprocessing(trim_idle=0.1))
    with pytest.raises(ValueError, match="trim_idle must be a share between 0 and 1"):
        FramePreprocessing(trim_idle=20)


@pytest.fixture(scope="module")
def full_hd_clips(tmp_path_factory) -> Path:
    """Three 1-second 1080p portrait phone clips (30 fps, rotated 90 degrees), idle for 5 frames at each end."""
    folder = tmp_path_factory.mktemp("phone") / "clips"
    for i in range(3):
        frames = portrait_task(30, 1080, 1920, idle_start=5, idle_end=5, offset=100 * i)
        write_video(folder / f"clip_{i}.mp4", frames, fps=30, rotation=90)
    return folder


def _limit_address_space(gib: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (gib * 1024**3, gib * 1024**3))
    return apply


def test_a_1080p_corpus_without_size_fits_in_4_gib(full_hd_clips, tmp_path):
    out = tmp_path / "ranker"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [sys.executable, "-m", "sb3_rank2reward.cli", "fit-ranker", str(full_hd_clips), "--out", str(out),
         "--steps", "3", "--batch-size", "8", "--val-fraction", "0", "--trim-idle", "0.1", "--threads", "1"],
        capture_output=True, text=True, env=env, timeout=600, preexec_fn=_limit_address_space(4))
    assert result.returncode == 0, result.stderr[-2000:]
    assert "note: no --size given: frames of 1080x1920 pixels are resized to 84x84" in result.stdout
    assert "clip_0.mp4: turned 90 degrees (display matrix), trimmed 5 idle frames" in result.stdout
    ranker = Ranker.load(out)
    assert ranker.spec.shape == (84, 84, 3)
    assert ranker.frame_preprocessing["size"] == [84, 84] and ranker.frame_preprocessing["autorotate"] is True


def test_a_corpus_too_large_is_refused_before_decoding(full_hd_clips, tmp_path, capsys, monkeypatch):
    def no_decoding(*args, **kwargs):
        raise AssertionError("decoding started")

    monkeypatch.setattr(reader_module, "read_trajectory", no_decoding)
    out = tmp_path / "ranker"
    assert main(["fit-ranker", str(full_hd_clips), "--out", str(out), "--size", "1080", "--memory-limit", "2"]) == 2
    err = capsys.readouterr().err
    assert "3 trajectories, 90 frames of 1080x1080 pixels would need about" in err
    assert "the limit is 2.0 GiB" in err and "--size" in err and "--batch-size" in err
    assert err.count("\n") == 1 and "Traceback" not in err and not out.exists()
    with pytest.raises(MemoryBudgetError, match=r"90 frames of 1080x1920 pixels .* --every N"):
        read_trajectories(full_hd_clips, FramePreprocessing(), memory_limit=10**8)  # frames alone: 0.52 GiB
    assert available_memory() > 0


def test_a_copied_ranker_directory_trains_elsewhere(tmp_path, capsys):
    here = tmp_path / "machine_a" / "project"
    demos = collect_pendulum_demos(3, seed=1000)
    (here / "data").mkdir(parents=True)
    np.savez(here / "data" / "demos.npz", **{f"t{i}": s for i, s in enumerate(demos["states"])})
    assert main(["fit-ranker", str(here / "data" / "demos.npz"), "--out", str(here / "rankers" / "r"),
                 "--steps", "5", "--val-fraction", "0"]) == 0
    metrics = json.loads((here / "rankers" / "r" / "metrics.json").read_text())
    assert metrics["input"] == "../../data/demos.npz" and metrics["input_trajectories"] == 3
    there = tmp_path / "machine_b" / "elsewhere"
    shutil.copytree(here, there)
    shutil.rmtree(tmp_path / "machine_a")
    tiny = ["--steps", "30", "--learning-starts", "10", "--eval-freq", "30", "--eval-episodes", "1",
            "--max-episode-steps", "15", "--disc-train-freq", "15", "--disc-gradient-steps", "1",
            "--batch-size", "8", "--disc-batch-size", "8", "--net-arch", "8", "--verbose", "0"]
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(there / "rankers" / "r"),
                 "--out", str(tmp_path / "run"), *tiny]) == 0, "the videos moved with the ranker"
    shutil.copytree(there / "rankers" / "r", tmp_path / "alone")
    capsys.readouterr()
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(tmp_path / "alone"),
                 "--out", str(tmp_path / "run2"), *tiny]) == 2
    err = capsys.readouterr().err
    assert "alone: the expert data it was fitted on is not here" in err and "pass --expert" in err
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(tmp_path / "alone"), "--out", str(tmp_path / "run3"),
                 "--expert", str(there / "data" / "demos.npz"), *tiny]) == 0
