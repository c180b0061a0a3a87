//! The orientations a capture used, per frame, as JSON (`envlight capture` writes it next to the
//! map as `STEM.orientations.json`): the corrected camera → world quaternion, the IMU's, and where
//! drift correction ran, each frame's provenance and confidence (see [`crate::drift`]). Frames are
//! in manifest order; quaternions as in the manifest (w, x, y, z; camera → world, world +z up).

use crate::manifest::{Manifest, Quat};
use crate::pipeline::CaptureOutput;
use serde::Serialize;

pub const FORMAT: &str = "envlight-orientations";

#[derive(Serialize)]
struct FrameOut<'a> {
    file: &'a str,
    timestamp: f64,
    orientation: Quat,
    imu_orientation: Quat,
    /// "imu" (no drift correction), else the drift report's source.
    source: String,
    /// 1-σ uncertainty relative to the anchor frame, degrees (null without drift correction).
    sigma_deg: Option<f64>,
    inliers: usize,
    keyframe: bool,
    correction_deg: f64,
}

#[derive(Serialize)]
struct Out<'a> {
    format: &'static str,
    version: u32,
    drift_corrected: bool,
    frames: Vec<FrameOut<'a>>,
    #[cfg(feature = "drift")]
    #[serde(skip_serializing_if = "Option::is_none")]
    drift: Option<&'a crate::drift::DriftReport>,
}

/// The JSON text for `out` (a capture of `manifest`).
pub fn to_json(manifest: &Manifest, out: &CaptureOutput) -> String {
    #[cfg(feature = "drift")]
    let report = out.drift.as_ref();
    let frames = manifest
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let imu = manifest.rotation(i);
            let q = out.rotations[i];
            #[allow(unused_mut)]
            let mut fo = FrameOut {
                file: &f.file,
                timestamp: f.timestamp,
                orientation: Quat::from_dquat(q),
                imu_orientation: Quat::from_dquat(imu),
                source: "imu".into(),
                sigma_deg: None,
                inliers: 0,
                keyframe: false,
                correction_deg: q.angle_between(imu).to_degrees(),
            };
            #[cfg(feature = "drift")]
            if let Some(e) = report.and_then(|r| r.frames.get(i)) {
                fo.source = e.source.clone();
                fo.sigma_deg = Some(e.sigma_deg);
                fo.inliers = e.inliers;
                fo.keyframe = e.keyframe;
            }
            fo
        })
        .collect();
    let o = Out {
        format: FORMAT,
        version: 1,
        #[cfg(feature = "drift")]
        drift_corrected: report.is_some(),
        #[cfg(not(feature = "drift"))]
        drift_corrected: false,
        frames,
        #[cfg(feature = "drift")]
        drift: report,
    };
    serde_json::to_string_pretty(&o).expect("serialisable")
}
