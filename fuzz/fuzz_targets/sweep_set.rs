#![no_main]
//! `cargo +nightly fuzz run sweep_set`: the body is `anticipate_fuzz::sweep_set`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| anticipate_fuzz::sweep_set(data));
