#!/usr/bin/env bash
# The merge job: joins the shards' result files into OUT/results.csv and writes the
# report. Submitted with --dependency=afterok:<array job>, so it runs only when every
# shard succeeded (`submit` does this).
#
# Environment: OUT, GATEWAY (default: gateway on PATH).
#SBATCH --job-name=gateway-sweep-merge
#SBATCH --cpus-per-task=1
set -euo pipefail
exec "${GATEWAY:-gateway}" sweep merge "${OUT:?OUT: the output directory}"
