//! The `envlight` binary end to end: bad input → clear error, exit ≠ 0, no panic, no output; outputs
//! are atomic and never overwritten without --force; maps.json describes what was written.

use envlight_core::io::{encode_exr, encode_hdr, ExrPrecision};
use envlight_core::{EnvMap, MapShape};
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::{bin, fixture, run, small_scan, stderr};

/// Damaged files, each paired with a word its error message must contain.
fn bad_corpus(dir: &Path) -> Vec<(PathBuf, &'static str)> {
    let good = std::fs::read(fixture("hdri/studio.exr")).unwrap();
    let mut v = vec![];
    let mut put = |name: &str, bytes: &[u8], word: &'static str| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        v.push((p, word));
    };
    put("truncated.exr", &good[..good.len() * 6 / 10], "EXR");
    put("header_only.exr", &good[..200], "EXR");
    // Absurd dimensions: rewrite dataWindow's max corner to 10⁹.
    let key = b"dataWindow\0box2i\0";
    let at = good.windows(key.len()).position(|w| w == key).unwrap() + key.len() + 4;
    let mut huge = good.clone();
    huge[at + 8..at + 12].copy_from_slice(&1_000_000_000i32.to_le_bytes());
    huge[at + 12..at + 16].copy_from_slice(&1_000_000_000i32.to_le_bytes());
    put("huge.exr", &huge, "limit");
    let mut inverted = good.clone();
    inverted[at + 8..at + 12].copy_from_slice(&(-5i32).to_le_bytes());
    put("inverted.exr", &inverted, "dataWindow");
    // DWAB is read now (envlight_core::dwa); a truncated one is a damaged-chunk error.
    let dwab = std::fs::read(fixture("bad/studio_dwab.exr")).unwrap();
    put("truncated_dwab.exr", &dwab[..dwab.len() * 7 / 10], "DWA");
    let nan = EnvMap::constant(MapShape::equirect(8), [f32::NAN; 3]);
    put(
        "nan.exr",
        &encode_exr(&nan, ExrPrecision::F32).unwrap(),
        "NaN",
    );
    let hdr = encode_hdr(&EnvMap::constant(MapShape::equirect(16), [1.0; 3])).unwrap();
    put("truncated.hdr", &hdr[..hdr.len() / 2], "hdr");
    put(
        "huge.hdr",
        b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 1000000000 +X 2000000000\n\x02\x02",
        "limit",
    );
    put("empty.exr", b"", "signature");
    put(
        "garbage.png",
        b"\x89PNG\r\n\x1a\nthis is not a png at all",
        "png",
    );
    put("text.exr", b"hello world", "signature");
    v
}

#[test]
fn bad_files_give_typed_errors_and_no_output() {
    let tmp = tempfile::tempdir().unwrap();
    for (path, word) in bad_corpus(tmp.path()) {
        let out = tmp.path().join(format!(
            "out_{}",
            path.file_name().unwrap().to_string_lossy()
        ));
        for args in [
            vec![
                "convolve",
                path.to_str().unwrap(),
                "--size",
                "8",
                "--out",
                out.to_str().unwrap(),
                "-q",
            ],
            vec!["info", path.to_str().unwrap()],
        ] {
            let o = run(&args);
            let err = stderr(&o);
            assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
            assert!(!err.contains("panicked"), "{args:?}: {err}");
            assert!(
                err.contains(path.to_str().unwrap()),
                "message must name the file: {err}"
            );
            assert!(
                err.to_lowercase().contains(&word.to_lowercase()),
                "{}: expected '{word}' in: {err}",
                path.display()
            );
            assert!(!out.exists(), "no output for bad input");
        }
    }
    let leftovers: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn missing_input_and_bad_arguments() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    let o = run(&[
        "convolve",
        "/no/such/file.exr",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("/no/such/file.exr"));
    let f = fixture("hdri/venice.exr");
    for s in ["-1", "abc", "1,nan", "inf"] {
        let o = run(&[
            "convolve",
            f.to_str().unwrap(),
            "--shininess",
            s,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_ne!(o.status.code(), Some(0), "shininess {s}");
        assert!(!stderr(&o).contains("panicked"));
    }
    assert!(!out.exists());
}

#[test]
fn convolve_writes_maps_and_refuses_to_overwrite() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("maps");
    let f = fixture("hdri/sky.exr");
    let args = [
        "convolve",
        f.to_str().unwrap(),
        "--shininess",
        "1,5,20,60,160",
        "--size",
        "16",
        "--layout",
        "cube",
        "--out",
        out.to_str().unwrap(),
        "-q",
    ];
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    // The sky fixture has DWAB ringing: the negatives are counted and reported.
    assert!(stderr(&o).contains("negative"), "{}", stderr(&o));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("maps.json")).unwrap()).unwrap();
    assert_eq!(manifest["output"]["layout"], "cube");
    assert_eq!(manifest["output"]["width"], 16);
    assert_eq!(manifest["output"]["height"], 96);
    assert_eq!(manifest["input"]["layout_source"], "attribute");
    assert!(
        manifest["input"]["invalid_values"]["negative"]
            .as_u64()
            .unwrap()
            > 0
    );
    let lobes = manifest["lobes"].as_array().unwrap();
    assert_eq!(lobes.len(), 6);
    for l in lobes {
        assert!(out.join(l["file"].as_str().unwrap()).is_file());
    }
    assert!(
        manifest["report"]["lobe_pairs_per_second"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    // A written map reads back with its layout from the attribute.
    let info = run(&["info", out.join("specular_s60.exr").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&info.stdout).contains("cube (Attribute)"));
    // Second run: refused, the first output untouched.
    let before = std::fs::read(out.join("irradiance.exr")).unwrap();
    let o = run(&args);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--force"));
    assert_eq!(std::fs::read(out.join("irradiance.exr")).unwrap(), before);
    // With --force it is replaced.
    let mut forced = args.to_vec();
    forced.push("--force");
    assert!(run(&forced).status.success());
    // --force never replaces a folder that is not envlight's.
    let foreign = tmp.path().join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("precious.txt"), b"keep me").unwrap();
    let o = run(&[
        "convolve",
        f.to_str().unwrap(),
        "--size",
        "8",
        "--out",
        foreign.to_str().unwrap(),
        "--force",
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(foreign.join("precious.txt").is_file());
}

#[test]
fn equirect_output_and_reference_method_agree() {
    let tmp = tempfile::tempdir().unwrap();
    let f = fixture("hdri/hall.exr");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for (dir, method) in [(&a, "exact"), (&b, "reference")] {
        let o = run(&[
            "convolve",
            f.to_str().unwrap(),
            "--shininess",
            "10",
            "--size",
            "8",
            "--layout",
            "equirect",
            "--method",
            method,
            "--out",
            dir.to_str().unwrap(),
            "-q",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let read = |p: PathBuf| {
        envlight_core::io::read_map(&p, &Default::default())
            .unwrap()
            .map
    };
    let (x, y) = (
        read(a.join("specular_s10.exr")),
        read(b.join("specular_s10.exr")),
    );
    assert_eq!(x.shape(), MapShape::equirect(8));
    for (p, q) in x.data().iter().zip(y.data()) {
        for c in 0..3 {
            assert!((p[c] - q[c]).abs() <= 1e-4 * q[c].abs(), "{p:?} vs {q:?}");
        }
    }
}

#[test]
fn convert_round_trip_keeps_energy() {
    let tmp = tempfile::tempdir().unwrap();
    let f = fixture("hdri/venice.exr");
    let cube = tmp.path().join("cube.exr");
    let back = tmp.path().join("back.hdr");
    let o = run(&[
        "convert",
        f.to_str().unwrap(),
        "--layout",
        "cube",
        "--size",
        "128",
        "--out",
        cube.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&[
        "convert",
        cube.to_str().unwrap(),
        "--layout",
        "equirect",
        "--size",
        "128",
        "--out",
        back.to_str().unwrap(),
        "--in-y-up",
        "--out-y-up",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let read = |p: &Path| {
        envlight_core::io::read_map(p, &Default::default())
            .unwrap()
            .map
    };
    let (e0, e1) = (read(&f).energy(), read(&back).energy());
    for c in 0..3 {
        // .hdr keeps 8-bit mantissas (≈0.4 %); the resampling itself keeps energy to ~1e-3.
        assert!(
            (e1[c] / e0[c] - 1.0).abs() < 1e-2,
            "channel {c}: {} vs {}",
            e1[c],
            e0[c]
        );
    }
    let o = run(&[
        "convert",
        f.to_str().unwrap(),
        "--layout",
        "cube",
        "--size",
        "8",
        "--out",
        cube.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "must not overwrite without --force"
    );
}

#[test]
fn demo_runs_on_embedded_default() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let o = run(&["demo", "--out", out.to_str().unwrap(), "--size", "32", "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "contact_sheet.png",
        "index.html",
        "maps.json",
        "irradiance.exr",
        "specular_s160.exr",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
}

#[test]
fn ctrl_c_leaves_no_output() {
    // A convolution long enough to interrupt: 512² cube faces from the fixture (≈ 1 min of work).
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("interrupted");
    let f = fixture("hdri/venice.exr");
    let child = bin()
        .args([
            "convolve",
            f.to_str().unwrap(),
            "--size",
            "512",
            "--layout",
            "cube",
            "--out",
            out.to_str().unwrap(),
            "-q",
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(!out.exists());
    let left: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().collect();
    assert!(left.is_empty(), "nothing may be left behind: {left:?}");
}

#[test]
fn scan_calibrate_capture_through_files() {
    let tmp = tempfile::tempdir().unwrap();
    let scan = small_scan(tmp.path());
    for f in [
        "capture.json",
        "truth.json",
        "true_response.json",
        "bracket/capture.json",
        "frames/000000.png",
    ] {
        assert!(scan.join(f).is_file(), "{f} missing");
    }
    // Before calibration the manifest's response file does not exist: capture says so and
    // calibrates from the scan itself, writing that curve beside the map.
    let env = tmp.path().join("env.exr");
    let o = run(&[
        "capture",
        scan.to_str().unwrap(),
        "--out",
        env.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(text.contains("calibrating from the scan"), "{text}");
    let scan_resp = tmp.path().join("env.response.json");
    assert!(scan_resp.is_file());
    for f in [
        "env.exr",
        "env.coverage.exr",
        "env.orientations.json",
        "env.response.json",
    ] {
        let p = tmp.path().join(f);
        if p.exists() {
            std::fs::remove_file(p).unwrap();
        }
    }
    let resp = scan.join("response.json");
    let o = run(&[
        "calibrate",
        scan.join("bracket").to_str().unwrap(),
        "--out",
        resp.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(text.contains("median relative error"), "{text}");
    let o = run(&[
        "capture",
        scan.to_str().unwrap(),
        "--out",
        env.to_str().unwrap(),
        "--size",
        "32",
        "-q",
        "--truth",
        fixture("hdri/venice.exr").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(env.is_file() && tmp.path().join("env.coverage.exr").is_file());
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        text.contains("median relative error") && text.contains("brightest light"),
        "{text}"
    );
    // Never overwrite without --force.
    let o = run(&[
        "capture",
        scan.to_str().unwrap(),
        "--out",
        env.to_str().unwrap(),
        "--size",
        "32",
        "-q",
    ]);
    assert!(!o.status.success() && stderr(&o).contains("--force"));
    let o = run(&[
        "capture",
        scan.to_str().unwrap(),
        "--out",
        env.to_str().unwrap(),
        "--size",
        "32",
        "-q",
        "--force",
        "--no-drift",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&["info", env.to_str().unwrap()]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("angular"));
}

/// Bad captures: each a clear error naming the frame and the field; nothing written.
#[test]
fn bad_captures_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let scan = small_scan(tmp.path());
    std::fs::write(
        scan.join("response.json"),
        std::fs::read(scan.join("true_response.json")).unwrap(),
    )
    .unwrap();
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(scan.join("capture.json")).unwrap()).unwrap();
    let variant = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| -> PathBuf {
        let d = tmp.path().join(name);
        std::fs::create_dir_all(&d).unwrap();
        let mut m = manifest.clone();
        edit(&mut m);
        std::fs::write(
            d.join("capture.json"),
            serde_json::to_vec_pretty(&m).unwrap(),
        )
        .unwrap();
        std::fs::write(
            d.join("response.json"),
            std::fs::read(scan.join("response.json")).unwrap(),
        )
        .unwrap();
        let frames = d.join("frames");
        std::fs::create_dir_all(&frames).unwrap();
        for e in std::fs::read_dir(scan.join("frames")).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), frames.join(e.file_name())).unwrap();
        }
        d
    };
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let missing = variant("missing", &|m| {
        m["frames"][3]["file"] = "frames/nope.png".into()
    });
    let quat = variant("quat", &|m| m["frames"][2]["orientation"]["w"] = 2.0.into());
    let zero = variant("zero", &|m| m["frames"][5]["exposure_s"] = 0.0.into());
    let neg = variant("neg", &|m| m["frames"][1]["exposure_s"] = (-0.01).into());
    let size = variant("size", &|m| m["image_size"] = serde_json::json!([320, 240]));
    let mixed = variant("mixed", &|m| {
        m["frames"][4].as_object_mut().unwrap().remove("exposure_s");
    });
    let nojson = variant("nojson", &|_| {});
    std::fs::write(nojson.join("capture.json"), b"{ not json").unwrap();
    let noframes = variant("noframes", &|m| m["frames"] = serde_json::json!([]));
    let cases: Vec<(&Path, &[&str])> = vec![
        (&empty, &["capture.json"]),
        (&missing, &["frame 3", "`file`"]),
        (&quat, &["frame 2", "`orientation`", "unit quaternion"]),
        (&zero, &["frame 5", "`exposure_s`"]),
        (&neg, &["frame 1", "`exposure_s`"]),
        (&size, &["frame 0", "image_size"]),
        (&mixed, &["frame 4", "`exposure_s`"]),
        (&nojson, &["capture.json", "not a valid capture manifest"]),
        (&noframes, &["`frames`", "no frames"]),
    ];
    for (dir, words) in cases {
        let out = dir.join("env.exr");
        let o = run(&[
            "capture",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "-q",
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{}: {err}", dir.display());
        assert!(!err.contains("panicked"), "{err}");
        for w in words {
            assert!(
                err.contains(w),
                "{}: message {err:?} lacks {w:?}",
                dir.display()
            );
        }
        assert!(
            !out.exists() && !dir.join("env.coverage.exr").exists(),
            "output written for {}",
            dir.display()
        );
    }
}
