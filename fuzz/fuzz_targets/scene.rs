//! Scene JSON: parse, validate, and build the instances (built-in shapes; mesh files are looked up
//! in a folder that does not exist, so they fail cleanly).
#![no_main]
#[global_allocator]
static A: envlight_fuzz::Capped = envlight_fuzz::Capped;

use std::path::Path;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let base = Path::new("/nonexistent-envlight-fuzz");
    if let Ok(s) = envlight_render::scene::SceneFile::from_str(text, &base.join("scene.json"), base)
    {
        let _ = s.instances();
        std::hint::black_box(s.camera());
    }
});
