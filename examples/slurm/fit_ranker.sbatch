#!/bin/bash
#SBATCH --job-name=fit-ranker
#SBATCH --nodes=4
#SBATCH --ntasks-per-node=1          # one torchrun per node; it starts the ranks
#SBATCH --gpus-per-node=8
#SBATCH --cpus-per-task=64
#SBATCH --time=12:00:00
#SBATCH --requeue                    # a preempted job restarts and resumes from the checkpoint
set -euo pipefail

STORE=/shared/store                  # from sb3-r2r index-videos, on a filesystem every node mounts
OUT=/shared/rankers/big
HEAD=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)

# export NCCL_SOCKET_IFNAME=ib0      # the interface the nodes talk over, when there are several

srun torchrun \
    --nnodes "$SLURM_JOB_NUM_NODES" --nproc-per-node 8 \
    --rdzv-backend c10d --rdzv-endpoint "$HEAD:29500" --rdzv-id "$SLURM_JOB_ID" \
    -m sb3_rank2reward.cli fit-ranker "$STORE" --out "$OUT" \
    --steps 20000 --batch-size 768 --workers 6 --threads 2 --resume
