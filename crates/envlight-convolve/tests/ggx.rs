//! Exact GGX prefiltering against closed forms, the f64 oracle and an independent Monte Carlo of the
//! same integral; the DFG term against its mirror limit and a Monte Carlo estimate.

mod engine_mc;

use envlight_convolve::ggx::{self, GgxOptions};
use envlight_convolve::nodes::InputNodes;
use envlight_core::{EnvMap, Frame, MapShape};
use glam::DVec3;
use std::f64::consts::PI;
use std::sync::atomic::AtomicBool;

fn run(map: &EnvMap, roughness: &[f64], out: MapShape, frame: Frame, ss: usize) -> ggx::GgxChain {
    let opts = GgxOptions {
        roughness: roughness.to_vec(),
        shapes: vec![out; roughness.len()],
        frame,
        supersample: ss,
        quadrature_probes: usize::MAX,
    };
    ggx::prefilter(map, &opts, &|_, _| {}, &AtomicBool::new(false)).expect("valid options")
}

/// Walter et al. 2007's form of D, written apart from the module's: α²/(π cos⁴θ (α² + tan²θ)²).
fn walter_d(a: f64, cos_h: f64) -> f64 {
    let c2 = cos_h * cos_h;
    let t2 = (1.0 - c2) / c2;
    a * a / (PI * c2 * c2 * (a * a + t2).powi(2))
}

#[test]
fn white_furnace() {
    // A constant environment comes back constant, within the quadrature error the module reports.
    let map = EnvMap::constant(MapShape::equirect(64), [2.0, 1.0, 0.5]);
    let chain = run(
        &map,
        &[0.0, 0.3, 0.6, 1.0],
        MapShape::cube(6),
        Frame::Y_UP,
        4,
    );
    for (lvl, rep) in chain.levels.iter().zip(&chain.report.levels) {
        assert!(rep.quadrature_error < 1e-3, "{rep:?}");
        for p in lvl.map.data() {
            for (c, want) in [2.0f32, 1.0, 0.5].iter().enumerate() {
                let rel = (p[c] / want - 1.0).abs() as f64;
                // The probes sample the quadrature error; other texels may sit a little off it.
                assert!(
                    rel < 2.0 * rep.quadrature_error + 2e-5,
                    "r={} {p:?} {rep:?}",
                    lvl.roughness
                );
            }
        }
    }
}

#[test]
fn delta_light_matches_closed_form_lobe() {
    // One bright pixel: P(r) = L·Ω·D(h)·max(0, r·ω)/W exactly (one node, supersample 1).
    let shape = MapShape::equirect(32);
    let (i0, j0) = (20, 9);
    let mut map = EnvMap::constant(shape, [0.0; 3]);
    map.data_mut()[j0 * shape.width + i0] = [1000.0, 500.0, 250.0];
    let omega = shape.solid_angle(i0, j0);
    let w_dir = shape.sample_dir(i0, j0);
    let out = MapShape::cube(12);
    for &r in &[0.15, 0.4, 0.75, 1.0] {
        let chain = run(&map, &[r], out, Frame::Z_UP, 1);
        let a = ggx::alpha(r);
        let w = ggx::lobe_integral(a);
        let mut peak = 0.0f64;
        let mut worst = 0.0f64;
        for j in 0..out.height {
            for i in 0..out.width {
                let d = out.pixel_dir(i, j);
                let c = d.dot(w_dir);
                let want = if c > 0.0 {
                    let h = (d + w_dir).normalize();
                    1000.0 * omega * walter_d(a, d.dot(h)) * c / w
                } else {
                    0.0
                };
                let got = chain.levels[0].map.data()[j * out.width + i][0] as f64;
                peak = peak.max(want);
                worst = worst.max((got - want).abs() / want.max(1e-30).max(1e-6 * peak));
            }
        }
        // f32 kernel: the q form keeps ~10 ulp even at the peak of narrow lobes.
        assert!(worst < 2e-5, "roughness {r}: relative error {worst}");
    }
}

#[test]
fn f32_kernel_matches_f64_oracle_on_a_real_hdri() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/hdri/venice.exr"
    );
    let loaded = envlight_core::io::read_map(std::path::Path::new(path), &Default::default())
        .expect("fixture");
    let map = loaded
        .map
        .resample(MapShape::equirect(48), None, Frame::Z_UP, Frame::Z_UP);
    let out = MapShape::cube(5);
    let rough = [0.2, 0.5, 1.0];
    let chain = run(&map, &rough, out, Frame::Y_UP, 2);
    let nodes = envlight_convolve::input_nodes(&map, 2, 16);
    let m = Frame::Y_UP.to_world();
    for (k, &r) in rough.iter().enumerate() {
        let mut worst = 0.0f64;
        let mean = chain.levels[k].map.stats().mean[1] as f64;
        for j in 0..out.height {
            for i in 0..out.width {
                let want = ggx::reference_at(&nodes, r, m * out.pixel_dir(i, j));
                let got = chain.levels[k].map.data()[j * out.width + i];
                for c in 0..3 {
                    let e = (got[c] as f64 - want[c]).abs() / want[c].abs().max(1e-3 * mean);
                    worst = worst.max(e);
                }
            }
        }
        assert!(worst < 2e-5, "roughness {r}: f32 vs f64 {worst}");
    }
}

#[test]
fn exact_matches_independent_monte_carlo() {
    // A piecewise-constant cube map with random texels (and a bright patch) is the integrand both
    // methods see: the exact sum with 8×8 nodes per texel, and an unbiased importance-sampling
    // estimate ∫ L K dω ≈ (1/N) Σ 4 L(l) (r·l)/W with l from the GGX half-vector distribution and L by
    // nearest-texel lookup. Test: |exact − MC| ≤ 4.5 σ̂/√N + (quadrature error)·max L per channel and
    // probe. 3 roughness × 6 probes × 3 channels = 54 two-sided tests at z = 4.5 (p = 6.8e-6 each):
    // family-wise false-alarm rate ≤ 3.7e-4 by Bonferroni. The seed is fixed, so the run is repeatable.
    let shape = MapShape::cube(16);
    let mut rng = engine_mc::SplitMix(7);
    let mut map = EnvMap::from_fn(shape, |_| {
        [rng.f64() as f32, rng.f64() as f32, rng.f64() as f32]
    });
    for (i, j) in [(3, 40), (4, 40), (3, 41), (4, 41)] {
        map.data_mut()[j * shape.width + i] = [40.0, 30.0, 20.0];
    }
    let probes: Vec<DVec3> = (0..6)
        .map(|k| shape.pixel_dir(3 + k, 40 + 3 * k).normalize())
        .collect();
    let nodes = envlight_convolve::input_nodes(&map, 8, 16);
    let n = 1 << 18;
    for &r in &[0.35, 0.6, 1.0] {
        let a = ggx::alpha(r);
        let w = ggx::lobe_integral(a);
        let qerr = furnace_error(&nodes, r, &probes);
        for (p, &dir) in probes.iter().enumerate() {
            let exact = ggx::reference_at(&nodes, r, dir);
            let (mut s, mut s2) = ([0.0f64; 3], [0.0f64; 3]);
            for _ in 0..n {
                let l = engine_mc::sample_ggx_reflection(dir, a, rng.f64(), rng.f64());
                let c = l.dot(dir);
                if c <= 0.0 {
                    continue;
                }
                let (i, j) = shape.nearest_pixel(l);
                let lv = map.data()[j * shape.width + i];
                for ch in 0..3 {
                    let f = 4.0 * lv[ch] as f64 * c / w;
                    s[ch] += f;
                    s2[ch] += f * f;
                }
            }
            for ch in 0..3 {
                let mean = s[ch] / n as f64;
                let var = (s2[ch] / n as f64 - mean * mean).max(0.0);
                let se = (var / n as f64).sqrt();
                let tol = 4.5 * se + qerr * 40.0;
                assert!(
                    (exact[ch] - mean).abs() <= tol,
                    "roughness {r} probe {p} ch {ch}: exact {} MC {mean} ± {se}",
                    exact[ch]
                );
            }
        }
    }
}

/// max |Σ_j Ω_j lobe(r·ω_j) − 1| at `dirs`.
fn furnace_error(nodes: &InputNodes, r: f64, dirs: &[DVec3]) -> f64 {
    let a = ggx::alpha(r);
    dirs.iter()
        .map(|d| {
            let s: f64 = nodes
                .dirs
                .iter()
                .zip(&nodes.weights)
                .map(|(w, om)| ggx::lobe(a, d.dot(*w)) * om)
                .sum();
            (s - 1.0).abs()
        })
        .fold(0.0, f64::max)
}

#[test]
fn engine_mc_prefilter_converges_to_exact() {
    // The engines' estimator (Σ L(l)(n·l)/Σ(n·l), 1024 Hammersley samples, no mip filtering) is
    // consistent: on a smooth environment it lands close to the exact map, and the mip-filtered
    // variant used in the README table stays within a few percent there.
    let map = EnvMap::from_fn(MapShape::equirect(64), |d| {
        let s = (6.0 * (d.dot(DVec3::new(0.6, 0.0, 0.8)) - 1.0)).exp() as f32;
        [1.0 + 0.5 * d.z as f32 + 4.0 * s, 1.0 + 2.0 * s, 1.0]
    });
    let out = MapShape::cube(4);
    for &r in &[0.3, 0.6, 1.0] {
        let exact = run(&map, &[r], out, Frame::Z_UP, 2).levels.remove(0).map;
        let cube = engine_mc::MipCube::new(&map, 64);
        for (filtered, tol) in [(false, 0.02), (true, 0.05)] {
            let mc = engine_mc::prefilter(&cube, out, Frame::Z_UP, r, 1024, filtered);
            let e = engine_mc::rel_error(&mc, &exact);
            assert!(e.max < tol, "roughness {r} filtered {filtered}: {e:?}");
        }
    }
}

#[test]
fn dfg_mirror_limit_and_monte_carlo() {
    // Roughness → 0: the BRDF is a mirror, so A = 1 − (1 − n·v)⁵ and B = (1 − n·v)⁵.
    for &nv in &[0.1, 0.5, 0.9, 1.0] {
        let (a, b) = ggx::dfg(nv, 1e-3, 256);
        let fc = (1.0f64 - nv).powi(5);
        assert!(
            (a - (1.0 - fc)).abs() < 1e-3 && (b - fc).abs() < 1e-3,
            "{nv}: {a} {b}"
        );
    }
    // Quadrature converged (256 vs 512 nodes; grazing lobes converge slowest) and agreeing with an independent estimate by GGX
    // importance sampling (Karis' LUT generator with the same visibility, 2^16 Hammersley samples:
    // its error is O(log²N / N) ≈ 2e-3 for these bounded integrands).
    for &nv in &[0.05, 0.3, 0.7, 1.0] {
        for &r in &[0.1, 0.5, 1.0] {
            let q = ggx::dfg(nv, r, 256);
            let q512 = ggx::dfg(nv, r, 512);
            assert!(
                (q.0 - q512.0).abs() < 1e-4 && (q.1 - q512.1).abs() < 1e-4,
                "{nv} {r}"
            );
            let m = engine_mc::dfg_mc(nv, r, 1 << 16);
            assert!(
                (q.0 - m.0).abs() < 3e-3 && (q.1 - m.1).abs() < 3e-3,
                "n·v {nv} roughness {r}: quadrature {q:?} vs MC {m:?}"
            );
            // Energy: A + B ≤ 1 (single scattering loses energy, most at high roughness).
            assert!(q.0 + q.1 <= 1.0 + 1e-9 && q.0 >= 0.0 && q.1 >= 0.0);
        }
    }
}
