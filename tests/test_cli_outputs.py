"""What a command writes never deletes or mixes what was at its ``--out``, and values no run can have are refused
before any work, in one ``error:`` line."""

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest
import torch

from sb3_rank2reward import Discriminator, Ranker, fit_ranker
from sb3_rank2reward.cli import main
from sb3_rank2reward.serialization import check_replaceable, write_directory_atomically, write_file_atomically
from tests.conftest import one_error, ramp_trajectories


@pytest.fixture
def arrays(tmp_path):
    """A folder of .npy trajectories that fit-ranker reads in a moment."""
    folder = tmp_path / "arrays"
    folder.mkdir()
    for i, trajectory in enumerate(ramp_trajectories()):
        np.save(folder / f"t{i}.npy", trajectory)
    return folder


def test_fit_ranker_never_replaces_a_folder_that_is_not_a_ranker(arrays, tmp_path, capsys):
    before = sorted(p.name for p in arrays.iterdir())
    err = one_error(capsys, ["fit-ranker", str(arrays), "--out", str(arrays), "--steps", "5", "--val-fraction", "0"])
    assert "holds t0.npy, t1.npy, t2.npy and 5 more, which writing a ranker there would delete" in err
    assert sorted(p.name for p in arrays.iterdir()) == before, "the input is untouched"
    ranker = tmp_path / "ranker"
    fit = ["fit-ranker", str(arrays), "--out", str(ranker), "--steps", "5", "--val-fraction", "0"]
    assert main(fit) == 0
    assert main(fit) == 0, "an earlier ranker is replaced by the new one"
    assert main(["eval-ranker", str(ranker), str(arrays)]) == 0  # writes ranker/eval
    assert main(fit) == 0, "a refit replaces the evaluation of the ranker it replaces"
    assert not (ranker / "eval").exists()
    (ranker / "notes.md").write_text("mine")
    assert "holds notes.md, which writing a ranker there would delete" in one_error(capsys, fit)
    assert (ranker / "notes.md").read_text() == "mine"
    afile = tmp_path / "afile"
    afile.write_text("mine")
    assert "is a file, not a folder" in one_error(capsys, ["fit-ranker", str(arrays), "--out", str(afile / "sub")])


def test_eval_ranker_writes_only_where_an_evaluation_or_nothing_was(arrays, tmp_path, capsys):
    ranker = tmp_path / "ranker"
    assert main(["fit-ranker", str(arrays), "--out", str(ranker), "--steps", "5", "--val-fraction", "0"]) == 0
    for out in (ranker, arrays):
        before = sorted(p.name for p in out.iterdir())
        err = one_error(capsys, ["eval-ranker", str(ranker), str(arrays), "--out", str(out)])
        assert "which writing a ranker evaluation there would delete" in err
        assert sorted(p.name for p in out.iterdir()) == before
    evaluation = ["eval-ranker", str(ranker), str(arrays), "--out", str(tmp_path / "eval")]
    assert main(evaluation) == 0
    assert main(evaluation) == 0, "an earlier evaluation is replaced"
    assert sorted(p.name for p in (tmp_path / "eval").iterdir()) == ["curves.png", "summary.json"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == [], "no temporary folder is left"


def test_saving_a_ranker_refuses_a_foreign_folder_and_keeps_it(tmp_path):
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=5, progress_bar=False)
    videos = tmp_path / "videos"
    videos.mkdir()
    (videos / "clip.mp4").write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=r"holds clip\.mp4, which writing a ranker there would delete"):
        ranker.save(videos)
    assert (videos / "clip.mp4").read_bytes() == b"precious"
    ranker.save(tmp_path / "empty")  # absent, or empty: fine
    (tmp_path / "empty2").mkdir()
    ranker.save(tmp_path / "empty2")
    assert Ranker.load(tmp_path / "empty2").spec == ranker.spec


def test_written_folders_and_files_get_the_permissions_of_new_ones(tmp_path):
    mask = os.umask(0o022)
    try:
        write_directory_atomically(tmp_path / "out", lambda folder: (folder / "a").write_text("x"))
        write_file_atomically(tmp_path / "file.json", "{}")
    finally:
        os.umask(mask)
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o755, "not mkdtemp's private 0o700"
    assert stat.S_IMODE((tmp_path / "file.json").stat().st_mode) == 0o644, "not mkstemp's private 0o600"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.json", "out"]


def test_what_appears_during_a_write_is_kept_and_so_is_the_new_folder(tmp_path):
    target = tmp_path / "eval"

    def fill(folder):
        (folder / "summary.json").write_text("new")
        target.mkdir()
        (target / "mine.txt").write_text("appeared meanwhile")  # e.g. another process writing there

    with pytest.raises(FileExistsError, match=r"holds mine\.txt, .*; the new one is kept in .*eval\.unsaved-") as error:
        write_directory_atomically(target, fill, check=lambda p: check_replaceable(p, {"summary.json"}, "evaluation"))
    kept = Path(str(error.value).rsplit("kept in ", 1)[1])
    assert (kept / "summary.json").read_text() == "new" and (target / "mine.txt").read_text() == "appeared meanwhile"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temporary folder is left"


def test_a_saved_model_of_another_kind_is_not_replaced(tmp_path):
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=5, progress_bar=False)
    ranker.save(tmp_path / "r")
    with pytest.raises(FileExistsError, match="holds no saved discriminator"):
        Discriminator.like(ranker).save(tmp_path / "r")
    assert Ranker.load(tmp_path / "r").spec == ranker.spec


@pytest.mark.parametrize("config, message", [
    ([1, 2], "is not a saved ranker's config"),
    ({"kind": "ranker", "format_version": 1, "config": None}, "is not a saved ranker's config"),
    ({"kind": "ranker", "format_version": 1, "config": {}}, "not a ranker's settings (KeyError"),
])
def test_a_malformed_ranker_config_is_named(tmp_path, config, message):
    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=5, progress_bar=False)
    ranker.save(tmp_path / "r")
    (tmp_path / "r" / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"config\.json") as error:
        Ranker.load(tmp_path / "r")
    assert message in str(error.value)


def test_record_demos_refuses_a_folder_that_holds_a_recording(tmp_path, capsys):
    out = tmp_path / "videos"
    out.mkdir()
    (out / "recording.json").write_text("{}")
    err = one_error(capsys, ["record-demos", "--env", "pendulum", "--episodes", "2", "--out", str(out)])
    assert "holds a recording already (recording.json)" in err
    assert [p.name for p in out.iterdir()] == ["recording.json"]


def test_record_demos_refuses_files_it_would_overwrite_before_recording(tmp_path, capsys, monkeypatch):
    import sb3_rank2reward.cli.demos as demos

    out = tmp_path / "videos"
    record = ["record-demos", "--env", "pendulum", "--episodes", "3", "--out", str(out), "--size", "16",
              "--save-states"]
    assert main(record) == 0
    written = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert written == sorted([Path("recording.json"), *demos._recording_files("pendulum", 3, 2, False, True)]), (
        "the names checked up front are those written")
    assert [p.as_posix() for p in demos._recording_files("reach-v3", 2, 1, True, False)] == [
        "train/reach-v3_0000.mp4", "horizon/train/reach-v3_0000.mp4", "test/reach-v3_0001.mp4",
        "horizon/test/reach-v3_0001.mp4"]
    (out / "recording.json").unlink()
    (out / "train" / "pendulum_0001.states.npy").unlink()
    (out / "test" / "pendulum_0002.mp4").write_text("mine")
    monkeypatch.setattr(demos, "collect_pendulum_demos", lambda *a, **k: pytest.fail("recorded first"))
    err = one_error(capsys, record)
    assert f"{out / 'train' / 'pendulum_0000.mp4'} exists already (5 of the recording's files do)" in err
    assert (out / "test" / "pendulum_0002.mp4").read_text() == "mine"


def test_record_demos_names_pendulum_for_pendulum_v1(tmp_path, capsys):
    pytest.importorskip("metaworld")
    err = one_error(capsys, ["record-demos", "--env", "Pendulum-v1", "--out", str(tmp_path / "videos")])
    assert "--env 'Pendulum-v1': record-demos records 'pendulum' (Pendulum-v1) or a Meta-World v3 task" in err
    assert "'reach-v3'" in err and not (tmp_path / "videos").exists()


@pytest.mark.parametrize("options, message", [
    (["--episodes", "0"], "--episodes must be at least 1, not 0"),
    (["--episodes", "-2"], "--episodes must be at least 1"),
    (["--test-fraction", "1.5"], "--test-fraction must lie in [0, 1), not 1.5"),
    (["--test-fraction", "-0.5"], "--test-fraction must lie in [0, 1)"),
    (["--test-fraction", "nan"], "--test-fraction must lie in [0, 1), not nan"),
    (["--episodes", "1", "--test-fraction", "0.8"], "leaves none to train on"),
    (["--video-fps", "0"], "--video-fps must be positive"),
    (["--size", "0"], "--size must be positive"),
    (["--episodes", "1", "--test-fraction", "0", "--video-fps", "inf"], "--video-fps must be a finite frame rate"),
    (["--seed", "-1"], "--seed must be at least 0, not -1"),
    (["--size", "100000"], "--size must be at most 2048 pixels, not 100000"),
    (["--env", "reach-v3", "--max-steps", "0"], "--max-steps must be at least 1, not 0"),
    (["--env", "reach-v3", "--max-steps", "-1"], "--max-steps must be at least 1, not -1"),
    (["--env", "reach-v3", "--horizon", "-1"], "--horizon must be at least 0, not -1"),
])
def test_record_demos_refuses_counts_no_recording_can_have(tmp_path, capsys, options, message):
    out = tmp_path / "videos"
    assert message in one_error(capsys, ["record-demos", "--env", "pendulum", "--out", str(out), *options])
    assert not out.exists()


@pytest.mark.parametrize("options, message", [
    (["--threads", "-1"], "--threads must be at least 1"),
    (["--checkpoint-every", "0"], "--checkpoint-every must be a positive integer, not 0"),
    (["--steps", "0"], "--steps must be a positive integer, not 0"),
    (["--batch-size", "0"], "--batch-size must be a positive integer, not 0"),
    (["--lr", "-1"], "--lr must be positive, not -1.0"),
    (["--lr", "nan"], "--lr must be positive, not nan"),
    (["--seed", "-1"], "--seed must be a non-negative integer, not -1"),
    (["--workers", "-1"], "--workers must be a non-negative integer, not -1"),
    (["--val-fraction", "1"], "--val-fraction must lie in [0, 1), not 1.0"),
    (["--hidden-sizes", "0"], "--hidden-sizes must list positive layer widths, not [0]"),
    (["--weight-decay", "-1"], "--weight-decay must be at least 0, not -1.0"),
    (["--dist-timeout", "0"], "--dist-timeout must be a positive number of seconds, not 0.0"),
    (["--dist-timeout", "nan"], "--dist-timeout must be a positive number of seconds, not nan"),
    (["--memory-limit", "nan"], "--memory-limit must be a positive number of GiB, not nan"),
    (["--memory-limit", "-1"], "--memory-limit must be a positive number of GiB, not -1.0"),
    (["--lr", "inf"], "--lr must be positive, not inf"),
    (["--lr", "0"], "--lr must be positive, not 0.0"),
])
def test_fit_ranker_refuses_values_no_fit_can_have(arrays, tmp_path, capsys, options, message):
    argv = ["fit-ranker", str(arrays), "--out", str(tmp_path / "r"), "--steps", "5", *options]
    assert message in one_error(capsys, argv)
    assert not (tmp_path / "r").exists()


def test_an_interrupted_fit_is_resumed_or_refused_never_deleted(arrays, tmp_path, capsys, monkeypatch):
    import sb3_rank2reward.ranker as ranker_module

    original = ranker_module.save_fit_checkpoint

    def save_then_stop(path, state):
        original(path, state)
        raise KeyboardInterrupt  # killed right after the first checkpoint

    fit = ["fit-ranker", str(arrays), "--out", str(tmp_path / "r"), "--steps", "10", "--checkpoint-every", "4"]
    monkeypatch.setattr(ranker_module, "save_fit_checkpoint", save_then_stop)
    assert main(fit) == 130, "Ctrl-C ends the command with the shell's exit code, not a traceback"
    err = capsys.readouterr().err.strip().splitlines()  # (after the progress bar)
    assert err[-1] == ("sb3-r2r fit-ranker: interrupted: the same command with --resume continues from the last "
                       "checkpoint (every --checkpoint-every steps)"), err
    assert not any("Traceback" in line for line in err), err
    monkeypatch.undo()
    checkpoint = tmp_path / ".r.checkpoint.pt"
    saved = checkpoint.read_bytes()
    assert "holds an interrupted fit" in one_error(capsys, fit)
    assert checkpoint.read_bytes() == saved, "the interrupted fit's state is kept"
    assert main([*fit, "--resume"]) == 0
    assert not checkpoint.exists() and Ranker.load(tmp_path / "r").spec.shape == (3,)


def test_fit_ranker_refuses_an_out_inside_its_input_folder(arrays, tmp_path, capsys):
    before = sorted(p.name for p in arrays.iterdir())
    for out in (arrays / "ranker", arrays / "rankers" / "r"):
        err = one_error(capsys, ["fit-ranker", str(arrays), "--out", str(out), "--steps", "2"])
        assert f"--out {out} lies inside the input folder {arrays}" in err
    assert sorted(p.name for p in arrays.iterdir()) == before, "nothing was written there"
    beside = ["fit-ranker", str(arrays), "--out", str(tmp_path / "ranker"), "--steps", "2"]
    assert main(beside) == 0, "beside it is fine"


def test_the_top_folder_of_a_recording_is_refused_naming_its_split(tmp_path, capsys, monkeypatch):
    import sb3_rank2reward.cli.rankers as rankers
    from sb3_rank2reward.video.recording import Recording

    recording = tmp_path / "demos"  # record-demos' layout: train/, test/ and horizon/ beside recording.json
    for split in ("train", "test", "horizon/train"):
        (recording / split).mkdir(parents=True)
    Recording(env="pendulum", horizon=200).save(recording)
    err = one_error(capsys, ["fit-ranker", str(recording), "--out", str(tmp_path / "r")])
    assert f"{recording} is a record-demos recording" in err and f"pass {recording / 'train'}" in err
    monkeypatch.setattr(rankers.Ranker, "load", lambda path: None)  # the check comes before the ranker is used
    err = one_error(capsys, ["eval-ranker", str(tmp_path / "ranker"), str(recording), "--out", str(tmp_path / "eval")])
    assert f"pass {recording / 'test'}" in err


def test_a_diverged_fit_is_an_error_and_saves_no_ranker(arrays, tmp_path, capsys):
    capsys.readouterr()
    assert main(["fit-ranker", str(arrays), "--out", str(tmp_path / "r"), "--steps", "5", "--lr", "1e30"]) == 2
    err = capsys.readouterr().err.strip().split("\r")[-1].splitlines()[-1]  # after the progress bar
    assert err.startswith("sb3-r2r fit-ranker: error: the ranker's training diverged")
    assert "the learning rate 1e+30 is likely too high" in err
    assert not (tmp_path / "r").exists() and not (tmp_path / ".r.checkpoint.pt").exists()


@pytest.mark.parametrize("metrics, message", [
    ("[1]", "metrics.json is not a ranker's metrics: it holds [1], not a JSON object"),
    ("{broken", "metrics.json is not valid JSON: Expecting property name"),
    ("", "metrics.json is not valid JSON: empty file"),
])
def test_a_damaged_metrics_file_is_named(tmp_path, capsys, metrics, message):
    from sb3_rank2reward.data import recorded_input

    ranker, _ = fit_ranker(ramp_trajectories(), n_steps=2, progress_bar=False)
    ranker.save(tmp_path / "r", extra_files={"metrics.json": metrics.encode()})
    with pytest.raises(ValueError, match=r"metrics\.json") as error:
        recorded_input(tmp_path / "r")
    assert message in str(error.value)
    err = one_error(capsys, ["train", "--env", "Pendulum-v1", "--ranker", str(tmp_path / "r"), "--out",
                         str(tmp_path / "run"), "--steps", "10"])
    assert message in err


def test_eval_ranker_refuses_a_frame_store(arrays, tmp_path, capsys):
    ranker = tmp_path / "ranker"
    assert main(["fit-ranker", str(arrays), "--out", str(ranker), "--steps", "5", "--val-fraction", "0"]) == 0
    store = tmp_path / "store"
    store.mkdir()
    (store / "index.json").write_text("{}")
    assert "is a frame store: eval-ranker reads videos or arrays" in one_error(capsys, ["eval-ranker", str(ranker),
                                                                                    str(store)])


@pytest.mark.parametrize("options, message", [
    (["--val-fraction", "2"], "--val-fraction must lie in [0, 1), not 2.0"),
    (["--size", "0"], "size must be (width, height) in pixels, both positive, not (0, 0)"),
    (["--fps", "inf"], "fps must be a positive finite frame rate, got inf"),
    (["--crop", "-5", "-5", "10", "10"], "x and y at least 0"),
    (["--encoder", "enc.pt", "--encoder-arch", "{bad"], "--encoder-arch is not JSON"),
    (["--encoder", "enc.pt", "--encoder-kind", "small_cnn", "--encoder-arch", "[1]"],
     "--encoder-arch must be a JSON object"),
    (["--encoder", "{tmp}/enc.pt", "--encoder-kind", "small_cnn"],
     "enc.pt: a 'small_cnn' encoder's architecture needs 'shape' (--encoder-arch gives it"),
    (["--encoder", "enc.pt", "--encoder-std", "0", "0", "0"], "--encoder-std must be positive finite numbers"),
    (["--encoder", "enc.pt", "--encoder-std", "1", "inf", "1"], "--encoder-std must be positive finite numbers"),
    (["--encoder", "enc.pt", "--encoder-mean", "nan", "0", "0"], "--encoder-mean must be finite numbers"),
])
def test_fit_ranker_names_the_option_at_fault(arrays, tmp_path, capsys, options, message):
    videos = tmp_path / "videos"  # preprocessing options are read for videos only
    videos.mkdir()
    torch.save({}, tmp_path / "enc.pt")
    options = [o.replace("{tmp}", str(tmp_path)) for o in options]
    source = arrays if options[0] == "--val-fraction" else videos
    assert message in one_error(capsys, ["fit-ranker", str(source), "--out", str(tmp_path / "r"), *options])


@pytest.mark.parametrize("option", ["--steps", "--demos", "--eval-episodes"])
def test_demo_refuses_counts_before_running_anything(capsys, option):
    assert f"{option} must be at least 1, not 0" in one_error(capsys, ["demo", option, "0"])


def test_demo_refuses_a_negative_seed_before_the_reference_returns(capsys, monkeypatch):
    import sb3_rank2reward.cli.demos as demos

    monkeypatch.setattr(demos, "reference_returns", lambda *a: pytest.fail("the reference returns were computed"))
    assert "--seeds must be at least 0 each, not -1" in one_error(capsys, ["demo", "--seeds", "0", "-1"])


def test_a_missing_env_module_is_one_error_also_when_the_folder_is_on_the_path(tmp_path, monkeypatch):
    from sb3_rank2reward.training.envs import import_env_module

    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))  # as under python -m, which puts the current folder first
    with pytest.raises(ValueError, match="no module 'no_such_module_r2r' on the Python path or in the current"):
        import_env_module("no_such_module_r2r:Task-v0")


@pytest.mark.parametrize("form", ["npz", "npy", "folder"])
def test_arrays_larger_than_memory_are_refused_before_loading(tmp_path, capsys, monkeypatch, form):
    import sb3_rank2reward.data as data

    trajectories = [np.zeros((1000, 64), np.float32) for _ in range(4)]  # 1 MiB in all
    if form == "npz":
        source = tmp_path / "demos.npz"
        np.savez(source, *trajectories)
    elif form == "npy":
        source = tmp_path / "demos.npy"
        np.save(source, np.stack(trajectories))
    else:
        source = tmp_path / "demos"
        source.mkdir()
        for i, trajectory in enumerate(trajectories):
            np.save(source / f"t{i}.npy", trajectory)
    monkeypatch.setattr(data, "available_memory", lambda: 2**20)  # 0.8 MiB may be used
    loads = []
    monkeypatch.setattr(data, "_load_npy", lambda path: loads.append(path))
    assert "its arrays need 0.00 GiB, more than the 0.00 GiB (80%)" in one_error(
        capsys, ["fit-ranker", str(source), "--out", str(tmp_path / "r")])
    assert loads == [], "nothing was loaded"
    monkeypatch.setattr(data, "available_memory", lambda: 2**30)
    monkeypatch.undo()
    assert sum(len(t) for t in data.load_trajectory_arrays(source)) == 4000


def test_an_os_error_is_one_error_line_naming_the_path_and_the_reason(arrays, tmp_path, capsys, monkeypatch):
    import sb3_rank2reward.fitting as fitting

    def refused(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x"))

    monkeypatch.setattr(fitting, "fit_ranker", refused)  # as open() deep inside a command raises it
    err = one_error(capsys, ["fit-ranker", str(arrays), "--out", str(tmp_path / "r"), "--steps", "5"])
    assert err.strip().endswith(f"error: {tmp_path / 'x'}: Permission denied"), err


def _unwritable(monkeypatch, folder):
    """Make ``folder`` refuse new files, as a read-only place (``/sys``) does (root ignores chmod)."""
    import sb3_rank2reward.serialization as serialization

    real = serialization.tempfile.mkstemp

    def mkstemp(*args, dir=None, **kwargs):
        if dir is not None and Path(dir) == folder:
            raise PermissionError(13, "Permission denied", str(Path(dir) / "tmp"))
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(serialization.tempfile, "mkstemp", mkstemp)


@pytest.mark.parametrize("command", ["fit-ranker", "eval-ranker", "index-videos", "record-demos", "train",
                                     "fit-ranker --cache"])
def test_an_out_that_cannot_be_written_is_refused_before_any_work(arrays, tmp_path, capsys, monkeypatch, command):
    import sb3_rank2reward.cli.demos as demos
    import sb3_rank2reward.cli.rankers as rankers
    import sb3_rank2reward.cli.store as store
    import sb3_rank2reward.cli.train as train
    import sb3_rank2reward.fitting as fitting

    def no_work(*args, **kwargs):
        raise AssertionError("the work started")

    for module, name in ((fitting, "fit_ranker"), (rankers, "reward_curves"), (store, "index_videos"),
                         (demos, "collect_pendulum_demos"), (train, "train"), (fitting, "read_trajectories")):
        monkeypatch.setattr(module, name, no_work)
    ranker = tmp_path / "ranker"
    ranker.mkdir()  # (eval-ranker loads the ranker first: a real one is not needed to reach the check)
    locked = tmp_path / "locked"
    locked.mkdir()
    out = str(locked / "sub" / "out")
    monkeypatch.setattr(rankers.Ranker, "load", lambda path: None)
    argv = {"fit-ranker": ["fit-ranker", str(arrays), "--out", out],
            "eval-ranker": ["eval-ranker", str(ranker), str(arrays), "--out", out],
            "index-videos": ["index-videos", str(arrays), "--out", out],
            "record-demos": ["record-demos", "--out", out],
            "train": ["train", "--env", "Pendulum-v1", "--method", "env", "--out", out],
            "fit-ranker --cache": ["fit-ranker", str(ranker), "--out", str(tmp_path / "r"), "--encoder", "e.pt",
                                   "--cache", out]}[command]
    monkeypatch.setattr(rankers, "encoder_from_args", lambda args: object() if args.encoder else None)
    _unwritable(monkeypatch, locked)
    err = one_error(capsys, argv)
    assert f"{locked}: Permission denied: a " in err and f"cannot be written to {out}" in err, err
    assert list(locked.iterdir()) == [], "nothing is left behind"
    afile = tmp_path / "afile"
    afile.write_text("mine")
    argv[argv.index(out)] = str(afile)
    assert f"{afile} is a file, not a folder" in one_error(capsys, argv)


def test_every_command_prints_warnings_as_one_warning_line(tmp_path):
    import subprocess
    import sys

    # (in a process of its own: pytest records warnings instead of printing them)
    script = ("import warnings, sys\n"
              "import sb3_rank2reward.cli.train as train\n"
              "def warn_and_stop(config, resume):\n"
              "    warnings.warn('the expert videos are short', UserWarning, stacklevel=2)\n"
              "    raise ValueError('stopped')\n"
              "train.train = warn_and_stop\n"
              "from sb3_rank2reward.cli import main\n"
              "sys.exit(main(sys.argv[1:]))\n")
    result = subprocess.run([sys.executable, "-c", script, "train", "--env", "Pendulum-v1", "--method", "env",
                             "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})
    assert result.returncode == 2
    assert result.stderr.splitlines() == ["warning: the expert videos are short", "sb3-r2r train: error: stopped"], (
        result.stderr)
