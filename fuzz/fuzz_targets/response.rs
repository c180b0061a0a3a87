//! Camera response files written by `envlight calibrate` (envlight_capture::response::Response).
#![no_main]
#[global_allocator]
static A: envlight_fuzz::Capped = envlight_fuzz::Capped;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(r) = envlight_capture::response::Response::parse(text, "response.json") {
        std::hint::black_box(r.inv(0, 128));
    }
});
