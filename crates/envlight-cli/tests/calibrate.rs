//! `envlight calibrate` on synthetic brackets written to disk: a good bracket calibrates without a
//! word of warning; a low-contrast one (a flat wall through a narrow bracket) still writes the
//! curve but warns on stderr, naming the file and saying what to add. The response file carries
//! the per-level standard errors and stays readable by `capture`'s loader.

use envlight_capture::folder::{encode_frame, FrameFormat};
use envlight_capture::simulate::TrueResponse;
use std::path::Path;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_envlight"))
        .args(args)
        .output()
        .unwrap()
}

/// A static bracket of `radiance(u)` (u uniform over the pixels) through the simulator's response,
/// noise-free, one PNG per exposure and a capture.json with identity orientations.
fn write_bracket(dir: &Path, radiance: impl Fn(f64) -> f64, exposures: &[f64]) {
    std::fs::create_dir_all(dir).unwrap();
    let (w, h) = (120u32, 100u32);
    let n = (w * h) as usize;
    let truth = TrueResponse::default();
    let mut frames = Vec::new();
    for (i, &t) in exposures.iter().enumerate() {
        let mut rgb = Vec::with_capacity(n * 3);
        for j in 0..n {
            let l = radiance(((j * 7919) % n) as f64 / n as f64);
            for c in 0..3 {
                rgb.push(truth.level(c, l * t).round().clamp(0.0, 255.0) as u8);
            }
        }
        let file = format!("{i:03}.png");
        std::fs::write(
            dir.join(&file),
            encode_frame(&rgb, w, h, FrameFormat::Png).unwrap(),
        )
        .unwrap();
        frames.push(serde_json::json!({
            "file": file, "timestamp": i as f64,
            "orientation": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0},
            "exposure_s": t,
        }));
    }
    let manifest = serde_json::json!({
        "format": "envlight-capture", "version": 1, "image_size": [w, h],
        "intrinsics": {"fx": 100.0, "fy": 100.0, "cx": 60.0, "cy": 50.0},
        "response": "srgb", "frames": frames,
    });
    std::fs::write(
        dir.join("capture.json"),
        serde_json::to_string_pretty(&manifest).unwrap(),
    )
    .unwrap();
}

fn calibrate(dir: &Path) -> (Output, serde_json::Value) {
    let out = dir.join("response.json");
    let o = run(&[
        "calibrate",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    // The loader `capture` uses accepts the file with its new fields.
    let r = envlight_capture::Response::parse(&text, "response.json").unwrap();
    assert!(r.std_error.is_some() && r.samples.is_some());
    (o, serde_json::from_str(&text).unwrap())
}

#[test]
fn a_good_bracket_calibrates_without_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("good");
    let exposures: Vec<f64> = (-5..=5).map(|k| 2f64.powi(k)).collect();
    write_bracket(&dir, |u| (-6.0 + 9.0 * u).exp2(), &exposures);
    let (o, json) = calibrate(&dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("warning"), "{err}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("constrained"), "{stdout}");
    // 256 standard errors per channel, numbers or null.
    let se = json["std_error"].as_array().unwrap();
    assert_eq!(se.len(), 3);
    assert!(se.iter().all(|c| c.as_array().unwrap().len() == 256));
}

#[test]
fn a_low_contrast_bracket_warns_and_says_what_to_do() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("wall");
    write_bracket(&dir, |u| (-3.0 + 0.25 * u).exp2(), &[0.5, 1.0, 2.0]);
    let (o, _) = calibrate(&dir);
    let err = String::from_utf8_lossy(&o.stderr);
    let manifest = dir.join("capture.json");
    assert!(
        err.contains(&format!("warning: {}", manifest.display())),
        "{err}"
    );
    assert!(err.contains("add a shorter exposure"), "{err}");
    assert!(err.contains("add a longer exposure"), "{err}");
    assert!(err.contains("span only 2.0 stops"), "{err}");
    assert!(err.contains("std_error"), "{err}");
}
