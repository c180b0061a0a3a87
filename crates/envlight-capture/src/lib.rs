//! Capture (paper §3.1): from a phone's rotational scan to an HDR environment map.
//!
//! A person turns a phone around; every camera frame comes with the device orientation (IMU) and,
//! where the platform reports it, the exposure time. envlight
//!
//! 1. reads a capture folder ([`manifest`]: frames + JSON) or simulates one ([`simulate`]),
//! 2. linearises 8-bit values with an inverse response calibrated by Robertson et al.'s (2003)
//!    iterative method ([`response`]), from a static bracket or from the scan's own registered
//!    overlaps after drift correction ([`selfcal`]),
//! 3. corrects gyro drift by matching features between overlapping key frames (RANSAC over bearing
//!    vectors, then a rotation pose graph; [`drift`]),
//! 4. estimates relative exposures when the platform does not report them ([`exposure`]),
//! 5. merges the frames into a spherical map with Robertson's weighting
//!    `E = Σ w·t·f⁻¹(z) / Σ w·t²`, streaming frame by frame ([`merge`]),
//!
//! and [`eval`] compares a reconstruction with the ground truth.
//!
//! Units: radiance in the scene's units (the simulator's ground truth); exposure times in seconds;
//! angles in radians unless a name says `_deg`. The camera frame is OpenCV's: +x right, +y down,
//! +z along the optical axis; orientations map camera → world, world +z up (DESIGN.md).

#[cfg(feature = "drift")]
mod bundle;
pub mod camera;
#[cfg(feature = "drift")]
pub mod drift;
pub mod eval;
pub mod exposure;
#[cfg(feature = "io")]
pub mod folder;
pub mod manifest;
pub mod merge;
pub mod orientations;
pub mod pipeline;
pub mod response;
pub mod selfcal;
pub mod simulate;

pub use camera::Camera;
pub use manifest::{Manifest, ManifestFrame};
pub use merge::{Accumulator, MergeStats};
pub use response::Response;

/// Errors of the capture pipeline. Messages name the file, the frame and the field.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("{path}: {msg}")]
    Manifest { path: String, msg: String },
    #[error("{path}: {msg}")]
    Frame { path: String, msg: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Invalid(String),
    #[error("cancelled")]
    Cancelled,
}

pub type Result<T> = std::result::Result<T, CaptureError>;

/// Rotation of the axis-angle vector `v` (radians): the exponential map of SO(3).
pub(crate) fn exp_so3(v: glam::DVec3) -> glam::DQuat {
    let a = v.length();
    if a < 1e-15 {
        glam::DQuat::IDENTITY
    } else {
        glam::DQuat::from_axis_angle(v / a, a)
    }
}

/// Small deterministic helpers shared by the modules.
pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let hi = v[mid];
    if v.len() % 2 == 1 {
        return Some(hi);
    }
    let lo = v[..mid].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some(0.5 * (lo + hi))
}
