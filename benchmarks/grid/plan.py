"""A queue file, the grid's plan: its cells in order, read afresh before each cell, and the workers that run it."""

from __future__ import annotations

import argparse
from pathlib import Path

from grid.budgets import BUDGET_TASKS, task_budgets
from grid.cells import finished, kept_cell, run_cell
from grid.variants import split_method, unknown_variants

Cell = tuple[str, str, int] | tuple[str, str, int, int]
"""A queued cell: ``(task, method, seed)``, or with its own budget ``(task, method, seed, steps)``."""
QueuedCell = Cell | tuple[str, str, int, str]
"""A queue file's line: a :data:`Cell`, or one whose budget is :data:`AT_BUDGET`, the task's, not yet looked up."""
AT_BUDGET = "budget"
"""A queue line's STEPS that names the task's budget: the cell waits until the task's calibration has set it."""


_NOTED_UNKNOWN: set[tuple[Path, str]] = set()  # queue lines of unknown variants a worker has noted


def read_queue(path: Path, pass_over_unknown: bool = False) -> list[QueuedCell]:
    """
    The cells a queue file lists: one ``TASK METHOD SEED [STEPS]`` per line (STEPS: the cell's own budget, default
    the grid's ``--steps``; ``budget``: the task's, once its calibration has set it); blank lines and ``#`` comments
    skipped.

    :param pass_over_unknown: keep, with a note (once per line), the cells of variants this copy does not know
        instead of stopping, for the caller to pass over: a running worker is a copy of the grid taken at its
        start, and the queue file may since have been given cells of a variant added later (a worker started
        after that runs them). They stay in the list so that every copy deals the same cells to each ``--shard``.
    """
    if not path.is_file():
        raise SystemExit(f"error: queue file {path} does not exist")
    cells: list[QueuedCell] = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        if len(words) not in (3, 4) or not words[2].isdigit() or not (len(words) == 3 or words[3].isdigit()
                                                                     or words[3] == AT_BUDGET):
            raise SystemExit(f"error: {path}:{number}: expected 'TASK METHOD SEED [STEPS or {AT_BUDGET}]', "
                             f"got {line.strip()!r}")
        if words[3:] == [AT_BUDGET] and words[0] not in BUDGET_TASKS:
            raise SystemExit(f"error: {path}:{number}: {words[0]} has no calibration to take its budget from "
                             f"(calibrated: {', '.join(BUDGET_TASKS)})")
        if pass_over_unknown and (unknown := unknown_variants(words[1])):
            if (path, line) not in _NOTED_UNKNOWN:
                _NOTED_UNKNOWN.add((path, line))
                print(f"{path}:{number}: passed over, variant {', '.join(unknown)} unknown to this worker (a "
                      "worker started later runs it)", flush=True)
        else:
            split_method(words[1])  # an unknown variant stops the queue before anything runs
        task, method, seed = words[0], words[1], int(words[2])
        if len(words) == 3:
            cells.append((task, method, seed))
        elif words[3] == AT_BUDGET:
            cells.append((task, method, seed, AT_BUDGET))
        else:
            cells.append((task, method, seed, int(words[3])))
    if not cells:
        raise SystemExit(f"error: queue file {path} lists no cells")
    return cells


def resolve_budget(cell: QueuedCell, results: Path) -> Cell | None:
    """``cell`` with the task's budget in place of :data:`AT_BUDGET`; ``None`` while that budget is not known."""
    if len(cell) == 4 and cell[3] == AT_BUDGET:
        budget = task_budgets(results)[cell[0]]["budget"]
        return None if budget is None else (cell[0], cell[1], cell[2], budget)
    return cell  # type: ignore[return-value]  # no AT_BUDGET in it


def cell_args(cell: Cell, args: argparse.Namespace) -> tuple[str, str, int, argparse.Namespace]:
    """A cell's task, method and seed, and the grid's settings with the cell's own budget where it has one."""
    task, method, seed, *steps = cell
    return task, method, seed, (argparse.Namespace(**{**vars(args), "steps": steps[0]}) if steps else args)


def next_queued(path: Path, tried: set, args: argparse.Namespace) -> Cell | None:
    """
    The first cell of the queue file, read afresh, that is neither finished nor in ``tried`` and whose budget is
    known: the plan may be edited while the grid runs, and a cell at a task's budget waits for its calibration. A
    file made invalid meanwhile stops the worker with its ``error:`` line; a cell of a variant this worker's copy
    does not know is passed over.
    """
    index, count = args.shard
    for queued in read_queue(path, pass_over_unknown=True)[index::count]:
        if unknown_variants(queued[1]):
            continue  # a cell for a later copy of the grid (noted by read_queue)
        cell = resolve_budget(queued, args.results)
        if cell is None:
            continue
        task, method, seed, its = cell_args(cell, args)
        if cell not in tried and not finished(kept_cell(its.results, its.steps, task, method, seed), its.steps):
            return cell
    return None


STOP_FILE = "STOP"
"""While ``ROOT/STOP`` exists, queue workers take no new cell: the cells running finish, then the workers end."""


def run_queue(path: Path, tried: set, args: argparse.Namespace) -> None:
    """One worker of a queue: take the next cell until none is left (a cell another worker holds is passed over)."""
    while not (args.root / STOP_FILE).exists() and (cell := next_queued(path, tried, args)) is not None:
        tried.add(cell)  # shared by the workers of one launch: each cell is tried once, failed or not
        run_cell(*cell_args(cell, args))
    if (args.root / STOP_FILE).exists():
        print(f"{args.root / STOP_FILE} exists: no new cell taken (remove it to go on)", flush=True)
