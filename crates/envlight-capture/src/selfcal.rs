//! Self-calibration of the inverse response from the scan itself (paper §3.1; issue 15 §1).
//!
//! With the adaptive bracket every direction of the room is seen by many frames at different
//! exposures. After drift correction the frames are registered, so the pixels of different frames
//! that map to one world direction are observations of one radiance at several exposures: exactly
//! the data of Robertson et al. (2003), with a map direction in the place of a bracket pixel
//! ([`crate::response::calibrate_observations`], the same weighted isotonic step, standard errors
//! and warnings). A static bracket becomes optional.
//!
//! Sampling: `directions` points of a Fibonacci sphere; each frame contributes, for each point it
//! sees, its pixel nearest to that direction with effective exposure t·gain·V (V: the manifest's
//! vignetting at that pixel). An observation is kept only where the frame is locally flat (the
//! (2r+1)² window around the pixel spans few levels in every channel), so that the residual
//! misregistration (≈ 0.1–0.5° after drift correction, one to several pixels) does not mix
//! radiances; saturated observations (any channel of any window pixel ≥ [`SATURATED`]) are left
//! out (a clipped value is only a lower bound); groups with fewer than two observations carry no
//! information.
//!
//! The observed level is the window's mean level (rounded), not the centre pixel's: Robertson's
//! level-indexed update is biased by noise in the levels (an errors-in-variables bias: f⁻¹(m)
//! becomes the mean exposure of the observations that noise put at level m, which is not the
//! exposure that merges without bias), and the fixed point moves several times further than one
//! step does. On Blender's dark studio (auto-exposure pinned at gain 8, 5 % noise at level 128)
//! the single pixel put the curve 4.1 % median off with the true orientations, the 5×5 mean
//! (1/25 of the noise variance) 0.36 %; without noise the pixel gives 0.09 %.
//!
//! Units: exposures in the manifest's seconds × gain; f⁻¹ normalised to f⁻¹(128) = 1.

use crate::camera::Camera;
use crate::manifest::Manifest;
use crate::response::{calibrate_observations, Calibration, Observations, SATURATED};
use crate::{CaptureError, Result};
use glam::{DQuat, DVec3};

#[derive(Clone, Debug)]
pub struct SelfCalOptions {
    /// Sample directions over the sphere (Fibonacci lattice).
    pub directions: usize,
    /// Half-size r of the flatness window ((2r+1)² pixels).
    pub radius: usize,
    /// A window is flat when max − min ≤ `spread_levels + spread_frac · z` in every channel
    /// (z: the centre's level; the level steps of a fixed radiance ratio grow with z).
    pub spread_levels: f64,
    pub spread_frac: f64,
    /// Most observations kept per direction (the standard errors cost O(n²) per group).
    pub max_per_direction: usize,
    /// Most observations overall (directions are thinned evenly beyond it).
    pub max_observations: usize,
    pub tol: f64,
    pub max_iter: u32,
    /// Observe the flat window's mean level instead of its centre pixel's (see the module docs;
    /// `false` only to measure the bias it removes).
    pub window_mean: bool,
}

impl Default for SelfCalOptions {
    fn default() -> SelfCalOptions {
        SelfCalOptions {
            directions: 40_000,
            radius: 2,
            spread_levels: 6.0,
            spread_frac: 0.04,
            max_per_direction: 48,
            max_observations: 400_000,
            tol: 1e-7,
            max_iter: 1000,
            window_mean: true,
        }
    }
}

/// What the scan gave the calibration.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SelfCalReport {
    /// Directions seen in at least two kept observations, and those observations.
    pub directions: usize,
    pub observations: usize,
    /// Observations rejected for local contrast (misregistration risk) and for saturation.
    pub rejected_texture: usize,
    pub rejected_saturated: usize,
    /// Fraction of the frames within 1 EV of the median exposure, and log₂ of the longest over
    /// the shortest exposure. Robertson ties levels together only through one direction seen at
    /// different exposures: a scan whose auto-exposure hardly moved (a dark room pins it at the
    /// camera's longest exposure) sees each radiance at about one level.
    pub frames_near_median_exposure: f64,
    pub exposure_stops: f64,
}

/// Warn when more than this fraction of a scan's frames lie within 1 EV of its median exposure.
pub const MAX_FRAMES_AT_ONE_EXPOSURE: f64 = 0.75;

impl SelfCalReport {
    /// A warning, with what to do, when the scan's exposures hardly vary (see the fields).
    pub fn exposure_warning(&self) -> Option<String> {
        (self.frames_near_median_exposure > MAX_FRAMES_AT_ONE_EXPOSURE).then(|| format!(
            "{:.0} % of the frames were taken within 1 EV of one exposure (all of them span {:.1} stops): auto-exposure hardly moved (a dark scene pins it at the camera's longest exposure), so most radiances are seen at about one level and only the sweep's frames tie the levels together; levels between the scene's dark and bright parts are extrapolated — calibrate a bracket of a scene with varied brightness (`envlight calibrate`) and pass it with --response",
            100.0 * self.frames_near_median_exposure,
            self.exposure_stops
        ))
    }
}

/// (fraction of the exposures within 1 EV of their median, log₂ longest / shortest).
fn exposure_spread(exposures: &[Option<f64>]) -> (f64, f64) {
    let mut l: Vec<f64> = exposures.iter().flatten().map(|t| t.log2()).collect();
    let Some(m) = crate::median(&mut l) else {
        return (0.0, 0.0);
    };
    let near = l.iter().filter(|x| (*x - m).abs() <= 1.0).count() as f64 / l.len() as f64;
    let (lo, hi) = l
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    (near, hi - lo)
}

/// One frame's kept observations (direction, t·V, rgb) and its counts rejected for texture and
/// for saturation.
type FrameSamples = (Vec<(u32, f64, [u8; 3])>, usize, usize);

/// Point `k` of an `n`-point Fibonacci lattice on the unit sphere (near-uniform, deterministic).
pub fn fibonacci_dir(k: usize, n: usize) -> DVec3 {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = golden * k as f64;
    DVec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// The grouped observations of a registered scan (see the module docs). `exposures[i]`: frame i's
/// effective exposure (`None`: frame left out); `rotations`: camera → world, drift-corrected.
#[allow(clippy::too_many_arguments)]
pub fn scan_observations(
    manifest: &Manifest,
    cam: &Camera,
    rotations: &[DQuat],
    exposures: &[Option<f64>],
    load: &(dyn Fn(usize) -> Result<Vec<u8>> + Sync),
    opts: &SelfCalOptions,
    cancel: &(dyn Fn() -> bool + Sync),
) -> Result<(Observations, SelfCalReport)> {
    let n = manifest.frames.len();
    if rotations.len() != n || exposures.len() != n {
        return Err(CaptureError::Invalid(format!(
            "self-calibration: {n} frames but {} rotations and {} exposures",
            rotations.len(),
            exposures.len()
        )));
    }
    if opts.directions == 0 || opts.directions > 10_000_000 {
        return Err(CaptureError::Invalid(format!(
            "self-calibration: directions must be in 1…10⁷, got {}",
            opts.directions
        )));
    }
    let (w, h) = (cam.width as usize, cam.height as usize);
    let r = opts.radius;
    if w <= 2 * r + 1 || h <= 2 * r + 1 {
        return Err(CaptureError::Invalid(format!(
            "self-calibration: frames of {w}×{h} are too small for a flatness window of radius {r}"
        )));
    }
    let nd = opts.directions;
    let dirs: Vec<DVec3> = (0..nd).map(|k| fibonacci_dir(k, nd)).collect();
    let cos_half = cam.half_angle().min(std::f64::consts::FRAC_PI_2).cos();
    let (_, vig) = cam.ray_table();
    // Per frame: (direction, t·V, rgb). One frame decoded at a time per worker.
    let one = |i: usize| -> Result<FrameSamples> {
        let Some(t) = exposures[i] else {
            return Ok((Vec::new(), 0, 0));
        };
        let rgb = load(i)?;
        let inv = rotations[i].inverse();
        let axis = rotations[i] * DVec3::Z;
        let (mut out, mut tex, mut sat) = (Vec::new(), 0, 0);
        for (k, d) in dirs.iter().enumerate() {
            if d.dot(axis) < cos_half {
                continue;
            }
            let Some((u, v)) = cam.project(inv * *d) else {
                continue;
            };
            let (pi, pj) = (u as usize, v as usize);
            if pi < r || pj < r || pi + r >= w || pj + r >= h {
                continue;
            }
            let p = pj * w + pi;
            let z = [rgb[3 * p], rgb[3 * p + 1], rgb[3 * p + 2]];
            if z.iter().any(|&v| v >= SATURATED) {
                sat += 1;
                continue;
            }
            let mut lo = z;
            let mut hi = z;
            let mut sum = [0u32; 3];
            for jj in pj - r..=pj + r {
                for ii in pi - r..=pi + r {
                    let q = 3 * (jj * w + ii);
                    for c in 0..3 {
                        lo[c] = lo[c].min(rgb[q + c]);
                        hi[c] = hi[c].max(rgb[q + c]);
                        sum[c] += rgb[q + c] as u32;
                    }
                }
            }
            let flat = (0..3).all(|c| {
                (hi[c] - lo[c]) as f64 <= opts.spread_levels + opts.spread_frac * z[c] as f64
            });
            if !flat {
                tex += 1;
                continue;
            }
            let z = if opts.window_mean {
                // A clipped neighbour would pull the mean down: a lower bound, like the centre.
                if hi.iter().any(|&v| v >= SATURATED) {
                    sat += 1;
                    continue;
                }
                let n = ((2 * r + 1) * (2 * r + 1)) as f64;
                std::array::from_fn(|c| (sum[c] as f64 / n).round() as u8)
            } else {
                z
            };
            out.push((k as u32, t * vig[p] as f64, z));
        }
        Ok((out, tex, sat))
    };
    let mut per_dir: Vec<Vec<(f64, [u8; 3])>> = vec![Vec::new(); nd];
    let (mut tex, mut sat) = (0usize, 0usize);
    let batch = 8;
    for start in (0..n).step_by(batch) {
        if cancel() {
            return Err(CaptureError::Cancelled);
        }
        let range = start..(start + batch).min(n);
        #[cfg(feature = "parallel")]
        let res: Vec<_> = {
            use rayon::prelude::*;
            range.into_par_iter().map(one).collect::<Result<Vec<_>>>()?
        };
        #[cfg(not(feature = "parallel"))]
        let res: Vec<_> = range.map(one).collect::<Result<Vec<_>>>()?;
        for (obs, t, s) in res {
            tex += t;
            sat += s;
            for (k, e, z) in obs {
                per_dir[k as usize].push((e, z));
            }
        }
    }
    // Thin evenly: keep every group with ≥ 2 observations, the longest first capped per group,
    // then every s-th group if the total is over the cap.
    let useful: Vec<usize> = (0..nd).filter(|&k| per_dir[k].len() >= 2).collect();
    let total: usize = useful
        .iter()
        .map(|&k| per_dir[k].len().min(opts.max_per_direction))
        .sum();
    let keep_every = total.div_ceil(opts.max_observations.max(1)).max(1);
    let mut obs = Observations::new();
    for (g, &k) in useful.iter().enumerate() {
        if g % keep_every != 0 {
            continue;
        }
        let v = &per_dir[k];
        // Spread the capped observations over the whole list (frames in scan order).
        let m = v.len().min(opts.max_per_direction);
        obs.push_group((0..m).map(|q| v[q * v.len() / m]));
    }
    let (near, stops) = exposure_spread(exposures);
    let report = SelfCalReport {
        directions: obs.groups(),
        observations: obs.len(),
        rejected_texture: tex,
        rejected_saturated: sat,
        frames_near_median_exposure: near,
        exposure_stops: stops,
    };
    Ok((obs, report))
}

/// Robertson calibration from the scan's registered overlaps. The exposures must be known (the
/// manifest's): with both the curve and the exposures free, f⁻¹ ↦ (f⁻¹)^γ, t ↦ t^γ fits the data
/// equally well (Grossberg & Nayar 2003), so a scan without exposure times needs a bracket.
#[allow(clippy::too_many_arguments)]
pub fn calibrate_from_scan(
    manifest: &Manifest,
    cam: &Camera,
    rotations: &[DQuat],
    load: &(dyn Fn(usize) -> Result<Vec<u8>> + Sync),
    opts: &SelfCalOptions,
    cancel: &(dyn Fn() -> bool + Sync),
) -> Result<(Calibration, SelfCalReport)> {
    if !manifest.has_exposures() {
        return Err(CaptureError::Invalid(
            "self-calibration from the scan needs each frame's exposure time (with the response and the exposures both unknown the curve is only defined up to a power); calibrate a bracket with `envlight calibrate` and pass it with --response".into(),
        ));
    }
    let exposures: Vec<Option<f64>> = manifest.frames.iter().map(|f| f.exposure()).collect();
    let (obs, report) =
        scan_observations(manifest, cam, rotations, &exposures, load, opts, cancel)?;
    if obs.groups() < 100 {
        return Err(CaptureError::Invalid(format!(
            "self-calibration: only {} directions were seen flat and unsaturated in two or more frames (of {} sampled; {} observations rejected for texture, {} saturated); the scan does not overlap enough, or calibrate a bracket with `envlight calibrate` and pass it with --response",
            obs.groups(),
            opts.directions,
            report.rejected_texture,
            report.rejected_saturated
        )));
    }
    let cal = calibrate_observations(&obs, opts.tol, opts.max_iter, "robertson2003-scan")?;
    Ok((cal, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Like Blender studio's scan (79 % of 130 frames within 1 EV, at the camera's longest
    /// exposure): 100 of 130 within 1 EV of the median 8 (4.5 is 0.83 EV below it).
    #[test]
    fn a_scan_at_one_exposure_warns() {
        let mut t: Vec<Option<f64>> = vec![Some(8.0); 80];
        t.extend(vec![Some(4.5); 20]);
        t.extend((0..30).map(|k| Some(2f64.powi(-(k % 6)))));
        let (near, stops) = exposure_spread(&t);
        assert!((near - 100.0 / 130.0).abs() < 1e-9, "{near}");
        assert!((stops - 8.0).abs() < 1e-9, "{stops}");
        let r = |near| SelfCalReport {
            directions: 0,
            observations: 0,
            rejected_texture: 0,
            rejected_saturated: 0,
            frames_near_median_exposure: near,
            exposure_stops: stops,
        };
        assert!(r(near).exposure_warning().is_some());
        // A scan whose exposures follow the room (venice: 0.43) does not warn.
        assert!(r(0.43).exposure_warning().is_none());
        assert_eq!(exposure_spread(&[None, None]), (0.0, 0.0));
    }

    #[test]
    fn fibonacci_lattice_is_near_uniform() {
        let n = 2000;
        let d: Vec<DVec3> = (0..n).map(|k| fibonacci_dir(k, n)).collect();
        assert!(d.iter().all(|v| (v.length() - 1.0).abs() < 1e-12));
        // Mean is ≈ 0, and each octant holds ≈ n/8.
        let m = d.iter().copied().sum::<DVec3>() / n as f64;
        assert!(m.length() < 1e-2, "{m}");
        for o in 0..8 {
            let c = d
                .iter()
                .filter(|v| {
                    (v.x > 0.0) == (o & 1 != 0)
                        && (v.y > 0.0) == (o & 2 != 0)
                        && (v.z > 0.0) == (o & 4 != 0)
                })
                .count();
            assert!(
                (c as f64 - n as f64 / 8.0).abs() < 0.05 * n as f64,
                "{o}: {c}"
            );
        }
    }
}
