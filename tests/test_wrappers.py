import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_rank2reward import Discriminator, LearnedReward, Rank2RewardVecWrapper, Rank2RewardWrapper, fit_ranker
from tests.conftest import ramp_trajectories


def test_wrapper_reward_and_info(pendulum_ranker, pendulum_disc):
    env = Rank2RewardWrapper(gym.make("Pendulum-v1"), pendulum_ranker, pendulum_disc, alpha=0.5)
    env.reset(seed=0)
    obs, reward, _, _, info = env.step(env.action_space.sample())
    terms = LearnedReward(pendulum_ranker, pendulum_disc, alpha=0.5)(obs[None])
    assert reward == pytest.approx(float(terms.reward[0]), abs=1e-6)
    assert info["r2r_ranking"] == pytest.approx(float(terms.ranking_term[0]), abs=1e-6)
    assert info["r2r_disc"] == pytest.approx(float(terms.disc_term[0]), abs=1e-6)
    assert info["env_reward"] <= 0.0
    np.testing.assert_array_equal(info["r2r_reward_input"], obs)


def test_env_method_passes_reward_through():
    env = Rank2RewardWrapper(gym.make("Pendulum-v1"), method="env")
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(1, np.float32))
    assert reward == info["env_reward"]


def test_wrong_observation_space_is_refused(pendulum_ranker, pendulum_disc):
    with pytest.raises(ValueError, match=r"shape \(4,\), the network was trained on \(3,\)"):
        Rank2RewardWrapper(gym.make("CartPole-v1"), pendulum_ranker, pendulum_disc)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        Rank2RewardVecWrapper(make_vec_env("CartPole-v1"), pendulum_ranker, pendulum_disc)
    dict_env = gym.wrappers.TransformObservation(
        gym.make("Pendulum-v1"), lambda o: {"state": o},
        gym.spaces.Dict({"state": gym.make("Pendulum-v1").observation_space}))
    with pytest.raises(ValueError, match="trained on plain arrays"):
        Rank2RewardWrapper(dict_env, pendulum_ranker, pendulum_disc)
    with pytest.raises(ValueError, match="reward_input_space"):
        Rank2RewardWrapper(gym.make("Pendulum-v1"), pendulum_ranker, pendulum_disc,
                           reward_input_fn=lambda env, obs: obs[:2], reward_input_space=gym.spaces.Box(-1, 1, (2,)))


def test_dict_observation_uses_the_ranker_key():
    trajs = [{"state": t} for t in ramp_trajectories(dim=3)]
    ranker, _ = fit_ranker(trajs, key="state", n_steps=5, progress_bar=False)
    disc = Discriminator.like(ranker)
    base = gym.make("Pendulum-v1")
    space = gym.spaces.Dict({"state": base.observation_space})
    env = Rank2RewardWrapper(gym.wrappers.TransformObservation(base, lambda o: {"state": o}, space), ranker, disc)
    env.reset(seed=0)
    obs, reward, *_ = env.step(env.action_space.sample())
    assert reward == pytest.approx(float(LearnedReward(ranker, disc)(obs["state"][None]).reward[0]), abs=1e-6)


def test_vec_wrapper_matches_gym_wrapper_including_terminal_states(pendulum_ranker, pendulum_disc):
    n_envs, steps = 3, 205  # crosses the 200-step time limit
    gym_wrapped = DummyVecEnv([lambda: Rank2RewardWrapper(gym.make("Pendulum-v1"), pendulum_ranker, pendulum_disc)
                               for _ in range(n_envs)])
    vec_wrapped = Rank2RewardVecWrapper(make_vec_env("Pendulum-v1", n_envs=n_envs), pendulum_ranker, pendulum_disc)
    for venv in (gym_wrapped, vec_wrapped):
        venv.seed(0)
        venv.reset()
    rng = np.random.default_rng(0)
    saw_done = False
    for _ in range(steps):
        actions = rng.uniform(-2, 2, size=(n_envs, 1)).astype(np.float32)
        gym_wrapped.step_async(actions)
        vec_wrapped.step_async(actions)
        _, r_gym, d_gym, i_gym = gym_wrapped.step_wait()
        _, r_vec, d_vec, i_vec = vec_wrapped.step_wait()
        np.testing.assert_allclose(r_gym, r_vec, atol=1e-5)
        np.testing.assert_array_equal(d_gym, d_vec)
        saw_done |= d_vec.any()
        for a, b in zip(i_gym, i_vec, strict=True):
            assert a["env_reward"] == pytest.approx(b["env_reward"])
    assert saw_done


def test_vec_wrapper_refuses_to_sit_above_vecnormalize(pendulum_ranker, pendulum_disc):
    with pytest.raises(ValueError, match="inside VecNormalize"):
        Rank2RewardVecWrapper(VecNormalize(make_vec_env("Pendulum-v1")), pendulum_ranker, pendulum_disc)


def test_method_or_alpha_beside_a_ready_reward_is_refused(pendulum_ranker, pendulum_disc):
    reward = LearnedReward(pendulum_ranker, pendulum_disc)
    with pytest.raises(ValueError, match="method and alpha cannot be given with reward="):
        Rank2RewardWrapper(gym.make("Pendulum-v1"), reward=reward, alpha=0.1)
    with pytest.raises(ValueError, match="method and alpha cannot be given with reward="):
        Rank2RewardVecWrapper(make_vec_env("Pendulum-v1"), reward=reward, method="gail")
    assert Rank2RewardWrapper(gym.make("Pendulum-v1"), reward=reward).reward_fn is reward
