#!/bin/bash
#SBATCH --job-name=strawberry-synth-merge
#SBATCH --cpus-per-task=2
#SBATCH --mem=8G
#SBATCH --time=4:00:00
#SBATCH --output=logs/%x-%j.out
set -euo pipefail
: "${OUT:?set OUT=output folder}"
PY=${PY:-python}
"$PY" -m generator merge "$OUT/dataset" "$OUT"/shards/*
