"""Viewpoints as data: jittered cameras in record-demos, augmentations and the multi-view term in fit-ranker,
VOC per viewpoint in eval-ranker, and train's warning about a camera the videos were not filmed from."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
import torch

from sb3_rank2reward import fit_ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.envs.camera import CameraJitter, CameraPose, ViewSampler, parse_offset
from sb3_rank2reward.fit_config import FitConfig
from sb3_rank2reward.networks import ImageEncoder, NetworkConfig
from sb3_rank2reward.ranker import Ranker, time_contrastive_loss, view_groups
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.video import Recording
from tests.conftest import one_error, ramp_images

BASE = CameraPose("corner2", azimuth=148.0, elevation=-29.0, distance=2.0, lookat=(-0.4, 0.8, 0.0))


def test_view_sampler_holds_an_azimuth_band_out_of_training_and_is_seeded():
    sampler = ViewSampler(CameraJitter(azimuth=30, held_out_azimuth=(10.0, 20.0)), views=2, seed=4, n_train=40)
    train = [p.offset["azimuth"] for i in range(40) for p in sampler.poses(i, BASE)]
    test = [p.offset["azimuth"] for i in range(40, 60) for p in sampler.poses(i, BASE)]
    assert not any(10 <= a <= 20 for a in train) and min(train) < -20 and max(train) > 20
    assert all(10 <= a <= 20 for a in test)
    again = ViewSampler(CameraJitter(azimuth=30, held_out_azimuth=(10.0, 20.0)), views=2, seed=4, n_train=40)
    assert again.poses(7, BASE) == sampler.poses(7, BASE), "the same seed, the same viewpoints"
    assert ViewSampler(CameraJitter(), seed=5).poses(7, BASE) != sampler.poses(7, BASE)[:1]
    pose = sampler.poses(3, BASE)[1]
    assert pose.view == 1 and CameraPose.from_json(pose.to_json()) == pose
    np.testing.assert_allclose(np.linalg.norm(pose.position() - np.asarray(pose.lookat)), pose.distance)
    fixed = ViewSampler(fixed_offset=parse_offset("azimuth=25,lookat=0.1:-0.1")).poses(0, BASE)[0]
    assert fixed.azimuth == 173.0 and fixed.lookat[:2] == pytest.approx((-0.3, 0.7)) and "az+25.0" in fixed.label
    assert ViewSampler(fixed_offset={}).poses(0, BASE)[0].label == "corner2"


@pytest.mark.parametrize(("spec", "message"), [("roll=3", "unknown key 'roll'"), ("azimuth=x", "not KEY=NUMBER"),
                                               ("azimuth=-1", "azimuth must be a finite number >= 0"),
                                               ("distance=1.5", "distance < 1")])
def test_bad_jitter_ranges_are_refused_naming_them(spec, message):
    with pytest.raises(ValueError, match=message):
        CameraJitter.parse(spec)
    with pytest.raises(ValueError, match="inside the jitter's azimuth range"):
        CameraJitter(azimuth=10, held_out_azimuth=(5.0, 15.0))


def test_jitter_moves_only_the_camera_not_the_expert():
    pytest.importorskip("metaworld")
    from sb3_rank2reward.envs.camera import named_camera_pose, set_camera_pose
    from sb3_rank2reward.envs.metaworld import make_metaworld_env
    from sb3_rank2reward.experts.metaworld import record_metaworld_demos

    kwargs = {"seed": 3, "size": 32, "max_steps": 150, "action_noise": 0.05}
    (plain,) = record_metaworld_demos("reach-v3", 1, **kwargs)
    (moved,) = record_metaworld_demos("reach-v3", 1, viewpoints=ViewSampler(CameraJitter(), views=2, seed=3),
                                      **kwargs)
    np.testing.assert_array_equal(plain["states"], moved["states"])  # the same episode, noise and all
    first, second = moved["views"]
    assert first is moved["frames"] and first.shape == second.shape == plain["frames"].shape
    assert np.abs(first.astype(int) - second).mean() > 5 and np.abs(first.astype(int) - plain["frames"]).mean() > 5
    assert [p.view for p in moved["poses"]] == [0, 1]
    # no offset: the named camera's own picture
    env = make_metaworld_env("reach-v3", seed=0, size=32)
    base = env.unwrapped
    env.reset()
    own = env.render()
    set_camera_pose(base.model, base.data, named_camera_pose(base.model, base.data, "corner2"))
    np.testing.assert_array_equal(env.render(), own)
    with pytest.raises(ValueError, match="moves with a body"):
        named_camera_pose(base.model, base.data, "gripperPOV")
    with pytest.raises(ValueError, match="looks straight down"):
        named_camera_pose(base.model, base.data, "topview")
    env.close()


def test_record_demos_films_views_and_fit_and_eval_use_them(tmp_path, capsys):
    pytest.importorskip("metaworld")
    videos, ranker = tmp_path / "videos", tmp_path / "ranker"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "2", "--size", "24", "--test-fraction", "0.5",
                 "--horizon", "0", "--max-steps", "150", "--camera-jitter", "azimuth=30,elevation=10",
                 "--held-out-azimuth", "10", "20", "--views", "2", "--out", str(videos)]) == 0
    recording = Recording.load(videos)
    assert recording.views == 2 and recording.camera_jitter["held_out_azimuth"] == [10.0, 20.0]
    files = sorted(p.name for p in videos.rglob("*.mp4"))
    assert files == ["reach-v3_0000.view0.mp4", "reach-v3_0000.view1.mp4", "reach-v3_0001.view0.mp4",
                     "reach-v3_0001.view1.mp4"]
    assert sorted(recording.camera_poses) == files and recording.cameras() == {"corner2"}
    assert all(10 <= recording.camera_poses[f]["offset"]["azimuth"] <= 20 for f in files[2:]), "test: held out"
    assert not any(10 <= recording.camera_poses[f]["offset"]["azimuth"] <= 20 for f in files[:2])
    assert main(["fit-ranker", str(videos / "train"), "--out", str(ranker), "--steps", "3", "--batch-size", "6",
                 "--val-fraction", "0", "--tcn-weight", "0.5", "--color-jitter", "0.2", "--rotation", "4"]) == 0
    metrics = json.loads((ranker / "metrics.json").read_text())
    assert (metrics["tcn_weight"], metrics["color_jitter"], metrics["rotation"]) == (0.5, 0.2, 4.0)
    loaded = Ranker.load(ranker)
    assert (loaded.config.color_jitter, loaded.config.rotation) == (0.2, 4.0), "saved with the ranker"
    capsys.readouterr()
    assert main(["eval-ranker", str(ranker), str(videos / "test"), "--out", str(tmp_path / "eval")]) == 0
    assert "VOC per viewpoint: corner2 az+1" in capsys.readouterr().out
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())["summary"]
    assert len(summary["viewpoints"]) == 2 and all(10 <= v["azimuth"] <= 20 for v in summary["viewpoints"])
    err = one_error(capsys, ["record-demos", "--env", "reach-v3", "--views", "2", "--out", str(tmp_path / "v2")])
    assert "more than one view needs --camera-jitter" in err
    err = one_error(capsys, ["record-demos", "--env", "reach-v3", "--held-out-azimuth", "1", "2", "--out",
                             str(tmp_path / "v3")])
    assert "--held-out-azimuth: needs --camera-jitter" in err
    err = one_error(capsys, ["record-demos", "--camera-jitter", "--out", str(tmp_path / "v4")])
    assert "Meta-World tasks only" in err


def test_train_warns_once_when_its_camera_is_not_the_videos(tmp_path):
    pytest.importorskip("metaworld")
    import gc

    from sb3_rank2reward.training.config import TrainConfig
    from sb3_rank2reward.training.run import TrainingRun

    gc.collect()
    videos, ranker = tmp_path / "videos", tmp_path / "ranker"
    assert main(["record-demos", "--env", "reach-v3", "--episodes", "1", "--size", "24", "--test-fraction", "0",
                 "--horizon", "0", "--max-steps", "150", "--camera-jitter", "--out", str(videos)]) == 0
    assert main(["fit-ranker", str(videos / "train"), "--out", str(ranker), "--steps", "2", "--batch-size", "4",
                 "--val-fraction", "0"]) == 0
    config = TrainConfig(env="reach-v3", ranker=str(ranker), out=str(tmp_path / "run"), method="ranking_only",
                         steps=100, camera="corner3")
    with pytest.warns(UserWarning, match=r"camera corner3 is not one .* \(corner2, moved per episode\)") as caught:
        TrainingRun(config).close()
    assert len([w for w in caught if "not one the ranker's videos" in str(w.message)]) == 1
    assert not [w for w in caught if "D's expert videos" in str(w.message)], "ranking_only has no D"
    # with D: its expert videos are filmed from corner2 too, so D would learn the camera; it says so, once
    config = dataclasses.replace(config, method="rank2reward", expert=str(videos / "train"),
                                 out=str(tmp_path / "run1"))
    with pytest.warns(UserWarning, match=r"camera corner3 is not one D's expert videos .* --method ranking_only") \
            as caught:
        TrainingRun(config).close()
    assert len([w for w in caught if "D's expert videos" in str(w.message)]) == 1
    with warnings.catch_warnings(record=True) as caught:  # the videos' own camera: neither warning
        warnings.simplefilter("always")
        TrainingRun(dataclasses.replace(config, camera="corner2", out=str(tmp_path / "run2"))).close()
    assert not [w for w in caught if "recorded from" in str(w.message)]
    assert Recording(env="reach-v3", camera="corner2").unseen_camera("corner2") is None
    assert Recording(env="reach-v3").unseen_camera("corner3") is None, "nothing known: no warning"


def test_image_augmentations_act_only_in_training_and_follow_the_seed():
    spec = InputSpec.from_example(np.zeros((24, 24, 3), np.uint8))
    encoder = ImageEncoder(spec, (8, 8, 8), 16, shift=0, jitter=0.3, rotation=10)
    images = torch.as_tensor(np.stack(ramp_images(n=1, length=6, size=24)[0]))

    def features(seed: int) -> torch.Tensor:
        torch.manual_seed(seed)
        return encoder(images)

    encoder.train()
    assert torch.equal(features(1), features(1)) and not torch.equal(features(1), features(2))
    encoder.eval()
    assert torch.equal(features(1), features(2)), "no augmentation outside training"
    with pytest.raises(ValueError, match="color_jitter must lie in"):
        FitConfig(color_jitter=1.0)
    with pytest.raises(ValueError, match="rotation must lie in"):
        NetworkConfig(spec, rotation=-1.0)
    with pytest.raises(ValueError, match="augment images, not vector"):
        fit_ranker([np.zeros((5, 2), np.float32)] * 2, n_steps=1, color_jitter=0.1, progress_bar=False)
    assert "color_jitter" not in FitConfig().recorded(), "fits without them record what they recorded before"


def test_time_contrastive_term_pairs_views_and_pulls_them_together():
    assert view_groups(["d/e_0001.view1.mp4", "d/e_0001.view0.mp4", "d/e_0002.mp4", "f/e_0001.view0.mp4"]) == [[0, 1]]
    trajs = [t.copy() for t in ramp_images(n=2, length=10, size=16)]
    trajs += [t[:, ::-1].copy() for t in trajs]  # each episode's second view: mirrored
    ranker, _ = fit_ranker(trajs, n_steps=1, progress_bar=False)  # frozen, in eval mode: no augmentation
    first = ranker.to_tensor(np.stack([trajs[0][2], trajs[0][7], trajs[1][4]]))
    assert time_contrastive_loss(ranker, first, first) < time_contrastive_loss(ranker, first, first.flip(0))
    with pytest.raises(ValueError, match="needs episodes filmed from two viewpoints"):
        fit_ranker(trajs, n_steps=1, tcn_weight=0.5, progress_bar=False)
    with pytest.raises(ValueError, match="of one length"):
        fit_ranker([*trajs[:1], trajs[2][:5]], n_steps=1, tcn_weight=0.5, view_groups=[[0, 1]], progress_bar=False)
    kwargs = {"n_steps": 6, "tcn_weight": 0.5, "view_groups": [[0, 2], [1, 3]], "progress_bar": False,
              "batch_size": 6}
    a, metrics = fit_ranker(trajs, **kwargs)
    b, _ = fit_ranker(trajs, **kwargs)
    c, _ = fit_ranker(trajs, **{**kwargs, "tcn_weight": 0.0})
    assert metrics["tcn_weight"] == 0.5
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))
    assert not all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), c.state_dict().values(), strict=True))


def test_a_frame_store_fit_takes_the_augmentations_and_refuses_the_views_term(tmp_path, capsys):
    from sb3_rank2reward.store import index_videos
    from sb3_rank2reward.video import FramePreprocessing
    from tests.test_store import frame_folders

    store = tmp_path / "store"
    index_videos(frame_folders(tmp_path / "videos", n=3), store, FramePreprocessing(size=(16, 16)), progress=False)
    assert main(["fit-ranker", str(store), "--out", str(tmp_path / "r"), "--steps", "3", "--batch-size", "4",
                 "--color-jitter", "0.2", "--rotation", "3", "--threads", "1", "--val-fraction", "0"]) == 0
    assert Ranker.load(tmp_path / "r").config.rotation == 3.0
    err = one_error(capsys, ["fit-ranker", str(store), "--out", str(tmp_path / "r2"), "--steps", "3",
                             "--tcn-weight", "0.5"])
    assert "a fit from a frame store does not pair an episode's views" in err
