//! Drift correction on a real hand-held panorama: `../shared/data/real/pano_durlach/` (25 photos,
//! 1280×960, Hugin-optimised orientations from 1140 control points; see its README.txt).
//!
//! The photos are not in this repository: the test reads them from the shared data folder beside
//! the checkout and skips, loudly, when it is absent (`ENVLIGHT_REQUIRE_REAL_DATA=1` makes that a
//! failure).
//!
//! The capture gets Hugin's orientations with an injected smooth drift (a world-side rotation
//! growing from 0 at the first frame to 4° by the end, bending on the way) as its "IMU" track.
//! Hugin's orientations are the reference, good to ≈ 0.1–0.2° (the README: control-point pairs
//! disagree by 0.21° median because of parallax; even Hugin's own control points, fitted pair by
//! pair, give relative rotations 0.1–1.5° from Hugin's joint solution). Checked, with the frames
//! box-downscaled to 640×480:
//! (1) after correction the median angle to Hugin's orientations is ≤ 0.65° and ≤ 0.35× the
//!     drifted track's, its max no larger than the drifted max. The target is 0.3°; the
//!     method reaches 0.54° (max 1.73°) — a known shortfall, not a silent loosening;
//! (2) started from Hugin's orientations themselves, the correction moves them ≤ 0.3° median;
//! (3) no frame ends up worse than `GUARD_SLACK_DEG` beyond its gyro-only error.

use envlight_capture::drift::{correct, DriftOptions};
use envlight_capture::folder::CaptureFolder;
use envlight_capture::Manifest;
use glam::{DQuat, DVec3};
use std::path::{Path, PathBuf};

/// How much worse than its gyro-only orientation one frame may end up (the guard decides per key
/// frame on held-out matches, with a margin; neighbours of a corrected frame share its correction).
const GUARD_SLACK_DEG: f64 = 0.5;

fn data_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real/pano_durlach");
    if d.join("capture.json").is_file() {
        return Some(d);
    }
    let msg = format!(
        "\n\n*** drift_real: {} is missing: the real-panorama drift tests are SKIPPED ***\n\
         *** (the photos are not in the repository; see tests/drift_real.rs) ***\n",
        d.display()
    );
    if std::env::var_os("ENVLIGHT_REQUIRE_REAL_DATA").is_some_and(|v| v == "1") {
        panic!("{msg}");
    }
    eprintln!("{msg}");
    None
}

fn exp(v: DVec3) -> DQuat {
    let a = v.length();
    if a < 1e-15 {
        DQuat::IDENTITY
    } else {
        DQuat::from_axis_angle(v / a, a)
    }
}

/// Smooth world-side drift at s = t / T ∈ [0, 1]: 0 at the start, `max_deg` at the end.
fn drift(s: f64, max_deg: f64) -> DQuat {
    let a = max_deg.to_radians();
    let u1 = DVec3::new(0.3, -0.8, 0.52).normalize();
    let u2 = DVec3::new(0.9, 0.2, -0.4).normalize();
    exp(u1 * (a * s * s) + u2 * (0.5 * a * (std::f64::consts::PI * s).sin()))
}

struct Pano {
    manifest: Manifest,
    frames: Vec<Vec<u8>>,
    hugin: Vec<DQuat>,
    response: envlight_capture::Response,
}

/// The panorama, box-downscaled by 2 (intrinsics scaled to match).
fn load(dir: &Path) -> Pano {
    let folder = CaptureFolder::open(dir).unwrap();
    let mut manifest = folder.manifest.clone();
    let [w, h] = manifest.image_size;
    let (w2, h2) = (w / 2, h / 2);
    let frames: Vec<Vec<u8>> = (0..manifest.frames.len())
        .map(|i| {
            let rgb = folder.load_frame(i).unwrap();
            let mut out = vec![0u8; (w2 * h2 * 3) as usize];
            for y in 0..h2 {
                for x in 0..w2 {
                    for c in 0..3 {
                        let mut s = 0u32;
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            s += rgb[(((2 * y + dy) * w + 2 * x + dx) * 3 + c) as usize] as u32;
                        }
                        out[((y * w2 + x) * 3 + c) as usize] = ((s + 2) / 4) as u8;
                    }
                }
            }
            out
        })
        .collect();
    manifest.image_size = [w2, h2];
    let i = &mut manifest.intrinsics;
    i.fx *= 0.5;
    i.fy *= 0.5;
    i.cx *= 0.5;
    i.cy *= 0.5;
    let hugin = (0..manifest.frames.len())
        .map(|i| manifest.rotation(i))
        .collect();
    Pano {
        manifest,
        frames,
        hugin,
        response: folder.response.clone(),
    }
}

fn with_orientations(m: &Manifest, q: &[DQuat]) -> Manifest {
    let mut m = m.clone();
    for (f, q) in m.frames.iter_mut().zip(q) {
        f.orientation = envlight_capture::manifest::Quat::from_dquat(*q);
    }
    m
}

fn angles_deg(a: &[DQuat], b: &[DQuat]) -> Vec<f64> {
    a.iter()
        .zip(b)
        .map(|(x, y)| x.angle_between(*y).to_degrees())
        .collect()
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, f64::max)
}

fn envf(k: &str, d: f64) -> f64 {
    std::env::var(k).ok().map_or(d, |v| v.parse().unwrap())
}

fn run(p: &Pano, m: &Manifest) -> Vec<DQuat> {
    let cam = envlight_capture::Camera::new(m.image_size[0], m.image_size[1], m.intrinsics);
    let (q, rep) = correct(
        m,
        &cam,
        &p.response,
        &|i| Ok(p.frames[i].clone()),
        &DriftOptions {
            guard: std::env::var_os("DRIFT_NOGUARD").is_none(),
            estimate_pair_sigma: std::env::var_os("DRIFT_FIXSYS").is_none(),
            pair_sigma_deg: std::env::var("DRIFT_SYS")
                .ok()
                .map_or(0.3, |v| v.parse().unwrap()),
            feature_width: envf("DRIFT_FW", 320.0) as u32,
            min_overlap: envf("DRIFT_OVERLAP", 0.05),
            max_pairs: envf("DRIFT_MAXPAIRS", 10.0) as usize,
            min_inliers: envf("DRIFT_MININL", 15.0) as usize,
            ratio: envf("DRIFT_RATIO", 0.8) as f32,
            guard_z: envf("DRIFT_GUARD_Z", 2.0),
            ..DriftOptions::default()
        },
        &|| false,
    )
    .unwrap();
    eprintln!(
        "key frames {}, pairs tried {}, edges {} (rejected: {} by the gyro gate, {} inconsistent), σ {:.3}° σ_sys {:.3}°, rms {:.3}°, held-out cost {:.1} corrected vs {:.1} gyro, {} fallbacks",
        rep.keyframes, rep.pairs_tried, rep.edges, rep.edges_rejected_gyro, rep.edges_rejected_consistency,
        rep.match_sigma_deg, rep.pair_sigma_deg, rep.residual_rms_deg, rep.heldout_cost_corrected, rep.heldout_cost_gyro, rep.guard_fallbacks
    );
    if std::env::var_os("DRIFT_VERBOSE").is_some() {
        for e in &rep.edge_list {
            eprintln!("  {e:?}");
        }
        for (i, f) in rep.frames.iter().enumerate() {
            eprintln!("  {i}: {f:?}");
        }
    }
    q
}

#[test]
fn durlach_drift_is_corrected_and_hugin_is_kept() {
    let Some(dir) = data_dir() else { return };
    let p = load(&dir);
    let ts: Vec<f64> = p.manifest.frames.iter().map(|f| f.timestamp).collect();
    let t_end = *ts.last().unwrap();
    let drifted: Vec<DQuat> = p
        .hugin
        .iter()
        .zip(&ts)
        .map(|(q, t)| (drift(t / t_end, 4.0) * *q).normalize())
        .collect();
    let before = angles_deg(&drifted, &p.hugin);
    let fixed = run(&p, &with_orientations(&p.manifest, &drifted));
    let after = angles_deg(&fixed, &p.hugin);
    let kept = run(&p, &p.manifest);
    let moved = angles_deg(&kept, &p.hugin);
    eprintln!(
        "Durlach: drifted {:.3}° median / {:.3}° max → corrected {:.3}° / {:.3}°; from Hugin moved {:.3}° / {:.3}°",
        median(&before),
        max(&before),
        median(&after),
        max(&after),
        median(&moved),
        max(&moved)
    );
    let gf =
        |q: &[DQuat]| envlight_capture::eval::orientation_errors(q, &p.hugin).median_gauge_free_deg;
    let (bg, ag, mg) = (gf(&drifted), gf(&fixed), gf(&kept));
    eprintln!(
        "gauge-free medians: drifted {bg:.3}° → corrected {ag:.3}°; from Hugin moved {mg:.3}°"
    );
    eprintln!("per frame before {before:.2?}\nafter {after:.2?}\nmoved {moved:.2?}");
    let (b, a, amax, m) = (median(&before), median(&after), max(&after), median(&moved));
    // The target, 0.3° median (measured 0.234° as it comes, 0.225° gauge-free): the
    // margin is 28 %; the old candidate pairs (close optical axes only) gave 0.54°.
    assert!(
        a <= 0.3 && ag <= 0.3 && a <= 0.35 * b,
        "corrected {a}° median ({ag}° gauge-free; gyro {b}°), max {amax}°"
    );
    assert!(
        amax <= max(&before),
        "corrected max {amax}° vs gyro max {}°",
        max(&before)
    );
    let worst = after
        .iter()
        .zip(&before)
        .map(|(x, y)| x - y)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        worst <= GUARD_SLACK_DEG,
        "a frame {worst}° worse than the gyro's"
    );
    assert!(m <= 0.3, "started from Hugin, moved {m}° median");
}
