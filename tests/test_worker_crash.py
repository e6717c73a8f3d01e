"""A sub-environment that raises or dies in ``sb3-r2r train --vec-env subproc``: a clear error, a whole checkpoint."""

import json

import numpy as np
import pytest
from stable_baselines3 import SAC

from sb3_rank2reward import Discriminator
from sb3_rank2reward.cli import main
from sb3_rank2reward.experts import collect_pendulum_demos
from sb3_rank2reward.training.checkpoint import BUFFER_FILE, DISC_DIR, MODEL_FILE

TINY = ["--steps", "400", "--n-envs", "2", "--vec-env", "subproc", "--learning-starts", "10",
        "--eval-freq", "1000", "--eval-episodes", "1", "--max-episode-steps", "50", "--disc-train-freq", "20",
        "--disc-gradient-steps", "1", "--checkpoint-freq", "20", "--batch-size", "8", "--disc-batch-size", "8",
        "--net-arch", "8", "--verbose", "0"]


@pytest.fixture(scope="module")
def state_ranker(tmp_path_factory):
    folder = tmp_path_factory.mktemp("crash")
    demos = collect_pendulum_demos(3, seed=1000)
    np.savez(folder / "demos.npz", **{f"t{i}": s for i, s in enumerate(demos["states"])})
    assert main(["fit-ranker", str(folder / "demos.npz"), "--out", str(folder / "ranker"), "--steps", "5",
                 "--val-fraction", "0"]) == 0
    return folder / "ranker"


@pytest.mark.parametrize(("env_id", "message"), [
    ("FailingPendulum-v0", "sub-environment 1 of 2 (tests.crash_env:FailingPendulum-v0) raised RuntimeError: the "
                           "simulator lost its connection (in step, at"),
    ("DyingPendulum-v0", "sub-environment 1 of 2 (tests.crash_env:DyingPendulum-v0) died with exit code 3"),
])
def test_a_crashing_worker_names_the_sub_environment_and_keeps_the_checkpoint(state_ranker, tmp_path, capsys,
                                                                              env_id, message):
    out = tmp_path / "run"
    code = main(["train", "--env", f"tests.crash_env:{env_id}", "--ranker", str(state_ranker), "--out", str(out),
                 *TINY])
    err = capsys.readouterr().err
    assert code == 2, err
    line = next(line for line in err.splitlines() if "error:" in line)
    assert line.startswith("sb3-r2r train: error: ") and message in line
    assert "Traceback" not in err.split(line)[-1]
    checkpoint = out / "checkpoint"
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "no half-written checkpoint left"
    model = SAC.load(checkpoint / MODEL_FILE)
    assert 20 <= model.num_timesteps < 2 * 31, "the last checkpoint before the crash (30 steps of each env)"
    model.load_replay_buffer(checkpoint / BUFFER_FILE)
    assert model.replay_buffer.size() * 2 == model.num_timesteps
    assert Discriminator.load(checkpoint / DISC_DIR).spec.shape == (3,)
    assert json.loads((checkpoint / "callback" / "callback.json").read_text())["n_updates"] >= 1
