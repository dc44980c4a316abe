#!/bin/bash
# SLURM array job: one task per shard. Submit with farm/slurm/submit.sh (adds the dependent merge job).
#SBATCH --job-name=strawberry-synth
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=24:00:00
#SBATCH --output=logs/%x-%A_%a.out
set -euo pipefail
: "${CONFIG:?set CONFIG=path/to/config.yaml}" "${OUT:?set OUT=output folder}" "${SCENES:?set SCENES=N}"
PY=${PY:-python}
DEVICE=${DEVICE:-auto}  # render.device: auto | cpu | cuda | optix | hip | oneapi | metal
# each task renders its shard; re-running a task (requeue after preemption) resumes where it stopped
"$PY" -m generator generate --config "$CONFIG" --out "$OUT/shards/$SLURM_ARRAY_TASK_ID" \
  --scenes "0:$SCENES" --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT" --threads "$SLURM_CPUS_PER_TASK" \
  --set "render.device=$DEVICE" --quiet
