#!/usr/bin/env bash
# Keep the records of an experiment's finished runs in the repository.
#   bash scripts/keep-runs.sh [GRID_DIR] [DEST]     (defaults: runs/paper docs/runs/paper)
# For every run folder of GRID_DIR that has summary.json, copies config.json, summary.json,
# episodes.csv and sampling.csv to DEST/<run>/ — what `perch report` reads — and nothing
# else (no blobs, checkpoints or logs). So `perch report DEST` remakes the results page
# from the repository, and copying DEST's folders into a new grid folder lets
# `perch experiment` skip those runs there (it skips every folder with summary.json).
# Unfinished runs are left out: their checkpoints are too large to keep and they resume
# only where they were made.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
grid=${1:-$root/runs/paper}
dest=${2:-$root/docs/runs/paper}
files=(config.json summary.json episodes.csv sampling.csv)

[ -d "$grid" ] || { echo "keep-runs: no folder $grid" >&2; exit 1; }
mkdir -p "$dest"
kept=0
for run in "$grid"/*/; do
  run=${run%/}
  [ -f "$run/summary.json" ] || continue
  name=$(basename "$run")
  for f in "${files[@]}"; do
    [ -f "$run/$f" ] || { echo "keep-runs: $run has summary.json but no $f" >&2; exit 1; }
  done
  mkdir -p "$dest/$name"
  for f in "${files[@]}"; do
    # Copy to a temporary name and rename, so an interrupted copy leaves no half file.
    cp "$run/$f" "$dest/$name/.$f.tmp"
    mv "$dest/$name/.$f.tmp" "$dest/$name/$f"
  done
  kept=$((kept + 1))
done
echo "keep-runs: $kept finished runs of $grid kept in $dest" >&2
