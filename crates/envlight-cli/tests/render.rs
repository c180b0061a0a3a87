//! `envlight bake-ao`, `render` and `compare` end to end: a scene renders to PNG + EXR, outputs are
//! never overwritten without --force, bad scenes and meshes give exit 1 with the file named and no
//! output, and on three real HDRIs the exact maps are closer to the path-traced reference than the
//! MIP-mapping baseline (the paper's Fig. 4 claim).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_envlight"))
        .args(args)
        .output()
        .expect("run envlight")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn hdri(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/hdri")
        .join(name)
}

fn scene(dir: &Path, name: &str, objects: &str, extra: &str) -> PathBuf {
    let text = format!(
        r#"{{ "environment": {{ "map": "{}", "size": 16 }},
  "camera": {{ "width": 64, "height": 48, "vfov_deg": 40, "position": [0.3, -1.4, 0.6], "look_at": [0, 0, 0.15] }},
  "objects": [{objects}], "ao": {{ "samples": 16, "lightmap_size": 32 }} {extra} }}"#,
        hdri("hall.exr").display()
    );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const TEAPOT_ON_TABLE: &str = r#"
  { "name": "teapot", "shape": { "kind": "teapot" }, "fit": 0.4,
    "material": { "kd": [0.5, 0.2, 0.1], "ks": [0.3, 0.3, 0.3], "shininess": 60 } },
  { "name": "table", "shape": { "kind": "box", "size": [1.5, 1.0, 0.04] }, "real": true,
    "transform": { "translate": [0, 0, -0.02] }, "material": { "kd": [0.4, 0.3, 0.2], "ks": [0, 0, 0], "shininess": 1 } }"#;

#[test]
fn render_and_bake_write_their_outputs_once() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(dir.path(), "scene.json", TEAPOT_ON_TABLE, "");
    let out = dir.path().join("img.png");
    let o = run(&[
        "render",
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.is_file() && out.with_extension("exr").is_file());
    let png = image::open(&out).unwrap().to_rgb8();
    assert_eq!(png.dimensions(), (64, 48));
    // No overwrite without --force, and the file is untouched.
    let before = std::fs::read(&out).unwrap();
    let o = run(&[
        "render",
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("already exists"), "{}", stderr(&o));
    assert_eq!(before, std::fs::read(&out).unwrap());
    for m in ["mip", "path"] {
        let p = dir.path().join(format!("{m}.png"));
        let o = run(&[
            "render",
            s.to_str().unwrap(),
            "--out",
            p.to_str().unwrap(),
            "--method",
            m,
            "--max-spp",
            "8",
            "-q",
        ]);
        assert!(o.status.success(), "{m}: {}", stderr(&o));
    }
    let ao = dir.path().join("ao");
    let o = run(&[
        "bake-ao",
        s.to_str().unwrap(),
        "--out",
        ao.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ao.join("ao.json")).unwrap()).unwrap();
    assert_eq!(j["objects"][0]["kind"], "vertex");
    assert_eq!(j["objects"][1]["kind"], "lightmap");
    for f in [
        "teapot.ao.json",
        "table.ao.exr",
        "table.ao_real.exr",
        "table.shadow.exr",
    ] {
        assert!(ao.join(f).is_file(), "{f}");
    }
    // The teapot darkens the table under it: the shadow ratio has dark texels.
    let (_, _, shadow, _) =
        envlight_core::io::read_image(&ao.join("table.shadow.exr"), &Default::default()).unwrap();
    assert!(shadow.iter().any(|p| p[0] < 0.6));
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn bad_scenes_are_refused_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("oob.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 5\n").unwrap();
    std::fs::write(d.join("nan.obj"), "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    std::fs::write(d.join("huge.ply"), "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 4000000000\nproperty list uchar int vertex_indices\nend_header\n").unwrap();
    let obj = |mesh: &str| format!(r#"{{ "name": "m", "mesh": "{mesh}" }}"#);
    let cases: Vec<(PathBuf, &str, &str)> = vec![
        (
            scene(d, "missing.json", &obj("nowhere.obj"), ""),
            "nowhere.obj",
            "No such file",
        ),
        (
            scene(d, "oob.json", &obj("oob.obj"), ""),
            "oob.obj",
            "out of bounds",
        ),
        (
            scene(d, "nan.json", &obj("nan.obj"), ""),
            "nan.obj",
            "non-finite",
        ),
        (
            scene(d, "huge.json", &obj("huge.ply"), ""),
            "huge.ply",
            "exceeds the limit",
        ),
        (
            scene(d, "typo.json", TEAPOT_ON_TABLE, r#", "tonemapp": {}"#),
            "typo.json",
            "unknown field",
        ),
        (
            scene(
                d,
                "allreal.json",
                r#"{ "shape": { "kind": "plane", "size": [1, 1] }, "real": true }"#,
                "",
            ),
            "allreal.json",
            "nothing virtual",
        ),
        (
            scene(
                d,
                "kd.json",
                r#"{ "shape": { "kind": "cup" }, "material": { "kd": [2, 0, 0], "ks": [0, 0, 0], "shininess": 5 } }"#,
                "",
            ),
            "kd.json",
            "material.kd",
        ),
        (
            scene(
                d,
                "both.json",
                r#"{ "shape": { "kind": "cup" }, "mesh": "oob.obj" }"#,
                "",
            ),
            "both.json",
            "exactly one",
        ),
    ];
    std::fs::write(d.join("garbage.json"), "{ not json").unwrap();
    let mut cases = cases;
    cases.push((d.join("garbage.json"), "garbage.json", "invalid scene"));
    for (s, name, word) in &cases {
        let out = d.join("out.png");
        let o = run(&[
            "render",
            s.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "-q",
        ]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{}: {e}", s.display());
        assert!(
            e.contains(name) && e.contains(word),
            "{}: expected '{name}' and '{word}' in: {e}",
            s.display()
        );
        assert!(!e.contains("panicked"), "{e}");
        assert!(!out.exists() && !out.with_extension("exr").exists());
    }
}

#[test]
fn ours_is_closer_to_the_path_traced_reference_than_mip_on_three_hdris() {
    // Small but real: 120×90, reference capped at 512 spp. The README's table is the full-size run.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cmp");
    let o = run(&[
        "compare",
        "--hdri",
        "sky,studio,hall",
        "--width",
        "120",
        "--height",
        "90",
        "--max-spp",
        "512",
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("compare.json")).unwrap()).unwrap();
    let rows = j["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    for r in rows {
        let (o, m) = (&r["ours"], &r["mip"]);
        let f = |v: &serde_json::Value| v.as_f64().unwrap();
        assert!(f(&o["srgb_rmse"]) < f(&m["srgb_rmse"]), "{r}");
        assert!(f(&o["ssim"]) > f(&m["ssim"]), "{r}");
        assert!(f(&o["relative_rmse"]) < f(&m["relative_rmse"]), "{r}");
        assert!(r["object_pixels"].as_u64().unwrap() > 500, "{r}");
    }
    for f in [
        "sky_figure.png",
        "hall_maps.png",
        "studio_reference.exr",
        "hall_diff_mip.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
}

#[test]
fn a_proxy_mesh_without_uvs_still_gets_a_lightmap_and_a_shadow() {
    let dir = tempfile::tempdir().unwrap();
    // A 2 m floor as an OBJ quad (no UVs), a ball resting on it.
    std::fs::write(
        dir.path().join("floor.obj"),
        "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nf 1 2 3\nf 1 3 4\n",
    )
    .unwrap();
    let s = scene(
        dir.path(),
        "s.json",
        r#"{ "name": "ball", "shape": { "kind": "sphere", "radius": 0.2 }, "transform": { "translate": [0, 0, 0.2] } },
           { "name": "floor", "mesh": "floor.obj", "real": true }"#,
        "",
    );
    let ao = dir.path().join("ao");
    let o = run(&[
        "bake-ao",
        s.to_str().unwrap(),
        "--out",
        ao.to_str().unwrap(),
        "--lightmap-size",
        "64",
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ao.join("ao.json")).unwrap()).unwrap();
    assert_eq!(j["objects"][1]["kind"], "lightmap");
    let (_, _, shadow, _) =
        envlight_core::io::read_image(&ao.join("floor.shadow.exr"), &Default::default()).unwrap();
    let darkest = shadow.iter().map(|p| p[0]).fold(1.0f32, f32::min);
    assert!(
        darkest < 0.5,
        "no contact shadow under the ball (darkest {darkest})"
    );
}
