//! Unknown exposure (browsers do not report the exposure time in auto mode): each frame's relative
//! exposure is estimated from its overlap with what is already merged, as the median over
//! well-exposed overlapping pixels of `Y(f⁻¹(z)/V) / Y(E_merged)` (Y: luminance; a robust ratio that
//! ignores the pixels a moving exposure saturates or crushes). The first frame fixes the scale to
//! t = 1, so the absolute scale of the result is arbitrary. A second pass re-estimates every frame
//! against the complete first-pass map, which removes the sequential pass's accumulated drift.

use crate::merge::{Accumulator, FrameRef, Indexer, Projector};
use envlight_core::envmap::luminance;
use glam::{DQuat, Mat3, Vec3};
use serde::Serialize;

/// Levels regarded as well exposed for the ratio.
const LO: u8 = 20;
const HI: u8 = 235;
const MIN_SAMPLES: usize = 100;

/// Relative exposure of a frame against `acc`, with the number of pixels used.
pub fn estimate(acc: &Accumulator, proj: &Projector, rgb: &[u8], rot: DQuat) -> Option<(f64, usize)> {
    let cam = proj.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let m = Mat3::from_quat(rot.as_quat());
    let ix = Indexer::new(acc.shape());
    let mut ratios = Vec::new();
    for j in (1..h).step_by(3) {
        for i in (1..w).step_by(3) {
            let p = j * w + i;
            let (x, ok) = proj.linear(rgb, p, 1.0, LO, HI);
            if !ok {
                continue;
            }
            let (ray, _) = proj.ray(p);
            let k = ix.index(m * Vec3::from_array(ray));
            if acc.confidence_at(k) < 0.5 {
                continue;
            }
            let Some(e) = acc.value_at(k) else {
                continue;
            };
            let (ye, yx) = (luminance(e), luminance(x));
            if ye > 0.0 && yx > 0.0 {
                ratios.push((yx / ye) as f64);
            }
        }
    }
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
                let t = match estimate(reference, proj, rgb, rotations[i]) {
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
