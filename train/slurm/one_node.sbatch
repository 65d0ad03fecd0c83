#!/bin/bash
# One node, several GPUs: any dreamwarp training entry point under torchrun, one process per GPU.
#
#   sbatch train/slurm/one_node.sbatch train/student.py --teacher runs/t --preset gpu-1k --out runs/s
#   sbatch train/slurm/one_node.sbatch train/teacher.py --preset gpu-1k --object largebox --data DATA --out runs/t
#   sbatch train/slurm/one_node.sbatch train/world_model.py --rollouts roll --preset gpu --out runs/wm
#
# The first argument is the entry point, the rest its options (--device cuda: rank r uses cuda:r). --num-envs is per
# rank (world-model runs: the replay batch). Rank 0 writes the run folder; an error on one rank stops every rank.
# Continue a run that ran out of time by submitting the same command with --resume (the same number of GPUs for
# train/world_model.py). Teacher and student runs: --time-limit S (e.g. 82800 for this 24 h job) stops and saves
# before the job's own limit.
#SBATCH --job-name=dreamwarp
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=32
#SBATCH --time=24:00:00
#SBATCH --output=%x-%j.out

set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
[ -f .venv/bin/activate ] && source .venv/bin/activate
ENTRY=${1:?usage: sbatch one_node.sbatch train/<teacher|world_model|student>.py [options]}
shift
GPUS=${SLURM_GPUS_ON_NODE:-$(nvidia-smi -L | wc -l)}
export OMP_NUM_THREADS=$(( ${SLURM_CPUS_PER_TASK:-$GPUS} / GPUS ))
export TORCH_NCCL_ASYNC_ERROR_HANDLING=1  # a collective that cannot complete raises instead of hanging

srun torchrun --standalone --nproc-per-node "$GPUS" "$ENTRY" --device cuda "$@"
