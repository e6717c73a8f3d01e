"""The "your own videos and environment" guide's example runs as written (smaller budgets): phone clips (1080p,
rotated, idle ends) -> fit-ranker -> eval-ranker -> a custom env as ``module:Id`` -> train."""

import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from sb3_rank2reward import Ranker
from sb3_rank2reward.cli import main
from tests.doc_commands import commands_in_block, with_values

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "own-data.md"
SMALLER = {"--train": "3", "--test": "1", "--steps": {"fit-ranker": "3", "train": "40"},
           "--eval-freq": "20"}
TRAIN_EXTRA = ["--learning-starts", "20", "--eval-episodes", "1", "--max-episode-steps", "20", "--batch-size", "16",
               "--disc-batch-size", "16", "--disc-train-freq", "20", "--net-arch", "32"]


def guide_commands() -> list[list[str]]:
    return commands_in_block(GUIDE.read_text(), "own-data")


def smaller(args: list[str]) -> list[str]:
    args = with_values(args, SMALLER, args[1])
    if args[:2] == ["sb3-r2r", "fit-ranker"]:
        args += ["--batch-size", "8"]
    if args[:2] == ["sb3-r2r", "train"]:
        args += TRAIN_EXTRA
    if args[0] == "python":
        args += ["--idle", "0.2"]
    return args


def test_the_own_data_example_runs_from_phone_clips_to_an_agent(tmp_path, capsys):
    commands = guide_commands()
    assert [c[:2] for c in commands] == [["cd", "examples/own_task"], ["python", "make_phone_clips.py"],
                                         ["sb3-r2r", "fit-ranker"], ["sb3-r2r", "eval-ranker"], ["sb3-r2r", "train"]]
    work = tmp_path / "own_task"
    shutil.copytree(ROOT / commands[0][1], work)
    cwd, path = os.getcwd(), list(sys.path)
    os.chdir(work)
    try:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        script = smaller(commands[1])
        subprocess.run([sys.executable, *script[1:]], check=True, env=env, timeout=600)
        for args in commands[2:]:
            assert main(smaller(args)[1:]) == 0, f"{shlex.join(args)} failed"
    finally:
        os.chdir(cwd)
        sys.path[:] = path
    printed = capsys.readouterr().out
    assert "clips/train/clip_000.mp4: turned 90 degrees (display matrix), trimmed" in printed
    metrics = json.loads((work / "rankers/dot/metrics.json").read_text())
    assert all(v["rotation"] == 90 and v["trimmed"][0] >= 5 for v in metrics["videos"].values())
    assert Ranker.load(work / "rankers/dot").spec.shape == (24, 24, 3)
    assert (work / "rankers/dot/eval/curves.png").stat().st_size > 1000
    assert (work / "runs/dot/eval.csv").read_text().count("\n") >= 2
    assert json.loads((work / "runs/dot/config.json").read_text())["env"] == "dot_task:DotToTarget-v0"
