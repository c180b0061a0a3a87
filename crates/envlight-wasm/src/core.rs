//! The web API's logic without wasm-bindgen types (tested natively).

use envlight_convolve::{convolve, ConvolveOptions, Convolved, Method};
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

/// Radiance .hdr (RGBE) bytes of `map` (what other tools read; EXR keeps more precision).
pub fn hdr(map: &EnvMap) -> Result<Vec<u8>, String> {
    envlight_core::io::encode_hdr(map)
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

/// `method` for the CPU: "exact" (the paper's sums) or "fast" (the same sums to the default
/// tolerance, 1e-4 of |exact| + 1 % of the map's mean, spot-checked against the exact method).
pub fn with_method(mut o: ConvolveOptions, method: &str) -> Result<ConvolveOptions, String> {
    o.method = match method {
        "exact" => Method::Exact,
        "fast" => Method::Fast,
        m => return Err(format!("unknown method {m:?} (exact or fast)")),
    };
    o.validate().map_err(|e| e.to_string())?;
    Ok(o)
}

/// The fast method's tolerance (the metric of [`with_method`]): `None` keeps the default (1e-4). A
/// looser one makes cheaper maps, e.g. the live maps of a scan, which are replaced seconds later;
/// the spot check still holds them to it. Outside [`MIN_TOLERANCE`, 0.5] is an error.
///
/// [`MIN_TOLERANCE`]: envlight_convolve::fast::MIN_TOLERANCE
pub fn with_tolerance(
    mut o: ConvolveOptions,
    tolerance: Option<f64>,
) -> Result<ConvolveOptions, String> {
    use envlight_convolve::fast::MIN_TOLERANCE;
    if let Some(t) = tolerance {
        if !(MIN_TOLERANCE..=0.5).contains(&t) {
            return Err(format!(
                "tolerance {t} is outside [{MIN_TOLERANCE}, 0.5] (the fast method's)"
            ));
        }
        o.tolerance = t;
    }
    Ok(o)
}

/// The CPU convolution (one thread in the browser); `progress(done, total)` as output tiles finish.
pub fn convolve_cpu(
    map: &EnvMap,
    opts: &ConvolveOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Convolved, String> {
    convolve(map, opts, progress, &AtomicBool::new(false)).map_err(|e| e.to_string())
}

/// SHA-256 of `bytes` as lower-case hex: the digest `sha256sum FILE` prints, so a user can check
/// which environment file a set of maps came from.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// `maps.json` with the environment the maps were convolved from: its file name and the SHA-256
/// of its bytes (for a scan: of its f32 EXR export), so maps are never mistaken for another room's.
pub fn tag_maps_json(json: &str, file: &str, sha256: &str) -> Result<String, String> {
    if sha256.len() != 64 || !sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!(
            "{sha256:?} is not a SHA-256 digest (64 hex digits)"
        ));
    }
    let mut j: serde_json::Value =
        serde_json::from_str(json).map_err(|e| format!("maps.json is not valid JSON ({e})"))?;
    let o = j.as_object_mut().ok_or("maps.json is not a JSON object")?;
    o.insert(
        "environment".into(),
        serde_json::json!({ "file": file, "sha256": sha256.to_ascii_lowercase() }),
    );
    serde_json::to_string_pretty(&j).map_err(|e| e.to_string())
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

/// Reinhard 2002 (paper §3.5, `envlight_core::tonemap`) measured on `map`'s pixels where `mask`
/// (a coverage map: G = observations) is covered, all pixels without one: the scale a / L̄w and
/// L_white (the brightest scaled luminance), for the page's shaders.
pub fn reinhard_params(map: &EnvMap, key: f32, mask: Option<&EnvMap>) -> (f32, f32) {
    use envlight_core::tonemap::log_average_luminance;
    let px = stats_pixels(map, mask);
    let scale = key / log_average_luminance(&px).max(1e-9);
    let white = px
        .iter()
        .map(|p| envlight_core::envmap::luminance(*p) * scale)
        .fold(0.0f32, f32::max)
        .max(1e-6);
    (scale, white)
}

fn stats_pixels(map: &EnvMap, mask: Option<&EnvMap>) -> Vec<[f32; 3]> {
    match mask {
        Some(m) if m.data().len() == map.data().len() => map
            .data()
            .iter()
            .zip(m.data())
            .filter(|(_, c)| c[1] > 0.0)
            .map(|(p, _)| *p)
            .collect(),
        _ => map.data().to_vec(),
    }
}

/// `map` tone mapped (Reinhard 2002 with `key`, statistics as in [`reinhard_params`]) and sRGB
/// encoded, as RGBA8 for a canvas; pixels outside the layout's domain or uncovered by `mask` are
/// transparent black.
pub fn tone_mapped(map: &EnvMap, key: f32, mask: Option<&EnvMap>) -> Vec<u8> {
    use envlight_core::tonemap::{srgb_encode, Reinhard};
    let stats = stats_pixels(map, mask);
    let out = Reinhard { key, white: None }.apply(map.data(), &stats);
    let shape = map.shape();
    let mut rgba = Vec::with_capacity(out.len() * 4);
    for (k, p) in out.iter().enumerate() {
        let (x, y) = (k % shape.width, k / shape.width);
        let inside = shape.is_valid(x, y);
        let covered = mask.is_none_or(|m| m.data().get(k).is_some_and(|c| c[1] > 0.0));
        if inside && covered {
            rgba.extend(p.map(|c| (srgb_encode(c) * 255.0).round() as u8));
            rgba.push(255);
        } else {
            rgba.extend([0, 0, 0, 0]);
        }
    }
    rgba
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
    Ok(Scan { manifest, response })
}

/// The inverse response named by `response`: "srgb", "linear", or the text of a response file.
fn response_of(response: &str) -> Result<(String, envlight_capture::Response), String> {
    use envlight_capture::Response;
    match response {
        "srgb" => Ok(("srgb".into(), Response::srgb())),
        "linear" => Ok(("linear".into(), Response::linear())),
        text => Ok((
            "response.json".into(),
            Response::parse(text, "response.json").map_err(|e| e.to_string())?,
        )),
    }
}

/// Robertson calibration of the inverse response (paper §3.1) from a static bracket: 8-bit RGB
/// images of one view (same size, `pixels` each) and their effective exposures, with the CLI's
/// settings (`envlight calibrate`: 20 000 samples, tolerance 1e-7, at most 1000 iterations).
/// Returns the response file's JSON (what `capture.json`'s `response` names) and a summary.
pub fn calibrate_response(
    images: &[Vec<u8>],
    exposures: &[f64],
    pixels: usize,
) -> Result<(String, String), String> {
    use envlight_capture::response::{calibrate, BracketImage};
    if images.len() != exposures.len() {
        return Err(format!(
            "{} images but {} exposures",
            images.len(),
            exposures.len()
        ));
    }
    let bracket: Vec<BracketImage> = images
        .iter()
        .zip(exposures)
        .map(|(rgb, &exposure)| BracketImage { rgb, exposure })
        .collect();
    let cal = calibrate(&bracket, pixels, 20000, 1e-7, 1000).map_err(|e| e.to_string())?;
    let summary = format!(
        "Robertson calibration: {} exposures, {} samples, {} iterations ({})",
        bracket.len(),
        cal.samples,
        cal.response.iterations,
        if cal.response.converged {
            "converged"
        } else {
            "NOT converged"
        }
    );
    Ok((cal.response.to_json(), summary))
}

/// A scan being captured live (the phone's scan mode): camera size, intrinsics (the manifest's
/// JSON object) and response, no frames yet. Checked by the manifest's own rules.
pub fn live_scan(
    width: u32,
    height: u32,
    intrinsics_json: &str,
    response: &str,
) -> Result<Scan, String> {
    use envlight_capture::manifest::{Intrinsics, Quat, FORMAT};
    use envlight_capture::{Manifest, ManifestFrame};
    let intrinsics: Intrinsics =
        serde_json::from_str(intrinsics_json).map_err(|e| format!("intrinsics: {e}"))?;
    let (name, response) = response_of(response)?;
    let mut manifest = Manifest {
        format: FORMAT.into(),
        version: 1,
        image_size: [width, height],
        intrinsics,
        response: name,
        // One placeholder frame: validation requires a frame; the live frames come later.
        frames: vec![ManifestFrame {
            file: "frames/000000.png".into(),
            timestamp: 0.0,
            orientation: Quat {
                w: 1.0,
                x: 0.0,
                y: 0.0,
                z: 0.0,
            },
            exposure_s: None,
            gain: None,
        }],
    };
    manifest.validate("live scan").map_err(|e| e.to_string())?;
    manifest.frames.clear();
    Ok(Scan { manifest, response })
}

/// The CLI's whole capture pipeline (`envlight capture`: drift correction if `drift`, exposures
/// estimated when the manifest has none, holes filled if `fill`) on frames given as file bytes in
/// manifest order. Single-threaded here: the page runs it in a worker.
pub fn capture_full(
    scan: &Scan,
    frames: &[Vec<u8>],
    size: usize,
    drift: bool,
    fill: bool,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<(EnvMap, EnvMap, serde_json::Value), String> {
    use envlight_capture::pipeline::{capture, CaptureOptions};
    if !(8..=2048).contains(&size) {
        return Err(format!("map size {size} is outside 8..=2048"));
    }
    let n = scan.manifest.frames.len();
    if frames.len() != n {
        return Err(format!(
            "capture.json lists {n} frames, {} were given",
            frames.len()
        ));
    }
    let mut opts = CaptureOptions::new(envlight_core::MapShape::angular(size));
    opts.drift = drift;
    opts.fill_holes = fill;
    opts.workers = 1;
    let load = |i: usize| {
        decode_frame(scan, i, &frames[i]).map_err(envlight_capture::CaptureError::Invalid)
    };
    let out = capture(
        &scan.manifest,
        &scan.response,
        &load,
        &opts,
        &|| false,
        progress,
    )
    .map_err(|e| e.to_string())?;
    let stats = serde_json::json!({
        "merge": out.stats,
        "exposures": out.exposures,
        "exposure": out.exposure,
        "drift": out.drift,
        "timings": { "drift_s": out.timings.drift_s, "merge_s": out.timings.merge_s },
    });
    Ok((out.map, out.coverage, stats))
}

/// Ambient occlusion for the AR view (paper §3.4): a virtual mesh standing on a real floor proxy
/// (the plane z = `floor_z`, 2·`floor_half` wide, centred under the mesh), baked with
/// envlight-render's baker. Returns per-vertex A of the mesh (vertex order kept) and the floor's
/// `lightmap`² shadow ratio A/A_real (row 0 at v = 0; u along +x, v along −y), which darkens the
/// camera image: a contact shadow. Positions are envlight world coordinates (+z up), metres.
pub fn bake_ao(
    positions: &[f32],
    indices: &[u32],
    floor_z: f32,
    floor_half: f32,
    samples: usize,
    lightmap: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Vec<f32>, Vec<f32>, f64), String> {
    use envlight_render::ao::{bake, AoData, AoSettings};
    use envlight_render::{Instance, Material, Mesh, World};
    if !positions.len().is_multiple_of(3) || !indices.len().is_multiple_of(3) {
        return Err("AO: positions and indices must be triples".into());
    }
    if !(floor_half > 0.0 && floor_half.is_finite() && floor_z.is_finite()) {
        return Err(format!(
            "AO: floor half-size {floor_half} / height {floor_z} must be finite (and > 0)"
        ));
    }
    let pos: Vec<glam::Vec3> = positions
        .chunks_exact(3)
        .map(|p| glam::Vec3::new(p[0], p[1], p[2]))
        .collect();
    let nv = pos.len();
    let tris: Vec<[u64; 3]> = indices
        .chunks_exact(3)
        .map(|t| [t[0] as u64, t[1] as u64, t[2] as u64])
        .collect();
    let (mesh, _) = Mesh::new(pos, None, None, tris).map_err(|e| format!("AO: {e}"))?;
    let (lo, hi) = mesh.bounds();
    let centre = (lo + hi) * 0.5;
    let floor = Mesh::plane(2.0 * floor_half, 2.0 * floor_half, 1).transformed(
        &glam::Affine3A::from_translation(glam::Vec3::new(centre.x, centre.y, floor_z)),
    );
    let inst = |name: &str, mesh: Mesh, real: bool| Instance {
        name: name.into(),
        mesh,
        material: Material::default(),
        real,
        lobe: 0,
    };
    let world = World::new(vec![inst("model", mesh, false), inst("floor", floor, true)]);
    let settings = AoSettings {
        samples,
        max_distance: Some((hi - lo).length().max(1e-3)),
        lightmap_size: lightmap,
        seed: 1,
    };
    let b = bake(&world, &settings, progress, &AtomicBool::new(false))
        .map_err(|e| format!("AO: {e}"))?;
    let vertex = match &b.data[0] {
        AoData::Vertex(v) if v.len() == nv => v.clone(),
        _ => return Err("AO: the mesh's vertex AO has the wrong size".into()),
    };
    let n = lightmap;
    let mut shadow = vec![1.0f32; n * n];
    for (k, s) in shadow.iter_mut().enumerate() {
        let uv = glam::Vec2::new(
            ((k % n) as f32 + 0.5) / n as f32,
            ((k / n) as f32 + 0.5) / n as f32,
        );
        *s = b.shadow(1, Some(uv));
    }
    Ok((vertex, shadow, b.seconds))
}

/// Decodes frame `i` (PNG or JPEG bytes) to 8-bit RGB, checking its size against the manifest.
pub fn decode_frame(scan: &Scan, i: usize, bytes: &[u8]) -> Result<Vec<u8>, String> {
    let f = scan
        .manifest
        .frames
        .get(i)
        .ok_or_else(|| format!("no frame {i}"))?;
    // Half the CLI's decoder allocation limit: a browser tab has less memory.
    envlight_capture::manifest::decode_frame(bytes, scan.manifest.image_size, 1 << 29)
        .map_err(|m| format!("{} (frame {i}): {m}", f.file))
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
        let (h, _) = read(&hdr(&m).unwrap(), "x.hdr").unwrap();
        assert!(
            h.data()
                .iter()
                .all(|p| p.iter().all(|&c| (c - 0.5).abs() < 0.5 / 128.0)),
            "RGBE keeps 8 mantissa bits"
        );
        assert!(read(&bytes[..bytes.len() / 2], "cut.exr")
            .unwrap_err()
            .contains("cut.exr"));
        assert!(map_from("angular", 8, 8, &[1.0; 5]).is_err());
        assert!(map_from("nope", 8, 8, &[1.0; 192]).is_err());
        assert!(options("angular", 0, &[]).is_err());
        assert!(options("angular", 16, &[f64::NAN]).is_err());
        let o = options("angular", 8, &[10.0]).unwrap();
        let c = convolve_cpu(&m, &o, &|_, _| {}).unwrap();
        let j: serde_json::Value = serde_json::from_str(&maps_json(&c, "cpu", None)).unwrap();
        assert_eq!(j["lobes"][1]["file"], "specular_s10.exr");
    }

    #[test]
    fn fast_method_matches_exact() {
        // A sun on a dim sky: the fast method's error, in its own metric, within its tolerance.
        let mut rgb = vec![0.2f32; 16 * 16 * 3];
        rgb[3 * (5 * 16 + 9)..3 * (5 * 16 + 9) + 3].copy_from_slice(&[500.0, 450.0, 400.0]);
        let m = map_from("angular", 16, 16, &rgb).unwrap();
        let o = options("angular", 8, &[1.0, 60.0]).unwrap();
        let exact =
            convolve_cpu(&m, &with_method(o.clone(), "exact").unwrap(), &|_, _| {}).unwrap();
        let fast = convolve_cpu(&m, &with_method(o.clone(), "fast").unwrap(), &|_, _| {}).unwrap();
        let pairs = std::iter::once((&exact.maps.irradiance, &fast.maps.irradiance)).chain(
            exact
                .maps
                .specular
                .iter()
                .map(|l| &l.map)
                .zip(fast.maps.specular.iter().map(|l| &l.map)),
        );
        for (e, f) in pairs {
            let mean = e
                .data()
                .iter()
                .flatten()
                .map(|v| v.abs() as f64)
                .sum::<f64>()
                / (3 * e.data().len()) as f64;
            for (a, b) in e.data().iter().flatten().zip(f.data().iter().flatten()) {
                let err = (*a as f64 - *b as f64).abs() / ((*a as f64).abs() + 0.01 * mean);
                assert!(err <= 1e-4 + 1e-6, "fast {b} vs exact {a}: {err:e}");
            }
        }
        assert!(with_method(o, "nope").unwrap_err().contains("nope"));
    }

    /// A looser tolerance is kept (report, spot check) and still met against the exact sums; one
    /// outside the fast method's range is refused before any work.
    #[test]
    fn tolerance_is_passed_and_checked() {
        let mut rgb = vec![0.2f32; 16 * 16 * 3];
        rgb[3 * (5 * 16 + 9)..3 * (5 * 16 + 9) + 3].copy_from_slice(&[500.0, 450.0, 400.0]);
        let m = map_from("angular", 16, 16, &rgb).unwrap();
        let o = with_method(options("angular", 8, &[20.0]).unwrap(), "fast").unwrap();
        assert_eq!(with_tolerance(o.clone(), None).unwrap().tolerance, 1e-4);
        let loose = with_tolerance(o.clone(), Some(1e-2)).unwrap();
        let fast = convolve_cpu(&m, &loose, &|_, _| {}).unwrap();
        let j: serde_json::Value = serde_json::from_str(&maps_json(&fast, "cpu", None)).unwrap();
        assert_eq!(j["report"]["fast"]["tolerance"], 1e-2);
        let spot = j["report"]["fast"]["spot_check"]["max_error_all"]
            .as_f64()
            .unwrap();
        assert!(spot <= 1e-2, "spot check {spot:e}");
        let exact =
            convolve_cpu(&m, &with_method(o.clone(), "exact").unwrap(), &|_, _| {}).unwrap();
        let (e, f) = (&exact.maps.specular[0].map, &fast.maps.specular[0].map);
        let mean = e
            .data()
            .iter()
            .flatten()
            .map(|v| v.abs() as f64)
            .sum::<f64>()
            / (3 * e.data().len()) as f64;
        for (a, b) in e.data().iter().flatten().zip(f.data().iter().flatten()) {
            let err = (*a as f64 - *b as f64).abs() / ((*a as f64).abs() + 0.01 * mean);
            assert!(err <= 1e-2, "fast {b} vs exact {a}: {err:e}");
        }
        for bad in [1e-6, 0.6, f64::NAN] {
            assert!(with_tolerance(o.clone(), Some(bad))
                .unwrap_err()
                .contains("tolerance"));
        }
    }

    #[test]
    fn maps_json_names_its_environment() {
        // FIPS 180-2's test vector: SHA-256("abc").
        let abc = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";
        assert_eq!(sha256_hex(b"abc"), abc);
        assert_ne!(sha256_hex(b"abd"), abc);
        let m = map_from("angular", 8, 8, &[0.5; 192]).unwrap();
        let c = convolve_cpu(&m, &options("angular", 8, &[10.0]).unwrap(), &|_, _| {}).unwrap();
        let tagged = tag_maps_json(&maps_json(&c, "cpu", None), "room.exr", abc).unwrap();
        let j: serde_json::Value = serde_json::from_str(&tagged).unwrap();
        assert_eq!(j["environment"]["file"], "room.exr");
        assert_eq!(j["environment"]["sha256"], abc);
        assert_eq!(
            j["lobes"][1]["file"], "specular_s10.exr",
            "the rest is kept"
        );
        assert!(tag_maps_json("{}", "x", "abc")
            .unwrap_err()
            .contains("SHA-256"));
        assert!(tag_maps_json("[1]", "x", abc).is_err());
        assert!(tag_maps_json("{", "x", abc).unwrap_err().contains("JSON"));
    }

    fn png(w: u32, h: u32, v: u8) -> Vec<u8> {
        let img = image::RgbImage::from_pixel(w, h, image::Rgb([v, v, v]));
        let mut out = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
            .unwrap();
        out
    }

    const INTRINSICS: &str = r#"{"fx": 40.0, "fy": 40.0, "cx": 32.0, "cy": 24.0}"#;

    #[test]
    fn live_scan_checks_its_header() {
        let s = live_scan(64, 48, INTRINSICS, "srgb").unwrap();
        assert!(s.manifest.frames.is_empty());
        assert_eq!(s.manifest.response, "srgb");
        assert!(live_scan(
            64,
            48,
            r#"{"fx": -1, "fy": 40, "cx": 32, "cy": 24}"#,
            "srgb"
        )
        .is_err());
        assert!(live_scan(0, 48, INTRINSICS, "srgb").is_err());
        assert!(live_scan(64, 48, "{", "srgb").is_err_and(|e| e.contains("intrinsics")));
        assert!(live_scan(64, 48, INTRINSICS, "not json").is_err());
    }

    /// Two uniform grey frames (sRGB 200) merge to the sRGB curve's closed form (envlight's curves
    /// are normalised to 1 at code 128), with given exposures and with estimated ones (relative to
    /// the first frame's, here the same).
    #[test]
    fn capture_full_gives_the_closed_form_on_uniform_frames() {
        let decode = |z: f64| ((z / 255.0 + 0.055) / 1.055f64).powf(2.4);
        let want = decode(200.0) / decode(128.0);
        for exposures in [true, false] {
            let e = if exposures {
                r#", "exposure_s": 1.0, "gain": 1.0"#
            } else {
                ""
            };
            let manifest = format!(
                r#"{{"format": "envlight-capture", "version": 1, "image_size": [64, 48],
                    "intrinsics": {INTRINSICS}, "response": "srgb", "frames": [
                    {{"file": "a.png", "timestamp": 0, "orientation": {{"w": 1, "x": 0, "y": 0, "z": 0}}{e}}},
                    {{"file": "b.png", "timestamp": 1, "orientation": {{"w": 0.9238795, "x": 0, "y": 0.3826834, "z": 0}}{e}}}]}}"#
            );
            let sc = scan(&manifest, None).unwrap();
            let frames = vec![png(64, 48, 200), png(64, 48, 200)];
            let (map, cov, stats) =
                capture_full(&sc, &frames, 32, false, false, &|_, _, _| {}).unwrap();
            let mut covered = 0;
            for (k, c) in cov.data().iter().enumerate() {
                if c[1] > 0.0 {
                    covered += 1;
                    for v in map.data()[k] {
                        assert!(((v as f64) - want).abs() <= 1e-3 * want, "{v} vs {want}");
                    }
                }
            }
            assert!(covered > 20, "{covered} covered pixels");
            assert_eq!(stats["merge"]["frames"], 2);
            assert!(
                capture_full(&sc, &frames[..1], 32, false, false, &|_, _, _| {})
                    .unwrap_err()
                    .contains("2 frames")
            );
            let bad = vec![png(64, 48, 200), png(10, 10, 0)];
            assert!(capture_full(&sc, &bad, 32, false, false, &|_, _, _| {})
                .unwrap_err()
                .contains("b.png"));
        }
    }

    /// A square of half-size a at height h over the floor's centre: the floor point below it loses
    /// the square's form factor F = (4/π)·X/√(1+X²)·atan(X/√(1+X²)), X = a/h (a differential area
    /// to a parallel rectangle, four corner pieces). 4096 directions: σ ≤ √(¼/4096) ≈ 0.008;
    /// the tolerance is 4σ. The square's upward face sees nothing: A = 1 there.
    #[test]
    fn ao_contact_shadow_matches_the_form_factor() {
        let (a, h) = (0.5f32, 0.5f32);
        let positions = [-a, -a, h, a, -a, h, a, a, h, -a, a, h];
        let indices = [0, 1, 2, 0, 2, 3];
        let n = 33;
        let (vertex, shadow, _) =
            bake_ao(&positions, &indices, 0.0, 1.0, 4096, n, &|_, _| {}).unwrap();
        let x = (a / h) as f64;
        let r = (1.0 + x * x).sqrt();
        let f = 4.0 / std::f64::consts::PI * x / r * (x / r).atan();
        let centre = shadow[(n / 2) * n + n / 2] as f64;
        assert!(
            (centre - (1.0 - f)).abs() <= 0.032,
            "shadow {centre}, closed form {}",
            1.0 - f
        );
        assert!(vertex.iter().all(|&v| v > 0.99), "{vertex:?}");
        // The floor's corner is far from the square: almost unshadowed.
        assert!(shadow[0] > 0.9, "{}", shadow[0]);
        assert!(bake_ao(&positions, &[0, 1, 9], 0.0, 1.0, 16, 8, &|_, _| {}).is_err());
        assert!(bake_ao(&positions, &indices, 0.0, f32::NAN, 16, 8, &|_, _| {}).is_err());
    }

    /// The page's tone mapping is the core's: the scale is key / L̄w, the white point the brightest
    /// pixel (so a uniform map maps to 1), outside-the-disc and uncovered texels are transparent.
    #[test]
    fn tone_mapping_is_the_cores() {
        let m = map_from("angular", 8, 8, &vec![2.0; 8 * 8 * 3]).unwrap();
        let (scale, white) = reinhard_params(&m, 0.18, None);
        assert!((scale * 2.0 - 0.18).abs() < 1e-6 && (white - 0.18).abs() < 1e-6);
        let mut cov = vec![0.0; 8 * 8 * 3];
        cov[(3 * 8 + 3) * 3 + 1] = 1.0;
        let mask = map_from("angular", 8, 8, &cov).unwrap();
        let px = tone_mapped(&m, 0.18, Some(&mask));
        assert_eq!(px.len(), 8 * 8 * 4);
        // White point = the brightest pixel: a uniform map maps to 1 → 255.
        assert_eq!(
            &px[(3 * 8 + 3) * 4..(3 * 8 + 3) * 4 + 4],
            &[255, 255, 255, 255]
        );
        assert_eq!(
            px[(3 * 8 + 4) * 4 + 3],
            0,
            "uncovered texels are transparent"
        );
        assert_eq!(px[3], 0, "the corner is outside the angular disc");
    }
}
