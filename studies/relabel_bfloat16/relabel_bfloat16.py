"""
Would bfloat16 make the relabel cheap enough? D's head on cached trunk features (3136-d float16, a 256x256 MLP),
scored as the relabel scores them (chunks of about 2M values), in float32 and under CPU autocast to bfloat16,
one thread. Also: how far bfloat16 logits are from float32 ones, and whether a state's logit depends on the
batch it is scored in (2000 states, scored alone, 7 at a time and 668 at a time). A reward must be a function
of the state alone, or stored rewards stop being the current reward. Random weights and features: the speeds
and the rounding are those of the shapes.

    python studies/relabel_bfloat16/relabel_bfloat16.py   # writes studies/relabel_bfloat16/relabel_bfloat16.json
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from sb3_rank2reward import Discriminator
from sb3_rank2reward.networks import NetworkConfig
from sb3_rank2reward.reward_model import VALUES_PER_CHUNK
from sb3_rank2reward.spaces import InputSpec

FEATURES = 3136  # the ranker trunk's conv map at 84x84: 64 x 7 x 7


def scorer(disc: Discriminator, bfloat16: bool) -> Callable[[torch.Tensor], torch.Tensor]:
    """Score in chunks as RewardModel.score does, optionally under bfloat16 autocast."""
    chunk = VALUES_PER_CHUNK // FEATURES

    @torch.inference_mode()
    def score(x: torch.Tensor) -> torch.Tensor:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bfloat16):
            return torch.cat([disc(x[i : i + chunk]).float() for i in range(0, len(x), chunk)])

    return score


def seconds_per_million(score: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        score(x)
        best = min(best, time.perf_counter() - start)
    return float(best * 1e6 / len(x))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--states", type=int, default=65536)
    parser.add_argument("--out", type=Path, default=Path("studies/relabel_bfloat16/relabel_bfloat16.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    disc = Discriminator(NetworkConfig(InputSpec((FEATURES,), "vector"), hidden_sizes=(256, 256))).eval()
    x = torch.from_numpy((np.random.default_rng(0).normal(size=(args.states, FEATURES)) * 3).astype(np.float16))
    fp32, bf16 = scorer(disc, False), scorer(disc, True)
    exact, low = fp32(x[:2000]), bf16(x[:2000])
    one_by_one = torch.cat([bf16(x[i : i + 1]) for i in range(2000)])
    by_seven = torch.cat([bf16(x[i : i + 7]) for i in range(0, 2000, 7)])[:2000]
    result = {
        "states": args.states, "features": FEATURES, "threads": 1,
        "cpu_amx": torch.cpu._is_amx_tile_supported(), "cpu_avx512_bf16": torch.cpu._is_avx512_bf16_supported(),
        "float32_seconds_per_1M": seconds_per_million(fp32, x),
        "bfloat16_seconds_per_1M": seconds_per_million(bf16, x),
        "mean_abs_logit_float32": float(exact.abs().mean()),
        "max_abs_difference_bfloat16_vs_float32": float((low - exact).abs().max()),
        "max_abs_difference_bfloat16_alone_vs_in_a_batch": float((one_by_one - low).abs().max()),
        "states_whose_bfloat16_logit_depends_on_the_batch": int(((one_by_one != low) | (by_seven != low)).sum()),
        "max_abs_difference_float32_alone_vs_in_a_batch": float(
            (torch.cat([fp32(x[i : i + 1]) for i in range(2000)]) - exact).abs().max()),
    }
    result["speedup"] = result["float32_seconds_per_1M"] / result["bfloat16_seconds_per_1M"]
    print(json.dumps(result, indent=1))
    args.out.write_text(json.dumps(result, indent=1) + "\n")
