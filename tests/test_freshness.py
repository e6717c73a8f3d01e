"""Fresh rewards: every reward a learner trains on is the current reward of its stored next state (off-policy),
and an on-policy learner's D update shapes the next rollout."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from sb3_contrib import TQC
from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize
from stable_baselines3.her import HerReplayBuffer

from sb3_rank2reward import (
    Discriminator,
    DiscriminatorCallback,
    LearnedReward,
    Rank2RewardVecWrapper,
    Rank2RewardWrapper,
    buffers,
    fit_ranker,
)
from sb3_rank2reward.buffers import check_relabel_support, n_stored, sample_reward_inputs, stored_reward_inputs
from sb3_rank2reward.discriminator import ExpertSampler
from sb3_rank2reward.spaces import InputSpec


def tiny() -> dict:
    """Small, fast learner settings (a fresh dict each time: SB3 writes into policy_kwargs)."""
    return dict(policy_kwargs=dict(net_arch=[16, 16]), batch_size=32, learning_starts=32, seed=0)


def assert_fresh(model, callback: DiscriminatorCallback) -> int:
    """Compare every stored reward with the current reward function of its stored next state."""
    buffer = model.replay_buffer
    reward_fn = callback.reward_fn
    states = stored_reward_inputs(buffer, reward_fn.spec, callback.reward_inputs, callback.layout)
    expected = reward_fn(states.reshape(-1, *reward_fn.spec.input_shape)).reward.reshape(len(states), buffer.n_envs)
    np.testing.assert_allclose(buffer.rewards[: len(states)], expected, atol=1e-5, rtol=0)
    return len(states)


def check_before_every_gradient_step(model, callback, method: str = "train"):
    """Wrap ``model.<method>`` (the learner's gradient steps) so that freshness is asserted right before each call."""
    original, counter = getattr(model, method), {"train_calls": 0}

    def train(*args, **kwargs):
        assert_fresh(model, callback)
        counter["train_calls"] += 1
        return original(*args, **kwargs)

    setattr(model, method, train)
    return counter


def pendulum_env(ranker, disc, n_envs=1, vec_env_cls=DummyVecEnv, **wrapper_kwargs):
    return make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0, vec_env_cls=vec_env_cls,
                        wrapper_class=Rank2RewardWrapper,
                        wrapper_kwargs=dict(ranker=ranker, disc=disc, **wrapper_kwargs))


@pytest.mark.parametrize("n_envs", [1, 4])
def test_sac_rewards_stay_fresh_after_wraparound(pendulum_ranker, pendulum_disc, pendulum_demos, n_envs):
    env = pendulum_env(pendulum_ranker, pendulum_disc, n_envs=n_envs)
    model = SAC("MlpPolicy", env, buffer_size=120 // n_envs * n_envs, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, gradient_steps=2, batch_size=32)
    counter = check_before_every_gradient_step(model, callback)
    model.learn(400, callback=callback)
    assert model.replay_buffer.full, "the test must cover a buffer that has wrapped around"
    assert callback.n_updates >= 5
    assert counter["train_calls"] > 50
    assert assert_fresh(model, callback) == model.replay_buffer.buffer_size


@pytest.mark.parametrize("algo", [TD3, DDPG, TQC])
def test_other_off_policy_learners(pendulum_ranker, pendulum_disc, pendulum_demos, algo):
    model = algo("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=100, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=30, gradient_steps=2, batch_size=32)
    counter = check_before_every_gradient_step(model, callback)
    model.learn(200, callback=callback)
    assert callback.n_updates >= 3 and counter["train_calls"] > 50
    assert_fresh(model, callback)


def test_subprocess_envs_receive_new_discriminator(pendulum_ranker, pendulum_disc, pendulum_demos):
    env = pendulum_env(pendulum_ranker, pendulum_disc, n_envs=2, vec_env_cls=SubprocVecEnv)
    try:
        model = SAC("MlpPolicy", env, buffer_size=100, **tiny())
        callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=30, gradient_steps=2, batch_size=32)
        check_before_every_gradient_step(model, callback)
        before = {k: v.clone() for k, v in pendulum_disc.state_dict().items()}
        with pytest.warns(UserWarning, match="use callback.reward_fn.disc"):
            model.learn(240, callback=callback)
        assert callback.n_updates >= 3
        assert_fresh(model, callback)
        # which is why it warns: the D given to the wrappers is not the one trained
        assert all(torch.equal(v, pendulum_disc.state_dict()[k]) for k, v in before.items())
        assert not all(torch.equal(v, callback.reward_fn.disc.state_dict()[k]) for k, v in before.items())
        # the copies in the subprocesses score a state exactly as the main process does
        state = pendulum_demos["states"][0][:1]
        remote = env.env_method("get_wrapper_attr", "reward_fn")
        for copy in remote:
            assert copy.disc is not callback.reward_fn.disc
            np.testing.assert_array_equal(copy(state).reward, callback.reward_fn(state).reward)
    finally:
        env.close()


def test_vec_wrapper_and_vecnormalize(pendulum_ranker, pendulum_disc, pendulum_demos):
    venv = VecNormalize(Rank2RewardVecWrapper(make_vec_env("Pendulum-v1", n_envs=4, seed=0),
                                              pendulum_ranker, pendulum_disc))
    model = SAC("MlpPolicy", venv, buffer_size=100, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, gradient_steps=2, batch_size=32)
    check_before_every_gradient_step(model, callback)
    model.learn(880, callback=callback)
    assert model.replay_buffer.full and callback.n_updates >= 5
    assert_fresh(model, callback)


def test_gym_wrapper_under_vecnormalize(pendulum_ranker, pendulum_disc, pendulum_demos):
    venv = VecNormalize(pendulum_env(pendulum_ranker, pendulum_disc, n_envs=2))
    model = SAC("MlpPolicy", venv, buffer_size=150, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, gradient_steps=2, batch_size=32)
    check_before_every_gradient_step(model, callback)
    model.learn(440, callback=callback)
    assert_fresh(model, callback)


def test_retraining_d_changes_the_reward_the_learner_trains_on(pendulum_ranker, pendulum_disc, pendulum_demos):
    model = SAC("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=1000, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=10**9, batch_size=32)
    model.learn(100, callback=callback)
    assert callback.n_updates == 0
    before = model.replay_buffer.rewards[:100].copy()
    callback.update_discriminator()
    after = model.replay_buffer.rewards[:100]
    assert np.abs(after - before).max() > 1e-3, "retraining D must change the stored rewards"
    assert_fresh(model, callback)
    # and what a gradient step samples is the new reward
    batch = model.replay_buffer.sample(64)
    expected = callback.reward_fn(batch.next_observations.numpy()).reward
    np.testing.assert_allclose(batch.rewards.numpy().ravel(), expected, atol=1e-5)


def angle_image(obs: np.ndarray) -> np.ndarray:
    """A cheap 12x12 'camera frame' of the pendulum: a bright pixel at the tip."""
    image = np.zeros((12, 12, 3), np.uint8)
    x, y = round(5.5 + 5 * float(obs[1])), round(5.5 - 5 * float(obs[0]))
    image[y, x] = 255
    return image


def test_reward_from_frames_while_policy_sees_states(pendulum_demos):
    frames = [np.stack([angle_image(s) for s in states]) for states in pendulum_demos["states"]]
    ranker, _ = fit_ranker(frames, n_steps=30, hidden_sizes=(16,), progress_bar=False)
    disc = Discriminator.like(ranker)
    env = pendulum_env(ranker, disc, n_envs=2, reward_input_fn=lambda env, obs: angle_image(obs),
                       reward_input_space=gym.spaces.Box(0, 255, (12, 12, 3), np.uint8))
    model = SAC("MlpPolicy", env, buffer_size=100, **tiny())
    callback = DiscriminatorCallback(frames, train_freq=40, gradient_steps=2, batch_size=32)
    check_before_every_gradient_step(model, callback)
    model.learn(300, callback=callback)
    assert callback.reward_inputs is not None and model.replay_buffer.full
    # the side buffer holds the frames of the stored next states, slot for slot
    next_obs = model.replay_buffer.next_observations
    np.testing.assert_array_equal(callback.reward_inputs.states[7, 1], angle_image(next_obs[7, 1]))
    assert_fresh(model, callback)


class NextStates(gym.Wrapper):
    """Records every next observation as the env returns it: the states the reward is computed from."""

    def __init__(self, env: gym.Env, record: list) -> None:
        super().__init__(env)
        self.record = record

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.record.append(obs)
        return obs, reward, terminated, truncated, info


class RisingImage(gym.Env):
    """16x16 RGB frames, channels last: the red channel brightens over the episode, the left half is green."""

    observation_space = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.frame(), {}

    def frame(self) -> np.ndarray:
        image = np.zeros((16, 16, 3), np.uint8)
        image[..., 0] = 12 * self.t
        image[:, :8, 1] = 200
        image[0, 0, 2] = 7 * self.t  # one pixel that a transposed frame puts elsewhere
        return image

    def step(self, action):
        self.t += 1
        return self.frame(), 0.0, False, self.t >= 20, {}


def rising_image_frames(n: int = 4) -> list[np.ndarray]:
    env = RisingImage()
    trajectories = []
    for _ in range(n):
        env.reset()
        trajectories.append(np.stack([env.frame()] + [env.step(None)[0] for _ in range(19)]))
    return trajectories


def test_image_observations_that_sb3_stores_channels_first_are_relabelled_as_the_reward_saw_them(monkeypatch):
    """SB3 wraps an env of channels-last images in VecTransposeImage, so its buffer holds them channels first;
    D's negatives and every relabelled reward must still be those of the frames the reward was computed from."""
    monkeypatch.setattr(buffers, "RELABEL_CHUNK_BYTES", 5000)  # 3 slots of 2 frames: the relabel goes in chunks
    frames = rising_image_frames()
    ranker, _ = fit_ranker(frames, n_steps=30, hidden_sizes=(16,), progress_bar=False)
    seen: list = []
    env = make_vec_env(RisingImage, n_envs=2, seed=0, wrapper_class=lambda e: Rank2RewardWrapper(
        NextStates(e, seen), ranker, Discriminator.like(ranker)))
    model = SAC("MlpPolicy", env, buffer_size=500, **tiny())
    assert model.replay_buffer.next_observations.shape[2:] == (3, 16, 16)  # SB3's VecTransposeImage
    callback = DiscriminatorCallback(frames, train_freq=50, gradient_steps=2, batch_size=32)
    negatives = []
    original_step = callback._sample_policy_states
    callback._sample_policy_states = lambda: negatives.append(original_step()) or negatives[-1]
    model.learn(200, callback=callback)
    assert callback.n_updates >= 2 and callback.layout == "channels_first" and callback.reward_inputs is None
    next_frames = np.stack(seen).reshape(-1, 2, 16, 16, 3)[: n_stored(model.replay_buffer)]
    expected = callback.reward_fn(next_frames.reshape(-1, 16, 16, 3)).reward.reshape(-1, 2)
    np.testing.assert_allclose(model.replay_buffer.rewards[: len(next_frames)], expected, atol=1e-5, rtol=0)
    real = {frame.tobytes() for frame in next_frames.reshape(-1, 16, 16, 3)}
    assert all(frame.tobytes() in real for frame in negatives[-1])  # frames the env made, not scrambled ones


@pytest.mark.parametrize("outer", ["normalize", "time_aware"])
def test_a_wrapper_that_changes_observations_around_the_reward_wrapper(pendulum_ranker, pendulum_demos, outer):
    """The buffer then stores other observations than the reward's inputs (of the same shape or not): the
    inputs are kept beside it, and every stored reward stays the current reward of the true next state."""
    seen: list = []
    inner = Rank2RewardWrapper(NextStates(gym.make("Pendulum-v1"), seen), pendulum_ranker,
                               Discriminator.like(pendulum_ranker))
    env = gym.wrappers.NormalizeObservation(inner) if outer == "normalize" else \
        gym.wrappers.TimeAwareObservation(inner)
    model = SAC("MlpPolicy", env, buffer_size=1000, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=100, gradient_steps=2, batch_size=32)
    model.learn(300, callback=callback)
    assert callback.n_updates >= 2 and callback.reward_inputs is not None
    true_next = np.stack(seen)[:300]
    np.testing.assert_allclose(model.replay_buffer.rewards[:300, 0], callback.reward_fn(true_next).reward,
                               atol=1e-5, rtol=0)


def test_a_resumed_run_keeps_the_reward_inputs_it_kept_beside_the_buffer(tmp_path, pendulum_ranker, pendulum_demos):
    seen: list = []

    def make(disc):
        return gym.wrappers.NormalizeObservation(Rank2RewardWrapper(NextStates(gym.make("Pendulum-v1"), seen),
                                                                    pendulum_ranker, disc))

    disc = Discriminator.like(pendulum_ranker)
    model = SAC("MlpPolicy", make(disc), buffer_size=1000, **tiny())
    settings = dict(train_freq=100, gradient_steps=2, batch_size=32)
    first = DiscriminatorCallback(pendulum_demos["states"], **settings)
    model.learn(200, callback=first)
    first.save_state(tmp_path)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    resumed_disc = Discriminator.like(pendulum_ranker)
    resumed_disc.load_state_dict(disc.state_dict())
    model = SAC("MlpPolicy", make(resumed_disc), buffer_size=1000, **tiny())
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    model.num_timesteps = 200
    second = DiscriminatorCallback(pendulum_demos["states"], resume_from=tmp_path, **settings)
    model.learn(200, callback=second, reset_num_timesteps=False)
    assert second.reward_inputs is not None and second.n_updates >= 3
    np.testing.assert_allclose(model.replay_buffer.rewards[:400, 0], second.reward_fn(np.stack(seen)).reward,
                               atol=1e-5, rtol=0)


def test_a_callback_used_for_a_second_learn_and_a_second_model(pendulum_ranker, pendulum_disc, pendulum_demos):
    """learn() again (SB3 starts counting from 0) keeps updating D; another model gets its own side buffers."""
    env = Rank2RewardWrapper(gym.make("Pendulum-v1"), pendulum_ranker, pendulum_disc)
    model = SAC("MlpPolicy", env, buffer_size=300, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=100, gradient_steps=2, batch_size=32)
    model.learn(300, callback=callback)
    assert callback.n_updates == 3
    model.learn(300, callback=callback)
    assert callback.n_updates == 6
    assert_fresh(model, callback)
    bigger = SAC("MlpPolicy", env, buffer_size=1000, **tiny())
    check_before_every_gradient_step(bigger, callback)
    bigger.learn(400, callback=callback)
    assert callback.n_updates == 10 and assert_fresh(bigger, callback) == 400
    ppo = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0)
    ppo.learn(256, callback=callback)
    assert callback.n_updates == 12


def normalized_pendulum(ranker, disc, seen: list | None = None) -> gym.Env:
    """Pendulum whose observations NormalizeObservation changes around the reward's wrapper."""
    env = gym.make("Pendulum-v1")
    return gym.wrappers.NormalizeObservation(Rank2RewardWrapper(
        env if seen is None else NextStates(env, seen), ranker, disc))


def test_a_second_learn_with_subprocess_envs_keeps_the_trained_d_and_the_kept_inputs(pendulum_ranker,
                                                                                    pendulum_demos):
    """A SubprocVecEnv's reward_fn is a new copy each time it is asked for: a second learn() of the same model
    must go on with the D trained so far and the reward inputs kept beside the buffer, not start afresh."""
    disc = Discriminator.like(pendulum_ranker)
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                       wrapper_class=lambda e: gym.wrappers.NormalizeObservation(
                           Rank2RewardWrapper(e, pendulum_ranker, disc)))
    try:
        model = SAC("MlpPolicy", env, buffer_size=500, **tiny())
        callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=100, gradient_steps=2, batch_size=32)
        with pytest.warns(UserWarning, match="copy"):
            model.learn(200, callback=callback)
        trained, kept = callback.reward_fn.disc, callback.reward_inputs
        assert kept is not None and callback.n_updates == 2
        first_inputs = kept.states[:100].copy()
        model.learn(200, callback=callback)
        assert callback.reward_fn.disc is trained and callback.reward_inputs is kept and callback.n_updates == 4
        np.testing.assert_array_equal(kept.states[:100], first_inputs)  # not overwritten by normalised ones
        assert_fresh(model, callback)
    finally:
        env.close()


def test_a_buffer_filled_before_the_callback_watched_it_is_refused_once_its_inputs_are_unknown(pendulum_ranker,
                                                                                             pendulum_demos):
    """Transitions stored without the callback cannot be checked against the reward's inputs: when a wrapper
    turns out to change the observations, their inputs are not known, and the run stops with an error."""
    model = SAC("MlpPolicy", normalized_pendulum(pendulum_ranker, Discriminator.like(pendulum_ranker)),
                buffer_size=1000, **tiny())
    model.learn(100)
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=50, gradient_steps=2, batch_size=32)
    with pytest.raises(ValueError, match="held 100 steps of transitions stored before DiscriminatorCallback"):
        model.learn(100, callback=callback, reset_num_timesteps=False)


def test_a_learn_stopped_by_another_callback_leaves_nothing_to_compare(pendulum_ranker, pendulum_disc,
                                                                       pendulum_demos):
    """SB3 stores no transition for the step on which a callback stops learn(): the next learn() must not
    compare that step's inputs with a slot never written (and switch to keeping inputs beside the buffer)."""
    class StopAt(BaseCallback):
        def _on_step(self) -> bool:
            return self.num_timesteps < 150

    model = SAC("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=1000, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=50, gradient_steps=2, batch_size=32)
    model.learn(300, callback=CallbackList([callback, StopAt()]))
    assert callback.unchecked is None and n_stored(model.replay_buffer) == 149
    model.learn(100, callback=callback, reset_num_timesteps=False)
    assert callback.reward_inputs is None  # the buffer's observations are the inputs: nothing kept beside it
    assert_fresh(model, callback)


@pytest.mark.parametrize("algo", [PPO, A2C])
def test_on_policy_updates_between_rollouts(pendulum_ranker, pendulum_disc, pendulum_demos, algo):
    class RolloutChecker(BaseCallback):
        """Before D is updated, the rollout's rewards equal the reward of the D that made them."""

        def _on_rollout_start(self):
            self.states, self.rewards = [], []

        def _on_step(self):
            self.states += [info["r2r_reward_input"] for info in self.locals["infos"]]
            self.rewards += list(self.locals["rewards"])
            return True

        def _on_rollout_end(self):
            expected = disc_callback.reward_fn(np.stack(self.states)).reward
            np.testing.assert_allclose(np.array(self.rewards), expected, atol=1e-5)
            self.checked = getattr(self, "checked", 0) + 1

    n_steps = 64 if algo is PPO else 16
    model = algo("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc, n_envs=2), n_steps=n_steps, seed=0,
                 policy_kwargs=dict(net_arch=[16]), **(dict(batch_size=64) if algo is PPO else {}))
    disc_callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=2 * n_steps, gradient_steps=2,
                                          batch_size=32)
    checker = RolloutChecker()
    model.learn(2 * n_steps * 6, callback=CallbackList([checker, disc_callback]))
    assert checker.checked == 6
    assert disc_callback.n_updates == 6


def test_configurations_that_cannot_be_kept_fresh_are_refused(pendulum_ranker, pendulum_disc, pendulum_demos):
    model = SAC("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=100,
                optimize_memory_usage=True, replay_buffer_kwargs=dict(handle_timeout_termination=False), **tiny())
    with pytest.raises(ValueError, match="optimize_memory_usage=True"):
        model.learn(10, callback=DiscriminatorCallback(pendulum_demos["states"]))
    with pytest.raises(ValueError, match="HerReplayBuffer recomputes rewards"):
        check_relabel_support(HerReplayBuffer.__new__(HerReplayBuffer))
    check_relabel_support(ReplayBuffer(10, gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, (1,))))
    plain = SAC("MlpPolicy", make_vec_env("Pendulum-v1"), **tiny())
    with pytest.raises(ValueError, match="computes no learned reward"):
        plain.learn(10, callback=DiscriminatorCallback(pendulum_demos["states"]))


def test_ranking_only_trains_no_discriminator(pendulum_ranker, pendulum_demos):
    env = pendulum_env(pendulum_ranker, None, method="ranking_only")
    model = SAC("MlpPolicy", env, buffer_size=100, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=20)
    model.learn(100, callback=callback)
    assert callback.n_updates == 0
    assert_fresh(model, callback)


def test_metrics_reach_the_sb3_logger(tmp_path, pendulum_ranker, pendulum_disc, pendulum_demos):
    from stable_baselines3.common.logger import configure

    model = SAC("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=200, **tiny())
    model.set_logger(configure(str(tmp_path), ["csv"]))
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=50, gradient_steps=2, batch_size=32)
    model.learn(400, callback=callback, log_interval=1)  # Pendulum episodes are 200 steps: two dumps
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("r2r/disc_loss", "r2r/disc_acc_expert", "r2r/disc_acc_policy", "r2r/ranking_term", "r2r/disc_term",
                "r2r/reward", "r2r/relabel_seconds", "r2r/ranking_term_std", "r2r/disc_term_std"):
        assert key in header
    # the spreads are those of the terms of every stored next state under the current reward
    callback.update_discriminator()
    buffer = model.replay_buffer
    terms = callback.reward_fn(buffer.next_observations[: n_stored(buffer)].reshape(-1, *buffer.obs_shape))
    logged = model.logger.name_to_value
    assert logged["r2r/disc_term_std"] == pytest.approx(float(terms.disc_term.std()), rel=1e-5)
    assert logged["r2r/ranking_term_std"] == pytest.approx(float(terms.ranking_term.std()), rel=1e-5)
    assert logged["r2r/disc_term_std"] > 0


def test_rewards_stay_fresh_with_a_floor_on_logit_d(pendulum_ranker, pendulum_disc, pendulum_demos):
    reward = LearnedReward(pendulum_ranker, pendulum_disc, disc_logit_floor=0.0)
    env = pendulum_env(None, None, reward=reward)
    model = SAC("MlpPolicy", env, buffer_size=120, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, gradient_steps=2, batch_size=32)
    counter = check_before_every_gradient_step(model, callback)
    model.learn(400, callback=callback)
    assert model.replay_buffer.full and counter["train_calls"] > 0
    n = assert_fresh(model, callback)
    states = stored_reward_inputs(model.replay_buffer, reward.spec, callback.reward_inputs)[:n]
    logits = reward.disc.score(states.reshape(-1, *reward.spec.input_shape)).numpy()
    assert (logits < 0.0).any(), "the floor must be active on some stored states for the test to mean anything"


def test_sampling_from_the_most_recent_transitions_of_a_wrapped_buffer():
    buffer = ReplayBuffer(20, gym.spaces.Box(-1e6, 1e6, (1,)), gym.spaces.Box(-1, 1, (1,)), n_envs=2)  # 10 slots
    for step in range(13):  # wraps: slots 0-2 hold steps 10-12, the newest
        obs = np.array([[step * 2.0], [step * 2.0 + 1]], dtype=np.float32)
        buffer.add(obs, obs, np.zeros((2, 1)), np.zeros(2), np.zeros(2), [{}, {}])
    spec = LearnedReward(None, Discriminator.from_expert([np.zeros((3, 1))]), "gail").spec
    rng = np.random.default_rng(0)
    drawn = sample_reward_inputs(buffer, spec, None, 2000, rng, recent=7)[:, 0]
    assert set(drawn) == set(range(18, 26)), "the last 4 slots, steps 9-12 (7 transitions, rounded up to slots)"
    everything = sample_reward_inputs(buffer, spec, None, 2000, rng)[:, 0]
    assert set(everything) == set(range(6, 26))
    assert set(sample_reward_inputs(buffer, spec, None, 500, rng, recent=100)[:, 0]) == set(range(6, 26))


def test_negatives_come_from_the_policy_window(pendulum_ranker, pendulum_disc, pendulum_demos, monkeypatch):
    from sb3_rank2reward.discriminator import DiscriminatorTrainer

    model = SAC("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc, n_envs=2), buffer_size=120, **tiny())
    window, seen = 40, []
    original = DiscriminatorTrainer.step

    def step(self, expert, policy):
        buffer = model.replay_buffer
        chronological = (np.arange(n_stored(buffer)) + buffer.pos) % n_stored(buffer)
        latest = buffer.next_observations[chronological[-window // 2:]].reshape(-1, *buffer.obs_shape)
        assert all((latest == row).all(axis=1).any() for row in policy), "a negative from outside the window"
        seen.append(n_stored(buffer) * buffer.n_envs)
        return original(self, expert, policy)

    monkeypatch.setattr(DiscriminatorTrainer, "step", step)
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, gradient_steps=2, batch_size=32,
                                     policy_window=window)
    counter = check_before_every_gradient_step(model, callback)
    model.learn(400, callback=callback)
    assert model.replay_buffer.full and counter["train_calls"] > 0
    assert max(seen) == 120 > window, "the buffer must hold more than the window for the test to mean anything"
    with pytest.raises(ValueError, match="policy_window must be at least batch_size"):
        DiscriminatorCallback(pendulum_demos["states"], batch_size=32, policy_window=16)


def test_a_reward_fn_the_vec_wrapper_would_not_train_is_refused(pendulum_ranker, pendulum_disc, pendulum_demos):
    venv = Rank2RewardVecWrapper(make_vec_env("Pendulum-v1"), pendulum_ranker, pendulum_disc)
    other = LearnedReward(pendulum_ranker, Discriminator.like(pendulum_ranker, seed=3))
    model = SAC("MlpPolicy", venv, buffer_size=100, **tiny())
    with pytest.raises(ValueError, match="reward_fn= is not used with Rank2RewardVecWrapper"):
        model.learn(10, callback=DiscriminatorCallback(pendulum_demos["states"], reward_fn=other))
    model.learn(10, callback=DiscriminatorCallback(pendulum_demos["states"], reward_fn=venv.reward_fn))


@pytest.mark.parametrize("setting", [dict(gradient_steps=2.0), dict(train_freq=0), dict(batch_size="32"),
                                     dict(policy_window=300.0), dict(vice_final_frames=0)])
def test_callback_counts_that_are_not_positive_integers_are_refused_at_construction(pendulum_demos, setting):
    name, value = next(iter(setting.items()))
    with pytest.raises(ValueError, match=f"{name} must be a positive integer, not {value!r}"):
        DiscriminatorCallback(pendulum_demos["states"], **setting)


@pytest.mark.parametrize("value", [-1, 100.0])
def test_learning_starts_must_be_a_non_negative_integer(pendulum_demos, value):
    with pytest.raises(ValueError, match=f"learning_starts must be a non-negative integer, not {value!r}"):
        DiscriminatorCallback(pendulum_demos["states"], learning_starts=value)
    DiscriminatorCallback(pendulum_demos["states"], learning_starts=0)


def test_expert_states_as_arrays_for_a_network_of_a_dict_key(pendulum_demos):
    states = pendulum_demos["states"]
    keyed = InputSpec((3,), "vector", key="state")
    np.testing.assert_array_equal(ExpertSampler(list(states), keyed).frames,
                                  ExpertSampler([{"state": s} for s in states], keyed).frames)
    with pytest.raises(ValueError, match="fitted on plain arrays"):
        ExpertSampler([{"state": s} for s in states], InputSpec((3,), "vector"))
    with pytest.raises(ValueError, match=r"expert states have shape \(2,\) per state, the network expects \(3,\)"):
        ExpertSampler(states[0][:, :2], InputSpec((3,), "vector"))
