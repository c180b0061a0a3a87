//! A map folder's maps.json (envlight_core::maps_json): the index `render` and `export` read.
#![no_main]
#[global_allocator]
static A: envlight_fuzz::Capped = envlight_fuzz::Capped;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(m) = envlight_core::maps_json::parse(text) {
        std::hint::black_box(m.irradiance_file());
        std::hint::black_box(m.phong().count());
    }
});
