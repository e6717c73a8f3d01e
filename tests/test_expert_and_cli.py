import json

import numpy as np
import pytest

from sb3_rank2reward import Ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.data import load_named_trajectory_arrays, load_trajectory_arrays, split_trajectories
from sb3_rank2reward.demo import reference_returns
from sb3_rank2reward.experts import collect_pendulum_demos
from tests.conftest import one_error


def test_pendulum_expert_swings_up_and_beats_random():
    reference = reference_returns(5)
    assert reference["expert"] > -250 > -800 > reference["random"]
    demos = collect_pendulum_demos(3, seed=7)
    for states in demos["states"]:
        assert states.shape == (201, 3) and states.dtype == np.float32
        assert states[-20:, 0].min() > 0.95, "the pendulum ends upright (cos theta near 1)"


def test_pendulum_demos_with_frames():
    pytest.importorskip("pygame")
    demos = collect_pendulum_demos(1, seed=0, render=True, max_episode_steps=5)
    frames = demos["frames"][0]
    assert frames.shape[0] == 6 and frames.dtype == np.uint8 and frames.ndim == 4
    assert frames.std() > 0, "frames are not blank"


def test_cli_record_pendulum_videos_then_fit(tmp_path):
    pytest.importorskip("pygame")
    videos = tmp_path / "videos"
    assert main(["record-demos", "--env", "pendulum", "--episodes", "3", "--size", "32", "--test-fraction", "0.34",
                 "--out", str(videos)]) == 0
    assert len(list((videos / "train").glob("*.mp4"))) == 2
    out = tmp_path / "ranker"
    assert main(["fit-ranker", str(videos / "train"), "--out", str(out), "--steps", "5", "--val-fraction", "0"]) == 0
    assert Ranker.load(out).spec.shape == (32, 32, 3)


def test_cli_fit_from_arrays(tmp_path):
    demos = collect_pendulum_demos(3, seed=0)
    np.savez(tmp_path / "demos.npz", **{f"trajectory_{i}": s for i, s in enumerate(demos["states"])})
    assert len(load_trajectory_arrays(tmp_path / "demos.npz")) == 3
    out = tmp_path / "ranker"
    assert main(["fit-ranker", str(tmp_path / "demos.npz"), "--out", str(out), "--steps", "20"]) == 0
    assert Ranker.load(out).spec.shape == (3,)
    metrics = json.loads((out / "metrics.json").read_text())
    assert "train_voc_mean" in metrics and "val_voc_mean" in metrics and len(metrics["history"]["loss"]) > 0


def test_cli_bad_inputs_name_the_file(tmp_path, capsys):
    assert main(["fit-ranker", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "r")]) == 2
    assert "missing.npz: no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"garbage")
    assert main(["fit-ranker", str(bad), "--out", str(tmp_path / "r")]) == 2
    assert "bad.npz: cannot be read" in capsys.readouterr().err
    one_frame = tmp_path / "short.npz"
    np.savez(one_frame, a=np.zeros((1, 3), np.float32))
    assert main(["fit-ranker", str(one_frame), "--out", str(tmp_path / "r"), "--val-fraction", "0"]) == 2
    assert "has 1 frame" in capsys.readouterr().err
    one_trajectory = tmp_path / "single.npz"
    np.savez(one_trajectory, a=np.zeros((2, 3), np.float32))
    assert main(["fit-ranker", str(one_trajectory), "--out", str(tmp_path / "r")]) == 2
    assert "single.npz[a]: only one trajectory" in capsys.readouterr().err
    assert not (tmp_path / "r").exists(), "no ranker directory is left behind"


def test_empty_array_files_are_named_not_a_traceback(tmp_path, capsys):
    ranker = tmp_path / "ranker"
    np.savez(tmp_path / "ok.npz", *ramp_like(3))
    assert main(["fit-ranker", str(tmp_path / "ok.npz"), "--out", str(ranker), "--steps", "2"]) == 0
    zero = tmp_path / "zero.npy"
    zero.write_bytes(b"")
    empty = tmp_path / "empty.npz"
    np.savez(empty)
    none_stacked = tmp_path / "none.npy"
    np.save(none_stacked, np.zeros((0, 5, 3), np.float32))
    for source, message in ((zero, "zero.npy: cannot be read as an .npy array (empty file)"),
                            (empty, "empty.npz: holds no trajectories"),
                            (none_stacked, "none.npy: holds no trajectories")):
        assert message in one_error(capsys, ["fit-ranker", str(source), "--out", str(tmp_path / "r"), "--steps", "2"])
        assert message in one_error(capsys, ["eval-ranker", str(ranker), str(source)])
    assert not (tmp_path / "r").exists() and not (ranker / "eval").exists()


def ramp_like(n: int, length: int = 6) -> list[np.ndarray]:
    """``n`` short trajectories whose states grow with time."""
    return [np.linspace(0, 1, length * 3, dtype=np.float32).reshape(length, 3) + i for i in range(n)]


@pytest.mark.parametrize("form", ["npz", "folder"])
@pytest.mark.parametrize("fault", ["nan", "shape"])
def test_a_bad_trajectory_is_named_by_its_file_and_key_in_either_split(tmp_path, capsys, form, fault):
    trajectories = ramp_like(10)
    trajectories[7] = np.zeros((6, 4), np.float32) if fault == "shape" else trajectories[7].copy()
    trajectories[7][2, 1] = np.nan
    if form == "npz":
        source, bad = tmp_path / "demos.npz", "demos.npz[t7]"
        np.savez(source, **{f"t{i}": t for i, t in enumerate(trajectories)})
    else:
        source, bad = tmp_path / "demos", "tr_7.npy"
        source.mkdir()
        for i, t in enumerate(trajectories):
            np.save(source / f"tr_{i}.npy", t)
    names = load_named_trajectory_arrays(source)[1]
    seeds = {7 in split_trajectories(10, 0.1, seed, names)[1]: seed for seed in range(40)}
    assert set(seeds) == {True, False}, "a seed that holds the bad one out for validation, and one that does not"
    expected = "contain NaN" if fault == "nan" else "has states of shape (4,)"
    for seed in seeds.values():
        err = one_error(capsys, ["fit-ranker", str(source), "--out", str(tmp_path / "r"), "--steps", "2",
                                 "--seed", str(seed)])
        assert bad in err and expected in err, err
    assert not (tmp_path / "r").exists()


def test_natural_order_of_npy_folder(tmp_path):
    for i in (10, 2, 1):
        np.save(tmp_path / f"traj_{i}.npy", np.full((3, 2), i, np.float32))
    assert [int(t[0, 0]) for t in load_trajectory_arrays(tmp_path)] == [1, 2, 10]


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for command in ("demo", "record-demos", "fit-ranker", "eval-ranker"):
        assert command in text
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert "usage: sb3-r2r " + command in capsys.readouterr().out
