"""Fresh rewards scored as each batch is drawn (``ScoredReplayBuffer``): every batch a gradient step samples holds
the current reward of its stored next states, while the slots no batch draws are left as they were; ``auto``
picks the cheaper of that and a pass over the whole buffer."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback

from sb3_rank2reward import Discriminator, DiscriminatorCallback, ScoredReplayBuffer, fit_ranker
from sb3_rank2reward.buffers import stored_reward_inputs

from .test_freshness import angle_image, pendulum_env, tiny


def current_rewards(model, callback) -> np.ndarray:
    """The current reward of every stored transition, shape (stored slots, n_envs)."""
    buffer, reward_fn = model.replay_buffer, callback.reward_fn
    states = stored_reward_inputs(buffer, reward_fn.spec, callback.reward_inputs, callback.layout)
    return reward_fn(states.reshape(-1, *reward_fn.spec.input_shape)).reward.reshape(len(states), buffer.n_envs)


def check_every_batch(model, callback) -> dict:
    """Assert, for every batch the learner draws, that the rewards it reads are the current ones."""
    buffer, original, seen = model.replay_buffer, model.replay_buffer._get_samples, {"batches": 0, "rows": 0}

    def get_samples(batch_inds, env=None):
        samples = original(batch_inds, env)
        if callback.n_updates:  # before D's first update every stored reward is the wrapper's, current
            expected = current_rewards(model, callback)[batch_inds]
            np.testing.assert_allclose(buffer.rewards[batch_inds], expected, atol=1e-5, rtol=0)
            seen["batches"] += 1
            seen["rows"] += len(batch_inds)
        return samples

    buffer._get_samples = get_samples
    return seen


@pytest.mark.parametrize("n_envs", [1, 4])
def test_each_batch_drawn_holds_the_current_reward_after_the_buffer_wraps(pendulum_ranker, pendulum_disc,
                                                                          pendulum_demos, n_envs):
    env = pendulum_env(pendulum_ranker, pendulum_disc, n_envs=n_envs)
    model = SAC("MlpPolicy", env, buffer_size=200 // n_envs * n_envs, replay_buffer_class=ScoredReplayBuffer,
                **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, gradient_steps=2, batch_size=32,
                                     freshness="sample")
    seen = check_every_batch(model, callback)
    model.learn(600, callback=callback)
    assert model.replay_buffer.full, "the test must cover a buffer that has wrapped around"
    assert callback.n_updates >= 5 and seen["batches"] > 50
    stale = np.abs(model.replay_buffer.rewards - current_rewards(model, callback)) > 1e-3
    assert stale.any(), "slots no batch drew since the last update keep their old reward: nothing rewrote them all"


def test_batches_scored_as_drawn_from_reward_inputs_kept_beside_the_buffer(pendulum_demos):
    frames = [np.stack([angle_image(s) for s in states]) for states in pendulum_demos["states"]]
    ranker, _ = fit_ranker(frames, n_steps=30, hidden_sizes=(16,), progress_bar=False)
    env = pendulum_env(ranker, Discriminator.like(ranker), n_envs=2,
                       reward_input_fn=lambda env, obs: angle_image(obs),
                       reward_input_space=gym.spaces.Box(0, 255, (12, 12, 3), np.uint8))
    model = SAC("MlpPolicy", env, buffer_size=100, replay_buffer_class=ScoredReplayBuffer, **tiny())
    callback = DiscriminatorCallback(frames, train_freq=40, gradient_steps=2, batch_size=32, freshness="sample")
    seen = check_every_batch(model, callback)
    model.learn(300, callback=callback)
    assert callback.reward_inputs is not None and model.replay_buffer.full and seen["batches"] > 20


def test_auto_rewrites_a_small_buffer_and_scores_batches_of_a_large_one(pendulum_ranker, pendulum_disc,
                                                                        pendulum_demos):
    # until the next update the learner samples train_freq * batch_size = 10 * 32 = 320 transitions
    model = SAC("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=2000,
                replay_buffer_class=ScoredReplayBuffer, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=10, gradient_steps=1, batch_size=32)
    modes = []
    real = callback._scores_at_sample_time

    def record() -> bool:
        modes.append((model.replay_buffer.pos, real()))
        return modes[-1][1]

    callback._scores_at_sample_time = record
    seen = check_every_batch(model, callback)
    model.learn(600, callback=callback)
    assert all(sampled == (stored > 320) for stored, sampled in modes), modes
    assert {sampled for _, sampled in modes} == {False, True}, "both ways were taken"
    assert seen["batches"] > 100


def test_a_plain_buffer_is_rewritten_whole_and_sample_mode_needs_a_scored_one(pendulum_ranker, pendulum_disc,
                                                                             pendulum_demos):
    model = SAC("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=2000, **tiny())
    assert type(model.replay_buffer) is ReplayBuffer
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=10, gradient_steps=1, batch_size=32)
    model.learn(500, callback=callback)
    np.testing.assert_allclose(model.replay_buffer.rewards[:500], current_rewards(model, callback), atol=1e-5)
    strict = DiscriminatorCallback(pendulum_demos["states"], batch_size=32, freshness="sample")
    with pytest.raises(ValueError, match="replay_buffer_class=ScoredReplayBuffer"):
        model.learn(10, callback=strict)
    with pytest.raises(ValueError, match="freshness must be one of"):
        DiscriminatorCallback(pendulum_demos["states"], freshness="sometimes")


def test_a_saved_scored_buffer_is_data_without_its_scorer(pendulum_ranker, pendulum_disc, pendulum_demos, tmp_path):
    model = SAC("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=200,
                replay_buffer_class=ScoredReplayBuffer, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, batch_size=32, freshness="sample")
    model.learn(120, callback=callback)
    assert model.replay_buffer.score_slots is not None
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    with open(tmp_path / "buffer.pkl", "rb") as file:
        loaded = pickle.load(file)
    assert type(loaded) is ScoredReplayBuffer and loaded.score_slots is None
    np.testing.assert_array_equal(loaded.rewards, model.replay_buffer.rewards)


def test_collection_keeps_each_reward_as_the_wrapper_computed_it(pendulum_ranker, pendulum_disc, pendulum_demos):
    """The authors' recipe, for comparison: a transition's reward is the D of the step it was collected at."""
    model = SAC("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=1000,
                replay_buffer_class=ScoredReplayBuffer, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=50, gradient_steps=5, batch_size=32,
                                     freshness="collection")
    rewards = {}

    class Collected(BaseCallback):  # each step's reward as the wrapper computed it
        def _on_step(self) -> bool:
            rewards[self.num_timesteps] = float(self.locals["rewards"][0])
            return True

    model.learn(300, callback=[callback, Collected()])
    assert callback.n_updates >= 4 and model.replay_buffer.score_slots is None
    stored = model.replay_buffer.rewards[:300, 0]
    np.testing.assert_allclose(stored, [rewards[t] for t in range(1, 301)], atol=1e-6)
    assert np.abs(stored - current_rewards(model, callback)[:, 0]).max() > 1e-3, "older rewards are stale"


def test_a_slot_is_scored_once_per_scorer_until_a_new_one_or_a_new_transition():
    box = gym.spaces.Box(-1, 1, (2,))
    buffer = ScoredReplayBuffer(8, box, box)
    for _ in range(6):
        buffer.add(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1), np.zeros(1), [{}])
    calls = []

    def scorer(value):
        def score(slots):
            calls.append(list(slots))
            return np.full((len(slots), 1), value, dtype=np.float32)
        return score

    buffer.score_slots = scorer(1.0)
    buffer._get_samples(np.array([0, 1, 1, 2]))
    buffer._get_samples(np.array([1, 2, 3]))  # 1 and 2 hold this scorer's rewards already
    assert calls == [[0, 1, 2], [3]]
    np.testing.assert_array_equal(buffer.rewards[:4, 0], 1.0)
    buffer.add(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), np.full(1, 7.0), np.zeros(1), [{}])
    buffer._get_samples(np.array([0, 6]))  # slot 6 was just stored: its reward is the collector's, scored anew
    assert calls[-1] == [6] and buffer.rewards[6, 0] == 1.0
    buffer.score_slots = scorer(2.0)  # a new reward: every slot is scored again when drawn
    samples = buffer._get_samples(np.array([0, 1]))
    assert calls[-1] == [0, 1] and samples.rewards.flatten().tolist() == [2.0, 2.0]
    buffer.score_slots = None  # no scorer: SB3's buffer, nothing rewritten
    assert buffer._get_samples(np.array([2])).rewards.item() == 1.0
