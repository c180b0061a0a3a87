//! Drift correction (paper §3.1: "drift of the IMU is compensated by feature matching").
//!
//! 1. **Key frames** are picked along the IMU track (every `key_angle_deg` of rotation or
//!    `max_key_gap_s`), skipping badly exposed frames (exposure-sweep frames are mostly black).
//! 2. **Features**: FAST-9 corners (imageproc), one per 16-px cell for an even spread, described by
//!    BRIEF-256 with a fixed, seeded pattern; bearings are unit rays of the calibrated camera.
//! 3. **Matching** between key frames whose optical axes are close: guided by the IMU's relative
//!    rotation (search radius grows with the time between the frames, i.e. with possible drift),
//!    Hamming distance with Lowe's ratio test.
//! 4. **RANSAC over bearing vectors**: a pure rotation maps bearings b = M a; two pairs determine M
//!    (triad); inliers within `inlier_px` pixels of angle; refined by Kabsch (SVD) on the inliers.
//! 5. **Pose graph**: key-frame rotations R_k minimise Σ ‖log(M_ab⁻¹ R_b⁻¹ R_a)‖²_W over the vision
//!    edges and the gyro's relative rotations between consecutive key frames (weighted by the bias
//!    prior), anchored at the first key frame; Gauss–Newton on SO(3) with right perturbations, one
//!    round of outlier-edge rejection.
//! 6. Every frame gets the world-side correction `C = R_est R_imu⁻¹` interpolated (slerp, by
//!    timestamp) between its key frames — drift grows smoothly, so this is accurate.
//!
//! Angles in radians inside; the report uses degrees.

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
    /// Key-frame pairs per key frame (closest optical axes first).
    pub max_pairs: usize,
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
            min_inliers: 25,
            gyro_sigma_deg_s: 0.3,
            max_pairs: 6,
            seed: 7,
        }
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct DriftReport {
    pub keyframes: usize,
    pub features_mean: f64,
    pub pairs_tried: usize,
    pub edges: usize,
    pub edges_rejected: usize,
    pub inliers_mean: f64,
    /// Largest correction applied to a frame, degrees.
    pub max_correction_deg: f64,
    /// RMS residual of the vision edges after the solve, degrees.
    pub residual_rms_deg: f64,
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

struct Edge {
    a: usize,
    b: usize,
    m: DQuat,
    weight: f64,
    vision: bool,
    inliers: usize,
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
) -> Option<(DMat3, usize)> {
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
    let n = best_in.iter().filter(|&&x| x).count();
    (n >= opt.min_inliers).then_some((m, n))
}

fn log_q(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let (axis, ang) = q.to_axis_angle();
    axis * ang
}

/// Gauss–Newton on the key-frame rotations; returns per-edge residual angles.
fn solve(
    rots: &mut [DQuat],
    edges: &[Edge],
    anchor: DQuat,
    anchor_w: f64,
    iters: usize,
) -> Vec<f64> {
    let k = rots.len();
    for _ in 0..iters {
        let mut h = nalgebra::DMatrix::<f64>::zeros(3 * k, 3 * k);
        let mut g = nalgebra::DVector::<f64>::zeros(3 * k);
        let mut add = |ia: usize, ja: &DMat3, ib: Option<(usize, DMat3)>, r: DVec3, w: f64| {
            let blocks: Vec<(usize, DMat3)> = std::iter::once((ia, *ja)).chain(ib).collect();
            for &(p, jp) in &blocks {
                for &(q, jq) in &blocks {
                    let m = jp.transpose() * jq * w;
                    for r_ in 0..3 {
                        for c_ in 0..3 {
                            h[(3 * p + r_, 3 * q + c_)] += m.col(c_)[r_];
                        }
                    }
                }
                let v = jp.transpose() * r * w;
                for r_ in 0..3 {
                    g[3 * p + r_] += v[r_];
                }
            }
        };
        for e in edges {
            let q = rots[e.b].inverse() * rots[e.a];
            let r0 = log_q(e.m.inverse() * q);
            let qt = DMat3::from_quat(q).transpose();
            add(e.a, &DMat3::IDENTITY, Some((e.b, -qt)), r0, e.weight);
        }
        add(
            0,
            &DMat3::IDENTITY,
            None,
            log_q(anchor.inverse() * rots[0]),
            anchor_w,
        );
        let Some(ch) = h.cholesky() else {
            break;
        };
        let dx = ch.solve(&(-g));
        let mut step = 0.0f64;
        for (i, r) in rots.iter_mut().enumerate() {
            let d = DVec3::new(dx[3 * i], dx[3 * i + 1], dx[3 * i + 2]);
            step = step.max(d.length());
            *r = (*r * crate::exp_so3(d)).normalize();
        }
        if step < 1e-10 {
            break;
        }
    }
    edges
        .iter()
        .map(|e| log_q(e.m.inverse() * rots[e.b].inverse() * rots[e.a]).length())
        .collect()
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
        return Ok((imu, report));
    }
    let px_per_rad = 1.0 / cam.pixel_angle();
    let (fw, fh) = keys[0].1.img.dimensions();
    let fs = keys[0].1.scale;
    let rays_feat: Vec<DVec3> = (0..fh)
        .flat_map(|y| (0..fw).map(move |x| (x, y)))
        .map(|(x, y)| cam.unproject((x as f64 + 0.5) * fs, (y as f64 + 0.5) * fs))
        .collect();
    let run = |&(a, b): &(usize, usize), pred: &[DQuat], radius_px: f64| -> Option<Edge> {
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
        let (m, inl) = r?;
        let sigma = 0.5 * cam.pixel_angle() * keys[b].1.scale;
        Some(Edge {
            a,
            b,
            m: DQuat::from_mat3(&m).normalize(),
            weight: inl as f64 / (sigma * sigma),
            vision: true,
            inliers: inl,
        })
    };
    let run_all = |tasks: &[(usize, usize)], pred: &[DQuat], radius_px: f64| -> Vec<Edge> {
        #[cfg(feature = "parallel")]
        let found: Vec<Option<Edge>> = {
            use rayon::prelude::*;
            tasks.par_iter().map(|t| run(t, pred, radius_px)).collect()
        };
        #[cfg(not(feature = "parallel"))]
        let found: Vec<Option<Edge>> = tasks.iter().map(|t| run(t, pred, radius_px)).collect();
        found.into_iter().flatten().collect()
    };
    let imu_keys: Vec<DQuat> = keys.iter().map(|(i, _)| imu[*i]).collect();
    // Gyro edges between consecutive key frames.
    let mut edges: Vec<Edge> = Vec::new();
    for b in 1..keys.len() {
        let (ia, ib) = (keys[b - 1].0, keys[b].0);
        let s = (opt.gyro_sigma_deg_s.to_radians() * (ts[ib] - ts[ia]).abs()).max(1e-5);
        edges.push(Edge {
            a: b - 1,
            b,
            m: imu[ib].inverse() * imu[ia],
            weight: 1.0 / (s * s),
            vision: false,
            inliers: 0,
        });
    }
    // Stage 1: neighbouring key frames, predicted by the gyro (drift over a second is tiny).
    let seq: Vec<(usize, usize)> = (1..keys.len())
        .flat_map(|b| [(b.saturating_sub(2), b), (b - 1, b)])
        .filter(|(a, b)| a != b)
        .collect();
    let seq_radius =
        12.0 + 2.0 * opt.gyro_sigma_deg_s.to_radians() * 2.0 * opt.max_key_gap_s * px_per_rad;
    edges.extend(run_all(&seq, &imu_keys, seq_radius));
    let anchor = imu_keys[0];
    let anchor_w = 1e12;
    let mut rots = imu_keys.clone();
    solve(&mut rots, &edges, anchor, anchor_w, 8);
    // Stage 2: loop closures and neighbouring sweeps (overlapping views, closest axes first),
    // predicted by the stage-1 track, whose error grows only with the matching noise.
    let axis = |k: usize| rots[k] * DVec3::Z;
    let fov = cam.half_angle();
    let mut loops = Vec::new();
    for b in 1..keys.len() {
        let mut near: Vec<(f64, usize)> = (0..b.saturating_sub(2))
            .map(|a| (axis(a).angle_between(axis(b)), a))
            .filter(|&(ang, _)| ang < 0.9 * fov)
            .collect();
        near.sort_by(|x, y| x.0.total_cmp(&y.0));
        loops.extend(near.iter().take(opt.max_pairs).map(|&(_, a)| (a, b)));
    }
    report.pairs_tried = seq.len() + loops.len();
    edges.extend(run_all(&loops, &rots, 16.0 * keys[0].1.scale));
    let res = solve(&mut rots, &edges, anchor, anchor_w, 8);
    // Reject vision edges that disagree with the solution (false matches), then re-solve.
    let limit =
        (6.0 * opt.inlier_px * cam.pixel_angle() * keys[0].1.scale).max(0.2f64.to_radians());
    let before = edges.len();
    let keep: Vec<bool> = edges
        .iter()
        .zip(&res)
        .map(|(e, &r)| !e.vision || r < limit)
        .collect();
    let mut it = keep.iter();
    edges.retain(|_| *it.next().expect("same length"));
    report.edges_rejected = before - edges.len();
    let res = solve(&mut rots, &edges, anchor, anchor_w, 8);
    let vis: Vec<(&Edge, f64)> = edges.iter().zip(res).filter(|(e, _)| e.vision).collect();
    report.edges = vis.len();
    report.inliers_mean =
        vis.iter().map(|(e, _)| e.inliers as f64).sum::<f64>() / vis.len().max(1) as f64;
    report.residual_rms_deg = (vis.iter().map(|(_, r)| r * r).sum::<f64>()
        / vis.len().max(1) as f64)
        .sqrt()
        .to_degrees();
    // Interpolate the world-side correction to every frame.
    let corr: Vec<(f64, DQuat)> = keys
        .iter()
        .zip(&rots)
        .map(|((i, _), r)| (ts[*i], *r * imu[*i].inverse()))
        .collect();
    let mut out = Vec::with_capacity(n);
    let mut seg = 0;
    for i in 0..n {
        while seg + 1 < corr.len() - 1 && ts[i] > corr[seg + 1].0 {
            seg += 1;
        }
        let (t0, c0) = corr[seg];
        let (t1, c1) = corr[(seg + 1).min(corr.len() - 1)];
        let tau = if t1 > t0 {
            ((ts[i] - t0) / (t1 - t0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let c = c0.slerp(c1, tau);
        report.max_correction_deg = report
            .max_correction_deg
            .max(c.angle_between(DQuat::IDENTITY).to_degrees());
        out.push((c * imu[i]).normalize());
    }
    Ok((out, report))
}
