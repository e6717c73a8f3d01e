"""The frame store, pair sampling from it, data-parallel fit-ranker (gloo on CPU), and their bad input."""

import json
import multiprocessing
import os
import socket
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from sb3_rank2reward.cli import main
from sb3_rank2reward.distributed import DistInfo
from sb3_rank2reward.ranker import PairLoss, Ranker
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.store import FrameStore, StoreError, index_videos, indexing
from sb3_rank2reward.store import fit as store_fit
from sb3_rank2reward.store.fit import fit_ranker_from_store
from sb3_rank2reward.store.pairs import PairBatches
from sb3_rank2reward.video import FramePreprocessing, discover, read_trajectory, write_video
from tests.dist_workers import _ddp_step_worker, _dying_rank_worker, _pairs, _tiny_ranker
from tests.test_video import moving_square

ROOT = Path(__file__).resolve().parents[1]


def frame_folders(folder: Path, n: int = 6, length: int = 10, size: int = 24) -> Path:
    """``n`` trajectories as png folders (lossless), each a square moving at its own offset."""
    for i in range(n):
        episode = folder / f"ep_{i}"
        episode.mkdir(parents=True)
        for t, frame in enumerate(moving_square(length=length, size=size, offset=i)):
            iio.imwrite(episode / f"{t}.png", frame)
    return folder


@pytest.fixture()
def store(tmp_path) -> Path:
    out = tmp_path / "store"
    index_videos(frame_folders(tmp_path / "videos"), out, FramePreprocessing(size=(16, 16)), progress=False)
    return out


def test_round_trip_frames_out_equal_frames_in(tmp_path):
    videos = frame_folders(tmp_path / "videos", n=3)
    write_video(videos / "clip.mp4", moving_square(length=14, size=24))
    preprocessing = FramePreprocessing(every=2, size=(12, 12), flip=True)
    report = index_videos(videos, tmp_path / "store", preprocessing, shard_mb=0.001, progress=False)
    store = FrameStore(tmp_path / "store", verify=True)
    sources, _ = discover(videos)
    assert report.new_trajectories == len(store.trajectories) == 4 and store.sources == [str(s.path) for s in sources]
    assert FramePreprocessing.from_json(store.preprocessing) == preprocessing and store.shape == (12, 12, 3)
    assert len(store.index["shards"]) == 4, "a tiny shard size puts each trajectory in its own shard"
    for i, source in enumerate(sources):
        expected = read_trajectory(source, preprocessing)
        np.testing.assert_array_equal(store.trajectory(i), expected)
        times = np.array([len(expected) - 1, 0, 2])
        np.testing.assert_array_equal(store.gather(np.full(3, i), times), expected[times])


def test_interrupted_indexing_resumes(tmp_path, monkeypatch):
    videos = frame_folders(tmp_path / "videos", n=5)
    index_videos(videos, tmp_path / "whole", shard_mb=0.001, progress=False)
    original = indexing.write_shard
    written = []

    def write_then_crash(path, frames):
        if len(written) == 2:
            path.with_name(f".{path.name}.tmp").write_bytes(b"half a shard")  # killed while writing the third
            raise KeyboardInterrupt
        written.append(path)
        return original(path, frames)

    monkeypatch.setattr(indexing, "write_shard", write_then_crash)
    with pytest.raises(KeyboardInterrupt):
        index_videos(videos, tmp_path / "store", shard_mb=0.001, progress=False)
    with pytest.raises(StoreError, match="did not finish"):
        FrameStore(tmp_path / "store")
    monkeypatch.setattr(indexing, "write_shard", original)
    report = index_videos(videos, tmp_path / "store", shard_mb=0.001, progress=False)
    assert report.resumed and report.new_trajectories == 3, "only the trajectories not yet stored are decoded"
    resumed, whole = FrameStore(tmp_path / "store", verify=True), FrameStore(tmp_path / "whole")
    assert resumed.sources == whole.sources and not list((tmp_path / "store").glob(".*.tmp"))
    for i in range(len(whole.trajectories)):
        np.testing.assert_array_equal(resumed.trajectory(i), whole.trajectory(i))


def test_truncated_and_corrupt_shards_are_named(store, tmp_path, capsys):
    shard = store / "shard-00000.npy"
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 2])
    with pytest.raises(StoreError, match=r"shard-00000\.npy: truncated"):
        FrameStore(store)
    assert main(["fit-ranker", str(store), "--out", str(tmp_path / "r"), "--steps", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "shard-00000.npy" in err and "Traceback" not in err
    shard.write_bytes(b"garbage!" + data[8:])  # same size, header destroyed
    with pytest.raises(StoreError, match=r"shard-00000\.npy: corrupt shard header"):
        FrameStore(store)
    shard.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))  # one pixel flipped: only the checksum sees it
    FrameStore(store)
    with pytest.raises(StoreError, match=r"shard-00000\.npy: corrupt shard: its checksum"):
        FrameStore(store, verify=True)


def test_other_preprocessing_is_refused(store, tmp_path, capsys):
    assert main(["fit-ranker", str(store), "--out", str(tmp_path / "r"), "--steps", "2", "--size", "32"]) == 2
    err = capsys.readouterr().err
    assert "preprocessed with other settings" in err and "size: store (16, 16), asked (32, 32)" in err
    assert main(["index-videos", str(tmp_path / "videos"), "--out", str(store), "--size", "20"]) == 2
    assert "preprocessed with other settings" in capsys.readouterr().err
    assert main(["index-videos", str(tmp_path / "videos"), "--out", str(tmp_path / "videos")]) == 2
    assert "exists and is not a store" in capsys.readouterr().err


def test_bad_videos_stop_indexing_or_are_skipped(tmp_path, capsys):
    videos = frame_folders(tmp_path / "videos", n=2)
    (videos / "broken.mp4").write_text("this is text, not a video")
    out = tmp_path / "store"
    assert main(["index-videos", str(videos), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "broken.mp4" in err
    assert main(["index-videos", str(videos), "--out", str(out), "--skip-bad"]) == 0
    assert "broken.mp4" in capsys.readouterr().err
    assert len(FrameStore(out).trajectories) == 2


def test_pair_batches_are_seeded_per_rank_and_step(tmp_path):
    videos = tmp_path / "labelled"
    for i in range(6):  # pixel (0, 0) says which trajectory a frame is from, pixel (0, 1) which frame
        (videos / f"ep_{i}").mkdir(parents=True)
        for t in range(9):
            frame = np.full((16, 16, 3), 128, np.uint8)
            frame[0, 0], frame[0, 1] = 10 + i, 10 + t
            iio.imwrite(videos / f"ep_{i}" / f"{t}.png", frame)
    index_videos(videos, tmp_path / "store", progress=False)
    frames = FrameStore(tmp_path / "store")
    a = PairBatches(frames, [0, 2, 4], 64, seed=3, rank=0, world_size=2)
    b = PairBatches(frames, [1, 3, 5], 64, seed=3, rank=1, world_size=2, goal=True)
    np.testing.assert_array_equal(a[5]["earlier"], a[5]["earlier"])
    assert not np.array_equal(a[5]["earlier"], a[6]["earlier"])
    for batches, ids in ((a, {0, 2, 4}), (b, {1, 3, 5})):
        batch = batches[7]
        earlier, later = batch["earlier"].astype(int), batch["later"].astype(int)
        if batches.goal:
            assert (earlier[:, 1, 0, 1] == 10 + 8).all() and (earlier[:, 1, 0, 0] == earlier[:, 0, 0, 0]).all()
            earlier, later = earlier[:, 0], later[:, 0]
        assert set(earlier[:, 0, 0, 0] - 10) <= ids, "each rank draws from its own trajectories"
        assert (earlier[:, 0, 0, 0] == later[:, 0, 0, 0]).all(), "both frames of a pair from one trajectory"
        assert (later[:, 0, 1, 0] > earlier[:, 0, 1, 0]).all(), "the later frame comes later"
        assert len(set(earlier[:, 0, 0, 0])) == 3, "all of the rank's trajectories are drawn"


def test_fit_ranker_from_a_store_writes_a_ranker(store, tmp_path, capsys):
    code = main(["fit-ranker", str(store), "--out", str(tmp_path / "r"), "--steps", "30", "--batch-size", "16",
                 "--lr", "1e-3", "--workers", "1", "--threads", "1"])
    assert code == 0, capsys.readouterr().err
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["world_size"] == 1 and metrics["n_steps"] == 30 and len(metrics["val_videos"]) == 1
    assert Ranker.load(tmp_path / "r").frame_preprocessing["size"] == [16, 16]
    assert (tmp_path / "r" / "val_curves.png").is_file()


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_one_ddp_step_on_two_halves_equals_one_step_on_the_whole_batch(tmp_path):
    out, store_file = str(tmp_path / "ddp.pt"), str(tmp_path / "ddp.store")
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=_ddp_step_worker, args=(r, store_file, out)) for r in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=120)
    assert [w.exitcode for w in workers] == [0, 0]
    ranker = _tiny_ranker()
    optimizer = torch.optim.Adam(ranker.parameters(), lr=1e-3)
    initial = {k: v.clone() for k, v in ranker.state_dict().items()}
    earlier, later = _pairs()
    loss, _ = PairLoss(ranker, use_mixup=False)(earlier, later, torch.Generator().manual_seed(0))
    loss.backward()
    optimizer.step()
    ddp = torch.load(out, weights_only=True)
    for name, value in ranker.state_dict().items():
        assert (value - ddp[name]).abs().max() <= 1e-6, name
    assert any((initial[k] - ddp[k]).abs().max() > 1e-4 for k in initial), "the step changed the parameters"


def test_a_dead_rank_stops_the_others_with_a_message(store, tmp_path):
    out = tmp_path / "rank0.txt"
    port = _free_port()
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=_dying_rank_worker, args=(r, port, str(store), str(out))) for r in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=90)
    assert all(w.exitcode is not None for w in workers), "a rank hung"
    message = out.read_text()
    assert message.startswith("DistributedError: rank 0 of 2 stopped at"), message
    assert "another rank stopped or cannot be reached" in message


def test_resume_one_rank_run_with_two_ranks_under_torchrun(store, tmp_path, monkeypatch, capsys):
    ranker_dir = tmp_path / "ranker"
    args = ["fit-ranker", str(store), "--out", str(ranker_dir), "--steps", "8", "--checkpoint-every", "4",
            "--batch-size", "8", "--workers", "0", "--threads", "1", "--lr", "1e-3", "--val-fraction", "0.2"]
    original = store_fit.save_fit_checkpoint

    def save_then_stop(path, state):
        original(path, state)
        raise KeyboardInterrupt  # killed right after the checkpoint at step 4

    monkeypatch.setattr(store_fit, "save_fit_checkpoint", save_then_stop)
    assert main(args) == 130
    assert "interrupted: the same command with --resume continues" in capsys.readouterr().err
    checkpoint = tmp_path / ".ranker.checkpoint.pt"
    one_rank = torch.load(checkpoint, weights_only=True)
    assert one_rank["step"] == 4
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2",
                             "--master-port", str(_free_port()), "-m", "sb3_rank2reward.cli", *args, "--resume"],
                            env=env, capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = json.loads((ranker_dir / "metrics.json").read_text())
    assert metrics["world_size"] == 2 and metrics["first_step"] == 4
    assert metrics["history"]["step"][0] == one_rank["history"]["step"][0] == 0, "history before the resume is kept"
    assert metrics["history"]["loss"][0] == pytest.approx(one_rank["history"]["loss"][0])
    assert not checkpoint.exists(), "the checkpoint is removed once training is complete"
    resumed = Ranker.load(ranker_dir)
    changed = [not torch.equal(resumed.state_dict()[k], v) for k, v in one_rank["model"].items()]
    assert any(changed), "the two ranks trained on from the checkpoint"
    assert result.stdout.count("wrote ") == 1, "only rank 0 writes the ranker"


def test_cached_features_train_without_reading_a_frame(store, tmp_path, capsys):
    from sb3_rank2reward.networks import ImageEncoder

    spec = InputSpec((16, 16, 3), "image", "hwc")
    torch.manual_seed(0)
    encoder_file = tmp_path / "enc.pt"
    torch.save(ImageEncoder(spec, (8, 8, 8), 12).state_dict(), encoder_file)
    encoder_args = ["--encoder", str(encoder_file), "--encoder-kind", "small_cnn", "--encoder-arch",
                    json.dumps({"shape": [16, 16, 3], "channels": [8, 8, 8], "features": 12})]
    common = ["--steps", "5", "--batch-size", "8", "--workers", "0", "--threads", "1"]
    assert main(["fit-ranker", str(store), "--out", str(tmp_path / "r1"), *common, *encoder_args]) == 0
    (features,) = (store / "features").iterdir()
    assert FrameStore(features).kind == "features" and FrameStore(features).shape == (12,)
    for shard in store.glob("shard-*.npy"):
        shard.write_bytes(b"")  # no frame can be read any more
    capsys.readouterr()
    assert main(["fit-ranker", str(features), "--out", str(tmp_path / "r2"), *common]) == 0
    assert main(["fit-ranker", str(store), "--out", str(tmp_path / "r3"), *common, *encoder_args]) == 0
    ranker = Ranker.load(tmp_path / "r3")
    assert ranker.input_encoder is not None and ranker.spec.shape == (12,)
    frames = moving_square(length=5, size=16)
    assert ranker.score(ranker.input_encoder(frames)).shape == (5,)


def test_data_parallel_needs_a_store(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "0")
    videos = frame_folders(tmp_path / "videos", n=2)
    assert main(["fit-ranker", str(videos), "--out", str(tmp_path / "r")]) == 2
    assert "index-videos" in capsys.readouterr().err


def test_batch_must_split_over_ranks(store):
    with pytest.raises(ValueError, match="does not split evenly over 4 ranks"):
        fit_ranker_from_store(FrameStore(store), [0, 1], batch_size=6, info=DistInfo(rank=0, world_size=4))


def test_a_diverged_fit_from_a_store_is_refused_and_writes_no_checkpoint(store, tmp_path):
    checkpoint = tmp_path / "fit.pt"
    with pytest.raises(ValueError, match=r"diverged \(its weights became NaN or infinite by step 2\)"):
        fit_ranker_from_store(FrameStore(store), [0, 1, 2, 3], n_steps=4, batch_size=4, learning_rate=1e30,
                              checkpoint_path=checkpoint, checkpoint_every=2, workers=0, progress_bar=False)
    assert not checkpoint.exists()


def test_the_slurm_example_in_the_docs_is_the_one_in_examples():
    script = (ROOT / "examples" / "slurm" / "fit_ranker.sbatch").read_text()
    assert f"```bash\n{script}```" in (ROOT / "docs" / "scaling.md").read_text()


def test_two_ranks_split_the_encoding_and_the_features_are_right(tmp_path):
    from sb3_rank2reward.networks import ImageEncoder
    from sb3_rank2reward.video import FrozenEncoder

    store = tmp_path / "store"
    index_videos(frame_folders(tmp_path / "videos", n=5), store, FramePreprocessing(size=(16, 16)), shard_mb=0.001,
                 progress=False)
    torch.manual_seed(0)
    encoder_file = tmp_path / "enc.pt"
    torch.save(ImageEncoder(InputSpec((16, 16, 3), "image", "hwc"), (8, 8, 8), 12).state_dict(), encoder_file)
    arch = {"shape": [16, 16, 3], "channels": [8, 8, 8], "features": 12}
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2",
                             "--master-port", str(_free_port()), "-m", "sb3_rank2reward.cli", "fit-ranker", str(store),
                             "--out", str(tmp_path / "r"), "--steps", "4", "--batch-size", "8", "--workers", "0",
                             "--threads", "1", "--encoder", str(encoder_file), "--encoder-kind", "small_cnn",
                             "--encoder-arch", json.dumps(arch)],
                            env=env, capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    encoder = FrozenEncoder.from_file(encoder_file, kind="small_cnn", architecture=arch)
    frames, features = FrameStore(store), FrameStore(store / "features" / encoder.fingerprint, verify=True)
    assert len(features.index["shards"]) == len(frames.index["shards"]) == 5
    for i in range(len(frames.trajectories)):
        np.testing.assert_allclose(features.trajectory(i), encoder(frames.trajectory(i)), atol=1e-5)
    assert Ranker.load(tmp_path / "r").input_encoder.fingerprint == encoder.fingerprint
