#!/usr/bin/env bash
# Keep the records of an experiment's finished runs in the repository.
#   bash scripts/keep-runs.sh [GRID_DIR] [DEST]     (defaults: runs/paper docs/runs/paper)
# For every run folder of GRID_DIR that has summary.json, copies config.json, summary.json,
# episodes.csv and sampling.csv (and evals.csv when the run has one) to DEST/<run>/ — what
# `perch report` reads — and nothing
# else (no blobs, checkpoints or logs). So `perch report DEST` makes the results page from
# the repository, and copying DEST's folders into a new grid folder lets `perch experiment`
# skip those runs there (it skips every folder with summary.json).
# - A run is copied whole or not at all: into a temporary folder beside DEST/<run>, then
#   renamed into place.
# - A run already kept with the same files is left alone; one kept with different files
#   (the same configuration and seed made again, perhaps on another machine) is refused,
#   never overwritten: remove DEST/<run> first to replace it.
# - Unfinished runs are left out: their checkpoints are too large to keep, and they
#   resume only where they were made. A finished run that lacks a file is reported and
#   skipped; the script then exits 1 after copying the others.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
grid=${1:-$root/runs/paper}
dest=${2:-$root/docs/runs/paper}
files=(config.json summary.json episodes.csv sampling.csv)
optional=(evals.csv) # kept when the run has it (runs with --eval-every)

[ -d "$grid" ] || { echo "keep-runs: no folder $grid" >&2; exit 1; }
mkdir -p "$dest"
tmp=""
trap '[ -z "$tmp" ] || rm -rf "$tmp"' EXIT

same_as_kept() { # run folder, kept folder
  local f
  for f in "${files[@]}"; do
    cmp -s "$1/$f" "$2/$f" || return 1
  done
  for f in "${optional[@]}"; do
    if [ -f "$1/$f" ] || [ -f "$2/$f" ]; then cmp -s "$1/$f" "$2/$f" || return 1; fi
  done
}

kept=0 unchanged=0 failed=0
for run in "$grid"/*/; do
  run=${run%/}
  [ -f "$run/summary.json" ] || continue
  name=$(basename "$run")
  missing=""
  for f in "${files[@]}"; do
    [ -f "$run/$f" ] || missing="$missing $f"
  done
  if [ -n "$missing" ]; then
    echo "keep-runs: skipped $name: finished but without$missing" >&2
    failed=$((failed + 1))
    continue
  fi
  if [ -e "$dest/$name" ]; then
    if same_as_kept "$run" "$dest/$name"; then
      unchanged=$((unchanged + 1))
    else
      echo "keep-runs: refused $name: $dest/$name holds other records (remove it to replace)" >&2
      failed=$((failed + 1))
    fi
    continue
  fi
  tmp=$(mktemp -d "$dest/.keep.XXXXXX")
  for f in "${files[@]}"; do
    cp "$run/$f" "$tmp/$f"
  done
  for f in "${optional[@]}"; do
    [ ! -f "$run/$f" ] || cp "$run/$f" "$tmp/$f"
  done
  mv "$tmp" "$dest/$name"
  tmp=""
  kept=$((kept + 1))
done
echo "keep-runs: $kept runs of $grid newly kept in $dest, $unchanged already there, $failed refused or skipped" >&2
[ "$failed" -eq 0 ]
