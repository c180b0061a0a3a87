//! glTF (JSON) and GLB meshes: envlight_render::meshio::load_gltf_bytes, external files refused.
#![no_main]
#[global_allocator]
static A: envlight_fuzz::Capped = envlight_fuzz::Capped;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = envlight_render::meshio::load_gltf_bytes(std::path::Path::new("fuzz.glb"), data, None);
});
