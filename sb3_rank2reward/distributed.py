"""
Data-parallel training with PyTorch's own launcher: ``torchrun`` sets the environment, this module joins it.

Gloo on CPU, NCCL on GPU; every collective has a timeout, so a rank that dies makes the others stop with a
message instead of waiting for ever.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, TypeVar

import numpy as np
import torch
import torch.distributed as dist

DEFAULT_TIMEOUT_S = 300.0


class DistributedError(RuntimeError):
    """A rank lost contact with the others (one died, or a collective timed out); names the rank and step."""


@dataclass(frozen=True)
class DistInfo:
    """
    This process's place in a data-parallel run.

    :param rank: global rank, 0 to ``world_size - 1``
    :param world_size: number of processes
    :param local_rank: rank on this node (picks the GPU)
    :param backend: ``"gloo"``, ``"nccl"`` or ``None`` when running alone
    :param device: where training runs
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str | None = None
    device: str = "cpu"

    @property
    def is_main(self) -> bool:
        """Rank 0: the one that writes checkpoints and the ranker."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        """More than one process."""
        return self.world_size > 1


def launched_by_torchrun() -> bool:
    """Whether ``torchrun`` (or another launcher setting ``WORLD_SIZE``) started this process."""
    return "WORLD_SIZE" in os.environ and "RANK" in os.environ


def init_distributed(timeout_s: float = DEFAULT_TIMEOUT_S, device: str | None = None) -> DistInfo:
    """
    Join the process group ``torchrun`` describes in the environment, or run alone if there is none.

    :param timeout_s: seconds any collective may wait for the other ranks before failing
    :param device: ``"cpu"`` or ``"cuda"``; default: CUDA when available (each rank takes GPU ``LOCAL_RANK``)
    :return: this process's rank, world size and device
    """
    if timeout_s <= 0:
        raise ValueError(f"the collective timeout must be positive, got {timeout_s} s")
    use_cuda = torch.cuda.is_available() if device is None else device == "cuda"
    if use_cuda and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for, but torch sees no GPU")
    local_rank = int(os.environ.get("LOCAL_RANK", 0))
    device_name = f"cuda:{local_rank}" if use_cuda else "cpu"
    if not launched_by_torchrun() or int(os.environ["WORLD_SIZE"]) == 1:
        return DistInfo(device=device_name)
    backend = "nccl" if use_cuda else "gloo"
    if use_cuda:
        torch.cuda.set_device(local_rank)
    if not dist.is_initialized():
        dist.init_process_group(backend, timeout=timedelta(seconds=timeout_s))
    return DistInfo(rank=dist.get_rank(), world_size=dist.get_world_size(), local_rank=local_rank, backend=backend,
                    device=device_name)


def shutdown(info: DistInfo) -> None:
    """Leave the process group (if this process joined one)."""
    if info.distributed and dist.is_initialized():
        dist.destroy_process_group()


def broadcast_object(obj: Any, info: DistInfo, what: str = "data") -> Any:
    """
    Rank 0's ``obj`` on every rank.

    :param obj: any picklable object (only rank 0's is used)
    :param info: this process's place
    :param what: named in the error if another rank is gone
    """
    if not info.distributed:
        return obj
    box = [obj if info.is_main else None]
    guarded(lambda: dist.broadcast_object_list(box, src=0), info, what)
    return box[0]


def barrier(info: DistInfo, what: str = "the end of training") -> None:
    """Wait until every rank gets here (bounded by the process group's timeout)."""
    if info.distributed:
        guarded(lambda: dist.monitored_barrier() if info.backend == "gloo" else dist.barrier(), info, what)


_T = TypeVar("_T")


def guarded(action: Callable[[], _T], info: DistInfo, what: str) -> _T:
    """
    Run a function that takes part in collectives; turn a lost peer or a timeout into :class:`DistributedError`.

    :param action: the function, without arguments
    :param info: this process's place
    :param what: where the run was, for the message (e.g. ``"step 120"``)
    """
    try:
        return action()
    except (RuntimeError, dist.DistBackendError) as error:
        if not info.distributed:
            raise
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise DistributedError(f"rank {info.rank} of {info.world_size} stopped at {what}: another rank stopped or "
                               f"cannot be reached ({first_line[:300]}); see that rank's output") from error


def step_seed(seed: int, info: DistInfo, step: int) -> int:
    """A seed for one rank's random draws at one step, independent of where training was resumed."""
    return int(np.random.SeedSequence([seed, info.world_size, info.rank, step]).generate_state(1)[0])


def log_main(info: DistInfo, message: str) -> None:
    """Print a line to stderr on rank 0 only."""
    if info.is_main:
        print(message, file=sys.stderr, flush=True)
