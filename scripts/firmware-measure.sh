#!/usr/bin/env bash
# Firmware figures: flash and RAM per shipped actor size, the exact number of
# instructions one actor inference takes on the Cortex-M4F (counted under QEMU), and a
# MODEL of its Cortex-M4 cycles and latency (estimated, not measured).
#
# Sizes: the firmware (deploy/firmware, the actor read in place from the blob in flash)
# is built around the pendulum demo blob of every shipped size; flash is .vector_table
# + .text + .rodata + .data (arm-none-eabi-size -A), RAM is static RAM (.data + .bss +
# .uninit) plus the stack's high-water mark the firmware prints after its replay
# (`# ram static S stack P`, from cortex-m-rt's stack paint), i.e. the whole loop's RAM.
# The int8 actors are measured the same way (sizes, instructions, the cycle model); they
# too run in place from flash (perch_core::quant::QActorView), their RAM the view's
# derived constants (perch_core::quant::QTables) and the stack.
#
# Counting: the firmware is built with PERCH_FIRMWARE_BENCH=N (skip the replay, run N
# inferences back to back) and run under `qemu-system-arm -singlestep -d nochain,exec`,
# which logs one "Trace" line per executed instruction (one instruction per translation
# block, no chaining, so every execution is logged). The difference between the runs
# with 2N and N inferences, divided by N, is the cost of one inference (plus its few loop
# instructions); decoding and start-up cancel out. Debian's QEMU 7.2 ships no
# qemu-plugin.h, hence the trace rather than a TCG plugin.
#
# Cycle model: scripts/cycle_model.py gives every traced instruction its issue cycles
# from the Cortex-M4 Technical Reference Manual (its doc lists them: e.g. VMLA.F32 3,
# VLDM 1 + N, loads 2 or 1 when pipelined, taken branches 1 + P with P = 2) and sums
# them; the same 2N − N difference gives cycles per inference, and latency = cycles /
# clock at 168 MHz (STM32F4's top speed) and 80 MHz. It is a model: it ignores flash
# wait states, bus contention, dependency stalls and the exact branch refill (the
# script's doc says more); a chip's DWT cycle counter gives the real figure.
#
# Usage: bash scripts/firmware-measure.sh [N]   (default N=4; needs scripts/setup.sh --qemu)
# Takes several minutes (the 4-400-300-1 runs trace ~13 million instructions each, and
# the model reads every trace line).
# Blob and observation paths are relative to deploy/firmware (as build.rs reads them).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
n=${1:-4}
out="$root/target/firmware-measure"
mkdir -p "$out"
export CARGO_TARGET_DIR="$root/target/firmware"
elf="$CARGO_TARGET_DIR/thumbv7em-none-eabihf/release/perch-firmware"

say() { printf '%s\n' "$*" >&2; }

# Demo blobs of the shipped pendulum sizes (host binary with the MuJoCo-free demo-blob subcommand).
# PERCH_DEPLOY_BIN may name an already built `perch-deploy` binary instead.
host_bin=${PERCH_DEPLOY_BIN:-}
if [ -z "$host_bin" ]; then
  ( unset CARGO_TARGET_DIR; cargo build -q -p perch-deploy --features sim --bin perch-deploy --locked )
  host_bin="$root/target/debug/perch-deploy"
fi

build() { # blob obs bench
  ( cd deploy/firmware && PERCH_FIRMWARE_BLOB="$1" PERCH_FIRMWARE_OBS="$2" \
      PERCH_FIRMWARE_BENCH="$3" cargo build -q --release --locked )
}

model() { # -> "instructions cycles" executed by the current $elf (cycles: the model)
  timeout 900 qemu-system-arm -M mps2-an386 -nographic \
    -semihosting-config enable=on,target=native -singlestep -d nochain,exec \
    -D /dev/stderr -kernel "$elf" 2>&1 >/dev/null | python3 scripts/cycle_model.py "$elf" -
}

run() { # -> the current $elf's output
  timeout 120 qemu-system-arm -M mps2-an386 -nographic \
    -semihosting-config enable=on,target=native -kernel "$elf"
}

sizes() { # name blob: flash and RAM of the firmware replaying data/obs.bin with it
  build "$2" data/obs.bin 0
  local ram flash
  ram=$(run | sed -n 's/^# ram static \([0-9]*\) stack \([0-9]*\)$/\1 \2/p')
  flash=$(arm-none-eabi-size -A "$elf" | awk '$1 ~ /^\.(vector_table|text|rodata|data)$/ { s += $2 } END { print s }')
  set -- "$1" $ram
  printf '%s: flash %d B; RAM %d B = static %d B + stack peak %d B\n' \
    "$1" "$flash" $(( $2 + $3 )) "$2" "$3"
}

say "== flash and RAM per shipped size (pendulum demo blobs, weights read in place from flash)"
for hidden in 400,300 256,256 64,64 32,32 16,16; do
  "$host_bin" demo-blob --force "$out/demo-${hidden/,/-}.blob" --hidden "$hidden" >&2
  sizes "4-${hidden/,/-}-1" "$out/demo-${hidden/,/-}.blob"
done
idp=data/inverted-double-pendulum
( cd deploy/firmware && PERCH_FIRMWARE_BLOB="$idp/policy.blob" PERCH_FIRMWARE_OBS="$idp/obs.bin" \
    PERCH_FIRMWARE_BENCH=0 cargo build -q --release --locked )
ram=$(run | sed -n 's/^# ram static \([0-9]*\) stack \([0-9]*\)$/\1 \2/p')
flash=$(arm-none-eabi-size -A "$elf" | awk '$1 ~ /^\.(vector_table|text|rodata|data)$/ { s += $2 } END { print s }')
set -- $ram
printf '9-64-64-1 (double pendulum fixture): flash %d B; RAM %d B = static %d B + stack peak %d B\n' \
  "$flash" $(( $1 + $2 )) "$1" "$2"

say "== default firmware (committed 4-64-64-1 fixture), release"
( cd deploy/firmware && env -u PERCH_FIRMWARE_BLOB -u PERCH_FIRMWARE_OBS -u PERCH_FIRMWARE_BENCH cargo build -q --release --locked )
arm-none-eabi-size -A "$elf" | grep -E '^(section|\.vector_table|\.text|\.rodata|\.data|\.bss|\.uninit|Total)'
arm-none-eabi-size "$elf"

say "== the C example firmware (capi/examples/qemu-c, perch-capi's staticlib), committed 4-64-64-1 fixture"
( unset CARGO_TARGET_DIR; CARGO_TARGET_DIR="$root/target/capi-firmware" \
    cargo build -q -p perch-capi --profile capi --locked --target thumbv7em-none-eabihf )
# The padding that aligns the blob's f32 body: its offset is the blob's length less the
# body (the header's shape, postcard varints) and the CRC (docs/blob-format.md).
pad=$(python3 - deploy/firmware/data/policy.blob <<'PY'
import sys
b = open(sys.argv[1], "rb").read()
i, dims = 6, []
for _ in range(4 + 3):
    v = s = 0
    while True:
        v |= (b[i] & 0x7F) << s; s += 7; i += 1
        if b[i - 1] < 0x80: break
    dims.append(v)
obs, h1, h2, act = dims[:4]
values = h1 * (obs + 1) + h2 * (h1 + 1) + act * (h2 + 1) + 2 * act + (2 * obs if b[i] else 0)
print((4 - (len(b) - 4 - 4 * values) % 4) % 4)
PY
)
c_elf="$root/target/capi-firmware/measure-c.elf"
PERCH_BLOB_PAD=$pad bash capi/examples/qemu-c/build.sh \
  "$root/target/capi-firmware/thumbv7em-none-eabihf/capi/libperch_capi.a" \
  "$root/deploy/firmware/data/policy.blob" "$root/deploy/firmware/data/obs.bin" "$c_elf"
arm-none-eabi-size "$c_elf"
ram=$(elf="$c_elf" run | sed -n 's/^# ram static \([0-9]*\) stack \([0-9]*\)$/\1 \2/p')
set -- $ram
printf 'C firmware, 4-64-64-1: RAM %d B = static %d B (perch-capi'"'"'s PerchController included) + stack peak %d B\n' \
  $(( $1 + $2 )) "$1" "$2"

measure() { # name blob obs macs
  build "$2" "$3" "$n"; set -- "$@" $(model)
  build "$2" "$3" $((2 * n)); set -- "$@" $(model)
  local per=$(( ($7 - $5) / n )) cyc=$(( ($8 - $6) / n ))
  printf '%s: %d instructions per inference (%d MACs): %s per MAC  [N=%d: %d, 2N: %d]\n' \
    "$1" "$per" "$4" "$(awk -v a="$per" -v b="$4" 'BEGIN { printf "%.3f", a / b }')" \
    "$n" "$5" "$7"
  printf '%s: MODEL (Cortex-M4 TRM issue cycles, no wait states or stalls): %d cycles per inference, %s per MAC; %s us at 168 MHz, %s us at 80 MHz\n' \
    "$1" "$cyc" "$(awk -v a="$cyc" -v b="$4" 'BEGIN { printf "%.3f", a / b }')" \
    "$(awk -v c="$cyc" 'BEGIN { printf "%.1f", c / 168 }')" \
    "$(awk -v c="$cyc" 'BEGIN { printf "%.1f", c / 80 }')"
}

say "== instructions per inference (counted under QEMU) and cycles (a model)"
pobs=data/obs.bin
for hidden in 400,300 256,256 64,64 32,32 16,16; do
  h1=${hidden%,*} h2=${hidden#*,}
  measure "4-$h1-$h2-1" "$out/demo-$h1-$h2.blob" "$pobs" $((4 * h1 + h1 * h2 + h2 * 1))
done
# The committed double pendulum fixture (trained 9-64-64-1 blob, its observations).
measure 9-64-64-1 "$idp/policy.blob" "$idp/obs.bin" $((9 * 64 + 64 * 64 + 64 * 1))
say "== 9-64-64-1 firmware size (its fixture, as tests/tests/firmware_qemu.rs builds it)"
build "$idp/policy.blob" "$idp/obs.bin" 0; arm-none-eabi-size "$elf"
# The int8 actors (the SMLAD kernel): the committed pendulum fixture (the demo blob's
# `perch export --quantize int8`), and the double pendulum's blob exported the same way.
perch_bin=${PERCH_BIN:-}
if [ -z "$perch_bin" ]; then
  ( unset CARGO_TARGET_DIR; cargo build -q -p perch-trainer --bin perch --locked )
  perch_bin="$root/target/debug/perch"
fi
LD_LIBRARY_PATH="$root/target/mujoco/lib" "$perch_bin" export "deploy/firmware/$idp/policy.blob" \
  --quantize int8 --out "$out/idp-int8.blob" --force >&2
q8=data/inverted-pendulum-int8
measure int8-4-64-64-1 "$q8/policy.blob" "$q8/obs.bin" $((4 * 64 + 64 * 64 + 64 * 1))
say "== int8 4-64-64-1 firmware size (its fixture, as tests/tests/firmware_qemu.rs builds it)"
build "$q8/policy.blob" "$q8/obs.bin" 0; arm-none-eabi-size -A "$elf" | grep -E '^(\.text|\.rodata|\.data|\.bss)'; arm-none-eabi-size "$elf"
sizes int8-4-64-64-1 "$q8/policy.blob"
measure int8-9-64-64-1 "$out/idp-int8.blob" "$idp/obs.bin" $((9 * 64 + 64 * 64 + 64 * 1))
say "== int8 9-64-64-1 firmware size"
build "$out/idp-int8.blob" "$idp/obs.bin" 0; arm-none-eabi-size "$elf"
# The other shipped sizes in int8 (each demo blob exported the same way): read in place
# from flash like the others, their RAM the view's tables (12 B per hidden row).
for hidden in 400,300 256,256 32,32 16,16; do
  h1=${hidden%,*} h2=${hidden#*,}
  LD_LIBRARY_PATH="$root/target/mujoco/lib" "$perch_bin" export "$out/demo-$h1-$h2.blob" \
    --quantize int8 --out "$out/demo-$h1-$h2-int8.blob" --force >&2
  measure "int8-4-$h1-$h2-1" "$out/demo-$h1-$h2-int8.blob" "$pobs" $((4 * h1 + h1 * h2 + h2 * 1))
  sizes "int8-4-$h1-$h2-1" "$out/demo-$h1-$h2-int8.blob"
done
# The int8 4-64-64-1 fixture on a Cortex-M0 (deploy/firmware-m0, QEMU's micro:bit): the
# portable integer path, floats in software.
m0_elf="$root/target/firmware-m0/thumbv6m-none-eabi/release/perch-firmware-m0"
m0_count() { # bench -> executed instructions
  ( cd deploy/firmware-m0 && CARGO_TARGET_DIR="$root/target/firmware-m0" PERCH_M0_BENCH="$1" \
      cargo build -q --release --locked )
  timeout 600 qemu-system-arm -M microbit -nographic \
    -semihosting-config enable=on,target=native -singlestep -d nochain,exec \
    -D /dev/stderr -kernel "$m0_elf" 2>&1 >/dev/null | grep -c '^Trace'
}
one=$(m0_count "$n"); two=$(m0_count $((2 * n)))
per=$(( (two - one) / n ))
printf 'M0 int8-4-64-64-1: %d instructions per inference (4416 MACs): %s per MAC  [N=%d: %d, 2N: %d]\n' \
  "$per" "$(awk -v a="$per" 'BEGIN { printf "%.3f", a / 4416 }')" "$n" "$one" "$two"
say "== M0 int8 4-64-64-1 firmware size"; arm-none-eabi-size "$m0_elf"
# Leave the default firmware built.
( cd deploy/firmware && env -u PERCH_FIRMWARE_BLOB -u PERCH_FIRMWARE_OBS -u PERCH_FIRMWARE_BENCH cargo build -q --release --locked )
