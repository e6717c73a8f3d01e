"""rl-zoo3 integration: a real ``python -m rl_zoo3.train`` run from a hyperparameter file."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.save_util import load_from_pkl

from sb3_rank2reward import Discriminator, LearnedReward, Ranker, fit_ranker
from sb3_rank2reward.experts import collect_pendulum_demos
from sb3_rank2reward.zoo import Rank2RewardZooWrapper, ZooDiscriminatorCallback, expand_path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "zoo" / "hyperparams" / "sac_pendulum_r2r.yml"
WRAPPER = "sb3_rank2reward.zoo.Rank2RewardZooWrapper"
CALLBACK = "sb3_rank2reward.zoo.ZooDiscriminatorCallback"


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    """A tiny ranker and the expert states, saved as the docs' commands save them."""
    torch.set_num_threads(1)
    folder = tmp_path_factory.mktemp("zoo")
    states = collect_pendulum_demos(4, seed=0)["states"]
    ranker, _ = fit_ranker(states, n_steps=30, hidden_sizes=(32, 32), progress_bar=False)
    ranker.save(folder / "ranker")
    (folder / "demos").mkdir()
    for i, trajectory in enumerate(states):
        np.save(folder / "demos" / f"pendulum_{i:04d}.states.npy", trajectory)
    return folder


def _config(saved: Path, save_dir: Path) -> dict:
    """The example's hyperparameters, made tiny, with the paths pointing at ``saved`` and ``save_dir``."""
    config = yaml.safe_load(EXAMPLE.read_text())
    params = config["Pendulum-v1"]
    (wrapper,) = params["env_wrapper"]
    (callback,) = params["callback"]
    assert set(wrapper) == {WRAPPER} and set(callback) == {CALLBACK}, "the example no longer uses the zoo classes"
    wrapper[WRAPPER]["ranker_dir"] = str(saved / "ranker")
    callback[CALLBACK].update(expert="${R2R_ZOO_TEST}/demos", save_dir=str(save_dir), train_freq=250,
                              gradient_steps=5, batch_size=64, verbose=1)
    params.update(n_envs=2, learning_starts=100, batch_size=64, buffer_size=10_000)
    return config


@pytest.mark.parametrize("vec_env", ["dummy", "subproc"])
def test_zoo_train_uses_fresh_learned_rewards(saved, tmp_path, vec_env):
    conf = tmp_path / "hyperparams.yml"
    conf.write_text(yaml.safe_dump(_config(saved, tmp_path / "disc")))
    logs = tmp_path / "logs"
    env = {**os.environ, "R2R_ZOO_TEST": str(saved), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", "Pendulum-v1", "-conf", str(conf),
               "-n", "700", "--num-threads", "1", "--seed", "3", "-f", str(logs), "--save-replay-buffer",
               "--verbose", "0", "--vec-env", vec_env]
    # evaluation once, in-process (each subprocess costs seconds): the eval env is wrapped too
    command += ["--eval-freq", "500", "--eval-episodes", "1"] if vec_env == "dummy" else ["--eval-freq", "-1"]
    result = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, f"rl_zoo3.train failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    (run,) = (logs / "sac").glob("Pendulum-v1_*")

    # D was trained: the saved one differs from the fresh one every sub-environment started from
    ranker = Ranker.load(saved / "ranker")
    disc = Discriminator.load(tmp_path / "disc")
    fresh = Discriminator.like(ranker, seed=0)
    changed = [not torch.equal(a, b) for a, b in zip(disc.state_dict().values(), fresh.state_dict().values(),
                                                      strict=True)]
    assert any(changed), "the discriminator was never updated"
    updates = [line for line in result.stdout.splitlines() if line.startswith("[r2r]") and "D update" in line]
    assert len(updates) == 2, f"expected D updates at steps 250 and 500, got {updates}"

    # every reward the agent saw is the current learned reward of the stored next state, in both sub-envs: the
    # 200 steps after the last D update (at 500) were scored by the wrappers' own copies of D (env 1's, and with
    # subprocesses both, hold the weights the callback pushed)
    buffer = load_from_pkl(run / "replay_buffer.pkl")
    assert buffer.n_envs == 2 and buffer.pos == 350, f"unexpected buffer: {buffer.n_envs} envs, pos {buffer.pos}"
    next_obs = buffer.next_observations[: buffer.pos].reshape(-1, 3)
    expected = LearnedReward(ranker, disc, method="rank2reward", alpha=1.0)(next_obs).reward
    stored = buffer.rewards[: buffer.pos].reshape(-1)
    np.testing.assert_allclose(stored, expected, atol=1e-5)

    # ... and not the environment's: the monitors (inside the wrapper) logged Pendulum's own returns
    for monitor in run.glob("*.monitor.csv"):
        returns = np.loadtxt(monitor, delimiter=",", skiprows=2, usecols=0, ndmin=1)
        assert len(returns) >= 1 and np.all(returns < 0), f"{monitor}: no Pendulum episode logged"
    first_episode_learned = buffer.rewards[:200, 0].sum()
    first_episode_true = np.loadtxt(run / "0.monitor.csv", delimiter=",", skiprows=2, usecols=0, ndmin=1)[0]
    assert abs(first_episode_learned - first_episode_true) > 1.0, "the agent trained on the environment's reward"

    if vec_env == "dummy":  # the evaluation ran on the wrapped eval env
        evaluations = np.load(run / "evaluations.npz")
        assert evaluations["results"].size >= 1 and np.all(np.isfinite(evaluations["results"]))


def test_eval_return_is_the_environment_return(saved):
    """rl-zoo3's eval env is wrapped too; its Monitor sits inside the wrapper, so evaluation reports true returns."""
    torch.set_num_threads(1)
    env = make_vec_env("Pendulum-v1", n_envs=1, seed=0, wrapper_class=Rank2RewardZooWrapper,
                       wrapper_kwargs={"ranker_dir": str(saved / "ranker")})
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [16]}, seed=0)
    true, learned = [], []

    def record(local_vars: dict, _globals: dict) -> None:
        true.append(local_vars["info"]["env_reward"])
        learned.append(float(local_vars["reward"]))

    returns, _ = evaluate_policy(model, env, n_eval_episodes=1, return_episode_rewards=True, callback=record)
    assert returns[0] == pytest.approx(sum(true), rel=1e-5)
    assert abs(returns[0] - sum(learned)) > 1.0


def test_wrapper_loads_saved_models_and_checks_paths(saved, monkeypatch):
    torch.set_num_threads(1)
    monkeypatch.setenv("R2R_ZOO_TEST", str(saved))
    ranker = Ranker.load(saved / "ranker")
    disc = Discriminator.like(ranker, seed=5)
    disc.save(saved / "disc_seed5")
    env = Rank2RewardZooWrapper(gym.make("Pendulum-v1"), ranker_dir="$R2R_ZOO_TEST/ranker",
                                disc_dir="${R2R_ZOO_TEST}/disc_seed5", alpha=0.5)
    for a, b in zip(env.reward_fn.disc.state_dict().values(), disc.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert env.reward_fn.alpha == 0.5
    fresh = [Rank2RewardZooWrapper(gym.make("Pendulum-v1"), ranker_dir=str(saved / "ranker")) for _ in range(2)]
    first, second = (w.reward_fn.disc for w in fresh)
    assert first is not second, "each sub-environment holds its own discriminator"
    assert all(torch.equal(a, b) for a, b in zip(first.state_dict().values(), second.state_dict().values(),
                                                  strict=True)), "fresh discriminators must start equal"
    with pytest.raises(ValueError, match="needs ranker_dir"):
        Rank2RewardZooWrapper(gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="not set"):
        expand_path("$R2R_ZOO_UNSET_VARIABLE/ranker")
    with pytest.raises(FileNotFoundError, match="expert data"):
        ZooDiscriminatorCallback(str(saved / "missing"))
    callback = ZooDiscriminatorCallback("${R2R_ZOO_TEST}/demos", train_freq=100)
    assert len(callback.expert_source) == 4 and callback.train_freq == 100


def test_a_save_dir_that_would_lose_files_is_refused_before_training(tmp_path):
    from sb3_rank2reward.experts import collect_pendulum_demos
    from sb3_rank2reward.zoo import ZooDiscriminatorCallback

    np.savez(tmp_path / "demos.npz", *collect_pendulum_demos(2, seed=0)["states"])
    (tmp_path / "videos").mkdir()
    (tmp_path / "videos" / "clip.mp4").write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=r"holds clip\.mp4"):
        ZooDiscriminatorCallback(str(tmp_path / "demos.npz"), save_dir=str(tmp_path / "videos"))
