//! Self-calibration from the scan (issue 15 §1–2): the inverse response from the registered
//! overlaps of the scan's frames, against the simulator's true curve; a deliberately poor static
//! bracket (aimed at the flattest view) warns, the scan still calibrates.

use envlight_capture::pipeline::{capture, CaptureOptions};
use envlight_capture::selfcal::{calibrate_from_scan, SelfCalOptions};
use envlight_capture::simulate::{simulate, BracketView, SimConfig};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{EnvMap, MapShape};
use std::path::Path;

fn fixture(name: &str) -> EnvMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/hdri")
        .join(name);
    read_map(&p, &ReadOptions::default()).unwrap().map
}

#[test]
#[ignore]
fn probe() {
    let name = std::env::var("MAP").unwrap_or("venice.exr".into());
    let fps: f64 = std::env::var("FPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3.0);
    let wid: u32 = std::env::var("W")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(320);
    let gt = if name.starts_with('/') {
        read_map(Path::new(&name), &ReadOptions::default())
            .unwrap()
            .map
    } else {
        fixture(&name)
    };
    let cfg = SimConfig {
        width: wid,
        height: wid * 3 / 4,
        fps,
        bracket_view: BracketView::Flattest,
        ..SimConfig::default()
    };
    let t = std::time::Instant::now();
    let scan = simulate(&gt, &cfg, &|_, _| {});
    eprintln!(
        "{} frames simulated in {:.1}s",
        scan.frames.len(),
        t.elapsed().as_secs_f64()
    );
    let truth = scan.truth.response.inverse();
    let cal = scan.calibrate().unwrap();
    eprintln!(
        "bracket: {:?}, {} warnings",
        cal.response.error_vs(&truth, 32, 224),
        cal.warnings().len()
    );
    let t = std::time::Instant::now();
    let mut o = CaptureOptions::new(MapShape::angular(64));
    o.drift = true;
    let out = capture(
        &scan.manifest,
        &envlight_capture::Response::srgb(),
        &|i| Ok(scan.frames[i].clone()),
        &o,
        &|| false,
        &|_, _, _| {},
    )
    .unwrap();
    eprintln!("drift {:.1}s", t.elapsed().as_secs_f64());
    let rots_true: Vec<_> = scan
        .truth
        .orientations
        .iter()
        .map(|q| q.to_dquat())
        .collect();
    let env = |k: &str, d: f64| {
        std::env::var(k)
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(d)
    };
    let opts = SelfCalOptions {
        directions: env("DIRS", 40000.0) as usize,
        radius: env("R", 2.0) as usize,
        spread_levels: env("SL", 3.0),
        spread_frac: env("SF", 0.04),
        ..Default::default()
    };
    for (what, rots) in [("true", &rots_true), ("drift", &out.rotations)] {
        let t = std::time::Instant::now();
        let (c, rep) = calibrate_from_scan(
            &scan.manifest,
            &scan.camera(),
            rots,
            &|i| Ok(scan.frames[i].clone()),
            &opts,
            &|| false,
        )
        .unwrap();
        let (m, x) = c.response.error_vs(&truth, 32, 224);
        eprintln!(
            "{what}: median {:.4} max {:.4} {:?} iters {} {:.1}s warnings {}",
            m,
            x,
            rep,
            c.response.iterations,
            t.elapsed().as_secs_f64(),
            c.warnings().len()
        );
        for w in c.warnings() {
            eprintln!("  {w}");
        }
        for z in [8u8, 16, 32, 64, 96, 160, 200, 224, 240] {
            eprintln!(
                "  z={z}: {:?} vs {:?}",
                (0..3).map(|ch| c.response.inv(ch, z)).collect::<Vec<_>>(),
                (0..3).map(|ch| truth.inv(ch, z)).collect::<Vec<_>>()
            );
        }
    }
}

/// Issue 15 §2: the user aims the static bracket at a blank wall (the flattest of the simulator's
/// 36 views). Robertson on that bracket warns and is off by several per cent; the scan's own
/// overlaps (after drift correction, which matched features with the sRGB stand-in) give the
/// curve within 2 % median over levels 32…224 (measured 0.18 % here, 192×144 and 104 frames, with
/// the app's 0/+2/0/−2 EV cycle; 0.77 % before observations took the flat window's mean level).
#[test]
fn a_poor_bracket_warns_and_the_scan_calibrates() {
    let gt = fixture("venice.exr");
    let cfg = SimConfig {
        width: 192,
        height: 144,
        fps: 2.0,
        bracket_view: BracketView::Flattest,
        ..SimConfig::default()
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let truth = scan.truth.response.inverse();
    let bracket = scan.calibrate().unwrap();
    let (bm, bx) = bracket.response.error_vs(&truth, 32, 224);
    let warnings = bracket.warnings();
    eprintln!(
        "bracket of the flattest view: median {:.2} %, max {:.1} %, {} warnings",
        100.0 * bm,
        100.0 * bx,
        warnings.len()
    );
    assert!(!warnings.is_empty(), "the poor bracket must warn");
    assert!(bm > 0.03, "the bracket should really be poor here: {bm}");
    let mut o = CaptureOptions::new(MapShape::angular(64));
    o.drift = true;
    o.self_calibrate = Some(SelfCalOptions::default());
    let out = capture(
        &scan.manifest,
        &envlight_capture::Response::srgb(),
        &|i| Ok(scan.frames[i].clone()),
        &o,
        &|| false,
        &|_, _, _| {},
    )
    .unwrap();
    let sc = out.self_calibration.as_ref().unwrap();
    let (m, x) = sc.calibration.response.error_vs(&truth, 32, 224);
    eprintln!(
        "scan: median {:.2} %, max {:.1} % ({} directions, {} observations), {:.1} s drift, {:.2} s calibration",
        100.0 * m,
        100.0 * x,
        sc.report.directions,
        sc.report.observations,
        out.timings.drift_s,
        out.timings.calibrate_s
    );
    // The issue asks for 2 %; 0.6 % (measured 0.18 % with the window's mean level, 0.77 % with
    // centre pixels) also catches an effective exposure without the vignetting factor (1.09 %).
    assert!(m < 0.006, "self-calibration median {m}");
    for c in 0..3 {
        assert!(sc.calibration.response.inverse[c]
            .windows(2)
            .all(|w| w[0] <= w[1]));
    }
    // The merge used the scan's curve, not the sRGB stand-in.
    let curve = &out.self_calibration.as_ref().unwrap().calibration.response;
    assert_eq!(curve.method, "robertson2003-scan");
}

/// Without exposure times the curve is not identifiable from a scan: a typed error that says to
/// use a bracket, not a guess.
#[test]
fn a_scan_without_exposure_times_is_refused() {
    let gt = EnvMap::constant(MapShape::equirect(16), [0.5; 3]);
    let cfg = SimConfig {
        width: 64,
        height: 48,
        duration_s: 3.0,
        fps: 2.0,
        ..SimConfig::default()
    };
    let mut scan = simulate(&gt, &cfg, &|_, _| {});
    scan.manifest.frames[1].exposure_s = None;
    let rots: Vec<_> = (0..scan.frames.len())
        .map(|i| scan.manifest.rotation(i))
        .collect();
    let e = calibrate_from_scan(
        &scan.manifest,
        &scan.camera(),
        &rots,
        &|i| Ok(scan.frames[i].clone()),
        &SelfCalOptions::default(),
        &|| false,
    )
    .err()
    .expect("refused");
    assert!(e.to_string().contains("--response"), "{e}");
}

/// Issue 15, Blender studio's bias: a dark room pins auto-exposure at the camera's longest
/// exposure and highest gain (8×: 5 % noise at level 128), so most frames see each direction at
/// one exposure with noisy levels. Robertson's level-indexed update on single noisy pixels is
/// biased (f⁻¹(m) becomes the mean exposure of what noise put at level m) and the fixed point runs
/// off several times further than one step; the flat window's mean level has 1/25 of the noise.
/// True orientations, so registration plays no part. Smooth radiance over ~6.5 stops.
#[test]
fn a_noisy_dark_scan_calibrates_without_the_level_noise_bias() {
    let gt = EnvMap::from_fn(MapShape::equirect(128), |d| {
        let phi = d.y.atan2(d.x);
        let f = 0.6 * d.z + 0.4 * (2.0 * phi).sin() * (1.0 - d.z * d.z).sqrt();
        let l = (-4.4 + 3.2 * f).exp2() as f32;
        [l * 1.1, l, l * 0.85]
    });
    let cfg = SimConfig {
        width: 160,
        height: 120,
        fps: 2.5,
        ..SimConfig::default()
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let t_max = cfg.max_exposure_s * cfg.max_gain;
    let pinned = scan
        .truth
        .exposures
        .iter()
        .filter(|&&t| t >= 0.99 * t_max)
        .count();
    assert!(
        pinned * 2 > scan.frames.len(),
        "the room must pin auto-exposure at the longest exposure: {pinned} of {}",
        scan.frames.len()
    );
    let truth = scan.truth.response.inverse();
    let rots: Vec<_> = scan
        .truth
        .orientations
        .iter()
        .map(|q| q.to_dquat())
        .collect();
    let run = |window_mean: bool| {
        let opts = SelfCalOptions {
            window_mean,
            ..SelfCalOptions::default()
        };
        let (c, rep) = calibrate_from_scan(
            &scan.manifest,
            &scan.camera(),
            &rots,
            &|i| Ok(scan.frames[i].clone()),
            &opts,
            &|| false,
        )
        .unwrap();
        let (m, x) = c.response.error_vs(&truth, 32, 224);
        eprintln!(
            "window mean {window_mean}: median {:.2} % max {:.1} % ({} directions, {} observations); f⁻¹ G at 96: {:.4} (true {:.4})",
            100.0 * m,
            100.0 * x,
            rep.directions,
            rep.observations,
            c.response.inv(1, 96),
            truth.inv(1, 96)
        );
        m
    };
    let pixel = run(false);
    let mean = run(true);
    // The bias this guards against is real on this scan …
    assert!(pixel > 0.02, "single-pixel levels: median {pixel}");
    // … and the window's mean removes most of it.
    assert!(mean < 0.01, "window-mean levels: median {mean}");
}
