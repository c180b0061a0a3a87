//! capture.json: parse and validate (envlight_capture::manifest::Manifest).
#![no_main]
#[global_allocator]
static A: envlight_fuzz::Capped = envlight_fuzz::Capped;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(m) = envlight_capture::manifest::Manifest::parse(text, "capture.json") {
        if m.validate("capture.json").is_ok() {
            for i in 0..m.frames.len().min(64) {
                std::hint::black_box(m.rotation(i));
            }
        }
    }
});
