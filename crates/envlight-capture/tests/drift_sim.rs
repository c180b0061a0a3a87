//! Drift correction on simulated scans (the simulator's true orientations are the oracle): the
//! corrected orientations are never worse than the gyro's (median angle to the truth), on a scan
//! with generous overlaps and on one whose rows overlap only in thin strips and whose consecutive
//! frames are 20° apart (`SimConfig::small_overlap`). Frames 320×240 so each scan renders and
//! corrects in a few seconds.

use envlight_capture::drift::{correct, DriftOptions};
use envlight_capture::eval::orientation_errors;
use envlight_capture::simulate::{simulate, Scan, SimConfig};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::EnvMap;
use std::path::Path;

fn fixture(name: &str) -> EnvMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/hdri")
        .join(name);
    read_map(&p, &ReadOptions::default()).unwrap().map
}

/// (gyro median, corrected median, corrected max, guard fallbacks), degrees.
fn measure(scan: &Scan) -> (f64, f64, f64, usize) {
    let cam = scan.camera();
    let (q, rep) = correct(
        &scan.manifest,
        &cam,
        &scan.truth.response.inverse(),
        &|i| Ok(scan.frames[i].clone()),
        &DriftOptions::default(),
        &|| false,
    )
    .unwrap();
    let truth: Vec<_> = scan
        .truth
        .orientations
        .iter()
        .map(|q| q.to_dquat())
        .collect();
    let gyro: Vec<_> = (0..scan.manifest.frames.len())
        .map(|i| scan.manifest.rotation(i))
        .collect();
    let before = orientation_errors(&gyro, &truth);
    let after = orientation_errors(&q, &truth);
    eprintln!(
        "  key frames {}, edges {} of {} tried (rejected {} gyro, {} inconsistent), σ {:.3}°, σ_sys {:.3}°, held-out {:.1} vs {:.1}, {} fallbacks",
        rep.keyframes, rep.edges, rep.pairs_tried, rep.edges_rejected_gyro,
        rep.edges_rejected_consistency, rep.match_sigma_deg, rep.pair_sigma_deg,
        rep.heldout_cost_corrected, rep.heldout_cost_gyro, rep.guard_fallbacks
    );
    (
        before.median_deg,
        after.median_deg,
        after.max_deg,
        rep.guard_fallbacks,
    )
}

fn check(name: &str, cfg: SimConfig, must_halve: bool) {
    let scan = simulate(&fixture("hall.exr"), &cfg, &|_, _| {});
    let (b, a, amax, _) = measure(&scan);
    eprintln!(
        "{name}: {} frames, gyro {b:.3}° median → corrected {a:.3}° median (max {amax:.3}°)",
        scan.frames.len()
    );
    // Never worse than the gyro (1 mdeg of slack for rounding only).
    assert!(a <= b + 1e-3, "{name}: corrected {a}° vs gyro {b}°");
    if must_halve {
        assert!(
            a <= 0.5 * b,
            "{name}: corrected {a}° vs gyro {b}°: no real correction"
        );
    }
}

#[test]
fn generous_overlaps_corrected_and_never_worse() {
    let cfg = SimConfig {
        width: 320,
        height: 240,
        fps: 3.0,
        duration_s: 40.0,
        rows_deg: vec![-15.0, -45.0, 15.0, 45.0, 75.0],
        drift_deg: 6.0,
        seed: 3,
        ..SimConfig::default()
    };
    check("generous overlaps", cfg, true);
}

#[test]
fn small_overlaps_never_worse() {
    // Seed 2 gives 2.681° → 0.145° (max 0.437°); left out for the test's time budget.
    let cfg = SimConfig {
        seed: 1,
        ..SimConfig::small_overlap()
    };
    check("small overlaps, seed 1", cfg, false);
}

/// `orientations::to_json` (what `envlight capture` writes beside the map) holds, per frame in
/// manifest order, exactly the rotations the merge used, the IMU's, and a valid source with a
/// finite confidence; the correction angle is the angle between the two quaternions.
#[test]
fn orientations_json_matches_the_capture() {
    use envlight_capture::pipeline::{capture, CaptureOptions};
    let cfg = SimConfig {
        duration_s: 20.0,
        seed: 5,
        ..SimConfig::small_overlap()
    };
    let scan = simulate(&fixture("hall.exr"), &cfg, &|_, _| {});
    let out = capture(
        &scan.manifest,
        &scan.truth.response.inverse(),
        &|i| Ok(scan.frames[i].clone()),
        &CaptureOptions::new(envlight_core::MapShape::angular(32)),
        &|| false,
        &|_, _, _| {},
    )
    .unwrap();
    let text = envlight_capture::orientations::to_json(&scan.manifest, &out);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["format"], "envlight-orientations");
    assert_eq!(v["drift_corrected"], true);
    let frames = v["frames"].as_array().unwrap();
    assert_eq!(frames.len(), scan.manifest.frames.len());
    let q = |x: &serde_json::Value| {
        glam::DQuat::from_xyzw(
            x["x"].as_f64().unwrap(),
            x["y"].as_f64().unwrap(),
            x["z"].as_f64().unwrap(),
            x["w"].as_f64().unwrap(),
        )
    };
    let mut keys = 0;
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f["file"], scan.manifest.frames[i].file.as_str());
        let (o, imu) = (q(&f["orientation"]), q(&f["imu_orientation"]));
        assert!(o.angle_between(out.rotations[i]) < 1e-6, "frame {i}");
        assert!(
            imu.angle_between(scan.manifest.rotation(i)) < 1e-6,
            "frame {i}"
        );
        let c = f["correction_deg"].as_f64().unwrap();
        assert!(
            (c - o.angle_between(imu).to_degrees()).abs() < 1e-4,
            "frame {i}"
        );
        let src = f["source"].as_str().unwrap();
        assert!(
            ["anchor", "vision", "gyro", "interpolated"].contains(&src),
            "frame {i}: {src}"
        );
        let s = f["sigma_deg"].as_f64().unwrap();
        assert!(s.is_finite() && s >= 0.0, "frame {i}: σ {s}");
        keys += f["keyframe"].as_bool().unwrap() as usize;
    }
    assert_eq!(v["drift"]["keyframes"].as_u64().unwrap() as usize, keys);
}
