#![no_main]
//! `cargo fuzz run --sanitizer none reference`: the body is `tests::fuzz::reference`, which the replay test
//! also runs.

libfuzzer_sys::fuzz_target!(|data: &[u8]| tests::fuzz::reference(data));
