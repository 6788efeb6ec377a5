#!/bin/bash
# A harness suite as a Slurm job array: one task per shard; the first task
# of the array also merges all shards into the suite's reports.
#
#   sbatch deploy/slurm/run-suite.sbatch                # suites/waymax.yaml, 8 shards
#   sbatch --array=0-15 deploy/slurm/run-suite.sbatch suites/waymax.yaml
#   (reports: results/<array job id>/merged; gates.xml is JUnit)
#
# Conventions used: sbatch --array sets SLURM_ARRAY_JOB_ID, SLURM_ARRAY_TASK_ID,
# SLURM_ARRAY_TASK_COUNT, SLURM_ARRAY_TASK_MIN and SLURM_ARRAY_TASK_MAX in each
# task; harness takes its shard from TASK_ID - TASK_MIN of TASK_COUNT, so the
# array must be contiguous (0-7 or 1-8, not 1,3,5). A failed task reruns
# alone: sbatch --array=<id> with the same script and SUITE.
# %A is the array job id and %a the task id in file names.
#SBATCH --job-name=harness-suite
#SBATCH --array=0-7
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=06:00:00
#SBATCH --output=logs/%x-%A_%a.out
set -euo pipefail
SUITE="${1:-suites/waymax.yaml}"
RESULTS="results/${SLURM_ARRAY_JOB_ID}"
harness run "$SUITE" --quiet --threads "${SLURM_CPUS_PER_TASK:-2}" --out "$RESULTS/shard-${SLURM_ARRAY_TASK_ID}"
if [ "$SLURM_ARRAY_TASK_ID" = "$SLURM_ARRAY_TASK_MIN" ]; then
  shards=()
  for ((k = SLURM_ARRAY_TASK_MIN; k <= SLURM_ARRAY_TASK_MAX; k++)); do shards+=("$RESULTS/shard-$k"); done
  # Waits for the other tasks' manifests; gates decide the exit code.
  harness merge "$RESULTS/merged" "${shards[@]}" --wait 21600
fi
