#!/usr/bin/env bash
# Builds the C example firmware: build.sh LIBPERCH_CAPI_A BLOB OBS OUT_ELF
# LIBPERCH_CAPI_A is perch-capi built for thumbv7em-none-eabihf (release), BLOB a perch
# weight blob, OBS its observations (raw little-endian f32 rows). The blob's padding (so
# that its f32 body is 4-byte aligned in flash) is worked out from its header here.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
lib=$1 blob=$2 obs=$3 out=$4
# PERCH_BLOB_PAD: the bytes to put before the blob so that its f32 body is 4-byte aligned,
# (4 - body_offset % 4) % 4 with body_offset from perch_blob_body_offset (C) or
# perch_core::view::body_offset (Rust); the link needs it, so the caller works it out.
pad=${PERCH_BLOB_PAD:?set PERCH_BLOB_PAD to the bytes that align the blob body}
# PERCH_TABLES_BYTES: for an int8 blob, the bytes of the buffer for its tables (at least
# perch_int8_tables_len); unset or 0 for a float blob.
tables=${PERCH_TABLES_BYTES:-0}
arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard \
  -std=c11 -O2 -Wall -Wextra -Werror -ffreestanding -nostdlib \
  -ffunction-sections -fdata-sections -Wl,--gc-sections -Wl,-z,noexecstack \
  -I"$here/../../include" -T "$here/link.ld" \
  -DPERCH_BLOB_PATH="\"$blob\"" -DPERCH_OBS_PATH="\"$obs\"" -DPERCH_BLOB_PAD="$pad" \
  -DPERCH_TABLES_BYTES="$tables" \
  "$here/startup.c" "$here/main.c" "$here/data.S" "$lib" -lgcc -o "$out"
