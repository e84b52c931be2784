#![no_main]
//! `cargo +nightly fuzz run checkpoint`: the body is `anticipate_fuzz::checkpoint`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| anticipate_fuzz::checkpoint(data));
