#!/usr/bin/env bash
# The main runs' actors with and without the training's exploration noise.
#   bash scripts/noise-eval.sh [GRID_DIR] > noise-eval.csv     (default: runs/paper)
# For every finished run of the paper grid's main configuration under GRID_DIR (folders
# `inverted-pendulum__{rank,uniform}__main__*`, made by `perch experiment paper`), it
# evaluates the run's final actor (`policy.perch`) and the actor of its best evaluation
# (`best.perch`) on the same 100 episodes (`perch eval --episodes 100`, seed 0), each
# without noise and with the Ornstein–Uhlenbeck noise its training episodes acted with
# (`--ou-sigma 0.2`, θ 0.15, dt 1: `perch train`'s defaults), and prints one CSV row per
# run: its folder, replay and seed, its last 100-episode training average from
# summary.json, and the four mean returns. The same runs and binary give the same rows.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
grid=${1:-$root/runs/paper}
perch=${PERCH:-$root/target/release/perch}
export LD_LIBRARY_PATH="$root/target/mujoco/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
[ -d "$grid" ] || { echo "noise-eval: no folder $grid" >&2; exit 1; }
mean() { # blob, extra flags...: the mean return of perch eval's JSON
  "$perch" eval "$@" --episodes 100 --seed 0 --json |
    python3 -c 'import json, sys; print(json.load(sys.stdin)["mean_return"])'
}
echo "run,replay,seed,final_avg100,policy,policy_noise,best,best_noise"
found=0
for dir in "$grid"/inverted-pendulum__rank__main__* "$grid"/inverted-pendulum__uniform__main__*; do
  [ -f "$dir/summary.json" ] || continue
  for f in policy.perch best.perch; do
    [ -f "$dir/$f" ] || { echo "noise-eval: $dir has no $f" >&2; exit 1; }
  done
  name=$(basename "$dir")
  replay=$(cut -d_ -f3 <<< "$name")
  seed=${name##*__}
  avg=$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["final_avg100"])' "$dir/summary.json")
  echo "$name,$replay,$seed,$avg,$(mean "$dir/policy.perch"),$(mean "$dir/policy.perch" --ou-sigma 0.2),$(mean "$dir/best.perch"),$(mean "$dir/best.perch" --ou-sigma 0.2)"
  found=$((found + 1))
done
[ "$found" -gt 0 ] || { echo "noise-eval: no finished main run under $grid" >&2; exit 1; }
