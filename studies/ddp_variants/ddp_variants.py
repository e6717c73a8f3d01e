"""
DDP variants behind the scaling page's "two processes" notes: `fit_ranker_from_store` on a synthetic store, one
thread, with the DDP options taken from the environment:

  STORE      a frame store (e.g. one written by `scale.py`'s write_synthetic_store; 40k frames were used)
  BATCH      pairs per step over all ranks (96)
  BUCKET_MB  DDP's bucket_cap_mb (default: DDP's own, 25 MB, more than the 4 MB of gradients: one bucket)
  HOOK       "fp16": DDP's fp16_compress_hook
  STEPS      training steps (150)

Run it alone or under torchrun; rank 0 prints one JSON line. The runs of 2026-12-15, alternating, with every
other job paused, are in studies/ddp_variants/ddp_variants.txt.

    STORE=/tmp/store BATCH=96 HOOK=fp16 python -m torch.distributed.run --nproc-per-node 2 \
        studies/ddp_variants/ddp_variants.py
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from torch.distributed.algorithms.ddp_comm_hooks import default_hooks
from torch.nn.parallel import DistributedDataParallel

import sb3_rank2reward.store.fit as fit
from sb3_rank2reward.distributed import init_distributed
from sb3_rank2reward.store.format import FrameStore

BUCKET_MB = os.environ.get("BUCKET_MB")
HOOK = os.environ.get("HOOK")


def ddp_with_options(*args: Any, **kwargs: Any) -> DistributedDataParallel:
    """DistributedDataParallel as the fit builds it, with this run's bucket size and communication hook."""
    if BUCKET_MB:
        kwargs["bucket_cap_mb"] = float(BUCKET_MB)
    model = DistributedDataParallel(*args, **kwargs)
    if HOOK == "fp16":
        model.register_comm_hook(None, default_hooks.fp16_compress_hook)
    return model


if __name__ == "__main__":
    torch.set_num_threads(1)
    fit.DistributedDataParallel = ddp_with_options  # type: ignore[assignment,misc]  # a factory: fit only calls it
    info = init_distributed(device="cpu")
    store = FrameStore(Path(os.environ["STORE"]))
    batch = int(os.environ.get("BATCH", 96))
    _, metrics = fit.fit_ranker_from_store(store, list(range(len(store.trajectories))),
                                           n_steps=int(os.environ.get("STEPS", 150)), batch_size=batch, workers=0,
                                           progress_bar=False, info=info, eval_trajectories=2)
    if info.is_main:
        print(json.dumps({"ws": info.world_size, "batch": batch, "bucket": BUCKET_MB, "hook": HOOK,
                          "pps": metrics["pairs_per_second"], "cpu": metrics["train_cpu_seconds"],
                          "sec": metrics["train_seconds"]}), flush=True)
