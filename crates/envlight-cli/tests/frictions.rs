//! What a new user ran into, through the binary: each message names what the command that printed
//! it accepts, nothing is said twice, and the files envlight writes are described by `info`.

use envlight_core::io::read_map;
use envlight_core::{ktx2, Frame, MapShape};
use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{fixture, run, small_scan};

fn ok(args: &[&str]) -> Output {
    let o = run(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A small equirect copy of a fixture (fast to convolve).
fn small(dir: &Path, name: &str, n: usize) -> PathBuf {
    let src = read_map(&fixture(&format!("hdri/{name}.exr")), &Default::default())
        .unwrap()
        .map;
    let m = src.resample(MapShape::equirect(n), None, Frame::Z_UP, Frame::Z_UP);
    let p = dir.join(format!("{name}{n}.exr"));
    envlight_core::io::write_map(&p, &m, Default::default(), false).unwrap();
    p
}

fn scene(dir: &Path, name: &str, env: &str, shininess: f64) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!(
            r#"{{ "environment": {{ {env} }},
  "camera": {{ "width": 48, "height": 32, "vfov_deg": 40, "position": [0, -3, 1.2], "look_at": [0, 0, 0.4] }},
  "ao": {{ "samples": 8 }},
  "objects": [
    {{ "name": "teapot", "shape": {{ "kind": "teapot" }}, "fit": 0.6,
      "material": {{ "kd": [0.6, 0.1, 0.1], "ks": [0.3, 0.3, 0.3], "shininess": {shininess} }} }},
    {{ "name": "table", "shape": {{ "kind": "box", "size": [2, 1.2, 0.05] }}, "real": true,
      "material": {{ "kd": [0.5, 0.5, 0.5], "ks": [0.1, 0.1, 0.1], "shininess": 20 }}, "transform": {{ "translate": [0, 0, -0.025] }} }} ] }}"#
        ),
    )
    .unwrap();
    p
}

#[test]
fn a_missing_input_is_named_once() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    let o = run(&["convolve", "nope.exr", "--out", out.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(e.contains("nope.exr"), "{e}");
    // The OS message once, not once per layer of context.
    assert_eq!(e.matches("No such file").count(), 1, "{e}");
}

#[test]
fn help_shows_the_defaults() {
    let h = text(&ok(&["convolve", "--help"]).stdout);
    assert!(h.contains("[default: fast"), "{h}");
    let h = text(&ok(&["capture", "--help"]).stdout);
    for want in ["[default: 256]", "[default: angular]", "--force", "Replace"] {
        assert!(h.contains(want), "capture --help lacks {want}: {h}");
    }
}

/// The hall fixture has negative values (counted by `info --json`): export-scene loads it in
/// three steps and says so once, in one line with that count; it prints only final paths, and
/// the --supersample the aliasing warning advises is accepted and silences it.
#[test]
fn export_scene_says_things_once_and_prints_final_paths() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let hall = fixture("hdri/hall.exr");
    let info = ok(&["info", hall.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    let negative = v["input"]["invalid_values"]["negative"].as_u64().unwrap();
    assert!(negative > 0);
    let env = format!(r#""map": {:?}"#, hall.to_str().unwrap());
    let sc = scene(t, "s.json", &env, 60.0);
    let glb = t.join("s.glb");
    let o = ok(&[
        "export-scene",
        sc.to_str().unwrap(),
        "--out",
        glb.to_str().unwrap(),
        "-q",
    ]);
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("negative channel values"))
        .collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].contains(&format!("{negative} negative")) && !lines[0].contains("0 NaN"),
        "{err}"
    );
    assert!(
        !out.contains(".env.tmp") && !out.contains("s.env/work"),
        "{out}"
    );
    for f in [
        "irradiance.ktx2",
        "specular_ggx.ktx2",
        "specular_phong.ktx2",
        "lightprobe.json",
    ] {
        let p = t.join("s.env").join(f);
        assert!(
            p.is_file() && out.contains(&p.display().to_string()),
            "{f}: {out}"
        );
    }
    // The advice names a flag export-scene takes; following it, the warning goes.
    let advice = err
        .lines()
        .find(|l| l.contains("aliases"))
        .expect("hall at the default sizes aliases the GGX 0.2 level");
    let k: String = advice
        .split("--supersample ")
        .nth(1)
        .expect("advice names --supersample")
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    let o = ok(&[
        "export-scene",
        sc.to_str().unwrap(),
        "--out",
        glb.to_str().unwrap(),
        "-q",
        "--force",
        "--supersample",
        &k,
    ]);
    assert!(!text(&o.stderr).contains("aliases"), "{}", text(&o.stderr));
}

/// A scene with only a maps folder renders, with the folder's sharpest map behind the objects:
/// the same picture as with that map given as environment.map. A material the folder lacks gets
/// an error listing what maps.json offers.
#[test]
fn maps_only_scene_renders_with_the_sharpest_map_behind() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let input = small(t, "venice", 16);
    let maps = t.join("maps");
    ok(&[
        "convolve",
        input.to_str().unwrap(),
        "--shininess",
        "5,20,60",
        "--size",
        "16",
        "--out",
        maps.to_str().unwrap(),
        "-q",
    ]);
    let a = scene(t, "a.json", r#""maps": "maps""#, 60.0);
    let o = ok(&[
        "render",
        a.to_str().unwrap(),
        "--out",
        t.join("a.png").to_str().unwrap(),
        "-q",
    ]);
    assert!(
        text(&o.stderr).contains("specular_s60.exr"),
        "{}",
        text(&o.stderr)
    );
    // The top row sees only the background (the camera looks down at the teapot): it is the
    // same as a scene whose environment.map is that map, and not the same as another map's.
    let top = |name: &str| -> Vec<[f32; 3]> {
        let (w, _, d, _) =
            envlight_core::io::read_image(&t.join(name), &Default::default()).unwrap();
        d[..w].to_vec()
    };
    for (file, same) in [("specular_s60.exr", true), ("specular_s5.exr", false)] {
        let env = format!(r#""map": "maps/{file}""#);
        let b = scene(t, "b.json", &env, 60.0);
        let png = t.join("b.png");
        ok(&[
            "render",
            b.to_str().unwrap(),
            "--out",
            png.to_str().unwrap(),
            "-q",
            "--force",
        ]);
        assert_eq!(top("a.exr") == top("b.exr"), same, "{file}");
    }

    let c = scene(t, "c.json", r#""maps": "maps""#, 200.0);
    let o = run(&[
        "render",
        c.to_str().unwrap(),
        "--out",
        t.join("c.png").to_str().unwrap(),
        "-q",
    ]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("offers irradiance and shininess 5, 20, 60") && e.contains("missing: 200"),
        "{e}"
    );
}

/// `info` describes the KTX2 files convolve writes (checked against the decoder), and export's
/// irradiance cube has the same 32² default as convolve --format ktx2.
#[test]
fn info_reads_ktx2_and_export_irradiance_is_small() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let input = small(t, "venice", 32);
    let k = t.join("k");
    ok(&[
        "convolve",
        input.to_str().unwrap(),
        "--format",
        "ktx2",
        "--shininess",
        "5,60",
        "--size",
        "16",
        "--out",
        k.to_str().unwrap(),
        "-q",
    ]);
    let p = k.join("specular_phong.ktx2");
    let cube = ktx2::decode_cube(&std::fs::read(&p).unwrap()).unwrap();
    let o = ok(&["info", p.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["texel_format"], cube.format.name());
    assert_eq!(v["faces"], 6);
    let levels = v["levels"].as_array().unwrap();
    assert_eq!(levels.len(), cube.levels.len());
    for (l, m) in levels.iter().zip(&cube.levels) {
        assert_eq!(l["face_size"].as_u64().unwrap() as usize, m.shape().width);
        let mean = m.stats().mean;
        for c in 0..3 {
            assert_eq!(l["mean"][c].as_f64().unwrap() as f32, mean[c]);
        }
    }
    assert_eq!(levels[0]["as_exr"], "specular_s60.exr");
    assert!(v["maps_json"]["entry"]["file"] == "specular_phong.ktx2");
    let txt = text(&ok(&["info", p.to_str().unwrap()]).stdout);
    assert!(
        txt.contains("6 faces") && txt.contains("Phong s = 5"),
        "{txt}"
    );

    // A map folder with a 64² irradiance: export writes a 32² irradiance cube by default.
    let maps = t.join("maps");
    ok(&[
        "convolve",
        input.to_str().unwrap(),
        "--shininess",
        "5",
        "--size",
        "64",
        "--out",
        maps.to_str().unwrap(),
        "-q",
    ]);
    for (extra, want) in [(None, 32), (Some("8"), 8)] {
        let e = t.join(format!("e{want}"));
        let mut args = vec![
            "export",
            maps.to_str().unwrap(),
            "--format",
            "ktx2",
            "--out",
            e.to_str().unwrap(),
        ];
        if let Some(n) = extra {
            args.extend(["--irradiance-size", n]);
        }
        ok(&args);
        let irr = ktx2::decode_cube(&std::fs::read(e.join("irradiance.ktx2")).unwrap()).unwrap();
        assert_eq!(irr.levels[0].shape().width, want);
        let spec =
            ktx2::decode_cube(&std::fs::read(e.join("specular_phong.ktx2")).unwrap()).unwrap();
        assert_eq!(
            spec.levels[0].shape().width,
            64,
            "the specular keeps the maps' size"
        );
    }
}

/// capture names the response it used (summary line and orientations JSON) and, with holes,
/// points at --fill.
#[test]
fn capture_says_which_response_and_where_fill_helps() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let scan = small_scan(t);
    let env = t.join("env.exr");
    let o = ok(&[
        "capture",
        scan.to_str().unwrap(),
        "--out",
        env.to_str().unwrap(),
        "-q",
    ]);
    let out = text(&o.stdout);
    let orient = |p: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(t.join(p)).unwrap()).unwrap()
    };
    // No response.json yet: calibrated from the scan.
    assert!(out.contains("response: calibrated from the scan"), "{out}");
    assert_eq!(
        orient("env.orientations.json")["response"]["source"],
        "scan"
    );
    // A 6 s scan leaves holes: the hint names --fill; with --fill none are left and no hint.
    let holes = out
        .lines()
        .find(|l| l.starts_with("merge:"))
        .unwrap()
        .to_string();
    assert!(!holes.contains(" 0 holes"), "{holes}");
    assert!(out.contains("pass --fill"), "{out}");
    let resp = t.join("env.response.json");
    let o = ok(&[
        "capture",
        scan.to_str().unwrap(),
        "--out",
        t.join("b.exr").to_str().unwrap(),
        "--response",
        resp.to_str().unwrap(),
        "--fill",
        "-q",
    ]);
    let out = text(&o.stdout);
    assert!(
        out.contains(&format!("response: {} (--response", resp.display())),
        "{out}"
    );
    assert!(!out.contains("pass --fill"), "{out}");
    let j = orient("b.orientations.json");
    assert_eq!(j["response"]["source"], "file");
    assert_eq!(j["response"]["file"], resp.to_str().unwrap());
}

/// `convolve --supersample auto` is the smallest k for which `--supersample k` does not warn of
/// aliasing (and k − 1 does).
#[test]
fn supersample_auto_is_the_smallest_that_does_not_alias() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let input = small(t, "venice", 32);
    let conv = |name: &str, extra: &[&str]| -> (String, serde_json::Value) {
        let out = t.join(name);
        let mut args = vec![
            "convolve",
            input.to_str().unwrap(),
            "--shininess",
            "1,20",
            "--size",
            "16",
            "--out",
            out.to_str().unwrap(),
            "-q",
        ];
        args.extend_from_slice(extra);
        let o = ok(&args);
        let j =
            serde_json::from_str(&std::fs::read_to_string(out.join("maps.json")).unwrap()).unwrap();
        (text(&o.stderr), j)
    };
    let (err, j) = conv("auto", &["--supersample", "auto"]);
    assert!(!err.contains("aliases"), "{err}");
    let k = j["supersample"].as_u64().unwrap();
    assert!(k > 1, "a 64×32 map aliases s = 20 at k = 1");
    let (err, _) = conv("k", &["--supersample", &k.to_string()]);
    assert!(!err.contains("aliases"), "{err}");
    let (err, _) = conv("k-1", &["--supersample", &(k - 1).to_string()]);
    assert!(err.contains("aliases"), "k − 1 = {}: {err}", k - 1);
}
