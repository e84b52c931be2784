#![no_main]
//! `cargo +nightly fuzz run frame`: the body is `anticipate_fuzz::frame`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| anticipate_fuzz::frame(data));
