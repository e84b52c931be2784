#![no_main]
//! `cargo +nightly fuzz run run_facts`: the body is `anticipate_fuzz::run_facts`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| anticipate_fuzz::run_facts(data));
