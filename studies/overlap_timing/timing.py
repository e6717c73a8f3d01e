"""
Where does an overlapped camera-reward step spend its time? The overlapped run of `benchmarks/step_cost.py`
(reach-v3, rank2reward on the ranker's trunk, `--vec-env subproc --overlap`), with each step of its
`OverlapVecEnv` timed in three parts: the deferred gradient steps (run while the sub-environment steps), the wait
for the sub-environment after them, and the rest of the step (the learner's own work between two steps).

    python studies/overlap_timing/timing.py --ranker ~/sb3-r2r-runs/rankers/reach-v3-bce \
        --expert ~/sb3-r2r-runs/videos/reach-v3/train --out studies/overlap_timing/result.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("NPROC", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import step_cost  # type: ignore[import-not-found, unused-ignore]  # in benchmarks/, on the path above
import torch

from sb3_rank2reward import overlap

TIMES = {"train_ms": 0.0, "wait_ms": 0.0, "rest_ms": 0.0, "steps": 0.0}
LAST_END: list[float] = []  # when the previous step_wait returned


def timed_step_wait(self: overlap.OverlapVecEnv) -> Any:
    """The patched ``step_wait``: times the steps that run deferred gradient steps (those after the random ones)."""
    start = time.perf_counter()
    work, self.pending = self.pending, None
    if work is not None:
        work()
    trained = time.perf_counter()
    result = self.venv.step_wait()
    end = time.perf_counter()
    if work is not None and LAST_END:
        TIMES["rest_ms"] += 1000 * (start - LAST_END[-1])
        TIMES["train_ms"] += 1000 * (trained - start)
        TIMES["wait_ms"] += 1000 * (end - trained)
        TIMES["steps"] += 1
    LAST_END[:] = [end]
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    step_cost.add_run_options(parser, "a reach-v3 ranker", "its training videos")
    parser.add_argument("--algos", nargs="+", default=["sac", "sbx-sac"])
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    setattr(overlap.OverlapVecEnv, "step_wait", timed_step_wait)  # noqa: B010  (patched for this study only)
    rows = {}
    for algo in args.algos:
        TIMES.update(train_ms=0.0, wait_ms=0.0, rest_ms=0.0, steps=0.0)
        LAST_END.clear()
        result = step_cost.throughput(args, "rank2reward", "trunk", True, algo)
        steps = TIMES["steps"]
        rows[algo] = {"learning_steps_per_second": result["learning_steps_per_second"], "timed_steps": steps,
                      **{k: v / steps for k, v in TIMES.items() if k != "steps"}}
        print(algo, rows[algo], flush=True)
    args.out.write_text(json.dumps({"steps": args.steps, "learning_starts": args.learning_starts, "rows": rows},
                                   indent=2))
