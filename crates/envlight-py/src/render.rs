//! `render` and `bake_ao`: paper §3.3–3.5 and the Fig. 4 comparisons through envlight-render, as
//! `envlight render` / `envlight bake-ao` call it (crates/envlight-cli/src/render.rs): the same
//! scene loading (SceneFile → World, environment map read with ReadOptions, maps convolved with
//! `ConvolveOptions::new(cube(size), shininess)` or read from a convolve folder), the same AO
//! settings, render settings, MIP levels (128) and path-tracer settings, so the arrays are the
//! CLI's EXR pixels bit for bit (image sizing is `Camera::sized`, shared with the CLI). The CLI's
//! part that is only orchestration (its `load_scene`, the shadow ratio it writes) is restated here
//! in a few lines each, calling the same library functions; messages that the CLI prints go into the returned info's `warnings`.

use crate::arrays::map_from_array;
use crate::errors::{core_err, internal, lib_err, type_err, value};
use envlight_convolve::ConvolveOptions;
use envlight_core::io::{encode_png_rgb8, write_atomic, ReadOptions};
use envlight_core::tonemap::{to_srgb8, Reinhard};
use envlight_core::{EnvMap, Layout, Lobe, LobeMap, MapShape, ReflectionMaps};
use envlight_render::ao::{bake, AoBake, AoData, AoSettings};
use envlight_render::lights::DirectLights;
use envlight_render::mip::MipMaps;
use envlight_render::pathtrace::{path_trace, PtSettings};
use envlight_render::render::{render_lit, Background, Image, Lighting, RenderSettings};
use envlight_render::scene::SceneFile;
use envlight_render::World;
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// Never set: the Python calls run to the end (a KeyboardInterrupt lands when they return).
static NO_CANCEL: AtomicBool = AtomicBool::new(false);

fn no_progress(_: usize, _: usize) {}

/// A scene file, or scene JSON text with the folder its relative paths start from.
fn load_scene_file(path: &Path, text: Option<&str>, base: Option<&Path>) -> PyResult<SceneFile> {
    match text {
        None => SceneFile::load(path),
        Some(t) => {
            let base = base
                .map(Path::to_path_buf)
                .or_else(|| path.parent().map(Path::to_path_buf))
                .unwrap_or_default();
            SceneFile::from_str(t, path, &base)
        }
    }
    .map_err(lib_err)
}

/// Instances → World, with the CLI's per-mesh notes collected.
fn build_world(scene: &SceneFile, warnings: &mut Vec<String>) -> PyResult<World> {
    let mut instances = Vec::new();
    for (inst, rep) in scene.instances().map_err(lib_err)? {
        if rep.degenerate_dropped > 0 || rep.normals_repaired > 0 {
            warnings.push(format!(
                "{}: object '{}': {} degenerate triangles dropped, {} normals repaired",
                scene.path.display(),
                inst.name,
                rep.degenerate_dropped,
                rep.normals_repaired
            ));
        }
        instances.push(inst);
    }
    Ok(World::new(instances))
}

/// `environment.map` read as the CLI reads it (None when the scene names only a maps folder).
fn read_env(scene: &SceneFile, warnings: &mut Vec<String>) -> PyResult<Option<EnvMap>> {
    let e = &scene.environment;
    let Some(p) = &e.map else { return Ok(None) };
    let layout = match e.layout.as_deref() {
        None => None,
        Some(s) => Some(Layout::parse(s).ok_or_else(|| {
            lib_err(format!(
                "{}: environment.layout '{s}' is not angular, equirect or cube",
                scene.path.display()
            ))
        })?),
    };
    let opts = ReadOptions {
        layout,
        ..Default::default()
    };
    let p = scene.resolve(p);
    let l = envlight_core::io::read_map(&p, &opts).map_err(core_err)?;
    if l.invalid.total() > 0 {
        warnings.push(format!("{}: {}", p.display(), l.invalid));
    }
    Ok(Some(l.map))
}

/// The CLI's `maps_for`: the exact method into cube faces of `size`.
fn maps_for(
    env: &EnvMap,
    shininess: &[f64],
    size: usize,
    warnings: &mut Vec<String>,
) -> PyResult<ReflectionMaps> {
    let opts = ConvolveOptions::new(MapShape::cube(size), shininess.to_vec());
    let out = envlight_convolve::convolve(env, &opts, &no_progress, &NO_CANCEL).map_err(lib_err)?;
    for q in &out.report.quadrature {
        if let Some(w) = &q.warning {
            warnings.push(w.clone());
        }
    }
    Ok(out.maps)
}

/// The maps for `shininess` in that order, or the CLI's message naming what is missing.
fn select(all: ReflectionMaps, shininess: &[f64], source: &str) -> PyResult<ReflectionMaps> {
    let mut specular = Vec::new();
    for &s in shininess {
        match all
            .specular
            .iter()
            .find(|m| m.lobe == Lobe::Phong { shininess: s })
        {
            Some(m) => specular.push(m.clone()),
            None => {
                let have: Vec<String> = all
                    .specular
                    .iter()
                    .map(|m| envlight_core::lobe::fmt_shininess(m.lobe.exponent()))
                    .collect();
                return Err(lib_err(format!(
                    "{source}: the scene's materials need shininess {shininess:?}, the maps have {have:?}; convolve with --shininess including them"
                )));
            }
        }
    }
    Ok(ReflectionMaps {
        irradiance: all.irradiance,
        specular,
    })
}

/// A folder written by `envlight convolve` (the CLI's `read_maps_dir`).
fn read_maps_dir(dir: &Path, shininess: &[f64]) -> PyResult<ReflectionMaps> {
    let mj = dir.join("maps.json");
    let len = std::fs::metadata(&mj)
        .map_err(|e| {
            lib_err(format!(
                "{}: cannot read (not an envlight map folder?): {e}",
                mj.display()
            ))
        })?
        .len();
    if len > envlight_core::maps_json::MAX_BYTES as u64 {
        return Err(lib_err(format!(
            "{}: {len} bytes, more than the {} accepted for a maps.json",
            mj.display(),
            envlight_core::maps_json::MAX_BYTES
        )));
    }
    let text = std::fs::read_to_string(&mj)
        .map_err(|e| lib_err(format!("{}: cannot read: {e}", mj.display())))?;
    let index = envlight_core::maps_json::parse(&text)
        .map_err(|e| lib_err(format!("{}: {e}", mj.display())))?;
    let mut irradiance = None;
    let mut spec = Vec::new();
    for l in &index.lobes {
        let want = match l.lobe {
            Lobe::Irradiance => true,
            Lobe::Phong { shininess: s } => shininess.contains(&s),
        };
        if !want {
            continue;
        }
        let map = envlight_core::io::read_map(&dir.join(&l.file), &ReadOptions::default())
            .map_err(core_err)?
            .map;
        match l.lobe {
            Lobe::Irradiance => irradiance = Some(map),
            p => spec.push(LobeMap { lobe: p, map }),
        }
    }
    let irradiance =
        irradiance.ok_or_else(|| lib_err(format!("{}: no irradiance map", mj.display())))?;
    select(
        ReflectionMaps {
            irradiance,
            specular: spec,
        },
        shininess,
        &dir.display().to_string(),
    )
}

/// Maps handed in from Python: `(irradiance, [(shininess, specular)...], layout)`.
type MapsArg<'py> = (
    Bound<'py, PyAny>,
    Vec<(f64, Bound<'py, PyAny>)>,
    Option<String>,
);

fn maps_from_arrays(m: &MapsArg<'_>, shininess: &[f64]) -> PyResult<ReflectionMaps> {
    let layout = m.2.as_deref();
    let irradiance = map_from_array(&m.0, layout, "maps.irradiance")?;
    let specular =
        m.1.iter()
            .map(|(s, a)| {
                Ok(LobeMap {
                    lobe: Lobe::Phong { shininess: *s },
                    map: map_from_array(a, layout, &format!("maps.specular[{s}]"))?,
                })
            })
            .collect::<PyResult<Vec<_>>>()?;
    select(
        ReflectionMaps {
            irradiance,
            specular,
        },
        shininess,
        "maps",
    )
}

fn ao_settings(
    mut s: AoSettings,
    samples: Option<usize>,
    seed: Option<u64>,
    lm: Option<usize>,
    md: Option<f32>,
) -> AoSettings {
    if let Some(v) = samples {
        s.samples = v;
    }
    if let Some(v) = seed {
        s.seed = v;
    }
    if let Some(v) = lm {
        s.lightmap_size = v;
    }
    if md.is_some() {
        s.max_distance = md;
    }
    s
}

/// Runs `work` on a pool of `threads` (the global pool, all cores, by default). The results do
/// not depend on the thread count: every pixel and AO point is computed independently.
fn with_threads<T: Send>(
    threads: Option<usize>,
    work: impl FnOnce() -> PyResult<T> + Send,
) -> PyResult<T> {
    match threads {
        None => work(),
        Some(n) if (1..=1024).contains(&n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map_err(lib_err)?
            .install(work),
        Some(n) => Err(value(&format!(
            "threads must be between 1 and 1024 (got {n})"
        ))),
    }
}

/// An image's linear RGB `(H, W, 3)` and coverage `(H, W)` arrays.
type ImageArrays<'py> = (Bound<'py, PyArray3<f32>>, Bound<'py, PyArray2<f32>>);

fn image_array(py: Python<'_>, img: Image) -> PyResult<ImageArrays<'_>> {
    let (w, h) = (img.width, img.height);
    let rgb = Array3::from_shape_vec((h, w, 3), img.data.into_flattened()).map_err(internal)?;
    let cov = Array2::from_shape_vec((h, w), img.coverage).map_err(internal)?;
    Ok((
        PyArray3::from_owned_array(py, rgb),
        PyArray2::from_owned_array(py, cov),
    ))
}

/// Renders a scene as `envlight render` does. Returns `(linear RGB (H, W, 3), coverage (H, W),
/// info JSON)`.
#[pyfunction]
#[pyo3(signature = (scene, scene_text=None, base=None, method="ours", width=None, height=None,
                    aa=None, ao_samples=None, lights=false, light_samples=64, noise=0.01,
                    max_spp=4096, maps=None, threads=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn render<'py>(
    py: Python<'py>,
    scene: PathBuf,
    scene_text: Option<String>,
    base: Option<PathBuf>,
    method: &str,
    width: Option<usize>,
    height: Option<usize>,
    aa: Option<usize>,
    ao_samples: Option<usize>,
    lights: bool,
    light_samples: usize,
    noise: f32,
    max_spp: usize,
    maps: Option<MapsArg<'py>>,
    threads: Option<usize>,
) -> PyResult<(Bound<'py, PyArray3<f32>>, Bound<'py, PyArray2<f32>>, String)> {
    if !matches!(method, "ours" | "mip" | "path") {
        return Err(value(&format!(
            "method '{method}' is not one of 'ours', 'mip', 'path'"
        )));
    }
    if lights && method != "ours" {
        return Err(value("lights=True works with method='ours'"));
    }
    if aa.is_some_and(|k| !(1..=64).contains(&k)) {
        return Err(value("aa must be between 1 and 64"));
    }
    if !(noise.is_finite() && noise > 0.0) {
        return Err(value(&format!(
            "noise must be a finite number > 0 (got {noise})"
        )));
    }
    let t0 = Instant::now();
    let mut warnings = Vec::new();
    let sc = py.detach(|| load_scene_file(&scene, scene_text.as_deref(), base.as_deref()))?;
    let cam = sc.camera().sized(width, height).map_err(|e| value(&e))?;
    let world = py.detach(|| build_world(&sc, &mut warnings))?;
    // Python maps are converted here, with the GIL; everything after runs without it.
    let given = maps
        .as_ref()
        .map(|m| maps_from_arrays(m, &world.shininess))
        .transpose()?;
    let photo = match &sc.background.photo {
        Some(p) => {
            let p = sc.resolve(p);
            let (w, h, d, st) = py
                .detach(|| envlight_core::io::read_image(&p, &Default::default()))
                .map_err(core_err)?;
            if st.total() > 0 {
                warnings.push(format!("{}: {st}", p.display()));
            }
            Some((w, h, d))
        }
        None => None,
    };
    let tm = sc.tonemap;
    let method_s = method.to_string();
    let (img, extra) = py.detach(|| -> PyResult<(Image, serde_json::Value)> {
        with_threads(threads, || {
        let env = read_env(&sc, &mut warnings)?;
        let need_env = |what: &str| {
            env.as_ref().ok_or_else(|| {
                lib_err(format!(
                    "{}: {what} needs environment.map",
                    sc.path.display()
                ))
            })
        };
        if method_s == "path" {
            let env = need_env("the path tracer")?;
            if photo.is_some() {
                warnings.push("the path tracer renders the whole scene (real proxies shaded with their materials); the background photo is not used".into());
            }
            let s = PtSettings {
                target_noise: noise,
                max_spp: max_spp.max(1),
                ..Default::default()
            };
            let pt = path_trace(&world, &cam, env, &s, &|_, _, _| {}, &NO_CANCEL)
                .ok_or_else(|| lib_err("cancelled"))?;
            let extra = serde_json::json!({"spp": pt.spp, "noise": pt.noise, "render_seconds": pt.seconds});
            return Ok((pt.image, extra));
        }
        let size = sc.environment.size.unwrap_or(64);
        let rmaps = match (given, &sc.environment.maps, &env) {
            (Some(m), _, _) => m,
            (None, Some(dir), _) => read_maps_dir(&sc.resolve(dir), &world.shininess)?,
            (None, None, Some(env)) => maps_for(env, &world.shininess, size, &mut warnings)?,
            (None, None, None) => return Err(internal("a validated scene has map or maps")),
        };
        let s = ao_settings(sc.ao, ao_samples, None, None, None);
        let ao: AoBake = bake(&world, &s, &no_progress, &NO_CANCEL).map_err(lib_err)?;
        let rs = RenderSettings {
            aa: aa.unwrap_or(sc.render.aa),
            seed: sc.render.seed,
        };
        let bg = match (&photo, &env) {
            (Some((w, h, d)), _) => Background::Photo {
                width: *w,
                height: *h,
                data: d,
            },
            (None, Some(e)) => Background::Environment(e),
            (None, None) => {
                return Err(lib_err(format!(
                    "{}: no background photo and no environment map to show behind the objects; add background.photo or environment.map",
                    sc.path.display()
                )))
            }
        };
        let t = Instant::now();
        let mut n_lights = 0;
        let lit = if lights {
            let env = need_env("lights=True (the lights are found in it)")?;
            let ex = envlight_core::lights::extract(env, None, &Default::default())
                .map_err(lib_err)?;
            n_lights = ex.lights.len();
            if ex.lights.is_empty() {
                warnings.push("no dominant light found: rendering with the maps alone".into());
                None
            } else {
                let m = maps_for(&ex.remainder, &world.shininess, size, &mut warnings)?;
                // The CLI's rule (`render --lights`): more samples where the sharpest lobe resolves a wide light.
                let s_max = world.shininess.iter().cloned().fold(0.0, f64::max);
                let dl = DirectLights::for_lobes(env.shape(), &ex.lights, &ex.excess, s_max, light_samples);
                Some((m, dl))
            }
        } else {
            None
        };
        let mip;
        let (lighting, dl): (&dyn Lighting, Option<&DirectLights>) = match (&lit, method_s.as_str()) {
            (Some((m, dl)), _) => (m, Some(dl)),
            (None, "mip") => {
                mip = MipMaps::new(need_env("the MIP baseline")?, 128, &world.shininess);
                (&mip, None)
            }
            (None, _) => (&rmaps, None),
        };
        let img = render_lit(&world, &cam, lighting, dl, &ao, &bg, &rs, &no_progress, &NO_CANCEL)
            .ok_or_else(|| lib_err("cancelled"))?;
        let extra = serde_json::json!({
            "aa": rs.aa, "render_seconds": t.elapsed().as_secs_f64(), "ao_seconds": ao.seconds,
            "ao_samples": ao.samples, "lights": n_lights,
        });
        Ok((img, extra))
        })
    })?;
    let mut info = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "scene": sc.path.display().to_string(),
        "method": method,
        "width": img.width, "height": img.height,
        "triangles": world.accel.triangles(),
        "shininess": world.shininess,
        "tonemap": { "key": tm.key, "white": tm.white },
        "seconds": t0.elapsed().as_secs_f64(),
        "warnings": warnings,
    });
    if let (Some(o), serde_json::Value::Object(e)) = (info.as_object_mut(), extra) {
        o.extend(e);
    }
    let (rgb, cov) = image_array(py, img)?;
    Ok((rgb, cov, info.to_string()))
}

/// A float32 `(H, W, 3)` image's pixels (any strides), refusing NaN/Inf.
fn pixels_of(a: &Bound<'_, PyAny>, what: &str) -> PyResult<(usize, usize, Vec<[f32; 3]>)> {
    let u = a
        .cast::<PyUntypedArray>()
        .map_err(|_| type_err(&format!("{what}: expected a float32 numpy array (H, W, 3)")))?;
    let arr = u.cast::<numpy::PyArrayDyn<f32>>().map_err(|_| {
        type_err(&format!(
            "{what}: expected a float32 array (convert with arr.astype(numpy.float32))"
        ))
    })?;
    let shape = u.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 || shape[0] == 0 || shape[1] == 0 {
        return Err(value(&format!(
            "{what}: expected shape (H, W, 3), got {shape:?}"
        )));
    }
    let ro = arr
        .try_readonly()
        .map_err(|e| value(&format!("{what}: {e}")))?;
    let flat: Vec<f32> = ro.as_array().iter().copied().collect();
    if let Some(x) = flat.iter().find(|x| !x.is_finite()) {
        return Err(value(&format!("{what}: values must be finite, found {x}")));
    }
    let px = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    Ok((shape[1], shape[0], px))
}

/// Reinhard (2002) tone mapping with the image itself setting the key, then sRGB8: what
/// `envlight render` writes as its PNG. Returns uint8 `(H, W, 3)`.
#[pyfunction]
#[pyo3(signature = (image, key=0.18, white=None))]
pub fn tonemap<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    key: f32,
    white: Option<f32>,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    if !(key.is_finite() && key > 0.0) || white.is_some_and(|w| !(w.is_finite() && w > 0.0)) {
        return Err(value("key and white must be finite and > 0"));
    }
    let (w, h, px) = pixels_of(image, "image")?;
    let tm = Reinhard { key, white };
    let rgb = py.detach(|| to_srgb8(&tm.apply(&px, &px)));
    let a = Array3::from_shape_vec((h, w, 3), rgb).map_err(internal)?;
    Ok(PyArray3::from_owned_array(py, a))
}

/// Writes a uint8 `(H, W, 3)` image as PNG, atomically (the encoder `envlight render` uses).
#[pyfunction]
#[pyo3(signature = (path, image, force=false))]
pub fn write_png(
    py: Python<'_>,
    path: PathBuf,
    image: &Bound<'_, PyAny>,
    force: bool,
) -> PyResult<()> {
    let u = image
        .cast::<PyUntypedArray>()
        .map_err(|_| type_err("image: expected a uint8 numpy array (H, W, 3)"))?;
    let arr = u
        .cast::<numpy::PyArrayDyn<u8>>()
        .map_err(|_| type_err("image: expected a uint8 array (H, W, 3)"))?;
    let shape = u.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 || shape[0] == 0 || shape[1] == 0 {
        return Err(value(&format!(
            "image: expected shape (H, W, 3), got {shape:?}"
        )));
    }
    let bytes: Vec<u8> = arr.readonly().as_array().iter().copied().collect();
    py.detach(|| {
        let png = encode_png_rgb8(shape[1], shape[0], &bytes).map_err(lib_err)?;
        write_atomic(&path, &png, force).map_err(core_err)
    })
}

/// Writes a float32 `(H, W, 3)` image as an EXR (no map layout attribute), atomically: the
/// encoder and bytes of the linear EXR `envlight render` writes beside its PNG.
#[pyfunction]
#[pyo3(signature = (path, image, half=false, force=false))]
pub fn write_exr(
    py: Python<'_>,
    path: PathBuf,
    image: &Bound<'_, PyAny>,
    half: bool,
    force: bool,
) -> PyResult<()> {
    let (w, h, px) = pixels_of(image, "image")?;
    let precision = if half {
        envlight_core::io::ExrPrecision::F16
    } else {
        envlight_core::io::ExrPrecision::F32
    };
    py.detach(|| {
        let exr = envlight_core::io::encode_exr_rgb(w, h, &px, precision, None).map_err(lib_err)?;
        write_atomic(&path, &exr, force).map_err(core_err)
    })
}

/// Reads any image envlight reads (EXR, .hdr, PNG, JPEG) as linear float32 `(H, W, 3)`, without a
/// map layout (renders, lightmaps, photos); NaN/Inf/negative values set to 0.
#[pyfunction]
pub fn read_image(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyArray3<f32>>> {
    let (w, h, d, _) = py
        .detach(|| envlight_core::io::read_image(&path, &Default::default()))
        .map_err(core_err)?;
    let a = Array3::from_shape_vec((h, w, 3), d.into_flattened()).map_err(internal)?;
    Ok(PyArray3::from_owned_array(py, a))
}

/// Bakes the scene's AO as `envlight bake-ao` does. Returns `(objects, info JSON)`; each object is
/// `(name, real, kind, ao, ao_real, shadow)`: lightmaps as float32 `(S, S)` arrays (row 0 at
/// v = 0), per-vertex AO as float32 `(V,)`; `ao_real` (only real proxies occluding) and the
/// shadow ratio A / A_real for real proxies with lightmaps, else None.
#[pyfunction]
#[pyo3(signature = (scene, scene_text=None, base=None, samples=None, seed=None,
                    lightmap_size=None, max_distance=None, threads=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn bake_ao<'py>(
    py: Python<'py>,
    scene: PathBuf,
    scene_text: Option<String>,
    base: Option<PathBuf>,
    samples: Option<usize>,
    seed: Option<u64>,
    lightmap_size: Option<usize>,
    max_distance: Option<f32>,
    threads: Option<usize>,
) -> PyResult<(Vec<Bound<'py, PyAny>>, String)> {
    let mut warnings = Vec::new();
    let (sc, world, s, ao) = py.detach(|| -> PyResult<_> {
        let sc = load_scene_file(&scene, scene_text.as_deref(), base.as_deref())?;
        let world = build_world(&sc, &mut warnings)?;
        let s = ao_settings(sc.ao, samples, seed, lightmap_size, max_distance);
        let ao = with_threads(threads, || {
            bake(&world, &s, &no_progress, &NO_CANCEL).map_err(lib_err)
        })?;
        Ok((sc, world, s, ao))
    })?;
    let mut objects = Vec::new();
    let mut entries = Vec::new();
    for (k, inst) in world.instances.iter().enumerate() {
        let (pts, mean_se, max_se) = ao.noise[k];
        let none = || py.None().into_bound(py);
        let (kind, a, real_a, shadow) = match &ao.data[k] {
            AoData::Vertex(v) => (
                "vertex",
                PyArray1::from_owned_array(py, Array1::from(v.clone())).into_any(),
                none(),
                none(),
            ),
            AoData::Lightmap {
                size,
                ao: lm,
                ao_real,
            } => {
                let sq = |v: Vec<f32>| -> PyResult<Bound<'py, PyAny>> {
                    Ok(PyArray2::from_owned_array(
                        py,
                        Array2::from_shape_vec((*size, *size), v).map_err(internal)?,
                    )
                    .into_any())
                };
                let (r, sh) = match ao_real {
                    Some(r) => {
                        // The CLI's shadow ratio (NAME.shadow.exr): A / A_real, 1 where A_real ≈ 0.
                        let ratio: Vec<f32> = lm
                            .iter()
                            .zip(r)
                            .map(|(&a, &b)| {
                                if b <= 1e-3 {
                                    1.0
                                } else {
                                    (a / b).clamp(0.0, 1.0)
                                }
                            })
                            .collect();
                        (sq(r.clone())?, sq(ratio)?)
                    }
                    None => (none(), none()),
                };
                ("lightmap", sq(lm.clone())?, r, sh)
            }
        };
        entries.push(serde_json::json!({
            "name": inst.name, "real": inst.real, "points": pts, "kind": kind,
            "std_error_mean": mean_se, "std_error_max": max_se,
        }));
        let t = (inst.name.clone(), inst.real, kind, a, real_a, shadow).into_pyobject(py)?;
        objects.push(t.into_any());
    }
    let info = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "scene": sc.path.display().to_string(),
        "samples": ao.samples, "max_distance": ao.max_distance, "seed": s.seed,
        "lightmap_size": s.lightmap_size, "seconds": ao.seconds, "objects": entries,
        "triangles": world.accel.triangles(), "warnings": warnings,
    });
    Ok((objects, info.to_string()))
}

/// The distinct shininess values of a scene's materials in the order its maps are used, and the
/// size its maps are convolved at (for batch jobs that convolve once and render with the maps).
#[pyfunction]
#[pyo3(signature = (scene, scene_text=None, base=None))]
pub fn scene_info(
    py: Python<'_>,
    scene: PathBuf,
    scene_text: Option<String>,
    base: Option<PathBuf>,
) -> PyResult<String> {
    py.detach(|| {
        let sc = load_scene_file(&scene, scene_text.as_deref(), base.as_deref())?;
        let mut warnings = Vec::new();
        let world = build_world(&sc, &mut warnings)?;
        let cam = sc.camera();
        Ok(serde_json::json!({
            "shininess": world.shininess,
            "environment_size": sc.environment.size.unwrap_or(64),
            "width": cam.width, "height": cam.height,
            "objects": world.instances.iter().map(|i| &i.name).collect::<Vec<_>>(),
            "base": sc.base.display().to_string(),
            "tonemap": { "key": sc.tonemap.key, "white": sc.tonemap.white },
        })
        .to_string())
    })
}
