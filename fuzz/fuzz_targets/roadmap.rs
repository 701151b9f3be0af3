#![no_main]
//! `cargo fuzz run --sanitizer none roadmap`: the body is `tests::fuzz::roadmap`, which the replay test
//! also runs.

libfuzzer_sys::fuzz_target!(|data: &[u8]| tests::fuzz::roadmap(data));
