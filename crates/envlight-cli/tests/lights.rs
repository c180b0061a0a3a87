//! `envlight lights` end to end (issue 18): lights.json + the remainder EXR beside it, energy kept,
//! a capture's coverage map flags clipped lights, bad input → error naming the file, exit ≠ 0.

use envlight_core::io::{read_map, write_map, ExrPrecision};
use envlight_core::{EnvMap, MapShape};
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(rel)
}

fn run(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_envlight"))
        .arg("lights")
        .args(args)
        .output()
        .expect("run envlight")
}

#[test]
fn lights_of_the_sky_fixture_and_its_remainder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sky_lights.json");
    let input = fixture("hdri/sky.exr");
    let o = run(&[input.as_os_str(), "--out".as_ref(), out.as_os_str()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let lights = j["lights"].as_array().unwrap();
    // The sky fixture's sun: one light, above the horizon, carrying most of the facing irradiance.
    assert_eq!(lights.len(), 1, "{j}");
    let d: Vec<f64> = lights[0]["direction"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(d[2] > 0.5 && (d.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9);
    assert!(lights[0]["share"].as_f64().unwrap() > 0.5);
    assert!(lights[0]["clipped"].is_null(), "no coverage map: unknown");
    // Remainder + lights = the map's energy.
    let rem = read_map(
        &dir.path().join("sky_lights.remainder.exr"),
        &Default::default(),
    )
    .unwrap()
    .map;
    let map = read_map(&input, &Default::default()).unwrap().map;
    let (er, em) = (rem.energy(), map.energy());
    for c in 0..3 {
        let p = lights[0]["power"][c].as_f64().unwrap();
        assert!(
            (er[c] + p - em[c]).abs() < 1e-4 * em[c],
            "{c}: {} + {p} vs {}",
            er[c],
            em[c]
        );
    }
    assert!(j["report"]["stop"].as_str().unwrap().contains("1 light"));
    // Never overwritten without --force.
    let o = run(&[input.as_os_str(), "--out".as_ref(), out.as_os_str()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("already exists"));
}

#[test]
fn a_coverage_map_marks_clipped_lights() {
    let dir = tempfile::tempdir().unwrap();
    let s = MapShape::equirect(32);
    let mut map = EnvMap::constant(s, [0.5; 3]);
    let (i, j) = s.nearest_pixel(glam::DVec3::new(0.3, 0.2, 0.9).normalize());
    map.data_mut()[j * s.width + i] = [5000.0; 3];
    let mut cov = EnvMap::constant(s, [1.0, 3.0, 0.0]);
    cov.data_mut()[j * s.width + i] = [0.0, 3.0, 1.0];
    let mp = dir.path().join("scan.exr");
    write_map(&mp, &map, ExrPrecision::F32, false).unwrap();
    write_map(
        &dir.path().join("scan.coverage.exr"),
        &cov,
        ExrPrecision::F32,
        false,
    )
    .unwrap();
    let out = dir.path().join("l.json");
    let o = run(&[mp.as_os_str(), "--out".as_ref(), out.as_os_str()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("lower bound"));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(j["lights"][0]["clipped"], serde_json::json!(true));
    // A coverage map of another size is refused with both names.
    let small = dir.path().join("small.exr");
    write_map(
        &small,
        &EnvMap::constant(MapShape::equirect(16), [0.0; 3]),
        ExrPrecision::F32,
        false,
    )
    .unwrap();
    let o = run(&[
        mp.as_os_str(),
        "--out".as_ref(),
        dir.path().join("m.json").as_os_str(),
        "--coverage".as_ref(),
        small.as_os_str(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("small.exr") && e.contains("scan.exr"), "{e}");
    assert!(!dir.path().join("m.json").exists());
}

#[test]
fn bad_input_and_options_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.exr");
    std::fs::write(&bad, b"not an exr").unwrap();
    let out = dir.path().join("x.json");
    let o = run(&[bad.as_os_str(), "--out".as_ref(), out.as_os_str()]);
    assert!(!o.status.success() && o.status.code().is_some());
    assert!(String::from_utf8_lossy(&o.stderr).contains("broken.exr"));
    let sky = fixture("hdri/sky.exr");
    let o = run(&[
        sky.as_os_str(),
        "--out".as_ref(),
        dir.path().join("x.txt").as_os_str(),
    ]);
    assert!(!o.status.success());
    let o = run(&[
        sky.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--relative-threshold".as_ref(),
        "1.5".as_ref(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("relative threshold"));
    assert!(!out.exists());
}

/// `--reference`: the sky against itself (as a map, then as the lights.json just written) matches
/// its one light at 0° and power ratio 1; a reference that is not a map or a lights.json is an
/// error naming it.
#[test]
fn reference_matching_of_the_sky_against_itself() {
    let dir = tempfile::tempdir().unwrap();
    let input = fixture("hdri/sky.exr");
    let a = dir.path().join("a.json");
    let o = run(&[
        input.as_os_str(),
        "--out".as_ref(),
        a.as_os_str(),
        "--reference".as_ref(),
        input.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("1 of 1 truth light(s) matched"), "{stdout}");
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&a).unwrap()).unwrap();
    let p = &j["reference"]["matching"]["pairs"][0];
    assert_eq!(p["found"], 0);
    assert!(p["angle_deg"].as_f64().unwrap() < 1e-6, "{p}");
    assert!(
        (p["power_ratio"].as_f64().unwrap() - 1.0).abs() < 1e-12,
        "{p}"
    );
    let b = dir.path().join("b.json");
    let o = run(&[
        input.as_os_str(),
        "--out".as_ref(),
        b.as_os_str(),
        "--reference".as_ref(),
        a.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("1 of 1 truth light(s) matched"));
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"x\": 1}").unwrap();
    let c = dir.path().join("c.json");
    let o = run(&[
        input.as_os_str(),
        "--out".as_ref(),
        c.as_os_str(),
        "--reference".as_ref(),
        bad.as_os_str(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("bad.json"));
}
