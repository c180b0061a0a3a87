//! The map reader (envlight_core::io::read_map_bytes) on mutated .png files: format from the
//! magic, so the fuzzer reaches the other decoders too.
#![no_main]
#[global_allocator]
static A: envlight_fuzz::Capped = envlight_fuzz::Capped;

libfuzzer_sys::fuzz_target!(|data: &[u8]| envlight_fuzz::read_map(data, "fuzz.png"));
