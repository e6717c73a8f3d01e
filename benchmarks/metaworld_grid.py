"""
Meta-World from video: SAC on Rank2Reward against the baselines, a grid of tasks x methods x seeds.

Each cell is one `sb3-r2r train` run (printed as it starts, so it can be reproduced by hand) in its own process
with one torch and one renderer thread, resumed from its checkpoint if it was interrupted and skipped once
finished: the grid can be stopped at any point and run again, on any machine. A finished cell's result.json,
eval.csv and config.json are copied into benchmarks/results/metaworld/ (a few KB, committed), so finished cells
outlive the run folders; checkpoints, logs, videos and rankers stay in --root (outside the repository).
`--workers 2` runs two cells at once (a lock file per cell keeps two launches from running the same cell);
`--shard I/N` runs every N-th cell from the I-th (0-based), so N machines (or a job array) share a grid.
`--queue FILE` runs the cells a file lists, in its order: the committed `benchmarks/metaworld_queue.txt` is the
grid's plan, so that what runs next survives the machine. Each worker reads the file again before it takes a cell,
so the plan can be edited while the grid runs; a line's fourth word is the cell's own budget, a number or `budget`
(the task's, from its calibration: the cell waits until that has landed). `touch ROOT/STOP` lets the running cells
finish and starts no new one (remove it before the next launch).

A method may carry variants after '+' signs: `rank2reward+frames` is rank2reward with a discriminator that has a
CNN of its own on the frames (`--disc-input frames`) instead of an MLP on the ranker's cached conv features;
`rank2reward+fixed+alpha0.1` starts every episode, recorded or in RL, from one task variation (one goal and
object position; its own videos and ranker) and weights D by 0.1; `+topview` records with the topview camera;
`+noise` records the expert with action noise (std 0.5), so that one-variation videos are not one episode repeated;
`+fingertips` records reach's expert aiming its fingertips at the goal (Meta-World's aims its wrist, and its
fingertips stop 4.5 cm from the goal, where success needs < 5);
`+horizon` gives D expert videos recorded to the RL episodes' 150 steps (the ranker's end 10 steps after success);
`+jitter` films each expert episode from a random viewpoint around corner2 (`record-demos --camera-jitter`), and
`+corner4` and `+corner3` render the reward in RL from corner4 or corner3, cameras the videos were not filmed
from (offline, a jitter+nowd+long ranker scores corner4's held-out videos at VOC 0.91, corner3's at 0.57);
`+goal` fits a goal-conditioned ranker and gives each episode its goal image, with a D of its own CNN on frame
and goal (`+goal+trunk`: D on the ranker's trunk features of both).

    python benchmarks/metaworld_grid.py --calibrate --steps 60000          # env oracle on reach-v3, 3 seeds
    python benchmarks/metaworld_grid.py --steps 30000 --workers 2            # runs the cells, prints their table
    python benchmarks/metaworld_grid.py --steps 30000 --report             # table, figures, json from the kept cells
    python benchmarks/metaworld_grid.py --steps 65000 --extend-from 30000  # the same cells, on to 65000 steps
    python benchmarks/metaworld_grid.py --steps 65000 --snapshot           # evaluations so far of unfinished cells
    python benchmarks/metaworld_grid.py --steps 65000 --queue benchmarks/metaworld_queue.txt --workers 2

The rewards read 84x84 corner2 camera frames through a ranker fitted on 40 recorded scripted-expert episodes
(32 train, 8 test; 2000 steps; recorded and fitted by the printed commands if missing); the policy acts from
Meta-World's 39-d state with the goal visible.

This script is the grid's command line; its parts are in benchmarks/grid/: `variants` (what a method's name
means), `cells` (one cell's run, its locks and kept files), `plan` (the queue file and its workers), `budgets`
(each task's budget from its calibration), `report` and `calibration` (the 65k grid's table and budget).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path

from grid.calibration import calibration
from grid.cells import ensure_expert_videos, ensure_ranker, pending, prune_finished, run_cell, snapshot
from grid.plan import Cell, QueuedCell, cell_args, read_queue, resolve_budget, run_queue
from grid.report import report
from grid.variants import split_method

TASKS = ["reach-v3", "button-press-v3", "drawer-open-v3", "push-v3"]
METHODS = ["rank2reward", "gail", "ranking_only", "env"]
HOME = Path.home() / "sb3-r2r-runs"


def parse_shard(text: str) -> tuple[int, int]:
    index, _, count = text.partition("/")
    try:
        shard = int(index), int(count)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard takes I/N, e.g. 0/4, not {text!r}") from None
    if not 0 <= shard[0] < shard[1]:
        raise argparse.ArgumentTypeError(f"--shard {text}: need 0 <= I < N")
    return shard


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--tasks", nargs="+", default=TASKS)
    parser.add_argument("--methods", nargs="+", default=METHODS, help="methods, e.g. rank2reward+frames for a variant")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=30_000, help="environment steps per run")
    parser.add_argument("--extend-from", type=int, metavar="STEPS",
                        help="start each cell not yet begun as a copy of its run of this smaller budget (in --root), "
                        "resumed from that run's last checkpoint: a longer budget without rerunning the first steps")
    parser.add_argument("--queue", type=Path, metavar="FILE",
                        help="run the cells listed in FILE, in its order (one 'TASK METHOD SEED' per line, "
                        "# comments), instead of every --tasks x --methods x --seeds cell")
    parser.add_argument("--eval-freq", type=int, default=5000)
    parser.add_argument("--workers", type=int, default=1, help="cells run at once (one core each)")
    parser.add_argument("--shard", type=parse_shard, default=(0, 1), help="I/N: run every N-th cell from the I-th")
    parser.add_argument("--calibrate", action="store_true", help="run (or report) the budget's calibration")
    parser.add_argument("--report", action="store_true", help="only write the table and figures")
    parser.add_argument("--at", type=int, help="report the evaluation at this many steps (default: --steps)")
    parser.add_argument("--prepare", action="store_true", help="only record the videos and fit the rankers")
    parser.add_argument("--pending", action="store_true",
                        help="only list the cells not finished, in order: running, stopped (steps done) or not started")
    parser.add_argument("--snapshot", action="store_true",
                        help="only copy the evaluations so far of the cells not finished into RESULTS/in_progress/")
    parser.add_argument("--prune", action="store_true",
                        help="only remove the checkpoints of finished runs in --root whose files --results keeps")
    parser.add_argument("--root", type=Path, default=HOME, help="run folders, videos, rankers (outside the repo)")
    parser.add_argument("--results", type=Path, default=Path("benchmarks/results/metaworld"),
                        help="where finished cells' small files are kept (committed)")
    args = parser.parse_args()
    args.root, args.results = args.root.resolve(), args.results.resolve()  # the subprocesses run elsewhere
    if args.prune:
        freed = prune_finished(args.root, args.results)
        print(f"{freed / 1e9:.2f} GB freed")
        raise SystemExit(0)
    own_budgets = False
    cells: list[Cell]
    waiting: list[QueuedCell] = []  # cells at a task's budget that is not known yet
    if args.queue:
        queued = read_queue(args.queue)
        resolved = [(q, resolve_budget(q, args.results)) for q in queued]
        cells = [c for _, c in resolved if c is not None]
        waiting = [q for q, c in resolved if c is None]
        # the table printed at the end covers the queue's tasks, methods and seeds
        args.tasks, args.methods, args.seeds = ([*dict.fromkeys(c[i] for c in queued)] for i in range(3))
        own_budgets = any(len(c) == 4 for c in queued)  # then each budget's report is made apart
    else:  # task-major: each task's methods and seeds complete before the next task starts
        cells = [(t, m, s) for t in args.tasks for s in args.seeds for m in args.methods]
    if args.prepare or not (args.queue or args.report or args.snapshot or args.pending or args.calibrate):
        # videos and rankers before the workers start (a queue's cells make theirs as they come, under a lock)
        learned = sorted({(cell[0], *split_method(cell[1])[2:]) for cell in cells
                          if split_method(cell[1])[0] != "env"})
        for task, recording, expert, ranker_variants in learned:
            ensure_ranker(task, args, recording, ranker_variants)
            if expert:
                ensure_expert_videos(task, args, recording, expert)
    if args.prepare:
        raise SystemExit(0)
    if args.calibrate:
        calibration(args)
        raise SystemExit(0)
    if args.pending:
        left = []
        for cell in cells:
            task, method, seed, its = cell_args(cell, args)
            if (found := pending(task, method, seed, its)) is not None:
                left.append((found[0], its.steps - found[1]))
        print("\n".join([line for line, _ in left]))
        print("\n".join(f"{q[0]} {q[1]} {q[2]}: waiting for {q[0]}'s budget (its calibration)" for q in waiting))
        print(f"{len(left)} cells left, {sum(steps for _, steps in left)} steps"
              + (f", and {len(waiting)} waiting for their task's budget" if waiting else ""))
        raise SystemExit(0)
    if args.snapshot:
        for cell in cells:
            snapshot(*cell_args(cell, args))
        raise SystemExit(0)
    if not args.report:
        index, count = args.shard
        # a queue's workers each take its next cell in turn; otherwise the shard's cells are handed out up front
        # (one set of tried cells, shared by the queue's workers)
        jobs: list[Callable[[], None]] = (
            [partial(run_queue, args.queue, set(), args)] * args.workers if args.queue
            else [partial(run_cell, *cell_args(cell, args)) for cell in cells[index::count]])
        with ThreadPoolExecutor(args.workers) as pool:
            for future in [pool.submit(job) for job in jobs]:
                future.result()
    if not own_budgets:
        report(args, write=args.report)
