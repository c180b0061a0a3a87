//! `envlight._envlight`: the Python extension module behind the `envlight` package (PyO3 + numpy).
//!
//! A binding, not a second implementation: every function here converts numpy arrays into the
//! library's types, calls envlight-core / -convolve / -capture exactly as the CLI does (paper §3.1
//! capture, §3.2 convolution, Eq. 4 shading), and converts back. Maps are float32 `(H, W, 3)`
//! arrays of linear radiance in the input's units (W·sr⁻¹·m⁻² or whatever the file holds), +z up,
//! rows top to bottom; cube maps are envlight's vertical strip (H = 6·W, GL face order). Work runs
//! with the GIL released. The friendly layer (EnvMap, Maps, docstrings) is `python/envlight`.

mod arrays;
mod capture;

mod conv;
mod errors;
mod render;

use arrays::{array_from_map, dirs_from_array, map_from_array, parse_layout};
use envlight_core::io::{ExrPrecision, ReadOptions};
use envlight_core::{EnvMap, Frame, MapShape};
use numpy::PyArray3;
use pyo3::prelude::*;
use std::path::PathBuf;

/// The `input` part of the CLI's maps.json / `info --json` for a file that was read.
fn input_json(path: &std::path::Path, l: &envlight_core::io::Loaded) -> serde_json::Value {
    let s = l.map.shape();
    serde_json::json!({
        "path": path.display().to_string(), "format": l.format, "layout": s.layout,
        "layout_source": l.layout_source, "width": s.width, "height": s.height,
        "file_dims": l.file_dims, "compression": l.compression, "invalid_values": l.invalid,
        "warnings": l.warnings,
    })
}

/// Reads a map like `envlight convolve`/`info` do (NaN/Inf/negative values set to 0 and counted).
/// Returns `(array, layout, info_json)`.
#[pyfunction]
#[pyo3(signature = (path, in_layout=None))]
fn read_map<'py>(
    py: Python<'py>,
    path: PathBuf,
    in_layout: Option<&str>,
) -> PyResult<(Bound<'py, PyArray3<f32>>, String, String)> {
    let opts = ReadOptions {
        layout: in_layout.map(parse_layout).transpose()?,
        ..Default::default()
    };
    let loaded = py
        .detach(|| envlight_core::io::read_map(&path, &opts))
        .map_err(errors::core_err)?;
    let info = input_json(&path, &loaded).to_string();
    let layout = loaded.map.shape().layout.name().to_string();
    Ok((array_from_map(py, loaded.map), layout, info))
}

/// Writes a map atomically (.exr with the `envlight:layout` attribute, or .hdr).
#[pyfunction]
#[pyo3(signature = (path, array, layout=None, half=false, force=false))]
fn write_map(
    py: Python<'_>,
    path: PathBuf,
    array: &Bound<'_, PyAny>,
    layout: Option<&str>,
    half: bool,
    force: bool,
) -> PyResult<()> {
    let map = map_from_array(array, layout, "array")?;
    let precision = if half {
        ExrPrecision::F16
    } else {
        ExrPrecision::F32
    };
    py.detach(|| envlight_core::io::write_map(&path, &map, precision, force))
        .map_err(errors::core_err)
}

/// Resamples a map into another layout/size keeping its energy (`envlight convert`).
#[pyfunction]
#[pyo3(signature = (array, layout, size, in_layout=None, supersample=None, in_y_up=false,
                    in_yaw=0.0, out_y_up=false, out_yaw=0.0))]
#[allow(clippy::too_many_arguments)]
fn convert<'py>(
    py: Python<'py>,
    array: &Bound<'py, PyAny>,
    layout: &str,
    size: usize,
    in_layout: Option<&str>,
    supersample: Option<usize>,
    in_y_up: bool,
    in_yaw: f64,
    out_y_up: bool,
    out_yaw: f64,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    if !(1..=16384).contains(&size) {
        return Err(errors::value("size must be between 1 and 16384"));
    }
    if supersample.is_some_and(|k| !(1..=64).contains(&k)) {
        return Err(errors::value("supersample must be between 1 and 64"));
    }
    if !(in_yaw.is_finite() && out_yaw.is_finite()) {
        return Err(errors::value("in_yaw and out_yaw must be finite degrees"));
    }
    let map = map_from_array(array, in_layout, "array")?;
    let shape = MapShape::with_size(parse_layout(layout)?, size);
    let from = Frame {
        y_up: in_y_up,
        yaw_deg: in_yaw,
    };
    let to = Frame {
        y_up: out_y_up,
        yaw_deg: out_yaw,
    };
    let out = py.detach(|| map.resample(shape, supersample, from, to));
    Ok(array_from_map(py, out))
}

/// `envlight info`'s statistics (solid-angle weighted mean, range, brightest direction) as JSON.
#[pyfunction]
#[pyo3(signature = (array, layout=None))]
fn map_stats(py: Python<'_>, array: &Bound<'_, PyAny>, layout: Option<&str>) -> PyResult<String> {
    let map = map_from_array(array, layout, "array")?;
    let (st, energy) = py.detach(|| (map.stats(), map.energy()));
    let mut v = serde_json::to_value(st).map_err(errors::internal)?;
    v["energy"] = serde_json::json!(energy);
    Ok(v.to_string())
}

/// Bilinear lookup of a map in unit directions (`(..., 3)` float32/float64) → `(..., 3)` float32.
#[pyfunction]
#[pyo3(signature = (array, directions, layout=None))]
fn lookup<'py>(
    py: Python<'py>,
    array: &Bound<'py, PyAny>,
    directions: &Bound<'py, PyAny>,
    layout: Option<&str>,
) -> PyResult<Bound<'py, PyAny>> {
    let map = map_from_array(array, layout, "map")?;
    let (dirs, shape) = dirs_from_array(directions, "directions", true)?;
    let out: Vec<[f32; 3]> = py.detach(|| dirs.iter().map(|&d| map.sample(d)).collect());
    arrays::vectors_to_array(py, out, &shape)
}

/// Eq. 4: Lo = kd·ao·Ed(n) + ks·Es(ωr), ωr = v − 2(v·n)n with v the camera→surface direction.
#[pyfunction]
#[pyo3(signature = (irradiance, specular, normals, views, kd, ks, ao=None, layout=None,
                    specular_layout=None))]
#[allow(clippy::too_many_arguments)]
fn shade<'py>(
    py: Python<'py>,
    irradiance: &Bound<'py, PyAny>,
    specular: &Bound<'py, PyAny>,
    normals: &Bound<'py, PyAny>,
    views: &Bound<'py, PyAny>,
    kd: [f32; 3],
    ks: [f32; 3],
    ao: Option<&Bound<'py, PyAny>>,
    layout: Option<&str>,
    specular_layout: Option<&str>,
) -> PyResult<Bound<'py, PyAny>> {
    for (name, c) in [("kd", kd), ("ks", ks)] {
        if c.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(errors::value(&format!(
                "{name} must be three finite values ≥ 0, got {c:?}"
            )));
        }
    }
    let irr = map_from_array(irradiance, layout, "irradiance")?;
    let spec = map_from_array(specular, specular_layout.or(layout), "specular")?;
    let (n, shape) = dirs_from_array(normals, "normals", true)?;
    let (v, vshape) = dirs_from_array(views, "views", true)?;
    if shape != vshape {
        return Err(errors::value(&format!(
            "normals {shape:?} and views {vshape:?} must have the same shape"
        )));
    }
    let ao = match ao {
        None => vec![1.0f32; n.len()],
        Some(a) => arrays::scalars_from_array(a, "ao", &shape[..shape.len() - 1], n.len())?,
    };
    let maps = envlight_core::ReflectionMaps {
        irradiance: irr,
        specular: vec![envlight_core::LobeMap {
            // The lobe only labels the map here; shade() samples whatever map it is given.
            lobe: envlight_core::Lobe::Irradiance,
            map: spec,
        }],
    };
    let out: Vec<[f32; 3]> = py.detach(|| {
        n.iter()
            .zip(&v)
            .zip(&ao)
            .map(|((&n, &v), &a)| {
                let wr = (v - 2.0 * v.dot(n) * n).normalize();
                maps.shade(0, kd, ks, a, n, wr)
            })
            .collect()
    });
    arrays::vectors_to_array(py, out, &shape)
}

/// A constant map (handy for white-furnace checks).
#[pyfunction]
fn constant<'py>(
    py: Python<'py>,
    layout: &str,
    size: usize,
    value: [f32; 3],
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    if !(1..=16384).contains(&size) {
        return Err(errors::value("size must be between 1 and 16384"));
    }
    if value.iter().any(|x| !x.is_finite() || *x < 0.0) {
        return Err(errors::value("value must be three finite radiances ≥ 0"));
    }
    let shape = MapShape::with_size(parse_layout(layout)?, size);
    Ok(array_from_map(py, EnvMap::constant(shape, value)))
}

/// Unit direction of every pixel centre, `(H, W, 3)` float64 (zero where the layout has no pixel).
#[pyfunction]
fn pixel_directions<'py>(
    py: Python<'py>,
    layout: &str,
    width: usize,
    height: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let l = parse_layout(layout)?;
    let shape = MapShape::from_dims(l, width, height)
        .ok_or_else(|| errors::value(&format!("a {width}×{height} image cannot be a {l} map")))?;
    let mut out = Vec::with_capacity(3 * shape.pixel_count());
    for j in 0..height {
        for i in 0..width {
            let d = if shape.is_valid(i, j) {
                shape.pixel_dir(i, j)
            } else {
                glam::DVec3::ZERO
            };
            out.extend([d.x, d.y, d.z]);
        }
    }
    let a = numpy::ndarray::Array3::from_shape_vec((height, width, 3), out)
        .map_err(errors::internal)?;
    Ok(numpy::PyArray3::from_owned_array(py, a).into_any())
}

#[pymodule]
fn _envlight(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("EnvlightError", m.py().get_type::<errors::EnvlightError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(read_map, m)?)?;
    m.add_function(wrap_pyfunction!(write_map, m)?)?;
    m.add_function(wrap_pyfunction!(convert, m)?)?;
    m.add_function(wrap_pyfunction!(map_stats, m)?)?;
    m.add_function(wrap_pyfunction!(lookup, m)?)?;
    m.add_function(wrap_pyfunction!(shade, m)?)?;
    m.add_function(wrap_pyfunction!(constant, m)?)?;
    m.add_function(wrap_pyfunction!(pixel_directions, m)?)?;
    m.add_function(wrap_pyfunction!(conv::convolve, m)?)?;
    m.add_function(wrap_pyfunction!(conv::methods, m)?)?;
    capture::register(m)?;
    m.add_function(wrap_pyfunction!(render::render, m)?)?;
    m.add_function(wrap_pyfunction!(render::bake_ao, m)?)?;
    m.add_function(wrap_pyfunction!(render::scene_info, m)?)?;
    m.add_function(wrap_pyfunction!(render::tonemap, m)?)?;
    m.add_function(wrap_pyfunction!(render::write_png, m)?)?;
    m.add_function(wrap_pyfunction!(render::read_image, m)?)?;
    m.add_function(wrap_pyfunction!(render::write_exr, m)?)?;

    Ok(())
}
