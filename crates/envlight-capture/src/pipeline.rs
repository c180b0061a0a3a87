//! The whole §3.1 pipeline over a manifest: orientations (raw or drift-corrected), the inverse
//! response (given, or calibrated from the scan's registered overlaps), exposures (given or
//! estimated), streaming Robertson merge.

use crate::camera::Camera;
use crate::exposure::{merge_unknown, ExposureReport};
use crate::manifest::Manifest;
use crate::merge::{Accumulator, FrameRef, MergeStats, Projector};
use crate::response::Response;
use crate::{CaptureError, Result};
use envlight_core::{EnvMap, MapShape};
use glam::DQuat;
use serde::Serialize;

#[derive(Clone, Debug)]
pub struct CaptureOptions {
    pub shape: MapShape,
    /// Correct gyro drift by feature matching (needs the `drift` feature).
    pub drift: bool,
    #[cfg(feature = "drift")]
    pub drift_options: crate::drift::DriftOptions,
    pub fill_holes: bool,
    /// Treat the capture as if it had no exposure times (estimate them).
    pub ignore_exposures: bool,
    pub exposure_passes: usize,
    pub workers: usize,
    /// Calibrate the inverse response from the scan's registered overlaps after drift correction
    /// ([`crate::selfcal`]) and merge with it; the response passed to [`capture`] then only
    /// linearises the frames for drift correction's feature matching and is checked against the
    /// scan's curve. `None`: merge with the given response.
    pub self_calibrate: Option<crate::selfcal::SelfCalOptions>,
}

impl CaptureOptions {
    pub fn new(shape: MapShape) -> CaptureOptions {
        CaptureOptions {
            shape,
            drift: cfg!(feature = "drift"),
            #[cfg(feature = "drift")]
            drift_options: Default::default(),
            fill_holes: false,
            ignore_exposures: false,
            exposure_passes: 2,
            workers: default_workers(),
            self_calibrate: None,
        }
    }
}

/// Partial accumulators of the merge, also the frames per batch of the exposure estimate. Fixed,
/// not the thread count: f32 sums split over W planes round differently for each W, so a W taken
/// from the machine made `capture` differ between 1 and 2 threads (issue 16). Rayon maps the W
/// workers onto however many threads there are; memory is about 80 bytes per map pixel each.
pub const MERGE_WORKERS: usize = 4;

/// The worker count [`CaptureOptions::new`] uses: [`MERGE_WORKERS`], with or without threads (so
/// a build without the `parallel` feature gives the same bits too).
pub fn default_workers() -> usize {
    MERGE_WORKERS
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    pub drift_s: f64,
    /// Self-calibration from the scan (0 when not run).
    pub calibrate_s: f64,
    pub merge_s: f64,
}

/// What self-calibration from the scan found.
pub struct SelfCalibrated {
    pub calibration: crate::response::Calibration,
    pub report: crate::selfcal::SelfCalReport,
    /// Median and largest relative difference of the response given to [`capture`] from the
    /// scan's, levels 32…224 (a check of a bracket's curve; large for a stand-in such as sRGB).
    pub given_vs_scan: (f64, f64),
}

pub struct CaptureOutput {
    pub map: EnvMap,
    pub coverage: EnvMap,
    pub stats: MergeStats,
    pub rotations: Vec<DQuat>,
    /// Effective exposures used (given or estimated; `None`: frame left out).
    pub exposures: Vec<Option<f64>>,
    #[cfg(feature = "drift")]
    pub drift: Option<crate::drift::DriftReport>,
    pub exposure: Option<ExposureReport>,
    /// Present when the response was calibrated from the scan.
    pub self_calibration: Option<SelfCalibrated>,
    pub timings: Timings,
}

fn now() -> envlight_core::clock::Stopwatch {
    envlight_core::clock::Stopwatch::start()
}

/// Run the pipeline. `load(i)` decodes frame i to 8-bit RGB of the manifest's size.
pub fn capture(
    manifest: &Manifest,
    response: &Response,
    load: &(dyn Fn(usize) -> Result<Vec<u8>> + Sync),
    opts: &CaptureOptions,
    cancel: &(dyn Fn() -> bool + Sync),
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<CaptureOutput> {
    let [w, h] = manifest.image_size;
    let cam = Camera::new(w, h, manifest.intrinsics);
    let n = manifest.frames.len();
    let t0 = now();
    #[cfg(feature = "drift")]
    let (rotations, drift) = if opts.drift {
        let (r, rep) =
            crate::drift::correct(manifest, &cam, response, load, &opts.drift_options, cancel)?;
        (r, Some(rep))
    } else {
        ((0..n).map(|i| manifest.rotation(i)).collect(), None)
    };
    #[cfg(not(feature = "drift"))]
    let rotations: Vec<DQuat> = {
        if opts.drift {
            return Err(CaptureError::Invalid(
                "drift correction needs the `drift` feature".into(),
            ));
        }
        (0..n).map(|i| manifest.rotation(i)).collect()
    };
    let drift_s = t0.seconds();
    let tc = now();
    let self_calibration = match &opts.self_calibrate {
        Some(so) => {
            let (calibration, report) =
                crate::selfcal::calibrate_from_scan(manifest, &cam, &rotations, load, so, cancel)?;
            let given_vs_scan = response.error_vs(&calibration.response, 32, 224);
            Some(SelfCalibrated {
                calibration,
                report,
                given_vs_scan,
            })
        }
        None => None,
    };
    let calibrate_s = if self_calibration.is_some() {
        tc.seconds()
    } else {
        0.0
    };
    let response = self_calibration
        .as_ref()
        .map_or(response, |s| &s.calibration.response);
    let t1 = now();
    let proj = Projector::new(cam, response);
    let known = manifest.has_exposures() && !opts.ignore_exposures;
    let (acc, exposures, exposure) = if known {
        let mut acc = Accumulator::new(opts.shape, opts.workers);
        let mut used = Vec::with_capacity(n);
        let batch = opts.workers.max(1);
        for start in (0..n).step_by(batch) {
            if cancel() {
                return Err(CaptureError::Cancelled);
            }
            let end = (start + batch).min(n);
            let imgs = load_batch(load, start..end)?;
            let refs: Vec<FrameRef> = (start..end)
                .zip(&imgs)
                .map(|(i, rgb)| {
                    let t = manifest.frames[i].exposure().expect("validated");
                    used.push(Some(t));
                    FrameRef {
                        rgb,
                        rotation: rotations[i],
                        exposure: t,
                    }
                })
                .collect();
            acc.add_batch(&proj, &refs);
            progress("merge", end, n);
        }
        (acc, used, None)
    } else {
        let (acc, e, rep) = merge_unknown(
            &proj,
            &|| Accumulator::new(opts.shape, opts.workers),
            &rotations,
            &|i| load(i),
            opts.exposure_passes,
            &|| cancel(),
            &|a, b| progress("merge (estimating exposures)", a, b),
        )?;
        (acc, e, Some(rep))
    };
    let (map, coverage, stats) = acc.finish(opts.fill_holes);
    Ok(CaptureOutput {
        map,
        coverage,
        stats,
        rotations,
        exposures,
        #[cfg(feature = "drift")]
        drift,
        exposure,
        self_calibration,
        timings: Timings {
            drift_s,
            calibrate_s,
            merge_s: t1.seconds(),
        },
    })
}

/// Decode frames `range` (in parallel where available), in order.
pub fn load_batch(
    load: &(dyn Fn(usize) -> Result<Vec<u8>> + Sync),
    range: std::ops::Range<usize>,
) -> Result<Vec<Vec<u8>>> {
    #[cfg(feature = "parallel")]
    {
        use rayon::prelude::*;
        range.into_par_iter().map(load).collect()
    }
    #[cfg(not(feature = "parallel"))]
    range.map(load).collect()
}
