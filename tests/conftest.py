"""Shared fixtures: small synthetic and Pendulum expert data, and quickly trained networks."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from sb3_rank2reward import Discriminator, fit_ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.experts import collect_pendulum_demos

if os.environ.get("PYTEST_XDIST_WORKER"):
    # one thread per worker process: two workers with two threads each on two cores run many times slower
    torch.set_num_threads(1)


def one_error(capsys, argv):
    """Run ``sb3-r2r ARGV``, expect one ``error:`` line (exit code 2, no traceback), and return it."""
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"sb3-r2r {argv[0]}: error:") and len(err.strip().splitlines()) == 1, err
    return err


def ramp_trajectories(n: int = 8, length: int = 30, dim: int = 3, seed: int = 0) -> list[np.ndarray]:
    """Trajectories whose first feature rises from 0 to 1 (plus noise): progress is easy to read off."""
    rng = np.random.default_rng(seed)
    trajs = []
    for _ in range(n):
        states = rng.normal(0, 0.05, size=(length, dim)).astype(np.float32)
        states[:, 0] += np.linspace(0, 1, length, dtype=np.float32)
        trajs.append(states)
    return trajs


def ramp_images(n: int = 4, length: int = 12, size: int = 16, channels_last: bool = True) -> list[np.ndarray]:
    """Image trajectories whose brightness rises over time."""
    trajs = []
    for i in range(n):
        levels = np.linspace(10, 240, length) + i
        frames = np.ones((length, size, size, 3), dtype=np.float32) * levels[:, None, None, None]
        frames = frames.astype(np.uint8)
        trajs.append(frames if channels_last else frames.transpose(0, 3, 1, 2).copy())
    return trajs


@pytest.fixture(scope="session", autouse=True)
def sb3_log_folder(tmp_path_factory):
    """SB3's default logger makes a folder in the temp directory at each ``learn``: keep them in pytest's."""
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3_logs"))


@pytest.fixture(scope="session")
def pendulum_demos() -> dict:
    return collect_pendulum_demos(6, seed=1000)


@pytest.fixture(scope="session")
def pendulum_ranker(pendulum_demos):
    ranker, _ = fit_ranker(pendulum_demos["states"], n_steps=300, hidden_sizes=(32, 32), progress_bar=False)
    return ranker


@pytest.fixture()
def pendulum_disc(pendulum_ranker) -> Discriminator:
    return Discriminator.like(pendulum_ranker, seed=0)
