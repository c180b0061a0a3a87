//! `convolve --backend`: the GPU writes what the CPU writes (same files, same maps.json fields, maps
//! within the GPU tests' 1e-3), auto falls back with a message, and `--backend gpu` without an
//! adapter fails clearly. Runs on lavapipe here; without any adapter the GPU half says SKIPPED.

use envlight_core::io::{read_map, ReadOptions};
use std::path::Path;
use std::process::Command;

fn envlight(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_envlight"))
        .args(args)
        .output()
        .expect("run envlight")
}

fn hall() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/hdri/hall.exr")
        .display()
        .to_string()
}

#[test]
fn gpu_backend_writes_the_cpu_backends_maps() {
    let dir = tempfile::tempdir().unwrap();
    let (c, g) = (dir.path().join("cpu"), dir.path().join("gpu"));
    let common = ["--size", "24", "--shininess", "4,40,400", "-q"];
    let o = envlight(
        &[
            &[
                "convolve",
                &hall(),
                "--out",
                c.to_str().unwrap(),
                "--backend",
                "cpu",
            ][..],
            &common,
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = envlight(
        &[
            &[
                "convolve",
                &hall(),
                "--out",
                g.to_str().unwrap(),
                "--backend",
                "gpu",
            ][..],
            &common,
        ]
        .concat(),
    );
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    if !o.status.success() {
        assert!(err.contains("no usable GPU adapter"), "{err}");
        assert!(
            std::env::var("ENVLIGHT_REQUIRE_GPU").as_deref() != Ok("1"),
            "{err}"
        );
        eprintln!("\n*** SKIPPED: no GPU adapter: {err} ***\n");
        assert!(!g.exists(), "a failed run leaves nothing");
        return;
    }
    let jc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(c.join("maps.json")).unwrap()).unwrap();
    let jg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(g.join("maps.json")).unwrap()).unwrap();
    assert_eq!(jc["backend"], "cpu");
    assert_eq!(jg["backend"], "gpu");
    assert!(jg["gpu"]["adapter"].as_str().unwrap().len() > 3);
    assert_eq!(
        jc["lobes"].as_array().unwrap().len(),
        jg["lobes"].as_array().unwrap().len()
    );
    for l in jc["lobes"].as_array().unwrap() {
        let f = l["file"].as_str().unwrap();
        let a = read_map(&c.join(f), &ReadOptions::default()).unwrap().map;
        let b = read_map(&g.join(f), &ReadOptions::default()).unwrap().map;
        let peak = a.data().iter().flatten().fold(0.0f32, |m, &v| m.max(v));
        for (x, y) in a.data().iter().zip(b.data()) {
            for ch in 0..3 {
                let e = (x[ch] - y[ch]).abs() / x[ch].abs().max(1e-6 * peak);
                assert!(e <= 1e-3, "{f}: cpu {} gpu {}", x[ch], y[ch]);
            }
        }
    }
}

#[test]
fn auto_prefers_hardware_and_says_when_it_falls_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("auto");
    let o = envlight(&[
        "convolve",
        &hall(),
        "--out",
        out.to_str().unwrap(),
        "--size",
        "16",
        "--method",
        "exact",
        "-q",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("maps.json")).unwrap()).unwrap();
    if j["backend"] == "cpu" {
        // No hardware GPU here (lavapipe is a CPU rasteriser): the fallback must be announced.
        assert!(err.contains("convolving on the CPU"), "{err}");
    } else {
        assert_eq!(j["backend"], "gpu");
    }
}

#[test]
fn default_method_is_fast_on_the_cpu_and_exact_on_a_named_gpu() {
    let dir = tempfile::tempdir().unwrap();
    let hall_s = hall();
    let method = |extra: &[&str]| -> Option<(String, String)> {
        let out = dir.path().join(format!("m{}", extra.len()));
        let mut args = vec![
            "convolve",
            &hall_s,
            "--out",
            out.to_str().unwrap(),
            "--size",
            "16",
        ];
        args.extend_from_slice(extra);
        let o = envlight(&args);
        if !o.status.success() {
            return None;
        }
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("maps.json")).unwrap()).unwrap();
        Some((
            j["method"].as_str()?.to_string(),
            j["backend"].as_str()?.to_string(),
        ))
    };
    assert_eq!(method(&[]), Some(("fast".into(), "cpu".into())));
    if let Some((m, b)) = method(&["--backend", "gpu"]) {
        assert_eq!((m.as_str(), b.as_str()), ("exact", "gpu"));
    }
}

#[test]
fn reference_method_is_refused_on_the_gpu() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    let o = envlight(&[
        "convolve",
        &hall(),
        "--out",
        out.to_str().unwrap(),
        "--size",
        "8",
        "--method",
        "reference",
        "--backend",
        "gpu",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("f64 oracle"));
    assert!(!out.exists());
}
