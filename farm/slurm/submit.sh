#!/bin/bash
# Usage: CONFIG=configs/paper.yaml OUT=/scratch/strawberries SCENES=2000 SHARDS=100 farm/slurm/submit.sh
# GPU nodes: GPUS=1 [DEVICE=optix] ... farm/slurm/submit.sh   (adds --gres=gpu:GPUS to the render array)
set -euo pipefail
: "${CONFIG:?}" "${OUT:?}" "${SCENES:?}" "${SHARDS:?}"
mkdir -p logs
export CONFIG OUT SCENES PY=${PY:-python} DEVICE=${DEVICE:-auto}
gres=()
if [ "${GPUS:-0}" -gt 0 ]; then gres=(--gres="gpu:$GPUS"); fi
jid=$(sbatch --parsable --array=0-$((SHARDS - 1)) "${gres[@]}" --export=ALL "$(dirname "$0")/generate.sbatch")
sbatch --dependency=afterok:"$jid" --export=ALL "$(dirname "$0")/merge.sbatch"
echo "submitted render array $jid and its merge job"
