"""
What keeping every reward fresh costs per env step when each slot is scored once per update of D
(`ScoredReplayBuffer` now) against scoring every slot each batch draws (before): a full buffer of synthetic trunk
features (3136-d float16, the ranker's 64 x 7 x 7 conv map at 84x84), D heads of 256 x 256 (train's default)
and 32 x 256, SAC's batch of 256 drawn uniformly once per env step, over one interval between updates of D
(k = 2000 env steps). One torch thread.

    python studies/scored_once/scored_once.py   # writes studies/scored_once/result.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from sb3_rank2reward import Discriminator, ScoredReplayBuffer
from sb3_rank2reward.networks import NetworkConfig
from sb3_rank2reward.spaces import InputSpec

FEATURES, BATCH, INTERVAL = 3136, 256, 2000


def interval_ms(buffer: ScoredReplayBuffer, features: np.ndarray, disc: Discriminator, once: bool,
                rng: np.random.Generator) -> dict[str, float]:
    """Mean milliseconds of one batch's scoring over an interval of D, and the share of drawn rows scored."""

    def score(slots: np.ndarray) -> np.ndarray:  # as score_slots: the stored inputs of the slots through D
        scored["rows"] += len(slots)
        return disc.score(features[slots], check=False).numpy().reshape(len(slots), 1)

    scored = {"rows": 0}
    buffer.score_slots = score
    n = buffer.buffer_size
    draws = [rng.integers(0, n, size=BATCH) for _ in range(INTERVAL)]
    start = time.perf_counter()
    for batch in draws:
        if not once:  # before: every drawn slot scored, as if each batch had a scorer of its own
            buffer.score_slots = score
        buffer._get_samples(batch)
    seconds = time.perf_counter() - start
    return {"ms_per_env_step": 1000 * seconds / INTERVAL, "rows_scored_per_draw": scored["rows"] / (INTERVAL * BATCH)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--sizes", type=int, nargs="+", default=[300_000, 1_000_000])
    parser.add_argument("--out", type=Path, default=Path("studies/scored_once/result.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    spec = InputSpec((FEATURES,), "vector")
    box = gym.spaces.Box(-1, 1, (1,))
    result: dict = {"batch": BATCH, "interval_env_steps": INTERVAL, "torch_threads": 1,
                    "load_average_before": os.getloadavg(), "sizes": {}}
    for n in args.sizes:
        features = np.empty((n, FEATURES), np.float16)
        for i in range(0, n, 50_000):
            features[i : i + 50_000] = rng.standard_normal((min(50_000, n - i), FEATURES), dtype=np.float32)
        buffer = ScoredReplayBuffer(n, box, box)
        buffer.pos, buffer.full = 0, True
        rows = {}
        for head in ((256, 256), (32, 256)):
            disc = Discriminator(NetworkConfig(spec, hidden_sizes=head))
            name = " x ".join(map(str, head))
            rows[name] = {"before (every drawn slot)": interval_ms(buffer, features, disc, False, rng),
                          "once per update of D": interval_ms(buffer, features, disc, True, rng)}
            print(n, name, rows[name], flush=True)
        result["sizes"][str(n)] = rows
        del features, buffer
    result["load_average_after"] = os.getloadavg()
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
