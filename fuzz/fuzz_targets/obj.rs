//! Wavefront OBJ meshes: envlight_render::meshio::load_obj_bytes.
#![no_main]
#[global_allocator]
static A: envlight_fuzz::Capped = envlight_fuzz::Capped;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = envlight_render::meshio::load_obj_bytes(std::path::Path::new("fuzz.obj"), data);
});
