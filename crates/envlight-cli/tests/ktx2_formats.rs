//! The KTX2 texel formats end to end (issue 17): a map folder → `export --format ktx2
//! --ktx2-format f32|f16|b10g11r11` → `export X.ktx2 --format exr` and back, against the map folder
//! (lossless for f32, within each format's rounding otherwise); `convolve --ggx … --ktx2-format
//! b10g11r11` against the f32 chain; the values B10G11R11 cannot hold, counted; flag conflicts.

use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{ktx2, EnvMap, Frame, Layout, MapShape};
use std::path::Path;
use std::process::Command;

fn envlight(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_envlight"))
        .args(args)
        .output()
        .expect("run envlight")
}

fn ok(args: &[&str]) -> std::process::Output {
    let r = envlight(args);
    assert!(
        r.status.success(),
        "envlight {args:?}: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    r
}

fn small_venice(dir: &Path, scale: f32) -> std::path::PathBuf {
    let fixture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/hdri/venice.exr"
    );
    let src = read_map(Path::new(fixture), &Default::default())
        .unwrap()
        .map;
    let mut small = src.resample(MapShape::equirect(24), None, Frame::Z_UP, Frame::Z_UP);
    for v in small.data_mut().iter_mut().flatten() {
        *v *= scale;
    }
    let p = dir.join(format!("in{scale}.exr"));
    envlight_core::io::write_map(&p, &small, Default::default(), false).unwrap();
    p
}

/// Largest rounding error of a format at value q ≥ 0 in channel ch: half a step (round to
/// nearest). f16: 11 significant bits, 2⁻¹¹ relative above 2⁻¹⁴, half of 2⁻²⁴ below.
/// B10G11R11: 7 significant bits for R/G (2⁻⁷), 6 for B (2⁻⁶), half of 2^-(14+m) below 2⁻¹⁴.
fn tol(format: ktx2::Ktx2Format, ch: usize, q: f32) -> f32 {
    match format {
        ktx2::Ktx2Format::Rgba32F => 0.0,
        ktx2::Ktx2Format::Rgba16F => q * 2f32.powi(-11) + 2f32.powi(-25),
        ktx2::Ktx2Format::B10G11R11UFloat => {
            let m = if ch == 2 { 5 } else { 6 };
            q * 2f32.powi(-m - 1) + 2f32.powi(-15 - m)
        }
    }
}

fn within(format: ktx2::Ktx2Format, got: &EnvMap, want: &EnvMap, what: &str) -> f32 {
    assert_eq!(got.shape(), want.shape(), "{what}");
    let mut worst = 0.0f32; // largest error in units of the tolerance (f32: must be 0)
    for (p, q) in got.data().iter().zip(want.data()) {
        for ch in 0..3 {
            let (a, b) = (p[ch], q[ch]);
            let t = tol(format, ch, b);
            assert!((a - b).abs() <= t, "{what}: {a} vs {b} (channel {ch})");
            if t > 0.0 {
                worst = worst.max((a - b).abs() / t);
            }
        }
    }
    worst
}

fn read_cube_exr(p: &Path) -> EnvMap {
    let opts = ReadOptions {
        layout: Some(Layout::Cube),
        ..Default::default()
    };
    read_map(p, &opts).unwrap().map
}

#[test]
fn map_folder_to_every_ktx2_format_and_back_to_exr() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let input = small_venice(t, 1.0);
    let maps = t.join("maps");
    ok(&[
        "convolve",
        input.to_str().unwrap(),
        "--shininess",
        "20",
        "--layout",
        "cube",
        "--size",
        "8",
        "--out",
        maps.to_str().unwrap(),
        "-q",
    ]);
    // The folder's maps in the KTX2 frame: 8² cubes, so the frame change is a permutation.
    let orig = |f: &str| ktx2::cube_to_frame(&read_cube_exr(&maps.join(f)), Frame::Y_UP);
    let (phong, irr) = (orig("specular_s20.exr"), orig("irradiance.exr"));
    let mut worst = Vec::new();
    for (arg, format) in [
        ("f32", ktx2::Ktx2Format::Rgba32F),
        ("f16", ktx2::Ktx2Format::Rgba16F),
        ("b10g11r11", ktx2::Ktx2Format::B10G11R11UFloat),
    ] {
        let k = t.join(format!("ktx_{arg}"));
        let r = ok(&[
            "export",
            maps.to_str().unwrap(),
            "--format",
            "ktx2",
            "--ktx2-format",
            arg,
            "--out",
            k.to_str().unwrap(),
        ]);
        // venice is finite, non-negative and far below 65024: nothing to clamp or count.
        assert!(
            !String::from_utf8_lossy(&r.stderr).contains("warning"),
            "{arg}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        for (name, want) in [("specular_phong", &phong), ("irradiance", &irr)] {
            let p = k.join(format!("{name}.ktx2"));
            let cube = ktx2::decode_cube(&std::fs::read(&p).unwrap()).unwrap();
            assert_eq!(cube.format, format, "{arg} {name}");
            let back = t.join(format!("back_{arg}_{name}"));
            ok(&[
                "export",
                p.to_str().unwrap(),
                "--format",
                "exr",
                "--out",
                back.to_str().unwrap(),
            ]);
            // Level 0 is named as convolve names that map (from the KTX2's envlight:levels).
            let level0 = if name == "irradiance" {
                "irradiance.exr"
            } else {
                "specular_s20.exr"
            };
            let m = read_cube_exr(&back.join(level0));
            // The EXR holds exactly what the KTX2 holds (f32 EXR of the decoded values)…
            assert_eq!(m.data(), cube.levels[0].data(), "{arg} {name}: KTX2 → EXR");
            // …and that is the map folder's map within the format's rounding.
            worst.push((
                arg,
                name,
                within(format, &m, want, &format!("{arg} {name}")),
            ));
        }
    }
    // The bounds are not slack: f16 and B10G11R11 use a good part of their half step somewhere.
    for (arg, name, w) in &worst {
        if *arg != "f32" {
            assert!(
                *w > 0.3,
                "{arg} {name}: largest error only {w} of the bound"
            );
        }
    }
}

#[test]
fn ggx_chain_in_b10g11r11_and_what_it_cannot_hold() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let run = |input: &Path, arg: &str, out: &str| {
        let o = t.join(out);
        let r = ok(&[
            "convolve",
            input.to_str().unwrap(),
            "--ggx",
            "0,0.5,1",
            "--format",
            "ktx2",
            "--ktx2-format",
            arg,
            "--size",
            "8",
            "--irradiance-size",
            "4",
            "--out",
            o.to_str().unwrap(),
            "-q",
        ]);
        let rd = |f: &str| ktx2::decode_cube(&std::fs::read(o.join(f)).unwrap()).unwrap();
        let mj: serde_json::Value =
            serde_json::from_slice(&std::fs::read(o.join("maps.json")).unwrap()).unwrap();
        (
            rd("specular_ggx.ktx2"),
            rd("irradiance.ktx2"),
            mj,
            String::from_utf8_lossy(&r.stderr).into_owned(),
        )
    };
    let input = small_venice(t, 1.0);
    let (g32, i32_, _, _) = run(&input, "f32", "f32");
    let (g, i, mj, err) = run(&input, "b10g11r11", "b10");
    assert_eq!(mj["texel_format"], "B10G11R11_UFLOAT_PACK32");
    assert_eq!(mj["texel_packing"]["specular_ggx.ktx2"]["clamped"], 0);
    assert!(!err.contains("clamped"), "{err}");
    assert_eq!(g.levels.len(), 3);
    for (k, (a, b)) in g.levels.iter().zip(&g32.levels).enumerate() {
        within(g.format, a, b, &format!("GGX level {k}"));
    }
    within(i.format, &i.levels[0], &i32_.levels[0], "irradiance");
    // venice × 1e5: its sun is above 65024, so the sharpest levels clamp; counted in maps.json and
    // said on stderr. Unclamped texels still round-trip within the format's rounding.
    let hot = small_venice(t, 1e5);
    let (h32, _, _, _) = run(&hot, "f32", "hot32");
    let (h, _, mj, err) = run(&hot, "b10g11r11", "hot");
    let above: usize = h32
        .levels
        .iter()
        .map(|m| {
            m.data()
                .iter()
                .map(|p| {
                    (0..3)
                        .filter(|&c| p[c] > [65024.0, 65024.0, 64512.0][c])
                        .count()
                })
                .sum::<usize>()
        })
        .sum();
    assert!(above > 0, "the test input must exceed the format's range");
    assert_eq!(
        mj["texel_packing"]["specular_ggx.ktx2"]["clamped"].as_u64(),
        Some(above as u64),
        "{mj}"
    );
    assert!(err.contains("warning") && err.contains("clamped"), "{err}");
    for (a, b) in h.levels.iter().zip(&h32.levels) {
        for (p, q) in a.data().iter().zip(b.data()) {
            for c in 0..3 {
                let max = [65024.0, 65024.0, 64512.0][c];
                let want = q[c].min(max);
                assert!(
                    (p[c] - want).abs() <= tol(h.format, c, want),
                    "{} vs {want}",
                    p[c]
                );
            }
        }
    }
    // Conflicting or misplaced flags are errors, not guesses.
    for args in [
        vec!["--half", "--ktx2-format", "b10g11r11", "--format", "ktx2"],
        vec!["--ktx2-format", "b10g11r11"], // EXR output
    ] {
        let mut v = vec![
            "convolve",
            input.to_str().unwrap(),
            "--ggx",
            "0",
            "--size",
            "4",
        ];
        let o = t.join("never");
        v.extend(args.iter().copied());
        v.extend(["--out", o.to_str().unwrap(), "-q"]);
        let r = envlight(&v);
        assert_eq!(r.status.code(), Some(1), "{v:?}");
        assert!(String::from_utf8_lossy(&r.stderr).contains("--ktx2-format"));
        assert!(!o.exists());
    }
}
