//! Diagnostic (issue 15): what a map's median error is made of. Eval settings (256×192 frames,
//! 2.5 fps, 128² map, seed 1) and the eval's metric, on one scan:
//! `cargo run --release -p envlight-capture --example map_diag -- MAP.exr [--noise-free] [--plain-ae]`
//! Rows: the user workflow (drift correction, curve from the scan), true orientations with the
//! scan's curve, true orientations with the true curve, and the true curve with drift correction;
//! each with eval-capture's brightest-light error and irradiance max. `--plain-ae`: no sweep.
use envlight_capture::eval::{brightest_light, irradiance_report, light_near, map_errors};
use envlight_capture::manifest::Quat;
use envlight_capture::pipeline::{capture, CaptureOptions};
use envlight_capture::simulate::{simulate, SimConfig};
use envlight_core::{Frame, MapShape};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = std::path::Path::new(&args[1]);
    let gt = envlight_core::io::read_map(path, &Default::default())
        .unwrap()
        .map;
    let mut cfg = SimConfig {
        width: 256,
        height: 192,
        fps: 2.5,
        ..SimConfig::default()
    };
    if args.iter().any(|a| a == "--noise-free") {
        cfg.electrons_per_unit = 1e15;
        cfg.read_noise = 0.0;
    }
    if args.iter().any(|a| a == "--plain-ae") {
        cfg.sweep_ev.clear();
    }
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let shape = MapShape::angular(128);
    let gt_out = gt.resample(shape, None, Frame::Z_UP, Frame::Z_UP);
    let true_curve = scan.truth.response.inverse();
    let (gt_light, _) = brightest_light(&gt_out, 5.0);
    let mut true_manifest = scan.manifest.clone();
    for (f, q) in true_manifest
        .frames
        .iter_mut()
        .zip(&scan.truth.orientations)
    {
        f.orientation = Quat::from_dquat(q.to_dquat());
    }
    let mut scan_curve: Option<envlight_capture::Response> = None;
    for (what, manifest, drift, selfcal) in [
        (
            "user: drift correction, scan's curve",
            &scan.manifest,
            true,
            true,
        ),
        (
            "true orientations, scan's curve",
            &true_manifest,
            false,
            true,
        ),
        (
            "true orientations, true curve",
            &true_manifest,
            false,
            false,
        ),
        ("drift correction, true curve", &scan.manifest, true, false),
        (
            "second pass: drift correction with the scan's curve, recalibrated",
            &scan.manifest,
            true,
            true,
        ),
    ] {
        let mut o = CaptureOptions::new(shape);
        o.drift = drift;
        o.fill_holes = true;
        if selfcal {
            o.self_calibrate = Some(Default::default());
        }
        let second = what.starts_with("second");
        let given = if second {
            scan_curve.clone().unwrap()
        } else if selfcal {
            envlight_capture::Response::srgb()
        } else {
            true_curve.clone()
        };
        let out = capture(
            manifest,
            &given,
            &|i| Ok(scan.frames[i].clone()),
            &o,
            &|| false,
            &|_, _, _| {},
        )
        .unwrap_or_else(|e| {
            println!("{what}: {e}");
            std::process::exit(1)
        });
        if scan_curve.is_none() {
            scan_curve = out
                .self_calibration
                .as_ref()
                .map(|s| s.calibration.response.clone());
        }
        let me = map_errors(&out.map, &gt_out, &out.coverage, false);
        let truth_q: Vec<_> = scan
            .truth
            .orientations
            .iter()
            .map(|q| q.to_dquat())
            .collect();
        let oe = envlight_capture::eval::orientation_errors(&out.rotations, &truth_q);
        let fitted = map_errors(&out.map, &gt_out, &out.coverage, true);
        let irr = irradiance_report(&out.map, &gt_out, 32, me.scale);
        let light = light_near(&out.map, gt_light, 5.0)
            .0
            .angle_between(gt_light);
        let curve = out
            .self_calibration
            .as_ref()
            .map(|s| s.calibration.response.error_vs(&true_curve, 32, 224).0);
        println!(
            "{what}: median {:.2} % (p90 {:.1} %; with a fitted scale {:.4}: {:.2} %), orientation median {:.3}°, light {:.3}°, irradiance max {:.2} %{}",
            100.0 * me.median_rel,
            100.0 * me.p90_rel,
            fitted.scale,
            100.0 * fitted.median_rel,
            oe.median_deg,
            light.to_degrees(),
            100.0 * irr.max,
            curve
                .map(|c| format!("; curve {:.2} % off", 100.0 * c))
                .unwrap_or_default()
        );
    }
}
