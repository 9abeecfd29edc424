#!/bin/bash
# Copy a finished study's outputs into the repository:
#   docs/results/tuning/<study>/{trials.csv,study.md,importances.csv,command.txt}
#   src/flfalcon/experiments/presets/tuned/<env>/<system>.toml  (the study's best.toml)
# Usage: ship.sh STUDY_DIR ENV_FOLDER SYSTEM   (run from the repository root)
set -e
study=$1; env=$2; system=$3
name=$(basename "$study")
mkdir -p "docs/results/tuning/$name" "src/flfalcon/experiments/presets/tuned/$env"
for f in trials.csv study.md importances.csv; do
  [ -f "$study/$f" ] && cp "$study/$f" "docs/results/tuning/$name/"
done
cp "$study/best.toml" "src/flfalcon/experiments/presets/tuned/$env/$system.toml"
