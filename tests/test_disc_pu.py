"""D as a positive-unlabeled classifier: what it changes on the policy's states, and where it is refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from sb3_rank2reward import Discriminator, DiscriminatorCallback
from sb3_rank2reward.discriminator import DiscriminatorTrainer, pu_risks
from sb3_rank2reward.networks import NetworkConfig
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.training import TrainConfig
from tests.conftest import one_error

EXPERT, NEAR, MID, FAR = 2.0, 2.6, 0.0, -2.0  # cluster centres: NEAR is expert-like, but apart from the expert
NEAR_SHARE = 0.3  # of the policy's states


def cluster(rng: np.random.Generator, n: int, centre: float) -> np.ndarray:
    return (rng.normal(size=(n, 4)) * 0.3 + centre).astype(np.float32)


def median_logits(pu_prior: float, steps: int = 1000) -> dict[str, float]:
    """
    A D trained on expert states against a policy whose states are far from the expert's but for a 0.3 share
    that are close to them (a policy that has found the goal, in the expert's pose but not exactly); the median
    ``logit D`` at each cluster.
    """
    rng = np.random.default_rng(0)
    disc = Discriminator.from_expert([cluster(rng, 50, EXPERT)], hidden_sizes=(32, 32), seed=0)
    trainer = DiscriminatorTrainer(disc, pu_prior=pu_prior, seed=0)
    near = round(64 * NEAR_SHARE)
    for _ in range(steps):
        stats = trainer.step(cluster(rng, 64, EXPERT),
                             np.concatenate([cluster(rng, 64 - near, FAR), cluster(rng, near, NEAR)]))
    assert ("pu_negative_risk" in stats) == (pu_prior > 0)
    with torch.no_grad():
        return {name: float(np.median(disc.score(cluster(rng, 500, centre)).numpy()))
                for name, centre in (("expert", EXPERT), ("near", NEAR), ("mid", MID), ("far", FAR))}


def test_a_plain_d_punishes_the_expert_like_policy_states_most_and_a_pu_d_orders_them_toward_the_expert():
    plain = median_logits(0.0)
    # the saturation the option is there against: the states where the policy found the goal get less than
    # states halfway to it, which the policy never visited
    assert plain["near"] < plain["mid"] - 2 and plain["near"] < -4, plain
    for prior in (0.1, NEAR_SHARE):  # below the true share, and at it
        pu = median_logits(prior)
        assert pu["far"] < pu["mid"] < pu["near"], (prior, pu)
        assert pu["expert"] > 0 > pu["far"], (prior, pu)


def test_the_pu_risks_are_kiryo_et_al_s_with_the_logistic_loss():
    expert, unlabeled = torch.tensor([2.0, -1.0, 0.5]), torch.tensor([-3.0, 1.0])
    positive, negative = pu_risks(expert, unlabeled, 0.25)
    torch.testing.assert_close(positive, 0.25 * F.softplus(-expert).mean())
    torch.testing.assert_close(negative, F.softplus(unlabeled).mean() - 0.25 * F.softplus(expert).mean())


def test_where_the_negative_risk_falls_below_0_the_step_raises_it():
    rng = np.random.default_rng(0)
    disc = Discriminator.from_expert([cluster(rng, 50, EXPERT)], hidden_sizes=(32, 32), seed=0)
    plain = DiscriminatorTrainer(disc, seed=0)
    expert, policy = cluster(rng, 64, EXPERT), cluster(rng, 64, FAR)
    for _ in range(300):  # a D sure of both clusters: with a large prior its negative risk is below 0
        plain.step(expert, policy)
    pu = DiscriminatorTrainer(disc, pu_prior=0.9, learning_rate=1e-3, seed=0)
    before = pu.step(expert, policy)["pu_negative_risk"]
    after = pu.step(expert, policy)["pu_negative_risk"]
    assert before < 0 and after > before


@pytest.mark.parametrize("prior", [-0.1, 1.0, float("nan"), True, "0.5"])
def test_a_prior_outside_0_to_1_is_refused(prior):
    disc = Discriminator(NetworkConfig(InputSpec((3,), "vector"), hidden_sizes=(8,)))
    with pytest.raises(ValueError, match=r"pu_prior must be a number in \[0, 1\)"):
        DiscriminatorTrainer(disc, pu_prior=prior)
    with pytest.raises(ValueError, match=r"pu_prior must be a number in \[0, 1\)"):
        DiscriminatorCallback(np.zeros((10, 3), np.float32), pu_prior=prior)


def test_pu_is_refused_with_mixup_and_for_a_goal_conditioned_d():
    disc = Discriminator(NetworkConfig(InputSpec((3,), "vector"), hidden_sizes=(8,)))
    with pytest.raises(ValueError, match="do not go together"):
        DiscriminatorTrainer(disc, pu_prior=0.2, use_mixup=True)
    with pytest.raises(ValueError, match="do not go together"):
        DiscriminatorCallback(np.zeros((10, 3), np.float32), pu_prior=0.2, use_mixup=True)
    with pytest.raises(ValueError, match="disc_pu_prior and disc_mixup do not go together"):
        TrainConfig(env="reach-v3", out="run", ranker="r", disc_mixup=True, disc_pu_prior=0.2)
    goal = Discriminator(NetworkConfig(InputSpec((3,), "vector", goal=True), hidden_sizes=(8,)))
    DiscriminatorTrainer(goal)  # a plain goal-conditioned D: fine
    with pytest.raises(ValueError, match="counterfactual negatives are known negatives"):
        DiscriminatorTrainer(goal, pu_prior=0.2)


def test_a_bad_prior_is_one_error_line(tmp_path, capsys):
    err = one_error(capsys, ["train", "--env", "Pendulum-v1", "--out", str(tmp_path / "run"), "--ranker", str(tmp_path),
                             "--disc-pu-prior", "1.5"])
    assert "--disc-pu-prior must be a number in [0, 1), not 1.5" in err
    assert not (tmp_path / "run").exists()
