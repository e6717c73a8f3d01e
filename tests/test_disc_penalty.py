"""D's gradient penalty: what it holds D to, where it is refused, and that a resumed run keeps its draws."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

from sb3_rank2reward import Discriminator, DiscriminatorCallback, Rank2RewardWrapper
from sb3_rank2reward.discriminator import DiscriminatorTrainer
from sb3_rank2reward.networks import NetworkConfig
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.training import TrainConfig
from tests.conftest import one_error


def clusters(rng: np.random.Generator, n: int, centre: float) -> np.ndarray:
    return (rng.normal(size=(n, 4)) + centre).astype(np.float32)


def trained_disc(grad_penalty: float, steps: int = 1500) -> tuple[Discriminator, np.random.Generator]:
    rng = np.random.default_rng(0)
    disc = Discriminator.from_expert([clusters(rng, 50, 2.0)], hidden_sizes=(32, 32), seed=0)
    trainer = DiscriminatorTrainer(disc, grad_penalty=grad_penalty, seed=0)
    for _ in range(steps):
        stats = trainer.step(clusters(rng, 64, 2.0), clusters(rng, 64, -2.0))
    assert ("grad_penalty" in stats) == (grad_penalty > 0)
    return disc, rng


def logits(disc: Discriminator, states: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return disc.score(states).numpy()


def logit_change_per_unit_distance(disc: Discriminator, expert: np.ndarray, policy: np.ndarray) -> float:
    """Median over pairs of |logit(e) - logit(p)| / |f(e) - f(p)|, f the head's input (the standardised state)."""
    with torch.no_grad():
        distance = (disc.net.head_input(torch.as_tensor(expert)) - disc.net.head_input(torch.as_tensor(policy)))
    change = np.abs(logits(disc, expert) - logits(disc, policy))
    return float(np.median(change / distance.norm(dim=1).numpy()))


def test_the_gradient_penalty_keeps_logit_d_about_1_lipschitz_between_expert_and_policy_states():
    plain, rng = trained_disc(0.0)
    penalised, _ = trained_disc(10.0)
    expert, policy = clusters(rng, 256, 2.0), clusters(rng, 256, -2.0)
    for disc in (plain, penalised):  # both still tell the clusters apart
        assert (logits(disc, expert) > 0).mean() > 0.95 and (logits(disc, policy) < 0).mean() > 0.95
    assert logit_change_per_unit_distance(penalised, expert, policy) < 1.1
    # without it the logits run on, steeper than the penalty allows (the saturation it is there against)
    assert logit_change_per_unit_distance(plain, expert, policy) > 1.5


@pytest.mark.parametrize("weight", [-1.0, float("nan"), float("inf"), True, "1"])
def test_a_penalty_weight_that_is_not_a_finite_number_of_at_least_0_is_refused(weight):
    disc = Discriminator(NetworkConfig(InputSpec((3,), "vector"), hidden_sizes=(8,)))
    with pytest.raises(ValueError, match="grad_penalty must be a finite number of at least 0"):
        DiscriminatorTrainer(disc, grad_penalty=weight)


def test_a_penalty_is_refused_for_a_discriminator_with_a_cnn_of_its_own():
    disc = Discriminator(NetworkConfig(InputSpec((16, 16, 3), "image", layout="hwc"), hidden_sizes=(8,)))
    DiscriminatorTrainer(disc)  # no penalty: fine
    with pytest.raises(ValueError, match=r"encoder is fixed .* trains a CNN of its own"):
        DiscriminatorTrainer(disc, grad_penalty=1.0)
    with pytest.raises(ValueError, match="disc_grad_penalty needs disc_input 'trunk'"):
        TrainConfig(env="reach-v3", out="run", ranker="r", disc_input="frames", disc_grad_penalty=1.0)


def test_a_bad_penalty_weight_is_one_error_line(tmp_path, capsys):
    err = one_error(capsys, ["train", "--env", "Pendulum-v1", "--out", str(tmp_path / "run"), "--ranker", str(tmp_path),
                             "--disc-grad-penalty", "-1"])
    assert "--disc-grad-penalty must be a finite number of at least 0, not -1.0" in err
    assert not (tmp_path / "run").exists()


def test_a_resumed_callback_continues_the_trainers_draws(tmp_path, pendulum_ranker, pendulum_demos):
    """Mixup's weights and the penalty's points come from the trainer's generator: a resumed run goes on with it."""
    env = Rank2RewardWrapper(gym.make("Pendulum-v1"), pendulum_ranker, Discriminator.like(pendulum_ranker))
    model = SAC("MlpPolicy", env, buffer_size=1000, learning_starts=50, batch_size=32, policy_kwargs={"net_arch": [16]},
                seed=0)
    settings = dict(train_freq=100, gradient_steps=2, batch_size=32, use_mixup=True, grad_penalty=1.0)
    first = DiscriminatorCallback(pendulum_demos["states"], **settings)
    model.learn(200, callback=first)
    assert first.trainer is not None and first.n_updates == 2
    drawn = first.trainer.generator.get_state()
    assert not torch.equal(drawn, torch.Generator().manual_seed(0).get_state())  # the updates drew from it
    first.save_state(tmp_path)
    second = DiscriminatorCallback(pendulum_demos["states"], resume_from=tmp_path, **settings)
    model.learn(10, callback=second, reset_num_timesteps=False)  # too few steps for another update
    assert second.trainer is not None and second.n_updates == 2
    assert torch.equal(second.trainer.generator.get_state(), drawn)
