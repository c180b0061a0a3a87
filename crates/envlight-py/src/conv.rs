//! `convolve`: paper §3.2 (Eq. 1–3) through envlight-convolve (CPU) or envlight-gpu, with the
//! options, the device choice and the maps.json report of `envlight convolve`. Units: the output
//! maps hold irradiance/π-normalised radiance in the input's units (Ed = Es = L for a constant L).

use crate::arrays::{array_from_map, map_from_array, parse_layout};
use crate::errors::{internal, lib_err, value};
use envlight_convolve::{kernel::Isa, ConvolveError, ConvolveOptions, Convolved, Method};
use envlight_core::{EnvMap, Lobe, MapShape};
use numpy::PyArray3;
use pyo3::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

/// The methods this build accepts, by name (the Python `method=` argument).
const METHODS: &[(&str, Method)] = &[
    ("exact", Method::Exact),
    ("reference", Method::Reference),
    ("fast", Method::Fast),
];

/// Method names envlight-convolve offers here, for the Python side's checks and messages.
#[pyfunction]
pub fn methods() -> Vec<&'static str> {
    METHODS.iter().map(|(n, _)| *n).collect()
}

fn parse_method(s: &str) -> PyResult<Method> {
    METHODS
        .iter()
        .find(|(n, _)| *n == s)
        .map(|(_, m)| *m)
        .ok_or_else(|| {
            value(&format!(
                "method '{s}' is not available in this build of envlight (choose from {:?})",
                methods()
            ))
        })
}

/// `tolerance=` (and the spot check) of the fast method, checked as `envlight convolve` does;
/// the other methods are exact and refuse one.
fn apply_tolerance(
    opts: &mut ConvolveOptions,
    tolerance: Option<f64>,
    spot_check: Option<usize>,
    seed: Option<u64>,
) -> PyResult<()> {
    if opts.method != Method::Fast {
        if let Some(t) = tolerance {
            return Err(value(&format!(
                "tolerance={t} applies to method='fast'; the other methods are exact and take none"
            )));
        }
        return Ok(());
    }
    let min = envlight_convolve::fast::MIN_TOLERANCE;
    let t = tolerance.unwrap_or(opts.tolerance);
    if !(min..=0.5).contains(&t) {
        return Err(value(&format!(
            "tolerance {t} is outside [{min}, 0.5] (below {min} the exact method it is checked against rounds at the same size)"
        )));
    }
    opts.tolerance = t;
    if let Some(n) = spot_check {
        opts.spot_check = n;
    }
    if let Some(s) = seed {
        opts.seed = s;
    }
    Ok(())
}

fn parse_isa(s: &str) -> PyResult<Option<Isa>> {
    match s {
        "auto" => Ok(None),
        "avx512" => Ok(Some(Isa::Avx512)),
        "avx2" => Ok(Some(Isa::Avx2)),
        "portable" => Ok(Some(Isa::Portable)),
        _ => Err(value(&format!(
            "isa '{s}' is not one of 'auto', 'avx512', 'avx2', 'portable'"
        ))),
    }
}

/// `supersample=`: an int in 1..=64, or "auto" (the CLI's rule: nodes at most a third of the
/// narrowest lobe's half-width apart).
fn parse_supersample(s: &Bound<'_, PyAny>, input: MapShape, shininess: &[f64]) -> PyResult<usize> {
    if let Ok(k) = s.extract::<i64>() {
        if !(1..=64).contains(&k) {
            return Err(value("supersample must be between 1 and 64"));
        }
        return Ok(k as usize);
    }
    match s.extract::<String>() {
        Ok(t) if t == "auto" => {
            let smax = shininess.iter().copied().fold(1.0, f64::max);
            let hw = Lobe::Phong { shininess: smax }.half_width();
            let valid = (0..input.height)
                .map(|j| (0..input.width).filter(|&i| input.is_valid(i, j)).count())
                .sum::<usize>();
            let spacing = (4.0 * std::f64::consts::PI / valid.max(1) as f64).sqrt();
            Ok(((3.0 * spacing / hw).ceil() as usize).clamp(1, 16))
        }
        _ => Err(value("supersample must be an int in 1…64 or 'auto'")),
    }
}

/// The device a run uses and why (mirrors `envlight convolve --backend`).
enum Device {
    Cpu,
    #[cfg(feature = "gpu")]
    Gpu(Box<envlight_gpu::GpuContext>),
}

fn open_device(backend: &str, method: Method, notes: &mut Vec<String>) -> PyResult<Device> {
    match backend {
        "cpu" => return Ok(Device::Cpu),
        "auto" | "gpu" => {}
        _ => {
            return Err(value(&format!(
                "backend '{backend}' is not one of 'auto', 'gpu', 'cpu'"
            )))
        }
    }
    if method != Method::Exact {
        if backend == "gpu" {
            return Err(value(
                "the GPU runs the exact method only; use backend='cpu' for this method",
            ));
        }
        return Ok(Device::Cpu);
    }
    #[cfg(feature = "gpu")]
    {
        let opts = envlight_gpu::GpuOptions {
            adapter: None,
            deny_cpu: backend == "auto",
        };
        match envlight_gpu::GpuContext::new(&opts) {
            Ok(ctx) => Ok(Device::Gpu(Box::new(ctx))),
            Err(e) if backend == "auto" => {
                notes.push(format!("{e}; convolved on the CPU"));
                Ok(Device::Cpu)
            }
            Err(e) => Err(lib_err(e)),
        }
    }
    #[cfg(not(feature = "gpu"))]
    {
        if backend == "gpu" {
            return Err(value(
                "this build of envlight has no GPU support (feature 'gpu')",
            ));
        }
        notes.push("built without GPU support; convolved on the CPU".into());
        Ok(Device::Cpu)
    }
}

type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

fn run_cpu(
    map: &EnvMap,
    opts: &ConvolveOptions,
    progress: Progress,
    cancel: &AtomicBool,
) -> Result<Convolved, String> {
    envlight_convolve::convolve(map, opts, progress, cancel).map_err(|e| match e {
        ConvolveError::Cancelled => "cancelled".to_string(),
        e => e.to_string(),
    })
}

/// Runs on the device; an auto-picked GPU that cannot do the job falls back to the CPU.
fn run(
    device: &Device,
    backend: &str,
    map: &EnvMap,
    opts: &ConvolveOptions,
    progress: Progress,
    cancel: &AtomicBool,
    notes: &mut Vec<String>,
) -> Result<(Convolved, Option<serde_json::Value>), String> {
    match device {
        Device::Cpu => {
            let _ = (backend, &notes);
            Ok((run_cpu(map, opts, progress, cancel)?, None))
        }
        #[cfg(feature = "gpu")]
        Device::Gpu(ctx) => {
            use envlight_gpu::GpuError;
            let gopts = envlight_gpu::GpuConvolveOptions::default();
            match envlight_gpu::convolve::convolve(ctx, map, opts, &gopts, progress, cancel) {
                Ok((c, r)) => Ok((c, serde_json::to_value(r).ok())),
                Err(GpuError::Cancelled) => Err("cancelled".into()),
                Err(e @ (GpuError::Unsupported(_) | GpuError::Device(_))) if backend == "auto" => {
                    notes.push(format!("{e}; convolved on the CPU instead"));
                    Ok((run_cpu(map, opts, progress, cancel)?, None))
                }
                Err(e) => Err(e.to_string()),
            }
        }
    }
}

/// The lobes' maps.json entries and the maps in the same order, one per distinct lobe (a shininess
/// listed twice gives one file), as `envlight convolve` writes them.
fn lobe_entries(out: Convolved) -> (Vec<serde_json::Value>, Vec<EnvMap>) {
    let mut entries: Vec<serde_json::Value> = Vec::new();
    let mut maps = Vec::new();
    let all =
        std::iter::once(out.maps.irradiance).chain(out.maps.specular.into_iter().map(|m| m.map));
    for (map, q) in all.zip(&out.report.quadrature) {
        let name = format!("{}.exr", q.lobe.file_stem());
        if entries.iter().any(|e| e["file"] == name.as_str()) {
            continue;
        }
        entries.push(serde_json::json!({
            "lobe": q.lobe, "file": name, "normalization": q.lobe.norm(),
            "quadrature_error": q.max_error, "half_width_deg": q.half_width_deg, "warning": q.warning,
        }));
        maps.push(map);
    }
    (entries, maps)
}

/// Convolves a float32 `(H, W, 3)` map. Returns `(maps, report_json)`: the irradiance map first,
/// then one specular map per distinct shininess (in the order given), and the maps.json fields
/// (without `input`, which the caller knows).
#[pyfunction]
#[pyo3(signature = (array, shininess, size=256, layout="angular", in_layout=None, method="exact",
                    tolerance=None, backend="auto", supersample=None, isa="auto", threads=None,
                    half=false, progress=None, spot_check=None, seed=None))]
#[allow(clippy::too_many_arguments)]
pub fn convolve<'py>(
    py: Python<'py>,
    array: &Bound<'py, PyAny>,
    shininess: Vec<f64>,
    size: usize,
    layout: &str,
    in_layout: Option<&str>,
    method: &str,
    tolerance: Option<f64>,
    backend: &str,
    supersample: Option<&Bound<'py, PyAny>>,
    isa: &str,
    threads: Option<usize>,
    half: bool,
    progress: Option<Py<PyAny>>,
    spot_check: Option<usize>,
    seed: Option<u64>,
) -> PyResult<(Vec<Bound<'py, PyArray3<f32>>>, String)> {
    if let Some(s) = shininess
        .iter()
        .find(|s| !s.is_finite() || **s < 0.0 || **s > 1e6)
    {
        return Err(value(&format!(
            "shininess {s} must be a finite number in [0, 1e6]"
        )));
    }
    if !(1..=8192).contains(&size) {
        return Err(value("size must be between 1 and 8192"));
    }
    if threads.is_some_and(|t| !(1..=1024).contains(&t)) {
        return Err(value("threads must be between 1 and 1024"));
    }
    let map = map_from_array(array, in_layout, "map")?;
    let shape = MapShape::with_size(parse_layout(layout)?, size);
    let ss = match supersample {
        None => 1,
        Some(s) => parse_supersample(s, map.shape(), &shininess)?,
    };
    let mut opts = ConvolveOptions::new(shape, shininess);
    opts.supersample = ss;
    opts.method = parse_method(method)?;
    opts.isa = parse_isa(isa)?;
    apply_tolerance(&mut opts, tolerance, spot_check, seed)?;
    opts.validate().map_err(lib_err)?;

    // The callback runs on worker threads: it takes the GIL itself, and its first exception stops
    // the work (through the cancel flag) and is raised here.
    let cancel = AtomicBool::new(false);
    let cb_err: Mutex<Option<PyErr>> = Mutex::new(None);
    let report_progress = |done: usize, total: usize| {
        let Some(cb) = &progress else { return };
        if cancel.load(Ordering::Relaxed) {
            return;
        }
        Python::attach(|py| {
            if let Err(e) = cb.call1(py, (done, total)) {
                cancel.store(true, Ordering::Relaxed);
                cb_err
                    .lock()
                    .expect("no panics while held")
                    .get_or_insert(e);
            }
        });
    };
    let mut notes = Vec::new();
    let backend_s = backend.to_string();
    let res = py.detach(|| -> PyResult<_> {
        let device = open_device(&backend_s, opts.method, &mut notes)?;
        let mut work = || {
            run(
                &device,
                &backend_s,
                &map,
                &opts,
                &report_progress,
                &cancel,
                &mut notes,
            )
        };
        let r = match threads {
            None => work(),
            Some(n) => rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(lib_err)?
                .install(work),
        };
        r.map_err(lib_err)
    });
    if let Some(e) = cb_err.lock().expect("no panics while held").take() {
        return Err(e);
    }
    let (out, gpu_report) = res?;
    let report = out.report.clone();
    let (entries, maps) = lobe_entries(out);
    let json = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "output": { "layout": shape.layout, "size": size, "width": shape.width, "height": shape.height,
                    "frame": "z-up", "precision": if half { "f16" } else { "f32" } },
        "lobes": entries,
        "supersample": ss,
        "method": report.method,
        "tolerance": report.fast.as_ref().map(|f| f.tolerance),
        "backend": if gpu_report.is_some() { "gpu" } else { "cpu" },
        "gpu": gpu_report,
        "report": report,
        "notes": notes,
    });
    let text = serde_json::to_string(&json).map_err(internal)?;
    Ok((
        maps.into_iter().map(|m| array_from_map(py, m)).collect(),
        text,
    ))
}
