#!/bin/bash
# Workers as Slurm job steps, one per node, pointed at a running coordinator:
#   sbatch --nodes=8 deploy/slurm/metrofarm-workers.sbatch coordinator.example:7878
# Each step uses every CPU Slurm gives it. scancel sends SIGTERM: the
# workers send their last deltas and hand their leases back.
#SBATCH --job-name=metrofarm-workers
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --time=04:00:00
#SBATCH --signal=TERM@30
set -euo pipefail
coordinator="${1:?usage: sbatch metrofarm-workers.sbatch HOST:PORT [TOKEN_FILE]}"
token="${2:-$HOME/.config/metrofarm/worker.token}"
srun --kill-on-bad-exit=0 bash -c \
  'exec metrofarm-worker --coordinator "$0" --token-file "$1" \
     --threads "${SLURM_CPUS_ON_NODE:-0}" --name "$(hostname)-$SLURM_PROCID" \
     --cache-dir "${TMPDIR:-/tmp}/metrofarm-cache-$SLURM_JOB_ID"' \
  "$coordinator" "$token"
