#![no_main]
//! `cargo +nightly fuzz run view_client`: the body is `anticipate_fuzz::view_client`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| anticipate_fuzz::view_client(data));
