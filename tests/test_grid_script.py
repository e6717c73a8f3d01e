"""The Meta-World grid script's bookkeeping: its queue file, its locks, and its comparison with gail."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import threading
import time
from functools import partial
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


GRID_MODULES = ("variants", "cells", "plan", "budgets", "report", "calibration")


@pytest.fixture(scope="module")
def grid():
    """
    The grid script's names (benchmarks/grid/'s modules and metaworld_grid.py's) in one namespace, and each module
    under ``grid.mod`` (``grid.mod.plan``): a test patches a name in the module that looks it up.
    """
    sys.path.insert(0, str(ROOT / "benchmarks"))  # the script imports its siblings docs_block and grid/
    try:
        modules = {name: importlib.import_module(f"grid.{name}") for name in GRID_MODULES}
        script = importlib.import_module("metaworld_grid")
        names = {k: v for m in [*modules.values(), script] for k, v in vars(m).items() if not k.startswith("__")}
        yield SimpleNamespace(**names, mod=SimpleNamespace(**modules))
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))


def test_the_committed_queue_parses_and_lists_each_cell_once(grid):
    cells = grid.read_queue(ROOT / "benchmarks" / "metaworld_queue.txt")
    assert len(cells) == len(set(cells)) > 0
    # every queued cell is one the background script's report counts: its task, method and seed are listed there
    report = (ROOT / "benchmarks" / "grid_in_background.sh").read_text().partition("grid_here --report")[2]
    words = report.partition(";;")[0].replace("\\", " ").split()
    seeds = {int(word) for word in words[words.index("--seeds") + 1:words.index("--tasks")]}
    tasks = set(words[words.index("--tasks") + 1:words.index("--methods")])
    methods = set(words[words.index("--methods") + 1:])
    assert all(task in tasks and method in methods and seed in seeds for task, method, seed in cells)


def test_the_committed_budget_queue_parses_and_lists_each_cell_once(grid):
    cells = grid.read_queue(ROOT / "benchmarks" / "metaworld_budget_queue.txt")
    assert len(cells) == len(set(cells)) > 0 and all(len(cell) == 4 for cell in cells), "each cell names its budget"
    # the grid at each task's budget learns with SBX; a 65k cell is compared with the 65k grid's, of SB3's SAC
    assert all(any(f"+{learner}" in method for learner in ("sbx", "crossq", "tqc"))
               for _, method, _, steps in cells if steps != 65000)
    assert all("+sbx" not in method for _, method, _, steps in cells if steps == 65000)


def test_a_queue_keeps_its_order_and_skips_comments(grid, tmp_path):
    queue = tmp_path / "queue.txt"
    queue.write_text("# plan\n\npush-v3 gail+horizon 1  # second seed\nreach-v3 env+fixed 0\n"
                     "hammer-v3 env+sbx 0 300000\n")
    assert grid.read_queue(queue) == [("push-v3", "gail+horizon", 1), ("reach-v3", "env+fixed", 0),
                                      ("hammer-v3", "env+sbx", 0, 300000)]


def test_a_cell_with_its_own_budget_runs_and_is_finished_at_that_budget(grid, tmp_path):
    args = argparse.Namespace(steps=65000, results=tmp_path / "results", root=tmp_path / "root", shard=(0, 1))
    assert grid.cell_args(("reach-v3", "env", 1), args) == ("reach-v3", "env", 1, args)
    task, method, seed, its = grid.cell_args(("hammer-v3", "env+sbx", 0, 300000), args)
    assert (task, method, seed, its.steps, args.steps) == ("hammer-v3", "env+sbx", 0, 300000, 65000)
    assert grid.split_method("env+sbx")[1] == ["--algo", "sbx-sac"]
    queue = tmp_path / "queue.txt"
    queue.write_text("hammer-v3 env+sbx 0 300000\nhammer-v3 env+sbx 1 300000\n")
    kept = args.results / "steps300000" / "hammer-v3" / "env+sbx" / "seed0"
    kept.mkdir(parents=True)
    (kept / "result.json").write_text(json.dumps({"final": {"timesteps": 65000}}))
    assert grid.next_queued(queue, set(), args) == ("hammer-v3", "env+sbx", 0, 300000), "65k of its 300k: not done"
    (kept / "result.json").write_text(json.dumps({"final": {"timesteps": 300000}}))
    assert grid.next_queued(queue, set(), args) == ("hammer-v3", "env+sbx", 1, 300000)


@pytest.mark.parametrize(("text", "message"), [
    ("reach-v3 rank2reward\n", "queue.txt:1: expected 'TASK METHOD SEED \\[STEPS or budget\\]'"),
    ("reach-v3 rank2reward 0 many\n", "queue.txt:1: expected 'TASK METHOD SEED \\[STEPS or budget\\]'"),
    ("# only a comment\n", "lists no cells"),
    ("reach-v3 rank2reward+bogus 0\n", "unknown variant 'bogus'"),
])
def test_a_bad_queue_stops_with_one_error_line(grid, tmp_path, text, message):
    queue = tmp_path / "queue.txt"
    queue.write_text(text)
    with pytest.raises(SystemExit, match=message):
        grid.read_queue(queue)


def test_a_second_launch_waits_while_the_first_prepares(grid, tmp_path):
    inside: list[str] = []
    first_in, release = threading.Event(), threading.Event()

    def first() -> None:
        with grid.preparing(tmp_path, "videos-reach-v3"):
            inside.append("first")
            first_in.set()
            release.wait(10)
            inside.append("first leaving")

    def second() -> None:
        with grid.preparing(tmp_path, "videos-reach-v3"):
            inside.append("second")

    a = threading.Thread(target=first)
    a.start()
    first_in.wait(10)
    b = threading.Thread(target=second)
    b.start()
    time.sleep(0.3)
    assert inside == ["first"], "the second entered while the first held the lock"
    release.set()
    a.join(10)
    b.join(10)
    assert inside == ["first", "first leaving", "second"]


def test_ahead_only_beyond_both_spreads(grid):
    assert grid.verdict(np.array([1.0, 0.8, 0.9]), np.array([0.4, 0.0, 0.9])) == "ahead"
    assert grid.verdict(np.array([0.9, 0.0, 0.9]), np.array([0.0, 0.4, 0.4])) == "within the spread"
    assert grid.verdict(np.array([0.0, 0.0, 0.0]), np.array([0.8, 0.7, 0.4])) == "behind"


def test_a_method_without_seeds_says_whether_it_is_pending_or_superseded(grid):
    pending = grid.missing_row("push-v3", "rank2reward", horizon_ran=False)
    assert pending.startswith("| push-v3 | rank2reward | 0 | not run yet |")
    superseded = grid.missing_row("push-v3", "gail", horizon_ran=True)
    assert "not run: `train`'s default is gail+horizon" in superseded
    assert grid.missing_row("push-v3", "gail+window5000", horizon_ran=False) is None  # a variant not run: no row


def test_rank2reward_is_compared_with_gail_of_the_same_variants(grid):
    def cell(task, method, success, seeds=3):
        return {"task": task, "method": method, "seeds": seeds, "success_any": success,
                "true_return": [100.0] * seeds}

    results = [cell("button-press-v3", "rank2reward+horizon", [1.0, 0.9, 1.0]),
               cell("button-press-v3", "gail+horizon", [0.0, 0.1, 0.0]),
               cell("button-press-v3", "gail", [1.0, 1.0, 1.0]),  # another D: not rank2reward+horizon's pair
               cell("push-v3", "rank2reward", [1.0], seeds=1), cell("push-v3", "gail", [0.0], seeds=1)]
    lines = grid.against_gail(results, ["button-press-v3", "push-v3"])
    rows = [line for line in lines if line.startswith("| button-press") or line.startswith("| push")]
    assert len(rows) == 1 and "| horizon |" in rows[0] and "| ahead |" in rows[0], rows
    assert ("of the 1 task compared here: on success at any step on 1 (button-press-v3), on true return on 0 "
            in lines[-1]), lines[-1]


def test_how_quickly_compares_the_return_over_the_run_and_lists_first_successes(grid):
    def cell(method, over_run, first, seed_ids=(0, 1, 2)):
        return {"task": "button-press-v3", "method": method, "seeds": len(first), "seed_ids": list(seed_ids),
                "success_any": [0.0] * len(first), "true_return": [100.0] * len(first),
                "true_return_over_run": over_run, "first_success_step": first}

    results = [cell("rank2reward+horizon", [120.0, 110.0, 130.0], [20000, 25000, None]),
               cell("gail+horizon", [60.0, 50.0, 70.0], [40000, None, None]),
               cell("rank2reward+alpha0.1", [10.0, 11.0], [None, None], (0, 1)),  # no gail of that D: no row
               # seeds are matched by number: seed 3 of rank2reward has no gail seed 3, seed 1 of gail none here
               cell("rank2reward+window5000", [90.0, 95.0], [50000, 30000], (0, 3)),
               cell("gail+window5000", [40.0, 45.0], [20000, 10000], (0, 1))]
    lines = grid.how_quickly(results, 65000)
    rows = [line for line in lines if line.startswith("| button-press")]
    assert rows[0] == "| button-press-v3 | horizon | 120 ± 8 vs 60 ± 8 | ahead | 20k, 25k, never | 40k, never, never |"
    assert len(rows) == 2
    assert "none up to 65k" in lines[0]
    assert lines[-1] == ("Ahead over the run beyond the spread, with some variant: on 1 of the 1 tasks "
                         "(button-press-v3). Of the 3 seed pairs where either method succeeds at some evaluation, "
                         "rank2reward succeeds first on 2, gail on 1, both at once on 0."), lines[-1]
    # cells reported before the columns existed give no row, and no table without a row
    assert grid.how_quickly([{k: v for k, v in r.items() if k != "true_return_over_run"} for r in results],
                            65000) == []


def test_the_readme_s_claims_table_bolds_only_what_is_ahead_and_skips_pairs_of_one_seed(grid):
    def cell(task, method, success, ret):
        return {"task": task, "method": method, "seeds": len(success), "success_any": success, "true_return": ret}

    results = [cell("reach-v3", "rank2reward+fixed+noise+horizon", [1.0, 0.0, 0.0], [1300.0, 1200.0, 1160.0]),
               cell("reach-v3", "gail+fixed+noise+horizon", [0.0, 1.0, 0.0], [200.0, 1100.0, 700.0]),
               cell("reach-v3", "rank2reward+fingertips+fixed+noise+horizon", [1.0, 1.0], [900.0, 1000.0]),
               cell("reach-v3", "gail+fingertips+fixed+noise+horizon", [0.0, 0.0], [950.0, 1050.0]),
               cell("reach-v3", "env+fixed", [1.0, 1.0], [1300.0, 1300.0]),
               cell("push-v3", "rank2reward+horizon", [0.0], [20.0]), cell("push-v3", "gail+horizon", [0.0], [10.0]),
               cell("button-press-v3", "rank2reward+horizon", [0.0, 0.0], [50.0, 60.0]),  # gail ahead: its side bold
               cell("button-press-v3", "gail+horizon", [0.0, 0.0], [100.0, 110.0])]
    rows = grid.claims_table(results).splitlines()[2:]
    assert rows == [
        "| reach-v3 | one goal | 3 | 0.33 ± 0.47 / 0.33 ± 0.47 | **1220 ± 59** / 667 ± 368 | 1.00 ± 0.00 / 1300 ± 0 |",
        "| reach-v3 | one goal, the fingertip expert's videos | 2 | **1.00 ± 0.00** / 0.00 ± 0.00 | 950 ± 50 / "
        "1000 ± 50 | (as above) |",
        "| button-press-v3 | default | 2 | 0.00 ± 0.00 / 0.00 ± 0.00 | 55 ± 5 / **105 ± 5** | — |"], rows
    # push's pair of one seed each: no row


def test_the_comparison_shows_the_env_oracle_for_scale(grid):
    results = [{"task": "push-v3", "method": "env", "seeds": 1, "success_any": [0.0], "true_return": [20.0]},
               {"task": "reach-v3", "method": "env", "seeds": 0, "success_any": [], "true_return": []},
               {"task": "reach-v3", "method": "env+fixed", "seeds": 2, "success_any": [1.0, 0.0],
                "true_return": [1300.0, 1100.0]}]
    lines = grid.against_gail(results, ["push-v3", "reach-v3"])
    assert lines[-1].endswith("push-v3 0.00 ± 0.00 / 20 ± 0 (1 seed); "
                              "reach-v3 (env+fixed) 0.50 ± 0.50 / 1200 ± 100 (2 seeds).")


def test_the_wall_clock_line_compares_the_median_speeds(grid):
    results = [{"task": "push-v3", "method": "env", "steps_per_second": [50.0, 60.0]},
               {"task": "push-v3", "method": "env+fixed", "steps_per_second": [40.0]},
               {"task": "push-v3", "method": "rank2reward+horizon", "steps_per_second": [20.0, 25.0]},
               {"task": "push-v3", "method": "gail", "steps_per_second": [10.0]}]
    line = grid.wall_clock(results)
    assert "env's reward 50.0 steps/s (median of 3 cells)" in line
    assert "learned camera reward 20.0 (median of 3): a ratio of 0.40." in line
    assert grid.wall_clock(results[:2]).startswith("Wall clock: no timed cells")


def test_a_queue_is_read_again_before_each_cell(grid, tmp_path, monkeypatch):
    queue = tmp_path / "queue.txt"
    queue.write_text("reach-v3 env 0\nreach-v3 env 1\n")
    ran: list[tuple[str, str, int]] = []

    def run_cell(task: str, method: str, seed: int, args) -> None:
        ran.append((task, method, seed))
        if len(ran) == 1:  # the plan edited while the first cell runs: a new cell first, seed 1 dropped
            queue.write_text("reach-v3 env 0\npush-v3 env 0\n")

    monkeypatch.setattr(grid.mod.plan, "run_cell", run_cell)
    args = grid.argparse.Namespace(results=tmp_path / "results", steps=1000, shard=(0, 1), root=tmp_path)
    grid.run_queue(queue, set(), args)
    assert ran == [("reach-v3", "env", 0), ("push-v3", "env", 0)]


def test_a_stop_file_lets_the_running_cell_finish_and_takes_no_new_one(grid, tmp_path, monkeypatch, capsys):
    queue = tmp_path / "queue.txt"
    queue.write_text("reach-v3 env 0\nreach-v3 env 1\n")
    ran: list[tuple[str, str, int]] = []

    def run_cell(task: str, method: str, seed: int, args) -> None:
        ran.append((task, method, seed))
        (tmp_path / grid.STOP_FILE).touch()  # asked to stop while the first cell runs

    monkeypatch.setattr(grid.mod.plan, "run_cell", run_cell)
    args = grid.argparse.Namespace(results=tmp_path / "results", steps=1000, shard=(0, 1), root=tmp_path)
    grid.run_queue(queue, set(), args)
    assert ran == [("reach-v3", "env", 0)]
    assert "no new cell taken" in capsys.readouterr().out


def test_a_queue_passes_over_finished_cells(grid, tmp_path, monkeypatch):
    queue = tmp_path / "queue.txt"
    queue.write_text("reach-v3 env 0\nreach-v3 env 1\n")
    args = grid.argparse.Namespace(results=tmp_path / "results", steps=1000, shard=(0, 1))
    monkeypatch.setattr(grid.mod.plan, "finished", lambda run, steps: run.name == "seed0")
    assert grid.next_queued(queue, set(), args) == ("reach-v3", "env", 1)
    assert grid.next_queued(queue, {("reach-v3", "env", 1)}, args) is None


def test_a_running_worker_passes_over_a_variant_added_after_it_started(grid, tmp_path, capsys):
    """The lanes run a copy of the grid taken at their start; the queue file is this repository's, edited live."""
    queue = tmp_path / "queue.txt"
    queue.write_text("reach-v3 rank2reward+newer 0\nreach-v3 env 1\n")
    args = grid.argparse.Namespace(results=tmp_path / "results", steps=1000, shard=(0, 1))
    assert grid.next_queued(queue, set(), args) == ("reach-v3", "env", 1)
    assert "queue.txt:1: passed over, variant newer unknown to this worker" in capsys.readouterr().out
    assert grid.next_queued(queue, set(), args) == ("reach-v3", "env", 1)
    assert "passed over" not in capsys.readouterr().out, "noted once"
    second = grid.argparse.Namespace(**{**vars(args), "shard": (1, 2)})  # shards deal by line, known or not
    assert grid.next_queued(queue, set(), second) == ("reach-v3", "env", 1)
    assert grid.next_queued(queue, set(), grid.argparse.Namespace(**{**vars(args), "shard": (0, 2)})) is None
    with pytest.raises(SystemExit, match="unknown variant 'newer'"):  # a new launch still refuses it
        grid.read_queue(queue)


def test_a_method_s_variants_are_sorted_into_what_they_change(grid):
    assert grid.split_method("rank2reward+goal+horizon+window5000") == (
        "rank2reward", ["--disc-policy-window", "5000", "--disc-input", "frames"], (), ("horizon",), ("goal",))
    assert grid.split_method("rank2reward+goal+horizon+trunk")[1] == ["--disc-input", "trunk"]
    assert grid.split_method("gail+fixed+noise") == ("gail", ["--fixed-variation", "0"], ("fixed", "noise"), (), ())


def test_d_s_own_camera_records_its_videos_from_that_camera_alone(grid, tmp_path, monkeypatch):
    calls = []

    def record(args, log=None):
        calls.append(args)
        (Path(args[args.index("--out") + 1]) / "train").mkdir(parents=True)

    monkeypatch.setattr(grid.mod.cells, "sb3_r2r", record)
    args = grid.argparse.Namespace(root=tmp_path)
    _, _, recording, expert, _ = grid.split_method("rank2reward+horizon+jitter+nowd+long+corner4+d10corner4")
    videos = grid.ensure_expert_videos("drawer-open-v3", args, recording, expert)
    assert videos == tmp_path / "videos" / "drawer-open-v3-jitter-d10corner4-horizon" / "train"
    (command,) = calls
    assert "--camera-jitter" not in command, "D's videos from corner4 itself, not jittered around it"
    last = {flag: command[len(command) - 1 - command[::-1].index(flag) + 1] for flag in ("--camera", "--episodes")}
    assert last == {"--camera": "corner4", "--episodes": "10"}  # the later option wins in argparse
    grid.ensure_expert_videos("drawer-open-v3", args, ("jitter",), ("horizon",))
    assert "--camera-jitter" in calls[-1], "without a camera of its own, D's videos are the ranker's viewpoints"


def _kept_run(folder: Path, steps: int) -> None:
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(f'{{"final": {{"timesteps": {steps}}}}}')
    rows = [f"{t},0.0,{t / steps:.2f},{t}" for t in range(5000, steps + 1, 5000)]
    (folder / "eval.csv").write_text("timesteps,success_final,success_any,true_return\n" + "\n".join(rows) + "\n")


def test_the_env_oracle_on_the_calibration_task_is_its_calibration_run_up_to_the_budget(grid, tmp_path):
    results = tmp_path / "results"
    _kept_run(results / "calibration" / "reach-v3" / "env" / "seed0", 20000)
    assert grid.kept_cell(results, 15000, "reach-v3", "env", 0) == results / "calibration/reach-v3/env/seed0"
    # a calibration shorter than the budget, another seed, method or task: the grid's own cell
    assert grid.kept_cell(results, 25000, "reach-v3", "env", 0) == results / "steps25000/reach-v3/env/seed0"
    assert grid.kept_cell(results, 15000, "reach-v3", "env", 1) == results / "steps15000/reach-v3/env/seed1"
    assert grid.kept_cell(results, 15000, "reach-v3", "gail", 0) == results / "steps15000/reach-v3/gail/seed0"
    args = grid.argparse.Namespace(results=results, steps=15000, shard=(0, 1))
    queue = tmp_path / "queue.txt"
    queue.write_text("reach-v3 env 0\nreach-v3 env 1\n")
    assert grid.next_queued(queue, set(), args) == ("reach-v3", "env", 1)  # seed 0 is not run again
    (curve,) = grid.read_cells(results, 15000, ["reach-v3"], ["env"], [0, 1])[("reach-v3", "env")]
    assert [row["timesteps"] for row in grid.at_budget(curve, 15000)] == [5000, 10000, 15000]
    # a grid cell of its own, once finished, is the one reported
    _kept_run(results / "steps15000" / "reach-v3" / "env" / "seed0", 15000)
    assert grid.kept_cell(results, 15000, "reach-v3", "env", 0) == results / "steps15000/reach-v3/env/seed0"


def test_a_snapshot_never_replaces_a_longer_record_of_an_earlier_machine(grid, tmp_path):
    args = grid.argparse.Namespace(results=tmp_path / "results", steps=1000, root=tmp_path / "root")
    name = grid.cell_name(1000, "reach-v3", "env", 0)
    run, committed = args.root / "metaworld" / name, grid.in_progress_dir(args.results / name)

    def evaluations(folder: Path, n: int) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "config.json").write_text("{}")
        (folder / "eval.csv").write_text("timesteps\n" + "".join(f"{100 * (i + 1)}\n" for i in range(n)))

    evaluations(committed, 3)  # an earlier machine's run, stopped at its third evaluation
    evaluations(run, 2)  # the same cell restarted from zero here
    grid.snapshot("reach-v3", "env", 0, args)
    assert len((committed / "eval.csv").read_text().splitlines()) == 4
    evaluations(run, 4)  # once it has gone further, its record replaces the earlier one
    grid.snapshot("reach-v3", "env", 0, args)
    assert len((committed / "eval.csv").read_text().splitlines()) == 5


def test_keeping_a_finished_cell_drops_its_in_progress_record_and_the_folders_it_empties(grid, tmp_path):
    results = tmp_path / "results"
    cells = [results / grid.cell_name(1000, "reach-v3", "env", seed) for seed in (0, 1)]
    for kept in cells:
        record = grid.in_progress_dir(kept)
        record.mkdir(parents=True)
        (record / "eval.csv").write_text("timesteps\n100\n")
    run = tmp_path / "run"
    run.mkdir()
    for name in grid.KEPT_FILES:
        (run / name).write_text("{}")
    grid.keep_result(run, cells[0])
    assert sorted(p.name for p in cells[0].parent.iterdir()) == ["seed0"]
    assert not grid.in_progress_dir(cells[0]).exists()
    assert grid.in_progress_dir(cells[1]).is_dir()  # the other seed's record, and so its folders, stay
    grid.keep_result(run, cells[1])
    assert sorted(p.name for p in (results / "in_progress").iterdir()) == []  # nothing empty left behind


def test_pending_lists_each_unfinished_cell_with_the_steps_its_checkpoint_holds(grid, tmp_path):
    args = grid.argparse.Namespace(results=tmp_path / "results", root=tmp_path / "root", steps=20000)
    cell = {seed: args.root / "metaworld" / grid.cell_name(20000, "push-v3", "gail", seed) for seed in range(5)}
    _kept_run(args.results / grid.cell_name(20000, "push-v3", "gail", 0), 20000)  # finished and kept
    for seed, steps in ((1, 10000), (2, 15000)):  # stopped, and running (a live process holds its lock)
        _kept_run(cell[seed], steps)
        (cell[seed] / "result.json").unlink()
        (cell[seed] / "checkpoint").mkdir()
    (cell[2] / ".lock").write_text(str(grid.os.getpid()))
    _kept_run(cell[3], 5000)  # evaluated once, but no checkpoint yet: it starts again from zero
    (cell[3] / "result.json").unlink()
    record = grid.in_progress_dir(args.results / grid.cell_name(20000, "push-v3", "gail", 4))
    _kept_run(record, 15000)  # only another machine's record: nothing here to resume from
    lines = [grid.pending("push-v3", "gail", seed, args) for seed in range(5)]
    assert lines == [
        None,
        ("push-v3 gail 1: stopped, checkpoint at 10000 of 20000 steps", 10000),
        ("push-v3 gail 2: running, checkpoint at 15000 of 20000 steps", 15000),
        ("push-v3 gail 3: not started", 0),
        ("push-v3 gail 4: not started (in_progress/ holds 15000 steps of a run elsewhere)", 0),
    ]
    # with the wall clock its evaluations record: its rate so far, and the time its steps left take at it
    (cell[1] / "eval.csv").write_text("timesteps,success_any,wall_seconds\n5000,0.0,200\n10000,0.0,400\n")
    assert grid.pending("push-v3", "gail", 1, args)[0] == (
        "push-v3 gail 1: stopped, checkpoint at 10000 of 20000 steps (25.0 steps/s so far: about 0.1 h to go)")


def test_a_cell_runs_the_package_the_grid_imported_not_the_working_directory_s(grid, tmp_path, monkeypatch):
    """`python -m` puts its working directory first on the path: a lane running a copy of the repository, started
    from the work tree, would otherwise train with the work tree's code as it is edited."""
    import subprocess

    import sb3_rank2reward

    monkeypatch.chdir(tmp_path)
    (tmp_path / "sb3_rank2reward").mkdir()  # a package of that name in the working directory must not be taken
    (tmp_path / "sb3_rank2reward" / "__init__.py").write_text("raise ImportError('the working directory copy')")
    (tmp_path / "sb3_rank2reward" / "cli.py").write_text("raise ImportError('the working directory copy')")
    calls = []
    real_run = subprocess.run
    monkeypatch.setattr(subprocess, "run", lambda command, **kwargs: calls.append(kwargs) or real_run(
        [command[0], "-c", "import sb3_rank2reward; print(sb3_rank2reward.__file__)"], **kwargs))
    log = tmp_path / "log.txt"
    grid.sb3_r2r(["--help"], log)
    assert Path(log.read_text().strip()).resolve() == Path(sb3_rank2reward.__file__).resolve()
    assert calls[0]["cwd"] == grid.PACKAGE_PARENT


def test_each_task_s_budget_is_its_first_evaluation_at_the_target_or_the_cap(grid, tmp_path):
    results = tmp_path / "results"
    cell = partial(grid.cell_name, grid.BUDGET_MAX, method=grid.BUDGET_METHOD, seed=0)
    # success t / steps at every 5000 steps: reaches 0.8 at the last evaluation, 20k
    _kept_run(results / cell(task="hammer-v3"), 20000)
    kept = results / cell(task="reach-v3")  # finished without reaching it: the cap
    kept.mkdir(parents=True)
    (kept / "result.json").write_text(json.dumps({"final": {"timesteps": grid.BUDGET_MAX}}))
    (kept / "eval.csv").write_text("timesteps,success_final,success_any,true_return\n5000,0,0.5,10\n")
    running = grid.in_progress_dir(results / cell(task="push-v3"))  # still going, evaluations so far
    running.mkdir(parents=True)
    (running / "eval.csv").write_text("timesteps,success_final,success_any,true_return\n5000,0,0.2,3\n")
    budgets = grid.task_budgets(results)
    assert budgets["reach-v3"]["budget"] == grid.BUDGET_MAX and not budgets["reach-v3"]["reached"]
    assert budgets["push-v3"]["budget"] is None and budgets["push-v3"]["evaluated_to"] == 5000
    assert budgets["door-open-v3"] == {"budget": None, "reached": False, "finished": False, "evaluated_to": 0,
                                       "success_any_at_budget": None, "true_return_at_budget": None,
                                       "best_success_any": None}
    # hammer's 20k run is no finished 300k calibration: its evaluations so far (none in in_progress/) are none
    assert budgets["hammer-v3"]["budget"] is None
    _kept_run(grid.in_progress_dir(results / cell(task="hammer-v3")), 20000)
    assert grid.task_budgets(results)["hammer-v3"]["budget"] == 20000


def test_a_calibration_run_that_stopped_at_its_target_is_finished(grid, tmp_path):
    run = tmp_path / "run"
    _kept_run(run, 20000)
    assert not grid.finished(run, 300000)
    (run / "result.json").write_text(json.dumps({"final": {"timesteps": 20000}, "stopped_at_success": 20000}))
    assert grid.finished(run, 300000)
    assert grid.split_method("env+sbx+stop0.8")[1] == ["--algo", "sbx-sac", "--stop-success", "0.8"]


def test_a_cell_at_the_task_s_budget_waits_for_its_calibration_then_runs_to_it(grid, tmp_path):
    queue = tmp_path / "queue.txt"
    queue.write_text("hammer-v3 rank2reward+horizon+sbx 0 budget\nreach-v3 gail+horizon+sbx 1 budget\n")
    assert grid.read_queue(queue) == [("hammer-v3", "rank2reward+horizon+sbx", 0, grid.AT_BUDGET),
                                      ("reach-v3", "gail+horizon+sbx", 1, grid.AT_BUDGET)]
    results = tmp_path / "results"
    args = argparse.Namespace(steps=65000, results=results, root=tmp_path / "root", shard=(0, 1))
    assert grid.next_queued(queue, set(), args) is None, "no calibration has set a budget yet"
    calibration = partial(grid.cell_name, grid.BUDGET_MAX, method=grid.BUDGET_METHOD, seed=0)
    _kept_run(results / calibration(task="reach-v3"), 20000)  # success 0.8 first at 20k (t / 25000 below)
    (results / calibration(task="reach-v3") / "result.json").write_text(
        json.dumps({"final": {"timesteps": 20000}, "stopped_at_success": 20000}))
    (results / calibration(task="reach-v3") / "eval.csv").write_text(
        "timesteps,success_final,success_any,true_return\n"
        + "".join(f"{t},0,{t / 25000:.2f},{t}\n" for t in range(5000, 20001, 5000)))
    assert grid.next_queued(queue, set(), args) == ("reach-v3", "gail+horizon+sbx", 1, 20000)
    # the cell done at its budget is passed over; hammer still waits
    _kept_run(results / grid.cell_name(20000, "reach-v3", "gail+horizon+sbx", 1), 20000)
    assert grid.next_queued(queue, set(), args) is None


@pytest.mark.parametrize("line, error", [
    ("pick-place-v3 env+sbx 0 budget", "no calibration"),
    ("reach-v3 env+sbx 0 soon", "expected 'TASK METHOD SEED"),
])
def test_a_queue_line_with_a_budget_it_cannot_have_is_refused(grid, tmp_path, line, error):
    queue = tmp_path / "queue.txt"
    queue.write_text(line + "\n")
    with pytest.raises(SystemExit, match=error):
        grid.read_queue(queue)


def test_a_two_core_cell_waits_for_both_cores_and_one_core_cells_for_either(grid, tmp_path, monkeypatch):
    monkeypatch.setattr(grid.os, "cpu_count", lambda: 2)
    assert grid.cores_needed("rank2reward+horizon+overlap") == 2 and grid.cores_needed("gail+sbx") == 1
    assert grid.cores_needed("rank2reward+horizon+sbx+overlap") == 1, "two overlapped SBX cells share the cores"
    assert grid.split_method("rank2reward+sbx+overlap")[1] == ["--algo", "sbx-sac", "--vec-env", "subproc",
                                                               "--overlap"]
    events = []

    def cell(name: str, cores: int, seconds: float) -> None:
        with grid.holding_cores(tmp_path, cores, poll_seconds=0.01):
            events.append(f"{name} starts")
            time.sleep(seconds)
            events.append(f"{name} ends")

    with grid.holding_cores(tmp_path, 1):  # one core taken: a one-core cell runs on the other at once
        one = threading.Thread(target=cell, args=("one", 1, 0.0))
        one.start()
        one.join(timeout=5)
        assert events == ["one starts", "one ends"]
        two = threading.Thread(target=cell, args=("two", 2, 0.2))
        two.start()
        time.sleep(0.2)
        assert events[2:] == [], "the two-core cell waits for the core held here"
    two.join(timeout=5)
    assert events[2:] == ["two starts", "two ends"]
    two = threading.Thread(target=cell, args=("two", 2, 0.3))
    two.start()
    time.sleep(0.1)
    late = threading.Thread(target=cell, args=("late", 1, 0.0))
    late.start()
    late.join(timeout=5)
    two.join(timeout=5)
    assert events[4:] == ["two starts", "two ends", "late starts", "late ends"], "no core free until two ends"


def test_prune_removes_only_the_checkpoints_of_finished_runs_the_repository_keeps(grid, tmp_path):
    root, results = tmp_path / "root", tmp_path / "results"

    def run(cell: str, result: str | None, kept: str | None) -> Path:
        folder = root / "metaworld" / cell
        (folder / "checkpoint" / "callback").mkdir(parents=True)
        (folder / "checkpoint" / "callback" / "callback_arrays.npz").write_bytes(b"x" * 1000)
        (folder / "final").mkdir()
        if result is not None:
            (folder / "result.json").write_text(result)
        if kept is not None:
            (results / cell).mkdir(parents=True)
            (results / cell / "result.json").write_text(kept)
        return folder

    done = run("steps1000/reach-v3/env/seed0", '{"a": 1}', '{"a": 1}')
    not_kept = run("steps1000/reach-v3/env/seed1", '{"a": 1}', None)
    other_record = run("steps1000/reach-v3/env/seed2", '{"a": 2}', '{"a": 1}')
    running = run("steps1000/reach-v3/gail/seed0", None, None)
    locked = run("steps1000/reach-v3/gail/seed1", '{"a": 1}', '{"a": 1}')
    (locked / ".lock").write_text(str(grid.os.getpid()))
    assert grid.prune_finished(root, results, dry_run=True) == 1000 and (done / "checkpoint").is_dir()
    assert grid.prune_finished(root, results) == 1000
    assert not (done / "checkpoint").exists() and (done / "final").is_dir() and (done / "result.json").is_file()
    assert all((r / "checkpoint").is_dir() for r in (not_kept, other_record, running, locked))
    assert grid.prune_finished(root, results) == 0, "nothing left to remove"


@pytest.mark.parametrize("steps, scored_first_only", [(140000, True), (65000, False)])
def test_a_cell_scores_its_evaluations_first_episode_only_but_at_the_65k_grid_s_budget(
        grid, tmp_path, monkeypatch, steps, scored_first_only):
    """The 65k grid's report reads each evaluation's learned return over every episode (its D term, its corr)."""
    commands = []

    def train(args, log=None):
        commands.append(args)
        out = Path(args[args.index("--out") + 1])
        result = {"final": {"timesteps": steps, "success_any": 0.0, "success_final": 0.0, "true_return": 1.0}}
        for name in grid.KEPT_FILES:
            (out / name).write_text(json.dumps(result))

    monkeypatch.setattr(grid.mod.cells, "sb3_r2r", train)
    args = argparse.Namespace(root=tmp_path / "root", results=tmp_path / "results", steps=steps, eval_freq=5000,
                              extend_from=None)
    grid.run_cell("hammer-v3", "env+sbx", 0, args)
    (command,) = commands
    assert ("--eval-reward-episodes" in command) is scored_first_only
    if scored_first_only:
        assert command[command.index("--eval-reward-episodes") + 1] == "1"
