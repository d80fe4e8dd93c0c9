#!/usr/bin/env bash
# The whole test suite, exactly as CI runs it (.ci/run calls this script).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

step() { printf '\n==> %s\n' "$*" >&2; }

step "setup (MuJoCo, thumbv7em target, QEMU)"
bash scripts/setup.sh --qemu

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy (workspace, all targets, -D warnings)"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "perch-core no_std build for thumbv7em-none-eabihf (Cortex-M4F)"
cargo build -p perch-core --target thumbv7em-none-eabihf --locked
cargo build -p perch-core --target thumbv7em-none-eabihf --features fast-tanh --locked

# deploy: the Cortex-M4F firmware is its own package, excluded from the workspace (own
# Cargo.lock, target/firmware), so fmt/clippy/build it here; tests/tests/firmware_qemu.rs
# (in `cargo test` below) runs it under QEMU and compares with the host bit for bit.
step "firmware (deploy/firmware): fmt, clippy, release build for thumbv7em-none-eabihf"
(cd deploy/firmware && cargo fmt -- --check \
  && env -u CARGO_TARGET_DIR cargo clippy --release --locked -- -D warnings \
  && env -u CARGO_TARGET_DIR cargo build --release --locked)

step "cargo test (workspace)"
cargo test --workspace --locked
