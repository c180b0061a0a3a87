//! Unknown exposure (browsers do not report the exposure time in auto mode): each frame's relative
//! exposure is estimated from its overlap with what is already merged, as the median over
//! overlapping map-pixel footprints (no saturated pixel, not cut by the frame's border, mean level
//! ≥ 20, or ≥ 6 where a frame has fewer than 50 such footprints) of `Y(mean f⁻¹(z)/V) / Y(E_merged)` (Y: luminance; a robust ratio that
//! ignores the pixels a moving exposure saturates or crushes). The first frame fixes the scale to
//! t = 1, so the absolute scale of the result is arbitrary. A second pass re-estimates every frame
//! against the complete first-pass map, which removes the sequential pass's accumulated drift.

use crate::merge::{Accumulator, FrameRef, Indexer, Projector};
use envlight_core::envmap::luminance;
use glam::{DQuat, Mat3, Vec3};
use serde::Serialize;

const HI: u8 = 235;
const MIN_SAMPLES: usize = 8;
/// Smallest mean level of a footprint used for the ratio (a mean over ~10² pixels is precise well
/// below the level a single pixel needs; deep bracket frames show only their lights' cores).
const FOOTPRINT_LO: f32 = 6.0;
/// Mean level of a well-exposed footprint, and how many of them make the dim ones unnecessary.
const FOOTPRINT_GOOD: f32 = 20.0;
const ENOUGH_GOOD: usize = 50;

/// Relative exposure of a frame against `acc`, with the number of map pixels used. The frame is
/// compared footprint by footprint (the mean of its linearised pixels over each map pixel, like the
/// merge), so small bright lights do not bias the ratio; footprints that hold a badly exposed pixel
/// or touch the frame's border are skipped. `scratch` is a map-sized buffer reused across frames.
pub fn estimate(
    acc: &Accumulator,
    proj: &Projector,
    rgb: &[u8],
    rot: DQuat,
    scratch: &mut Vec<[f32; 5]>,
) -> Option<(f64, usize)> {
    let cam = proj.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let m = Mat3::from_quat(rot.as_quat());
    let ix = Indexer::new(acc.shape());
    // Per footprint: Σ f⁻¹(z)/V (rgb), count (−1: unusable), Σ z (green) for the mean level.
    scratch.resize(acc.shape().pixel_count(), [0.0; 5]);
    let mut touched = Vec::new();
    for j in 0..h {
        for i in 0..w {
            let p = j * w + i;
            let (x, ok) = proj.linear(rgb, p, 1.0, 0, HI);
            let (ray, _) = proj.ray(p);
            let k = ix.index(m * Vec3::from_array(ray));
            let s = &mut scratch[k];
            if s[3] == 0.0 {
                touched.push(k);
            }
            let border = i == 0 || j == 0 || i == w - 1 || j == h - 1;
            if !ok || border || s[3] < 0.0 {
                s[3] = -1.0;
                continue;
            }
            s[0] += x[0];
            s[1] += x[1];
            s[2] += x[2];
            s[3] += 1.0;
            s[4] += rgb[p * 3 + 1] as f32;
        }
    }
    let mut ratios = Vec::new();
    for &k in &touched {
        let s = std::mem::replace(&mut scratch[k], [0.0; 5]);
        // Footprints without saturation whose mean level is above the noise floor.
        let level = s[4] / s[3];
        if s[3] <= 0.0 || level < FOOTPRINT_LO || acc.confidence_at(k) < 0.5 {
            continue;
        }
        let Some(e) = acc.value_at(k) else {
            continue;
        };
        let (ye, yx) = (luminance(e), luminance([s[0], s[1], s[2]]) / s[3]);
        if ye > 0.0 && yx > 0.0 {
            ratios.push(((yx / ye) as f64, level));
        }
    }
    // Prefer well-exposed footprints; dim ones only where a frame has few (deep bracket frames
    // show little but their lights' cores).
    let strict: Vec<f64> = ratios
        .iter()
        .filter(|r| r.1 >= FOOTPRINT_GOOD)
        .map(|r| r.0)
        .collect();
    let mut ratios: Vec<f64> = if strict.len() >= ENOUGH_GOOD {
        strict
    } else {
        ratios.iter().map(|r| r.0).collect()
    };
    let n = ratios.len();
    if n < MIN_SAMPLES {
        return None;
    }
    crate::median(&mut ratios).map(|r| (r, n))
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct ExposureReport {
    pub passes: usize,
    /// Frames that had no usable overlap in the last pass (left out of the merge).
    pub skipped: usize,
    pub samples_median: f64,
    pub note: String,
}

/// Merge with estimated exposures. `frame(i)` yields frame i's 8-bit RGB. Returns the final
/// accumulator and the estimated exposures (`None` for skipped frames).
pub fn merge_unknown(
    proj: &Projector,
    new_acc: &dyn Fn() -> Accumulator,
    rotations: &[DQuat],
    frame: &(dyn Fn(usize) -> crate::Result<Vec<u8>> + Sync),
    passes: usize,
    cancel: &dyn Fn() -> bool,
    progress: &dyn Fn(usize, usize),
) -> crate::Result<(Accumulator, Vec<Option<f64>>, ExposureReport)> {
    let n = rotations.len();
    let passes = passes.max(1);
    let mut prev: Option<Accumulator> = None;
    let mut exposures = vec![None; n];
    let mut report = ExposureReport {
        passes,
        note: "exposure times were not given: radiance is relative to the first frame's exposure (absolute scale arbitrary)".into(),
        ..Default::default()
    };
    for pass in 0..passes {
        let mut acc = new_acc();
        let mut samples = Vec::new();
        let mut skipped = 0;
        let mut scratch = Vec::new();
        let batch = acc.workers();
        for start in (0..n).step_by(batch) {
            if cancel() {
                return Err(crate::CaptureError::Cancelled);
            }
            let end = (start + batch).min(n);
            let imgs = crate::pipeline::load_batch(frame, start..end)?;
            let mut refs = Vec::new();
            for (i, rgb) in (start..end).zip(&imgs) {
                let reference = prev.as_ref().unwrap_or(&acc);
                let first = pass == 0 && acc.frames() == 0 && refs.is_empty();
                let t = match estimate(reference, proj, rgb, rotations[i], &mut scratch) {
                    Some((t, s)) => {
                        samples.push(s as f64);
                        Some(t)
                    }
                    None if first => Some(1.0),
                    None => None,
                };
                exposures[i] = t;
                match t {
                    Some(t) => refs.push(FrameRef {
                        rgb,
                        rotation: rotations[i],
                        exposure: t,
                    }),
                    None => skipped += 1,
                }
            }
            acc.add_batch(proj, &refs);
            progress(pass * n + end, passes * n);
        }
        report.skipped = skipped;
        report.samples_median = crate::median(&mut samples).unwrap_or(0.0);
        prev = Some(acc);
    }
    Ok((prev.expect("at least one pass"), exposures, report))
}
