"""SBX's JAX learners (the ``[sbx]`` extra, installed by ``[test]``) with the wrapper and the callback unchanged:
fresh rewards before every gradient step (a wrapped buffer, several sub-environments, overlapped stepping),
``train --algo sbx-...`` with checkpoints and resumption, and JAX pinned to the threads asked for."""

import json
import subprocess
import sys

import numpy as np
import pytest
from stable_baselines3.common.vec_env import SubprocVecEnv

from sb3_rank2reward import DiscriminatorCallback, ScoredReplayBuffer, overlapped
from sb3_rank2reward.cli import main
from sb3_rank2reward.training import TrainConfig
from sb3_rank2reward.training.learners import SBX_ALGOS, learner_class
from sb3_rank2reward.training.run import TrainingRun

from .test_freshness import assert_fresh, check_before_every_gradient_step, pendulum_env, tiny
from .test_train import TINY, read_rows, state_ranker  # noqa: F401  (a fixture)

sbx = pytest.importorskip("sbx", reason="SBX is the [sbx] extra; `./run test` installs it with [test]")


@pytest.mark.parametrize("n_envs", [1, 4])
def test_sbx_sac_trains_on_the_current_reward_after_the_buffer_wraps(pendulum_ranker, pendulum_disc,
                                                                     pendulum_demos, n_envs):
    env = pendulum_env(pendulum_ranker, pendulum_disc, n_envs=n_envs)
    model = sbx.SAC("MlpPolicy", env, buffer_size=120 // n_envs * n_envs, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, gradient_steps=2, batch_size=32)
    counter = check_before_every_gradient_step(model, callback)
    model.learn(400, callback=callback)
    assert model.replay_buffer.full, "the test must cover a buffer that has wrapped around"
    assert callback.n_updates >= 5 and counter["train_calls"] > 50
    assert assert_fresh(model, callback) == model.replay_buffer.buffer_size
    # what SBX's gradient step samples (one call for all its steps) is the current reward
    batch = model.replay_buffer.sample(64)
    expected = callback.reward_fn(batch.next_observations.numpy()).reward
    np.testing.assert_allclose(batch.rewards.numpy().ravel(), expected, atol=1e-5)


def test_sbx_sac_draws_batches_scored_with_the_current_reward(pendulum_ranker, pendulum_disc, pendulum_demos):
    from .test_scored_sampling import check_every_batch

    env = pendulum_env(pendulum_ranker, pendulum_disc, n_envs=2)
    model = sbx.SAC("MlpPolicy", env, buffer_size=200, replay_buffer_class=ScoredReplayBuffer, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=40, gradient_steps=2, batch_size=32,
                                     freshness="sample")
    seen = check_every_batch(model, callback)
    model.learn(500, callback=callback)
    assert model.replay_buffer.full and callback.n_updates >= 5 and seen["batches"] > 50


@pytest.mark.parametrize("algo", ["TQC", "CrossQ"])
def test_other_sbx_learners_train_on_the_current_reward(pendulum_ranker, pendulum_disc, pendulum_demos, algo):
    model = getattr(sbx, algo)("MlpPolicy", pendulum_env(pendulum_ranker, pendulum_disc), buffer_size=100, **tiny())
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=30, gradient_steps=2, batch_size=32)
    counter = check_before_every_gradient_step(model, callback)
    model.learn(200, callback=callback)
    assert model.replay_buffer.full and callback.n_updates >= 3 and counter["train_calls"] > 50
    assert_fresh(model, callback)


def test_overlapped_sbx_sac_with_subprocess_envs_stays_fresh(pendulum_ranker, pendulum_disc, pendulum_demos):
    env = pendulum_env(pendulum_ranker, pendulum_disc, n_envs=2, vec_env_cls=SubprocVecEnv)
    try:
        model = overlapped(sbx.SAC)("MlpPolicy", env, buffer_size=100, **tiny())
        assert type(model).__name__ == "OverlappedSAC"
        callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=30, gradient_steps=2, batch_size=32,
                                         reward_fn=env.get_attr("reward_fn")[0])
        # the deferred gradient steps run inside the next env step: freshness is checked right before each
        counter = check_before_every_gradient_step(model, callback, method="_train_now")
        model.learn(240, callback=callback)
        assert model.replay_buffer.full and callback.n_updates >= 3 and counter["train_calls"] > 50
        assert_fresh(model, callback)
    finally:
        env.close()


@pytest.mark.parametrize("algo", SBX_ALGOS)
def test_train_with_an_sbx_learner_checkpoints_and_resumes(state_ranker, tmp_path, algo):  # noqa: F811
    out = tmp_path / "run"
    args = ["train", "--env", "Pendulum-v1", "--ranker", str(state_ranker), "--algo", algo, "--out", str(out), *TINY]
    assert main(args) == 0
    assert [r["timesteps"] for r in read_rows(out)] == ["120.0", "240.0"]
    saved = json.loads((out / "checkpoint" / "callback" / "callback.json").read_text())
    longer = [*args, "--resume"]
    longer[longer.index("--steps") + 1] = "360"
    assert main(longer) == 0, "a finished run goes on to a larger budget from its last checkpoint"
    assert [r["timesteps"] for r in read_rows(out)] == ["120.0", "240.0", "360.0"]
    resumed = json.loads((out / "checkpoint" / "callback" / "callback.json").read_text())
    assert resumed["n_updates"] == saved["n_updates"] + 2
    assert json.loads((out / "result.json").read_text())["config"]["algo"] == algo


def test_a_resumed_sbx_run_trains_on_the_current_reward(state_ranker, tmp_path):  # noqa: F811
    base = dict(env="Pendulum-v1", ranker=str(state_ranker), out=str(tmp_path / "run"), algo="sbx-sac",
                learning_starts=60, eval_freq=1000, eval_episodes=1, max_episode_steps=40, disc_train_freq=60,
                disc_gradient_steps=3, checkpoint_freq=100, batch_size=32, disc_batch_size=32, net_arch=[32, 32])
    first = TrainingRun(TrainConfig(steps=150, **base))
    first.train()
    first.close()
    run = TrainingRun(TrainConfig(steps=200, **base), resume=True)
    try:
        assert type(run.model).__module__.startswith("sbx") and run.model.num_timesteps == 150
        run.train()
        assert run.disc_callback.n_updates == 3
        buffer = run.model.replay_buffer
        expected = run.reward(buffer.next_observations[: buffer.pos].reshape(-1, 3)).reward
        # the last transition of a rollout is scored by the wrapper with the D of that step
        np.testing.assert_allclose(buffer.rewards[: buffer.pos - 1, 0], expected[:-1], atol=1e-5)
    finally:
        run.close()


def test_sbx_learner_classes_and_the_error_without_sbx(monkeypatch):
    assert learner_class("sbx-sac") is sbx.SAC and learner_class("sbx-crossq") is sbx.CrossQ
    assert learner_class("sbx-tqc", overlap=True).__name__ == "OverlappedTQC"
    monkeypatch.setitem(sys.modules, "sbx", None)  # as if not installed: importing it raises ImportError
    with pytest.raises(ValueError, match=r"--algo sbx-sac needs SBX .*pip install 'sb3-rank2reward\[sbx\]'"):
        learner_class("sbx-sac")


THREADS = """
import os, sys
from sb3_rank2reward.training.learners import set_jax_threads
assert set_jax_threads(int(sys.argv[1]))
import jax.numpy as jnp
(jnp.ones((64, 64)) @ jnp.ones((64, 64))).block_until_ready()
names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
print(sum(name.startswith("tf_XLAEigen") for name in names))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="counts threads in /proc")
@pytest.mark.parametrize("threads", [1, 2])
def test_jax_is_pinned_to_the_threads_asked_for(threads):
    env = {k: v for k, v in __import__("os").environ.items() if k != "NPROC"}
    out = subprocess.run([sys.executable, "-c", THREADS, str(threads)], capture_output=True, text=True, env=env,
                         check=True)
    assert int(out.stdout.strip().splitlines()[-1]) == threads, out.stderr


def test_threads_for_a_jax_already_started_are_refused_with_a_warning(monkeypatch):
    import jax.numpy as jnp

    from sb3_rank2reward.training.learners import set_jax_threads

    jnp.ones(1).block_until_ready()
    monkeypatch.delenv("NPROC", raising=False)
    with pytest.warns(UserWarning, match="JAX has started already"):
        assert not set_jax_threads(1)
    with pytest.raises(ValueError, match="at least 1"):
        set_jax_threads(0)
