//! The web API's logic without wasm-bindgen types (tested natively).

use envlight_convolve::{convolve, ConvolveOptions, Convolved};
use envlight_core::io::{encode_exr, read_map_bytes, ExrPrecision, ReadOptions};
use envlight_core::{EnvMap, Frame, Layout, MapShape};
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// Largest map the web app accepts (pixels), so a corrupt or hostile file cannot exhaust memory.
pub const MAX_PIXELS: usize = 4096 * 4096;

/// Reads an EXR, .hdr, PNG or JPEG from bytes; `name` (a file name) is used in messages and for
/// the format. NaN/Inf/negative values are set to 0 and counted in the returned note.
pub fn read(bytes: &[u8], name: &str) -> Result<(EnvMap, String), String> {
    let mut opts = ReadOptions::default();
    opts.limits.max_pixels = MAX_PIXELS as u64;
    let l = read_map_bytes(bytes, Path::new(name), &opts).map_err(|e| e.to_string())?;
    let mut note = l.warnings.join("; ");
    if l.invalid.total() > 0 {
        if !note.is_empty() {
            note += "; ";
        }
        note += &format!("{name}: {}", l.invalid);
    }
    Ok((l.map, note))
}

/// A map from interleaved RGB data.
pub fn map_from(layout: &str, width: usize, height: usize, rgb: &[f32]) -> Result<EnvMap, String> {
    let layout = Layout::parse(layout).ok_or_else(|| format!("unknown layout {layout:?}"))?;
    let shape = MapShape::from_dims(layout, width, height)
        .ok_or_else(|| format!("{width}×{height} is not a valid {layout} map"))?;
    if rgb.len() != width * height * 3 {
        return Err(format!(
            "{} values for a {width}×{height} RGB map (needs {})",
            rgb.len(),
            width * height * 3
        ));
    }
    let mut map = EnvMap::from_data(shape, rgb.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        .ok_or("shape mismatch")?;
    map.sanitize();
    Ok(map)
}

/// `map` resampled to another layout and size (z-up both sides).
pub fn resample(map: &EnvMap, layout: &str, size: usize) -> Result<EnvMap, String> {
    let layout = Layout::parse(layout).ok_or_else(|| format!("unknown layout {layout:?}"))?;
    if !(1..=4096).contains(&size) {
        return Err(format!("size {size} is outside 1..=4096"));
    }
    let to = MapShape::with_size(layout, size);
    Ok(map.resample(to, None, Frame::default(), Frame::default()))
}

/// Interleaved RGB of a map.
pub fn rgb_of(map: &EnvMap) -> Vec<f32> {
    map.data().iter().flatten().copied().collect()
}

/// A lossless EXR of a map (f32, or f16), with the `envlight:layout` attribute.
pub fn exr(map: &EnvMap, half: bool) -> Result<Vec<u8>, String> {
    let p = if half {
        ExrPrecision::F16
    } else {
        ExrPrecision::F32
    };
    encode_exr(map, p).map_err(|e| e.to_string())
}

/// Options of a convolution from the page.
pub fn options(
    out_layout: &str,
    out_size: usize,
    shininess: &[f64],
) -> Result<ConvolveOptions, String> {
    let layout =
        Layout::parse(out_layout).ok_or_else(|| format!("unknown layout {out_layout:?}"))?;
    if !(1..=2048).contains(&out_size) {
        return Err(format!("output size {out_size} is outside 1..=2048"));
    }
    if shininess.len() > 8 {
        return Err("at most 8 shininess values".into());
    }
    let o = ConvolveOptions::new(MapShape::with_size(layout, out_size), shininess.to_vec());
    o.validate().map_err(|e| e.to_string())?;
    Ok(o)
}

/// The CPU convolution (one thread in the browser).
pub fn convolve_cpu(map: &EnvMap, opts: &ConvolveOptions) -> Result<Convolved, String> {
    convolve(map, opts, &|_, _| {}, &AtomicBool::new(false)).map_err(|e| e.to_string())
}

/// The CLI's `maps.json` for a convolution, with file names as `envlight convolve` writes them.
pub fn maps_json(c: &Convolved, backend: &str, gpu: Option<serde_json::Value>) -> String {
    let shape = c.maps.irradiance.shape();
    let lobes: Vec<serde_json::Value> = c
        .report
        .quadrature
        .iter()
        .map(|q| {
            serde_json::json!({
                "lobe": q.lobe, "file": format!("{}.exr", q.lobe.file_stem()), "normalization": q.lobe.norm(),
                "quadrature_error": q.max_error, "half_width_deg": q.half_width_deg, "warning": q.warning,
            })
        })
        .collect();
    serde_json::to_string_pretty(&serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "output": { "layout": shape.layout, "size": shape.size(), "width": shape.width, "height": shape.height,
                    "frame": "z-up", "precision": "f32" },
        "lobes": lobes,
        "supersample": 1,
        "method": c.report.method,
        "backend": backend,
        "gpu": gpu,
        "report": c.report,
    }))
    .unwrap_or_default()
}

/// A capture (paper §3.1) as the CLI reads it: the manifest and the inverse response.
pub struct Scan {
    /// The validated manifest.
    pub manifest: envlight_capture::Manifest,
    /// The inverse response the frames are linearised with.
    pub response: envlight_capture::Response,
}

/// Parses `capture.json`; `response_json` is the text of the manifest's response file (`None` for
/// the built-in "srgb" and "linear").
pub fn scan(manifest_json: &str, response_json: Option<&str>) -> Result<Scan, String> {
    use envlight_capture::{Manifest, Response};
    let manifest = Manifest::parse(manifest_json, "capture.json").map_err(|e| e.to_string())?;
    let response = match (manifest.response.as_str(), response_json) {
        ("srgb", _) => Response::srgb(),
        ("linear", _) => Response::linear(),
        (file, Some(text)) => Response::parse(text, file).map_err(|e| e.to_string())?,
        (file, None) => {
            return Err(format!(
                "capture.json: field `response` names {file}, which was not given"
            ))
        }
    };
    if !manifest.has_exposures() {
        return Err("capture.json: frames without exposure times are merged by the CLI (`envlight capture`, unknown-exposure mode) for now".into());
    }
    Ok(Scan { manifest, response })
}

/// Decodes frame `i` (PNG or JPEG bytes) to 8-bit RGB, checking its size against the manifest.
pub fn decode_frame(scan: &Scan, i: usize, bytes: &[u8]) -> Result<Vec<u8>, String> {
    let f = scan
        .manifest
        .frames
        .get(i)
        .ok_or_else(|| format!("no frame {i}"))?;
    let err = |m: String| format!("{} (frame {i}): {m}", f.file);
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| err(format!("cannot read: {e}")))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(8192);
    limits.max_image_height = Some(8192);
    limits.max_alloc = Some(1 << 29);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| err(format!("cannot decode: {e}")))?;
    let [w, h] = scan.manifest.image_size;
    if img.width() != w || img.height() != h {
        return Err(err(format!(
            "image is {}×{}, the manifest says {w}×{h}",
            img.width(),
            img.height()
        )));
    }
    Ok(img.into_rgb8().into_raw())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let m = map_from("angular", 8, 8, &vec![0.5; 8 * 8 * 3]).unwrap();
        let bytes = exr(&m, false).unwrap();
        let (back, note) = read(&bytes, "x.exr").unwrap();
        assert_eq!(back.data(), m.data());
        assert!(note.is_empty());
        assert!(read(&bytes[..bytes.len() / 2], "cut.exr")
            .unwrap_err()
            .contains("cut.exr"));
        assert!(map_from("angular", 8, 8, &[1.0; 5]).is_err());
        assert!(map_from("nope", 8, 8, &[1.0; 192]).is_err());
        assert!(options("angular", 0, &[]).is_err());
        assert!(options("angular", 16, &[f64::NAN]).is_err());
        let o = options("angular", 8, &[10.0]).unwrap();
        let c = convolve_cpu(&m, &o).unwrap();
        let j: serde_json::Value = serde_json::from_str(&maps_json(&c, "cpu", None)).unwrap();
        assert_eq!(j["lobes"][1]["file"], "specular_s10.exr");
    }
}
