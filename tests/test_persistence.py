import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

from sb3_rank2reward import Discriminator, DiscriminatorCallback, LearnedReward, Rank2RewardWrapper, Ranker, fit_ranker
from tests.conftest import ramp_images, ramp_trajectories


@pytest.mark.parametrize("loss", ["bce", "bt"])
def test_reloaded_models_give_identical_rewards(tmp_path, loss):
    ranker, _ = fit_ranker(ramp_trajectories(), loss=loss, n_steps=30, progress_bar=False)
    disc = Discriminator.like(ranker, seed=1)
    ranker.save(tmp_path / "ranker")
    disc.save(tmp_path / "disc")
    ranker2, disc2 = Ranker.load(tmp_path / "ranker"), Discriminator.load(tmp_path / "disc")
    assert ranker2.loss == loss and ranker2.spec == ranker.spec
    states = ramp_trajectories(seed=3)[0]
    a, b = LearnedReward(ranker, disc)(states), LearnedReward(ranker2, disc2)(states)
    assert np.array_equal(a.reward, b.reward), "bit for bit"
    assert sorted(p.name for p in (tmp_path / "ranker").iterdir()) == ["config.json", "weights.pt"]
    assert json.loads((tmp_path / "ranker" / "config.json").read_text())["kind"] == "ranker"


def test_image_ranker_roundtrip(tmp_path):
    ranker, _ = fit_ranker(ramp_images(), n_steps=5, hidden_sizes=(8,), progress_bar=False)
    ranker.save(tmp_path / "r")
    frames = ramp_images()[0]
    assert torch.equal(Ranker.load(tmp_path / "r").score(frames), ranker.score(frames))


def test_weights_are_plain_tensors_loadable_with_weights_only(tmp_path):
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=5, progress_bar=False)
    ranker.save(tmp_path / "r")
    state = torch.load(tmp_path / "r" / "weights.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())


def test_save_replaces_atomically_and_failed_save_keeps_the_old_one(tmp_path, monkeypatch):
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=5, progress_bar=False)
    target = tmp_path / "ranker"
    ranker.save(target)
    before = (target / "weights.pt").read_bytes()

    def broken_save(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        ranker.save(target)
    assert (target / "weights.pt").read_bytes() == before, "the saved ranker is untouched"
    assert [p.name for p in tmp_path.iterdir()] == ["ranker"], "no temporary directory is left behind"
    monkeypatch.undo()
    ranker.save(target)  # replacing an existing directory works
    assert [p.name for p in tmp_path.iterdir()] == ["ranker"]


def test_loading_bad_directories_names_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"config\.json is missing"):
        Ranker.load(tmp_path / "nothing")
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=5, progress_bar=False)
    ranker.save(tmp_path / "r")
    with pytest.raises(ValueError, match="holds a 'ranker', not a 'discriminator'"):
        Discriminator.load(tmp_path / "r")
    (tmp_path / "r" / "weights.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"weights\.pt cannot be read"):
        Ranker.load(tmp_path / "r")
    ranker.save(tmp_path / "r")
    (tmp_path / "r" / "config.json").write_text("{broken")
    with pytest.raises(ValueError, match=r"config\.json is not valid JSON"):
        Ranker.load(tmp_path / "r")


def test_an_empty_weights_file_says_so(tmp_path):
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=2, progress_bar=False)
    ranker.save(tmp_path / "r")
    (tmp_path / "r" / "weights.pt").write_bytes(b"")
    with pytest.raises(ValueError, match=r"weights\.pt cannot be read as a weights file: empty file$"):
        Ranker.load(tmp_path / "r")


@pytest.mark.parametrize("settings, message", [
    ({"every": "x"}, "every must be a number, not 'x'"),
    ({"size": ["a", 8]}, "size must be numbers, not ('a', 8)"),
    ({"every": 1, "speed": 2}, "unknown keys ['speed']"),
    ([1], "frame preprocessing settings must be a JSON object"),
])
def test_damaged_frame_preprocessing_is_named_on_load(tmp_path, settings, message):
    ranker, _ = fit_ranker(ramp_images(), n_steps=1, hidden_sizes=(8,), frame_preprocessing={"every": 2},
                           progress_bar=False)
    ranker.save(tmp_path / "r")
    config = json.loads((tmp_path / "r" / "config.json").read_text())
    config["config"]["frame_preprocessing"] = settings
    (tmp_path / "r" / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"r/config\.json: not a ranker's settings") as error:
        Ranker.load(tmp_path / "r")
    assert message in str(error.value)


def test_pickled_code_in_weights_is_not_executed(tmp_path):
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=5, progress_bar=False)
    ranker.save(tmp_path / "r")

    class Evil:
        def __reduce__(self):
            return (exec, ("raise SystemExit('executed')",))

    torch.save({"payload": Evil()}, tmp_path / "r" / "weights.pt")
    with pytest.raises(ValueError, match="cannot be read"):
        Ranker.load(tmp_path / "r")


def test_saved_sb3_model_does_not_embed_reward_networks(tmp_path, pendulum_ranker, pendulum_disc, pendulum_demos):
    env = Rank2RewardWrapper(gym.make("Pendulum-v1"), pendulum_ranker, pendulum_disc)
    model = SAC("MlpPolicy", env, learning_starts=10, batch_size=16, policy_kwargs=dict(net_arch=[8]))
    callback = DiscriminatorCallback(pendulum_demos["states"], train_freq=10, batch_size=16)
    model.learn(30, callback=callback)
    model.save(tmp_path / "sac.zip")
    with zipfile.ZipFile(tmp_path / "sac.zip") as archive:
        blob = b"".join(archive.read(name) for name in archive.namelist())
    for marker in (b"Ranker", b"Discriminator", b"sb3_rank2reward", b"DiscriminatorCallback"):
        assert marker not in blob
    SAC.load(tmp_path / "sac.zip")  # loads without the package's networks


@pytest.mark.parametrize(("field", "value", "message"), [
    ("hidden_sizes", [10**7], "hidden_sizes must hold whole numbers from 1 to 65536, not 10000000"),
    ("hidden_sizes", [0], "hidden_sizes must hold whole numbers from 1 to 65536, not 0"),
    ("hidden_sizes", [2.5], "hidden_sizes must hold whole numbers"),
    ("cnn_channels", [10**6], "cnn_channels must hold whole numbers from 1 to 65536"),
    ("hidden_sizes", [65536, 65536, 65536], "would have 8,590,393,345 weights .* more than the 268,435,456"),
])
def test_a_config_asking_for_absurd_sizes_is_refused_before_anything_is_allocated(tmp_path, monkeypatch, field,
                                                                                   value, message):
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=5, progress_bar=False)
    ranker.save(tmp_path / "r")
    config_file = tmp_path / "r" / "config.json"
    data = json.loads(config_file.read_text())
    data["config"]["network"][field] = value
    config_file.write_text(json.dumps(data))

    def no_allocation(*args, **kwargs):
        raise AssertionError("a layer was allocated for a refused config")

    monkeypatch.setattr(torch.nn.Linear, "__init__", no_allocation)
    with pytest.raises(ValueError, match=message) as error:
        Ranker.load(tmp_path / "r")
    assert str(tmp_path / "r" / "config.json") in str(error.value), "the file is named"


def test_a_weights_file_that_is_a_symlink_is_refused_not_followed(tmp_path):
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=5, progress_bar=False)
    ranker.save(tmp_path / "r")
    weights = tmp_path / "r" / "weights.pt"
    weights.rename(tmp_path / "elsewhere.pt")
    weights.symlink_to(tmp_path / "elsewhere.pt")
    with pytest.raises(ValueError, match=r"weights\.pt is a symbolic link"):
        Ranker.load(tmp_path / "r")
    weights.unlink()
    (tmp_path / "elsewhere.pt").rename(weights)
    assert Ranker.load(tmp_path / "r") is not None, "the same file, in place, loads"
