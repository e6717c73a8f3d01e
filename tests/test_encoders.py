"""Frozen pretrained encoders from local files: eval mode, cached features, shared by ranker and discriminator."""

import io
import logging

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

import sb3_rank2reward.video.reader as reader
from sb3_rank2reward import Discriminator, LearnedReward, Rank2RewardWrapper, Ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.networks import ImageEncoder
from sb3_rank2reward.reward_input import CameraFrames
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.video import FrozenEncoder, write_video
from tests.test_video import moving_square


class TinyEncoder(nn.Module):
    """A pretrained-looking encoder with BatchNorm and dropout, which must stay in eval mode."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, 4, 3, stride=2)
        self.norm = nn.BatchNorm2d(4)
        self.drop = nn.Dropout(0.5)
        self.pool = nn.AdaptiveAvgPool2d(2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.drop(self.pool(torch.relu(self.norm(self.conv(x))))).flatten(1)


@pytest.fixture()
def torchscript_file(tmp_path):
    torch.manual_seed(0)
    module = TinyEncoder()
    module.norm.running_mean.uniform_(-0.1, 0.1)
    path = tmp_path / "encoder.ts"
    with pytest.warns(DeprecationWarning):
        torch.jit.script(module.eval()).save(str(path))
    return path


@pytest.fixture()
def videos(tmp_path):
    for i in range(4):
        write_video(tmp_path / "videos" / f"clip_{i}.mp4", moving_square(length=10, offset=i))
    return tmp_path / "videos"


def test_frozen_encoder_stays_in_eval_mode(torchscript_file):
    encoder = FrozenEncoder.from_file(torchscript_file, mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25))
    frames = moving_square()
    first = encoder(frames)
    assert first.shape == (len(frames), 16) and first.dtype == np.float32
    np.testing.assert_array_equal(encoder(frames), first), "no dropout, no BatchNorm updates"
    assert not encoder.module.training
    assert not any(p.requires_grad for p in encoder.module.parameters())
    with pytest.raises(ValueError, match="uint8 frames"):
        encoder(frames.astype(np.float32))


def test_bad_encoder_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="encoder file not found"):
        FrozenEncoder.from_file(tmp_path / "missing.ts")
    (tmp_path / "bad.ts").write_bytes(b"junk")
    with pytest.raises(ValueError, match=r"bad\.ts: cannot load it as a 'torchscript' encoder"):
        FrozenEncoder.from_file(tmp_path / "bad.ts")


@pytest.mark.parametrize("content", ["junk", "state_dict"])
def test_file_that_is_not_an_export_program(tmp_path, content, capfd, caplog):
    path = tmp_path / "encoder.pt2"
    if content == "junk":
        path.write_bytes(b"junk")
    else:  # a zip archive too, which torch.export.load opens before it finds no program
        torch.save(TinyEncoder().state_dict(), path)
    with pytest.raises(ValueError, match=r"encoder\.pt2: cannot load it as a 'export' encoder \(not a torch\.export"):
        FrozenEncoder.from_file(path, kind="export")
    assert "Traceback" not in capfd.readouterr().err + caplog.text, "torch's logged traceback is muted"
    assert logging.getLogger("torch.export").level == logging.NOTSET, "the logger's level is restored"


def test_state_dict_of_known_architecture(tmp_path):
    spec = InputSpec((32, 32, 3), "image", "hwc")
    cnn = ImageEncoder(spec, (8, 8, 8), 12)
    torch.save(cnn.state_dict(), tmp_path / "cnn.pt")
    encoder = FrozenEncoder.from_file(tmp_path / "cnn.pt", kind="small_cnn",
                                      architecture={"shape": [32, 32, 3], "channels": [8, 8, 8], "features": 12})
    frames = moving_square()
    expected = cnn.eval()(torch.from_numpy(frames)).detach().numpy()
    np.testing.assert_allclose(encoder(frames), expected, atol=1e-5)


def test_fit_with_encoder_caches_features_and_wrapper_reuses_them(tmp_path, videos, torchscript_file, monkeypatch,
                                                                   capsys):
    out, cache = tmp_path / "ranker", tmp_path / "cache"
    args = ["fit-ranker", str(videos), "--out", str(out), "--steps", "30", "--val-fraction", "0",
            "--encoder", str(torchscript_file), "--encoder-mean", "0.5", "0.5", "0.5", "--cache", str(cache)]
    assert main(args) == 0
    assert len(list(cache.glob("*.npy"))) == 4
    # a second run takes the cached features: no video is decoded again
    monkeypatch.setattr(reader, "read_trajectory", lambda *a, **k: pytest.fail("decoded again"))
    assert main(args) == 0
    monkeypatch.undo()

    # a damaged entry (empty, or not an array) is encoded again and replaced, with a warning naming it
    good = {path: path.read_bytes() for path in sorted(cache.glob("*.npy"))}
    empty, junk = list(good)[:2]
    empty.write_bytes(b"")
    junk.write_bytes(b"not an array")
    capsys.readouterr()
    assert main(args) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:")]
    assert len(warned) == 2 and all("damaged feature-cache entry" in line for line in warned), warned
    assert f"{empty}: damaged feature-cache entry" in warned[0] + warned[1]
    assert f"{junk}: damaged feature-cache entry" in warned[0] + warned[1]
    assert all(np.load(path).shape == np.load(io.BytesIO(data)).shape for path, data in good.items())
    assert sorted(cache.iterdir()) == list(good), "rewritten in place, nothing else left"

    ranker = Ranker.load(out)
    assert (out / "encoder.pt").exists() and ranker.spec.kind == "vector" and ranker.spec.shape == (16,)
    disc = Discriminator.like(ranker)
    assert disc.input_encoder is ranker.input_encoder

    calls = []
    original = ranker.input_encoder.__call__
    monkeypatch.setattr(type(ranker.input_encoder), "__call__",
                        lambda self, frames: calls.append(len(frames)) or original(frames))

    class Camera(gym.Wrapper):
        def render(self):
            return moving_square(length=10, offset=2)[3]

    camera = CameraFrames.for_model(ranker)
    env = Rank2RewardWrapper(Camera(gym.make("Pendulum-v1")), ranker, disc, reward_input_fn=camera,
                             reward_input_space=camera.space(ranker))
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert calls == [1], "one encoder pass per frame serves ranker and discriminator"
    assert info["r2r_reward_input"].shape == (16,)
    frame = moving_square(length=10, offset=2)[3:4]
    expected = LearnedReward(ranker, disc)(original(frame)).reward[0]
    assert reward == pytest.approx(float(expected), abs=1e-5)
    assert main(["eval-ranker", str(out), str(videos)]) == 0


def test_torch_export_program(tmp_path):
    module = TinyEncoder().eval()
    program = torch.export.export(module, (torch.zeros(2, 3, 32, 32),),
                                  dynamic_shapes=({0: torch.export.Dim("batch", min=1, max=4096)},))
    torch.export.save(program, tmp_path / "encoder.pt2")
    encoder = FrozenEncoder.from_file(tmp_path / "encoder.pt2", kind="export")
    frames = moving_square()
    expected = module(torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255).detach().numpy()
    np.testing.assert_allclose(encoder(frames), expected, atol=1e-5)
