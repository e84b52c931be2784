#![no_main]
//! `cargo +nightly fuzz run bag`: the body is `anticipate_fuzz::bag`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| anticipate_fuzz::bag(data));
