"""Learning check (slow, run in CI): rewards learned from 20 expert demos teach SAC to swing up the pendulum."""

import multiprocessing as mp

import pytest
import torch

from sb3_rank2reward.demo import gap_closed, reference_returns, train_pendulum

SEEDS = (0, 1, 2)


def _train(seed: int):
    torch.set_num_threads(1)  # one process per core
    return train_pendulum("rank2reward", seed=seed, steps=8000, n_demos=20, n_eval_episodes=10)


@pytest.mark.slow
def test_rank2reward_closes_half_the_gap_on_each_of_three_seeds():
    reference = reference_returns(10)
    assert reference["expert"] > reference["random"] + 500, "the expert must be far better than random"
    with mp.get_context("spawn").Pool(2) as pool:
        results = pool.map(_train, SEEDS)
    gaps = [gap_closed(r.mean_return, reference) for r in results]
    print({"reference": reference, "returns": [r.mean_return for r in results], "gap_closed": gaps})
    assert all(gap >= 0.5 for gap in gaps), f"gap closed per seed: {gaps}"


def test_the_demo_leaves_no_folder_in_the_temp_directory(tmp_path, monkeypatch):
    """SB3's default logger makes an empty ``SB3-<time>`` folder in the temp directory at every ``learn``."""
    import tempfile

    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    result = train_pendulum("rank2reward", seed=0, steps=150, n_demos=2, n_eval_episodes=1)
    assert result.steps == 150 and list(tmp_path.glob("SB3-*")) == []
