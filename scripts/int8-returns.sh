#!/usr/bin/env bash
# The int8 actor's return beside the float actor's, per shipped size and task.
#   bash scripts/int8-returns.sh [OUT_DIR]          (default: target/int8-returns)
# For each shipped hidden size it trains one pendulum run (seed 0; the paper preset for
# 400-300, the Lillicrap preset for the microcontroller sizes, 300,000 steps at most,
# stopping at the solve), and one double-pendulum run at 64-64 (seed 0, the README's
# command: actor lr 1e-5, 300,000 steps, evaluated every 5,000); β is annealed over the
# 300,000 steps in every run, as when the README's figures were made. It exports each run's
# best.perch as int8 (`perch export --quantize int8`, the default calibration),
# evaluates both with `perch eval --episodes 100` (the same 100 episodes: seed 0) and
# prints one Markdown row per run. Runs of OUT_DIR that have finished are reused, so a
# second call only re-evaluates.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${1:-$root/target/int8-returns}
perch=${PERCH:-$root/target/release/perch}
mkdir -p "$out"
echo "| task | hidden | training steps of best.perch | f32: mean (std, min) | int8: mean (std, min) | int8 − f32 |"
echo "| --- | --- | --- | --- | --- | --- |"
runs=(
  "inverted-pendulum 400,300 --preset paper"
  "inverted-pendulum 256,256 --preset lillicrap"
  "inverted-pendulum 64,64 --preset lillicrap"
  "inverted-pendulum 32,32 --preset lillicrap"
  "inverted-pendulum 16,16 --preset lillicrap"
  "inverted-double-pendulum 64,64 --actor-lr 1e-5 --eval-every 5000"
)
for row in "${runs[@]}"; do
  read -r task hidden flags <<< "$row"
  run="$out/h${hidden/,/-}"
  [ "$task" = inverted-pendulum ] || run="$out/$task-h${hidden/,/-}"
  if [ ! -f "$run/summary.json" ]; then
    rm -rf "$run"
    # shellcheck disable=SC2086 # $flags holds several flags
    "$perch" train --task "$task" --hidden "$hidden" $flags --seed 0 --max-steps 300000 \
      --beta-steps 300000 --out "$run" > "$run.log" 2>&1
  fi
  "$perch" export "$run/best.perch" --quantize int8 --out "$run/best-int8.perch" --force > /dev/null
  f=$("$perch" eval "$run/best.perch" --episodes 100 --json)
  q=$("$perch" eval "$run/best-int8.perch" --episodes 100 --json)
  python3 - "$task" "$hidden" "$f" "$q" <<'PY'
import json, sys
task, hidden, f, q = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), json.loads(sys.argv[4])
cell = lambda r: f"{r['mean_return']:.1f} ({r['std_return']:.1f}, {r['min_return']:.1f})"
d = q["mean_return"] - f["mean_return"]
pct = 100 * d / f["mean_return"] if f["mean_return"] else float("nan")
print(f"| {task} | {hidden.replace(',', '-')} | {f['training_steps']:,} | {cell(f)} | {cell(q)} | {d:+.1f} ({pct:+.2f} %) |")
PY
done
