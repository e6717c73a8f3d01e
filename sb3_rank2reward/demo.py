"""The built-in default job: Pendulum expert demos -> ranker -> SAC on the learned reward -> true-return report."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import HumanOutputFormat, Logger

from sb3_rank2reward.callbacks import DiscriminatorCallback
from sb3_rank2reward.discriminator import Discriminator
from sb3_rank2reward.experts.pendulum import PendulumExpert, collect_pendulum_demos
from sb3_rank2reward.ranker import Ranker, fit_ranker
from sb3_rank2reward.wrappers import Rank2RewardWrapper

ENV_ID = "Pendulum-v1"
DEMO_SEED = 1_000  # expert demos start from these reset seeds...
EVAL_SEED = 10_000  # ...and evaluation episodes from these, so that they never overlap


@dataclass
class PendulumResult:
    """True environment return of one trained agent over the evaluation episodes."""

    method: str
    seed: int
    steps: int
    mean_return: float
    std_return: float
    seconds: float


def evaluate_true_return(
    policy: Callable[[np.ndarray], np.ndarray], n_episodes: int = 10, seed: int = EVAL_SEED
) -> np.ndarray:
    """
    Returns of the environment's own reward, one per episode, from fixed start states.

    :param policy: ``f(obs) -> action``
    :param n_episodes: how many episodes
    :param seed: episode ``i`` starts from ``reset(seed=seed + i)``
    """
    env = gym.make(ENV_ID)
    returns = []
    for i in range(n_episodes):
        obs, _ = env.reset(seed=seed + i)
        env.action_space.seed(seed + i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return np.array(returns)


def reference_returns(n_episodes: int = 10) -> dict[str, float]:
    """Mean true return of a uniformly random policy and of the scripted expert on the evaluation episodes."""
    space = gym.make(ENV_ID).action_space
    space.seed(0)
    return {
        "random": float(evaluate_true_return(lambda obs: space.sample(), n_episodes).mean()),
        "expert": float(evaluate_true_return(PendulumExpert(), n_episodes).mean()),
    }


def pendulum_ranker(n_demos: int = 20, n_steps: int = 3000, seed: int = 0, loss: str = "bce") -> tuple[Ranker, list]:
    """Expert demos and a ranker fitted on them (states, not frames)."""
    demos = collect_pendulum_demos(n_demos, seed=DEMO_SEED)
    ranker, _ = fit_ranker(demos["states"], loss=loss, n_steps=n_steps, seed=seed, progress_bar=False)
    return ranker, demos["states"]


def train_pendulum(
    method: str = "rank2reward",
    seed: int = 0,
    steps: int = 8000,
    alpha: float = 1.0,
    n_demos: int = 20,
    ranker_loss: str = "bce",
    disc_train_freq: int = 1000,
    n_eval_episodes: int = 10,
    verbose: int = 0,
    ranker_steps: int = 3000,
) -> PendulumResult:
    """
    Train SAC on Pendulum with a reward learned from expert demos, then measure its true return.

    :param method: the reward (see :data:`~sb3_rank2reward.reward.METHODS`)
    :param seed: seeds the ranker, the discriminator and SAC
    :param steps: environment steps of SAC
    :param alpha: weight of the discriminator term
    :param n_demos: expert demos
    :param ranker_loss: ``"bce"`` or ``"bt"``
    :param disc_train_freq: environment steps between discriminator updates
    :param n_eval_episodes: evaluation episodes
    :param verbose: SAC's verbosity
    :param ranker_steps: training steps of the ranker
    """
    start = time.perf_counter()
    torch.manual_seed(seed)
    ranker, expert_states = pendulum_ranker(n_demos, n_steps=ranker_steps, seed=seed, loss=ranker_loss)
    disc = Discriminator.like(ranker, seed=seed)
    env = Rank2RewardWrapper(gym.make(ENV_ID), ranker, disc, method=method, alpha=alpha)
    # small networks: Pendulum needs no more, and SAC's gradient step is what costs time here
    model = SAC("MlpPolicy", env, learning_rate=1e-3, policy_kwargs=dict(net_arch=[64, 64]), seed=seed,
                verbose=verbose)
    # SB3's default logger makes an empty folder in the temp directory per run, even with nothing to log
    model.set_logger(Logger(None, [HumanOutputFormat(sys.stdout)] if verbose else []))
    callback = DiscriminatorCallback(expert_states, train_freq=disc_train_freq, seed=seed)
    model.learn(steps, callback=callback)
    returns = evaluate_true_return(lambda obs: model.predict(obs, deterministic=True)[0], n_eval_episodes)
    return PendulumResult(method, seed, steps, float(returns.mean()), float(returns.std()),
                          time.perf_counter() - start)


def gap_closed(mean_return: float, reference: dict[str, float]) -> float:
    """Share of the random-to-expert gap in true return that an agent closes (1 = expert level)."""
    return (mean_return - reference["random"]) / (reference["expert"] - reference["random"])


def result_row(result: PendulumResult, reference: dict[str, float]) -> dict:
    """
    One run's result with its share of the random-to-expert gap closed.

    :param result: the run's result
    :param reference: the random policy's and the expert's returns (:func:`reference_returns`)
    """
    return {**asdict(result), "gap_closed": gap_closed(result.mean_return, reference)}
