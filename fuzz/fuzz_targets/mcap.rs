#![no_main]
//! `cargo fuzz run --sanitizer none mcap`: the body is `tests::fuzz::mcap`, which the replay test
//! also runs.

libfuzzer_sys::fuzz_target!(|data: &[u8]| tests::fuzz::mcap(data));
