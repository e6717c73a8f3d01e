"""The termination bias of always-negative rewards: the warning, and the fixed horizon that removes it."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_rank2reward import Rank2RewardWrapper, fit_ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.termination import FixedHorizon, TerminationBiasCheck, TerminationBiasWarning
from tests.ledge_env import HORIZON, Ledge


def episode_return(env: gym.Env, action: float) -> tuple[float, int, bool]:
    """Return, length and whether it terminated, of the constant ``action``."""
    env.reset(seed=0)
    total, steps, terminated, truncated = 0.0, 0, False, False
    while not (terminated or truncated):
        _, reward, terminated, truncated, _ = env.step(np.array([action], np.float32))
        total, steps = total + float(reward), steps + 1
    return total, steps, terminated


def always_negative(env: gym.Env) -> gym.Env:
    return gym.wrappers.TransformReward(env, lambda r: -1.0)


def test_without_a_fixed_horizon_falling_pays_and_with_one_it_does_not():
    falls, fall_steps, terminated = episode_return(always_negative(gym.make("Ledge-v0")), 1.0)
    stays, stay_steps, _ = episode_return(always_negative(gym.make("Ledge-v0")), 0.0)
    assert terminated and fall_steps == 4 and stay_steps == HORIZON
    assert falls > stays, "the trap: with a reward of -1 a step, falling off at once is the best policy"
    falls, fall_steps, terminated = episode_return(always_negative(FixedHorizon(gym.make("Ledge-v0"))), 1.0)
    stays, _, _ = episode_return(always_negative(FixedHorizon(gym.make("Ledge-v0"))), 0.0)
    assert not terminated and fall_steps == HORIZON
    assert falls == stays == -HORIZON, "falling is worth what staying is worth"


def test_absorbing_steps_repeat_the_final_state_and_its_frame():
    env = FixedHorizon(gym.make("Ledge-v0", render_mode="rgb_array"))
    env.reset(seed=0)
    for _ in range(4):
        obs, reward, terminated, truncated, info = env.step(np.ones(1, np.float32))
    final_obs, final_frame = obs, env.render()
    assert env.absorbing and reward == 1.0 and not terminated and not info["success"]
    obs, reward, terminated, truncated, info = env.step(-np.ones(1, np.float32))  # actions no longer matter
    np.testing.assert_array_equal(obs, final_obs)
    np.testing.assert_array_equal(env.render(), final_frame)
    assert reward == 0.0 and info["absorbing"] and not info["success"] and not (terminated or truncated)
    with pytest.raises(ValueError, match="no time limit"):
        FixedHorizon(Ledge())


@pytest.fixture(scope="module")
def ledge_ranker():
    """A ranker of the position rising from 0 towards 1: log p_RF <= 0 everywhere."""
    rng = np.random.default_rng(0)
    trajs = [np.linspace(0, 0.9, 20, dtype=np.float32)[:, None] + rng.normal(0, 0.01, (20, 1)).astype(np.float32)
             for _ in range(6)]
    ranker, _ = fit_ranker(trajs, n_steps=200, hidden_sizes=(16,), progress_bar=False)
    return ranker, trajs


def learn_and_catch(env_fn, steps: int = 256) -> list[warnings.WarningMessage]:
    env = DummyVecEnv([lambda: Monitor(env_fn())])
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, policy_kwargs=dict(net_arch=[8]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(steps, callback=TerminationBiasCheck())
    return [w for w in caught if issubclass(w.category, TerminationBiasWarning)]


def test_the_check_warns_when_episodes_end_early_under_a_negative_reward(ledge_ranker):
    ledge_ranker, _ = ledge_ranker
    caught = learn_and_catch(lambda: Rank2RewardWrapper(gym.make("Ledge-v0"), ledge_ranker, None,
                                                        method="ranking_only"))
    assert len(caught) == 1, "once"
    assert "ended by termination" in str(caught[0].message) and "--fixed-horizon" in str(caught[0].message)
    assert not learn_and_catch(lambda: Rank2RewardWrapper(FixedHorizon(gym.make("Ledge-v0")), ledge_ranker, None,
                                                          method="ranking_only")), "the remedy silences it"
    assert not learn_and_catch(lambda: gym.make("Ledge-v0")), "early ends under a positive reward are no trap"


def test_train_warns_and_fixed_horizon_keeps_episodes_whole(ledge_ranker, tmp_path):
    np.savez(tmp_path / "ledge.npz", *ledge_ranker[1])
    assert main(["fit-ranker", str(tmp_path / "ledge.npz"), "--out", str(tmp_path / "r"), "--steps", "20",
                 "--val-fraction", "0"]) == 0
    tiny = ["--env", "tests.ledge_env:Ledge-v0", "--ranker", str(tmp_path / "r"), "--method", "ranking_only",
            "--steps", "120", "--learning-starts", "60", "--eval-freq", "120", "--eval-episodes", "2",
            "--batch-size", "16", "--net-arch", "8", "--verbose", "0"]
    with pytest.warns(TerminationBiasWarning, match="ended by termination"):
        assert main(["train", *tiny, "--out", str(tmp_path / "plain")]) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", TerminationBiasWarning)
        assert main(["train", *tiny, "--out", str(tmp_path / "fixed"), "--fixed-horizon"]) == 0


@pytest.mark.parametrize("horizon", [0, -3, 2.5, True])
def test_a_horizon_that_is_not_a_positive_integer_is_refused(horizon):
    with pytest.raises(ValueError, match=f"horizon must be a positive integer, not {horizon!r}"):
        FixedHorizon(gym.make("Pendulum-v1"), horizon)


def test_the_time_limit_is_the_default_horizon_and_without_one_a_horizon_is_needed():
    assert FixedHorizon(gym.make("Pendulum-v1")).horizon == 200
    unlimited = gym.make("Pendulum-v1", max_episode_steps=None).unwrapped
    with pytest.raises(ValueError, match="the env has no time limit"):
        FixedHorizon(unlimited)
    assert FixedHorizon(unlimited, 7).horizon == 7
