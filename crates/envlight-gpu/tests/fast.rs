//! `Method::Fast` on the GPU (issue 13, part 3): the CPU's plan and harmonic lobes, the GPU's exact
//! kernel for the tree/cap/direct lobes, the CPU's spot check. Asserted in the tolerance metric
//! |a − b| / (|b| + 0.01·mean|b|), per output value: GPU fast vs the f64 reference ≤ T (for the
//! step lobe s = 0 the CPU's exact method is the oracle: which nodes lie exactly on r's horizon is
//! decided by rounding), and GPU fast vs CPU fast ≤ T — on a real sun and a 1e5 spike, irradiance
//! and s ∈ {0, 1, 60, 1000}, T ∈ {1e-2, 1e-4}. Small maps: lavapipe runs these in seconds.

use envlight_convolve::{convolve as cpu, reference, ConvolveOptions, Method};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{EnvMap, Frame, MapShape, ReflectionMaps};
use envlight_gpu::convolve::convolve as gpu;
use envlight_gpu::{GpuConvolveOptions, Variant};
use glam::DVec3;
use std::path::Path;
use std::sync::atomic::AtomicBool;
mod common;

const SHININESS: [f64; 4] = [0.0, 1.0, 60.0, 1000.0];

fn all_maps(m: &ReflectionMaps) -> Vec<&EnvMap> {
    std::iter::once(&m.irradiance)
        .chain(m.specular.iter().map(|l| &l.map))
        .collect()
}

/// Largest |a − b| / (|b| + 0.01·mean|b|) over valid pixels and channels.
fn metric(a: &EnvMap, b: &EnvMap) -> f64 {
    let s = b.shape();
    let valid: Vec<usize> = (0..s.pixel_count())
        .filter(|&p| s.is_valid(p % s.width, p / s.width))
        .collect();
    let mean = valid
        .iter()
        .map(|&p| b.data()[p].iter().map(|v| v.abs() as f64).sum::<f64>())
        .sum::<f64>()
        / (3.0 * valid.len() as f64);
    let mut err = 0.0f64;
    for &p in &valid {
        let (x, y) = (a.data()[p], b.data()[p]);
        for c in 0..3 {
            let d = (x[c] as f64 - y[c] as f64).abs();
            if d > 0.0 {
                err = err.max(d / (y[c].abs() as f64 + 0.01 * mean));
            }
        }
    }
    err
}

fn maps() -> Vec<(&'static str, EnvMap)> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/hdri/esplanade.exr");
    let sun = read_map(&p, &ReadOptions::default())
        .expect("fixture")
        .map
        .resample(MapShape::equirect(32), None, Frame::Z_UP, Frame::Z_UP);
    let shape = MapShape::angular(48);
    let (si, sj) = shape.nearest_pixel(DVec3::new(0.3, -0.5, 0.6).normalize());
    let mut spike = EnvMap::constant(shape, [0.0; 3]);
    spike.data_mut()[sj * shape.width + si] = [1e5; 3];
    vec![
        ("esplanade 64×32 (real sun)", sun),
        ("single 1e5 pixel on black", spike),
    ]
}

fn fast_opts(out: MapShape, shin: &[f64], tol: f64, prefer_harmonics: bool) -> ConvolveOptions {
    let mut o = ConvolveOptions::new(out, shin.to_vec());
    o.method = Method::Fast;
    o.tolerance = tol;
    o.prefer_harmonics = prefer_harmonics;
    o.quadrature_probes = 0;
    o
}

#[test]
fn gpu_fast_matches_reference_and_cpu_fast() {
    let Some(ctx) = common::context() else { return };
    let no = AtomicBool::new(false);
    let mut strategies = std::collections::BTreeMap::<String, usize>::new();
    let mut worst = [0.0f64; 2];
    // Both variants where the adapter has them (llvmpipe's GL has no Rgba32Float targets: compute
    // twice there, and said so).
    let (has_c, has_r) = (ctx.report.compute, ctx.report.float_targets);
    if !(has_c && has_r) {
        eprintln!(
            "*** {}: compute {has_c}, render {has_r}: one variant only ***",
            ctx.report.headline()
        );
    }
    let compute = if has_c {
        Variant::Compute
    } else {
        Variant::Render
    };
    let render = if has_r {
        Variant::Render
    } else {
        Variant::Compute
    };
    for (name, map) in maps() {
        // Harmonics forced in the second run (these maps are too small for the cost model to pick
        // them), there without s = 1000, whose band limit would take seconds.
        for (oshape, variant, prefer, shin) in [
            (MapShape::cube(8), compute, false, &SHININESS[..]),
            (MapShape::angular(24), render, true, &SHININESS[..3]),
        ] {
            let r = reference(&map, oshape, shin, 1);
            let mut eo = ConvolveOptions::new(oshape, vec![0.0]);
            eo.quadrature_probes = 0;
            let e0 = cpu(&map, &eo, &|_, _| {}, &no).expect("exact s = 0");
            let g = GpuConvolveOptions {
                variant,
                ..Default::default()
            };
            for tol in [1e-2, 1e-4] {
                let opts = fast_opts(oshape, shin, tol, prefer);
                let c = cpu(&map, &opts, &|_, _| {}, &no).expect("cpu fast");
                let (f, gr) = gpu(ctx, &map, &opts, &g, &|_, _| {}, &no).expect("gpu fast");
                assert_eq!(f.report.method, Method::Fast);
                let rep = f.report.fast.as_ref().expect("fast report");
                let sc = rep.spot_check.as_ref().expect("spot check");
                assert!(sc.max_error_all <= tol);
                let label = format!(
                    "{name} → {}, {}, T = {tol}",
                    oshape.layout,
                    gr.variant.name()
                );
                eprintln!(
                    "{label}: CPU fast {:.3} s, GPU fast {:.3} s (stages {:.3?} s)",
                    c.report.wall_seconds, f.report.wall_seconds, rep.seconds
                );
                let fm = all_maps(&f.maps);
                for (k, ((a, b), cf)) in fm
                    .iter()
                    .zip(all_maps(&r))
                    .zip(all_maps(&c.maps))
                    .enumerate()
                {
                    let b = if k == 1 { &e0.maps.specular[0].map } else { b };
                    let plan = &rep.lobes[k];
                    *strategies.entry(plan.strategy.to_string()).or_default() += 1;
                    let e_ref = metric(a, b);
                    let e_cpu = metric(a, cf);
                    eprintln!(
                        "{label}, {:?} ({}): vs reference {e_ref:.2e}, vs CPU fast {e_cpu:.2e}",
                        plan.lobe, plan.strategy
                    );
                    assert!(e_ref <= tol, "{label}, {:?}: {e_ref:e} > T", plan.lobe);
                    assert!(
                        e_cpu <= tol,
                        "{label}, {:?}: vs CPU {e_cpu:e} > T",
                        plan.lobe
                    );
                    assert!(plan.bound_metric <= tol);
                    worst[0] = worst[0].max(e_ref / tol);
                    worst[1] = worst[1].max(e_cpu / tol);
                }
            }
        }
    }
    eprintln!(
        "GPU fast: worst error/T vs reference {:.3}, vs CPU fast {:.3}; strategies {strategies:?}",
        worst[0], worst[1]
    );
    // The GPU's kernel served lobes, and so did the CPU's harmonics, in the same runs.
    for s in [envlight_convolve::fast::EXACT_ELSEWHERE, "harmonics"] {
        assert!(strategies.contains_key(s), "no {s} lobe: {strategies:?}");
    }
}

#[test]
fn gpu_fast_refuses_what_the_cpu_refuses() {
    let Some(ctx) = common::context() else { return };
    let map = EnvMap::constant(MapShape::angular(16), [1.0; 3]);
    let mut o = fast_opts(MapShape::angular(8), &SHININESS, 1e-6, false);
    let no = AtomicBool::new(false);
    let g = GpuConvolveOptions::default();
    let e = gpu(ctx, &map, &o, &g, &|_, _| {}, &no).expect_err("tolerance below the minimum");
    assert!(e.to_string().contains("tolerance"), "{e}");
    o.tolerance = 1e-3;
    o.method = Method::Reference;
    assert!(gpu(ctx, &map, &o, &g, &|_, _| {}, &no).is_err());
}
