#!/bin/bash
# Multi-node DDP training on a SLURM cluster: one torchrun launcher per node, one process
# per GPU. Submit from the repository root:
#   sbatch examples/slurm/train.sbatch                       # defaults below
#   CONFIG=configs/smollm2-135m.yaml OUT=runs/smol sbatch --nodes 4 examples/slurm/train.sbatch
# The job always passes --resume: a requeued or resubmitted job continues from the newest
# valid checkpoint in $OUT (the first run finds none and starts fresh, with a warning).
# What is and is not tested: docs/scaling.md. This script has not been run on a cluster.
#SBATCH --job-name=crossllm
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=32
#SBATCH --time=04:00:00
#SBATCH --output=%x-%j.out
#SBATCH --requeue

set -euo pipefail

CONFIG=${CONFIG:-configs/crosst5-small.yaml}
OUT=${OUT:-runs/${SLURM_JOB_NAME}}
GPUS_PER_NODE=${SLURM_GPUS_ON_NODE:-4}
# Extra overrides, e.g. EXTRA="--set train.save_every=0.1 --set model.dtype=bfloat16"
EXTRA=${EXTRA:-}

# Compute nodes are often offline: download the base LLM into the shared HF cache and the
# data set (crossllm data fetch) on a login node first; then nothing is fetched here.
export HF_HUB_OFFLINE=1
export TOKENIZERS_PARALLELISM=false
export OMP_NUM_THREADS=$(( SLURM_CPUS_PER_TASK / GPUS_PER_NODE ))
# torch makes an (empty) compile-cache folder at import; keep it inside the run folder
export TORCHINDUCTOR_CACHE_DIR="${OUT}/.torchinductor"

HEAD=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)

# train.batch_size is the global batch: it must be a multiple of nodes x GPUs per node.
srun --kill-on-bad-exit=1 torchrun \
    --nnodes "$SLURM_NNODES" \
    --nproc_per_node "$GPUS_PER_NODE" \
    --rdzv_id "$SLURM_JOB_ID" \
    --rdzv_backend c10d \
    --rdzv_endpoint "${HEAD}:29500" \
    -m crossllm train --config "$CONFIG" --out "$OUT" --resume --quiet $EXTRA
