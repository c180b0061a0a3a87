//! Capture (paper §3.1) as `envlight simulate-scan`, `calibrate` and `capture` run it: a phone's
//! rotational scan simulated from an HDR map, Robertson's response calibration from a static
//! bracket, and the merge of a capture folder into an HDR map (with drift correction). Radiance
//! out is in the exposure units of the capture (relative, f⁻¹(128) = 1 per unit exposure).

use crate::arrays::{array_from_map, map_from_array, parse_layout};
use crate::errors::{lib_err, value};
use envlight_capture::folder::{write_scan, CaptureFolder, FrameFormat};
use envlight_capture::pipeline::CaptureOptions;
use envlight_capture::response::BracketImage;
use envlight_capture::simulate::SimConfig;
use envlight_core::MapShape;
use numpy::PyArray3;
use pyo3::prelude::*;
use std::path::PathBuf;

/// Simulates a scan of `array` and writes the capture folder's files into `dir` (an existing,
/// empty folder: the Python side makes it appear atomically). Returns a summary as JSON.
#[pyfunction]
#[pyo3(signature = (array, dir, layout=None, width=640, height=480, hfov=65.0, duration=52.0,
                    fps=8.0, drift_deg=6.0, sweep=true, seed=1, frames="jpeg", quality=95))]
#[allow(clippy::too_many_arguments)]
fn simulate_scan(
    py: Python<'_>,
    array: &Bound<'_, PyAny>,
    dir: PathBuf,
    layout: Option<&str>,
    width: u32,
    height: u32,
    hfov: f64,
    duration: f64,
    fps: f64,
    drift_deg: f64,
    sweep: bool,
    seed: u64,
    frames: &str,
    quality: u8,
) -> PyResult<String> {
    // The CLI's ranges (SimArgs::config).
    if !(32..=4096).contains(&width) || !(32..=4096).contains(&height) {
        return Err(value("width/height must be in 32…4096"));
    }
    if !(hfov > 10.0 && hfov < 150.0) {
        return Err(value("hfov must be in (10, 150) degrees"));
    }
    if !(duration > 1.0 && duration <= 600.0 && fps > 0.1 && fps <= 60.0) {
        return Err(value("duration must be in (1, 600] s and fps in (0.1, 60]"));
    }
    if !(0.0..=45.0).contains(&drift_deg) {
        return Err(value("drift_deg must be in 0…45"));
    }
    let fmt = match frames {
        "png" => FrameFormat::Png,
        "jpeg" | "jpg" => FrameFormat::Jpeg(quality.clamp(50, 100)),
        other => {
            return Err(value(&format!(
                "frames: expected 'jpeg' or 'png', got {other:?}"
            )))
        }
    };
    let mut cfg = SimConfig {
        width,
        height,
        hfov_deg: hfov,
        duration_s: duration,
        fps,
        drift_deg,
        seed,
        ..SimConfig::default()
    };
    if !sweep {
        cfg.sweep_ev.clear();
    }
    let gt = map_from_array(array, layout, "map")?;
    let summary = py.detach(|| -> Result<serde_json::Value, String> {
        let scan = envlight_capture::simulate::simulate(&gt, &cfg, &|_, _| {});
        write_scan(&scan, &dir, fmt, &|| false, &|_, _| {}).map_err(|e| e.to_string())?;
        let drift = scan.truth.imu_error_deg.iter().copied().fold(0.0, f64::max);
        Ok(serde_json::json!({
            "frames": scan.frames.len(), "bracket_frames": scan.bracket_frames.len(),
            "width": width, "height": height, "duration_s": duration, "imu_error_max_deg": drift,
        }))
    });
    Ok(summary.map_err(lib_err)?.to_string())
}

/// Robertson (2003) calibration from a static bracket folder (capture.json with every frame's
/// exposure). Returns `(response_json, summary_json)`; the response JSON is what
/// `envlight calibrate --out` writes.
#[pyfunction]
#[pyo3(signature = (bracket, samples=20000))]
fn calibrate(py: Python<'_>, bracket: PathBuf, samples: usize) -> PyResult<(String, String)> {
    if !(1..=10_000_000).contains(&samples) {
        return Err(value("samples must be in 1…10 000 000"));
    }
    let res = py.detach(|| -> Result<(String, serde_json::Value), String> {
        let folder = CaptureFolder::open(&bracket).map_err(|e| e.to_string())?;
        let m = &folder.manifest;
        if !m.has_exposures() {
            return Err(format!(
                "{}: calibration needs every frame's `exposure_s`",
                bracket.join("capture.json").display()
            ));
        }
        let imgs: Vec<Vec<u8>> = (0..m.frames.len())
            .map(|i| folder.load_frame(i))
            .collect::<Result<_, _>>()
            .map_err(|e| e.to_string())?;
        let mut images = Vec::with_capacity(imgs.len());
        for (rgb, f) in imgs.iter().zip(&m.frames) {
            let exposure = f.exposure().ok_or("a frame without exposure")?;
            images.push(BracketImage { rgb, exposure });
        }
        let px = (m.image_size[0] * m.image_size[1]) as usize;
        let cal = envlight_capture::response::calibrate(&images, px, samples, 1e-7, 1000)
            .map_err(|e| e.to_string())?;
        let summary = serde_json::json!({
            "exposures": images.len(), "samples": cal.samples,
            "iterations": cal.response.iterations, "converged": cal.response.converged,
            "objective": cal.objective, "last_change": cal.last_change,
        });
        Ok((cal.response.to_json(), summary))
    });
    let (resp, summary) = res.map_err(lib_err)?;
    Ok((resp, summary.to_string()))
}

/// Merges a capture folder into an HDR map: `(map, coverage, stats_json)` (coverage R: Σ weights,
/// G: observations, B: 1 where only a lower bound).
#[pyfunction]
#[pyo3(signature = (folder, layout="angular", size=256, drift=true, fill=false,
                    ignore_exposures=false))]
#[allow(clippy::type_complexity)]
fn capture<'py>(
    py: Python<'py>,
    folder: PathBuf,
    layout: &str,
    size: usize,
    drift: bool,
    fill: bool,
    ignore_exposures: bool,
) -> PyResult<(Bound<'py, PyArray3<f32>>, Bound<'py, PyArray3<f32>>, String)> {
    if !(8..=4096).contains(&size) {
        return Err(value("size must be in 8…4096"));
    }
    let shape = MapShape::with_size(parse_layout(layout)?, size);
    let res = py.detach(|| -> Result<_, String> {
        let f = CaptureFolder::open(&folder).map_err(|e| e.to_string())?;
        let mut opts = CaptureOptions::new(shape);
        opts.drift = drift;
        opts.fill_holes = fill;
        opts.ignore_exposures = ignore_exposures;
        let out = envlight_capture::pipeline::capture(
            &f.manifest,
            &f.response,
            &|i| f.load_frame(i),
            &opts,
            &|| false,
            &|_, _, _| {},
        )
        .map_err(|e| e.to_string())?;
        let stats = serde_json::json!({
            "merge": out.stats, "timings": out.timings, "frames": f.manifest.frames.len(),
            "exposures": out.exposures,
        });
        Ok((out.map, out.coverage, stats))
    });
    let (map, cov, stats) = res.map_err(lib_err)?;
    Ok((
        array_from_map(py, map),
        array_from_map(py, cov),
        stats.to_string(),
    ))
}

/// Adds the capture functions to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate_scan, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(capture, m)?)?;
    Ok(())
}
