#!/bin/bash
# Copy a finished study's outputs into the repository:
#   docs/results/tuning/<study>/{trials.csv,study.md,importances.csv,command.txt}
#   src/flfalcon/experiments/presets/tuned/<env>/<system>.toml  (the study's best.toml), or
#   <env>/<system>@<variant>.toml for a study on other env kwargs than the id's defaults
#   (FrozenLake's 8x8 map)
# Usage: ship.sh STUDY_DIR ENV_FOLDER SYSTEM [VARIANT]   (run from the repository root)
set -e
study=$1; env=$2; system=$3; file=$system${4:+@$4}
name=$(basename "$study")
mkdir -p "docs/results/tuning/$name" "src/flfalcon/experiments/presets/tuned/$env"
for f in trials.csv study.md importances.csv; do
  [ -f "$study/$f" ] && cp "$study/$f" "docs/results/tuning/$name/"
done
cp "$study/best.toml" "src/flfalcon/experiments/presets/tuned/$env/$file.toml"
