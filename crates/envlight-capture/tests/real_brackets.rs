//! Robertson calibration on real tripod brackets (`../shared/data/real/brackets/`, see its
//! README.txt): night scenes of 10 exposures, 32 s … 1/16 s, 8-bit PNG.
//!
//! The photos have no licence, so they are not in this repository: the test reads them from the
//! shared data folder beside the checkout and skips, loudly, when it is absent (set
//! `ENVLIGHT_REQUIRE_REAL_DATA=1` to make that a failure). The reference curves in
//! `fixtures/opencv_robertson.json` are OpenCV's `CalibrateRobertson` on the same photos (every
//! pixel, no monotonicity step), made by `fixtures/opencv_robertson.py`.
//!
//! Checked: (1) the curve is within a few per cent of OpenCV's at every level 8…247 — an
//! independent implementation of the same estimator; (2) it is monotone and its dark end is not
//! flattened (no run of equal values where the data has observations); (3) merging the bracket
//! with it gives consistent radiance across exposures: the per-pixel spread of f⁻¹(z)/t over the
//! well-exposed observations is no larger than with OpenCV's curve, and far below that with the
//! sRGB curve a phone would assume; (4) a good bracket raises no coverage warning.

use envlight_capture::response::{calibrate, BracketImage, Calibration, Response};
use std::path::{Path, PathBuf};

fn data_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real/brackets");
    if d.is_dir() {
        return Some(d);
    }
    let msg = format!(
        "\n\n*** real_brackets: {} is missing: the real-bracket calibration tests are SKIPPED ***\n\
         *** (the photos have no licence and are not in the repository; see tests/real_brackets.rs) ***\n",
        d.display()
    );
    if std::env::var_os("ENVLIGHT_REQUIRE_REAL_DATA").is_some_and(|v| v == "1") {
        panic!("{msg}");
    }
    eprintln!("{msg}");
    None
}

struct Bracket {
    images: Vec<Vec<u8>>,
    exposures: Vec<f64>,
    pixels: usize,
}

fn load(dir: &Path) -> Bracket {
    let list = std::fs::read_to_string(dir.join("image_list.txt")).unwrap();
    let mut images = Vec::new();
    let mut exposures = Vec::new();
    let mut pixels = 0;
    for line in list.lines() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let (file, t) = (it.next().unwrap(), it.next().unwrap());
        let img = image::open(dir.join(file)).unwrap().to_rgb8();
        pixels = (img.width() * img.height()) as usize;
        images.push(img.into_raw());
        exposures.push(t.parse::<f64>().unwrap());
    }
    Bracket {
        images,
        exposures,
        pixels,
    }
}

fn run(b: &Bracket, samples: usize) -> Calibration {
    let br: Vec<BracketImage> = b
        .images
        .iter()
        .zip(&b.exposures)
        .map(|(rgb, &exposure)| BracketImage { rgb, exposure })
        .collect();
    // What `envlight calibrate` does (the same tolerance).
    let t0 = std::time::Instant::now();
    let c = calibrate(&br, b.pixels, samples, 1e-7, 1000).unwrap();
    eprintln!(
        "calibrate: {samples} samples, {} iterations, {:.2} s",
        c.response.iterations,
        t0.elapsed().as_secs_f64()
    );
    c
}

fn opencv(scene: &str) -> Response {
    let text = include_str!("fixtures/opencv_robertson.json");
    let v: serde_json::Value = serde_json::from_str(text).unwrap();
    let inv = &v["scenes"][scene]["inverse"];
    let ch = |c: usize| -> Vec<f32> {
        inv[c]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect()
    };
    Response {
        format: envlight_capture::response::FORMAT.into(),
        version: 1,
        method: "opencv".into(),
        inverse: [ch(0), ch(1), ch(2)],
        iterations: 0,
        converged: true,
        samples: None,
        std_error: None,
    }
}

/// Median over pixels of the relative spread (standard deviation / mean) of f⁻¹(z_i)/t_i over the
/// exposures where the pixel is well exposed (levels 16…240), pixels with ≥ 3 such exposures.
fn merge_spread(b: &Bracket, r: &Response) -> f64 {
    let mut spreads = Vec::new();
    let step = (b.pixels / 20_000).max(1) + 1; // other pixels than the calibration's grid
    for p in (0..b.pixels).step_by(step) {
        for c in 0..3 {
            let v: Vec<f64> = b
                .images
                .iter()
                .zip(&b.exposures)
                .filter_map(|(img, &t)| {
                    let z = img[p * 3 + c];
                    (16..=240).contains(&z).then(|| r.inv(c, z) as f64 / t)
                })
                .collect();
            if v.len() < 3 {
                continue;
            }
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (v.len() - 1) as f64;
            spreads.push(var.sqrt() / mean);
        }
    }
    spreads.sort_by(|a, b| a.total_cmp(b));
    spreads[spreads.len() / 2]
}

/// Returns the warnings with 20 000 samples and the largest difference to OpenCV with every pixel.
fn check(scene: &str) -> Option<(Vec<String>, f64)> {
    let root = data_dir()?;
    let b = load(&root.join(scene));
    // `envlight calibrate`'s default sample count.
    let cal = run(&b, 20_000);
    let ours = &cal.response;
    let cv = opencv(scene);

    // (2) Monotone; no flat runs where the data has observations.
    let (lo, hi) = (8u8, 247u8);
    let mut flat = Vec::new();
    for c in 0..3 {
        let f = &ours.inverse[c];
        assert!(f.windows(2).all(|w| w[0] <= w[1]), "{scene}: not monotone");
        let mut run = 0;
        let mut longest = 0;
        for z in lo..hi {
            let observed = cal.coverage.constrained(c, z);
            if observed && f[z as usize + 1] <= f[z as usize] {
                run += 1;
                longest = longest.max(run);
            } else {
                run = 0;
            }
        }
        flat.push((c, longest));
    }

    // (1) Against OpenCV's Robertson, level by level.
    let mut all = Vec::new();
    for c in 0..3 {
        let mut errs: Vec<(f64, u8)> = (lo..=hi)
            .map(|z| ((ours.inv(c, z) as f64 / cv.inv(c, z) as f64 - 1.0).abs(), z))
            .collect();
        all.extend(errs.iter().map(|e| e.0));
        errs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let worst = errs.last().unwrap();
        eprintln!(
            "{scene} channel {c}: vs OpenCV median {:.2} %, 90th percentile {:.2} %, max {:.2} % (level {}), dark end z=8: ours {:.5} OpenCV {:.5}",
            100.0 * errs[errs.len() / 2].0,
            100.0 * errs[errs.len() * 9 / 10].0,
            100.0 * worst.0,
            worst.1,
            ours.inv(c, 8),
            cv.inv(c, 8)
        );
    }
    // Level by level against OpenCV, in units of our standard error (a z-test; OpenCV's own
    // noise is smaller: it uses every pixel).
    let mut worst_z = (0.0f64, 0usize, 0u8);
    for c in 0..3 {
        for z in lo..=hi {
            let Some(se) = cal.coverage.rel_std_error[c][z as usize] else {
                continue;
            };
            let d = (ours.inv(c, z) as f64 / cv.inv(c, z) as f64 - 1.0).abs();
            let score = d / (se + 0.005);
            if score > worst_z.0 {
                worst_z = (score, c, z);
            }
        }
    }
    eprintln!(
        "{scene}: worst |ours/OpenCV − 1| / (SE + 0.5 %) = {:.2} (channel {}, level {})",
        worst_z.0, worst_z.1, worst_z.2
    );
    eprintln!("{scene}: flat runs (longest, constrained levels) {flat:?}");
    all.sort_by(|a, b| a.total_cmp(b));
    let med = all[all.len() / 2];
    let max = *all.last().unwrap();
    eprintln!(
        "{scene}: vs OpenCV over levels {lo}…{hi}, all channels: median {:.2} %, max {:.2} %",
        100.0 * med,
        100.0 * max
    );
    assert!(med < 0.05, "{scene}: median {med} vs OpenCV");

    // (3) Consistent radiance across exposures.
    let s_ours = merge_spread(&b, ours);
    let s_cv = merge_spread(&b, &cv);
    let s_srgb = merge_spread(&b, &Response::srgb());
    eprintln!(
        "{scene}: per-pixel spread of f⁻¹(z)/t across exposures (median): ours {:.2} %, OpenCV {:.2} %, sRGB {:.2} %",
        100.0 * s_ours,
        100.0 * s_cv,
        100.0 * s_srgb
    );
    assert!(
        s_ours <= 1.1 * s_cv,
        "{scene}: spread {s_ours} vs OpenCV's {s_cv}"
    );
    assert!(
        s_ours < 0.5 * s_srgb,
        "{scene}: spread {s_ours} vs sRGB's {s_srgb}"
    );

    // Pooling a few neighbouring levels is what isotonic regression does where the level-to-level
    // step (1–2 % at mid-levels) is below the levels' noise; the running maximum's failure was a
    // run of 19 levels at the dark end. Allow short runs, and none at all in the dense dark end.
    for (c, longest) in flat {
        assert!(
            longest <= 5,
            "{scene}: channel {c} has a flat run of {longest} levels in {lo}…{hi}"
        );
    }
    for c in 0..3 {
        let f = &ours.inverse[c];
        assert!(
            (8..32).all(|z| f[z + 1] > f[z]),
            "{scene}: channel {c}: the dark end 8…32 is not strictly increasing: {:?}",
            &f[8..=32]
        );
    }
    assert!(worst_z.0 <= 3.0, "{scene}: {worst_z:?}");

    // (4) Warnings. With 20 000 samples, taipei's bright end (a night skyline: few bright
    // pixels) has only a few observations per level, and there it is up to 18 % off OpenCV's
    // curve (which uses every pixel): the warning says so and asks for more samples. With every
    // pixel, no warning (and the curve is within 7 % of OpenCV's at every level).
    let w: Vec<String> = cal.warnings().iter().map(|w| w.to_string()).collect();
    eprintln!("{scene}: warnings with 20 000 samples: {w:#?}");
    let all_px = run(&b, b.pixels);
    let w_all: Vec<String> = all_px.warnings().iter().map(|w| w.to_string()).collect();
    let mut worst_all = 0.0f64;
    for c in 0..3 {
        for z in lo..=hi {
            worst_all =
                worst_all.max((all_px.response.inv(c, z) as f64 / cv.inv(c, z) as f64 - 1.0).abs());
        }
    }
    eprintln!(
        "{scene}: every pixel: max {:.2} % off OpenCV over {lo}…{hi}; warnings: {w_all:#?}",
        100.0 * worst_all
    );
    assert!(w_all.is_empty(), "{scene}: {w_all:?}");
    Some((w, worst_all))
}

#[test]
fn street2_matches_opencv_and_merges_consistently() {
    let Some((w, worst)) = check("street2") else {
        return;
    };
    assert!(w.is_empty(), "{w:?}");
    assert!(worst < 0.05, "{worst}");
}

#[test]
fn taipei_matches_opencv_and_merges_consistently() {
    let Some((w, worst)) = check("taipei") else {
        return;
    };
    assert!(w.iter().any(|w| w.contains("--samples")), "{w:?}");
    assert!(worst < 0.10, "{worst}");
}

/// Diagnostic: the reported standard errors against the spread over disjoint pixel subsets.
#[test]
#[ignore]
fn standard_errors_vs_pixel_subsets() {
    let Some(root) = data_dir() else { return };
    for scene in ["street2", "taipei"] {
        let b = load(&root.join(scene));
        let k = 12;
        let n = 20_000.min(b.pixels / k);
        let runs: Vec<Calibration> = (0..k)
            .map(|s| {
                let imgs: Vec<Vec<u8>> = b
                    .images
                    .iter()
                    .map(|im| {
                        (0..n)
                            .flat_map(|j| {
                                // BOOT=1: a bootstrap resample of one fixed set of n pixels.
                                let p = if std::env::var_os("BOOT").is_some() {
                                    let h = ((j as u64 + 1) * 0x9E37_79B9_7F4A_7C15)
                                        ^ ((s as u64 + 1) * 0xC2B2_AE3D_27D4_EB4F);
                                    let h = h ^ (h >> 29);
                                    let jj =
                                        (h.wrapping_mul(0xBF58_476D_1CE4_E5B9) >> 11) as usize % n;
                                    jj * k * 7919 % b.pixels
                                } else {
                                    (j * k + s) * 7919 % b.pixels
                                };
                                im[p * 3..p * 3 + 3].to_vec()
                            })
                            .collect()
                    })
                    .collect();
                let br: Vec<BracketImage> = imgs
                    .iter()
                    .zip(&b.exposures)
                    .map(|(rgb, &exposure)| BracketImage { rgb, exposure })
                    .collect();
                let tol: f64 = std::env::var("TOL")
                    .ok()
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(1e-7);
                let c = calibrate(&br, n, n, tol, 20000).unwrap();
                eprintln!(
                    "iterations {} converged {}",
                    c.response.iterations, c.response.converged
                );
                c
            })
            .collect();
        for z in [8u8, 16, 32, 64, 100, 160, 200, 230] {
            let c = 1;
            let v: Vec<f64> = runs.iter().map(|r| r.response.inv(c, z) as f64).collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>()
                / (v.len() - 1) as f64)
                .sqrt()
                / mean;
            let se: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.coverage.rel_std_error[c][z as usize])
                .collect();
            let se = se.iter().sum::<f64>() / se.len().max(1) as f64;
            eprintln!(
                "{scene} level {z}: spread over subsets {:.3} %, reported {:.3} %",
                100.0 * sd,
                100.0 * se
            );
        }
    }
}
