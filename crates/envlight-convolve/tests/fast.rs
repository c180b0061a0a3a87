//! `Method::Fast` against the f64 reference (the definition summed pair by pair) on real fixtures and
//! adversarial maps, for every input × output layout pair, s ∈ {0, 0.5, 1, 60, 1000, 5000} and the
//! irradiance, at tolerances 1e-2, 1e-3, 1e-4: the measured error in the tolerance metric
//! |fast − ref| / (|ref| + 0.01·mean|ref|) must be ≤ T in every case. The reference is f64 (for the
//! step lobe s = 0 the exact method, see below). Also: each strategy is exercised (harmonics forced, caps for narrow lobes,
//! direct for s = 0.5), the white furnace, the a-priori bounds hold, spot-check reporting, and
//! invalid tolerances.

use envlight_convolve::{convolve, reference, ConvolveOptions, Method};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{EnvMap, Frame, Layout, MapShape, ReflectionMaps};
use glam::DVec3;
use std::path::Path;
use std::sync::atomic::AtomicBool;

const SHININESS: [f64; 6] = [0.0, 0.5, 1.0, 60.0, 1000.0, 5000.0];

fn fixture(name: &str) -> EnvMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../fixtures/hdri/{name}.exr"));
    read_map(&p, &ReadOptions::default()).expect("fixture").map
}

fn input_shape(layout: Layout) -> MapShape {
    match layout {
        Layout::Angular => MapShape::angular(48),
        Layout::Equirect => MapShape::equirect(24),
        Layout::Cube => MapShape::cube(12),
    }
}

fn output_shape(layout: Layout) -> MapShape {
    match layout {
        Layout::Angular => MapShape::angular(20),
        Layout::Equirect => MapShape::equirect(10),
        Layout::Cube => MapShape::cube(7),
    }
}

fn from_fn(shape: MapShape, f: impl Fn(usize, usize, DVec3) -> [f32; 3]) -> EnvMap {
    let mut m = EnvMap::constant(shape, [0.0; 3]);
    for j in 0..shape.height {
        for i in 0..shape.width {
            if shape.is_valid(i, j) {
                m.data_mut()[j * shape.width + i] = f(i, j, shape.pixel_dir(i, j));
            }
        }
    }
    m
}

/// The adversarial maps and two real fixtures, on `shape`.
fn maps(shape: MapShape) -> Vec<(&'static str, EnvMap)> {
    let esplanade = fixture("esplanade").resample(shape, None, Frame::Z_UP, Frame::Z_UP);
    let venice = fixture("venice").resample(shape, None, Frame::Z_UP, Frame::Z_UP);
    // The valid pixel nearest a direction away from every layout's seams.
    let target = DVec3::new(0.3, -0.5, 0.6).normalize();
    let (si, sj) = shape.nearest_pixel(target);
    let pixel = (4.0 * std::f64::consts::PI / shape.pixel_count() as f64).sqrt();
    vec![
        ("esplanade (real sun)", esplanade),
        ("venice", venice),
        (
            "single 1e5 pixel on black",
            from_fn(shape, |i, j, _| {
                if (i, j) == (si, sj) {
                    [1e5; 3]
                } else {
                    [0.0; 3]
                }
            }),
        ),
        (
            "checkerboard at Nyquist",
            from_fn(shape, |i, j, _| {
                if (i + j) % 2 == 0 {
                    [1.0, 0.5, 0.25]
                } else {
                    [0.0; 3]
                }
            }),
        ),
        (
            "thin bright line",
            from_fn(shape, |_, _, d| {
                if d.dot(DVec3::new(0.6, 0.0, 0.8)).abs() < 0.5 * pixel {
                    [100.0, 80.0, 60.0]
                } else {
                    [0.0; 3]
                }
            }),
        ),
        (
            "zero except near the horizon",
            from_fn(shape, |_, _, d| {
                if d.z.abs() < 0.1 {
                    [2.0, 1.0, 0.5]
                } else {
                    [0.0; 3]
                }
            }),
        ),
    ]
}

fn all_maps(m: &ReflectionMaps) -> Vec<&EnvMap> {
    std::iter::once(&m.irradiance)
        .chain(m.specular.iter().map(|l| &l.map))
        .collect()
}

/// Largest |a − b| / (|b| + 0.01·mean|b|) over valid pixels and channels.
fn metric(a: &EnvMap, b: &EnvMap) -> f64 {
    let s = b.shape();
    let (mut mean, mut n) = (0.0f64, 0.0f64);
    for j in 0..s.height {
        for i in 0..s.width {
            if s.is_valid(i, j) {
                mean += b.data()[j * s.width + i]
                    .iter()
                    .map(|v| v.abs() as f64)
                    .sum::<f64>();
                n += 3.0;
            }
        }
    }
    mean /= n;
    let mut err = 0.0f64;
    for j in 0..s.height {
        for i in 0..s.width {
            if s.is_valid(i, j) {
                let (x, y) = (a.data()[j * s.width + i], b.data()[j * s.width + i]);
                for c in 0..3 {
                    let d = (x[c] as f64 - y[c] as f64).abs();
                    if d > 0.0 {
                        err = err.max(d / (y[c].abs() as f64 + 0.01 * mean));
                    }
                }
            }
        }
    }
    err
}

fn fast(
    map: &EnvMap,
    out: MapShape,
    shin: &[f64],
    tol: f64,
    prefer_harmonics: bool,
) -> envlight_convolve::Convolved {
    let mut o = ConvolveOptions::new(out, shin.to_vec());
    o.method = Method::Fast;
    o.tolerance = tol;
    o.prefer_harmonics = prefer_harmonics;
    o.quadrature_probes = 0;
    convolve(map, &o, &|_, _| {}, &AtomicBool::new(false)).expect("fast convolution")
}

const LAYOUTS: [Layout; 3] = [Layout::Angular, Layout::Equirect, Layout::Cube];

#[test]
fn fast_matches_reference_within_tolerance_everywhere() {
    let mut worst = 0.0f64;
    let mut strategies = std::collections::BTreeMap::<&str, usize>::new();
    for &li in &LAYOUTS {
        let ishape = input_shape(li);
        for (name, map) in maps(ishape) {
            for &lo in &LAYOUTS {
                let oshape = output_shape(lo);
                let r = reference(&map, oshape, &SHININESS, 1);
                // s = 0 is a step at r·ω = 0: for nodes exactly on r's horizon (symmetric grids have
                // them) rounding decides, so its oracle is the exact method, whose f32 cosines the
                // tree shares; every other lobe is checked against the f64 reference.
                let mut eo = ConvolveOptions::new(oshape, vec![0.0]);
                eo.quadrature_probes = 0;
                let e0 = convolve(&map, &eo, &|_, _| {}, &AtomicBool::new(false)).expect("exact");
                for tol in [1e-2, 1e-3, 1e-4] {
                    let f = fast(&map, oshape, &SHININESS, tol, false);
                    let rep = f.report.fast.as_ref().expect("fast report");
                    for (k, (a, b)) in all_maps(&f.maps).into_iter().zip(all_maps(&r)).enumerate() {
                        let b = if k == 1 { &e0.maps.specular[0].map } else { b };
                        let e = metric(a, b);
                        let plan = &rep.lobes[k];
                        *strategies.entry(plan.strategy).or_default() += 1;
                        assert!(
                            e <= tol,
                            "{name}: {li} → {lo}, lobe {:?} ({}), T = {tol}: measured {e:.3e}",
                            plan.lobe,
                            plan.strategy
                        );
                        assert!(plan.bound_metric <= tol, "bound {} > T", plan.bound_metric);
                        worst = worst.max(e / tol);
                    }
                    let sc = rep.spot_check.as_ref().expect("spot check");
                    assert!(sc.max_error_all <= tol);
                }
            }
        }
    }
    eprintln!("fast vs reference: worst error / tolerance = {worst:.3}; strategies {strategies:?}");
    // Every strategy but harmonics appears here (harmonics are forced in the next test).
    for s in ["tree", "cap", "direct"] {
        assert!(
            strategies.contains_key(s),
            "strategy {s} never chosen: {strategies:?}"
        );
    }
}

#[test]
fn harmonics_match_reference_within_tolerance() {
    // Harmonics forced for every lobe they can bound (s ≥ 3), bigger inputs so that they matter.
    let shin = [5.0, 60.0, 300.0];
    let mut used = 0;
    for &li in &LAYOUTS {
        let ishape = match li {
            Layout::Angular => MapShape::angular(64),
            Layout::Equirect => MapShape::equirect(32),
            Layout::Cube => MapShape::cube(16),
        };
        let all = maps(ishape);
        for (name, map) in all.iter().filter(|(n, _)| {
            n.starts_with("esplanade") || n.starts_with("checker") || n.starts_with("single")
        }) {
            for &lo in &LAYOUTS {
                let oshape = output_shape(lo);
                let r = reference(map, oshape, &shin, 1);
                for tol in [1e-4] {
                    let f = fast(map, oshape, &shin, tol, true);
                    let rep = f.report.fast.as_ref().expect("fast report");
                    for (k, (a, b)) in all_maps(&f.maps).into_iter().zip(all_maps(&r)).enumerate() {
                        let e = metric(a, b);
                        let plan = &rep.lobes[k];
                        if plan.strategy == "harmonics" {
                            used += 1;
                            let [t, si, so] = plan.parts.expect("parts");
                            assert!((t + si + so - plan.bound).abs() <= 1e-12 * plan.bound);
                        }
                        assert!(
                            e <= tol,
                            "{name}: {li} → {lo}, lobe {:?} ({} L={:?}), T = {tol}: measured {e:.3e}, bound {:.3e}",
                            plan.lobe,
                            plan.strategy,
                            plan.l_max,
                            plan.bound_metric
                        );
                        assert!(plan.bound_metric <= tol);
                    }
                }
            }
        }
    }
    assert!(used >= 40, "harmonics used only {used} times");
}

#[test]
fn white_furnace_stays_one() {
    // A constant environment: the fast maps equal the exact method's (whose difference from 1 is the
    // point quadrature's own error, reported in maps.json) within 1e-5, and 1 within 1e-5 plus that.
    let map = EnvMap::constant(MapShape::equirect(128), [1.0; 3]);
    let shin = [0.0, 1.0, 2.0, 5.0, 20.0, 60.0];
    for &lo in &LAYOUTS {
        let f = fast(&map, output_shape(lo), &shin, 1e-4, false);
        let mut o = ConvolveOptions::new(output_shape(lo), shin.to_vec());
        o.quadrature_probes = 0;
        let e = convolve(&map, &o, &|_, _| {}, &AtomicBool::new(false)).expect("exact");
        for (k, (m, x)) in all_maps(&f.maps)
            .into_iter()
            .zip(all_maps(&e.maps))
            .enumerate()
        {
            let s = m.shape();
            for j in 0..s.height {
                for i in 0..s.width {
                    if s.is_valid(i, j) {
                        let p = j * s.width + i;
                        for c in 0..3 {
                            let (v, w) = (m.data()[p][c] as f64, x.data()[p][c] as f64);
                            assert!((v - w).abs() <= 1e-5, "{lo} lobe {k}: fast {v}, exact {w}");
                            assert!(
                                (v - 1.0).abs() <= 1e-5 + (w - 1.0).abs(),
                                "{lo} lobe {k}: {v}"
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn tree_lobes_are_exact_to_rounding() {
    // The tree makes no approximation: irradiance, s = 0, 1, 2 agree with the f64 reference to the
    // f32 kernel's rounding (well below 1e-5 in the metric) on a map with a sun.
    let map = fixture("esplanade").resample(MapShape::angular(96), None, Frame::Z_UP, Frame::Z_UP);
    let shin = [0.0, 1.0, 2.0];
    let out = MapShape::angular(32);
    let f = fast(&map, out, &shin, 1e-4, false);
    let r = reference(&map, out, &shin, 1);
    for (a, b) in all_maps(&f.maps).into_iter().zip(all_maps(&r)) {
        assert!(metric(a, b) < 1e-5, "{}", metric(a, b));
    }
    let rep = f.report.fast.expect("report");
    assert!(rep
        .lobes
        .iter()
        .all(|l| l.strategy == "tree" && l.bound == 0.0));
    assert!(rep.tree_direct_nodes_per_output < map.shape().pixel_count() as f64 * 0.8);
}

#[test]
fn antipodal_outputs_follow_from_moments_exactly() {
    // Cube and equirect grids are antipodally symmetric: without s = 0 the tree sums only half of
    // the outputs and gets the others from max(0,t) − max(0,−t) = t, max(0,t)² + max(0,−t)² = t².
    // Against the f64 reference that must be as exact as the direct sums (metric < 1e-5), on a map
    // with a sun, and the tree must have visited half the horizon nodes per output.
    let map = fixture("esplanade").resample(MapShape::angular(96), None, Frame::Z_UP, Frame::Z_UP);
    let shin = [1.0, 2.0];
    for out in [MapShape::cube(12), MapShape::equirect(16)] {
        let f = fast(&map, out, &shin, 1e-4, false);
        let r = reference(&map, out, &shin, 1);
        for (a, b) in all_maps(&f.maps).into_iter().zip(all_maps(&r)) {
            assert!(metric(a, b) < 1e-5, "{:?}: {}", out.layout, metric(a, b));
        }
        let with_s0 = fast(&map, out, &[0.0, 1.0, 2.0], 1e-4, false);
        let (half, all) = (
            f.report.fast.expect("report").tree_direct_nodes_per_output,
            with_s0
                .report
                .fast
                .expect("report")
                .tree_direct_nodes_per_output,
        );
        assert!(
            (half / all - 0.5).abs() < 0.01,
            "{:?}: {half} vs {all}",
            out.layout
        );
    }
}

#[test]
fn supersampling_is_kept() {
    let map = fixture("sky").resample(MapShape::equirect(16), None, Frame::Z_UP, Frame::Z_UP);
    let shin = [1.0, 60.0, 1000.0];
    let out = MapShape::angular(16);
    let mut o = ConvolveOptions::new(out, shin.to_vec());
    o.method = Method::Fast;
    o.supersample = 3;
    let f = convolve(&map, &o, &|_, _| {}, &AtomicBool::new(false)).expect("fast");
    let r = reference(&map, out, &shin, 3);
    for (a, b) in all_maps(&f.maps).into_iter().zip(all_maps(&r)) {
        assert!(metric(a, b) <= 1e-4);
    }
    assert_eq!(f.report.input_nodes, 9 * f.report.input_pixels);
}

#[test]
fn black_map_and_bad_tolerance() {
    let map = EnvMap::constant(MapShape::equirect(8), [0.0; 3]);
    let f = fast(&map, MapShape::angular(8), &[60.0], 1e-4, false);
    assert!(f.maps.specular[0].map.data().iter().all(|v| *v == [0.0; 3]));
    for t in [0.0, 1e-9, 0.9, f64::NAN] {
        let mut o = ConvolveOptions::new(MapShape::angular(8), vec![1.0]);
        o.method = Method::Fast;
        o.tolerance = t;
        let e = convolve(&map, &o, &|_, _| {}, &AtomicBool::new(false));
        assert!(e.is_err(), "tolerance {t} accepted");
    }
}

#[test]
fn spot_check_is_seeded_and_reported() {
    let map = fixture("studio").resample(MapShape::angular(48), None, Frame::Z_UP, Frame::Z_UP);
    let out = MapShape::equirect(16);
    let run = |seed| {
        let mut o = ConvolveOptions::new(out, vec![20.0]);
        o.method = Method::Fast;
        o.spot_check = 40;
        o.seed = seed;
        convolve(&map, &o, &|_, _| {}, &AtomicBool::new(false))
            .expect("fast")
            .report
            .fast
            .expect("report")
            .spot_check
            .expect("spot check")
    };
    let (a, b) = (run(7), run(7));
    assert_eq!(a.pixels, 40);
    assert_eq!(a.max_error, b.max_error);
    assert!(a.max_error_all <= 1e-4);
}

#[test]
fn spot_check_over_every_pixel_equals_the_measured_error() {
    // With K ≥ the output's pixel count the spot check covers every pixel, so its per-lobe maximum
    // must equal the error measured against the f64 reference: to f32 output rounding (≤ 1.2e-7 in
    // the metric, 1e-6 allowed) for the narrow lobes it sums in f64 (chunk culling and integer
    // powers included: an integer and a non-integer s), to the f32 exact kernel's 1e-5 for the rest.
    let map = fixture("studio").resample(MapShape::angular(64), None, Frame::Z_UP, Frame::Z_UP);
    let out = MapShape::equirect(16);
    let shin = [20.0, 300.0, 1000.5, 5000.0];
    let r = reference(&map, out, &shin, 1);
    // The narrow lobes' sums leave out nodes whose total is ≤ 1e-3·T of the metric's 0.01·m: at a
    // loose tolerance that moves the measured error by up to 1e-3·T.
    for tol in [1e-4, 1e-2] {
        let mut o = ConvolveOptions::new(out, shin.to_vec());
        o.method = Method::Fast;
        o.tolerance = tol;
        o.quadrature_probes = 0;
        o.spot_check = 100_000;
        let f = convolve(&map, &o, &|_, _| {}, &AtomicBool::new(false)).expect("fast");
        let sc = f
            .report
            .fast
            .as_ref()
            .expect("report")
            .spot_check
            .clone()
            .expect("spot check");
        assert_eq!(sc.pixels, out.pixel_count());
        for (k, (a, b)) in all_maps(&f.maps).into_iter().zip(all_maps(&r)).enumerate() {
            let measured = metric(a, b);
            let narrow = k > 0 && shin[k - 1] > envlight_convolve::fast::F64_SHININESS;
            let allowed = if narrow { 1e-6 + 1e-3 * tol } else { 2e-5 };
            assert!(
                (sc.max_error[k] - measured).abs() <= allowed,
                "T {tol}: lobe {k}: spot check {:.3e}, measured {measured:.3e}",
                sc.max_error[k]
            );
        }
    }
}

/// The spot check shared out (`FastJob::spot_plan`, `gpu_api::spot_exact` over parts of its groups,
/// `finish_with_spot`) gives the same maps and report as the spot check run in one place, for any
/// split; wrong spot sums are caught (a 1 % error in one lobe at one pixel fails it).
#[test]
fn spot_check_shared_out_equals_the_spot_check_in_one_place() {
    use envlight_convolve::fast::gpu_api;
    use envlight_core::Lobe;
    let map = fixture("esplanade").resample(MapShape::angular(48), None, Frame::Z_UP, Frame::Z_UP);
    let mut opts = ConvolveOptions::new(MapShape::angular(24), vec![1.0, 20.0, 60.0, 160.0]);
    opts.method = Method::Fast;
    opts.spot_check = 100;
    let no = AtomicBool::new(false);
    // The open (tree) lobes filled from the exact method's maps, unnormalised.
    let mut eo = opts.clone();
    eo.method = Method::Exact;
    let ex = convolve(&map, &eo, &|_, _| {}, &no).expect("exact");
    let value = |lobe: Lobe, p: usize| -> [f64; 3] {
        let m = match lobe {
            Lobe::Irradiance => &ex.maps.irradiance,
            Lobe::Phong { shininess } => {
                let k = opts.shininess.iter().position(|&s| s == shininess).unwrap();
                &ex.maps.specular[k].map
            }
        };
        m.data()[p].map(|v| v as f64 / lobe.norm())
    };
    let run = |parts: Option<Vec<std::ops::Range<usize>>>, tamper: bool| {
        let job = gpu_api::plan(&map, &opts, &no).expect("plan");
        let open = job.exact_lobes();
        let exact = |i: usize, p: usize| value(open[i], p);
        match parts {
            None => job.finish(exact, 0.0, "test", &no),
            Some(parts) => {
                let sp = job.spot_plan();
                let mut sums: Vec<Vec<[f64; 3]>> = Vec::new();
                for r in parts {
                    sums.extend(gpu_api::spot_exact(&map, &opts, &sp, r, &no).expect("spot"));
                }
                if tamper {
                    sums[3][2][1] *= 1.01;
                }
                job.finish_with_spot(exact, 0.0, "test", Some((sp, sums)), &no)
            }
        }
    };
    let one = run(None, false).expect("one place");
    let groups = {
        let job = gpu_api::plan(&map, &opts, &no).expect("plan");
        job.spot_plan().groups()
    };
    assert!(groups >= 3, "{groups} groups");
    let bits = |c: &envlight_convolve::Convolved| -> Vec<Vec<u32>> {
        all_maps(&c.maps)
            .iter()
            .map(|m| m.data().iter().flatten().map(|v| v.to_bits()).collect())
            .collect()
    };
    let spot = |c: &envlight_convolve::Convolved| {
        serde_json::to_string(&c.report.fast.as_ref().unwrap().spot_check).unwrap()
    };
    for parts in [
        std::iter::once(0..groups).collect(),
        vec![0..1, 1..groups],
        vec![0..2, 2..3, 3..groups],
    ] {
        let shared = run(Some(parts.clone()), false).expect("shared");
        assert_eq!(bits(&shared), bits(&one), "{parts:?}");
        assert_eq!(spot(&shared), spot(&one), "{parts:?}");
    }
    let one_max = one
        .report
        .fast
        .as_ref()
        .unwrap()
        .spot_check
        .as_ref()
        .unwrap()
        .max_error_all;
    match run(Some(std::iter::once(0..groups).collect()), true) {
        Err(_) => {}
        Ok(c) => {
            let m = c.report.fast.unwrap().spot_check.unwrap().max_error[2];
            panic!("a 1 % error in the spot sums passed: {m} (untampered max {one_max})");
        }
    }
    // A plan from another job is refused.
    let job = gpu_api::plan(&map, &opts, &no).expect("plan");
    let sp = job.spot_plan();
    assert!(gpu_api::spot_exact(&map, &opts, &sp, 0..groups + 1, &no).is_err());
}
