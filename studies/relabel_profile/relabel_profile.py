"""
Where a relabel's time goes on this CPU: D's head on cached trunk features (3136-d float16, 256 x 256 MLP), one
thread, split into the float16 -> float32 conversion, the first layer (3136 x 256, most of the FLOPs) and the
rest, in seconds per 1M states; and the GFLOPS torch reaches on the first layer. Random weights and features:
the cost is that of the shapes. Says whether a relabel is bound by compute (the first layer) or by memory.

    python studies/relabel_profile/relabel_profile.py   # writes studies/relabel_profile/relabel_profile.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

FEATURES, HIDDEN = 3136, 256  # the ranker trunk's conv map at 84x84 (64 x 7 x 7); D's hidden layers


def timed(fn: Callable[[], object], repeats: int) -> float:
    """Mean seconds of one call (as benchmarks/step_cost.py times)."""
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats

def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines() if Path("/proc/cpuinfo").exists() else []:
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--states", type=int, default=65_536, help="states per timed batch")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("studies/relabel_profile/relabel_profile.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    features = rng.standard_normal((args.states, FEATURES)).astype(np.float16)
    w1, w2, w3 = torch.randn(FEATURES, HIDDEN), torch.randn(HIDDEN, HIDDEN), torch.randn(HIDDEN, 1)
    x = torch.from_numpy(features).float()
    hidden = torch.relu(x @ w1)
    per_million = 1e6 / args.states
    with torch.inference_mode():
        convert = timed(lambda: torch.from_numpy(features).float(), args.repeats)
        first = timed(lambda: x @ w1, args.repeats)
        rest = timed(lambda: torch.relu(hidden @ w2) @ w3, args.repeats)
    result = {"cpu": cpu_name(), "torch": torch.__version__, "torch_threads": 1, "states_timed": args.states,
              "seconds_per_million": {"convert_float16_to_float32": convert * per_million,
                                      "first_layer": first * per_million, "rest_of_head": rest * per_million},
              "first_layer_gflops": 2 * args.states * FEATURES * HIDDEN / first / 1e9}
    result["seconds_per_million"]["total"] = sum(result["seconds_per_million"].values())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
