//! Oracles for the convolution: closed forms, the f64 reference, symmetry.
//!
//! Tolerances: the f32 kernel's own error is ~1e-6 relative (f32 cosines and a 8e-8 pow); the
//! quadrature error of a lobe on a grid is measured by the white furnace and is what the closed-form
//! tests' tolerances allow for (inputs are chosen fine enough that it is < 3e-5 for the lobes used).

#![allow(clippy::needless_range_loop)]

use envlight_convolve::kernel::Isa;
use envlight_convolve::{convolve, reference, ConvolveError, ConvolveOptions, Method};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{EnvMap, Layout, MapShape, ReflectionMaps};
use glam::DVec3;
use std::path::Path;
use std::sync::atomic::AtomicBool;

fn run(map: &EnvMap, out: MapShape, s: &[f64], k: usize) -> ReflectionMaps {
    let mut o = ConvolveOptions::new(out, s.to_vec());
    o.supersample = k;
    convolve(map, &o, &|_, _| {}, &AtomicBool::new(false))
        .expect("convolution")
        .maps
}

fn all_maps(m: &ReflectionMaps) -> Vec<(f64, &EnvMap)> {
    std::iter::once((1.0, &m.irradiance))
        .chain(m.specular.iter().map(|l| (l.lobe.exponent(), &l.map)))
        .collect()
}

fn fixture(name: &str) -> EnvMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/hdri")
        .join(name);
    read_map(&p, &ReadOptions::default()).expect("fixture").map
}

#[test]
fn white_furnace_every_layout_and_size() {
    // Constant 1 → every map 1. Input: 128² cube faces with 2×2 nodes per pixel (a smooth,
    // singularity-free layout), fine enough for s ≤ 60 to 3e-5 (measured).
    let input = EnvMap::constant(MapShape::cube(128), [1.0; 3]);
    let lobes = [2.5, 5.0, 20.0, 60.0];
    for layout in [Layout::Angular, Layout::Equirect, Layout::Cube] {
        for n in [16, 17, 32] {
            let shape = MapShape::with_size(layout, n);
            let maps = run(&input, shape, &lobes, 2);
            for (s, m) in all_maps(&maps) {
                for (p, v) in m.data().iter().enumerate() {
                    if !shape.is_valid(p % shape.width, p / shape.width) {
                        continue;
                    }
                    for c in v {
                        assert!((c - 1.0).abs() < 1e-4, "{layout} {n}: s={s} pixel {p}: {c}");
                    }
                }
            }
        }
    }
}

#[test]
fn white_furnace_angular_input() {
    // The paper's own layout as input, lobes up to s = 5 with 2×2 nodes per pixel.
    let input = EnvMap::constant(MapShape::angular(256), [1.0; 3]);
    let maps = run(&input, MapShape::equirect(16), &[2.5, 5.0], 2);
    for (s, m) in all_maps(&maps) {
        let worst = m
            .data()
            .iter()
            .map(|p| (p[0] - 1.0).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "s={s}: {worst}");
    }
}

#[test]
fn single_bright_pixel_matches_closed_form() {
    // One lit pixel j: Ed(n) = L·Ω_j·max(0, n·ω_j)/π, Es(r) = L·Ω_j·(s+1)/(2π)·max(0, r·ω_j)^s exactly.
    for shape in [
        MapShape::angular(64),
        MapShape::equirect(32),
        MapShape::cube(16),
    ] {
        let (i, j) = (shape.width / 3, shape.height / 3 + 1);
        let mut map = EnvMap::constant(shape, [0.0; 3]);
        let l = [1000.0f32, 500.0, 250.0];
        map.data_mut()[j * shape.width + i] = l;
        let omega = shape.solid_angle(i, j);
        let w = shape.sample_dir(i, j);
        let out = MapShape::equirect(24);
        let lobes = [0.0, 1.0, 7.5, 60.0, 160.0];
        let maps = run(&map, out, &lobes, 1);
        for (s, m) in all_maps(&maps) {
            for jj in 0..out.height {
                for ii in 0..out.width {
                    let r = out.pixel_dir(ii, jj);
                    let c = r.dot(w);
                    let lobe = if c <= 0.0 {
                        0.0
                    } else if s == 0.0 {
                        1.0
                    } else {
                        c.powf(s)
                    };
                    let norm = (s + 1.0) / (2.0 * std::f64::consts::PI);
                    for ch in 0..3 {
                        let want = l[ch] as f64 * omega * norm * lobe;
                        let got = m.data()[jj * out.width + ii][ch] as f64;
                        let tol = 1e-5 * want.abs() + 1e-6 * l[ch] as f64 * omega * norm;
                        assert!(
                            (got - want).abs() <= tol,
                            "{:?} s={s} ({ii},{jj}) ch{ch}: {got} vs {want}",
                            shape.layout
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn linear_in_z_gives_closed_form() {
    // L = a + b·z ⇒ Ed(n) = a + ⅔·b·n_z and Es_s(r) = a + b·r_z·(s+1)/(s+2).
    let (a, b) = (1.0f64, 0.5f64);
    for input in [
        MapShape::cube(96),
        MapShape::equirect(192),
        MapShape::angular(256),
    ] {
        let map = EnvMap::from_fn(input, |d| [(a + b * d.z) as f32; 3]);
        let out = MapShape::angular(24);
        let lobes = [2.0, 10.0, 20.0];
        let maps = run(&map, out, &lobes, 2);
        for (s, m) in all_maps(&maps) {
            let factor = (s + 1.0) / (s + 2.0);
            for jj in 0..out.height {
                for ii in 0..out.width {
                    if !out.is_valid(ii, jj) {
                        continue;
                    }
                    let r = out.pixel_dir(ii, jj);
                    let want = a + b * r.z * factor;
                    let got = m.data()[jj * out.width + ii][0] as f64;
                    assert!(
                        (got - want).abs() < 1.5e-4 * (a + b),
                        "{:?} s={s} r={r}: {got} vs {want}",
                        input.layout
                    );
                }
            }
        }
    }
}

#[test]
fn rotation_about_z_by_a_grid_step_is_a_permutation() {
    // Rotating an equirect input by 90° about z shifts its columns by W/4; the equirect output must
    // shift the same way (same node set, so equal up to f32 summation order).
    let input = fixture("hall.exr").resample(
        MapShape::equirect(64),
        None,
        Default::default(),
        Default::default(),
    );
    let (w, h) = (input.shape().width, input.shape().height);
    let mut rotated = input.clone();
    for j in 0..h {
        for i in 0..w {
            rotated.data_mut()[j * w + (i + w / 4) % w] = input.data()[j * w + i];
        }
    }
    let out = MapShape::equirect(16);
    let lobes = [5.0, 60.0];
    let a = run(&input, out, &lobes, 1);
    let b = run(&rotated, out, &lobes, 1);
    let ow = out.width;
    for ((_, ma), (s, mb)) in all_maps(&a).into_iter().zip(all_maps(&b)) {
        for j in 0..out.height {
            for i in 0..ow {
                let x = ma.data()[j * ow + i];
                let y = mb.data()[j * ow + (i + ow / 4) % ow];
                for c in 0..3 {
                    assert!(
                        (x[c] - y[c]).abs() <= 2e-5 * x[c].abs().max(1e-3),
                        "s={s} ({i},{j}): {x:?} vs {y:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn general_rotation_equivariance() {
    // A smooth environment rotated by an arbitrary R: E'(r) = E(Rᵀr), within the quadrature tolerance.
    let rot = glam::DMat3::from_axis_angle(DVec3::new(0.3, -0.5, 0.8).normalize(), 1.1);
    let f = |d: DVec3| [(1.0 + 0.6 * d.x + 0.3 * d.z * d.z + 0.2 * (3.0 * d.y).sin()) as f32; 3];
    let input = MapShape::cube(96);
    let m0 = EnvMap::from_fn(input, f);
    let m1 = EnvMap::from_fn(input, |d| f(rot.transpose() * d));
    let out = MapShape::equirect(12);
    let a = run(&m0, out, &[8.0], 2);
    let b = run(&m1, out, &[8.0], 2);
    for ((_, ma), (s, mb)) in all_maps(&a).into_iter().zip(all_maps(&b)) {
        for j in 0..out.height {
            for i in 0..out.width {
                let r = out.pixel_dir(i, j);
                let got = mb.data()[j * out.width + i][0];
                let want = ma.sample(rot.transpose() * r)[0];
                // bilinear lookup of a 24×12 map adds up to ~1e-2 of interpolation error
                assert!((got - want).abs() < 2e-2, "s={s} r={r}: {got} vs {want}");
            }
        }
    }
}

#[test]
fn f32_kernel_matches_f64_reference_on_real_fixture() {
    // "sky" has a sun of ~2·10⁴ against a sky of ~1: the hardest case for f32 accumulation.
    for name in ["sky.exr", "hall.exr"] {
        let map = fixture(name);
        let out = MapShape::angular(16);
        let lobes = [1.0, 20.0, 160.0, 0.5];
        let fast = run(&map, out, &lobes, 1);
        let slow = reference(&map, out, &lobes, 1);
        let mut worst = 0.0f64;
        for ((s, a), (_, b)) in all_maps(&fast).into_iter().zip(all_maps(&slow)) {
            for (p, (x, y)) in a.data().iter().zip(b.data()).enumerate() {
                if !out.is_valid(p % out.width, p / out.width) {
                    continue;
                }
                for c in 0..3 {
                    let rel =
                        ((x[c] as f64) - (y[c] as f64)).abs() / (y[c] as f64).abs().max(1e-12);
                    worst = worst.max(rel);
                    assert!(
                        rel <= 1e-4,
                        "{name} s={s} pixel {p} ch {c}: {} vs {}",
                        x[c],
                        y[c]
                    );
                }
            }
        }
        eprintln!("{name}: worst relative f32/f64 difference {worst:.2e}");
    }
}

#[test]
fn narrow_lobes_match_f64_reference() {
    // s ≥ 1000: the plain f32 cosine would be s·6e-8 off after the power (3.7e-4 at s = 10⁴ on this
    // map); the accurate passes take log₂ c from ½|r − ω|². Metric as the fast method's (relative
    // to |exact| + 1 % of the map's mean), mixed with ordinary lobes to check the pass layout.
    let map = fixture("studio.exr");
    let out = MapShape::cube(6);
    let lobes = [1000.0, 20.0, 5000.0, 10000.0, 300.0, 2500.0, 60.0];
    let fast = run(&map, out, &lobes, 1);
    let slow = reference(&map, out, &lobes, 1);
    for ((s, a), (_, b)) in all_maps(&fast).into_iter().zip(all_maps(&slow)) {
        let mean = b
            .data()
            .iter()
            .map(|v| (v[0] + v[1] + v[2]) as f64)
            .sum::<f64>()
            / (3 * b.data().len()) as f64;
        let mut worst = 0.0f64;
        for (x, y) in a.data().iter().zip(b.data()) {
            for c in 0..3 {
                let e = (x[c] as f64 - y[c] as f64).abs() / ((y[c] as f64).abs() + 0.01 * mean);
                worst = worst.max(e);
            }
        }
        assert!(worst < 2e-5, "s = {s}: {worst:.2e}");
    }
}

#[test]
fn every_isa_agrees() {
    let map = fixture("studio.exr");
    let out = MapShape::cube(8);
    let mut results = vec![];
    for isa in [Isa::Portable, Isa::Avx2, Isa::Avx512] {
        if !isa.supported() {
            continue;
        }
        let mut o = ConvolveOptions::new(out, vec![3.0, 40.0]);
        o.isa = Some(isa);
        results.push(
            convolve(&map, &o, &|_, _| {}, &AtomicBool::new(false))
                .unwrap()
                .maps,
        );
    }
    for r in &results[1..] {
        for ((_, a), (_, b)) in all_maps(&results[0]).into_iter().zip(all_maps(r)) {
            for (x, y) in a.data().iter().zip(b.data()) {
                for c in 0..3 {
                    assert!((x[c] - y[c]).abs() <= 1e-5 * x[c].abs().max(1e-6));
                }
            }
        }
    }
}

#[test]
fn more_than_eight_lobes_take_several_passes() {
    let map = fixture("venice.exr").resample(
        MapShape::equirect(32),
        None,
        Default::default(),
        Default::default(),
    );
    let lobes: Vec<f64> = (0..11).map(|k| 1.0 + 15.0 * k as f64).collect();
    let out = MapShape::angular(8);
    let fast = run(&map, out, &lobes, 1);
    let slow = reference(&map, out, &lobes, 1);
    assert_eq!(fast.specular.len(), 11);
    for ((_, a), (_, b)) in all_maps(&fast).into_iter().zip(all_maps(&slow)) {
        for (x, y) in a.data().iter().zip(b.data()) {
            assert!((x[1] - y[1]).abs() <= 1e-4 * y[1].abs().max(1e-9));
        }
    }
}

#[test]
fn aliasing_is_detected_and_supersampling_reduces_it() {
    let input = EnvMap::constant(MapShape::equirect(16), [1.0; 3]);
    let mut o = ConvolveOptions::new(MapShape::angular(8), vec![500.0]);
    let r1 = convolve(&input, &o, &|_, _| {}, &AtomicBool::new(false))
        .unwrap()
        .report;
    let q1 = &r1.quadrature[1];
    assert!(
        q1.warning.is_some(),
        "s=500 on a 32×16 input must warn: {q1:?}"
    );
    o.supersample = 8;
    let r8 = convolve(&input, &o, &|_, _| {}, &AtomicBool::new(false))
        .unwrap()
        .report;
    assert!(
        r8.quadrature[1].max_error < q1.max_error / 4.0,
        "{} vs {}",
        r8.quadrature[1].max_error,
        q1.max_error
    );
    assert!(
        r1.quadrature[0].max_error < q1.max_error / 10.0,
        "the irradiance lobe is wide: {:?}",
        r1.quadrature[0]
    );
}

#[test]
fn cancellation_returns_an_error() {
    let map = EnvMap::constant(MapShape::angular(32), [1.0; 3]);
    let o = ConvolveOptions::new(MapShape::angular(32), vec![10.0]);
    let res = convolve(&map, &o, &|_, _| {}, &AtomicBool::new(true));
    assert!(matches!(res, Err(ConvolveError::Cancelled)));
    let mut o2 = o.clone();
    o2.method = Method::Reference;
    assert!(matches!(
        convolve(&map, &o2, &|_, _| {}, &AtomicBool::new(true)),
        Err(ConvolveError::Cancelled)
    ));
}

#[test]
fn invalid_options_are_errors() {
    let map = EnvMap::constant(MapShape::angular(8), [1.0; 3]);
    for s in [-1.0, f64::NAN, f64::INFINITY] {
        let o = ConvolveOptions::new(MapShape::angular(8), vec![s]);
        assert!(matches!(
            convolve(&map, &o, &|_, _| {}, &AtomicBool::new(false)),
            Err(ConvolveError::Invalid(_))
        ));
    }
}

#[test]
fn shading_white_furnace() {
    // Paper Eq. 4 with a constant environment: Lo = (kd·ao + ks)·L for every normal and reflection.
    let input = EnvMap::constant(MapShape::cube(64), [2.0; 3]);
    let maps = run(&input, MapShape::equirect(16), &[20.0], 2);
    let (kd, ks) = ([0.6f32, 0.5, 0.4], [0.4f32, 0.5, 0.6]);
    for k in 0..50 {
        let t = k as f64 * 0.37;
        let n = DVec3::new(t.cos(), t.sin(), (t * 0.7).cos()).normalize();
        let wr = DVec3::new((t * 1.3).sin(), (t * 0.4).cos(), t.sin()).normalize();
        let lo = maps.shade(0, kd, ks, 1.0, n, wr);
        for c in 0..3 {
            assert!((lo[c] - 2.0 * (kd[c] + ks[c])).abs() < 2e-4, "{lo:?}");
        }
        let lo = maps.shade(0, kd, ks, 0.5, n, wr);
        assert!((lo[0] - 2.0 * (0.5 * kd[0] + ks[0])).abs() < 2e-4);
    }
}
