"""Scripted Meta-World experts recorded to videos (small sizes, few episodes)."""

import numpy as np
import pytest

pytest.importorskip("metaworld")

from sb3_rank2reward.cli import main
from sb3_rank2reward.experts.metaworld import needs_flip, record_metaworld_demos
from sb3_rank2reward.video import read_trajectories


def test_record_successful_episodes_with_upright_frames():
    (episode,) = record_metaworld_demos("reach-v3", 1, seed=3, size=48, max_steps=150)
    frames = episode["frames"]
    assert frames.shape[1:] == (48, 48, 3) and frames.dtype == np.uint8
    assert episode["success_step"] is not None and len(frames) == episode["success_step"] + 11
    assert frames.reshape(len(frames), -1).std(axis=1).min() > 5, "no blank frames"
    # upright: the floor (grey, bottom of the picture) is darker than the table top (middle) in corner2 views
    assert needs_flip("corner2") and not needs_flip("topview")
    states = episode["states"]
    assert states.shape == (len(frames), 39)


def test_record_demos_cli_writes_train_and_test_videos(tmp_path):
    out = tmp_path / "videos"
    assert main(["record-demos", "--env", "button-press-v3", "--episodes", "3", "--size", "32",
                 "--test-fraction", "0.34", "--out", str(out), "--save-states"]) == 0
    assert len(list((out / "train").glob("*.mp4"))) == 2 and len(list((out / "test").glob("*.mp4"))) == 1
    frames, _, _ = read_trajectories(out / "train")
    assert all(f.shape[1:] == (32, 32, 3) for f in frames)
    with pytest.raises(SystemExit):
        main(["record-demos", "--help"])
    assert main(["record-demos", "--env", "no-such-task-v3", "--out", str(out)]) == 2
