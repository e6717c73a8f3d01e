"""A camera ranker split at its conv trunk: same scores, cached features beside the buffer, fresh rewards."""

import gc

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_rank2reward import Discriminator, DiscriminatorCallback, Ranker, fit_ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.overlap import overlapped
from sb3_rank2reward.ranker import with_goal
from sb3_rank2reward.training import TrainConfig
from sb3_rank2reward.training.run import TrainingRun
from sb3_rank2reward.trunk import can_split, split_ranker
from tests.conftest import ramp_images
from tests.test_freshness import angle_image, assert_fresh, check_before_every_gradient_step, pendulum_env, tiny


@pytest.fixture(scope="module")
def frames_and_ranker(pendulum_demos):
    frames = [np.stack([angle_image(s) for s in states]) for states in pendulum_demos["states"]]
    ranker, _ = fit_ranker(frames, n_steps=40, hidden_sizes=(16, 16), progress_bar=False)
    return frames, ranker


def test_split_ranker_scores_what_the_image_ranker_scores(tmp_path):
    frames = ramp_images(n=4, length=12, size=20)
    ranker, _ = fit_ranker(frames, n_steps=150, hidden_sizes=(16, 16), progress_bar=False)
    batch = np.concatenate(frames)
    exact = split_ranker(ranker, feature_dtype="float32")
    features = exact.input_encoder(batch)
    assert features.dtype == np.float32 and features.shape == (len(batch), *exact.spec.shape)
    np.testing.assert_allclose(exact.score(features).numpy(), ranker.score(batch).numpy(), atol=1e-5)
    half = split_ranker(ranker)
    features16 = half.input_encoder(batch)
    assert features16.dtype == np.float16
    np.testing.assert_array_equal(features16, features.astype(np.float16))
    np.testing.assert_allclose(half.score(features16).numpy(), ranker.score(batch).numpy(), atol=2e-2)
    assert half.score(features16).std() > 0.05, "a constant ranker would make the comparison vacuous"
    # the split ranker (and a D on its features) saves and loads with its trunk, and scores the same
    half.save(tmp_path / "split")
    loaded = Ranker.load(tmp_path / "split")
    np.testing.assert_array_equal(loaded.input_encoder(batch), features16)
    np.testing.assert_array_equal(loaded.score(features16).numpy(), half.score(features16).numpy())


def test_a_goal_conditioned_ranker_splits_into_a_head_on_both_feature_vectors(tmp_path):
    frames = ramp_images(n=4, length=12, size=20)
    goals = [np.full_like(t[-1], 40 * i) for i, t in enumerate(frames)]  # a goal image per video, not its end
    ranker, _ = fit_ranker(frames, goal="last-frame", n_steps=150, hidden_sizes=(16, 16), progress_bar=False)
    assert can_split(ranker)
    split = split_ranker(ranker, feature_dtype="float32")
    assert split.spec.goal and split.spec.kind == "vector"
    trunk = split.input_encoder
    # each frame with its goal image and with another video's: a head that mixed the halves up would differ
    pairs = np.concatenate([with_goal(t, g) for t in frames for g in goals])  # (n, 2, 20, 20, 3)
    features = trunk(pairs.reshape(-1, *pairs.shape[2:])).reshape(len(pairs), 2, -1)
    np.testing.assert_allclose(split.score(features).numpy(), ranker.score(pairs).numpy(), atol=1e-5)
    swapped = features[:, ::-1].copy()
    assert not np.allclose(split.score(swapped).numpy(), split.score(features).numpy(), atol=1e-3), \
        "frame and goal are told apart"
    half = split_ranker(ranker)  # float16 features, saved and loaded with its trunk
    half.save(tmp_path / "split")
    loaded = Ranker.load(tmp_path / "split")
    features16 = features.astype(np.float16)
    assert loaded.spec == half.spec and loaded.net.config.feature_clip is None
    np.testing.assert_array_equal(loaded.score(features16).numpy(), half.score(features16).numpy())
    np.testing.assert_allclose(half.score(features16).numpy(), ranker.score(pairs).numpy(), atol=2e-2)
    # a discriminator beside it reads the two feature vectors, and its expert states are features too
    assert Discriminator.like(split).config.hidden_sizes == (16, 16), "by default as wide as the ranker's own head"
    assert Discriminator.like(loaded).config.hidden_sizes == (16, 16), "also for a split ranker saved and loaded"
    disc = Discriminator.like(split, hidden_sizes=(16,))
    assert disc.spec.goal and disc.input_encoder is trunk and disc.net.head[0].in_features == 2 * features.shape[2]
    assert disc.probability(features).shape == (len(pairs),)


def test_only_plain_camera_rankers_are_split(pendulum_ranker):
    assert not can_split(pendulum_ranker)
    with pytest.raises(ValueError, match="HWC camera frames"):
        split_ranker(pendulum_ranker)


@pytest.mark.parametrize(("n_envs", "overlap"), [(1, False), (2, False), (1, True), (2, True)])
def test_cached_features_keep_every_reward_fresh_after_wraparound(frames_and_ranker, n_envs, overlap):
    """Also with overlapped stepping: the sub-environments' processes compute the features and rewards."""
    frames, image_ranker = frames_and_ranker
    ranker = split_ranker(image_ranker)
    trunk = ranker.input_encoder
    expert = [trunk(f) for f in frames]
    disc = Discriminator.like(ranker, hidden_sizes=(16, 16))
    env = pendulum_env(ranker, disc, n_envs=n_envs, reward_input_fn=lambda env, obs: trunk(angle_image(obs)[None])[0],
                       reward_input_space=gym.spaces.Box(-np.inf, np.inf, ranker.spec.shape, np.float16),
                       vec_env_cls=SubprocVecEnv if overlap else DummyVecEnv)
    model = (overlapped(SAC) if overlap else SAC)("MlpPolicy", env, buffer_size=120 // n_envs * n_envs, **tiny())
    callback = DiscriminatorCallback(expert, train_freq=40, gradient_steps=2, batch_size=32)
    # overlapped: checked where the deferred gradient steps really run, during the next step
    counter = check_before_every_gradient_step(model, callback, "_train_now" if overlap else "train")
    try:
        model.learn(400, callback=callback)
    finally:
        env.close()
    assert model.replay_buffer.full and callback.n_updates >= 5 and counter["train_calls"] > 50
    side = callback.reward_inputs
    assert side is not None and side.states.dtype == np.float16
    # the cached features are the trunk's features of each stored next state's frame, slot for slot
    next_obs = model.replay_buffer.next_observations
    for slot in (0, 7, len(next_obs) - 1):
        for env_index in range(n_envs):
            np.testing.assert_array_equal(side.states[slot, env_index],
                                          trunk(angle_image(next_obs[slot, env_index])[None])[0])
    assert assert_fresh(model, callback) == model.replay_buffer.buffer_size


@pytest.fixture(scope="module")
def camera_ranker(tmp_path_factory):
    """A ranker fitted with the CLI on rendered Pendulum videos (so ``train`` reads camera frames)."""
    pytest.importorskip("pygame")
    folder = tmp_path_factory.mktemp("camera")
    assert main(["record-demos", "--env", "pendulum", "--episodes", "2", "--size", "24", "--test-fraction", "0",
                 "--out", str(folder / "videos")]) == 0
    assert main(["fit-ranker", str(folder / "videos" / "train"), "--out", str(folder / "ranker"), "--steps", "2",
                 "--batch-size", "8", "--val-fraction", "0"]) == 0
    return folder / "ranker"


def test_training_run_splits_the_ranker_and_resumes_with_the_same_cached_features(camera_ranker, tmp_path):
    base = dict(env="Pendulum-v1", ranker=str(camera_ranker), out=str(tmp_path / "run"), learning_starts=40,
                eval_freq=1000, eval_episodes=1, max_episode_steps=30, disc_train_freq=40, disc_gradient_steps=2,
                checkpoint_freq=80, batch_size=16, disc_batch_size=16, net_arch=[16, 16], buffer_size=200)
    first = TrainingRun(TrainConfig(steps=100, **base))
    try:
        assert first.ranker.input_encoder is not None and first.ranker.input_encoder.config.kind == "conv_trunk"
        assert first.reward.disc.spec.kind == "vector", "D reads the trunk's features"
        first.train()
        saved = first.model.replay_buffer.pos
        cached = np.load(tmp_path / "run" / "checkpoint" / "callback" / "callback_arrays.npz")["reward_inputs"]
    finally:
        first.close()
    assert cached.dtype == np.float16 and np.abs(cached[:saved]).sum() > 0
    run = TrainingRun(TrainConfig(steps=140, **base), resume=True)
    try:
        run.train()
        callback_side = np.load(tmp_path / "run" / "checkpoint" / "callback" / "callback_arrays.npz")["reward_inputs"]
        np.testing.assert_array_equal(callback_side[:saved], cached[:saved])
        # and the features written after resuming come from the same trunk: recompute one from its frame
        env = run.env.envs[0]
        env.reset(seed=3)
        _, _, _, _, info = env.step(env.action_space.sample())
        trunk = run.ranker.input_encoder  # rebuilt on resume: the one the checkpoint's D was saved with
        disc = Discriminator.load(tmp_path / "run" / "checkpoint" / "disc")
        assert disc.input_encoder is not None and disc.input_encoder.config.sha256 == trunk.config.sha256
        frame = env.render()
        assert info["r2r_reward_input"].dtype == np.float16
        np.testing.assert_array_equal(info["r2r_reward_input"], trunk(frame[None])[0])
    finally:
        run.close()


def test_frames_option_keeps_a_cnn_discriminator(camera_ranker, tmp_path):
    config = TrainConfig(env="Pendulum-v1", ranker=str(camera_ranker), out=str(tmp_path / "run"), steps=1,
                         disc_input="frames")
    run = TrainingRun(config)
    try:
        assert run.ranker.input_encoder is None and run.reward.disc.spec.kind == "image"
    finally:
        run.close()
    with pytest.raises(ValueError, match="disc_input"):
        TrainConfig(env="Pendulum-v1", ranker=str(camera_ranker), out=str(tmp_path / "r2"), disc_input="pixels")


def test_resuming_with_other_discriminator_inputs_is_refused_unless_they_are_the_checkpoint_s(camera_ranker, tmp_path):
    """Also a run directory written by a version whose D read frames where this one's reads trunk features (it
    recorded disc_input "trunk"): resumed with --disc-input frames, it goes on with its own D."""
    out = tmp_path / "run"
    base = dict(env="Pendulum-v1", ranker=str(camera_ranker), out=str(out), learning_starts=20, eval_freq=1000,
                eval_episodes=1, max_episode_steps=30, disc_train_freq=20, disc_gradient_steps=1, checkpoint_freq=40,
                batch_size=8, disc_batch_size=8, net_arch=[8], buffer_size=100, steps=40)
    run = TrainingRun(TrainConfig(disc_input="frames", **base))
    try:
        run.train()
    finally:
        run.close()
    config_file = out / "config.json"
    config_file.write_text(config_file.read_text().replace('"disc_input": "frames"', '"disc_input": "trunk"'))
    with pytest.raises(ValueError, match=r"checkpoint's discriminator takes .*kind='image'.*--disc-input frames"):
        TrainingRun(TrainConfig(**{**base, "steps": 80}), resume=True)
    saved = Discriminator.load(out / "checkpoint" / "disc")
    run = TrainingRun(TrainConfig(**{**base, "steps": 80, "disc_input": "frames"}), resume=True)
    try:
        assert run.resuming and run.reward.disc.spec == saved.spec
        for name, weight in saved.state_dict().items():
            np.testing.assert_array_equal(run.reward.disc.state_dict()[name].numpy(), weight.numpy())
        run.train()
    finally:
        run.close()
    assert '"disc_input": "frames"' in config_file.read_text(), "the config says what the run reads now"


def test_metaworld_renders_without_reflections():
    pytest.importorskip("metaworld")
    import mujoco

    from sb3_rank2reward.envs.metaworld import make_metaworld_env

    env = make_metaworld_env("reach-v3", size=32)
    try:
        viewer = env.unwrapped.mujoco_renderer._get_viewer("rgb_array")
        assert viewer.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] == 0
        env.reset()
        assert env.render().any()
    finally:
        env.close()
        del env
        gc.collect()  # before another test makes a rendering env


@pytest.mark.parametrize("dtype", ["float16", "float32"])
@pytest.mark.parametrize("clip", [None, 3.0])
def test_vector_encoder_with_identity_statistics_only_converts_and_clips(dtype, clip):
    """D's input beside a split ranker: mean 0, std 1; the fast path gives what standardising would, and leaves
    the caller's batch as it was."""
    import torch

    from sb3_rank2reward.networks import VectorEncoder
    from sb3_rank2reward.spaces import InputSpec

    encoder = VectorEncoder(InputSpec((6,), "vector"), clip=clip)
    batch = torch.as_tensor(np.linspace(-8, 8, 24, dtype=dtype).reshape(4, 6))
    kept = batch.clone()
    expected = batch.float() if clip is None else batch.float().clamp(-clip, clip)
    out = encoder(batch)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, expected, rtol=0, atol=0)
    torch.testing.assert_close(batch, kept, rtol=0, atol=0)
    assert out.data_ptr() != batch.data_ptr(), "the caller's batch is not handed back"
    encoder.set_statistics(np.random.default_rng(0).normal(2.0, 3.0, (50, 6)))  # the standardising path again
    standardised = (batch.float() - encoder.mean) / encoder.std
    expected = standardised if clip is None else standardised.clamp(-clip, clip)
    torch.testing.assert_close(encoder(batch), expected)


@pytest.mark.parametrize("training", [True, False])
def test_scoring_leaves_a_model_in_its_mode(training):
    from sb3_rank2reward.networks import NetworkConfig
    from sb3_rank2reward.spaces import InputSpec

    disc = Discriminator(NetworkConfig(InputSpec((5,), "vector"), hidden_sizes=(8,)))
    disc.train(training)
    seen = []
    disc.net.register_forward_hook(lambda module, args, out: seen.append(module.training))
    disc.score(np.zeros((3, 5), np.float32))
    assert seen == [False], "scored in eval mode"
    assert all(module.training == training for module in disc.modules())
    if training:  # mixed modes come back as they were, layer by layer
        disc.net.head.eval()
        disc.score(np.zeros((3, 5), np.float32))
        assert disc.training and disc.net.training and not disc.net.head.training


def test_a_large_buffer_with_a_wide_head_on_the_trunk_s_features_gets_the_narrow_head_note(pendulum_ranker):
    from sb3_rank2reward.training.run import LARGE_BUFFER, fresh_reward_note

    frames = ramp_images(n=2, length=6, size=20)
    ranker, _ = fit_ranker(frames, n_steps=2, hidden_sizes=(16, 16), progress_bar=False)
    split = split_ranker(ranker)
    wide, narrow = Discriminator.like(split, hidden_sizes=(256, 256)), Discriminator.like(split, hidden_sizes=(16, 256))
    note = fresh_reward_note(wide, LARGE_BUFFER)
    assert note is not None and "--disc-hidden-sizes 16 256" in note and "256 wide" in note
    assert fresh_reward_note(wide, LARGE_BUFFER - 1) is None, "a small buffer relabels cheaply"
    assert fresh_reward_note(narrow, 1_000_000) is None
    assert fresh_reward_note(Discriminator.like(pendulum_ranker), 1_000_000) is None, "D on states: no trunk"
    assert fresh_reward_note(None, 1_000_000) is None
