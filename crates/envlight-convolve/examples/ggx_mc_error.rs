//! The error a 1024-sample GGX importance-sampling prefilter (the engines' method: glTF-IBL-Sampler,
//! Filament cmgen; mip-filtered lookups) makes against envlight's exact prefilter, on real HDRIs.
//! Prints a markdown table (README). Both methods see the same input: the HDRI resampled to a cube
//! with 128² texels per face. Output: a mip chain of cube faces 64, 32, 16, 8 for roughness
//! 0.1, 0.3, 0.6, 1.0 (one level each), the exact one with 2×2 nodes per input texel. Errors are
//! per-texel relative errors of the luminance.
//!
//! `cargo run --release -p envlight-convolve --example ggx_mc_error [HDRI …]`

#[path = "../tests/engine_mc/mod.rs"]
mod engine_mc;

use envlight_convolve::ggx::{self, GgxOptions};
use envlight_core::{Frame, MapShape};
use std::sync::atomic::AtomicBool;

fn main() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/hdri/");
    let args: Vec<String> = std::env::args().skip(1).collect();
    let names: Vec<String> = if args.is_empty() {
        ["sky", "venice", "esplanade"]
            .map(|n| format!("{root}{n}.exr"))
            .to_vec()
    } else {
        args
    };
    let rough = [0.1, 0.3, 0.6, 1.0];
    let shapes: Vec<MapShape> = (0..rough.len()).map(|k| MapShape::cube(64 >> k)).collect();
    println!("| HDRI | roughness | face | MC 1024 max rel. error | MC 1024 mean rel. error | MC 1024 without mip filtering: max / mean | exact: quadrature error |");
    println!("|---|---|---|---|---|---|---|");
    let mut times = Vec::new();
    for path in &names {
        let loaded = envlight_core::io::read_map(std::path::Path::new(path), &Default::default())
            .unwrap_or_else(|e| panic!("{path}: {e}"));
        let cube_in = loaded
            .map
            .resample(MapShape::cube(128), None, Frame::Z_UP, Frame::Z_UP);
        let opts = GgxOptions {
            roughness: rough.to_vec(),
            shapes: shapes.clone(),
            frame: Frame::Z_UP,
            supersample: 2,
            quadrature_probes: 64,
        };
        let chain = ggx::prefilter(&cube_in, &opts, &|_, _| {}, &AtomicBool::new(false))
            .expect("valid options");
        let mips = engine_mc::MipCube::from_cube(cube_in);
        let name = std::path::Path::new(path)
            .file_stem()
            .unwrap()
            .to_string_lossy()
            .to_string();
        for (k, lvl) in chain.levels.iter().enumerate() {
            let mc = engine_mc::prefilter(&mips, shapes[k], Frame::Z_UP, rough[k], 1024, true);
            let raw = engine_mc::prefilter(&mips, shapes[k], Frame::Z_UP, rough[k], 1024, false);
            let e = engine_mc::rel_error(&mc, &lvl.map);
            let er = engine_mc::rel_error(&raw, &lvl.map);
            println!(
                "| {name} | {} | {} | {:.2}% | {:.3}% | {:.2}% / {:.3}% | {:.1e} |",
                rough[k],
                shapes[k].width,
                100.0 * e.max,
                100.0 * e.mean,
                100.0 * er.max,
                100.0 * er.mean,
                chain.report.levels[k].quadrature_error
            );
        }
        times.push((
            name,
            chain.report.wall_seconds,
            chain.report.threads,
            chain.report.isa,
        ));
    }
    println!();
    println!("| HDRI | exact GGX chain (4 levels, 64²…8² faces, 98 304 input pixels × 2×2 nodes) | threads | kernel |");
    println!("|---|---|---|---|");
    for (n, t, th, isa) in times {
        println!("| {n} | {t:.2} s | {th} | {isa} |");
    }
}
