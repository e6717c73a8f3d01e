"""Reward videos: the drawing, ``eval-ranker --video`` and ``train --video`` (Pendulum, tiny budgets)."""

import csv
import json

import imageio.v3 as iio
import numpy as np
import pytest

from sb3_rank2reward.analysis import reward_video
from sb3_rank2reward.analysis.reward_video import COLORS, CURSOR_COLOR, Curve, CurvePlot, write_reward_video
from sb3_rank2reward.cli import main
from sb3_rank2reward.experts import collect_pendulum_demos
from sb3_rank2reward.training import TrainConfig
from tests.conftest import one_error
from tests.test_train import TINY


def read_video(path):
    return iio.imread(path, plugin="pyav")


def cursor_column(frame, x_from):
    """The column, right of ``x_from``, with the most pixels near the cursor's colour (a decoded frame)."""
    near = np.abs(frame[:, x_from:].astype(int) - CURSOR_COLOR).sum(axis=-1) < 60
    return x_from + int(near.sum(axis=0).argmax())


def test_the_curve_is_drawn_at_its_values_and_the_cursor_at_its_frame():
    values = np.sin(np.linspace(0, 6, 50)) * 3
    plot = CurvePlot([Curve("r", values), Curve("true", -values, panel=1)], n_frames=50)
    def near(x, y, color):  # the curve's colour within a pixel of (x, y) (anti-aliased lines)
        return bool((np.abs(plot.background[y - 1:y + 2, x - 1:x + 2].astype(int) - color).sum(axis=-1) < 80).any())

    for t in range(50):  # the curves pass through each value's pixel, and not through the other's
        x = int(plot.x(t))
        assert near(x, int(plot.y(0, values[t])), COLORS[0]), t
        assert near(x, int(plot.y(1, -values[t])), COLORS[1]), t
    assert not near(int(plot.x(12)), int(plot.y(0, -values[12])), COLORS[0])
    columns = []
    for t in (0, 20, 49):
        image = plot.with_cursor(t)
        cursor = (image == CURSOR_COLOR).all(axis=-1) & ~(plot.background == CURSOR_COLOR).all(axis=-1)
        columns.append(int(np.bincount(np.nonzero(cursor)[1]).argmax()))
        assert columns[-1] == plot.x(t)
    assert columns[0] < columns[1] < columns[2]
    with pytest.raises(ValueError, match="has 3 values for 50 frames"):
        CurvePlot([Curve("short", np.zeros(3))], n_frames=50)


def test_a_reward_video_decodes_with_one_frame_per_value_and_a_moving_cursor(tmp_path):
    frames = np.zeros((30, 24, 24, 3), np.uint8)
    frames[:, :, :, 0] = np.arange(30)[:, None, None] * 8  # each frame its own red
    path = write_reward_video(tmp_path / "v.mp4", frames, [Curve("r", np.linspace(-2, 0, 30))],
                              marked=np.arange(30) > 20)
    video = read_video(path)
    assert video.shape[0] == 30 and video.shape[1] == reward_video.HEIGHT
    left = reward_video.frame_width(24, 24)
    assert abs(int(video[25, 10, 10, 0]) - 200) < 20  # the frame shown is that step's frame
    assert cursor_column(video[29], left) > cursor_column(video[10], left) > cursor_column(video[0], left)
    assert not list(tmp_path.glob(".*")), "no temporary file is left"


@pytest.fixture(scope="module")
def state_ranker_dir(tmp_path_factory):
    """A ranker fitted on Pendulum expert states (.npz): the reward reads observations, the video shows renders."""
    folder = tmp_path_factory.mktemp("pendulum_states")
    demos = collect_pendulum_demos(4, seed=1000)
    np.savez(folder / "demos.npz", **{f"t{i}": s for i, s in enumerate(demos["states"])})
    assert main(["fit-ranker", str(folder / "demos.npz"), "--out", str(folder / "ranker"), "--steps", "50",
                 "--val-fraction", "0"]) == 0
    return folder / "ranker"


@pytest.fixture(scope="module")
def videos_and_rankers(tmp_path_factory):
    """Three Pendulum videos (24x24), a ranker fitted on them and a goal-conditioned one."""
    folder = tmp_path_factory.mktemp("pendulum_videos")
    videos = folder / "videos"
    assert main(["record-demos", "--env", "pendulum", "--episodes", "3", "--size", "24", "--test-fraction", "0",
                 "--out", str(videos)]) == 0
    rankers = {}
    for name, extra in (("plain", []), ("goal", ["--goal", "last-frame"])):
        rankers[name] = folder / name
        assert main(["fit-ranker", str(videos / "train"), "--out", str(rankers[name]), "--steps", "2",
                     "--batch-size", "8", "--val-fraction", "0", *extra]) == 0
    return videos / "train", rankers


@pytest.mark.parametrize("kind", ["plain", "goal"])
def test_eval_ranker_writes_a_reward_video_per_video(videos_and_rankers, tmp_path, kind):
    videos, rankers = videos_and_rankers
    out = tmp_path / "eval"
    assert main(["eval-ranker", str(rankers[kind]), str(videos), "--out", str(out), "--video"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    files = sorted((out / "videos").iterdir())
    assert [f.name for f in files] == sorted(f"{p.stem}.mp4" for p in videos.glob("*.mp4"))
    by_name = {f"{v['name'].rsplit('/', 1)[-1].rsplit('.', 1)[0]}.mp4": v for v in summary["videos"]}
    second_curve = []
    for file in files:
        entry = by_name[file.name]
        video = read_video(file)
        assert len(video) == entry["n_frames"] == len(entry["reward"])
        left = reward_video.frame_width(24, 24)
        assert cursor_column(video[-1], left) > cursor_column(video[0], left)
        plot = video[:, reward_video._MARGIN_TOP:, left + reward_video._MARGIN_LEFT:].astype(int)
        second_curve.append(bool((np.abs(plot - COLORS[1]).sum(axis=-1) < 60).sum() > 50))
    if kind == "goal":  # the curve under another video's goal: kept in summary.json and drawn
        assert all("reward_other_goal" in v for v in summary["videos"])
        assert all(second_curve)
    else:
        assert not any("reward_other_goal" in v for v in summary["videos"])
        assert not any(second_curve)


def test_eval_ranker_video_refuses_states_and_bad_rates(videos_and_rankers, state_ranker_dir, tmp_path, capsys):
    videos, rankers = videos_and_rankers
    states = tmp_path / "states.npz"
    np.savez(states, t0=np.zeros((5, 3), np.float32))
    err = one_error(capsys, ["eval-ranker", str(state_ranker_dir), str(states), "--out", str(tmp_path / "e"),
                             "--video"])
    assert "--video draws the frames" in err
    err = one_error(capsys, ["eval-ranker", str(rankers["plain"]), str(videos), "--out", str(tmp_path / "e"),
                             "--video", "--video-fps", "0"])
    assert "--video-fps must be a positive number" in err
    assert not (tmp_path / "e").exists()


def test_an_eval_folder_is_never_left_half_written(videos_and_rankers, tmp_path, monkeypatch, capsys):
    videos, rankers = videos_and_rankers
    out = tmp_path / "eval"
    assert main(["eval-ranker", str(rankers["plain"]), str(videos), "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    written = []

    def fail_after_one(path, *args, **kwargs):
        written.append(path)
        if len(written) == 2:
            raise OSError("disk full")
        return original(path, *args, **kwargs)

    original = reward_video.write_reward_video
    monkeypatch.setattr(reward_video, "write_reward_video", fail_after_one)
    assert main(["eval-ranker", str(rankers["plain"]), str(videos), "--out", str(out), "--video"]) != 0
    assert len(written) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before, "the earlier evaluation is kept as it was"
    assert [p.name for p in tmp_path.iterdir()] == ["eval"], "no temporary folder is left"
    monkeypatch.undo()
    assert main(["eval-ranker", str(rankers["plain"]), str(videos), "--out", str(out), "--video"]) == 0
    assert len(list((out / "videos").glob("*.mp4"))) == 3  # an earlier evaluation with videos is replaced
    assert main(["eval-ranker", str(rankers["plain"]), str(videos), "--out", str(out)]) == 0
    assert not (out / "videos").exists()


def read_rows(run_dir):
    with (run_dir / "eval.csv").open() as file:
        return list(csv.DictReader(file))


def test_train_records_an_evaluation_episode_per_video_and_resume_keeps_them(state_ranker_dir, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker_dir), "--out", str(out), *TINY,
            "--verbose", "1"]
    assert main([*args, "--steps", "120", "--video-every", "1"]) == 0
    assert capsys.readouterr().out.count("TensorBoard gets no reward videos") == 1  # moviepy.editor is absent here
    first = out / "videos" / "step_000000120.mp4"
    kept = first.read_bytes()
    # resumed to 240 steps, the rate changed (--video: every 5th evaluation, and the final one)
    assert main([*args, "--steps", "240", "--video", "--resume"]) == 0
    assert sorted(p.name for p in (out / "videos").iterdir()) == [
        "step_000000120.json", "step_000000120.mp4", "step_000000240.json", "step_000000240.mp4"]
    assert first.read_bytes() == kept
    rows = {int(float(r["timesteps"])): r for r in read_rows(out)}
    for step in (120, 240):
        values = json.loads((out / "videos" / f"step_{step:09d}.json").read_text())
        video = read_video(out / "videos" / f"step_{step:09d}.mp4")
        assert len(video) == values["steps"] == 40 == len(values["reward"])  # one frame per step (40-step episodes)
        # the curves are the evaluation's (one episode per evaluation here): their sums are its returns
        assert sum(values["reward"]) == pytest.approx(float(rows[step]["learned_return"]), rel=1e-5)
        assert sum(values["env_reward"]) == pytest.approx(float(rows[step]["true_return"]), rel=1e-5)
        assert np.allclose(values["reward"], np.array(values["ranking_term"]) + np.array(values["disc_term"]),
                           atol=1e-5)  # alpha 1
        assert values["success"] is None  # Pendulum reports none
        left = reward_video.frame_width(240, 240)
        assert cursor_column(video[-1], left) > cursor_column(video[0], left)


def test_train_refuses_bad_video_rates(state_ranker_dir, tmp_path, capsys):
    out = tmp_path / "run"
    for value in ("0", "-2"):
        err = one_error(capsys, ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker_dir), "--out",
                                 str(out), *TINY, "--video-every", value])
        assert "--video-every must be at least 1" in err
    assert not out.exists()
    assert TrainConfig(env="Pendulum-v1", out="x", method="env", video=True).video_rate == 5
    assert TrainConfig(env="Pendulum-v1", out="x", method="env", video_every=2).video_rate == 2
    assert TrainConfig(env="Pendulum-v1", out="x", method="env").video_rate is None
