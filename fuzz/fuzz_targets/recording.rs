#![no_main]
//! `cargo +nightly fuzz run recording`: the body is `anticipate_fuzz::recording`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| anticipate_fuzz::recording(data));
