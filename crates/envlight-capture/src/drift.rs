//! Drift correction (paper §3.1: "drift of the IMU is compensated by feature matching").
//!
//! 1. **Key frames** are picked along the IMU track (every `key_angle_deg` of rotation or
//!    `max_key_gap_s`), skipping badly exposed frames (exposure-sweep frames are mostly black).
//! 2. **Features**: FAST-9 corners (imageproc), one per 16-px cell for an even spread, described by
//!    BRIEF-256 with a fixed, seeded pattern; bearings are unit rays of the calibrated camera.
//! 3. **Matching** between key frames whose predicted views overlap (at least `min_overlap` of a
//!    grid of rays of one lands inside the other; neighbouring sweeps overlap only in strips near
//!    the image edges, which an optical-axis distance misses): guided by the IMU's relative
//!    rotation (search radius grows with the time between the frames, i.e. with possible drift),
//!    Hamming distance with Lowe's ratio test.
//! 4. **RANSAC over bearing vectors**: a pure rotation maps bearings b = M a; two pairs determine M
//!    (triad); inliers within `inlier_px` pixels of angle; refined by Kabsch (SVD) on the inliers.
//! 5. **Pair information and the gyro gate**: each matched pair keeps its inlier bearings, their
//!    residual σ and the 3×3 information matrix Λ = Σ (I − a aᵀ)/σ² of its rotation — anisotropic:
//!    bearings bunched in a small overlap say little about the twist about the axis through it.
//!    A pair whose rotation differs from the gyro's by more than χ²₃ = `gate_chi2` against
//!    Λ⁻¹ + σ_g²(Δt) I (σ_g: the bias prior's drift over the gap plus white noise) is rejected.
//! 6. **Joint refinement** (`bundle.rs`): a rotation-only bundle adjustment over every
//!    match with a Cauchy loss (graduated from a wide scale), the gyro's relative rotations between
//!    consecutive key frames as priors, the first key frame as the anchor. The matches of one pair
//!    share errors (parallax of the part of the scene they see, lens-model error), so a pair's
//!    weight is capped by a systematic σ_sys (κ = 1/(1 + σ_sys² λ_max)), estimated from the pairs'
//!    disagreement with the joint solution. Pairs the solution does not explain (median residual
//!    beyond 3·√(σ² + σ_sys²)) are dropped and the problem re-solved. The marginal covariance
//!    (inverse normal matrix) gives each key frame's confidence.
//! 7. **Guard** (cross-validation): the edges are split into up to 10 folds; each fold is solved
//!    without its edges and their matches are scored (robust cost) under that solution and under
//!    the gyro's orientations. Unless the correction predicts them better by `guard_z` standard
//!    errors of the mean per-edge difference, every frame keeps the gyro's orientation; otherwise a key frame keeps the gyro's when its own held-out matches are
//!    predicted worse by more than `guard_margin` per held-out edge.
//! 8. Every frame gets the world-side correction `C = R_est R_imu⁻¹` interpolated (slerp, by
//!    timestamp) between its key frames — drift grows smoothly, so this is accurate. The report
//!    lists every pair (inliers, σ, best/worst-axis σ, gyro χ², status) and every frame (source,
//!    σ, inliers, correction).
//!
//! Angles in radians inside; the report uses degrees.

use crate::bundle::{log_q, Pairs, Prior, Problem};
use crate::camera::Camera;
use crate::manifest::Manifest;
use crate::{CaptureError, Result};
use glam::{DMat3, DQuat, DVec3};
use imageproc::binary_descriptors::brief::{brief, BriefDescriptor, TestPair};
use imageproc::binary_descriptors::BinaryDescriptor;
use imageproc::point::Point;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

#[derive(Clone, Debug)]
pub struct DriftOptions {
    pub key_angle_deg: f64,
    pub max_key_gap_s: f64,
    /// Feature images are box-downscaled to at most this width.
    pub feature_width: u32,
    pub fast_threshold: u8,
    /// Feature-image levels per stop of radiance.
    pub levels_per_stop: f32,
    pub cell_px: u32,
    /// Lower the FAST threshold (to 2) until this many corners are found.
    pub min_corners: usize,
    pub max_hamming: u32,
    pub ratio: f32,
    pub ransac_iters: usize,
    pub inlier_px: f64,
    pub min_inliers: usize,
    /// Prior on the gyro bias (drift rate), degrees per second.
    pub gyro_sigma_deg_s: f64,
    /// White orientation noise of the IMU per frame, degrees.
    pub imu_noise_deg: f64,
    /// A vision edge whose rotation differs from the gyro's by more than this χ² (3 degrees of
    /// freedom, covariance = the matches' own plus the gyro's drift over the gap) is rejected.
    /// 16.27 is the 99.9 % quantile.
    pub gate_chi2: f64,
    /// Cauchy scale of the bundle adjustment, in units of the per-match noise σ.
    pub cauchy: f64,
    /// Cross-validation guard (see [`correct`]): a key frame whose corrected rotation predicts
    /// held-out matches worse than the gyro's keeps the gyro's.
    pub guard: bool,
    /// A key frame falls back only when its held-out cost under the correction exceeds the gyro's
    /// by more than this per held-out edge touching it (≈ the χ²₃ mean: a per-frame difference
    /// below it is noise of the test, not evidence).
    pub guard_margin: f64,
    /// The correction is taken at all only when it predicts the held-out edges better than the
    /// gyro by this many standard errors of the mean per-edge difference (one-sided; 2 ≈ 98 %).
    pub guard_z: f64,
    /// Systematic error of a pair's rotation (shared by its matches), degrees: the start value,
    /// re-estimated from the data when `estimate_pair_sigma`, never below `pair_sigma_min_deg`.
    pub pair_sigma_deg: f64,
    pub estimate_pair_sigma: bool,
    pub pair_sigma_min_deg: f64,
    /// Key-frame pairs per key frame (largest predicted overlap first).
    pub max_pairs: usize,
    /// A key-frame pair is tried when at least this fraction of one view falls inside the other
    /// under the predicted rotation.
    pub min_overlap: f64,
    pub seed: u64,
}

impl Default for DriftOptions {
    fn default() -> DriftOptions {
        DriftOptions {
            key_angle_deg: 12.0,
            max_key_gap_s: 1.0,
            feature_width: 320,
            fast_threshold: 6,
            levels_per_stop: 24.0,
            cell_px: 8,
            min_corners: 600,
            max_hamming: 64,
            ratio: 0.8,
            ransac_iters: 300,
            inlier_px: 2.0,
            min_inliers: 15,
            gyro_sigma_deg_s: 0.3,
            imu_noise_deg: 0.05,
            gate_chi2: 16.27,
            cauchy: 2.5,
            guard: true,
            guard_margin: 3.0,
            guard_z: 2.0,
            pair_sigma_deg: 0.3,
            estimate_pair_sigma: true,
            pair_sigma_min_deg: 0.02,
            max_pairs: 10,
            min_overlap: 0.05,
            seed: 7,
        }
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct DriftReport {
    pub keyframes: usize,
    pub features_mean: f64,
    pub pairs_tried: usize,
    /// Vision edges used in the final bundle adjustment.
    pub edges: usize,
    /// Rejected edges: contradicting the gyro (χ² gate) plus inconsistent with the solution.
    pub edges_rejected: usize,
    pub edges_rejected_gyro: usize,
    pub edges_rejected_consistency: usize,
    pub inliers_mean: f64,
    /// Per-match angular noise σ used by the bundle adjustment (median of the edges' own), degrees.
    pub match_sigma_deg: f64,
    /// Systematic error σ_sys of a pair's rotation used (see [`DriftOptions::pair_sigma_deg`]).
    pub pair_sigma_deg: f64,
    /// Largest correction applied to a frame, degrees.
    pub max_correction_deg: f64,
    /// RMS residual of the matches (inside 3σ) after the solve, degrees.
    pub residual_rms_deg: f64,
    /// Held-out robust cost of the vision edges: under the corrected solution (each fold solved
    /// without it) and under the gyro's orientations.
    pub heldout_cost_corrected: f64,
    pub heldout_cost_gyro: f64,
    /// Key frames whose correction the guard refused (they keep the gyro's rotation).
    pub guard_fallbacks: usize,
    /// Every vision edge tried that matched.
    pub edge_list: Vec<EdgeRecord>,
    /// One entry per frame.
    pub frames: Vec<FrameEstimate>,
}

/// A vision edge between two key frames (frame indices of the manifest).
#[derive(Clone, Debug, Default, Serialize)]
pub struct EdgeRecord {
    pub a: usize,
    pub b: usize,
    pub inliers: usize,
    /// The matches' own residual σ after the pair's Kabsch fit, degrees.
    pub sigma_deg: f64,
    /// Standard deviation of the pair's relative rotation about its best- and worst-constrained
    /// axes, degrees (from the 3×3 information matrix Σ (I − x xᵀ)/σ²).
    pub best_axis_deg: f64,
    pub worst_axis_deg: f64,
    /// Angle between the pair's rotation and the gyro's, degrees, and its χ² (3 dof).
    pub gyro_diff_deg: f64,
    pub gyro_chi2: f64,
    /// "used", "gyro" (rejected by the gate) or "inconsistent" (rejected after the solve).
    pub status: String,
}

/// The corrected orientation's provenance and confidence for one frame.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FrameEstimate {
    pub keyframe: bool,
    /// "anchor" (the gauge), "vision" (a key frame of the bundle adjustment), "gyro" (a key frame
    /// the guard sent back to the gyro, or no correction at all), "interpolated" (the correction
    /// slerped between key frames by time).
    pub source: String,
    /// 1-σ uncertainty (largest axis) relative to the anchor, degrees: the bundle adjustment's
    /// marginal covariance for key frames, grown by the gyro prior elsewhere.
    pub sigma_deg: f64,
    /// Matches of the used edges that touch this (key) frame.
    pub inliers: usize,
    /// Angle between the corrected and the gyro's orientation, degrees.
    pub correction_deg: f64,
}

struct Features {
    bearings: Vec<DVec3>,
    pos: Vec<(f32, f32)>,
    desc: Vec<BriefDescriptor>,
    scale: f64,
    /// The log feature image (kept: other key frames are warped into it for matching).
    img: image::GrayImage,
}

/// Feature image: log-luminance of the linearised frame (`levels_per_stop` 8-bit levels per stop,
/// the frame's median at 128), box-downscaled by an integer factor. In log space a change of
/// exposure is a constant offset, to which FAST (differences) and BRIEF (comparisons) are blind, so
/// frames of different exposures match. Returns the image and the factor.
fn feature_image(rgb: &[u8], cam: &Camera, lin: &LogLut, max_w: u32) -> (image::GrayImage, u32) {
    let (w, h) = (cam.width, cam.height);
    let f = w.div_ceil(max_w).max(1);
    let (fw, fh) = (w / f, h / f);
    let mut logs = vec![0f32; (fw * fh) as usize];
    for y in 0..fh {
        for x in 0..fw {
            let mut s = 0f32;
            for dy in 0..f {
                for dx in 0..f {
                    let p = (((y * f + dy) * w + x * f + dx) * 3) as usize;
                    s += lin.y[0][rgb[p] as usize]
                        + lin.y[1][rgb[p + 1] as usize]
                        + lin.y[2][rgb[p + 2] as usize];
                }
            }
            logs[(y * fw + x) as usize] = (s / (f * f) as f32).max(1e-6).log2();
        }
    }
    let mut sorted: Vec<f32> = logs.iter().step_by(7).copied().collect();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let med = sorted[sorted.len() / 2];
    let img = image::GrayImage::from_fn(fw, fh, |x, y| {
        let v = 128.0 + lin.levels_per_stop * (logs[(y * fw + x) as usize] - med);
        image::Luma([v.round().clamp(0.0, 255.0) as u8])
    });
    (img, f)
}

/// Per-level luminance contributions Y_c·f⁻¹_c(z) for the log feature image.
pub struct LogLut {
    y: [[f32; 256]; 3],
    levels_per_stop: f32,
}

impl LogLut {
    pub fn new(resp: &crate::response::Response, levels_per_stop: f32) -> LogLut {
        let wts = [0.2126f32, 0.7152, 0.0722];
        let mut y = [[0.0; 256]; 3];
        for c in 0..3 {
            for z in 0..=255u8 {
                y[c][z as usize] = wts[c] * resp.inv(c, z);
            }
        }
        LogLut { y, levels_per_stop }
    }
}

/// Fraction of a frame's pixels that are neither near black nor near saturation.
pub fn well_exposed_fraction(rgb: &[u8]) -> f64 {
    let n = rgb.len() / 3;
    let good = rgb
        .chunks_exact(3)
        .step_by(7)
        .filter(|p| p.iter().all(|&z| (12..=243).contains(&z)))
        .count();
    good as f64 / n.div_ceil(7).max(1) as f64
}

fn test_pairs(seed: u64) -> Vec<TestPair> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut out = Vec::with_capacity(256);
    while out.len() < 256 {
        let mut c = [0u32; 4];
        let mut ok = true;
        for v in c.iter_mut() {
            // Gaussian (σ = 6.6 px) around the patch centre, as in Calonder et al.
            let g: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng);
            let x = (15.0 + 6.6 * g).round();
            ok &= (0.0..31.0).contains(&x);
            *v = x.max(0.0) as u32;
        }
        if ok && (c[0], c[1]) != (c[2], c[3]) {
            out.push(TestPair {
                p0: Point::new(c[0], c[1]),
                p1: Point::new(c[2], c[3]),
            });
        }
    }
    out
}

/// FAST-9 corners (best per cell, away from the border and from invalid pixels) with BRIEF
/// descriptors; positions in the image's own pixel grid.
fn detect(
    img: &image::GrayImage,
    valid: Option<&[bool]>,
    opt: &DriftOptions,
    pairs: &Vec<TestPair>,
) -> (Vec<Point<u32>>, Vec<BriefDescriptor>) {
    let (w, h) = img.dimensions();
    // Adaptive threshold: low-texture views (ceilings, sky) still get enough corners.
    let mut thr = opt.fast_threshold;
    let mut corners = imageproc::corners::corners_fast9(img, thr);
    while corners.len() < opt.min_corners && thr > 2 {
        thr -= 1;
        corners = imageproc::corners::corners_fast9(img, thr);
    }
    let margin = 20;
    let cells_x = w.div_ceil(opt.cell_px) as usize;
    let cells_y = h.div_ceil(opt.cell_px) as usize;
    let ok = |x: u32, y: u32| valid.is_none_or(|v| v[(y * w + x) as usize]);
    let mut best: Vec<Option<(u32, u32, f32)>> = vec![None; cells_x * cells_y];
    for c in corners {
        if c.x < margin || c.y < margin || c.x + margin >= w || c.y + margin >= h {
            continue;
        }
        let m = margin - 2;
        if !(ok(c.x - m, c.y - m)
            && ok(c.x + m, c.y - m)
            && ok(c.x - m, c.y + m)
            && ok(c.x + m, c.y + m))
        {
            continue;
        }
        let cell = (c.y / opt.cell_px) as usize * cells_x + (c.x / opt.cell_px) as usize;
        if best[cell].is_none_or(|b| c.score > b.2) {
            best[cell] = Some((c.x, c.y, c.score));
        }
    }
    let kps: Vec<Point<u32>> = best
        .iter()
        .flatten()
        .map(|&(x, y, _)| Point::new(x, y))
        .collect();
    match brief(img, &kps, 256, Some(pairs)) {
        Ok((d, _)) => (kps, d),
        Err(_) => (Vec::new(), Vec::new()),
    }
}

fn extract(
    rgb: &[u8],
    cam: &Camera,
    lut: &LogLut,
    opt: &DriftOptions,
    pairs: &Vec<TestPair>,
) -> Features {
    let (img, f) = feature_image(rgb, cam, lut, opt.feature_width);
    let (kps, desc) = detect(&img, None, opt, pairs);
    let s = f as f64;
    let bearings = kps
        .iter()
        .map(|p| cam.unproject((p.x as f64 + 0.5) * s, (p.y as f64 + 0.5) * s))
        .collect();
    let pos = kps.iter().map(|p| (p.x as f32, p.y as f32)).collect();
    Features {
        bearings,
        pos,
        desc,
        scale: s,
        img,
    }
}

/// Key frame b's feature image warped into key frame a's view by the predicted rotation
/// (b = M a), with its validity mask. After the warp both views have the same orientation and
/// scale, so plain BRIEF matches across sweeps and rolls.
fn warp(fb: &Features, rays_a: &[DVec3], m: DMat3, cam: &Camera) -> (image::GrayImage, Vec<bool>) {
    let (w, h) = fb.img.dimensions();
    let mut out = image::GrayImage::new(w, h);
    let mut valid = vec![false; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            let k = (y * w + x) as usize;
            let Some((u, v)) = cam.project(m * rays_a[k]) else {
                continue;
            };
            let (fx, fy) = (u / fb.scale - 0.5, v / fb.scale - 0.5);
            if fx < 0.0 || fy < 0.0 || fx >= (w - 1) as f64 || fy >= (h - 1) as f64 {
                continue;
            }
            let (x0, y0) = (fx as u32, fy as u32);
            let (tx, ty) = (fx - x0 as f64, fy - y0 as f64);
            let g = |xx: u32, yy: u32| fb.img.get_pixel(xx, yy)[0] as f64;
            let v = (1.0 - ty) * ((1.0 - tx) * g(x0, y0) + tx * g(x0 + 1, y0))
                + ty * ((1.0 - tx) * g(x0, y0 + 1) + tx * g(x0 + 1, y0 + 1));
            out.put_pixel(x, y, image::Luma([v.round() as u8]));
            valid[k] = true;
        }
    }
    (out, valid)
}

/// Rotation M with b ≈ M a from two bearing pairs (triad).
fn triad(a1: DVec3, a2: DVec3, b1: DVec3, b2: DVec3) -> Option<DMat3> {
    let frame = |u: DVec3, v: DVec3| -> Option<DMat3> {
        let x = u.normalize();
        let z = u.cross(v);
        if z.length_squared() < 1e-10 {
            return None;
        }
        let z = z.normalize();
        Some(DMat3::from_cols(x, z.cross(x), z))
    };
    let fa = frame(a1, a2)?;
    let fb = frame(b1, b2)?;
    Some(fb * fa.transpose())
}

/// Least-squares rotation b ≈ M a (Kabsch / orthogonal Procrustes via SVD).
fn kabsch(a: &[DVec3], b: &[DVec3]) -> DMat3 {
    let mut hm = nalgebra::Matrix3::<f64>::zeros();
    for (p, q) in a.iter().zip(b) {
        hm += nalgebra::Vector3::new(q.x, q.y, q.z)
            * nalgebra::Vector3::new(p.x, p.y, p.z).transpose();
    }
    let svd = hm.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let d = (u * vt).determinant().signum();
    let m = u * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d)) * vt;
    DMat3::from_cols(
        DVec3::new(m[(0, 0)], m[(1, 0)], m[(2, 0)]),
        DVec3::new(m[(0, 1)], m[(1, 1)], m[(2, 1)]),
        DVec3::new(m[(0, 2)], m[(1, 2)], m[(2, 2)]),
    )
}

/// A vision edge: M (b = M a) from the pair's Kabsch fit, its inlier bearings, their residual σ and
/// the 3×3 information matrix of M's right perturbation.
struct VisionEdge {
    a: usize,
    b: usize,
    m: DQuat,
    xa: Vec<DVec3>,
    xb: Vec<DVec3>,
    sigma: f64,
    info: DMat3,
}

/// Match key frames `a` → `b` and estimate M_ab (b = M a) robustly: warp b into a's view by the
/// predicted rotation, detect there, match by position (within `radius_px`) and descriptor.
#[allow(clippy::too_many_arguments)]
fn match_pair(
    fa: &Features,
    fb: &Features,
    rays_a: &[DVec3],
    predicted: DMat3,
    radius_px: f32,
    cam: &Camera,
    opt: &DriftOptions,
    pattern: &Vec<TestPair>,
    rng: &mut Pcg64Mcg,
) -> Option<(DMat3, Vec<DVec3>, Vec<DVec3>)> {
    if fa.desc.len() < opt.min_inliers {
        return None;
    }
    let (wimg, valid) = warp(fb, rays_a, predicted, cam);
    let (kps, descs) = detect(&wimg, Some(&valid), opt, pattern);
    if descs.len() < opt.min_inliers {
        return None;
    }
    let (iw, ih) = wimg.dimensions();
    let cell = radius_px.max(4.0);
    let gw = (iw as f32 / cell).ceil() as usize + 1;
    let gh = (ih as f32 / cell).ceil() as usize + 1;
    let mut grid: Vec<Vec<usize>> = vec![Vec::new(); gw * gh];
    for (k, p) in kps.iter().enumerate() {
        grid[(p.y as f32 / cell) as usize * gw + (p.x as f32 / cell) as usize].push(k);
    }
    let mut pa = Vec::new();
    let mut pb = Vec::new();
    for (i, da) in fa.desc.iter().enumerate() {
        let (x, y) = fa.pos[i];
        let (cx, cy) = ((x / cell) as i64, (y / cell) as i64);
        let (mut best, mut second, mut arg) = (u32::MAX, u32::MAX, usize::MAX);
        for gy in (cy - 1).max(0)..=(cy + 1).min(gh as i64 - 1) {
            for gx in (cx - 1).max(0)..=(cx + 1).min(gw as i64 - 1) {
                for &k in &grid[gy as usize * gw + gx as usize] {
                    let (bx, by) = (kps[k].x as f32, kps[k].y as f32);
                    if (bx - x).powi(2) + (by - y).powi(2) > radius_px * radius_px {
                        continue;
                    }
                    let d = da.hamming_distance(&descs[k]);
                    if d < best {
                        second = best;
                        best = d;
                        arg = k;
                    } else if d < second {
                        second = d;
                    }
                }
            }
        }
        if arg != usize::MAX && best <= opt.max_hamming && (best as f32) < opt.ratio * second as f32
        {
            let p = kps[arg];
            let ray = cam.unproject((p.x as f64 + 0.5) * fa.scale, (p.y as f64 + 0.5) * fa.scale);
            pa.push(fa.bearings[i]);
            pb.push((predicted * ray).normalize());
        }
    }
    if pa.len() < opt.min_inliers {
        return None;
    }
    let thr = (opt.inlier_px * cam.pixel_angle() * fb.scale).cos();
    let count = |m: &DMat3| -> Vec<bool> {
        pa.iter()
            .zip(&pb)
            .map(|(a, b)| (*m * *a).dot(*b) > thr)
            .collect()
    };
    let mut best_in: Vec<bool> = Vec::new();
    let mut best_n = 0;
    for _ in 0..opt.ransac_iters {
        let i = rng.random_range(0..pa.len());
        let j = rng.random_range(0..pa.len());
        if i == j {
            continue;
        }
        let Some(m) = triad(pa[i], pa[j], pb[i], pb[j]) else {
            continue;
        };
        let inl = count(&m);
        let n = inl.iter().filter(|&&x| x).count();
        if n > best_n {
            best_n = n;
            best_in = inl;
        }
    }
    if best_n < opt.min_inliers || (best_n as f64) < 0.3 * pa.len() as f64 {
        return None;
    }
    let mut m = DMat3::IDENTITY;
    for _ in 0..2 {
        let (sa, sb): (Vec<DVec3>, Vec<DVec3>) = pa
            .iter()
            .zip(&pb)
            .zip(&best_in)
            .filter(|(_, &k)| k)
            .map(|((a, b), _)| (*a, *b))
            .unzip();
        m = kabsch(&sa, &sb);
        best_in = count(&m);
    }
    let (sa, sb): (Vec<DVec3>, Vec<DVec3>) = pa
        .iter()
        .zip(&pb)
        .zip(&best_in)
        .filter(|(_, &k)| k)
        .map(|((a, b), _)| (*a, *b))
        .unzip();
    (sa.len() >= opt.min_inliers).then_some((m, sa, sb))
}
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// Eigenvalues of a symmetric 3×3 matrix, ascending.
fn sym_eigenvalues(m: DMat3) -> [f64; 3] {
    let a = nalgebra::Matrix3::from_fn(|r, c| m.col(c)[r]);
    let mut e: Vec<f64> = a.symmetric_eigen().eigenvalues.iter().copied().collect();
    e.sort_by(|x, y| x.total_cmp(y));
    [e[0], e[1], e[2]]
}

/// The pair's residual σ at its Kabsch fit (floored at `floor`) and the information matrix of the
/// right perturbation ε of M (b ≈ M exp(ε) a): Σ (I − a aᵀ)/σ². A small overlap puts all bearings
/// near one axis u, and the information about rotations about u is only Σ sin²(a, u)/σ².
fn edge_info(m: DMat3, xa: &[DVec3], xb: &[DVec3], floor: f64) -> (f64, DMat3) {
    let ss: f64 = xa
        .iter()
        .zip(xb)
        .map(|(a, b)| (m * *a - *b).length_squared())
        .sum();
    let dof = (2 * xa.len()).saturating_sub(3).max(1);
    let sigma = (ss / dof as f64).sqrt().max(floor);
    let mut info = DMat3::ZERO;
    for a in xa {
        info += DMat3::IDENTITY - outer(*a, *a);
    }
    (sigma, info * (1.0 / (sigma * sigma)))
}

/// Standard deviation of the gyro's relative rotation over `dt` seconds, radians: the bias prior's
/// drift plus the white noise of both ends.
fn gyro_sigma(opt: &DriftOptions, dt: f64) -> f64 {
    let d = opt.gyro_sigma_deg_s.to_radians() * dt.abs();
    let w = opt.imu_noise_deg.to_radians();
    (d * d + 2.0 * w * w).sqrt().max(1e-6)
}

/// Angle between the pair's rotation and the gyro's `gyro_m` (radians) and its χ²: the difference
/// δ = log(M_gyro⁻¹ M_vision) against the covariance Λ⁻¹ + σ_g² I (the matches' own uncertainty,
/// anisotropic, plus the drift the gyro may have accumulated between the frames).
fn gyro_gate(e: &VisionEdge, gyro_m: DQuat, sg: f64) -> (f64, f64) {
    let d = log_q(gyro_m.inverse() * e.m);
    let cov = (e.info + DMat3::IDENTITY * 1e-12).inverse() + DMat3::IDENTITY * (sg * sg);
    (d.length(), d.dot(cov.inverse() * d))
}

/// Correct the orientations of every frame. `load(i)` decodes frame i (8-bit RGB); it is called
/// only for key-frame candidates. Returns camera → world rotations for all frames.
pub fn correct(
    manifest: &Manifest,
    cam: &Camera,
    response: &crate::response::Response,
    load: &(dyn Fn(usize) -> Result<Vec<u8>> + Sync),
    opt: &DriftOptions,
    cancel: &(dyn Fn() -> bool + Sync),
) -> Result<(Vec<DQuat>, DriftReport)> {
    let n = manifest.frames.len();
    let imu: Vec<DQuat> = (0..n).map(|i| manifest.rotation(i)).collect();
    let ts: Vec<f64> = manifest.frames.iter().map(|f| f.timestamp).collect();
    // Key-frame candidates along the IMU track.
    let mut cand = vec![0usize];
    for i in 1..n {
        let last = *cand.last().expect("non-empty");
        if imu[i].angle_between(imu[last]) > opt.key_angle_deg.to_radians()
            || ts[i] - ts[last] >= opt.max_key_gap_s
            || i == n - 1
        {
            cand.push(i);
        }
    }
    // Load candidates; a badly exposed one is replaced by the next well-exposed frame nearby.
    let pick = |c: usize| -> Result<Option<(usize, Vec<u8>)>> {
        for i in c..(c + 6).min(n) {
            if cancel() {
                return Err(CaptureError::Cancelled);
            }
            let rgb = load(i)?;
            if well_exposed_fraction(&rgb) >= 0.4 {
                return Ok(Some((i, rgb)));
            }
        }
        Ok(None)
    };
    let pairs_pattern = test_pairs(opt.seed);
    let lut = LogLut::new(response, opt.levels_per_stop);
    let work = |c: &usize| -> Result<Option<(usize, Features)>> {
        Ok(pick(*c)?.map(|(i, rgb)| (i, extract(&rgb, cam, &lut, opt, &pairs_pattern))))
    };
    #[cfg(feature = "parallel")]
    let loaded: Vec<Result<Option<(usize, Features)>>> = {
        use rayon::prelude::*;
        cand.par_iter().map(work).collect()
    };
    #[cfg(not(feature = "parallel"))]
    let loaded: Vec<Result<Option<(usize, Features)>>> = cand.iter().map(work).collect();
    let mut keys: Vec<(usize, Features)> = Vec::new();
    for r in loaded {
        if let Some((i, f)) = r? {
            if keys.last().is_none_or(|(j, _)| *j != i) {
                keys.push((i, f));
            }
        }
    }
    let mut report = DriftReport {
        keyframes: keys.len(),
        features_mean: keys.iter().map(|(_, f)| f.desc.len() as f64).sum::<f64>()
            / keys.len().max(1) as f64,
        ..Default::default()
    };
    if keys.len() < 2 {
        report.frames = (0..n)
            .map(|_| FrameEstimate {
                source: "gyro".into(),
                ..Default::default()
            })
            .collect();
        return Ok((imu, report));
    }
    let px_per_rad = 1.0 / cam.pixel_angle();
    let (fw, fh) = keys[0].1.img.dimensions();
    let fs = keys[0].1.scale;
    let rays_feat: Vec<DVec3> = (0..fh)
        .flat_map(|y| (0..fw).map(move |x| (x, y)))
        .map(|(x, y)| cam.unproject((x as f64 + 0.5) * fs, (y as f64 + 0.5) * fs))
        .collect();
    let run = |&(a, b): &(usize, usize), pred: &[DQuat], radius_px: f64| -> Option<VisionEdge> {
        let predicted = DMat3::from_quat(pred[b].inverse() * pred[a]);
        let radius = (radius_px / keys[b].1.scale).min(90.0) as f32;
        let mut rng = Pcg64Mcg::seed_from_u64(opt.seed ^ ((a as u64) << 32 | b as u64));
        let r = match_pair(
            &keys[a].1,
            &keys[b].1,
            &rays_feat,
            predicted,
            radius,
            cam,
            opt,
            &pairs_pattern,
            &mut rng,
        );
        let (m, xa, xb) = r?;
        // Floor: FAST corners sit on the feature image's pixel grid (±½ px, σ ≈ 0.3 px).
        let floor = 0.3 * cam.pixel_angle() * keys[b].1.scale;
        let (sigma, info) = edge_info(m, &xa, &xb, floor);
        Some(VisionEdge {
            a,
            b,
            m: DQuat::from_mat3(&m).normalize(),
            xa,
            xb,
            sigma,
            info,
        })
    };
    let run_all = |tasks: &[(usize, usize)], pred: &[DQuat], radius_px: f64| -> Vec<VisionEdge> {
        #[cfg(feature = "parallel")]
        let found: Vec<Option<VisionEdge>> = {
            use rayon::prelude::*;
            tasks.par_iter().map(|t| run(t, pred, radius_px)).collect()
        };
        #[cfg(not(feature = "parallel"))]
        let found: Vec<Option<VisionEdge>> =
            tasks.iter().map(|t| run(t, pred, radius_px)).collect();
        found.into_iter().flatten().collect()
    };
    let nk = keys.len();
    let imu_keys: Vec<DQuat> = keys.iter().map(|(i, _)| imu[*i]).collect();
    let kts: Vec<f64> = keys.iter().map(|(i, _)| ts[*i]).collect();
    // Gyro priors between consecutive key frames.
    let priors: Vec<Prior> = (1..nk)
        .map(|b| Prior {
            a: b - 1,
            b,
            m: imu_keys[b].inverse() * imu_keys[b - 1],
            sigma: gyro_sigma(opt, kts[b] - kts[b - 1]),
        })
        .collect();
    // Gate: a pair whose rotation contradicts the gyro beyond both noise models is a false match
    // (repeated structure, a twist the small overlap cannot see, parallax).
    let mut records: Vec<EdgeRecord> = Vec::new();
    let mut gate = |found: Vec<VisionEdge>, edges: &mut Vec<(VisionEdge, usize)>| {
        for e in found {
            let gm = imu_keys[e.b].inverse() * imu_keys[e.a];
            let (diff, chi2) = gyro_gate(&e, gm, gyro_sigma(opt, kts[e.b] - kts[e.a]));
            let ev = sym_eigenvalues(e.info);
            let ok = chi2 <= opt.gate_chi2;
            records.push(EdgeRecord {
                a: keys[e.a].0,
                b: keys[e.b].0,
                inliers: e.xa.len(),
                sigma_deg: e.sigma.to_degrees(),
                best_axis_deg: (1.0 / ev[2].max(1e-300)).sqrt().to_degrees(),
                worst_axis_deg: (1.0 / ev[0].max(1e-300)).sqrt().to_degrees(),
                gyro_diff_deg: diff.to_degrees(),
                gyro_chi2: chi2,
                status: if ok { "used" } else { "gyro" }.into(),
            });
            if ok {
                edges.push((e, records.len() - 1));
            }
        }
    };
    let anchor_q = imu_keys[0];
    let floor = 0.3 * cam.pixel_angle() * keys[0].1.scale;
    let match_sigma = |edges: &[(VisionEdge, usize)]| -> f64 {
        let mut s: Vec<f64> = edges.iter().map(|(e, _)| e.sigma).collect();
        crate::median(&mut s).unwrap_or(floor).max(floor)
    };
    // Matches of one pair are not independent: they share the parallax of the part of the scene
    // they see and the lens-model error of that part of both frames. Their joint information is
    // capped by a systematic error σ_sys of the pair's rotation: weight κ = 1 / (1 + σ_sys² λ_max),
    // λ_max the largest eigenvalue of the pair's information at the common σ.
    let to_pairs = |edges: &[(VisionEdge, usize)], sigma: f64, sys: f64| -> Vec<Pairs> {
        edges
            .iter()
            .map(|(e, _)| {
                let lmax = sym_eigenvalues(e.info)[2] * (e.sigma * e.sigma) / (sigma * sigma);
                Pairs {
                    a: e.a,
                    b: e.b,
                    xa: e.xa.clone(),
                    xb: e.xb.clone(),
                    weight: 1.0 / (1.0 + sys * sys * lmax),
                }
            })
            .collect()
    };
    fn problem<'a>(
        pairs: &'a [Pairs],
        priors: &'a [Prior],
        anchor_q: DQuat,
        sigma: f64,
        cauchy: f64,
    ) -> Problem<'a> {
        Problem {
            n: priors.len() + 1,
            vision: pairs,
            priors,
            anchor: 0,
            anchor_q,
            sigma,
            cauchy,
        }
    }
    // Stage 1: neighbouring key frames, predicted by the gyro (drift over a second is tiny).
    let seq: Vec<(usize, usize)> = (1..nk)
        .flat_map(|b| [(b.saturating_sub(2), b), (b - 1, b)])
        .filter(|(a, b)| a != b)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let seq_radius =
        12.0 + 2.0 * opt.gyro_sigma_deg_s.to_radians() * 2.0 * opt.max_key_gap_s * px_per_rad;
    let mut edges: Vec<(VisionEdge, usize)> = Vec::new();
    gate(run_all(&seq, &imu_keys, seq_radius), &mut edges);
    let sys0 = opt.pair_sigma_deg.to_radians();
    let pairs = to_pairs(&edges, match_sigma(&edges), sys0);
    let rots = problem(&pairs, &priors, anchor_q, match_sigma(&edges), opt.cauchy)
        .solve_graduated(&imu_keys, 12, false)
        .rots;
    // Stage 2: loop closures and neighbouring sweeps (overlapping views, closest axes first),
    // predicted by the stage-1 track, whose error grows only with the matching noise.
    // Every pair whose predicted views overlap, not only close optical axes: neighbouring
    // sweeps overlap in strips near the image edges, and those pairs tie the rows together.
    let grid: Vec<DVec3> = (0..12)
        .flat_map(|y| (0..16).map(move |x| (x, y)))
        .map(|(x, y)| {
            cam.unproject(
                (x as f64 + 0.5) * cam.width as f64 / 16.0,
                (y as f64 + 0.5) * cam.height as f64 / 12.0,
            )
        })
        .collect();
    let overlap = |a: usize, b: usize| -> f64 {
        let m = DMat3::from_quat(rots[b].inverse() * rots[a]);
        grid.iter()
            .filter(|r| cam.project(m * **r).is_some())
            .count() as f64
            / grid.len() as f64
    };
    let axis = |k: usize| rots[k] * DVec3::Z;
    let fov = cam.half_angle();
    let mut loops = Vec::new();
    for b in 1..nk {
        let mut near: Vec<(f64, usize)> = (0..b.saturating_sub(2))
            .filter(|&a| axis(a).angle_between(axis(b)) < 2.0 * fov)
            .map(|a| (overlap(a, b), a))
            .filter(|&(o, _)| o >= opt.min_overlap)
            .collect();
        near.sort_by(|x, y| y.0.total_cmp(&x.0));
        loops.extend(near.iter().take(opt.max_pairs).map(|&(_, a)| (a, b)));
    }
    report.pairs_tried = seq.len() + loops.len();
    gate(run_all(&loops, &rots, 16.0 * keys[0].1.scale), &mut edges);
    report.edges_rejected_gyro = records.len() - edges.len();
    // Joint refinement over every match; then drop edges whose matches the solution does not
    // explain (median residual beyond 3·√(σ² + σ_sys²)), re-solving after each round.
    let sigma = match_sigma(&edges);
    let mut sys = sys0;
    let mut pairs = to_pairs(&edges, sigma, sys);
    let mut rots = problem(&pairs, &priors, anchor_q, sigma, opt.cauchy)
        .solve_graduated(&rots, 20, false)
        .rots;
    if opt.estimate_pair_sigma {
        // σ_sys from the pairs' disagreement with the joint solution (median |δ| of a 3-D
        // Gaussian is 1.54 σ), less their own noise; then solve again.
        let mut d: Vec<f64> = edges
            .iter()
            .map(|(e, _)| {
                let own = (e.info + DMat3::IDENTITY * 1e-12).inverse();
                let dd = log_q(e.m.inverse() * rots[e.b].inverse() * rots[e.a]).length_squared();
                (dd - (own.x_axis.x + own.y_axis.y + own.z_axis.z)).max(0.0)
            })
            .collect();
        if let Some(m) = crate::median(&mut d) {
            // ×2: in-sample residuals of the joint fit are shrunk by √(1 − leverage), and a pair
            // is one of only a few constraints on its frames (leverage ≈ ¾).
            sys = (2.0 * m.sqrt() / 1.54).max(opt.pair_sigma_min_deg.to_radians());
            pairs = to_pairs(&edges, sigma, sys);
            rots = problem(&pairs, &priors, anchor_q, sigma, opt.cauchy)
                .solve_graduated(&rots, 20, false)
                .rots;
        }
    }
    for _ in 0..3 {
        let m_rel = |p: &Pairs| DMat3::from_quat(rots[p.b].inverse() * rots[p.a]);
        let bad: Vec<bool> = pairs
            .iter()
            .map(|p| {
                let m = m_rel(p);
                let mut r: Vec<f64> =
                    p.xa.iter()
                        .zip(&p.xb)
                        .map(|(a, b)| (m * *a).angle_between(*b))
                        .collect();
                crate::median(&mut r).unwrap_or(0.0) > 3.0 * sigma.hypot(sys)
            })
            .collect();
        if !bad.contains(&true) {
            break;
        }
        let mut it = bad.iter();
        edges.retain(|(_, rec)| {
            let b = *it.next().expect("same length");
            if b {
                records[*rec].status = "inconsistent".into();
            }
            !b
        });
        report.edges_rejected_consistency += bad.iter().filter(|&&b| b).count();
        pairs = to_pairs(&edges, sigma, sys);
        rots = problem(&pairs, &priors, anchor_q, sigma, opt.cauchy)
            .solve_graduated(&rots, 20, false)
            .rots;
    }
    let prob = problem(&pairs, &priors, anchor_q, sigma, opt.cauchy);
    let sol = prob.solve_graduated(&rots, 20, true);
    let rots = sol.rots;
    // Guard: cross-validation over the edges. Each of F folds (edge index mod F) is solved without
    // its edges, and their matches are scored (robust cost) under that solution and under the
    // gyro's orientations. All key frames fall back to the gyro when the correction does not
    // predict them significantly better (below); otherwise a key frame falls back when the held-out matches that
    // touch it are predicted worse than by the gyro by more than `guard_margin` per edge.
    let ne = pairs.len();
    let folds = ne.min(10);
    let fold_cost = |f: usize| -> Vec<(usize, f64, f64)> {
        let skip: Vec<bool> = (0..ne).map(|e| e % folds == f).collect();
        let s = prob.solve(&rots, Some(&skip), 12, false);
        (0..ne)
            .filter(|e| skip[*e])
            .map(|e| {
                (
                    e,
                    prob.pairs_cost(&pairs[e], &s.rots),
                    prob.pairs_cost(&pairs[e], &imu_keys),
                )
            })
            .collect()
    };
    #[cfg(feature = "parallel")]
    let scored: Vec<Vec<(usize, f64, f64)>> = {
        use rayon::prelude::*;
        (0..folds).into_par_iter().map(fold_cost).collect()
    };
    #[cfg(not(feature = "parallel"))]
    let scored: Vec<Vec<(usize, f64, f64)>> = (0..folds).map(fold_cost).collect();
    let mut c_corr = vec![0.0; nk];
    let mut c_gyro = vec![0.0; nk];
    let mut inliers = vec![0usize; nk];
    let mut heldout = vec![0usize; nk];
    for &(e, cc, cg) in scored.iter().flatten() {
        let p = &pairs[e];
        for k in [p.a, p.b] {
            c_corr[k] += cc;
            c_gyro[k] += cg;
            heldout[k] += 1;
        }
        report.heldout_cost_corrected += cc;
        report.heldout_cost_gyro += cg;
    }
    for p in &pairs {
        inliers[p.a] += p.xa.len();
        inliers[p.b] += p.xa.len();
    }
    // The global test is a paired one over the held-out edges: the correction must predict them
    // better by more than `guard_z` standard errors of the mean difference (with one edge: not
    // worse). A mere tie means vision and gyro agree within the noise of the test, and the gyro's
    // track (smooth, unbiased by parallax) is kept: on the Durlach panorama started from Hugin's
    // orientations the totals were 27.8 vs 28.2, and taking the correction moved them 0.58°.
    let diffs: Vec<f64> = scored
        .iter()
        .flatten()
        .map(|&(_, cc, cg)| cc - cg)
        .collect();
    let nd = diffs.len() as f64;
    let mean = diffs.iter().sum::<f64>() / nd.max(1.0);
    let sd = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (nd - 1.0).max(1.0)).sqrt();
    let global_ok = !opt.guard
        || if diffs.len() >= 2 {
            mean + opt.guard_z * sd / nd.sqrt() < 0.0
        } else {
            report.heldout_cost_corrected <= report.heldout_cost_gyro
        };
    // Key frames that set the correction track: (time, correction, σ, source).
    let mut track: Vec<(f64, DQuat, f64, &str, usize)> = Vec::new();
    let mut key_of = vec![usize::MAX; n];
    for k in 0..nk {
        let i = keys[k].0;
        key_of[i] = k;
        let sig = sym_eigenvalues(sol.cov.get(k).copied().unwrap_or(DMat3::ZERO))[2]
            .max(0.0)
            .sqrt();
        if k == 0 {
            track.push((ts[i], rots[0] * imu[i].inverse(), 0.0, "anchor", i));
        } else if inliers[k] == 0 {
            // No match constrains it: its correction follows the neighbours'.
        } else if global_ok
            && (!opt.guard || c_corr[k] <= c_gyro[k] + opt.guard_margin * heldout[k] as f64)
        {
            track.push((ts[i], rots[k] * imu[i].inverse(), sig, "vision", i));
        } else {
            report.guard_fallbacks += 1;
            track.push((
                ts[i],
                DQuat::IDENTITY,
                gyro_sigma(opt, ts[i] - kts[0]),
                "gyro",
                i,
            ));
        }
    }
    report.edges = edges.len();
    report.edges_rejected = report.edges_rejected_gyro + report.edges_rejected_consistency;
    report.match_sigma_deg = sigma.to_degrees();
    report.pair_sigma_deg = sys.to_degrees();
    report.inliers_mean =
        pairs.iter().map(|p| p.xa.len() as f64).sum::<f64>() / pairs.len().max(1) as f64;
    let (mut ss, mut cnt) = (0.0, 0usize);
    for p in &pairs {
        let m = DMat3::from_quat(rots[p.b].inverse() * rots[p.a]);
        for (a, b) in p.xa.iter().zip(&p.xb) {
            let r = (m * *a).angle_between(*b);
            if r < 3.0 * sigma {
                ss += r * r;
                cnt += 1;
            }
        }
    }
    report.residual_rms_deg = (ss / cnt.max(1) as f64).sqrt().to_degrees();
    report.edge_list = records;
    // Interpolate the world-side correction to every frame.
    let mut out = Vec::with_capacity(n);
    let mut seg = 0;
    for i in 0..n {
        while seg + 1 < track.len() - 1 && ts[i] > track[seg + 1].0 {
            seg += 1;
        }
        let (t0, c0, s0, _, _) = track[seg];
        let (t1, c1, s1, _, _) = track[(seg + 1).min(track.len() - 1)];
        let tau = if t1 > t0 {
            ((ts[i] - t0) / (t1 - t0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let c = c0.slerp(c1, tau);
        let q = (c * imu[i]).normalize();
        let k = key_of[i];
        let (source, sigma_deg) = match track.iter().find(|t| t.4 == i) {
            Some(&(_, _, s, src, _)) => (src, s),
            None => {
                let dt = (ts[i] - t0).abs().min((t1 - ts[i]).abs());
                let s = s0.max(s1);
                ("interpolated", (s * s + gyro_sigma(opt, dt).powi(2)).sqrt())
            }
        };
        let correction_deg = q.angle_between(imu[i]).to_degrees();
        report.max_correction_deg = report.max_correction_deg.max(correction_deg);
        report.frames.push(FrameEstimate {
            keyframe: k != usize::MAX,
            source: source.into(),
            sigma_deg: sigma_deg.to_degrees(),
            inliers: if k != usize::MAX { inliers[k] } else { 0 },
            correction_deg,
        });
        out.push(q);
    }
    Ok((out, report))
}
