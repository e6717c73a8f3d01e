"""Process bodies for the data-parallel tests, in a module of their own so that spawned processes import little."""

import os
from pathlib import Path

import numpy as np
import torch

from sb3_rank2reward.distributed import DistributedError, init_distributed
from sb3_rank2reward.networks import NetworkConfig
from sb3_rank2reward.ranker import PairLoss, Ranker
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.store.fit import fit_ranker_from_store
from sb3_rank2reward.store.format import FrameStore


def _tiny_ranker() -> Ranker:
    torch.manual_seed(0)
    spec = InputSpec((16, 16, 3), "image", "hwc")
    return Ranker(NetworkConfig(spec, hidden_sizes=(8,), random_shift=0, cnn_features=16))


def _pairs(n: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(0)
    earlier = torch.from_numpy(rng.integers(0, 255, (n, 16, 16, 3), dtype=np.uint8))
    later = torch.from_numpy(rng.integers(0, 255, (n, 16, 16, 3), dtype=np.uint8))
    return earlier, later


def _ddp_step_worker(rank: int, store_file: str, out: str) -> None:
    torch.set_num_threads(1)
    # a file store, not TCP: with TCP rank 0 hosts the store, and when it exits first the other rank's
    # teardown can abort ("terminate called without an active exception", exit code -6)
    torch.distributed.init_process_group("gloo", init_method=f"file://{store_file}", rank=rank, world_size=2)
    ranker = _tiny_ranker()
    module = torch.nn.parallel.DistributedDataParallel(PairLoss(ranker, use_mixup=False))
    optimizer = torch.optim.Adam(ranker.parameters(), lr=1e-3)
    earlier, later = _pairs()
    half = slice(rank * 4, rank * 4 + 4)
    loss, _ = module(earlier[half], later[half], torch.Generator().manual_seed(0))
    loss.backward()
    optimizer.step()
    if rank == 0:
        torch.save(ranker.state_dict(), out)
    torch.distributed.barrier()  # neither rank leaves while the other is still in the step
    torch.distributed.destroy_process_group()


def _dying_rank_worker(rank: int, port: int, store: str, out: str) -> None:
    torch.set_num_threads(1)
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE="2",
                      LOCAL_RANK=str(rank))
    info = init_distributed(timeout_s=20, device="cpu")
    if rank == 1:
        os._exit(3)  # dies before training starts
    try:
        fit_ranker_from_store(FrameStore(store), [0, 1, 2, 3], n_steps=50, batch_size=8, hidden_sizes=(8,),
                              workers=0, progress_bar=False, info=info)
        Path(out).write_text("finished without noticing")
    except DistributedError as error:
        Path(out).write_text(f"DistributedError: {error}")
