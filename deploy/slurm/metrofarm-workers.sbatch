#!/bin/bash
# Workers as Slurm job steps, one per node, pointed at a running coordinator:
#   sbatch --nodes=8 deploy/slurm/metrofarm-workers.sbatch coordinator.example:7878 [TOKEN_FILE]
# Each step uses every CPU Slurm gives it on its node. scancel, and the time
# limit 30 s ahead (--signal), send SIGTERM to the steps: each worker sends
# its last deltas, hands its leases back (no lease waits for its timeout)
# and exits 0; KillWait (default 30 s) is far more than the 5 s it needs.
# The worker is $METROFARM_WORKER, else metrofarm-worker on PATH (the
# package puts it in /usr/bin); sbatch exports the submitting environment.
# Each step caches scene files in a folder of its own under $TMPDIR and
# removes it when the worker ends.
#SBATCH --job-name=metrofarm-workers
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --time=04:00:00
#SBATCH --signal=TERM@30
set -euo pipefail
coordinator="${1:?usage: sbatch metrofarm-workers.sbatch HOST:PORT [TOKEN_FILE]}"
token="${2:-$HOME/.config/metrofarm/worker.token}"
worker="${METROFARM_WORKER:-metrofarm-worker}"
if ! worker="$(command -v "$worker")"; then
  echo "metrofarm-workers: ${METROFARM_WORKER:-metrofarm-worker} not found; install the" \
    "package or set METROFARM_WORKER" >&2
  exit 1
fi
if [ ! -r "$token" ]; then
  echo "metrofarm-workers: cannot read the worker token $token" >&2
  exit 1
fi
# The steps may start in another folder on other nodes: absolute paths.
token="$(cd "$(dirname "$token")" && pwd)/$(basename "$token")"

# In each step, bash stays the parent so that it can remove the cache once
# the worker has ended. Slurm signals every process of the step; the TERM
# trap makes bash wait for the worker (bash runs a trap only after its
# foreground command ends) instead of dying first, and the worker starts
# with SIGTERM's default action, as a trap is not inherited.
srun --kill-on-bad-exit=0 bash -c '
  cache="$(mktemp -d "${TMPDIR:-/tmp}/metrofarm-cache-$SLURM_JOB_ID-XXXXXX")"
  trap ":" TERM INT
  status=0
  "$2" --coordinator "$0" --token-file "$1" --threads "${SLURM_CPUS_ON_NODE:-0}" \
    --name "$(hostname)-$SLURM_JOB_ID-$SLURM_PROCID" --cache-dir "$cache" || status=$?
  rm -rf "$cache"
  echo "metrofarm-workers: the worker on $(hostname) exited with status $status" >&2
  exit "$status"' "$coordinator" "$token" "$worker"
