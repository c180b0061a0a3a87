//! `envlight export-scene` (issue 17, part 4): the .glb re-read by the `gltf` crate (its validation
//! and import, which decodes the embedded PNG), an independent structural check (every view inside
//! the buffer, every accessor inside its view, indices in range) with a tampered file as negative
//! control, geometry equal to envlight's own placed meshes in the stated frame, AO equal to what
//! `envlight bake-ao` writes for the same scene (lightmap → occlusion texture on TEXCOORD_1 within
//! 8-bit rounding; per vertex → COLOR_0 exactly), the material mapping (kd, metallic 0, F0 = ks,
//! roughness whose GGX lobe has the Phong lobe's half-width — checked with a GGX formula written
//! here), the camera, the environment files (byte-equal to `envlight convolve --format ktx2` and
//! `envlight export --sh three` run directly), and the refusals.

use envlight_render::scene::SceneFile;
use glam::{Quat, Vec3};
use std::path::{Path, PathBuf};
use std::process::Command;

fn envlight(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_envlight"))
        .args(args)
        .output()
        .expect("run envlight")
}

fn ok(args: &[&str]) -> String {
    let o = envlight(args);
    assert!(
        o.status.success(),
        "envlight {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// Small maps and few AO directions: the checks are about the files, not the maps' accuracy.
const SMALL: [&str; 8] = [
    "--size",
    "16",
    "--ggx",
    "gltf:4",
    "--irradiance-size",
    "8",
    "--ao-samples",
    "16",
];

/// Splits a GLB into (JSON, BIN) by its own header, independently of the gltf crate.
fn split_glb(b: &[u8]) -> (serde_json::Value, Vec<u8>) {
    let u = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as usize;
    assert_eq!(&b[0..4], b"glTF");
    assert_eq!(u(4), 2, "GLB version");
    assert_eq!(u(8), b.len(), "GLB length field");
    let jl = u(12);
    assert_eq!(&b[16..20], b"JSON");
    assert_eq!(jl % 4, 0);
    let json = serde_json::from_slice(&b[20..20 + jl]).expect("JSON chunk");
    let o = 20 + jl;
    let bl = u(o);
    assert_eq!(&b[o + 4..o + 8], b"BIN\0");
    assert_eq!(o + 8 + bl, b.len(), "BIN chunk ends the file");
    (json, b[o + 8..o + 8 + bl].to_vec())
}

/// Independent structural check of a glTF's buffers and accessors: Err names the first problem.
fn check_structure(j: &serde_json::Value, bin: &[u8]) -> Result<(), String> {
    let buffers = j["buffers"].as_array().ok_or("no buffers")?;
    if buffers.len() != 1 || buffers[0]["byteLength"].as_u64() != Some(bin.len() as u64) {
        return Err(format!(
            "buffer length {:?} vs BIN {}",
            buffers[0]["byteLength"],
            bin.len()
        ));
    }
    let views = j["bufferViews"].as_array().ok_or("no views")?;
    for (k, v) in views.iter().enumerate() {
        let off = v["byteOffset"].as_u64().unwrap_or(0);
        let len = v["byteLength"].as_u64().ok_or("view without length")?;
        if off + len > bin.len() as u64 {
            return Err(format!(
                "bufferView {k} [{off}, {}) outside the buffer",
                off + len
            ));
        }
    }
    let acc = j["accessors"].as_array().ok_or("no accessors")?;
    for (k, a) in acc.iter().enumerate() {
        let comps = match a["type"].as_str() {
            Some("SCALAR") => 1,
            Some("VEC2") => 2,
            Some("VEC3") => 3,
            Some("VEC4") => 4,
            t => return Err(format!("accessor {k}: type {t:?}")),
        };
        let size = match a["componentType"].as_u64() {
            Some(5126) | Some(5125) => 4,
            Some(5123) => 2,
            c => return Err(format!("accessor {k}: componentType {c:?}")),
        };
        let v = &views[a["bufferView"].as_u64().ok_or("accessor without view")? as usize];
        let need =
            a["byteOffset"].as_u64().unwrap_or(0) + a["count"].as_u64().unwrap() * comps * size;
        if need > v["byteLength"].as_u64().unwrap() {
            return Err(format!(
                "accessor {k} needs {need} bytes, its view has {}",
                v["byteLength"]
            ));
        }
        if a["byteOffset"].as_u64().unwrap_or(0) % size != 0
            || v["byteOffset"].as_u64().unwrap_or(0) % size != 0
        {
            return Err(format!("accessor {k} misaligned"));
        }
    }
    for m in j["meshes"].as_array().ok_or("no meshes")? {
        for p in m["primitives"].as_array().unwrap() {
            let nv = acc[p["attributes"]["POSITION"].as_u64().ok_or("no POSITION")? as usize]
                ["count"]
                .as_u64()
                .unwrap();
            for (_, a) in p["attributes"].as_object().unwrap() {
                if acc[a.as_u64().unwrap() as usize]["count"].as_u64() != Some(nv) {
                    return Err("attribute counts differ".into());
                }
            }
            // Khronos' validator: TEXCOORD_n / COLOR_n numbered from 0 without gaps.
            for sem in ["TEXCOORD_", "COLOR_"] {
                let mut have: Vec<u32> = p["attributes"]
                    .as_object()
                    .unwrap()
                    .keys()
                    .filter_map(|k| k.strip_prefix(sem).map(|n| n.parse().unwrap()))
                    .collect();
                have.sort();
                if have.iter().enumerate().any(|(k, &n)| n != k as u32) {
                    return Err(format!("{sem}n not continuous from 0: {have:?}"));
                }
            }
            let ia = &acc[p["indices"].as_u64().ok_or("no indices")? as usize];
            let v = &views[ia["bufferView"].as_u64().unwrap() as usize];
            let off = v["byteOffset"].as_u64().unwrap_or(0) as usize;
            for c in bin[off..off + 4 * ia["count"].as_u64().unwrap() as usize].chunks_exact(4) {
                if u32::from_le_bytes(c.try_into().unwrap()) as u64 >= nv {
                    return Err("index out of range".into());
                }
            }
        }
    }
    Ok(())
}

/// The GGX lobe D_α(h)·(r·ω) at angle θ from r, over its peak (α = r²): written here from the
/// GGX formula D = α²/(π((n·h)²(α²−1)+1)²), n·h = cos(θ/2) for N = V = R.
fn ggx_lobe_ratio(roughness: f64, theta: f64) -> f64 {
    let a2 = roughness.powi(4);
    let d = |nh: f64| a2 / (std::f64::consts::PI * (nh * nh * (a2 - 1.0) + 1.0).powi(2));
    d((theta / 2.0).cos()) * theta.cos() / d(1.0)
}

fn scene_world(scene: &Path) -> envlight_render::World {
    let sf = SceneFile::load(scene).unwrap();
    envlight_render::World::new(
        sf.instances()
            .unwrap()
            .into_iter()
            .map(|(i, _)| i)
            .collect(),
    )
}

fn gl(v: Vec3) -> [f32; 3] {
    [v.x, v.z, -v.y]
}

/// Writes a scene with a virtual box (lightmap UVs → occlusion texture), a virtual sphere (per
/// vertex AO) and a real table proxy under them (occludes only).
fn write_test_scene(dir: &Path) -> PathBuf {
    let venice = s(&root().join("fixtures/hdri/venice.exr"));
    let scene = serde_json::json!({
        "environment": { "map": venice },
        "camera": { "width": 96, "height": 64, "vfov_deg": 45, "position": [0.3, -1.2, 0.6], "look_at": [0, 0, 0.1] },
        "objects": [
            { "name": "box", "shape": { "kind": "box", "size": [0.2, 0.2, 0.2] },
              "transform": { "translate": [-0.15, 0, 0.1] },
              "material": { "kd": [0.2, 0.5, 0.3], "ks": [0.1, 0.2, 0.3], "shininess": 20 } },
            { "name": "ball", "shape": { "kind": "sphere", "radius": 0.1 },
              "transform": { "translate": [0.15, 0, 0.1] },
              "material": { "kd": [0.6, 0.6, 0.6], "ks": [0.3, 0.3, 0.3], "shininess": 200 } },
            { "name": "table", "shape": { "kind": "box", "size": [1, 1, 0.04] }, "real": true,
              "transform": { "translate": [0, 0, -0.02] } } ],
        "ao": { "samples": 16, "lightmap_size": 32, "seed": 3 }
    });
    let p = dir.join("scene.json");
    std::fs::write(&p, serde_json::to_string_pretty(&scene).unwrap()).unwrap();
    p
}

#[test]
fn glb_of_a_scene_with_lightmap_and_vertex_ao() {
    let t = tempfile::tempdir().unwrap();
    let scene = write_test_scene(t.path());
    let out = t.path().join("out.glb");
    let (sc, o) = (s(&scene), s(&out));
    let mut argv = vec!["export-scene", &sc, "--out", &o];
    argv.extend(SMALL);
    ok(&argv);
    let bytes = std::fs::read(&out).unwrap();

    // The gltf crate: validation (from_slice) and import (buffers + the PNG decoded).
    let g = gltf::Gltf::from_slice(&bytes).expect("gltf validates the glb");
    let (doc, buffers, images) = gltf::import_slice(&bytes).expect("gltf imports the glb");
    assert!(g.extensions_used().any(|e| e == "KHR_materials_specular"));
    // Independent structure check, and a tampered copy as negative control.
    let (json, bin) = split_glb(&bytes);
    check_structure(&json, &bin).unwrap();
    let mut bad = json.clone();
    let n0 = bad["accessors"][0]["count"].as_u64().unwrap();
    bad["accessors"][0]["count"] = (n0 + 1).into();
    assert!(
        check_structure(&bad, &bin).is_err(),
        "one vertex too many must be caught"
    );
    let mut bad = json.clone();
    for m in bad["meshes"].as_array_mut().unwrap() {
        m["primitives"][0]["attributes"]
            .as_object_mut()
            .unwrap()
            .remove("TEXCOORD_0");
    }
    assert!(
        check_structure(&bad, &bin).is_err(),
        "TEXCOORD_1 without TEXCOORD_0 must be caught"
    );
    let mut bad = json.clone();
    bad["bufferViews"][0]["byteLength"] = (bin.len() as u64 + 4).into();
    assert!(
        check_structure(&bad, &bin).is_err(),
        "a view past the buffer must be caught"
    );

    // Objects: the two virtual ones, not the proxy.
    let names: Vec<&str> = doc.meshes().map(|m| m.name().unwrap()).collect();
    assert_eq!(names, ["box", "ball"]);
    let world = scene_world(&scene);
    let bake = t.path().join("bake");
    ok(&[
        "bake-ao",
        &s(&scene),
        "--out",
        &s(&bake),
        "--samples",
        "16",
        "-q",
    ]);
    let sf = SceneFile::load(&scene).unwrap();
    for mesh in doc.meshes() {
        let name = mesh.name().unwrap();
        let inst = world.instances.iter().find(|i| i.name == name).unwrap();
        let prim = mesh.primitives().next().unwrap();
        let r = prim.reader(|b| Some(&buffers[b.index()]));
        // Geometry: envlight's placed mesh in glTF's frame (x, z, −y), bit for bit.
        let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
        let want: Vec<[f32; 3]> = inst.mesh.positions.iter().map(|&p| gl(p)).collect();
        assert_eq!(pos, want, "{name}: positions");
        let nrm: Vec<[f32; 3]> = r.read_normals().unwrap().collect();
        for (n, m) in nrm.iter().zip(&inst.mesh.normals) {
            assert!(
                (Vec3::from(*n) - Vec3::from(gl(*m))).length() < 1e-6,
                "{name}: normals"
            );
        }
        let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
        assert_eq!(
            idx,
            inst.mesh
                .indices
                .iter()
                .flatten()
                .copied()
                .collect::<Vec<_>>()
        );
        // Up is +y: both objects stand on the table top (envlight z = 0).
        let ymin = pos.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
        assert!(ymin.abs() < 1e-5, "{name}: lowest point y = {ymin}");
        // Material mapping.
        let m = prim.material();
        let em = &sf
            .objects
            .iter()
            .find(|o| o.name.as_deref() == Some(name))
            .unwrap()
            .material;
        let pbr = m.pbr_metallic_roughness();
        assert_eq!(pbr.base_color_factor()[..3], em.kd);
        assert_eq!(pbr.metallic_factor(), 0.0);
        let rough = pbr.roughness_factor() as f64;
        let hw = 0.5f64.powf(1.0 / em.shininess).acos();
        let ratio = ggx_lobe_ratio(rough, hw);
        assert!(
            (ratio - 0.5).abs() < 1e-4,
            "{name}: GGX lobe at the Phong half-width is {ratio} of its peak"
        );
        let spec = m.specular().expect("KHR_materials_specular");
        for c in 0..3 {
            assert!(
                (spec.specular_color_factor()[c] * 0.04 - em.ks[c]).abs() < 1e-6,
                "{name}: F0 = ks"
            );
        }
        assert_eq!(spec.specular_factor(), 1.0);
        // AO: the bake-ao CLI's files for the same scene are the oracle.
        let entry = |f: &str| bake.join(f);
        match m.occlusion_texture() {
            Some(occ) => {
                assert_eq!(name, "box", "only the box has lightmap UVs");
                assert_eq!(occ.tex_coord(), 1);
                let uv1: Vec<[f32; 2]> = r
                    .read_tex_coords(1)
                    .expect("TEXCOORD_1")
                    .into_f32()
                    .collect();
                let want: Vec<[f32; 2]> = inst
                    .mesh
                    .lightmap_uv
                    .as_ref()
                    .unwrap()
                    .iter()
                    .map(|u| u.to_array())
                    .collect();
                assert_eq!(uv1, want);
                let uv0: Vec<[f32; 2]> = r
                    .read_tex_coords(0)
                    .expect("TEXCOORD_0")
                    .into_f32()
                    .collect();
                assert_eq!(
                    uv0, uv1,
                    "TEXCOORD_0 repeats the lightmap UVs (glTF's continuity rule)"
                );
                let img = &images[occ.texture().source().index()];
                let (w, h, lm, _) =
                    envlight_core::io::read_image(&entry("box.ao.exr"), &Default::default())
                        .unwrap();
                assert_eq!((img.width as usize, img.height as usize), (w, h));
                assert_eq!(img.format, gltf::image::Format::R8G8B8);
                let mut max = 0.0f32;
                for (k, px) in lm.iter().enumerate() {
                    let v = img.pixels[3 * k] as f32 / 255.0;
                    max = max.max((v - px[0]).abs());
                }
                // 8-bit storage: half a step of rounding.
                assert!(
                    max <= 0.5 / 255.0 + 1e-6,
                    "box: occlusion texture vs bake-ao: {max}"
                );
                // Not trivial: the bottom face touches the table, the top sees the sky.
                let (lo, hi) = lm
                    .iter()
                    .fold((1f32, 0f32), |(a, b), p| (a.min(p[0]), b.max(p[0])));
                assert!(lo < 0.2 && hi > 0.9, "box AO range {lo}..{hi}");
                let samp = occ.texture().sampler();
                assert_eq!(samp.wrap_s(), gltf::texture::WrappingMode::ClampToEdge);
                assert!(r.read_colors(0).is_none());
            }
            None => {
                assert_eq!(name, "ball");
                assert!(r.read_tex_coords(1).is_none());
                let col: Vec<[f32; 3]> =
                    r.read_colors(0).expect("COLOR_0").into_rgb_f32().collect();
                let j: serde_json::Value =
                    serde_json::from_str(&std::fs::read_to_string(entry("ball.ao.json")).unwrap())
                        .unwrap();
                let want: Vec<f32> = j["ao"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap() as f32)
                    .collect();
                assert_eq!(col.len(), want.len());
                for (c, w) in col.iter().zip(&want) {
                    assert_eq!(*c, [*w; 3], "ball: COLOR_0 = bake-ao's vertex AO");
                }
                let lo = want.iter().copied().fold(1.0, f32::min);
                assert!(
                    lo < 0.5,
                    "the ball's underside near the table is occluded ({lo})"
                );
            }
        }
    }
    // The camera: forward = look_at − position, yfov = vfov, in the glTF frame.
    let cam_node = doc.nodes().find(|n| n.camera().is_some()).unwrap();
    let (tr, rot, _) = cam_node.transform().decomposed();
    assert_eq!(tr, gl(Vec3::new(0.3, -1.2, 0.6)));
    let q = Quat::from_array(rot);
    let fwd = q * Vec3::NEG_Z;
    let want = Vec3::from(gl(Vec3::new(-0.3, 1.2, -0.5))).normalize();
    assert!(
        (fwd - want).length() < 1e-5,
        "camera forward {fwd} vs {want}"
    );
    let up = q * Vec3::Y;
    assert!(
        up.dot(Vec3::Y) > 0.8 && up.dot(fwd).abs() < 1e-5,
        "camera up {up}"
    );
    match cam_node.camera().unwrap().projection() {
        gltf::camera::Projection::Perspective(p) => {
            assert!((p.yfov() - 45f32.to_radians()).abs() < 1e-5);
            assert!((p.aspect_ratio().unwrap() - 1.5).abs() < 1e-5);
        }
        _ => panic!("perspective camera expected"),
    }

    // The environment: the exporters' own files, byte for byte.
    let env = t.path().join("out.env");
    let venice = s(&root().join("fixtures/hdri/venice.exr"));
    let direct = t.path().join("direct_ggx");
    ok(&[
        "convolve",
        &venice,
        "--ggx",
        "gltf:4",
        "--format",
        "ktx2",
        "--size",
        "16",
        "--irradiance-size",
        "8",
        "--out",
        &s(&direct),
        "-q",
    ]);
    for f in ["specular_ggx.ktx2", "irradiance.ktx2"] {
        assert_eq!(
            std::fs::read(env.join(f)).unwrap(),
            std::fs::read(direct.join(f)).unwrap(),
            "{f}"
        );
    }
    let direct = t.path().join("direct_phong");
    ok(&[
        "convolve",
        &venice,
        "--shininess",
        "200,20",
        "--format",
        "ktx2",
        "--size",
        "16",
        "--irradiance-size",
        "8",
        "--out",
        &s(&direct),
        "-q",
    ]);
    assert_eq!(
        std::fs::read(env.join("specular_phong.ktx2")).unwrap(),
        std::fs::read(direct.join("specular_phong.ktx2")).unwrap()
    );
    let cube =
        envlight_core::ktx2::decode_cube(&std::fs::read(env.join("specular_phong.ktx2")).unwrap())
            .unwrap();
    assert_eq!(cube.levels.len(), 2, "one level per shininess");
    let direct = t.path().join("direct_sh");
    ok(&["export", &venice, "--sh", "three", "--out", &s(&direct)]);
    assert_eq!(
        std::fs::read(env.join("lightprobe.json")).unwrap(),
        std::fs::read(direct.join("lightprobe.json")).unwrap()
    );
    let ej: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(env.join("maps.json")).unwrap()).unwrap();
    assert_eq!(ej["phong_levels"], serde_json::json!([200.0, 20.0]));
    let gj: serde_json::Value =
        serde_json::from_str(doc.as_json().extras.as_ref().unwrap().get()).unwrap();
    assert_eq!(
        gj["envlight"]["environment"]["specular_ggx"],
        "out.env/specular_ggx.ktx2"
    );
}

#[test]
fn bundled_scene_exports_and_refuses_overwrite() {
    // docs/lights_shadow_scene.json: the teapot (no lightmap UVs: per-vertex AO) on a real table.
    let t = tempfile::tempdir().unwrap();
    let scene = s(&root().join("docs/lights_shadow_scene.json"));
    let out = t.path().join("teapot.glb");
    let o = s(&out);
    let mut argv = vec!["export-scene", &scene, "--out", &o];
    argv.extend(SMALL);
    ok(&argv);
    let bytes = std::fs::read(&out).unwrap();
    let (doc, buffers, _) = gltf::import_slice(&bytes).expect("gltf imports the glb");
    let (json, bin) = split_glb(&bytes);
    check_structure(&json, &bin).unwrap();
    let mesh = doc.meshes().next().unwrap();
    assert_eq!(doc.meshes().count(), 1, "the table proxy is not exported");
    assert_eq!(mesh.name(), Some("teapot"));
    let p = mesh.primitives().next().unwrap();
    let r = p.reader(|b| Some(&buffers[b.index()]));
    assert!(r.read_colors(0).is_some() && p.material().occlusion_texture().is_none());
    // s = 60: Phong half-width 8.69°; the half-width-matched GGX roughness (0.344) is below the
    // Blinn-Phong formula's (α = √(2/(s + 2)), r = √α = 0.424), whose lobe is wider.
    let rough = p.material().pbr_metallic_roughness().roughness_factor() as f64;
    let blinn = (2.0f64 / 62.0).sqrt().sqrt();
    assert!(rough < blinn, "{rough} vs {blinn}");
    assert!(
        ggx_lobe_ratio(blinn, 0.5f64.powf(1.0 / 60.0).acos()) > 0.7,
        "the Blinn formula's lobe is wider"
    );
    for f in [
        "specular_ggx.ktx2",
        "specular_phong.ktx2",
        "irradiance.ktx2",
        "lightprobe.json",
        "maps.json",
    ] {
        assert!(t.path().join("teapot.env").join(f).is_file(), "{f}");
    }

    // --cube-frame three: every cube mirrored in x, stated in envlight:frame. On the GL/Vulkan
    // table (face +X: s = −z, t = −y; −X: s = +z; ±Y, ±Z: s = ±x) the mirror swaps the ±X faces
    // and flips every face left-right; checked on the decoded strips (face f = rows f·N…(f+1)·N).
    let o3 = s(&t.path().join("three.glb"));
    let mut argv3 = vec![
        "export-scene",
        &scene,
        "--out",
        &o3,
        "--cube-frame",
        "three",
    ];
    argv3.extend(SMALL);
    ok(&argv3);
    for f in [
        "specular_ggx.ktx2",
        "specular_phong.ktx2",
        "irradiance.ktx2",
    ] {
        let read = |d: &str| {
            envlight_core::ktx2::decode_cube(&std::fs::read(t.path().join(d).join(f)).unwrap())
                .unwrap()
        };
        let (v, m) = (read("teapot.env"), read("three.env"));
        assert!(
            m.value("envlight:frame").unwrap().starts_with("three.js"),
            "{f}"
        );
        assert_eq!(v.value("envlight:levels"), m.value("envlight:levels"));
        assert_eq!(v.levels.len(), m.levels.len());
        for (a, b) in v.levels.iter().zip(&m.levels) {
            let n = a.shape().width;
            let at = |e: &envlight_core::EnvMap, face: usize, i: usize, j: usize| {
                e.data()[(face * n + j) * n + i]
            };
            for face in 0..6 {
                let src = [1, 0, 2, 3, 4, 5][face];
                for j in 0..n {
                    for i in 0..n {
                        assert_eq!(
                            at(b, face, i, j),
                            at(a, src, n - 1 - i, j),
                            "{f}: face {face} texel {i},{j}"
                        );
                    }
                }
            }
        }
    }
    let _ = std::fs::remove_file(t.path().join("three.glb"));
    let _ = std::fs::remove_dir_all(t.path().join("three.env"));

    // Refusals: existing output without --force (file untouched), not a .glb; --force replaces.
    let before = std::fs::read(&out).unwrap();
    let e = envlight(&argv);
    assert!(!e.status.success());
    let msg = String::from_utf8_lossy(&e.stderr);
    assert!(msg.contains(&o) && msg.contains("--force"), "{msg}");
    assert_eq!(std::fs::read(&out).unwrap(), before);
    let gltf_out = s(&t.path().join("teapot.gltf"));
    let e = envlight(&["export-scene", &scene, "--out", &gltf_out]);
    assert!(!e.status.success());
    let msg = String::from_utf8_lossy(&e.stderr);
    assert!(msg.contains(&gltf_out) && msg.contains(".glb"), "{msg}");
    let missing = s(&t.path().join("nope/x.glb"));
    let e = envlight(&["export-scene", &scene, "--out", &missing]);
    assert!(!e.status.success() && String::from_utf8_lossy(&e.stderr).contains("nope"));
    argv.push("--force");
    ok(&argv);
    assert_eq!(std::fs::read(&out).unwrap(), before, "deterministic");
    // No temporary files left beside the outputs.
    let left: Vec<_> = std::fs::read_dir(t.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left.len(), 2, "{left:?}");
}

/// Relative L1 difference of the luminance of two maps of the same shape.
fn rel_l1(a: &envlight_core::EnvMap, b: &envlight_core::EnvMap) -> f64 {
    let l = |p: &[f32; 3]| 0.2126 * p[0] as f64 + 0.7152 * p[1] as f64 + 0.0722 * p[2] as f64;
    let (mut num, mut den) = (0.0, 0.0);
    for (x, y) in a.data().iter().zip(b.data()) {
        num += (l(x) - l(y)).abs();
        den += l(x);
    }
    num / den
}

#[test]
fn matched_roughness_reproduces_the_phong_maps_better_than_the_blinn_formula() {
    // What a PBR viewer shows for the exported roughness is (to the split-sum's N = V = R) the
    // exact GGX prefiltered map at that roughness; what envlight renders is the exact Phong map
    // of s. Both computed exactly here on real HDRIs (8² cube faces): the half-width-matched
    // roughness must be the closer of the two mappings, on every map and shininess.
    use envlight_convolve::ggx::{prefilter, GgxOptions};
    use envlight_convolve::{convolve, ConvolveOptions};
    use envlight_core::{Frame, MapShape};
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let shape = MapShape::cube(8);
    println!("| HDRI | s | matched r | rel. L1 vs Phong | Blinn-formula r | rel. L1 vs Phong |");
    println!("|---|---|---|---|---|---|");
    for name in ["venice", "sky", "studio"] {
        let map = envlight_core::io::read_map(
            &root().join(format!("fixtures/hdri/{name}.exr")),
            &Default::default(),
        )
        .unwrap()
        .map;
        for s in [20.0, 60.0, 200.0] {
            let phong = convolve(
                &map,
                &ConvolveOptions::new(shape, vec![s]),
                &|_, _| {},
                &cancel,
            )
            .unwrap();
            let phong = &phong.maps.specular[0].map;
            let (rm, rb) = (matched_roughness_here(s), (2.0 / (s + 2.0)).sqrt().sqrt());
            let g = prefilter(
                &map,
                &GgxOptions {
                    roughness: vec![rm, rb],
                    shapes: vec![shape; 2],
                    frame: Frame::Z_UP,
                    supersample: 1,
                    quadrature_probes: 0,
                },
                &|_, _| {},
                &cancel,
            )
            .unwrap();
            let (em, eb) = (
                rel_l1(phong, &g.levels[0].map),
                rel_l1(phong, &g.levels[1].map),
            );
            println!(
                "| {name} | {s} | {rm:.3} | {:.2}% | {rb:.3} | {:.2}% |",
                100.0 * em,
                100.0 * eb
            );
            assert!(
                em < eb,
                "{name}, s = {s}: matched {em} vs Blinn formula {eb}"
            );
        }
    }
}

/// The half-width-matched roughness for shininess `s` by bisection on the GGX lobe written here
/// (ggx_lobe_ratio), independent of the CLI's code (the first test checks the glb holds it).
fn matched_roughness_here(s: f64) -> f64 {
    let hw = 0.5f64.powf(1.0 / s).acos();
    let (mut lo, mut hi) = (1e-6, 1.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if ggx_lobe_ratio(mid, hw) < 0.5 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn maps_folder_scene_gets_the_folders_phong_levels() {
    // environment.maps: the KTX2 holds the folder's lobes (sharpest first), so a material's level
    // is found in the file, not in the scene's own shininess list; no GGX chain or SH without the
    // radiance map; a shininess the folder lacks is refused naming the scene.
    let t = tempfile::tempdir().unwrap();
    let venice = s(&root().join("fixtures/hdri/venice.exr"));
    let maps = t.path().join("maps");
    ok(&[
        "convolve",
        &venice,
        "--shininess",
        "200,20",
        "--size",
        "8",
        "--layout",
        "cube",
        "--out",
        &s(&maps),
        "-q",
    ]);
    let write = |name: &str, shininess: f64| {
        let scene = serde_json::json!({
            "environment": { "maps": "maps" },
            "camera": { "width": 32, "height": 32, "position": [0, -2, 0.5], "look_at": [0, 0, 0.1] },
            "objects": [{ "name": "box", "shape": { "kind": "box", "size": [0.2, 0.2, 0.2] },
                          "material": { "kd": [0.5, 0.5, 0.5], "ks": [0.2, 0.2, 0.2], "shininess": shininess } }],
            "ao": { "samples": 4, "lightmap_size": 16 }
        });
        let p = t.path().join(name);
        std::fs::write(&p, scene.to_string()).unwrap();
        s(&p)
    };
    let scene = write("ok.json", 20.0);
    let out = s(&t.path().join("ok.glb"));
    ok(&["export-scene", &scene, "--out", &out, "--size", "8"]);
    let env = t.path().join("ok.env");
    let ej: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(env.join("maps.json")).unwrap()).unwrap();
    assert_eq!(ej["phong_levels"], serde_json::json!([200.0, 20.0]));
    assert_eq!(ej["materials"][0]["phong_level"], 1);
    assert!(env.join("specular_phong.ktx2").is_file() && env.join("irradiance.ktx2").is_file());
    assert!(!env.join("specular_ggx.ktx2").exists() && !env.join("lightprobe.json").exists());
    let bad = write("bad.json", 60.0);
    let e = envlight(&[
        "export-scene",
        &bad,
        "--out",
        &s(&t.path().join("bad.glb")),
        "--size",
        "8",
    ]);
    assert!(!e.status.success());
    let msg = String::from_utf8_lossy(&e.stderr);
    assert!(msg.contains("bad.json") && msg.contains("60"), "{msg}");
    assert!(!t.path().join("bad.glb").exists() && !t.path().join("bad.env").exists());
}
