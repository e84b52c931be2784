#![no_main]
//! `cargo +nightly fuzz run link_sample`: the body is `anticipate_fuzz::link_sample`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| anticipate_fuzz::link_sample(data));
