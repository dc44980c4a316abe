#!/bin/bash
# Usage: CONFIG=configs/paper.yaml OUT=/scratch/strawberries SCENES=2000 SHARDS=100 farm/slurm/submit.sh
set -euo pipefail
: "${CONFIG:?}" "${OUT:?}" "${SCENES:?}" "${SHARDS:?}"
mkdir -p logs
export CONFIG OUT SCENES PY=${PY:-python}
jid=$(sbatch --parsable --array=0-$((SHARDS - 1)) --export=ALL "$(dirname "$0")/generate.sbatch")
sbatch --dependency=afterok:"$jid" --export=ALL "$(dirname "$0")/merge.sbatch"
echo "submitted render array $jid and its merge job"
