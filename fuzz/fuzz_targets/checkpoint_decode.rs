//! Fuzz target: the fuzzer's bytes into [`perch_fuzz::checkpoint_decode`] (checks in its doc).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| perch_fuzz::checkpoint_decode(data));
