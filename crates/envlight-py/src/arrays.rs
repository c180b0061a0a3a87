//! numpy ⇄ envlight conversions with the checks a researcher needs to see as exceptions: dtype
//! (TypeError), shape and layout (ValueError), non-finite or negative radiance (ValueError with the
//! counts; files are repaired and counted on read, arrays are the caller's and are refused).
//! Maps come out zero-copy (the Vec becomes the array's buffer); they go in with one copy because
//! `EnvMap` owns its pixels.

use crate::errors::{internal, type_err, value};
use envlight_core::{EnvMap, Layout, MapShape};
use glam::DVec3;
use numpy::ndarray::{Array3, ArrayD, IxDyn};
use numpy::{PyArray3, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// Parses a layout name as the CLI does.
pub fn parse_layout(s: &str) -> PyResult<Layout> {
    Layout::parse(s).ok_or_else(|| {
        value(&format!(
            "layout '{s}' is not one of 'angular', 'equirect', 'cube'"
        ))
    })
}

fn dtype_name(a: &Bound<'_, PyAny>) -> String {
    a.getattr("dtype")
        .and_then(|d| d.str())
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

fn untyped<'a, 'py>(
    a: &'a Bound<'py, PyAny>,
    what: &str,
    expect: &str,
) -> PyResult<&'a Bound<'py, PyUntypedArray>> {
    a.cast::<PyUntypedArray>().map_err(|_| {
        let t = a
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default();
        type_err(&format!("{what}: expected a numpy array {expect}, got {t}"))
    })
}

/// The layout a `w × h` array has: `layout` if given (checked), else from its proportions (2:1
/// equirect, 1:1 angular, 1:6 cube strip), as the CLI infers a file's.
pub fn layout_for(w: usize, h: usize, layout: Option<&str>, what: &str) -> PyResult<MapShape> {
    let l = match layout {
        Some(s) => parse_layout(s)?,
        None if w == 2 * h => Layout::Equirect,
        None if w == h => Layout::Angular,
        None if h == 6 * w => Layout::Cube,
        None => {
            return Err(value(&format!(
                "{what}: cannot tell the layout of a {h}×{w} (H×W) array (W = 2H is equirect, W = H angular, H = 6W a cube strip); pass the layout"
            )))
        }
    };
    MapShape::from_dims(l, w, h).ok_or_else(|| {
        value(&format!(
            "{what}: a {h}×{w} (H×W) array cannot be a {l} map (angular is N×N, equirect N×2N, cube 6N×N)"
        ))
    })
}

/// A float32 `(H, W, 3)` array → an `EnvMap` (copied), refusing NaN, Inf and negative values.
pub fn map_from_array(a: &Bound<'_, PyAny>, layout: Option<&str>, what: &str) -> PyResult<EnvMap> {
    const EXPECT: &str = "of float32, shape (H, W, 3)";
    let u = untyped(a, what, EXPECT)?;
    let arr = u.cast::<PyArrayDyn<f32>>().map_err(|_| {
        type_err(&format!(
            "{what}: expected a float32 array, got dtype {} (convert with arr.astype(numpy.float32))",
            dtype_name(a)
        ))
    })?;
    let shape = u.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 || shape[0] == 0 || shape[1] == 0 {
        return Err(value(&format!(
            "{what}: expected shape (H, W, 3) with RGB in the last axis, got {shape:?}"
        )));
    }
    let (h, w) = (shape[0], shape[1]);
    let ms = layout_for(w, h, layout, what)?;
    let ro = arr
        .try_readonly()
        .map_err(|e| value(&format!("{what}: {e}")))?;
    let view = ro.as_array();
    // Logical order, so any strides (slices, transposes) give the right pixels.
    let flat: Vec<f32> = view.iter().copied().collect();
    let mut bad = envlight_core::SanitizeStats::default();
    for &x in &flat {
        if x.is_nan() {
            bad.nan += 1;
        } else if x.is_infinite() {
            bad.inf += 1;
        } else if x < 0.0 {
            bad.negative += 1;
        }
    }
    if bad.total() > 0 {
        return Err(value(&format!(
            "{what}: {} NaN, {} Inf, {} negative channel values; radiance must be finite and ≥ 0 (e.g. numpy.nan_to_num(a, nan=0, posinf=0).clip(0))",
            bad.nan, bad.inf, bad.negative
        )));
    }
    let data: Vec<[f32; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    EnvMap::from_data(ms, data).ok_or_else(|| internal("pixel count does not match the shape"))
}

/// An `EnvMap` → a float32 `(H, W, 3)` array owning the map's buffer (no copy).
pub fn array_from_map(py: Python<'_>, map: EnvMap) -> Bound<'_, PyArray3<f32>> {
    let s = map.shape();
    let flat: Vec<f32> = map.into_data().into_flattened();
    let a = Array3::from_shape_vec((s.height, s.width, 3), flat)
        .expect("an EnvMap holds width × height RGB pixels");
    PyArray3::from_owned_array(py, a)
}

/// A `(..., 3)` float32/float64 array of directions → unit vectors (and the array's shape).
/// Zero-length, NaN or Inf vectors are refused, naming the first one.
pub fn dirs_from_array(
    a: &Bound<'_, PyAny>,
    what: &str,
    normalize: bool,
) -> PyResult<(Vec<DVec3>, Vec<usize>)> {
    let u = untyped(a, what, "of shape (..., 3)")?;
    let shape = u.shape().to_vec();
    if shape.is_empty() || shape[shape.len() - 1] != 3 {
        return Err(value(&format!(
            "{what}: expected shape (..., 3) with xyz in the last axis, got {shape:?}"
        )));
    }
    let flat: Vec<f64> = if let Ok(a64) = u.cast::<PyArrayDyn<f64>>() {
        let ro = a64
            .try_readonly()
            .map_err(|e| value(&format!("{what}: {e}")))?;
        ro.as_array().iter().copied().collect()
    } else if let Ok(a32) = u.cast::<PyArrayDyn<f32>>() {
        let ro = a32
            .try_readonly()
            .map_err(|e| value(&format!("{what}: {e}")))?;
        ro.as_array().iter().map(|&x| x as f64).collect()
    } else {
        return Err(type_err(&format!(
            "{what}: expected float32 or float64, got dtype {}",
            dtype_name(a)
        )));
    };
    let mut out = Vec::with_capacity(flat.len() / 3);
    for (k, c) in flat.chunks_exact(3).enumerate() {
        let d = DVec3::new(c[0], c[1], c[2]);
        let len = d.length();
        if !(len.is_finite() && len > 1e-12) {
            return Err(value(&format!(
                "{what}: vector {k} is {:?}, not a direction (zero length, NaN or Inf)",
                [c[0], c[1], c[2]]
            )));
        }
        out.push(if normalize { d / len } else { d });
    }
    Ok((out, shape))
}

/// A per-point scalar array (e.g. ambient occlusion in [0, 1]) matching `shape` (broadcast from a
/// Python float too).
pub fn scalars_from_array(
    a: &Bound<'_, PyAny>,
    what: &str,
    shape: &[usize],
    n: usize,
) -> PyResult<Vec<f32>> {
    let vals: Vec<f64> = if let Ok(x) = a.extract::<f64>() {
        vec![x; n]
    } else {
        let u = untyped(a, what, "or a float")?;
        if u.shape() != shape {
            return Err(value(&format!(
                "{what}: expected shape {shape:?} (one value per point), got {:?}",
                u.shape()
            )));
        }
        if let Ok(a64) = u.cast::<PyArrayDyn<f64>>() {
            a64.readonly().as_array().iter().copied().collect()
        } else if let Ok(a32) = u.cast::<PyArrayDyn<f32>>() {
            a32.readonly()
                .as_array()
                .iter()
                .map(|&x| x as f64)
                .collect()
        } else {
            return Err(type_err(&format!(
                "{what}: expected float32 or float64, got dtype {}",
                dtype_name(a)
            )));
        }
    };
    if let Some(x) = vals.iter().find(|x| !(0.0..=1.0).contains(*x)) {
        return Err(value(&format!("{what}: values must be in [0, 1], got {x}")));
    }
    Ok(vals.into_iter().map(|x| x as f32).collect())
}

/// `(…, 3)` float32 results in the directions' shape.
pub fn vectors_to_array<'py>(
    py: Python<'py>,
    v: Vec<[f32; 3]>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), v.into_flattened()).map_err(internal)?;
    Ok(numpy::PyArray::from_owned_array(py, a).into_any())
}
