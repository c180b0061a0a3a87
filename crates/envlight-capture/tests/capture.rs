//! Capture pipeline tests (paper §3.1) against closed forms and the simulator's truth.

use envlight_capture::eval::{
    brightest_light, irradiance_errors, light_near, map_errors, orientation_errors,
};
use envlight_capture::merge::{Accumulator, FrameRef, Projector};
use envlight_capture::pipeline::{capture, CaptureOptions};
use envlight_capture::simulate::{simulate, Scan, SimConfig};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{EnvMap, Frame, MapShape};
use glam::DVec3;
use std::path::Path;

fn fixture(name: &str) -> EnvMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/hdri")
        .join(name);
    read_map(&p, &ReadOptions::default()).unwrap().map
}

fn run(
    scan: &Scan,
    shape: MapShape,
    drift: bool,
    unknown: bool,
) -> envlight_capture::pipeline::CaptureOutput {
    let mut o = CaptureOptions::new(shape);
    o.drift = drift;
    o.ignore_exposures = unknown;
    o.fill_holes = true;
    capture(
        &scan.manifest,
        &scan.truth.response.inverse(),
        &|i| Ok(scan.frames[i].clone()),
        &o,
        &|| false,
        &|_, _, _| {},
    )
    .unwrap()
}

fn small(seed: u64) -> SimConfig {
    SimConfig {
        width: 320,
        height: 240,
        fps: 6.0,
        seed,
        ..SimConfig::default()
    }
}

/// Constant radiance, exact orientations: the merge must return the constant everywhere it saw
/// (the only errors are noise and 8-bit quantisation averaged over many observations).
#[test]
fn merge_of_a_constant_scene_is_the_constant() {
    let gt = EnvMap::constant(MapShape::equirect(32), [0.7, 0.7, 0.7]);
    let cfg = SimConfig {
        drift_deg: 0.0,
        calibration_error_deg: 0.0,
        imu_noise_deg: 0.0,
        ..small(3)
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let out = run(&scan, MapShape::angular(64), false, false);
    assert!(out.stats.coverage > 0.99, "coverage {}", out.stats.coverage);
    // Per-pixel deviations: the mean must be unbiased (quantisation and noise average out), the
    // spread that of a few dozen noisy 8-bit observations (σ ≈ 1–2 % each).
    let mut dev: Vec<f64> = out
        .map
        .data()
        .iter()
        .zip(out.coverage.data())
        .filter(|(_, c)| c[1] > 0.0)
        .flat_map(|(p, _)| {
            p.iter()
                .map(|v| (*v as f64 - 0.7) / 0.7)
                .collect::<Vec<_>>()
        })
        .collect();
    let mean = dev.iter().sum::<f64>() / dev.len() as f64;
    dev.iter_mut().for_each(|d| *d = d.abs());
    dev.sort_by(|a, b| a.total_cmp(b));
    let (p50, p99) = (dev[dev.len() / 2], dev[dev.len() * 99 / 100]);
    assert!(
        mean.abs() < 0.003 && p50 < 0.01 && p99 < 0.04,
        "mean {mean}, median |dev| {p50}, p99 {p99}"
    );
}

/// A small, very bright sun (10⁴ × the sky) must keep its energy and direction: saturated or
/// partial footprints may not bias it.
#[test]
fn small_bright_sun_keeps_energy_and_direction() {
    let sun = DVec3::new(0.3, 0.5, 0.6).normalize();
    let gt = EnvMap::from_fn(MapShape::equirect(512), |d| {
        if d.dot(sun) > 1f64.to_radians().cos() {
            [3e4; 3]
        } else {
            [0.5 + 0.3 * d.z as f32; 3]
        }
    });
    let cfg = SimConfig {
        drift_deg: 0.0,
        calibration_error_deg: 0.0,
        imu_noise_deg: 0.0,
        ..small(4)
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let shape = MapShape::angular(128);
    let truth = gt.resample(shape, None, Frame::Z_UP, Frame::Z_UP);
    let out = run(&scan, shape, false, false);
    let (d0, e0) = brightest_light(&truth, 5.0);
    let (d1, e1) = light_near(&out.map, d0, 5.0);
    assert!((e1 / e0 - 1.0).abs() < 0.03, "sun energy ratio {}", e1 / e0);
    assert!(
        d1.angle_between(d0).to_degrees() < 0.2,
        "sun direction off by {}°",
        d1.angle_between(d0).to_degrees()
    );
}

/// Robertson's calibration on the simulator's bracket recovers its true inverse response.
#[test]
fn robertson_recovers_the_simulated_response() {
    let gt = fixture("studio.exr");
    let scan = simulate(
        &gt,
        &SimConfig {
            duration_s: 2.0,
            ..small(5)
        },
        &|_, _| {},
    );
    let cal = scan.calibrate().unwrap();
    assert!(
        cal.response.converged,
        "did not converge in {} iterations",
        cal.response.iterations
    );
    let (med, max) = cal
        .response
        .error_vs(&scan.truth.response.inverse(), 32, 224);
    assert!(med < 0.02, "median error {med}, max {max}");
    // And the curve is monotone and normalised.
    for c in 0..3 {
        assert!((cal.response.inv(c, 128) - 1.0).abs() < 1e-6);
        assert!(cal.response.inverse[c].windows(2).all(|w| w[1] >= w[0]));
    }
}

/// The workers' partial planes sum to the same map whatever their number.
#[test]
fn merge_does_not_depend_on_the_worker_count() {
    let gt = fixture("venice.exr");
    let scan = simulate(
        &gt,
        &SimConfig {
            duration_s: 4.0,
            ..small(6)
        },
        &|_, _| {},
    );
    let proj = Projector::new(scan.camera(), &scan.truth.response.inverse());
    let shape = MapShape::angular(64);
    let maps: Vec<EnvMap> = [1, 3]
        .iter()
        .map(|&w| {
            let mut acc = Accumulator::new(shape, w);
            let refs: Vec<FrameRef> = scan
                .frames
                .iter()
                .enumerate()
                .map(|(i, rgb)| FrameRef {
                    rgb,
                    rotation: scan.manifest.rotation(i),
                    exposure: scan.manifest.frames[i].exposure().unwrap(),
                })
                .collect();
            for chunk in refs.chunks(5) {
                acc.add_batch(&proj, chunk);
            }
            acc.finish(false).0
        })
        .collect();
    for (a, b) in maps[0].data().iter().zip(maps[1].data()) {
        for c in 0..3 {
            assert!(
                (a[c] - b[c]).abs() <= 1e-5 * a[c].abs().max(1e-3),
                "{a:?} vs {b:?}"
            );
        }
    }
}

/// Drift: ≥ 5° injected; after feature-based correction the median orientation error over frames
/// is ≤ 0.3°, and the merged map improves.
#[test]
fn drift_correction_removes_injected_drift() {
    let gt = fixture("hall.exr");
    let cfg = SimConfig {
        drift_deg: 6.0,
        ..SimConfig::default()
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let injected = scan.truth.imu_error_deg.iter().copied().fold(0.0, f64::max);
    assert!(injected >= 5.0, "only {injected}° injected");
    let truth: Vec<_> = scan
        .truth
        .orientations
        .iter()
        .map(|q| q.to_dquat())
        .collect();
    let shape = MapShape::angular(128);
    let gt_out = gt.resample(shape, None, Frame::Z_UP, Frame::Z_UP);
    let raw = run(&scan, shape, false, false);
    let fixed = run(&scan, shape, true, false);
    let before = orientation_errors(&raw.rotations, &truth);
    let after = orientation_errors(&fixed.rotations, &truth);
    assert!(
        after.median_deg <= 0.3,
        "median residual {}° (before {}°)",
        after.median_deg,
        before.median_deg
    );
    let e_raw = map_errors(&raw.map, &gt_out, &raw.coverage, false);
    let e_fix = map_errors(&fixed.map, &gt_out, &fixed.coverage, false);
    assert!(
        e_fix.median_rel < 0.5 * e_raw.median_rel,
        "map error {} with vs {} without",
        e_fix.median_rel,
        e_raw.median_rel
    );
}

/// The full §3.1 targets on a real HDRI with a strong sun, with and without exposure times.
#[test]
fn reconstruction_meets_targets_on_a_sunny_hdri() {
    let gt = fixture("esplanade.exr");
    let scan = simulate(&gt, &SimConfig::default(), &|_, _| {});
    let shape = MapShape::angular(256);
    let gt_out = gt.resample(shape, None, Frame::Z_UP, Frame::Z_UP);
    let (light, _) = brightest_light(&gt_out, 5.0);
    for unknown in [false, true] {
        let out = run(&scan, shape, true, unknown);
        let me = map_errors(&out.map, &gt_out, &out.coverage, unknown);
        assert!(
            me.median_rel <= 0.05,
            "unknown={unknown}: median relative error {}",
            me.median_rel
        );
        let (d, _) = light_near(&out.map, light, 5.0);
        assert!(
            d.angle_between(light).to_degrees() <= 1.0,
            "unknown={unknown}: sun off by {}°",
            d.angle_between(light).to_degrees()
        );
        if !unknown {
            let (med, max) = irradiance_errors(&out.map, &gt_out, 32, me.scale);
            assert!(
                max <= 0.05 && med <= 0.01,
                "irradiance median {med}, max {max}"
            );
        }
    }
}

/// Unknown exposure: estimated relative exposures follow the true ones up to one scale.
#[test]
fn estimated_exposures_match_the_truth_up_to_scale() {
    let gt = fixture("studio.exr");
    let cfg = SimConfig {
        drift_deg: 0.0,
        calibration_error_deg: 0.0,
        imu_noise_deg: 0.0,
        ..small(8)
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let out = run(&scan, MapShape::angular(128), false, true);
    let mut ratios: Vec<f64> = out
        .exposures
        .iter()
        .zip(&scan.truth.exposures)
        .filter_map(|(e, t)| e.map(|e| e / t))
        .collect();
    assert!(
        ratios.len() as f64 >= 0.9 * scan.frames.len() as f64,
        "{} of {} frames estimated",
        ratios.len(),
        scan.frames.len()
    );
    ratios.sort_by(|a, b| a.total_cmp(b));
    let med = ratios[ratios.len() / 2];
    let mut dev: Vec<f64> = ratios.iter().map(|r| (r / med - 1.0).abs()).collect();
    dev.sort_by(|a, b| a.total_cmp(b));
    assert!(
        dev[dev.len() / 2] < 0.02,
        "median deviation {}",
        dev[dev.len() / 2]
    );
    assert!(
        dev[dev.len() * 9 / 10] < 0.08,
        "90th percentile deviation {}",
        dev[dev.len() * 9 / 10]
    );
}
