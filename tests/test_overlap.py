"""Overlapped stepping: gradient steps run between sending the actions and waiting for the sub-environments,
on a buffer that holds every transition so far, with every reward fresh; the acting policy is one update behind."""

import contextlib

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_rank2reward import DiscriminatorCallback
from sb3_rank2reward.overlap import OverlapVecEnv, overlapped
from sb3_rank2reward.training import TrainConfig
from sb3_rank2reward.training.run import TrainingRun
from tests.test_freshness import assert_fresh, check_before_every_gradient_step, pendulum_env, tiny


class LoggingVecEnv(DummyVecEnv):
    """Notes when actions are sent and when results are waited for."""

    events: list[str]

    def step_async(self, actions: np.ndarray) -> None:
        self.events.append("send")
        super().step_async(actions)

    def step_wait(self):
        self.events.append("wait")
        return super().step_wait()


def logged(model, env: LoggingVecEnv, train_name: str) -> dict[str, list]:
    """Record, at each send, the updates done so far, and at each gradient step, the transitions stored."""
    log: dict[str, list] = {"acting_after_updates": [], "stored_at_update": []}
    original_send, original_train = env.step_async, getattr(model, train_name)

    def send(actions):
        log["acting_after_updates"].append(model._n_updates)
        original_send(actions)

    def train(gradient_steps, batch_size):
        env.events.append("train")
        log["stored_at_update"].append(model.replay_buffer.size())
        original_train(gradient_steps, batch_size)

    env.step_async = send
    setattr(model, train_name, train)
    return log


def test_gradient_steps_run_while_the_environments_step_and_the_policy_acts_one_update_behind():
    steps, starts = 60, 40
    logs = {}
    for name, algo, train_name in (("plain", SAC, "train"), ("overlapped", overlapped(SAC), "_train_now")):
        env = LoggingVecEnv([lambda: gym.make("Pendulum-v1")])
        env.events = []
        with pytest.warns(UserWarning, match="gains nothing") if name == "overlapped" else contextlib.nullcontext():
            model = algo("MlpPolicy", env, **{**tiny(), "learning_starts": starts})
        logs[name] = logged(model, env, train_name)
        model.learn(steps)
        logs[name]["events"] = env.events
        assert model._n_updates == steps - starts, "every gradient step is run, the last one after the last step"
    plain, over = logs["plain"], logs["overlapped"]
    # the same gradient steps on the same buffers: transition t is stored before the update of step t
    assert over["stored_at_update"] == plain["stored_at_update"] == list(range(starts + 1, steps + 1))
    # the action of step t comes from the policy after t - 1 - starts updates, or one fewer when overlapped
    assert plain["acting_after_updates"] == [max(0, t - 1 - starts) for t in range(1, steps + 1)]
    assert over["acting_after_updates"] == [max(0, t - 2 - starts) for t in range(1, steps + 1)]
    # the update of step t runs between sending the actions of step t + 1 and waiting for them
    assert plain["events"][-6:] == ["send", "wait", "train", "send", "wait", "train"]
    assert over["events"][-7:] == ["send", "train", "wait", "send", "train", "wait", "train"]


@pytest.mark.parametrize("n_envs", [1, 2])
def test_rewards_stay_fresh_with_overlapped_subprocess_envs(pendulum_ranker, pendulum_disc, pendulum_demos, n_envs):
    env = pendulum_env(pendulum_ranker, pendulum_disc, n_envs=n_envs, vec_env_cls=SubprocVecEnv)
    try:
        model = overlapped(SAC)("MlpPolicy", env, buffer_size=120 // n_envs * n_envs, **tiny())
        assert isinstance(model.env, OverlapVecEnv)
        callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, gradient_steps=2, batch_size=32)
        # checked where the gradient steps really run: during the next step
        counter = check_before_every_gradient_step(model, callback, "_train_now")
        model.learn(400, callback=callback)
        assert model.replay_buffer.full, "the test must cover a buffer that has wrapped around"
        assert callback.n_updates >= 5 and counter["train_calls"] == model._n_updates > 50
        assert assert_fresh(model, callback) == model.replay_buffer.buffer_size
    finally:
        env.close()


def test_overlapped_models_save_and_load_as_their_learner(tmp_path):
    env = make_vec_env("Pendulum-v1", n_envs=1, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        model = overlapped(TD3)("MlpPolicy", env, **tiny())
        model.learn(50)
        model.save(tmp_path / "model")
        plain = TD3.load(tmp_path / "model")
        again = overlapped(TD3).load(tmp_path / "model", env=env)
        assert type(plain) is TD3 and isinstance(again.env, OverlapVecEnv) and again.num_timesteps == 50
        obs = env.reset()
        np.testing.assert_array_equal(plain.predict(obs, deterministic=True)[0],
                                      model.predict(obs, deterministic=True)[0])
        again.learn(20, reset_num_timesteps=False)
        assert again.num_timesteps == 70 and not isinstance(again.env.venv, OverlapVecEnv), "wrapped once"
    finally:
        env.close()
    assert overlapped(TD3) is overlapped(TD3) and overlapped(overlapped(TD3)) is overlapped(TD3)
    with pytest.raises(TypeError, match="off-policy learner"):
        overlapped(PPO)  # type: ignore[type-var]


def test_train_config_refuses_overlap_without_subprocesses_or_with_ppo(tmp_path):
    with pytest.raises(ValueError, match=r"--overlap needs an off-policy .* --vec-env subproc .*--vec-env dummy"):
        TrainConfig(env="Pendulum-v1", method="env", out=str(tmp_path), overlap=True)
    with pytest.raises(ValueError, match=r"--overlap needs .*--algo ppo"):
        TrainConfig(env="Pendulum-v1", method="env", out=str(tmp_path), overlap=True, algo="ppo", vec_env="subproc")


def test_training_run_with_overlap_trains_and_resumes(tmp_path):
    base = dict(env="Pendulum-v1", method="env", out=str(tmp_path / "run"), vec_env="subproc", overlap=True,
                learning_starts=20, eval_freq=1000, eval_episodes=1, max_episode_steps=30, checkpoint_freq=40,
                batch_size=16, net_arch=[16, 16], verbose=0)
    run = TrainingRun(TrainConfig(steps=60, **base))
    try:
        assert type(run.model).__name__ == "OverlappedSAC" and isinstance(run.model.env, OverlapVecEnv)
        run.train()
    finally:
        run.close()
    resumed = TrainingRun(TrainConfig(steps=90, **base), resume=True)
    try:
        assert resumed.resuming and type(resumed.model).__name__ == "OverlappedSAC"
        result = resumed.train()
        assert resumed.model.num_timesteps == 90 and result["final"]["timesteps"] == 90
    finally:
        resumed.close()


class ThreadReporting(gym.Wrapper):
    @property
    def torch_threads(self) -> int:  # read in the worker process
        import torch

        return torch.get_num_threads()


def test_worker_processes_use_one_torch_thread():
    import torch

    from sb3_rank2reward.training.workers import CheckedSubprocVecEnv

    env = CheckedSubprocVecEnv([lambda: ThreadReporting(gym.make("Pendulum-v1"))] * 2, name="Pendulum-v1")
    try:
        assert env.get_attr("torch_threads") == [1, 1]
    finally:
        env.close()
    assert torch.get_num_threads() >= 1  # the main process keeps its own setting
