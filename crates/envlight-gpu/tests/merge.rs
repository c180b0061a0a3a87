//! The GPU capture merge against the CPU merge on a simulated scan. Both sum the same camera pixels
//! per map pixel in the same (raster) order in f32; they can differ by FMA contraction in the
//! driver and, very rarely, by a camera pixel whose ray lies within rounding of a map-pixel border
//! and lands on the other side. The bound is the 1e-3 relative on covered pixels, and the
//! coverage figures must agree.

use envlight_capture::merge::{FrameRef, Projector};
use envlight_capture::simulate::{simulate, SimConfig};
use envlight_capture::Accumulator;
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{Frame, MapShape};
use envlight_gpu::capture::{merge_shader, GpuMerge};
mod common;

use common::context;
use std::path::Path;

#[test]
fn gpu_merge_matches_cpu_merge_on_a_simulated_scan() {
    compare(SimConfig::default(), false);
}

/// Plain auto-exposure (no sweep): hall's windows clip in every frame, so the pixels holding only
/// lower bounds (the footprint's mean with its clipped pixels at their clipped value) are compared.
#[test]
fn gpu_merge_matches_cpu_merge_where_lights_clip_in_every_frame() {
    let cfg = SimConfig {
        sweep_ev: Vec::new(),
        sweep_to_min: false,
        ..Default::default()
    };
    compare(cfg, true);
}

fn compare(base: SimConfig, saturated: bool) {
    let Some(ctx) = context() else { return };
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/hdri/hall.exr");
    let gt = read_map(&p, &ReadOptions::default()).expect("fixture").map;
    let gt = gt.resample(
        MapShape::angular(256),
        Some(2),
        Frame::default(),
        Frame::default(),
    );
    let cfg = SimConfig {
        width: 320,
        height: 240,
        duration_s: 26.0,
        fps: 4.0,
        drift_deg: 0.0,
        ..base
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let response = scan.truth.response.inverse();
    let proj = Projector::new(scan.camera(), &response);
    let shape = MapShape::angular(192);
    let frames: Vec<FrameRef> = (0..scan.frames.len())
        .map(|i| FrameRef {
            rgb: &scan.frames[i],
            rotation: scan.manifest.rotation(i),
            exposure: scan.manifest.frames[i]
                .exposure()
                .expect("simulated exposures"),
        })
        .collect();
    let mut cpu = Accumulator::new(shape, 1);
    for f in &frames {
        cpu.add(&proj, *f);
    }
    let mut gpu = GpuMerge::new(ctx, shape, &proj).expect("gpu merge");
    for f in &frames {
        gpu.add(f).expect("frame");
    }
    let gacc = gpu.read().expect("read-back");
    let (cm, ccov, cst) = cpu.finish(false);
    let (gm, gcov, gst) = gacc.finish(false);
    eprintln!("{} frames; CPU {cst:?}\nGPU {gst:?}", frames.len());
    // A pixel seen by a single edge camera pixel can flip (see above): allow 0.01 %.
    let tol = (cst.covered_pixels / 10_000).max(1) as i64;
    assert!((cst.covered_pixels as i64 - gst.covered_pixels as i64).abs() <= tol);
    assert!((cst.saturated_only as i64 - gst.saturated_only as i64).abs() <= tol);
    assert!(cst.coverage > 0.5, "the scan covers most of the map");
    if saturated {
        assert!(
            cst.saturated_only > 20,
            "lights clip in every frame: {cst:?}"
        );
    }
    // Pixels whose footprints hold the same camera pixels (same observation count) must agree to
    // 1e-3 (on lavapipe they are bit-identical); where a camera pixel's ray sat within rounding of
    // a map-pixel edge and the two back ends put it on different sides, the pixel holds a
    // different set of samples — both valid — so those are counted and bounded instead, and the
    // RMS relative error over every covered pixel is bounded by 1e-3.
    let (mut worst, mut at) = (0.0f64, 0);
    let (mut flipped, mut covered, mut worst_flipped) = (0usize, 0usize, 0.0f64);
    let mut sq = 0.0;
    for k in 0..shape.pixel_count() {
        if ccov.data()[k][1] == 0.0 {
            continue;
        }
        covered += 1;
        let same = ccov.data()[k][1] == gcov.data()[k][1];
        flipped += !same as usize;
        for c in 0..3 {
            let (a, b) = (gm.data()[k][c] as f64, cm.data()[k][c] as f64);
            let e = (a - b).abs() / b.abs().max(1e-12);
            sq += e * e / 3.0;
            if !same {
                worst_flipped = worst_flipped.max(e);
            } else if e > worst {
                worst = e;
                at = k;
            }
        }
    }
    let rms = (sq / covered as f64).sqrt();
    eprintln!(
        "covered {covered}: same footprints {} (max rel err {worst:.2e}), footprints differing by an edge pixel {flipped} ({:.3}%, max rel err {worst_flipped:.2e}); RMS rel err over all {rms:.2e}",
        covered - flipped,
        100.0 * flipped as f64 / covered as f64
    );
    assert!(worst <= 1e-3, "max relative error {worst:e} at pixel {at}");
    assert!(
        flipped as f64 <= 0.005 * covered as f64,
        "{flipped} of {covered} footprints differ"
    );
    assert!(rms <= 1e-3, "RMS relative error {rms:e}");
}

#[test]
fn merge_shader_validates_with_naga() {
    let src = merge_shader();
    let module =
        naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(src)));
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .expect("valid");
}
