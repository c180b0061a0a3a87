//! `envlight convolve --ggx … --format ktx2` and `envlight export`: the KTX2 cube's frame and levels
//! against envlight's exact GGX prefilter, and the KTX2 → EXR round trip (bit-exact for f32).

use envlight_convolve::ggx;
use envlight_core::{ktx2, EnvMap, Frame, MapShape};
use std::path::Path;
use std::process::Command;

fn envlight(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_envlight"))
        .args(args)
        .output()
        .expect("run envlight")
}

#[test]
fn ktx2_cube_levels_frame_and_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    // A small real HDRI: venice resampled to 48×24 equirect.
    let fixture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/hdri/venice.exr"
    );
    let src = envlight_core::io::read_map(Path::new(fixture), &Default::default())
        .unwrap()
        .map;
    let small = src.resample(MapShape::equirect(24), None, Frame::Z_UP, Frame::Z_UP);
    let input = tmp.path().join("in.exr");
    envlight_core::io::write_map(&input, &small, Default::default(), false).unwrap();
    let out = tmp.path().join("k");
    let (i, o) = (input.to_str().unwrap(), out.to_str().unwrap());
    let r = envlight(&[
        "convolve",
        i,
        "--ggx",
        "0,0.4,1",
        "--format",
        "ktx2",
        "--size",
        "8",
        "--irradiance-size",
        "4",
        "--out",
        o,
        "-q",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let bytes = std::fs::read(out.join("specular_ggx.ktx2")).unwrap();
    let cube = ktx2::decode_cube(&bytes).unwrap();
    assert_eq!(cube.levels.len(), 3);
    assert_eq!(cube.format, ktx2::Ktx2Format::Rgba32F);
    let levels: serde_json::Value =
        serde_json::from_str(cube.value("envlight:levels").unwrap()).unwrap();
    assert_eq!(levels[1]["roughness"], 0.4);
    assert!(cube
        .value("envlight:frame")
        .unwrap()
        .contains("(c_x, -c_z, c_y)"));
    // The stated frame: texel direction c holds envlight's radiance from (c_x, −c_z, c_y).
    let nodes = envlight_convolve::input_nodes(&small, 1, 16);
    for (k, &rough) in [0.4, 1.0].iter().enumerate() {
        let lvl = &cube.levels[k + 1];
        let s = lvl.shape();
        for j in 0..s.height {
            for i in 0..s.width {
                let c = s.pixel_dir(i, j);
                let want = ggx::reference_at(&nodes, rough, glam::DVec3::new(c.x, -c.z, c.y));
                let got = lvl.data()[j * s.width + i];
                for ch in 0..3 {
                    assert!(
                        (got[ch] as f64 - want[ch]).abs() <= 2e-5 * want[ch].abs() + 1e-7,
                        "level {} texel {i},{j}: {got:?} vs {want:?}",
                        k + 1
                    );
                }
            }
        }
    }
    // The irradiance cube, same frame: Ed of a texel is (1/π) Σ L Ω max(0, r·ω).
    let irr = ktx2::decode_cube(&std::fs::read(out.join("irradiance.ktx2")).unwrap()).unwrap();
    let s = irr.levels[0].shape();
    for j in (0..s.height).step_by(5) {
        let c = s.pixel_dir(1, j);
        let r = glam::DVec3::new(c.x, -c.z, c.y);
        let mut want = 0.0;
        for ((d, om), l) in nodes.dirs.iter().zip(&nodes.weights).zip(&nodes.radiance) {
            want += l[0] as f64 * om * r.dot(*d).max(0.0) / std::f64::consts::PI;
        }
        let got = irr.levels[0].data()[j * s.width + 1][0] as f64;
        assert!(
            (got - want).abs() <= 1e-5 * want,
            "irradiance row {j}: {got} vs {want}"
        );
    }
    // KTX2 → EXR: lossless for f32.
    let back = tmp.path().join("back");
    let spec = out.join("specular_ggx.ktx2");
    let r = envlight(&[
        "export",
        spec.to_str().unwrap(),
        "--format",
        "exr",
        "--out",
        back.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // The levels are named as convolve --ggx names its EXRs (ggx_r<roughness>.exr, from the
    // KTX2's envlight:levels), listed in level order in maps.json.
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(back.join("maps.json")).unwrap()).unwrap();
    for (k, lvl) in cube.levels.iter().enumerate() {
        let opts = envlight_core::io::ReadOptions {
            layout: Some(envlight_core::Layout::Cube),
            ..Default::default()
        };
        let rough = index["levels"][k]["roughness"].as_f64().unwrap();
        let name = format!("ggx_r{}.exr", envlight_core::lobe::fmt_shininess(rough));
        assert_eq!(index["files"][k], name.as_str());
        let m: EnvMap = envlight_core::io::read_map(&back.join(&name), &opts)
            .unwrap()
            .map;
        assert_eq!(m.data(), lvl.data(), "level {k}");
    }
    // No overwrite without --force; a damaged KTX2 is an error naming the file, not a panic.
    let r = envlight(&[
        "export",
        spec.to_str().unwrap(),
        "--format",
        "exr",
        "--out",
        back.to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    let bad = tmp.path().join("bad.ktx2");
    std::fs::write(&bad, &bytes[..200]).unwrap();
    let r = envlight(&[
        "export",
        bad.to_str().unwrap(),
        "--format",
        "exr",
        "--out",
        tmp.path().join("b2").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("bad.ktx2"));
}
