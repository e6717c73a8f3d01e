"""``sb3-r2r train``: every method and learner, evaluation, checkpoints and resumption (Pendulum, tiny budgets)."""

import csv
import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

from sb3_rank2reward import Discriminator, Rank2RewardWrapper, Ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.discriminator import ExpertSampler
from sb3_rank2reward.experts import collect_pendulum_demos
from sb3_rank2reward.reward import METHODS
from sb3_rank2reward.training import TrainConfig
from sb3_rank2reward.training.policy_eval import SuccessEvalCallback
from sb3_rank2reward.training.run import TrainingRun

TINY = ["--steps", "240", "--learning-starts", "60", "--eval-freq", "120", "--eval-episodes", "1",
        "--max-episode-steps", "40", "--disc-train-freq", "60", "--disc-gradient-steps", "2",
        "--checkpoint-freq", "120", "--batch-size", "32", "--disc-batch-size", "32", "--net-arch", "32", "32",
        "--verbose", "0"]


@pytest.fixture(scope="module")
def state_ranker(tmp_path_factory):
    """A ranker fitted with the CLI on Pendulum expert states stored as .npz (so the reward reads observations)."""
    folder = tmp_path_factory.mktemp("pendulum")
    demos = collect_pendulum_demos(4, seed=1000)
    np.savez(folder / "demos.npz", **{f"t{i}": s for i, s in enumerate(demos["states"])})
    ranker = folder / "ranker"
    assert main(["fit-ranker", str(folder / "demos.npz"), "--out", str(ranker), "--steps", "50",
                 "--val-fraction", "0"]) == 0
    return ranker


def pendulum_video_ranker(folder):
    """Two recorded Pendulum videos (24x24) in ``folder/videos`` and a ranker fitted on them in ``folder/ranker``."""
    videos, ranker = folder / "videos", folder / "ranker"
    assert main(["record-demos", "--env", "pendulum", "--episodes", "2", "--size", "24", "--test-fraction", "0",
                 "--out", str(videos)]) == 0
    assert main(["fit-ranker", str(videos / "train"), "--out", str(ranker), "--steps", "2", "--batch-size", "8",
                 "--val-fraction", "0"]) == 0
    return videos, ranker


def read_rows(run_dir):
    with (run_dir / "eval.csv").open() as file:
        return list(csv.DictReader(file))


@pytest.mark.parametrize("method", METHODS)
def test_train_every_method_writes_a_complete_run(state_ranker, tmp_path, method):
    out = tmp_path / "run"
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--method", method,
                 "--out", str(out), *TINY]) == 0
    rows = read_rows(out)
    assert [int(float(r["timesteps"])) for r in rows] == [120, 240]
    assert all(np.isnan(float(r["success_final"])) for r in rows), "Pendulum reports no success"
    assert all(float(r["true_return"]) < 0 for r in rows), "Pendulum's own reward is negative"
    for name in ("config.json", "learning_curve.png", "result.json", "final/model.zip", "checkpoint/model.zip"):
        assert (out / name).is_file(), name
    assert any((out / "tb").rglob("events.out.tfevents.*")), "TensorBoard logs"
    if method in ("rank2reward", "gail", "airl", "vice"):
        callback = json.loads((out / "checkpoint" / "callback" / "callback.json").read_text())
        assert callback["n_updates"] == 4, "D is updated every 60 steps"
        assert Discriminator.load(out / "final" / "disc").spec == Ranker.load(state_ranker).spec
    if method == "env":
        learned = [float(r["learned_return"]) for r in rows]
        assert learned == [float(r["true_return"]) for r in rows], "the oracle trains on the env's reward"


@pytest.mark.parametrize("method", ["rank2reward", "ranking_only", "gail"])
def test_the_expert_s_ranking_return_is_the_reference_beside_the_policy_s(state_ranker, tmp_path, capsys, method):
    out = tmp_path / "run"
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--method", method,
                 "--out", str(out), *TINY, "--verbose", "1"]) == 0
    reference = json.loads((out / "result.json").read_text())["expert_ranking_return"]
    printed = capsys.readouterr().out
    if method == "gail":  # no ranking term: no reference
        assert reference is None and "the expert's" not in printed
        return
    # computed here from the ranker and the expert states it was fitted on, a step's reward being its next state's
    ranker = Ranker.load(state_ranker)
    with np.load(state_ranker.parent / "demos.npz") as demos:
        expert = [demos[f"t{i}"] for i in range(len(demos.files))]
    # the demos run 200 steps, the episodes 40: the expert's return is that of its first 40 steps, as an episode's
    by_hand = [float(torch.nn.functional.logsigmoid(ranker.score(e[1:41].astype(np.float32))).sum()) for e in expert]
    assert reference["trajectories"] == 4 and reference["median_steps"] == len(expert[0]) - 1 == 200
    assert reference["episode_steps"] == 40
    assert reference["mean"] == pytest.approx(np.mean(by_hand), rel=1e-5)
    assert reference["std"] == pytest.approx(np.std(by_hand), rel=1e-4)
    assert (f"expert reference: ranking return {reference['mean']:.1f} ± {reference['std']:.1f} over 4 expert "
            "trajectories of 200 steps (median), cut to the episodes' 40") in printed
    assert printed.count(f"(the expert's {reference['mean']:.1f})") == 2, "each evaluation line shows it"


def test_ranking_only_with_an_expert_it_cannot_score_runs_on_without_the_reference(state_ranker, tmp_path, capsys):
    wrong = tmp_path / "wrong.npz"  # 4 numbers per state where the ranker takes Pendulum's 3: no D checks it
    np.savez(wrong, t0=np.zeros((10, 4), np.float32))
    out = tmp_path / "run"
    with pytest.warns(UserWarning, match=f"no expert reference for the ranking return: {wrong}: "):
        assert main(["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--method", "ranking_only",
                     "--expert", str(wrong), "--out", str(out), *TINY]) == 0
    assert json.loads((out / "result.json").read_text())["expert_ranking_return"] is None


def test_an_expert_trajectory_of_one_frame_has_no_step_and_no_return(state_ranker):
    from sb3_rank2reward.reward import LearnedReward
    from sb3_rank2reward.training.policy_eval import expert_ranking_returns

    reward = LearnedReward(Ranker.load(state_ranker), None, method="ranking_only")
    returns = expert_ranking_returns(reward, [np.zeros((1, 3), np.float32), np.zeros((5, 3), np.float32)])
    assert returns.shape == (1,) and returns[0] == pytest.approx(4 * reward.ranking_term(np.zeros((1, 3),
                                                                                         np.float32))[0])


def test_the_learning_curve_shows_the_ranking_return_beside_the_expert_s_only_with_a_reference():
    import io

    from PIL import Image

    from sb3_rank2reward.training.policy_eval import plot_learning_curve

    rows = [{"timesteps": float(s), "success_final": 0.0, "success_any": 0.5, "true_return": 10.0,
             "ranking_return": -50.0 + s / 100} for s in (100, 200)]
    widths = [Image.open(io.BytesIO(plot_learning_curve(rows, expert_ranking_return=ref))).size[0]
              for ref in (None, -60.0)]
    assert widths == [900, 1350], "a third panel, as wide as each of the others"


@pytest.mark.parametrize("algo", ["td3", "tqc", "ppo"])
def test_train_other_learners(state_ranker, tmp_path, algo):
    pytest.importorskip("sb3_contrib")
    out = tmp_path / "run"
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--algo", algo,
                 "--out", str(out), *TINY]) == 0
    assert read_rows(out)[-1]["timesteps"] == "240.0"
    callback = json.loads((out / "checkpoint" / "callback" / "callback.json").read_text())
    assert callback["n_updates"] >= 1


def test_ppo_on_discrete_actions_is_evaluated(tmp_path):
    out = tmp_path / "run"  # FrozenLake's step indexes a table with its action: a 0-d array fails there
    assert main(["train", "--env", "FrozenLake-v1", "--method", "env", "--algo", "ppo", "--steps", "64",
                 "--eval-freq", "64", "--eval-episodes", "2", "--out", str(out), "--verbose", "0"]) == 0
    assert [r["timesteps"] for r in read_rows(out)] == ["64.0"]


def test_learned_return_is_that_of_the_current_discriminator(state_ranker, tmp_path):
    config = TrainConfig(env="Pendulum-v1", ranker=str(state_ranker), out=str(tmp_path / "run"), steps=120,
                         learning_starts=60, eval_freq=120, eval_episodes=1, max_episode_steps=30,
                         disc_train_freq=60, disc_gradient_steps=5, batch_size=32, disc_batch_size=32,
                         net_arch=[32, 32])
    run = TrainingRun(config)
    try:
        run.train()
        trained, evaluated = run.reward.disc, run.eval_env.reward_fn.disc
        assert trained is evaluated, "the eval env computes its reward with the D being trained, not a copy"
        assert run.model.get_env().envs[0].get_wrapper_attr("reward_fn").disc is trained
    finally:
        run.close()


def test_interrupted_run_resumes_from_its_checkpoint(state_ranker, tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(out), *TINY]
    args[args.index("--steps") + 1] = "360"
    real_evaluate = SuccessEvalCallback.evaluate

    def interrupt_late(self):
        if self.num_timesteps >= 360 - 120:
            raise KeyboardInterrupt  # the process dies after the checkpoint at 120 steps, before the one at 240
        return real_evaluate(self)

    monkeypatch.setattr(SuccessEvalCallback, "evaluate", interrupt_late)
    assert main(args) == 130, "Ctrl-C ends the command with the shell's exit code, not a traceback"
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["sb3-r2r train: interrupted: the same command with --resume continues from the last checkpoint "
                   "(every --checkpoint-freq steps)"], err
    monkeypatch.setattr(SuccessEvalCallback, "evaluate", real_evaluate)
    assert [int(float(r["timesteps"])) for r in read_rows(out)] == [120]
    before = json.loads((out / "checkpoint" / "callback" / "callback.json").read_text())
    assert before["n_updates"] == 2
    assert main(args) == 2, "an existing run is never overwritten without --resume"
    assert main([*args, "--resume", "--method", "gail"]) == 2, "resuming with another method is refused"
    assert main([*args, "--resume"]) == 0
    rows = read_rows(out)
    assert [int(float(r["timesteps"])) for r in rows] == [120, 240, 360], "steps after the checkpoint are redone"
    after = json.loads((out / "checkpoint" / "callback" / "callback.json").read_text())
    assert after["n_updates"] == 6, "the discriminator's update count continues from the checkpoint"
    result = json.loads((out / "result.json").read_text())
    assert result["final"]["timesteps"] == 360
    longer = [*args, "--resume"]
    longer[longer.index("--steps") + 1] = "480"
    assert main(longer) == 0, "a finished run goes on to a larger budget from its last checkpoint"
    assert [int(float(r["timesteps"])) for r in read_rows(out)] == [120, 240, 360, 480]
    assert json.loads((out / "result.json").read_text())["final"]["timesteps"] == 480
    resumed = json.loads((out / "checkpoint" / "callback" / "callback.json").read_text())
    assert resumed["n_updates"] == 8, "the discriminator's update count goes on from the finished run's"


def test_resuming_with_another_ranker_in_the_same_folder_is_refused(state_ranker, tmp_path, capsys):
    """A ranker refitted into the folder a run was started with (a new machine, new videos) would change the
    reward under a buffer that holds the old one's: the run keeps the ranker's digest and refuses it."""
    import shutil

    from sb3_rank2reward.serialization import model_dir_sha256

    ranker, out = tmp_path / "ranker", tmp_path / "run"
    shutil.copytree(state_ranker, ranker)
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(ranker), "--out", str(out), *TINY, "--resume"]
    assert main(args) == 0
    digest = model_dir_sha256(ranker)
    assert json.loads((out / "result.json").read_text())["ranker_sha256"] == digest
    assert json.loads((out / "checkpoint" / "ranker.json").read_text()) == {"sha256": digest}
    weights = ranker / "weights.pt"
    original = weights.read_bytes()
    state = torch.load(weights, weights_only=True)
    torch.save({k: v + 0.01 if v.is_floating_point() else v for k, v in state.items()}, weights)
    saved = (out / "checkpoint" / "model.zip").read_bytes()
    longer = [*args]
    longer[longer.index("--steps") + 1] = "360"
    assert main(longer) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{ranker}: not the ranker {out / 'checkpoint'} was trained with" in err[0], err
    assert "start the run anew in another --out" in err[0]
    assert (out / "checkpoint" / "model.zip").read_bytes() == saved, "the refused resumption changes nothing"
    assert [int(float(r["timesteps"])) for r in read_rows(out)] == [120, 240]
    weights.write_bytes(original)
    assert main(longer) == 0, "the run's own ranker, put back, resumes it"
    assert [int(float(r["timesteps"])) for r in read_rows(out)] == [120, 240, 360]


def test_a_checkpoint_without_a_ranker_digest_still_resumes(state_ranker, tmp_path):
    """Checkpoints written before the digest was kept (runs in progress when the package was updated)."""
    out = tmp_path / "run"
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(out), *TINY, "--resume"]
    assert main(args) == 0
    (out / "checkpoint" / "ranker.json").unlink()
    args[args.index("--steps") + 1] = "360"
    assert main(args) == 0
    assert (out / "checkpoint" / "ranker.json").is_file(), "the next checkpoint keeps the digest"


def test_a_run_resumed_at_its_last_step_writes_its_final_files(state_ranker, tmp_path):
    out = tmp_path / "run"
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(out), *TINY, "--resume"]
    assert main(args) == 0
    finished = json.loads((out / "result.json").read_text())
    assert main(args) == 0, "resuming a finished run with its own budget has nothing to train and still succeeds"
    assert [int(float(r["timesteps"])) for r in read_rows(out)] == [120, 240], "no evaluation is repeated"
    # a run stopped after its last checkpoint, before the final model and the result were written
    (out / "result.json").unlink()
    for file in (out / "final").rglob("*"):
        file.unlink() if file.is_file() else None
    assert main(args) == 0
    again = json.loads((out / "result.json").read_text())
    assert again["final"] == finished["final"] and (out / "final" / "model.zip").is_file()
    final, saved = (Discriminator.load(out / folder / "disc").state_dict() for folder in ("final", "checkpoint"))
    assert all(torch.equal(final[key], saved[key]) for key in saved), "the final D is the trained one"


def test_a_damaged_checkpoint_file_is_named_when_resuming(state_ranker, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), *TINY, "--resume"]
    assert main([*args, "--out", str(run)]) == 0
    longer = [*args]
    longer[longer.index("--steps") + 1] = "360"
    damage = {"model.zip": b"", "replay_buffer.pkl": b"", "callback/callback.json": b"",
              "callback/disc_optimizer.pt": b"junk", "callback/callback_arrays.npz": None}
    for name, data in damage.items():
        copy = tmp_path / name.replace("/", "_")
        shutil.copytree(run, copy)
        file = copy / "checkpoint" / name
        file.write_bytes(file.read_bytes()[:100] if data is None else data)  # None: truncated
        assert main([*longer, "--out", str(copy)]) == 2, name
        err = capsys.readouterr().err
        assert f"{file} cannot be read" in err and "the checkpoint is damaged" in err, err
        assert "Traceback" not in err


@pytest.mark.parametrize("disc_options", [{}, {"disc_grad_penalty": 10.0, "disc_mixup": True},
                                          {"disc_pu_prior": 0.25, "disc_grad_penalty": 1.0}])
def test_resumed_buffer_holds_the_current_reward(state_ranker, tmp_path, disc_options):
    base = dict(env="Pendulum-v1", ranker=str(state_ranker), out=str(tmp_path / "run"), learning_starts=60,
                eval_freq=1000, eval_episodes=1, max_episode_steps=40, disc_train_freq=60, disc_gradient_steps=3,
                checkpoint_freq=100, batch_size=32, disc_batch_size=32, net_arch=[32, 32], **disc_options)
    first = TrainingRun(TrainConfig(steps=150, **base))
    first.train()
    first.close()
    run = TrainingRun(TrainConfig(steps=200, **base), resume=True)
    try:
        assert run.model.num_timesteps == 150
        run.train()
        trainer = run.disc_callback.trainer
        assert trainer is not None and trainer.grad_penalty == disc_options.get("disc_grad_penalty", 0.0)
        assert trainer.pu_prior == disc_options.get("disc_pu_prior", 0.0)
        buffer = run.model.replay_buffer
        expected = run.reward(buffer.next_observations[: buffer.pos].reshape(-1, 3)).reward
        # the last transition of a rollout is scored by the wrapper with the D of that step
        np.testing.assert_allclose(buffer.rewards[: buffer.pos - 1, 0], expected[:-1], atol=1e-5)
    finally:
        run.close()


def test_vice_positives_are_final_frames():
    trajs = [np.arange(10, dtype=np.float32)[:, None] + 100 * i for i in range(3)]
    sampler = ExpertSampler(trajs, _spec(), final_frames=2)
    values = sampler.positives(500, np.random.default_rng(0))[:, 0]
    assert set(np.unique(values)) == {8, 9, 108, 109, 208, 209}


def _spec():
    from sb3_rank2reward.spaces import InputSpec

    return InputSpec(shape=(1,), kind="vector")


def test_config_errors_name_the_problem(tmp_path, capsys):
    assert main(["train", "--env", "Pendulum-v1", "--out", str(tmp_path / "r")]) == 2
    assert "needs --ranker" in capsys.readouterr().err
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(tmp_path / "nothing"),
                 "--out", str(tmp_path / "r2")]) == 2
    assert "nothing" in capsys.readouterr().err


def test_video_ranker_on_a_gymnasium_env_reads_resized_camera_frames_and_refuses_other_sizes(tmp_path, capsys):
    pytest.importorskip("pygame")
    from sb3_rank2reward.video import FramePreprocessing

    _, ranker = pendulum_video_ranker(tmp_path)
    # frames, not the trunk's features, are the reward input with disc_input="frames" (tests/test_trunk.py: trunk)
    config = TrainConfig(env="Pendulum-v1", ranker=str(ranker), out=str(tmp_path / "run"), steps=1,
                         disc_input="frames")
    run = TrainingRun(config)
    try:
        env = run.env.envs[0]
        env.reset(seed=0)
        _, _, _, _, info = env.step(env.action_space.sample())
        raw = env.unwrapped.render()  # the inner env's own frame, before the recorder's resize
        np.testing.assert_array_equal(info["r2r_reward_input"], FramePreprocessing(size=(24, 24))(raw))
        assert info["r2r_reward_input"].shape == (24, 24, 3)
    finally:
        run.close()

    # frames of another size than the ranker's: refused before the run writes anything, naming both sizes
    out = tmp_path / "run32"
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(ranker), "--frame-size", "32", "--steps", "1",
                 "--out", str(out)]) == 2
    assert "renders 32x32 frames, but the model takes 24x24" in capsys.readouterr().err
    assert not out.exists()
    # a ranker fitted on videos of unknown recording: the env's own frames (500x500) are refused before writing too
    (ranker / "recording.json").unlink()
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(ranker), "--steps", "1", "--out", str(out)]) == 2
    assert "renders 500x500 frames, but the model takes 24x24" in capsys.readouterr().err
    assert not out.exists()
    # and by the wrapper at the first frame, where the size is only known then (Pendulum renders 500x500)
    model = Ranker.load(ranker)
    env = Rank2RewardWrapper(gym.make("Pendulum-v1", render_mode="rgb_array"), model, method="ranking_only",
                             reward_input_fn="camera")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="renders 500x500 frames, but the model takes 24x24"):
        env.step(env.action_space.sample())
    env.close()


def test_a_run_started_before_a_setting_existed_resumes_with_its_default(state_ranker, tmp_path):
    out = tmp_path / "run"
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(out), *TINY]
    args[args.index("--steps") + 1] = "120"
    assert main(args) == 0
    config = json.loads((out / "config.json").read_text())
    del config["disc_policy_window"]  # as written by a version without the setting
    (out / "config.json").write_text(json.dumps(config))
    args[args.index("--steps") + 1] = "240"
    assert main([*args, "--resume"]) == 0
    assert main([*args, "--resume", "--disc-policy-window", "64"]) == 2, "a non-default value is still a change"


def test_disc_logit_floor_and_window_reach_every_part_of_the_run(state_ranker, tmp_path):
    config = TrainConfig(env="Pendulum-v1", ranker=str(state_ranker), out=str(tmp_path / "run"), steps=120,
                         learning_starts=60, eval_freq=120, eval_episodes=1, max_episode_steps=30,
                         disc_train_freq=60, disc_gradient_steps=5, batch_size=32, disc_batch_size=32,
                         net_arch=[32, 32], disc_logit_floor=-2.0, disc_policy_window=64)
    run = TrainingRun(config)
    try:
        callback = run._disc_callback()
        assert callback is not None and callback.policy_window == 64
        run.train()
        rewards = [run.reward, run.eval_env.reward_fn, run.model.get_env().envs[0].get_wrapper_attr("reward_fn")]
        assert [r.disc_logit_floor for r in rewards] == [-2.0, -2.0, -2.0]
    finally:
        run.close()
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert (saved["disc_logit_floor"], saved["disc_policy_window"]) == (-2.0, 64)


def test_short_expert_videos_against_long_episodes_are_warned_about(state_ranker, tmp_path):
    from sb3_rank2reward.training.run import warn_if_expert_ends_early

    short = tmp_path / "short.npz"
    np.savez(short, **{f"t{i}": s[:15] for i, s in enumerate(collect_pendulum_demos(2, seed=7)["states"])})
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(tmp_path / "run"), *TINY]
    with pytest.warns(UserWarning, match=r"expert trajectories are 15 frames long \(median\) while episodes run 40"):
        assert main([*args, "--expert", str(short)]) == 0
    trajectories = [np.zeros((41, 3), np.float32)] * 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_if_expert_ends_early(trajectories, 40)  # as long as an episode: no warning
        warn_if_expert_ends_early(trajectories[:1] * 0, 40)  # no trajectories
        warn_if_expert_ends_early([np.zeros((5, 3))], None)  # episode length unknown
    with pytest.warns(UserWarning, match="record-demos --horizon 150 writes them"):
        warn_if_expert_ends_early([np.zeros((71, 3))] * 3, 150)


def test_a_run_that_fails_to_start_leaves_its_folder_free(state_ranker, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(out), *TINY]
    bad = [*args, "--expert", str(tmp_path / "no-such-videos")]
    bad[bad.index("--steps") + 1] = "120"
    assert main(bad) == 2
    assert "no-such-videos" in capsys.readouterr().err
    assert not (out / "config.json").exists(), "nothing says a run is there"
    wrong = tmp_path / "wrong.npz"  # expert states D cannot take: 4 numbers where Pendulum's have 3
    np.savez(wrong, t0=np.zeros((10, 4), np.float32))
    bad[bad.index("--expert") + 1] = str(wrong)
    assert main(bad) == 2
    assert f"{wrong}: expert states have shape (4,), the discriminator takes (3,)" in capsys.readouterr().err
    assert not out.exists(), "checked before the run writes anything"
    args[args.index("--steps") + 1] = "120"
    assert main(args) == 0, "the same --out takes a run without --resume"


def test_resume_refuses_fewer_steps_than_done_and_follows_a_moved_folder(state_ranker, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(out), *TINY]
    assert main(args) == 0
    saved = (out / "config.json").read_text()
    fewer = [*args, "--resume"]
    fewer[fewer.index("--steps") + 1] = "120"
    assert main(fewer) == 2
    assert "has run 240 steps already: --steps must be at least that, not 120" in capsys.readouterr().err
    assert (out / "config.json").read_text() == saved, "the refused resumption leaves the run's config as it was"
    moved = tmp_path / "moved"
    out.rename(moved)
    longer = [*args, "--resume"]
    longer[longer.index("--out") + 1] = str(moved)
    longer[longer.index("--steps") + 1] = "360"
    assert main(longer) == 0, "a run folder that was moved resumes from where it is"
    assert [int(float(r["timesteps"])) for r in read_rows(moved)] == [120, 240, 360]


@pytest.mark.parametrize("option, value, message", [
    ("--max-episode-steps", "-1", "--max-episode-steps must be positive"),
    ("--buffer-size", "-5", "--buffer-size must be positive"),
    ("--learning-starts", "-10", "--learning-starts must be at least 0"),
    ("--alpha", "nan", "alpha must be a finite number"),
    ("--lr", "inf", "--lr must be positive, not inf"),
    ("--net-arch", "0", "--net-arch's layer widths must be positive"),
    ("--frame-size", "0", "--frame-size must be positive"),
    ("--threads", "0", "--threads must be at least 1"),
    ("--eval-reward-episodes", "-1", "--eval-reward-episodes must be at least 0"),
])
def test_train_refuses_values_no_run_can_have(state_ranker, tmp_path, capsys, option, value, message):
    out = tmp_path / "run"
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(out), *TINY,
                 option, value]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and err.startswith("sb3-r2r train: error:")
    assert not out.exists()


def test_two_new_runs_into_one_folder_do_not_mix(state_ranker, tmp_path, monkeypatch):
    out = tmp_path / "run"
    config = TrainConfig(env="Pendulum-v1", ranker=str(state_ranker), out=str(out), steps=120, learning_starts=60,
                         eval_freq=120, eval_episodes=1, max_episode_steps=40, verbose=0)
    real_new_model = TrainingRun._new_model

    def other_run_starts_meanwhile(self):
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text('{"env": "other"}')  # the other run wrote its config after our check
        return real_new_model(self)

    monkeypatch.setattr(TrainingRun, "_new_model", other_run_starts_meanwhile)
    with pytest.raises(ValueError, match="another run started there meanwhile"):
        TrainingRun(config)
    assert json.loads((out / "config.json").read_text()) == {"env": "other"}, "the other run's config stays"
    assert sorted(p.name for p in out.iterdir()) == ["config.json"]


def test_reward_inputs_that_would_not_fit_in_memory_are_refused_before_the_run_starts(tmp_path, capsys, monkeypatch):
    pytest.importorskip("pygame")
    import sb3_rank2reward.training.run as run_module

    videos, ranker = pendulum_video_ranker(tmp_path)
    # 24x24 frames, 1728 bytes each: 10,000 of them (the buffer of a 10,000-step run) need 16.5 MiB, 8 MiB fit
    monkeypatch.setattr(run_module, "available_memory", lambda: 10 * 2**20)
    out = tmp_path / "run"
    argv = ["train", "--env", "Pendulum-v1", "--ranker", str(ranker), "--steps", "10000", "--out", str(out),
            "--disc-input", "frames", "--expert", str(videos / "train")]
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error.count("error:") == 1 and "Traceback" not in error
    assert "would take 0.02 GiB" in error and "more than the 0.01 GiB that may be used (80% of the 0.01 GiB" in error
    assert "(10000 transitions of 1.7 KiB, a frame each)" in error, error
    assert "lower --buffer-size to at most 4854 transitions" in error and "--disc-input trunk" in error, error
    assert not out.exists(), "refused before anything is written"
    # the same budget holds the buffer of a shorter run: it starts
    assert main([*argv[:5], "--steps", "200", *argv[7:], "--learning-starts", "50", "--eval-freq", "100",
                 "--eval-episodes", "1", "--max-episode-steps", "50", "--verbose", "0"]) == 0


def test_a_run_stops_at_the_first_evaluation_that_reaches_the_success_asked_for(tmp_path, capsys):
    """Ledge reports success at every step it has not fallen: the first evaluation reaches any-step success 1."""
    import tests.ledge_env  # noqa: F401  (registers Ledge-v0)

    out = tmp_path / "run"
    args = ["train", "--env", "Ledge-v0", "--method", "env", "--steps", "400", "--learning-starts", "50",
            "--eval-freq", "100", "--eval-episodes", "2", "--checkpoint-freq", "100", "--batch-size", "32",
            "--net-arch", "16", "--out", str(out), "--stop-success", "0.8"]
    assert main(args) == 0
    assert "training stops here" in capsys.readouterr().out
    assert [r["timesteps"] for r in read_rows(out)] == ["100.0"], "no evaluation after the one that reached it"
    result = json.loads((out / "result.json").read_text())
    assert result["stopped_at_success"] == 100 and result["final"]["timesteps"] == 100
    assert main([*args, "--resume", "--stop-success", "0.5"]) == 0, "when to stop may change on resuming"
    assert main(["train", "--env", "Ledge-v0", "--method", "env", "--out", str(tmp_path / "bad"),
                 "--stop-success", "1.5"]) == 2


def test_disc_hidden_sizes_shape_the_discriminator_trained_and_saved(state_ranker, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(out), *TINY,
                 "--disc-hidden-sizes", "16", "8"]) == 0
    assert Discriminator.load(out / "final" / "disc").config.hidden_sizes == (16, 8)
    assert main(["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(tmp_path / "bad"),
                 "--disc-hidden-sizes", "0"]) == 2
    assert "--disc-hidden-sizes must list positive layer widths" in capsys.readouterr().err


def test_an_evaluation_computes_the_learned_reward_in_its_first_episodes_only(state_ranker):
    from sb3_rank2reward.training.policy_eval import evaluate_policy_success

    calls = []

    def reward_input(env, obs):  # stands for a camera's render: counted
        calls.append(obs)
        return obs

    ranker = Ranker.load(state_ranker)
    env = Rank2RewardWrapper(gym.wrappers.TimeLimit(gym.make("Pendulum-v1").unwrapped, 25), ranker,
                             Discriminator.like(ranker), reward_input_fn=reward_input,
                             reward_input_space=gym.make("Pendulum-v1").observation_space)
    rng = np.random.default_rng(0)
    weights = rng.normal(size=(3, 1)).astype(np.float32)

    def act(obs, deterministic):  # a fixed, state-dependent policy: the episodes differ
        return np.tanh(obs @ weights), None

    every = evaluate_policy_success(act, env, n_episodes=4)
    assert len(calls) == 4 * 25
    calls.clear()
    first_two = evaluate_policy_success(act, env, n_episodes=4, reward_episodes=2)
    assert len(calls) == 2 * 25, "the reward is computed in the first two episodes only"
    assert first_two["true_return"] == every["true_return"] and first_two["true_return_std"] == every["true_return_std"]
    two = evaluate_policy_success(act, env, n_episodes=2)
    assert first_two["learned_return"] == two["learned_return"] != every["learned_return"]
    assert first_two["ranking_return"] == two["ranking_return"]
    calls.clear()
    none = evaluate_policy_success(act, env, n_episodes=4, reward_episodes=0)
    assert not calls and np.isnan(none["learned_return"]) and none["true_return"] == every["true_return"]
    assert (every["reward_episodes"], first_two["reward_episodes"], none["reward_episodes"]) == (4, 2, 0)
    from stable_baselines3.common.monitor import Monitor

    with pytest.raises(TypeError, match="needs the Rank2RewardWrapper itself"):  # beneath it, Monitor's steps
        evaluate_policy_success(act, Monitor(env), n_episodes=2, reward_episodes=1)  # type: ignore[arg-type]


def test_eval_reward_episodes_may_change_when_a_run_resumes(state_ranker, tmp_path):
    out = tmp_path / "run"
    base = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--out", str(out), *TINY,
            "--eval-episodes", "2"]
    assert main([*base, "--eval-reward-episodes", "0"]) == 0
    assert main([*base, "--steps", "360", "--eval-reward-episodes", "1", "--resume"]) == 0
    rows = read_rows(out)
    learned = [float(r["learned_return"]) for r in rows]
    assert [int(float(r["timesteps"])) for r in rows] == [120, 240, 360]
    assert np.isnan(learned[:2]).all() and np.isfinite(learned[2]), "no learned reward, then one episode's"
    assert [float(r["reward_episodes"]) for r in rows] == [0, 0, 1]
    assert all(np.isfinite(float(r["true_return"])) for r in rows)
