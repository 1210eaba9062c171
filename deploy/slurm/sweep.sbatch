#!/usr/bin/env bash
# One shard of a sweep, as one task of a Slurm job array: shard K of N with K the
# array task id, so submit it with --array=0-(N-1) (`submit` does, with the merge job).
#
# Environment (sbatch --export): SPEC (the sweep spec), OUT (the shared output
# directory), SHARDS (N), GATEWAY (the gateway binary; default: gateway on PATH).
#SBATCH --job-name=gateway-sweep
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${SPEC:?SPEC: the sweep spec}" "${OUT:?OUT: the output directory}"
shards=${SHARDS:-${SLURM_ARRAY_TASK_COUNT:?SHARDS: the number of shards}}
exec "${GATEWAY:-gateway}" sweep "$SPEC" --out "$OUT" \
  --shard "${SLURM_ARRAY_TASK_ID:?not a job array task}/$shards" --jobs "${SLURM_CPUS_PER_TASK:-1}"
