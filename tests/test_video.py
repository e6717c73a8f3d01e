"""Reading trajectories from videos and frame folders, and every kind of bad input."""

import json
import os

import av
import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest

from sb3_rank2reward import Discriminator, Rank2RewardWrapper, Ranker, fit_ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.data import read_expert
from sb3_rank2reward.reward_input import CameraFrames
from sb3_rank2reward.video import (
    FramePreprocessing,
    VideoError,
    discover,
    natural_key,
    read_trajectories,
    write_video,
)
from tests.conftest import one_error


def moving_square(length: int = 12, size: int = 32, offset: int = 0) -> np.ndarray:
    """Frames of a bright square moving left to right over a grey background."""
    frames = np.full((length, size, size, 3), 60, np.uint8)
    for t in range(length):
        x = (offset + t * (size - 8) // max(length - 1, 1)) % (size - 8)
        frames[t, 10:18, x : x + 8] = 230
    return frames


def write_faststart_mp4(path, frames, fps=10):
    """An H.264 mp4 with its index at the front, as web videos are."""
    with av.open(str(path), "w", options={"movflags": "faststart"}) as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
        for frame in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


@pytest.mark.parametrize("suffix", [".mp4", ".webm", ".mkv", ".avi", ".mov", ".gif"])
def test_each_video_format_reads_back(tmp_path, suffix):
    frames = moving_square()
    write_video(tmp_path / f"clip{suffix}", frames, fps=10)
    (read,), sources, _ = read_trajectories(tmp_path)
    assert sources[0].kind == "video" and read.shape == frames.shape and read.dtype == np.uint8
    assert np.abs(read.astype(int) - frames).mean() < 12, "lossy codecs stay close to the original"


def test_frame_folders_are_read_in_natural_order(tmp_path):
    frames = moving_square(length=11)
    folder = tmp_path / "episode"
    folder.mkdir()
    for t, frame in enumerate(frames):
        iio.imwrite(folder / f"frame_{t}.png", frame)
    assert sorted(["frame_10", "frame_2", "frame_1"], key=natural_key) == ["frame_1", "frame_2", "frame_10"]
    (read,), _, _ = read_trajectories(tmp_path)
    np.testing.assert_array_equal(read, frames)  # png is lossless, and frame_10 came last


def test_nested_folders_and_notes(tmp_path):
    write_video(tmp_path / "a" / "b" / "deep.mp4", moving_square())
    write_video(tmp_path / "top.mp4", moving_square())
    (tmp_path / "README.md").write_text("notes are passed over")
    sources, problems = discover(tmp_path)
    assert [s.path.name for s in sources] == ["deep.mp4", "top.mp4"] and not problems


def test_subsampling_crop_resize(tmp_path):
    frames = moving_square(length=20, size=32)
    write_video(tmp_path / "clip.mp4", frames, fps=20)
    every = read_trajectories(tmp_path, FramePreprocessing(every=3))[0][0]
    assert len(every) == 7  # frames 0, 3, ..., 18
    by_fps = read_trajectories(tmp_path, FramePreprocessing(fps=5))[0][0]
    assert len(by_fps) == 5
    cropped = read_trajectories(tmp_path, FramePreprocessing(crop=(4, 2, 24, 20), size=(16, 16), flip=True))[0][0]
    assert cropped.shape == (20, 16, 16, 3)


@pytest.fixture()
def good_videos(tmp_path):
    folder = tmp_path / "videos"
    for i in range(3):
        write_video(folder / f"good_{i}.mp4", moving_square(offset=i))
    return folder


def bad_input(kind: str, folder):
    """Put one bad file of the given kind into ``folder``; return its path."""
    if kind == "corrupt":
        path = folder / "corrupt.mp4"
        path.write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(2000))
    elif kind == "not_a_video":
        path = folder / "notes.pdf"
        path.write_bytes(b"%PDF-1.4")
    elif kind == "text_named_mp4":
        path = folder / "fake.mp4"
        path.write_text("this is text, not a video")
    elif kind == "empty_file":
        path = folder / "empty.mp4"
        path.write_bytes(b"")
    elif kind == "one_frame":
        path = write_video(folder / "single.mp4", moving_square(length=1))
    elif kind == "truncated":
        path = folder / "truncated.mp4"
        write_faststart_mp4(path, moving_square(length=60, size=64))
        with av.open(str(path)) as container:  # cut right after a packet, so that nothing fails to decode
            ends = sorted(p.pos + p.size for p in container.demux(video=0) if p.pos is not None and p.size)
        path.write_bytes(path.read_bytes()[: ends[len(ends) // 2]])
    elif kind == "unreadable_frame":
        path = folder / "frames"
        path.mkdir()
        iio.imwrite(path / "0.png", moving_square()[0])
        (path / "1.png").write_bytes(b"not a png")
    elif kind == "mixed_sizes":
        path = folder / "mixed"
        path.mkdir()
        iio.imwrite(path / "0.png", moving_square(size=32)[0])
        iio.imwrite(path / "1.png", moving_square(size=40)[0])
    elif kind == "blank":
        path = write_video(folder / "black.mp4", np.zeros((6, 32, 32, 3), np.uint8))
    else:
        raise AssertionError(kind)
    return path


BAD_KINDS = ["corrupt", "not_a_video", "text_named_mp4", "empty_file", "one_frame", "truncated",
             "unreadable_frame", "mixed_sizes", "blank"]


@pytest.mark.parametrize("kind", BAD_KINDS)
def test_bad_input_names_the_file(good_videos, kind):
    path = bad_input(kind, good_videos)
    with pytest.raises(VideoError) as error:
        read_trajectories(good_videos)
    assert path.name in str(error.value)
    with pytest.warns(UserWarning, match=path.name):
        frames, _, problems = read_trajectories(good_videos, skip_bad=True)
    assert len(frames) == 3 and len(problems) == 1


def test_truncated_faststart_file_decodes_silently_but_is_caught(tmp_path):
    path = bad_input("truncated", tmp_path)
    with av.open(str(path)) as container:  # the trap: PyAV itself raises nothing and returns fewer frames
        decoded = sum(1 for _ in container.decode(video=0))
        assert 0 < decoded < container.streams.video[0].frames
    with pytest.raises(VideoError, match=r"truncated, decoded \d+ of the 60 frames"):
        read_trajectories(tmp_path)


@pytest.mark.parametrize("kind", ["corrupt", "truncated", "one_frame", "not_a_video"])
def test_cli_exits_non_zero_and_skip_bad_goes_on(good_videos, tmp_path, capsys, kind):
    path = bad_input(kind, good_videos)
    out = tmp_path / "ranker"
    args = ["fit-ranker", str(good_videos), "--out", str(out), "--steps", "3", "--val-fraction", "0"]
    assert main(args) == 2
    assert path.name in capsys.readouterr().err
    assert not out.exists() and not any(p.name.startswith(".ranker") for p in tmp_path.iterdir()), \
        "no half-written ranker directory"
    assert main([*args, "--skip-bad"]) == 0
    err = capsys.readouterr().err
    assert path.name in err and "skipped 1 bad file(s) of 4" in err
    assert Ranker.load(out).spec.shape == (32, 32, 3)


def test_empty_folder_and_single_video(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["fit-ranker", str(tmp_path / "empty"), "--out", str(tmp_path / "r")]) == 2
    assert "no readable videos" in capsys.readouterr().err
    write_video(tmp_path / "one" / "only.mp4", moving_square())
    assert main(["fit-ranker", str(tmp_path / "one"), "--out", str(tmp_path / "r")]) == 2
    assert "only.mp4: only one trajectory" in capsys.readouterr().err


def test_fit_and_eval_from_videos(tmp_path, capsys):
    for i in range(6):
        write_video(tmp_path / "videos" / f"clip_{i}.mp4", moving_square(length=16, offset=i % 3))
    out = tmp_path / "ranker"
    assert main(["fit-ranker", str(tmp_path / "videos"), "--out", str(out), "--steps", "150", "--lr", "1e-3",
                 "--val-fraction", "0.34", "--size", "24"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["val_videos"]) == 2 and (out / "val_curves.png").stat().st_size > 1000
    ranker = Ranker.load(out)
    assert ranker.spec.shape == (24, 24, 3) and ranker.frame_preprocessing["size"] == [24, 24]
    assert main(["eval-ranker", str(out), str(tmp_path / "videos")]) == 0
    summary = json.loads((out / "eval" / "summary.json").read_text())
    assert summary["summary"]["n_videos"] == 6
    assert len(summary["videos"][0]["reward"]) == 16
    assert {"voc_mean", "voc_std", "pearson_t_mean", "increasing_mean"} <= set(summary["summary"])
    assert (out / "eval" / "curves.png").exists()


def test_videos_of_another_size_than_a_native_size_ranker_are_named_with_what_to_do(tmp_path, capsys):
    """A ranker fitted without --size reads frames as they come: eval-ranker and D's expert videos of another
    size are refused per file, naming it and saying what to do (it said "fit-ranker --size" to eval-ranker)."""
    for i in range(4):
        write_video(tmp_path / "videos" / f"clip_{i}.mp4", moving_square(length=12, offset=i % 3))
    out = tmp_path / "ranker"
    assert main(["fit-ranker", str(tmp_path / "videos"), "--out", str(out), "--steps", "5"]) == 0
    write_video(tmp_path / "mixed" / "a.mp4", moving_square(length=12))
    write_video(tmp_path / "mixed" / "b.mp4", moving_square(length=12, size=48))
    err = one_error(capsys, ["eval-ranker", str(out), str(tmp_path / "mixed")])
    assert "b.mp4: frames of shape (48, 48, 3), expected (32, 32, 3)" in err and "--size" in err, err
    assert main(["eval-ranker", str(out), str(tmp_path / "mixed"), "--skip-bad"]) == 0  # a.mp4 alone
    assert json.loads((out / "eval" / "summary.json").read_text())["summary"]["n_videos"] == 1
    with pytest.raises(VideoError, match=r"b\.mp4: frames of shape"):
        read_expert(tmp_path / "mixed", Ranker.load(out))


def test_resume_gives_the_same_ranker_as_an_uninterrupted_run(tmp_path):
    trajs = [moving_square(offset=i).astype(np.uint8) for i in range(3)]
    kwargs = dict(n_steps=12, hidden_sizes=(8,), progress_bar=False, checkpoint_every=5)
    full, _ = fit_ranker(trajs, **kwargs)
    checkpoint = tmp_path / "run.pt"

    class Interrupt(Exception):
        pass

    import sb3_rank2reward.ranker as ranker_module

    original = ranker_module.save_fit_checkpoint
    calls = {"n": 0}

    def save_then_stop(*args, **kw):
        original(*args, **kw)
        calls["n"] += 1
        if calls["n"] == 2:
            raise Interrupt  # killed right after the checkpoint at step 10

    ranker_module.save_fit_checkpoint = save_then_stop
    try:
        with pytest.raises(Interrupt):
            fit_ranker(trajs, checkpoint_path=checkpoint, **kwargs)
    finally:
        ranker_module.save_fit_checkpoint = original
    assert checkpoint.exists()
    resumed, _ = fit_ranker(trajs, checkpoint_path=checkpoint, **kwargs)
    frames = trajs[0]
    np.testing.assert_array_equal(resumed.score(frames).numpy(), full.score(frames).numpy())
    assert not checkpoint.exists(), "the checkpoint is removed once training is complete"
    with pytest.raises(ValueError, match="other settings"):
        fit_ranker(trajs, checkpoint_path=_stale_checkpoint(tmp_path, trajs), **{**kwargs, "n_steps": 13})


def _stale_checkpoint(tmp_path, trajs):
    import sb3_rank2reward.ranker as ranker_module

    path = tmp_path / "stale.pt"
    original = ranker_module.save_fit_checkpoint

    def keep(*args, **kw):
        original(*args, **kw)
        raise KeyboardInterrupt

    ranker_module.save_fit_checkpoint = keep
    try:
        with pytest.raises(KeyboardInterrupt):
            fit_ranker(trajs, n_steps=12, hidden_sizes=(8,), progress_bar=False, checkpoint_every=5,
                       checkpoint_path=path)
    finally:
        ranker_module.save_fit_checkpoint = original
    return path


def test_wrapper_preprocesses_frames_as_training_did(tmp_path):

    raw = [moving_square(length=10, size=48, offset=i) for i in range(3)]
    for i, frames in enumerate(raw):
        folder = tmp_path / "videos" / f"ep{i}"
        folder.mkdir(parents=True)
        for t, frame in enumerate(frames):
            iio.imwrite(folder / f"{t}.png", frame)  # lossless, so the same frame goes in both ways
    out = tmp_path / "ranker"
    assert main(["fit-ranker", str(tmp_path / "videos"), "--out", str(out), "--steps", "20", "--val-fraction", "0",
                 "--crop", "4", "4", "40", "40", "--size", "20", "--flip"]) == 0
    ranker = Ranker.load(out)
    preprocessing = FramePreprocessing.from_json(ranker.frame_preprocessing)
    training_frames = read_trajectories(tmp_path / "videos", preprocessing)[0][1]

    class Camera(gym.Wrapper):
        t = 0

        def step(self, action):
            self.t += 1
            return super().step(action)

        def render(self):
            return raw[1][self.t]

    disc = Discriminator.like(ranker)
    assert disc.frame_preprocessing == ranker.frame_preprocessing
    camera = CameraFrames.for_model(ranker)
    explicit = dict(reward_input_fn=camera, reward_input_space=camera.space(ranker))
    for inputs in (explicit, dict(reward_input_fn="camera")):  # the object, or the wrapper's shortcut for it
        env = Rank2RewardWrapper(Camera(gym.make("Pendulum-v1")), ranker, None, method="ranking_only", **inputs)
        env.reset(seed=0)
        for t in range(1, 4):
            _, reward, _, _, info = env.step(env.action_space.sample())
            np.testing.assert_array_equal(info["r2r_reward_input"], training_frames[t])
            expected = float(np.log(ranker.progress(training_frames[t : t + 1]).clip(1e-5, 1 - 1e-5))[0])
            assert reward == pytest.approx(expected, abs=1e-5)


def test_camera_shortcut_refuses_a_ranker_fitted_on_states(pendulum_ranker):
    with pytest.raises(ValueError, match="fitted on video frames"):
        Rank2RewardWrapper(gym.make("Pendulum-v1"), pendulum_ranker, None, method="ranking_only",
                           reward_input_fn="camera")
