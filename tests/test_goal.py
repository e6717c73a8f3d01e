"""Goal conditioning (the paper's Ego4D setting): ranker and discriminator take a state and a goal."""

import json

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env

from sb3_rank2reward import Discriminator, DiscriminatorCallback, Rank2RewardVecWrapper, Rank2RewardWrapper, fit_ranker
from sb3_rank2reward.analysis.reward_curves import reward_curves
from sb3_rank2reward.cli import main
from sb3_rank2reward.discriminator import ExpertSampler
from sb3_rank2reward.ranker import with_goal
from sb3_rank2reward.video import write_video
from tests.test_freshness import assert_fresh, check_before_every_gradient_step, tiny
from tests.test_video import moving_square


def reaching_trajectories(n: int = 12, length: int = 20, seed: int = 0) -> list[np.ndarray]:
    """Points moving from the origin to a goal in a random direction: progress depends on the goal."""
    rng = np.random.default_rng(seed)
    trajs = []
    for _ in range(n):
        angle = rng.uniform(0, 2 * np.pi)
        goal = np.array([np.cos(angle), np.sin(angle), 0.0], np.float32)
        steps = np.linspace(0, 1, length, dtype=np.float32)[:, None]
        trajs.append(steps * goal + rng.normal(0, 0.02, (length, 3)).astype(np.float32))
    return trajs


def test_goal_conditioned_ranker_tells_true_from_counterfactual_goals():
    ranker, metrics = fit_ranker(reaching_trajectories(n=40), goal="last-frame", n_steps=800, learning_rate=1e-3,
                                 progress_bar=False)
    assert ranker.spec.goal and ranker.spec.input_shape == (2, 3)
    assert metrics["train_voc_mean"] > 0.9
    held_out = reaching_trajectories(n=10, seed=7)
    result = reward_curves(ranker, held_out, [f"t{i}" for i in range(10)])
    assert result["summary"]["voc_mean"] > 0.8
    assert result["summary"]["goal_auc"] > 0.7
    with pytest.raises(ValueError, match=r"expects \(2, 3\) \(state and goal stacked\)"):
        ranker.score(held_out[0])
    assert with_goal(held_out[0]).shape == (20, 2, 3)


def test_expert_sampler_counterfactual_goals_come_from_other_trajectories():
    trajs = reaching_trajectories(n=3)
    disc = Discriminator.like(fit_ranker(trajs, goal="last-frame", n_steps=2, progress_bar=False)[0])
    sampler = ExpertSampler(trajs, disc.spec)
    rng = np.random.default_rng(0)
    goals = {tuple(t[-1]) for t in trajs}
    positives, negatives = sampler.positives(64, rng), sampler.counterfactuals(64, rng)
    for batch, own in ((positives, True), (negatives, False)):
        for state, goal in batch:
            home = next(t for t in trajs if (t == state).all(axis=1).any())
            assert tuple(goal) in goals and (tuple(goal) == tuple(home[-1])) == own
    with pytest.raises(ValueError, match="at least two expert trajectories"):
        ExpertSampler(trajs[:1], disc.spec)


def learn_with_goals(trajs, ranker, disc, steps: int, buffer_size: int, **goal_kwargs):
    """SAC on Pendulum (2 envs) with a goal-conditioned reward, freshness asserted before every gradient step."""
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0, wrapper_class=Rank2RewardWrapper,
                       wrapper_kwargs=dict(ranker=ranker, disc=disc, **goal_kwargs))
    model = SAC("MlpPolicy", env, buffer_size=buffer_size, **tiny())
    callback = DiscriminatorCallback(trajs, train_freq=40, gradient_steps=2, batch_size=32)
    check_before_every_gradient_step(model, callback)
    model.learn(steps, callback=callback)
    return model, callback


def test_goal_conditioned_rank2reward_stays_fresh(pendulum_demos):
    trajs = pendulum_demos["states"]
    ranker, _ = fit_ranker(trajs, goal="last-frame", n_steps=50, hidden_sizes=(16,), progress_bar=False)
    disc = Discriminator.like(ranker)
    upright = np.array([1.0, 0.0, 0.0], np.float32)
    with pytest.raises(ValueError, match="pass goal="):
        Rank2RewardWrapper(gym.make("Pendulum-v1"), ranker, disc)
    with pytest.raises(ValueError, match="goal-conditioned"):
        Rank2RewardVecWrapper(make_vec_env("Pendulum-v1"), ranker, disc)
    model, callback = learn_with_goals(trajs, ranker, disc, 300, buffer_size=100, goal=upright)
    assert callback.reward_inputs is not None and callback.n_updates >= 3
    stored = callback.reward_inputs.slots(slice(0, 100))
    assert (stored[:, :, 1] == upright).all(), "the goal is read back with each state"
    assert callback.reward_inputs.n_goals == 1, "and kept once"
    assert_fresh(model, callback)


def test_cli_goal_conditioned_fit_and_eval(tmp_path, capsys):
    for i in range(4):
        write_video(tmp_path / "videos" / f"clip_{i}.mp4", moving_square(length=10, offset=3 * i))
    out = tmp_path / "ranker"
    assert main(["fit-ranker", str(tmp_path / "videos"), "--out", str(out), "--steps", "20", "--goal", "last-frame",
                 "--val-fraction", "0"]) == 0
    assert main(["eval-ranker", str(out), str(tmp_path / "videos")]) == 0
    assert "goal AUC" in capsys.readouterr().out
    summary = json.loads((out / "eval" / "summary.json").read_text())["summary"]
    assert 0.0 <= summary["goal_auc"] <= 1.0


class EpisodeGoals:
    """A goal per episode (a new direction at each reset), as a goal image of each task variation would be."""

    def __init__(self) -> None:
        self.given: list[np.ndarray] = []
        self.closed = False

    def __call__(self, env: gym.Env) -> np.ndarray:
        angle = 0.7 * len(self.given)
        self.given.append(np.array([np.cos(angle), np.sin(angle), 0.0], np.float32))
        return self.given[-1]

    def close(self) -> None:
        self.closed = True


def test_a_goal_per_episode_is_set_at_reset_stored_with_each_state_and_kept_fresh(pendulum_demos):
    trajs = pendulum_demos["states"]
    ranker, _ = fit_ranker(trajs, goal="last-frame", n_steps=50, hidden_sizes=(16,), progress_bar=False)
    disc = Discriminator.like(ranker)
    goals = EpisodeGoals()
    # Pendulum's episodes are 200 steps: 2 episodes in each of 2 envs, a buffer of 200 per env that wraps
    model, callback = learn_with_goals(trajs, ranker, disc, 700, buffer_size=400, goal_fn=goals)
    env = model.get_env()
    assert model.replay_buffer.full, "the buffer has wrapped"
    assert callback.n_updates >= 5 and len(goals.given) >= 4
    stored_goals = callback.reward_inputs.slots(slice(None))[:, :, 1]  # (steps, envs, 3): each state's goal
    given = {tuple(g) for g in goals.given}
    assert {tuple(g) for g in stored_goals.reshape(-1, 3)} <= given, "every stored goal is one that was given"
    for i in range(2):  # one goal per episode: within an env, the goal changes only where an episode starts
        changes = np.flatnonzero((np.diff(stored_goals[:, i], axis=0) != 0).any(axis=1))
        assert 1 <= len(changes) <= 2
    for wrapper in env.envs:
        assert tuple(wrapper.goal) in given, "the wrapper's goal is the one its last reset was given"
    assert_fresh(model, callback)
    env.close()
    assert goals.closed, "closing the wrapper closes its goal_fn"


def test_goal_fn_is_refused_where_it_cannot_apply(pendulum_demos, pendulum_ranker):
    trajs = pendulum_demos["states"]
    ranker, _ = fit_ranker(trajs, goal="last-frame", n_steps=2, hidden_sizes=(16,), progress_bar=False)
    disc = Discriminator.like(ranker)
    with pytest.raises(ValueError, match="not both"):
        Rank2RewardWrapper(gym.make("Pendulum-v1"), ranker, disc, goal=trajs[0][-1], goal_fn=EpisodeGoals())
    with pytest.raises(ValueError, match="not goal-conditioned"):
        Rank2RewardWrapper(gym.make("Pendulum-v1"), pendulum_ranker, method="ranking_only", goal_fn=EpisodeGoals())
    env = Rank2RewardWrapper(gym.make("Pendulum-v1"), ranker, disc, goal_fn=EpisodeGoals())
    assert not env.reward_input_is_observation
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(env.action_space.sample())
    env.reset(seed=0)
    env.step(env.action_space.sample())
    wrong = Rank2RewardWrapper(gym.make("Pendulum-v1"), ranker, disc, goal_fn=lambda env: np.zeros(5, np.float32))
    with pytest.raises(ValueError, match="goal"):
        wrong.reset(seed=0)


def _goal_inputs(buffer_size: int, n_envs: int, dtype: type = np.float32):
    from stable_baselines3.common.buffers import ReplayBuffer

    from sb3_rank2reward.buffers import RewardInputBuffer
    from sb3_rank2reward.spaces import InputSpec

    box = gym.spaces.Box(-1, 1, (2,))
    buffer = ReplayBuffer(buffer_size, box, box, n_envs=n_envs)
    return buffer, RewardInputBuffer(buffer, InputSpec((3,), "vector", goal=True), dtype=dtype)


def _fill(buffer, inputs, steps: int, rng: np.random.Generator, longest: int = 9) -> np.ndarray:
    """Episodes of random lengths (1 to ``longest`` steps) per env, each its own goal; returns the inputs stacked."""
    n_envs = buffer.n_envs
    reference = np.zeros((buffer.buffer_size, n_envs, 2, 3), np.float32)
    goals = rng.normal(size=(n_envs, 3)).astype(np.float32)
    left = rng.integers(1, longest + 1, size=n_envs)
    for _ in range(steps):
        step = [np.stack([rng.normal(size=3).astype(np.float32), goals[e]]) for e in range(n_envs)]
        reference[buffer.pos] = np.stack(step)
        inputs.add(buffer.pos, step)
        buffer.pos = (buffer.pos + 1) % buffer.buffer_size
        buffer.full = buffer.full or buffer.pos == 0
        left -= 1
        for e in np.flatnonzero(left == 0):  # a new episode, a new goal
            goals[e], left[e] = rng.normal(size=3), rng.integers(1, longest + 1)
    return reference


@pytest.mark.parametrize(("n_envs", "longest"), [(1, 9), (2, 9), (2, 2)])
def test_goal_inputs_keep_each_goal_once_and_read_back_as_stored(n_envs, longest):
    """Goals are kept once per episode in a table that drops unused goals: what is read back is what was added,
    through many wraps of the buffer, and the table stays within twice the goals the buffer still refers to."""
    buffer, inputs = _goal_inputs(50 * n_envs, n_envs)  # SB3 divides the size among the envs: 50 slots
    rng = np.random.default_rng(n_envs)
    reference = _fill(buffer, inputs, 1000, rng, longest)  # 20 wraps, 200 to 670 episodes per env
    np.testing.assert_array_equal(inputs.slots(slice(None)), reference)
    slots, envs = rng.integers(0, buffer.buffer_size, 300), rng.integers(0, n_envs, 300)
    np.testing.assert_array_equal(inputs.at(slots, envs), reference[slots, envs])
    live = len(np.unique(reference[:, :, 1].reshape(-1, 3), axis=0))
    # unused goals are dropped when the table is full, and it grows only while more than half is in use
    assert inputs.n_goals <= len(inputs.goals) <= max(4 * live, inputs.FIRST_GOAL_ROWS)
    assert inputs.n_goals < 1000 * n_envs / (longest + 1) / 2, "far fewer goals kept than there were episodes"
    assert (len(inputs.goals) > inputs.FIRST_GOAL_ROWS) == (longest == 2), "grown where episodes are short"
    assert inputs.transition_bytes == 3 * 4 + 8, "a state and a goal index per transition"


def test_goal_inputs_survive_a_checkpoint_and_load_from_stacked_checkpoints():
    buffer, inputs = _goal_inputs(40, 2)
    reference = _fill(buffer, inputs, 130, np.random.default_rng(0))
    for arrays in (inputs.arrays(), {"reward_inputs": reference}):  # this version's files, and stacked ones
        restored = _goal_inputs(40, 2)[1]
        restored.buffer = buffer
        restored.load_arrays(arrays, where="ckpt")
        np.testing.assert_array_equal(restored.slots(slice(None)), reference)
        # the run goes on: the next steps of the same episodes share the goals already kept
        before = restored.n_goals
        restored.add(buffer.pos, list(reference[(buffer.pos - 1) % buffer.buffer_size]))
        assert restored.n_goals == before
    with pytest.raises(ValueError, match=r"ckpt: saved reward_inputs have shape \(20, 2, 3\), this run's buffer "
                                         r"needs \(20, 2, 2, 3\)"):
        _goal_inputs(40, 2)[1].load_arrays({"reward_inputs": reference[:, :, 0]}, where="ckpt")


def test_a_resumed_goal_run_reads_back_the_same_states_and_goals_and_stays_fresh(tmp_path, pendulum_demos):
    trajs = pendulum_demos["states"]
    ranker, _ = fit_ranker(trajs, goal="last-frame", n_steps=50, hidden_sizes=(16,), progress_bar=False)
    disc = Discriminator.like(ranker)
    model, first = learn_with_goals(trajs, ranker, disc, 500, buffer_size=400, goal_fn=EpisodeGoals())
    assert model.replay_buffer.full and first.reward_inputs is not None and first.reward_inputs.n_goals >= 3
    kept = first.reward_inputs.slots(slice(None))
    first.save_state(tmp_path)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    resumed_disc = Discriminator.like(ranker)
    resumed_disc.load_state_dict(disc.state_dict())
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=1, wrapper_class=Rank2RewardWrapper,
                       wrapper_kwargs=dict(ranker=ranker, disc=resumed_disc, goal_fn=EpisodeGoals()))
    model = SAC("MlpPolicy", env, buffer_size=400, **tiny())
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    model.num_timesteps = 500
    second = DiscriminatorCallback(trajs, train_freq=40, gradient_steps=2, batch_size=32, resume_from=tmp_path)
    check_before_every_gradient_step(model, second)
    model.learn(1, callback=second, reset_num_timesteps=False)  # restores the inputs; one step overwrites one slot
    restored = second.reward_inputs.slots(slice(None))
    slot = (model.replay_buffer.pos - 1) % model.replay_buffer.buffer_size
    np.testing.assert_array_equal(np.delete(restored, slot, axis=0), np.delete(kept, slot, axis=0))
    model.learn(200, callback=second, reset_num_timesteps=False)
    assert second.n_updates > first.n_updates
    assert_fresh(model, second)


@pytest.mark.parametrize("kind", ["vector", "image"])
def test_scores_with_shared_goals_equal_those_of_the_stacked_inputs(kind):
    """The relabel encodes each goal once and projects it with its half of the head's first layer: the logits
    (of a discriminator, and of a ranker with its offset) are those of the states and goals stacked."""
    from sb3_rank2reward import Ranker
    from sb3_rank2reward.networks import NetworkConfig
    from sb3_rank2reward.spaces import InputSpec

    rng = np.random.default_rng(0)
    if kind == "vector":
        spec = InputSpec((40,), "vector", goal=True)
        states, goals = rng.normal(size=(700, 40)).astype(np.float32), rng.normal(size=(5, 40)).astype(np.float32)
    else:
        spec = InputSpec((16, 16, 3), "image", layout="hwc", goal=True)
        states = rng.integers(0, 256, (300, 16, 16, 3), dtype=np.uint8)
        goals = rng.integers(0, 256, (5, 16, 16, 3), dtype=np.uint8)
    config = NetworkConfig(spec, hidden_sizes=(32, 32))
    ranker = Ranker(config)
    ranker.offset.fill_(0.7)
    index = rng.integers(0, 5, len(states))
    for model in (Discriminator(config), ranker):
        stacked = model.score(np.stack([states, goals[index]], axis=1))
        shared = model.score_with_goals(states, goals, index)
        np.testing.assert_allclose(shared.numpy(), stacked.numpy(), rtol=0, atol=1e-5)
        assert stacked.abs().max() > 0.01, "logits that could differ"
