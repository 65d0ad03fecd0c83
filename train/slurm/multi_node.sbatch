#!/bin/bash
# Several nodes: torchrun on every node (one task per node), the ranks meeting through the c10d rendezvous on the
# job's first node. The same entry points and options as one_node.sbatch:
#
#   sbatch --nodes 4 train/slurm/multi_node.sbatch train/student.py --teacher runs/t --preset gpu-1k --out runs/s
#
# WORLD_SIZE = nodes x GPUs per node; --num-envs is per rank. Rank 0 (on the first node) writes the run folder, which
# must be on a file system every node reads (the student's teachers and --reference retarget's reference/ are read by
# every rank). An error on one rank stops every rank, on every node.
#SBATCH --job-name=dreamwarp
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=8
#SBATCH --cpus-per-task=64
#SBATCH --time=24:00:00
#SBATCH --output=%x-%j.out

set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
[ -f .venv/bin/activate ] && source .venv/bin/activate
ENTRY=${1:?usage: sbatch multi_node.sbatch train/<teacher|world_model|student>.py [options]}
shift
GPUS=${SLURM_GPUS_ON_NODE:-8}
HEAD=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
PORT=${DREAMWARP_RDZV_PORT:-29500}
export OMP_NUM_THREADS=$(( ${SLURM_CPUS_PER_TASK:-$GPUS} / GPUS ))
export TORCH_NCCL_ASYNC_ERROR_HANDLING=1

srun torchrun --nnodes "$SLURM_NNODES" --nproc-per-node "$GPUS" \
    --rdzv-backend c10d --rdzv-endpoint "$HEAD:$PORT" --rdzv-id "$SLURM_JOB_ID" \
    "$ENTRY" --device cuda "$@"
