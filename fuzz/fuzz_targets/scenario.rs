#![no_main]
//! `cargo fuzz run --sanitizer none scenario`: the body is `tests::fuzz::scenario`, which the replay test
//! also runs.

libfuzzer_sys::fuzz_target!(|data: &[u8]| tests::fuzz::scenario(data));
