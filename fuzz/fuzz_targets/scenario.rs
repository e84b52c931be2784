#![no_main]
//! `cargo +nightly fuzz run scenario`: the body is `anticipate_fuzz::scenario`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| anticipate_fuzz::scenario(data));
