//! The capture format: a folder holding frames (PNG/JPEG) and `capture.json`.
//!
//! ```json
//! { "format": "envlight-capture", "version": 1,
//!   "image_size": [640, 360],
//!   "intrinsics": { "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 180.0,
//!                   "k1": -0.05, "k2": 0.01, "vignetting": [-0.25, 0.02] },
//!   "response": "response.json",
//!   "frames": [ { "file": "frames/000000.jpg", "timestamp": 0.0,
//!                 "orientation": { "w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0 },
//!                 "exposure_s": 0.01, "gain": 1.0 } ] }
//! ```
//!
//! * `orientation`: unit quaternion, camera → world. Camera frame: +x right, +y down, +z along the
//!   optical axis (OpenCV). World: +z up (DESIGN.md).
//! * `intrinsics`: pinhole in pixels (pixel centres at integer + ½), Brown radial distortion
//!   `x_d = x·(1 + k1 r² + k2 r⁴)` on normalised coordinates, vignetting `V = 1 + v1 r² + v2 r⁴`
//!   (the fraction of light reaching the sensor; the merge divides by it).
//! * `response`: a response file (relative to the folder) written by `envlight calibrate`, or
//!   `"srgb"` / `"linear"` for built-in curves.
//! * `exposure_s` (seconds) and `gain` (linear, ISO/100): give both or neither for every frame. Without
//!   exposure times the merge estimates relative exposures and the absolute scale is arbitrary.

use crate::{CaptureError, Result};
use glam::DQuat;
use serde::{Deserialize, Serialize};

/// Largest accepted frame side and frame count: bounds every allocation sized by the manifest.
pub const MAX_SIDE: u32 = 8192;
pub const MAX_FRAMES: usize = 100_000;

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Quat {
    pub w: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Quat {
    pub fn from_dquat(q: DQuat) -> Quat {
        Quat {
            w: q.w,
            x: q.x,
            y: q.y,
            z: q.z,
        }
    }
    pub fn to_dquat(self) -> DQuat {
        DQuat::from_xyzw(self.x, self.y, self.z, self.w)
    }
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub k1: f64,
    #[serde(default)]
    pub k2: f64,
    #[serde(default)]
    pub vignetting: [f64; 2],
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ManifestFrame {
    pub file: String,
    pub timestamp: f64,
    pub orientation: Quat,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exposure_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
}

impl ManifestFrame {
    /// Effective exposure t·g in seconds, if known.
    pub fn exposure(&self) -> Option<f64> {
        self.exposure_s.map(|t| t * self.gain.unwrap_or(1.0))
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub image_size: [u32; 2],
    pub intrinsics: Intrinsics,
    pub response: String,
    pub frames: Vec<ManifestFrame>,
}

pub const FORMAT: &str = "envlight-capture";

impl Manifest {
    /// Parse and validate; `path` names the manifest in messages.
    pub fn parse(text: &str, path: &str) -> Result<Manifest> {
        let m: Manifest = serde_json::from_str(text).map_err(|e| CaptureError::Manifest {
            path: path.into(),
            msg: format!("not a valid capture manifest: {e}"),
        })?;
        m.validate(path)?;
        Ok(m)
    }

    /// Whether every frame carries an exposure time (validated: all or none).
    pub fn has_exposures(&self) -> bool {
        self.frames.iter().all(|f| f.exposure_s.is_some())
    }

    pub fn validate(&self, path: &str) -> Result<()> {
        let err = |msg: String| CaptureError::Manifest {
            path: path.into(),
            msg,
        };
        if self.format != FORMAT {
            return Err(err(format!(
                "field `format`: expected \"{FORMAT}\", got {:?}",
                self.format
            )));
        }
        if self.version != 1 {
            return Err(err(format!(
                "field `version`: only version 1 is supported, got {}",
                self.version
            )));
        }
        let [w, h] = self.image_size;
        if w < 32 || h < 32 || w > MAX_SIDE || h > MAX_SIDE {
            return Err(err(format!(
                "field `image_size`: {w}×{h} is outside 32…{MAX_SIDE} per side"
            )));
        }
        let k = &self.intrinsics;
        let finite = [
            k.fx,
            k.fy,
            k.cx,
            k.cy,
            k.k1,
            k.k2,
            k.vignetting[0],
            k.vignetting[1],
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite {
            return Err(err("field `intrinsics`: values must be finite".into()));
        }
        if k.fx <= 0.0 || k.fy <= 0.0 {
            return Err(err(format!(
                "field `intrinsics.fx/fy`: focal lengths must be > 0 pixels, got {} / {}",
                k.fx, k.fy
            )));
        }
        if k.cx < 0.0 || k.cx > w as f64 || k.cy < 0.0 || k.cy > h as f64 {
            return Err(err(format!(
                "field `intrinsics.cx/cy`: principal point ({}, {}) lies outside the {w}×{h} image",
                k.cx, k.cy
            )));
        }
        if self.response.trim().is_empty() {
            return Err(err(
                "field `response`: empty (use a file, \"srgb\" or \"linear\")".into(),
            ));
        }
        if self.frames.is_empty() {
            return Err(err("field `frames`: the capture has no frames".into()));
        }
        if self.frames.len() > MAX_FRAMES {
            return Err(err(format!(
                "field `frames`: {} frames exceed the limit of {MAX_FRAMES}",
                self.frames.len()
            )));
        }
        let with_t = self
            .frames
            .iter()
            .filter(|f| f.exposure_s.is_some())
            .count();
        if with_t != 0 && with_t != self.frames.len() {
            let first = self
                .frames
                .iter()
                .position(|f| f.exposure_s.is_none())
                .unwrap_or(0);
            return Err(err(format!(
                "frame {first} ({}): field `exposure_s` is missing, but {with_t} of {} frames have one; give it for every frame or for none",
                self.frames[first].file,
                self.frames.len()
            )));
        }
        let mut last_t = f64::NEG_INFINITY;
        for (i, f) in self.frames.iter().enumerate() {
            let ferr = |field: &str, what: String| {
                err(format!("frame {i} ({}): field `{field}`: {what}", f.file))
            };
            if f.file.is_empty() || f.file.contains("..") || f.file.starts_with('/') {
                return Err(ferr(
                    "file",
                    "must be a relative path inside the capture folder".into(),
                ));
            }
            if !f.timestamp.is_finite() || f.timestamp < last_t {
                return Err(ferr(
                    "timestamp",
                    format!(
                        "must be finite and non-decreasing, got {} after {}",
                        f.timestamp, last_t
                    ),
                ));
            }
            last_t = f.timestamp;
            let q = f.orientation;
            let n = (q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z).sqrt();
            if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
                return Err(ferr(
                    "orientation",
                    format!("must be a unit quaternion, |q| = {n}"),
                ));
            }
            if let Some(t) = f.exposure_s {
                if !t.is_finite() || t <= 0.0 || t > 60.0 {
                    return Err(ferr(
                        "exposure_s",
                        format!("must be in (0, 60] seconds, got {t}"),
                    ));
                }
            }
            if let Some(g) = f.gain {
                if !g.is_finite() || g <= 0.0 || g > 1e4 {
                    return Err(ferr("gain", format!("must be in (0, 10⁴], got {g}")));
                }
            }
        }
        Ok(())
    }

    /// Camera → world rotation of frame `i` (normalised).
    pub fn rotation(&self, i: usize) -> DQuat {
        self.frames[i].orientation.to_dquat().normalize()
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("manifest serialises")
    }
}

/// Decodes one frame's file bytes (PNG/JPEG) to 8-bit RGB and checks its size against
/// `image_size`. Decoder limits: `MAX_SIDE` per side and `max_alloc` bytes. The error is the
/// message only; callers name the file and the frame.
#[cfg(any(feature = "io", feature = "drift"))]
pub fn decode_frame(
    bytes: &[u8],
    image_size: [u32; 2],
    max_alloc: u64,
) -> std::result::Result<Vec<u8>, String> {
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| format!("cannot read: {e}"))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(max_alloc);
    reader.limits(limits);
    let img = reader.decode().map_err(|e| format!("cannot decode: {e}"))?;
    let [w, h] = image_size;
    if img.width() != w || img.height() != h {
        return Err(format!(
            "image is {}×{}, but field `image_size` says {w}×{h}",
            img.width(),
            img.height()
        ));
    }
    Ok(img.into_rgb8().into_raw())
}
