import numpy as np
import pytest
import torch
import torch.nn.functional as F

from sb3_rank2reward import Discriminator, LearnedReward
from sb3_rank2reward.reward import LOGIT_CLIP
from sb3_rank2reward.spaces import InputSpec


@pytest.fixture()
def states(pendulum_demos):
    return pendulum_demos["states"][1]


def expected_parts(ranker, disc, states):
    u = ranker.score(states).clamp(-LOGIT_CLIP, LOGIT_CLIP)
    d = disc.score(states).clamp(-LOGIT_CLIP, LOGIT_CLIP)
    return F.logsigmoid(u).numpy(), d.numpy(), torch.sigmoid(d).numpy()


@pytest.mark.parametrize("alpha", [0.0, 0.5, 2.0])
def test_rank2reward_formula(pendulum_ranker, pendulum_disc, states, alpha):
    log_p, logit_d, _ = expected_parts(pendulum_ranker, pendulum_disc, states)
    terms = LearnedReward(pendulum_ranker, pendulum_disc, alpha=alpha)(states)
    np.testing.assert_allclose(terms.reward, log_p + alpha * logit_d, atol=1e-6)
    np.testing.assert_allclose(terms.ranking_term, log_p, atol=1e-6)
    np.testing.assert_allclose(terms.disc_term, logit_d, atol=1e-6)
    assert terms.reward.dtype == np.float32 and terms.reward.shape == (len(states),)


def test_baselines(pendulum_ranker, pendulum_disc, states):
    log_p, logit_d, d = expected_parts(pendulum_ranker, pendulum_disc, states)
    np.testing.assert_allclose(LearnedReward(pendulum_ranker, None, "ranking_only")(states).reward, log_p, atol=1e-6)
    np.testing.assert_allclose(LearnedReward(None, pendulum_disc, "gail")(states).reward, d, atol=1e-6)
    np.testing.assert_allclose(LearnedReward(None, pendulum_disc, "airl")(states).reward, logit_d, atol=1e-6)
    assert not LearnedReward(None, None, "env").is_learned


def test_missing_networks_and_unknown_method(pendulum_ranker, pendulum_disc):
    with pytest.raises(ValueError, match="needs a ranker"):
        LearnedReward(None, pendulum_disc, "rank2reward")
    with pytest.raises(ValueError, match="needs a discriminator"):
        LearnedReward(pendulum_ranker, None, "airl")
    with pytest.raises(ValueError, match="method must be one of"):
        LearnedReward(pendulum_ranker, pendulum_disc, "vail")
    other = Discriminator.from_expert([np.zeros((4, 5), np.float32)])
    with pytest.raises(ValueError, match="discriminator takes"):
        LearnedReward(pendulum_ranker, other)


def test_terms_are_clipped(pendulum_ranker, pendulum_disc):
    with torch.no_grad():
        pendulum_disc.net.head[-1].bias.fill_(1e4)
        pendulum_ranker_offset = pendulum_ranker.offset.clone()
        pendulum_ranker.offset.fill_(1e4)
    try:
        terms = LearnedReward(pendulum_ranker, pendulum_disc)(np.zeros((3, 3), np.float32))
    finally:
        pendulum_ranker.offset.copy_(pendulum_ranker_offset)
    np.testing.assert_allclose(terms.disc_term, LOGIT_CLIP, rtol=1e-6)
    np.testing.assert_allclose(terms.ranking_term, np.log(1e-5), rtol=1e-4)
    assert np.isfinite(terms.reward).all()


def test_one_forward_pass_per_network(pendulum_ranker, pendulum_disc, states, monkeypatch):
    calls = []
    for model in (pendulum_ranker, pendulum_disc):
        original = model.net.forward
        monkeypatch.setattr(model.net, "forward", lambda x, f=original: calls.append(len(x)) or f(x))
    LearnedReward(pendulum_ranker, pendulum_disc)(states)
    assert calls == [len(states), len(states)]


def test_disc_logit_floor(pendulum_ranker, pendulum_disc, states):
    log_p, logit_d, _ = expected_parts(pendulum_ranker, pendulum_disc, states)
    floor = float(np.median(logit_d))  # half of the states below it, half above
    floored = np.maximum(logit_d, floor)
    assert (logit_d < floor).any() and (logit_d > floor).any()
    terms = LearnedReward(pendulum_ranker, pendulum_disc, alpha=0.5, disc_logit_floor=floor)(states)
    np.testing.assert_allclose(terms.disc_term, floored, atol=1e-6)
    np.testing.assert_allclose(terms.reward, log_p + 0.5 * floored, atol=1e-6)
    gail = LearnedReward(None, pendulum_disc, "gail", disc_logit_floor=floor)(states)
    np.testing.assert_allclose(gail.reward, torch.sigmoid(torch.from_numpy(floored)).numpy(), atol=1e-6)
    for bad in (LOGIT_CLIP, -20.0, float("nan")):
        with pytest.raises(ValueError, match="disc_logit_floor must lie in"):
            LearnedReward(pendulum_ranker, pendulum_disc, disc_logit_floor=bad)


def test_networks_passed_the_wrong_way_round_are_refused(pendulum_ranker, pendulum_disc):
    with pytest.raises(TypeError, match=r"ranker must be a Ranker, got Discriminator \(were ranker and disc swapped"):
        LearnedReward(pendulum_disc, pendulum_ranker)
    with pytest.raises(TypeError, match="disc must be a Discriminator, got Ranker"):
        LearnedReward(None, pendulum_ranker, "gail")


@pytest.mark.parametrize("alpha", [float("nan"), float("inf"), -float("inf")])
def test_an_alpha_that_is_not_finite_is_refused(pendulum_ranker, pendulum_disc, alpha):
    with pytest.raises(ValueError, match=f"alpha must be a finite number, not {alpha}"):
        LearnedReward(pendulum_ranker, pendulum_disc, alpha=alpha)


def test_empty_batches_tensors_and_single_states(pendulum_ranker, pendulum_disc, states):
    reward = LearnedReward(pendulum_ranker, pendulum_disc)
    empty = reward(np.zeros((0, 3), np.float32))
    assert empty.reward.shape == empty.ranking_term.shape == empty.disc_term.shape == (0,)
    np.testing.assert_allclose(reward(torch.from_numpy(states)).reward, reward(states).reward, atol=1e-6)
    with pytest.raises(ValueError, match=r"shape \(5,\) per state, the network expects \(3,\)"):
        reward(torch.zeros(2, 5))
    with pytest.raises(ValueError, match="NaN"):
        reward(torch.full((2, 3), float("nan")))
    with pytest.raises(ValueError, match=r"one state of shape \(3,\): add a batch axis"):
        reward(states[0])


def test_a_goal_spec_reads_a_batch_of_two_states_as_a_shape_error_not_as_one_state():
    """For a goal spec one input is (state, goal) stacked, shape (2, 3): two states without goals must not be
    taken for one input lacking its batch axis (stacking them as told would read state 1 as the goal)."""
    spec = InputSpec((3,), "vector", goal=True)
    with pytest.raises(ValueError, match=r"expects \(2, 3\) \(state and goal stacked\)"):
        spec.check_batch(np.zeros((2, 3), np.float32))
    spec.check_batch(np.zeros((1, 2, 3), np.float32))
