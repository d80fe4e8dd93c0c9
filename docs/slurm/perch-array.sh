#!/usr/bin/env bash
# Slurm job array over the runs of a perch experiment: array task i trains the run of
# line i of COMMANDS, a file made by `perch experiment paper --print-commands`.
# See docs/cluster.md. Submit with (one array task per line, at most 32 at a time):
#   sbatch --array=1-$(wc -l < COMMANDS)%32 docs/slurm/perch-array.sh COMMANDS
#
# Per task: a finished run (summary.json) is left alone; an interrupted one
# (checkpoint.bin, no summary) is resumed with `perch train --resume`; otherwise the
# printed command starts it. The run's log, OUT/logs/{run}.log, is held with flock for
# as long as the trainer lives - the same lock `perch experiment` takes - so a requeued
# task, a second submission or a `perch experiment` on the same folder never trains a
# run twice at once (a busy run is skipped).
#SBATCH --job-name=perch
#SBATCH --cpus-per-task=1
#SBATCH --mem=2G
#SBATCH --time=06:00:00
#SBATCH --requeue
#SBATCH --open-mode=append
set -euo pipefail

commands=${1:?usage: perch-array.sh COMMANDS (a file of perch experiment --print-commands)}
task=${SLURM_ARRAY_TASK_ID:?not an array task: set SLURM_ARRAY_TASK_ID to the line to run}
line=$(sed -n "${task}p" "$commands")
[ -n "$line" ] || { echo "perch-array: $commands has no line $task" >&2; exit 1; }

# The printed commands are quoted for a POSIX shell: split them as one would.
eval "set -- $line"
exe=$1
dir=${!#} # the last argument: the run folder (--out DIR)

logs=$(dirname "$dir")/logs
mkdir -p "$logs"
exec 9>>"$logs/$(basename "$dir").log"
if ! flock -n 9; then
  echo "perch-array: $dir is being trained by another process; skipped"
  exit 0
fi
# Decided under the lock: another process may have finished the run meanwhile.
if [ -f "$dir/summary.json" ]; then
  echo "perch-array: $dir is finished"
  exit 0
fi
if [ -f "$dir/checkpoint.bin" ]; then
  set -- "$exe" train --resume "$dir"
fi
printf '# %s\n' "$*" >&9
echo "perch-array: $*"
exec "$@" >&9 2>&9
