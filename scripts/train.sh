#!/usr/bin/env bash
# The main job: provision MuJoCo, build perch optimised and train the paper's
# configuration (DDPG + rank-based prioritized replay on the inverted pendulum, the
# paper preset: actor 1e-3, critic 1e-4) until it is solved.
# Extra arguments go to `perch train`, e.g. `scripts/train.sh --seed 3 --replay uniform`.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
bash scripts/setup.sh
cargo build --release --locked -p perch-trainer --bin perch
exec "$root/target/release/perch" train "$@"
