"""Scripted Meta-World experts recorded to videos (small sizes, few episodes)."""

import itertools

import numpy as np
import pytest

pytest.importorskip("metaworld")

from sb3_rank2reward.cli import main
from sb3_rank2reward.envs.metaworld import needs_flip
from sb3_rank2reward.experts.metaworld import record_metaworld_demos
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


def test_reward_during_rl_sees_frames_preprocessed_as_the_rankers_training_frames(tmp_path):
    from sb3_rank2reward import Ranker
    from sb3_rank2reward.experts.metaworld import expert_policy
    from sb3_rank2reward.reward import LearnedReward
    from sb3_rank2reward.training.envs import make_task_env, wrap_reward
    from sb3_rank2reward.video import FramePreprocessing, Recording

    videos, ranker_dir = tmp_path / "videos", tmp_path / "ranker"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "1", "--size", "64", "--test-fraction", "0",
                 "--seed", "7", "--max-steps", "150", "--out", str(videos)]) == 0
    # a preprocessing that is not the identity: crop, then resize
    assert main(["fit-ranker", str(videos / "train"), "--out", str(ranker_dir), "--steps", "3", "--val-fraction", "0",
                 "--crop", "8", "4", "48", "56", "--size", "32"]) == 0
    recording = Recording.load(ranker_dir)
    assert recording == Recording(env="reach-v3", camera="corner2", frame_size=64, horizon=150), "kept with the ranker"
    ranker = Ranker.load(ranker_dir)
    preprocessing = FramePreprocessing.from_json(ranker.frame_preprocessing)
    (recorded,), _, _ = read_trajectories(videos / "train", preprocessing)
    assert recorded.shape[1:] == (32, 32, 3)

    # the environment as `sb3-r2r train` builds it, replaying the recorded episode (same seed, same expert)
    env = wrap_reward(make_task_env("reach-v3", seed=7, render=True, recording=recording, max_episode_steps=151),
                      LearnedReward(ranker, None, method="ranking_only"))
    policy = expert_policy("reach-v3")
    obs, _ = env.reset()
    live = []
    for _ in range(len(recorded) - 1):
        obs, _, _, _, info = env.step(policy.get_action(obs))
        live.append(info["r2r_reward_input"])
    env.close()
    live = np.stack(live)
    # exactly the recorder's frames (before video compression), preprocessed as the ranker's training frames
    (raw,) = record_metaworld_demos("reach-v3", 1, seed=7, size=64, max_steps=150)
    np.testing.assert_array_equal(live, preprocessing.batch(raw["frames"][1:]))
    # and, through the video file, within H.264's loss (about 3.6 levels at 64 px)
    error = np.abs(live.astype(np.float32) - recorded[1:]).mean()
    assert error < 5.0, f"live frames differ from the decoded video by {error:.2f} levels on average"
    upside_down = np.abs(live[:, ::-1, ::-1].astype(np.float32) - recorded[1:]).mean()
    assert upside_down > 4 * error, f"an unflipped camera would differ by {upside_down:.1f}, not only {error:.1f}"


def test_a_fixed_variation_keeps_the_goal_at_every_reset_whatever_the_seed():
    import gc

    from sb3_rank2reward.envs.metaworld import make_metaworld_env

    goals = []
    for seed in (0, 1):
        env = make_metaworld_env("reach-v3", seed=seed, size=32, fixed_variation=5)
        goals += [env.reset(seed=episode)[0][-3:].copy() for episode in range(3)]
        env.close()
    free = make_metaworld_env("reach-v3", seed=0, size=32)
    drawn = [free.reset()[0][-3:].copy() for _ in range(3)]
    free.close()
    del env, free
    gc.collect()
    for goal in goals:
        np.testing.assert_array_equal(goal, goals[0])
    assert not np.allclose(drawn[0], drawn[1]), "without a fixed variation the goal is drawn at every reset"
    assert not any(np.allclose(goals[0], goal) for goal in drawn)


def test_action_noise_varies_the_episodes_of_one_variation_and_is_recorded(tmp_path):
    from sb3_rank2reward.video import Recording

    def hand_paths(noise: float) -> list[np.ndarray]:
        episodes = record_metaworld_demos("reach-v3", 2, seed=1, size=32, max_steps=200, fixed_variation=0,
                                          action_noise=noise)
        assert all(e["success_step"] is not None for e in episodes), "noisy experts still succeed"
        goals = [e["states"][0, -3:] for e in episodes]
        np.testing.assert_allclose(goals[0], goals[1], atol=1e-6)  # one goal: the noise moves the hand only
        return [e["states"][:40, :3] for e in episodes]

    same = hand_paths(0.0)
    np.testing.assert_array_equal(same[0], same[1])  # the scripted expert is deterministic
    noisy = hand_paths(0.5)
    assert np.abs(noisy[0] - noisy[1]).max() > 1e-3, "with action noise the episodes differ"
    with pytest.raises(ValueError, match="action_noise"):
        record_metaworld_demos("reach-v3", 1, action_noise=-0.1)
    videos = tmp_path / "videos"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "1", "--size", "32", "--test-fraction", "0",
                 "--fixed-variation", "0", "--action-noise", "0.5", "--out", str(videos)]) == 0
    assert Recording.load(videos) == Recording(env="reach-v3", camera="corner2", frame_size=32, fixed_variation=0,
                                               expert_action_noise=0.5, horizon=150)
    assert main(["record-demos", "--env", "pendulum", "--action-noise", "0.1", "--out", str(tmp_path / "p")]) == 2
    assert main(["record-demos", "--env", "reach-v3", "--action-noise", "nan", "--out", str(tmp_path / "q")]) == 2


def test_fingertip_expert_brings_the_fingertips_to_the_goal_where_the_stock_expert_stops_short(tmp_path):
    import gc

    from sb3_rank2reward.envs.metaworld import make_metaworld_env
    from sb3_rank2reward.experts.metaworld import aimed_expert
    from sb3_rank2reward.video import Recording

    def final_distances(aim: str) -> list[float]:
        env = make_metaworld_env("reach-v3", seed=0, size=32, max_episode_steps=101)
        expert, ends = aimed_expert("reach-v3", env, aim), []
        for _ in range(2):
            obs, _ = env.reset()
            for _ in range(100):
                obs, _, _, _, info = env.step(expert.get_action(obs))
            ends.append(info["obj_to_target"])  # what success measures: fingertips (tcp_center) to goal
        env.close()
        return ends

    # Meta-World's own expert puts its wrist on the goal: the fingertips stop up to 4.5 cm away (less where the
    # workspace's bounds stop the wrist short of a high goal), success needing < 5
    wrist, fingertips = final_distances("wrist"), final_distances("fingertips")
    assert max(wrist) > 0.04 and all(end < 0.05 for end in wrist)
    assert all(end < min(0.01, other) for end, other in zip(fingertips, wrist, strict=True))
    gc.collect()
    with pytest.raises(ValueError, match="reach tasks only"):
        aimed_expert("button-press-v3", None, "fingertips")  # type: ignore[arg-type]  # refused before the env
    with pytest.raises(ValueError, match="unknown expert aim"):
        aimed_expert("reach-v3", None, "elbow")  # type: ignore[arg-type]
    videos = tmp_path / "videos"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "1", "--size", "32", "--test-fraction", "0",
                 "--expert-aim", "fingertips", "--horizon", "0", "--out", str(videos)]) == 0
    recording = Recording.load(videos)
    assert recording == Recording(env="reach-v3", camera="corner2", frame_size=32, expert_aim="fingertips")
    assert main(["record-demos", "--env", "button-press-v3", "--expert-aim", "fingertips",
                 "--out", str(tmp_path / "b")]) == 2
    assert not (tmp_path / "b").exists(), "refused before anything is written"


def test_train_starts_from_the_fixed_variation_the_videos_were_recorded_with(tmp_path):
    import gc

    from sb3_rank2reward.training.config import TrainConfig
    from sb3_rank2reward.training.envs import make_task_env
    from sb3_rank2reward.training.run import _recording
    from sb3_rank2reward.video import Recording

    videos = tmp_path / "videos"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "1", "--size", "32", "--test-fraction", "0",
                 "--fixed-variation", "3", "--max-steps", "150", "--save-states", "--out", str(videos)]) == 0
    assert Recording.load(videos) == Recording(env="reach-v3", camera="corner2", frame_size=32, fixed_variation=3,
                                               horizon=150)
    (states_file,) = (videos / "train").glob("*.states.npy")
    recorded_goal = np.load(states_file)[0, -3:]
    # `train` takes the variation from the ranker's recording (fit-ranker copies recording.json): here, the videos'
    recording = _recording(TrainConfig(env="reach-v3", out=str(tmp_path / "run"), ranker=str(videos)))
    assert recording.fixed_variation == 3
    env = make_task_env("reach-v3", seed=42, recording=recording, max_episode_steps=150)
    for episode in range(2):
        np.testing.assert_allclose(env.reset(seed=episode)[0][-3:], recorded_goal, atol=1e-6)
    env.close()
    del env
    gc.collect()
    assert _recording(TrainConfig(env="reach-v3", out=str(tmp_path / "run"), ranker=str(videos),
                                  fixed_variation=8)).fixed_variation == 8, "the command line overrides"
    assert main(["record-demos", "--env", "pendulum", "--fixed-variation", "1", "--out", str(tmp_path / "p")]) == 2


def test_episodes_recorded_to_the_full_horizon(tmp_path):
    """--steps-after-success as large as --max-steps: every episode runs to the RL horizon (D's expert frames)."""
    videos = tmp_path / "videos"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "2", "--size", "32", "--test-fraction", "0",
                 "--max-steps", "60", "--steps-after-success", "60", "--horizon", "0", "--out", str(videos)]) == 0
    frames, _, _ = read_trajectories(videos / "train")
    lengths = [len(t) for t in frames]
    assert lengths == [61, 61], "the first frame and one per step, up to --max-steps"
    assert not (videos / "horizon").exists(), "--horizon 0: no videos for D beside them"
    with pytest.raises(ValueError, match="steps_after_success"):
        record_metaworld_demos("reach-v3", 1, steps_after_success=-1)
    assert main(["record-demos", "--env", "pendulum", "--steps-after-success", "5", "--out", str(tmp_path / "p")]) == 2


def test_ranker_frames_do_not_depend_on_the_horizon():
    """The episode run on to the horizon begins with the ranker's video, frame for frame, even with action noise."""
    kwargs = dict(seed=5, size=32, max_steps=150, action_noise=0.3)
    (short,) = record_metaworld_demos("reach-v3", 1, **kwargs)
    (long,) = record_metaworld_demos("reach-v3", 1, horizon=130, **kwargs)
    end = short["ranker_frames"]
    assert end == len(short["frames"]) == short["success_step"] + 11 and long["ranker_frames"] == end
    assert len(long["frames"]) == 131, "the first frame and one per step, to the horizon"
    np.testing.assert_array_equal(long["frames"][:end], short["frames"])
    np.testing.assert_array_equal(long["states"][:end], short["states"])
    assert np.abs(np.diff(long["states"][end - 1 :, :3], axis=0)).max() > 0, "the expert goes on acting"
    with pytest.raises(ValueError, match="horizon"):
        record_metaworld_demos("reach-v3", 1, horizon=-1)


def test_record_demos_writes_the_discriminators_videos_and_train_takes_them(tmp_path):
    from sb3_rank2reward.data import discriminator_expert_path
    from sb3_rank2reward.video import Recording

    videos, ranker = tmp_path / "videos", tmp_path / "ranker"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "3", "--size", "32", "--test-fraction", "0.34",
                 "--horizon", "90", "--save-states", "--out", str(videos)]) == 0
    assert Recording.load(videos).horizon == 90
    for split, count in (("train", 2), ("test", 1)):
        short, _, _ = read_trajectories(videos / split)
        long, _, _ = read_trajectories(videos / "horizon" / split)
        assert len(short) == len(long) == count
        assert all(len(lo) == max(91, len(sh)) for sh, lo in zip(short, long, strict=True))
        states = sorted((videos / "horizon" / split).glob("*.states.npy"))
        assert [len(np.load(f)) for f in states] == [len(lo) for lo in long]
    assert main(["fit-ranker", str(videos / "train"), "--out", str(ranker), "--steps", "2", "--batch-size", "4",
                 "--val-fraction", "0"]) == 0
    path, expected = discriminator_expert_path(ranker)
    assert (path.resolve(), expected) == ((videos / "horizon" / "train").resolve(), 2), "train's default for D"
    assert discriminator_expert_path(ranker, str(videos / "train"))[0] == videos / "train", "--expert overrides"
    assert main(["record-demos", "--env", "pendulum", "--horizon", "50", "--out", str(tmp_path / "p")]) == 2


def test_record_demos_writes_episodes_as_they_come_and_nothing_if_stopped(tmp_path, monkeypatch, capsys):
    """One episode in memory at a time; a recording that fails midway leaves the output folder as it was."""
    import weakref

    import sb3_rank2reward.experts.metaworld as recorder

    alive: list[weakref.ref] = []

    def episodes(task, n_episodes, **kwargs):
        for i in range(n_episodes):
            assert all(ref() is None for ref in alive[:-1]), "episodes already written are not kept"
            frames = np.full((12, 16, 16, 3), 10 * i, np.uint8)
            alive.append(weakref.ref(frames))
            yield {"frames": frames, "states": np.zeros((12, 39), np.float32), "success_step": 5, "ranker_frames": 8}
        raise ValueError(f"{task}: only {n_episodes} of {n_episodes + 1} expert episodes succeeded")

    monkeypatch.setattr(recorder, "iter_metaworld_demos", episodes)
    out = tmp_path / "videos"
    (out / "train").mkdir(parents=True)
    (out / "train" / "mine.mp4").write_bytes(b"kept")
    args = ["record-demos", "--env", "reach-v3", "--episodes", "4", "--test-fraction", "0.25", "--out", str(out)]
    assert main(args) == 2, "one error line, no traceback"
    assert "error: reach-v3: only 4 of 5 expert episodes succeeded" in capsys.readouterr().err
    assert len(alive) == 4
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["mine.mp4", "train", "videos"], "nothing else, no partial"

    def complete(task, n_episodes, **kwargs):
        yield from itertools.islice(episodes(task, n_episodes + 1), n_episodes)

    monkeypatch.setattr(recorder, "iter_metaworld_demos", complete)
    assert main(args) == 0
    written = sorted(str(p.relative_to(out)) for p in out.rglob("*.mp4"))
    assert written == ["horizon/test/reach-v3_0003.mp4", *[f"horizon/train/reach-v3_000{i}.mp4" for i in range(3)],
                       "test/reach-v3_0003.mp4", "train/mine.mp4", *[f"train/reach-v3_000{i}.mp4" for i in range(3)]]
    lengths = [len(t) for t in read_trajectories(out / "test")[0] + read_trajectories(out / "horizon" / "test")[0]]
    assert lengths == [8, 12], "the ranker's video ends at ranker_frames, the horizon's runs the whole episode"
    assert not list(tmp_path.glob(".*partial"))
    assert main(args) == 2, "a second recording into the same folder would mix the two"
    assert "holds a recording already" in capsys.readouterr().err
    (out / "recording.json").unlink()
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    assert main(args) == 2
    assert "exists already (8 of the recording's files do)" in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before, "no file was replaced"


def test_an_expert_that_cannot_succeed_in_time_is_one_error_line(tmp_path, capsys):
    out = tmp_path / "videos"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "1", "--size", "16", "--max-steps", "3",
                 "--out", str(out)]) == 2
    assert "only 0 of 1 expert episodes succeeded within 3 steps (3 tried); allow more steps" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_an_unknown_camera_is_refused_with_the_task_s_cameras(tmp_path, capsys):
    from sb3_rank2reward.envs.metaworld import make_metaworld_env

    with pytest.raises(ValueError, match=r"reach-v3 has no camera 'nosuchcam'; its cameras: .*corner2"):
        make_metaworld_env("reach-v3", camera="nosuchcam", size=16)
    out = tmp_path / "videos"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "1", "--camera", "nosuchcam", "--size", "16",
                 "--out", str(out)]) == 2
    assert "no camera 'nosuchcam'" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".*")), "nothing is left behind"


def test_expert_goal_frames_are_the_last_frames_of_the_expert_s_videos():
    """The goal image of an episode: the last frame of the video record-demos makes of the same task variation."""
    import gc
    import warnings

    import gymnasium as gym

    from sb3_rank2reward.envs.metaworld import make_metaworld_env
    from sb3_rank2reward.experts.metaworld import ExpertGoalFrames

    last_frames = {}
    # the ranker's videos (10 steps after success), D's videos to the horizon, videos of the fingertip expert
    for horizon, aim in ((0, "wrist"), (120, "wrist"), (120, "fingertips")):
        (episode,) = record_metaworld_demos("reach-v3", 1, seed=4, size=32, max_steps=150, horizon=horizon, aim=aim)
        last_frames[horizon, aim] = episode["frames"][-1]
        env = make_metaworld_env("reach-v3", seed=4, size=32, max_episode_steps=150)
        goals = ExpertGoalFrames("reach-v3", size=32, max_steps=150, horizon=horizon, aim=aim)
        obs, _ = env.reset()
        np.testing.assert_allclose(obs, episode["states"][0], atol=1e-6)
        goal = goals(env)
        assert goals.last_success_step == episode["success_step"]
        np.testing.assert_array_equal(goal, episode["frames"][-1])
        env.reset()
        assert not np.array_equal(goals(env), goal), "the next episode's variation has a goal of its own"
        goals.close()
        env.close()
        del env, goals
        gc.collect()
    assert not np.array_equal(last_frames[120, "wrist"], last_frames[120, "fingertips"]), "the arm ends lower"
    # an expert that fails from a variation: its frame at max_steps is the goal, warned about once and counted
    env = make_metaworld_env("reach-v3", seed=4, size=16, max_episode_steps=150)
    goals = ExpertGoalFrames("reach-v3", size=16, max_steps=20)
    goals.policy = type("Idle", (), {"get_action": staticmethod(lambda obs: np.zeros(4))})()
    warned = []
    for _ in range(2):
        env.reset()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert goals(env).shape == (16, 16, 3)
        warned.append(sum("did not succeed within 20 steps" in str(w.message) for w in caught))
    assert goals.failures == 2 and goals.last_success_step is None
    assert warned == [1, 0], "warned the first time only"
    with pytest.raises(ValueError, match="not a Meta-World env"):
        goals(gym.make("Pendulum-v1"))
    goals.close()
    env.close()
    del env, goals
    gc.collect()


@pytest.mark.parametrize("disc_input", ["trunk", "frames"])
def test_train_gives_a_goal_conditioned_reward_each_episode_s_goal_image(tmp_path, capsys, disc_input):
    """With the default ``--disc-input trunk``, ranker and D read the trunk features of frame and goal image."""
    import gc

    from sb3_rank2reward.experts.metaworld import ExpertGoalFrames
    from sb3_rank2reward.training.config import TrainConfig
    from sb3_rank2reward.training.run import TrainingRun
    from tests.test_freshness import assert_fresh

    gc.collect()  # the rendering envs a test before this one left behind, before this one renders
    videos, ranker = tmp_path / "videos", tmp_path / "ranker"
    aim = "fingertips" if disc_input == "frames" else "wrist"  # train's goal images come from the videos' expert
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "3", "--size", "32", "--test-fraction", "0",
                 "--horizon", "150", "--expert-aim", aim, "--out", str(videos)]) == 0
    assert main(["fit-ranker", str(videos / "train"), "--out", str(ranker), "--steps", "2", "--batch-size", "4",
                 "--val-fraction", "0", "--goal", "last-frame"]) == 0
    config = TrainConfig(env="reach-v3", ranker=str(ranker), out=str(tmp_path / "run"), steps=320, learning_starts=50,
                         batch_size=16, eval_freq=10_000, eval_episodes=1, disc_train_freq=100,
                         disc_learning_starts=100, disc_batch_size=16, disc_gradient_steps=1,
                         disc_input=disc_input)
    run = TrainingRun(config)
    try:
        trunk = run.ranker.input_encoder
        assert (trunk is not None) == (disc_input == "trunk") and run.reward.disc.spec.goal
        run.train()
        said = ("it reads the ranker's trunk features of the frame and of its goal image" if trunk is not None else
                "its own CNN reads the frames and their goal images")
        assert said in capsys.readouterr().out
        callback, model = run.disc_callback, run.model
        assert callback is not None and callback.n_updates >= 2
        stored = callback.reward_inputs.slots(slice(0, 320))[:, 0]  # each frame (or its features) and its goal's
        assert stored.shape[1:] == ((2, 32, 32, 3) if trunk is None else (2, *run.ranker.spec.shape))
        episode_goals = [stored[0, 1], stored[150, 1], stored[300, 1]]
        for start, goal in zip((0, 150, 300), episode_goals, strict=True):
            assert (stored[start : start + 150, 1] == goal).all(), "one goal for the whole episode"
        assert not np.array_equal(episode_goals[0], episode_goals[1]), "each episode its own variation's goal"
        # the goal is the last frame of D's expert videos (run to the horizon) of the episode's variation
        eval_env = run.eval_env
        assert eval_env.goal_fn is not None and eval_env.goal_fn.frames.horizon == 150
        eval_env.reset(seed=3)
        expected = ExpertGoalFrames("reach-v3", size=32, max_steps=200, horizon=150, aim=aim)
        goal_frame = expected(eval_env)
        np.testing.assert_array_equal(eval_env.goal, goal_frame if trunk is None else trunk(goal_frame[None])[0])
        expected.close()
        assert_fresh(model, callback)
    finally:
        run.close()
        del run
        gc.collect()
    if disc_input == "frames":
        return
    # a goal-conditioned ranker on a task without a built-in goal image: one error line
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(ranker), "--out", str(tmp_path / "p"),
                 "--steps", "10"]) == 2
    assert "goal image" in capsys.readouterr().err
