//! cargo-fuzz target: the `motion_start_calls` property harness of `tests/fuzz_harness` (shared with the stable regression test).
#![no_main]

#[path = "../../tests/fuzz_harness/mod.rs"]
mod fuzz_harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| fuzz_harness::motion_start_calls(data));
