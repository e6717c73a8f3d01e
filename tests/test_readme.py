"""The README's "first hour" commands run as written (with smaller budgets): videos -> ranker -> curves -> agent."""

import json
import os
import re
import shlex
from pathlib import Path

import pytest

from sb3_rank2reward.cli import main
from tests.doc_commands import commands_in_block, with_values

README = Path(__file__).resolve().parents[1] / "README.md"
# the same commands at a budget CI can afford; every other argument is the README's own
SMALLER = {"--episodes": "3", "--steps": {"fit-ranker": "3", "train": "40"}}
TRAIN_EXTRA = ["--learning-starts", "20", "--eval-freq", "20", "--eval-episodes", "1", "--max-episode-steps", "20",
               "--batch-size", "16", "--disc-batch-size", "16", "--disc-train-freq", "20", "--net-arch", "32"]


def first_hour_commands() -> list[list[str]]:
    return [c[1:] for c in commands_in_block(README.read_text(), "first-hour") if c[0] == "sb3-r2r"]


def smaller(args: list[str]) -> list[str]:
    args = with_values(args, SMALLER, args[0])
    if args[0] == "record-demos":
        args += ["--size", "32"]
    if args[0] == "fit-ranker":
        args += ["--batch-size", "8"]
    if args[0] == "train":
        args += TRAIN_EXTRA
    return args


def test_first_hour_commands_give_a_ranker_a_curve_and_an_agent(tmp_path, capsys):
    pytest.importorskip("metaworld")
    commands = first_hour_commands()
    assert [c[0] for c in commands] == ["record-demos", "fit-ranker", "eval-ranker", "train"]
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        for args in commands:
            assert main(smaller(args)) == 0, f"sb3-r2r {shlex.join(args)} failed"
    finally:
        os.chdir(cwd)
    assert (tmp_path / "rankers/reach/eval/curves.png").stat().st_size > 1000
    assert (tmp_path / "runs/reach/learning_curve.png").is_file()
    assert (tmp_path / "runs/reach/eval.csv").read_text().count("\n") >= 2
    horizon = (tmp_path / "videos/reach/horizon/train").resolve()
    said = f"discriminator: 2 expert trajectories from {horizon} (median 151 frames); it reads the ranker's trunk "
    assert re.search(re.escape(said) + r"features \(\d+ values each\)", capsys.readouterr().out)
    result = json.loads((tmp_path / "runs/reach/result.json").read_text())
    assert result["disc_expert"] == str(horizon), \
        "D learns from the episodes run on to the horizon, which record-demos wrote beside the ranker's videos"
