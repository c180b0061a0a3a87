//! GPU vs CPU on the same quadrature nodes: the two back ends compute the same sums in f32 (the CPU
//! with f64 across 512-node ranges, the GPU with f32 across 256-node blocks) and with different
//! pow implementations (the CPU's polynomial, 2.7e-6; the driver's exp2/log2), so they agree to
//! ~1e-6 relative where the sum is not tiny. The bound asserted is the 1e-3 max relative error,
//! relative to max(|cpu|, 1e-6 · peak of that map): values a million times below the map's peak
//! are below the f32 rounding of the sums that make up the peak, where no relative bound is meaningful.
//!
//! These tests run the GPU path for real on whatever adapter wgpu finds (lavapipe here). Without
//! one they print a loud SKIPPED line; with `ENVLIGHT_REQUIRE_GPU=1` (set by `test.sh` once it has
//! installed Mesa's drivers) a missing adapter fails them instead.

use envlight_convolve::{convolve as cpu, ConvolveOptions};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::Frame;
use envlight_core::{EnvMap, Layout, MapShape, ReflectionMaps};
use envlight_gpu::convolve::{compute_shader, convolve as gpu, render_shader, MAX_COMPUTE_LOBES};
mod common;

use common::context;
use envlight_gpu::{GpuConvolveOptions, GpuError, Variant};
use std::path::Path;
use std::sync::atomic::AtomicBool;

fn all(m: &ReflectionMaps) -> Vec<(String, &EnvMap)> {
    std::iter::once(("irradiance".to_string(), &m.irradiance))
        .chain(
            m.specular
                .iter()
                .map(|l| (format!("s={}", l.lobe.exponent()), &l.map)),
        )
        .collect()
}

/// Max relative error of `g` against `c` over valid pixels (see the module docs).
fn max_rel(g: &ReflectionMaps, c: &ReflectionMaps) -> (f64, String) {
    let mut worst = (0.0, String::new());
    assert_eq!(g.specular.len(), c.specular.len());
    for ((name, mg), (_, mc)) in all(g).into_iter().zip(all(c)) {
        let s = mc.shape();
        let peak = mc
            .data()
            .iter()
            .flatten()
            .fold(0.0f32, |a, &b| a.max(b.abs())) as f64;
        for (p, (a, b)) in mg.data().iter().zip(mc.data()).enumerate() {
            if !s.is_valid(p % s.width, p / s.width) {
                continue;
            }
            for ch in 0..3 {
                let (a, b) = (a[ch] as f64, b[ch] as f64);
                let e = (a - b).abs() / b.abs().max(1e-6 * peak).max(1e-30);
                if e > worst.0 || e.is_nan() {
                    worst = (e, format!("{name} pixel {p} ch {ch}: gpu {a} cpu {b}"));
                }
            }
        }
    }
    worst
}

fn check(label: &str, map: &EnvMap, opts: &ConvolveOptions, g: &GpuConvolveOptions) {
    let Some(ctx) = context() else { return };
    let c = cpu(map, opts, &|_, _| {}, &AtomicBool::new(false)).expect("cpu");
    let (m, r) = gpu(ctx, map, opts, g, &|_, _| {}, &AtomicBool::new(false)).expect("gpu");
    let (e, at) = max_rel(&m.maps, &c.maps);
    eprintln!(
        "{label}: {} lobes, variant {}, {} per pass, {} tiles, {} draws, {} submissions: max rel err {e:.2e} ({at})",
        m.report.lobes,
        r.variant.name(),
        r.lobes_per_pass,
        r.tiles,
        r.draws,
        r.submissions
    );
    assert!(e <= 1e-3, "{label}: max relative error {e:e} at {at}");
    assert_eq!(m.report.input_pixels, c.report.input_pixels);
    assert_eq!(m.report.output_pixels, c.report.output_pixels);
}

/// The variants this adapter can run (a missing one is reported, not silently dropped).
fn variants() -> Vec<GpuConvolveOptions> {
    let mut v = Vec::new();
    let Some(ctx) = context() else { return v };
    for (variant, ok) in [
        (Variant::Render, ctx.report.float_targets),
        (Variant::Compute, ctx.report.compute),
    ] {
        if ok {
            v.push(GpuConvolveOptions {
                variant,
                ..Default::default()
            });
        } else {
            eprintln!(
                "*** {}: no {} variant on this adapter ***",
                ctx.report.headline(),
                variant.name()
            );
        }
    }
    v
}

fn fixture(name: &str) -> EnvMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/hdri")
        .join(name);
    read_map(&p, &ReadOptions::default()).expect("fixture").map
}

const NINE: [f64; 8] = [2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0];

#[test]
fn white_furnace_1_4_9_lobes() {
    let map = EnvMap::constant(MapShape::angular(64), [1.0; 3]);
    for s in [&[][..], &[5.0, 20.0, 100.0][..], &NINE[..]] {
        for g in variants() {
            let o = ConvolveOptions::new(MapShape::angular(32), s.to_vec());
            check("white furnace", &map, &o, &g);
        }
    }
}

#[test]
fn delta_light_1_4_9_lobes() {
    let mut map = EnvMap::constant(MapShape::equirect(128), [0.0; 3]);
    // One bright pixel: every output value is one term, L·Ω·c^s, or zero.
    map.data_mut()[128 * 20 + 37] = [1000.0, 300.0, 10.0];
    for s in [&[][..], &[5.0, 60.0, 600.0][..], &NINE[..]] {
        for g in variants() {
            let o = ConvolveOptions::new(MapShape::angular(32), s.to_vec());
            check("delta light", &map, &o, &g);
        }
    }
}

#[test]
fn real_hdris_hall_and_studio() {
    for name in ["hall.exr", "studio.exr"] {
        let map = fixture(name);
        for g in variants() {
            let o = ConvolveOptions::new(MapShape::angular(32), vec![4.0, 32.0, 256.0]);
            check(name, &map, &o, &g);
        }
    }
}

#[test]
fn real_hdri_nine_lobes_cube_output() {
    let map = fixture("venice.exr").resample(
        MapShape::angular(96),
        Some(2),
        Frame::default(),
        Frame::default(),
    );
    for g in variants() {
        let o = ConvolveOptions::new(MapShape::with_size(Layout::Cube, 12), NINE.to_vec());
        check("venice 96² → cube 12", &map, &o, &g);
    }
}

#[test]
fn tiled_output_partial_tiles_and_many_chunks() {
    // 40² output in 16² tiles (edge tiles 8 wide), a fixed budget of 2^20 lobe-pairs per
    // submission: many draws per tile and many submissions, same sums.
    let map = fixture("sky.exr").resample(
        MapShape::angular(80),
        Some(2),
        Frame::default(),
        Frame::default(),
    );
    for mut g in variants() {
        g.tile = 16;
        g.pairs_per_submit = (1u64 << 20) as f64;
        g.target_ms = 0.0;
        let o = ConvolveOptions::new(MapShape::angular(40), vec![3.0, 30.0, 300.0]);
        check("sky tiled", &map, &o, &g);
    }
}

#[test]
fn render_two_lobes_per_pass_like_the_32_byte_default() {
    if !context().is_some_and(|c| c.report.float_targets) {
        eprintln!("*** no render variant on this adapter: 2-lobes-per-pass check not run ***");
        return;
    }
    // 9 lobes at 2 per pass (what the WebGPU default of 32 bytes per sample allows): 5 passes.
    let map = fixture("hall.exr").resample(
        MapShape::angular(64),
        Some(2),
        Frame::default(),
        Frame::default(),
    );
    let g = GpuConvolveOptions {
        variant: Variant::Render,
        max_lobes_per_pass: Some(2),
        tile: 16,
        ..Default::default()
    };
    check(
        "hall, 2 lobes per pass",
        &map,
        &ConvolveOptions::new(MapShape::angular(24), NINE.to_vec()),
        &g,
    );
    let g = GpuConvolveOptions {
        variant: Variant::Compute,
        max_lobes_per_pass: Some(4),
        ..Default::default()
    };
    check(
        "hall, compute 4 per pass",
        &map,
        &ConvolveOptions::new(MapShape::angular(24), NINE.to_vec()),
        &g,
    );
}

#[test]
fn supersampled_input_matches() {
    let map = fixture("studio.exr").resample(
        MapShape::angular(48),
        Some(2),
        Frame::default(),
        Frame::default(),
    );
    let mut o = ConvolveOptions::new(MapShape::equirect(32), vec![10.0, 100.0]);
    o.supersample = 3;
    for g in variants() {
        check("studio supersample 3", &map, &o, &g);
    }
}

#[test]
fn auto_reports_its_choice_and_cancel_stops() {
    let Some(ctx) = context() else { return };
    let map = EnvMap::constant(MapShape::angular(32), [1.0; 3]);
    let o = ConvolveOptions::new(MapShape::angular(16), vec![8.0]);
    let (_, r) = gpu(
        ctx,
        &map,
        &o,
        &GpuConvolveOptions::default(),
        &|_, _| {},
        &AtomicBool::new(false),
    )
    .expect("auto");
    let why = r.auto_choice.expect("auto explains its choice");
    assert!(
        why.contains("render") && why.contains(r.variant.name()),
        "{why}"
    );
    let err = gpu(
        ctx,
        &map,
        &o,
        &variants()[variants().len() - 1],
        &|_, _| {},
        &AtomicBool::new(true),
    )
    .err();
    assert!(matches!(err, Some(GpuError::Cancelled)), "{err:?}");
    let mut bad = o.clone();
    bad.shininess = vec![f64::NAN];
    let err = gpu(
        ctx,
        &map,
        &bad,
        &variants()[variants().len() - 1],
        &|_, _| {},
        &AtomicBool::new(false),
    )
    .err();
    assert!(matches!(err, Some(GpuError::Invalid(_))), "{err:?}");
}

#[test]
fn shaders_validate_with_naga() {
    // Independent of any adapter: every generated shader parses and validates.
    let exps: Vec<f32> = std::iter::once(1.0)
        .chain((1..MAX_COMPUTE_LOBES).map(|i| 0.37 * (i * i * i) as f32))
        .chain([0.0, 1e-7, 3.5e6])
        .collect();
    for k in 1..=exps.len() {
        let e = &exps[exps.len() - k..];
        for (name, src) in [("render", render_shader(e)), ("compute", compute_shader(e))] {
            let module = naga::front::wgsl::parse_str(&src)
                .unwrap_or_else(|e| panic!("{name} {k}: {}", e.emit_to_string(&src)));
            naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            )
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name} {k}: {e:?}"));
        }
    }
}
