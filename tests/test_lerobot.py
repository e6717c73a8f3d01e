"""LeRobot datasets as input: both layouts, video (AV1, h264) and image features, each episode exactly its frames,
the camera and episode selection, and bad datasets refused in one ``error:`` line."""

import json
from pathlib import Path

import pyarrow as pa  # the lerobot extra, in the test extra too
import pyarrow.parquet as pq
import pytest

from sb3_rank2reward import Ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.data import read_ranker_expert
from sb3_rank2reward.video import DatasetSelection, VideoError, discover, read_trajectory
from tests.conftest import one_error
from tests.doc_commands import commands_in_block, with_values
from tests.lerobot_datasets import TOP, camera_key, frame_identity, write_dataset

LENGTHS = (12, 15, 10, 11)


def lerobot_installed() -> bool:
    try:
        import lerobot  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize(("version", "codec", "dtype"), [
    ("v3.0", "libsvtav1", "video"),  # AV1, four episodes in one file
    ("v3.0", "h264", "video"),
    ("v2.1", "libsvtav1", "video"),
    ("v2.1", "h264", "video"),
    ("v3.0", "h264", "image"),  # png frames inside one parquet file of all episodes
    ("v2.1", "h264", "image"),
])
def test_each_episode_is_exactly_its_own_frames(tmp_path, version, codec, dtype):
    root = write_dataset(tmp_path / "ds", version, LENGTHS, size=64 if codec == "libsvtav1" else 32, codec=codec,
                         dtype=dtype)
    sources, problems = discover(root)
    assert not problems
    assert [s.episode.index for s in sources] == list(range(len(LENGTHS)))
    if version == "v3.0" and dtype == "video":
        assert len({s.path for s in sources}) == 1, "one file holds every episode"
        assert sources[2].episode.start > 0
    assert len({s.name for s in sources}) == len(sources), "each episode has a name of its own"
    for source in sources:
        frames = read_trajectory(source)
        index = source.episode.index
        assert [frame_identity(f) for f in frames] == [(index, k) for k in range(LENGTHS[index])], source.name


def test_camera_key_is_asked_for_among_several_and_listed(tmp_path, capsys):
    root = write_dataset(tmp_path / "ds", "v3.0", (8, 9), cameras=2)
    with pytest.raises(VideoError, match=f"2 cameras \\({TOP}, {camera_key(1)}\\): choose one with --camera-key"):
        discover(root)
    side = discover(root, DatasetSelection(camera_key=camera_key(1)))[0]
    assert {s.path.parent.parent.name for s in side} == {camera_key(1)}
    assert frame_identity(read_trajectory(side[1])[3]) == (1, 3)
    err = one_error(capsys, ["fit-ranker", str(root), "--out", str(tmp_path / "r"), "--camera-key", "nope"])
    assert f"no camera 'nope' (the cameras: {TOP}, {camera_key(1)})" in err
    assert not (tmp_path / "r").exists()


def test_episodes_select_and_refuse(tmp_path):
    root = write_dataset(tmp_path / "ds", "v2.1", (6, 6, 6, 6, 6))
    assert [s.episode.index for s in discover(root, DatasetSelection(episodes="1:3,4"))[0]] == [1, 2, 4]
    assert len(discover(root, DatasetSelection(episodes="train"))[0]) == 5  # info.json's splits
    with pytest.raises(ValueError, match="names episodes the dataset does not hold \\(7\\)"):
        discover(root, DatasetSelection(episodes="0:2,7"))
    with pytest.raises(ValueError, match="expected ranges a:b and indices"):
        discover(root, DatasetSelection(episodes="first"))
    with pytest.raises(ValueError, match="apply to LeRobot datasets only"):
        discover(root / "data", DatasetSelection(episodes="0:2"))


def _break_info(root: Path, **changes) -> None:
    info_file = root / "meta" / "info.json"
    info = json.loads(info_file.read_text())
    for key, value in changes.items():
        if value is None:
            del info[key]
        else:
            info[key] = value
    info_file.write_text(json.dumps(info))


def test_bad_datasets_get_one_error_line_naming_the_file(tmp_path, capsys):
    def error_of(root: Path) -> str:
        out = tmp_path / f"ranker-{root.name}"
        err = one_error(capsys, ["fit-ranker", str(root), "--out", str(out), "--steps", "5"])
        assert not out.exists(), "nothing written"
        return err

    no_fps = write_dataset(tmp_path / "no_fps", "v2.1", (6, 6))
    _break_info(no_fps, fps=None)
    assert f"{no_fps / 'meta' / 'info.json'}: no 'fps' key" in error_of(no_fps)
    old = write_dataset(tmp_path / "old", "v2.1", (6, 6))
    _break_info(old, codebase_version="v1.6")
    assert "codebase_version 'v1.6' is not supported (supported: v2.0, v2.1, v3.0)" in error_of(old)
    moved = write_dataset(tmp_path / "moved", "v3.0", (6, 6))
    _break_info(moved, video_path="videos/{video_key}/file-{file_index:03d}.mp4")
    err = error_of(moved)
    assert f"{moved / 'videos' / TOP / 'file-000.mp4'}: not found: the video_path" in err
    late = write_dataset(tmp_path / "late", "v3.0", (6, 6))
    episodes = late / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(episodes).to_pylist()
    table[1][f"videos/{TOP}/to_timestamp"] += 5.0
    pq.write_table(pa.Table.from_pylist(table), episodes)
    err = error_of(late)
    assert f"file-000.mp4: episode 1 of {TOP} runs from 0.600 s to 6.200 s" in err and "outside the file's" in err
    # index-videos checks every episode before it writes a shard
    assert "outside the file's" in one_error(capsys, ["index-videos", str(late), "--out", str(tmp_path / "store")])
    assert not (tmp_path / "store").exists() or not any((tmp_path / "store").glob("shard-*"))


def test_fit_eval_index_and_expert_from_a_dataset(tmp_path, capsys):
    root = write_dataset(tmp_path / "ds", "v3.0", (12, 13, 12, 14, 12, 13), cameras=2)
    ranker = tmp_path / "ranker"
    camera = ["--camera-key", TOP]
    assert main(["fit-ranker", str(root), "--out", str(ranker), "--steps", "20", "--batch-size", "8",
                 "--val-fraction", "0.25", "--episodes", "0:4", *camera]) == 0
    metrics = json.loads((ranker / "metrics.json").read_text())
    episodes = metrics["train_videos"] + metrics["val_videos"]
    assert sorted(episodes) == sorted(f"{root / 'videos' / TOP / 'chunk-000' / 'file-000.mp4'} (episode {i})"
                                      for i in range(4)), "the split is by episode, of those selected"
    assert len(metrics["val_videos"]) == 1 and (ranker / "val_curves.png").is_file()
    assert metrics["input_selection"] == {"camera_key": TOP, "episodes": "0:4"}
    capsys.readouterr()
    assert main(["eval-ranker", str(ranker), str(root), "--episodes", "4:6", *camera]) == 0
    assert "2 videos: VOC" in capsys.readouterr().out
    summary = json.loads((ranker / "eval" / "summary.json").read_text())
    assert [v["name"] for v in summary["videos"]] == [f"{root / 'videos' / TOP / 'chunk-000' / 'file-000.mp4'} "
                                                      f"(episode {i})" for i in (4, 5)]
    store = tmp_path / "store"
    assert main(["index-videos", str(root), "--out", str(store), *camera]) == 0
    index = json.loads((store / "index.json").read_text())
    assert [t["length"] for t in index["trajectories"]] == [12, 13, 12, 14, 12, 13]
    assert main(["index-videos", str(root), "--out", str(store), *camera]) == 0, "resumes: up to date"
    assert "up to date: added 0 trajectories" in capsys.readouterr().out
    assert main(["fit-ranker", str(store), "--out", str(tmp_path / "from-store"), "--steps", "20",
                 "--batch-size", "8"]) == 0
    # train's discriminator reads the ranker's input as it was fitted on it: that camera, those episodes
    loaded = Ranker.load(ranker)
    expert, path = read_ranker_expert(ranker, loaded)
    assert path.resolve() == root.resolve() and [len(t) for t in expert] == [12, 13, 12, 14]
    expert, _ = read_ranker_expert(ranker, loaded, str(root), DatasetSelection(TOP, "5"))  # train --expert ...
    assert [len(t) for t in expert] == [13]


@pytest.mark.skipif(not lerobot_installed(), reason="the lerobot package is not installed: it pins torch<2.11 "
                    "and av<16, which this project's torch 2.13 and av 18 rule out")
def test_a_dataset_written_by_lerobot_itself(tmp_path):
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset.create("local/test", fps=10, root=tmp_path / "ds", use_videos=True,
                                    features={TOP: {"dtype": "video", "shape": (32, 32, 3),
                                                    "names": ["height", "width", "channels"]}})
    for episode, length in enumerate((9, 11, 10)):
        for k in range(length):
            dataset.add_frame({TOP: np.full((32, 32, 3), (40 + 30 * episode, 30 + 12 * k, 90), np.uint8),
                               "task": "pick"})
        dataset.save_episode()
    dataset.finalize()
    for source in discover(tmp_path / "ds")[0]:
        index = source.episode.index
        assert [frame_identity(f) for f in read_trajectory(source)] == [(index, k) for k in
                                                                        range(source.episode.length)]


def test_the_guide_s_lerobot_example_runs(tmp_path, monkeypatch, capsys):
    guide = (Path(__file__).resolve().parents[1] / "docs" / "own-data.md").read_text()
    commands = commands_in_block(guide, "lerobot")
    assert [c[:2] for c in commands] == [["sb3-r2r", "fit-ranker"], ["sb3-r2r", "eval-ranker"]]
    monkeypatch.chdir(tmp_path)
    write_dataset(Path("data/so100_pick"), "v3.0", (12, 13, 12, 14, 12, 13), cameras=2)
    smaller = {"--episodes": {"fit-ranker": "0:4", "eval-ranker": "4:6"}, "--steps": "20"}
    for args in commands:
        assert main([*with_values(args, smaller, args[1])[1:], *(["--batch-size", "8"] if args[1] == "fit-ranker"
                                                                 else [])]) == 0
    assert Path("rankers/so100_pick/val_curves.png").is_file()
    assert json.loads(Path("rankers/so100_pick/eval/summary.json").read_text())["summary"]["n_videos"] == 2
