//! wasm-bindgen surface. JS names are camelCase; errors are thrown as `Error` with the message of
//! the Rust error (they name the file where there is one).

use crate::core;
use envlight_core::EnvMap;
use envlight_gpu::web::WebBackend;
use envlight_gpu::{GpuContext, GpuConvolveOptions, Variant};
use std::cell::RefCell;
use std::rc::Rc;
use std::sync::atomic::AtomicBool;
use wasm_bindgen::prelude::*;

// `Gpu.convolveFast`: a child module, as it reads `Gpu`, `Map` and `Cancel` internals.
#[path = "gpu_fast.rs"]
mod gpu_fast;

// `SplitFast`, `TreePart`: the CPU fast method over several workers.
#[path = "split_bindings.rs"]
mod split_bindings;

/// The GPU variant a JS caller names ("auto", "render", "compute").
fn variant_of(name: &str) -> Result<Variant, JsError> {
    match name {
        "auto" => Ok(Variant::Auto),
        "render" => Ok(Variant::Render),
        "compute" => Ok(Variant::Compute),
        v => Err(err(format!("unknown variant {v:?}"))),
    }
}

fn err(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

/// An environment map: linear RGB, interleaved, row-major.
#[wasm_bindgen]
pub struct Map {
    map: EnvMap,
    note: String,
}

#[wasm_bindgen]
impl Map {
    /// A map from interleaved RGB values (NaN/Inf/negative set to 0).
    #[wasm_bindgen(constructor)]
    pub fn new(layout: &str, width: usize, height: usize, rgb: &[f32]) -> Result<Map, JsError> {
        Ok(Map {
            map: core::map_from(layout, width, height, rgb).map_err(err)?,
            note: String::new(),
        })
    }
    /// "angular", "equirect" or "cube".
    #[wasm_bindgen(getter)]
    pub fn layout(&self) -> String {
        self.map.shape().layout.to_string()
    }
    /// Width in pixels.
    #[wasm_bindgen(getter)]
    pub fn width(&self) -> usize {
        self.map.shape().width
    }
    /// Height in pixels.
    #[wasm_bindgen(getter)]
    pub fn height(&self) -> usize {
        self.map.shape().height
    }
    /// A copy of the pixels (RGB interleaved).
    #[wasm_bindgen(getter)]
    pub fn rgb(&self) -> Vec<f32> {
        core::rgb_of(&self.map)
    }
    /// What reading repaired or warned about ("" if nothing).
    #[wasm_bindgen(getter)]
    pub fn note(&self) -> String {
        self.note.clone()
    }
    /// The map resampled to `layout` at `size` (N×N angular/cube faces, 2N×N equirect), with
    /// k×k supersampling chosen from the sizes.
    pub fn resample(&self, layout: &str, size: usize) -> Result<Map, JsError> {
        Ok(Map {
            map: core::resample(&self.map, layout, size).map_err(err)?,
            note: String::new(),
        })
    }
    /// A lossless EXR file of the map (f32, or f16 with `half`).
    /// Reinhard 2002's parameters on this map (statistics where `coverage` has observations, all
    /// pixels without it): [a / L̄w, L_white²] for the page's shaders. (`coverage` is consumed.)
    pub fn reinhard(&self, key: f32, coverage: Option<Map>) -> Vec<f64> {
        let (s, w) = core::reinhard_params(&self.map, key, coverage.as_ref().map(|c| &c.map));
        vec![s as f64, (w as f64) * (w as f64)]
    }
    /// The map tone mapped (Reinhard 2002) and sRGB encoded, RGBA8 (uncovered texels transparent;
    /// `coverage` is consumed).
    #[wasm_bindgen(js_name = toneMapped)]
    pub fn tone_mapped(&self, key: f32, coverage: Option<Map>) -> Vec<u8> {
        core::tone_mapped(&self.map, key, coverage.as_ref().map(|c| &c.map))
    }
    /// Radiance .hdr (RGBE) bytes.
    #[wasm_bindgen(js_name = toHdr)]
    pub fn to_hdr(&self) -> Result<Vec<u8>, JsError> {
        core::hdr(&self.map).map_err(err)
    }
    #[wasm_bindgen(js_name = toExr)]
    pub fn to_exr(&self, half: bool) -> Result<Vec<u8>, JsError> {
        core::exr(&self.map, half).map_err(err)
    }
}

/// Reads an EXR, Radiance .hdr, PNG or JPEG file from its bytes.
#[wasm_bindgen(js_name = readMap)]
pub fn read_map(bytes: &[u8], name: &str) -> Result<Map, JsError> {
    let (map, note) = core::read(bytes, name).map_err(err)?;
    Ok(Map { map, note })
}

/// The result of a convolution: irradiance first, then one map per shininess.
#[wasm_bindgen]
pub struct Maps {
    maps: Vec<EnvMap>,
    exponents: Vec<f64>,
    files: Vec<String>,
    json: String,
}

#[wasm_bindgen]
impl Maps {
    /// Number of maps (irradiance + shininess values).
    #[wasm_bindgen(getter)]
    pub fn count(&self) -> usize {
        self.maps.len()
    }
    /// Map `i` (0: irradiance).
    pub fn map(&self, i: usize) -> Result<Map, JsError> {
        let m = self.maps.get(i).ok_or_else(|| err(format!("no map {i}")))?;
        Ok(Map {
            map: m.clone(),
            note: String::new(),
        })
    }
    /// Lobe exponent of map `i` (1 for irradiance).
    pub fn exponent(&self, i: usize) -> f64 {
        self.exponents.get(i).copied().unwrap_or(f64::NAN)
    }
    /// The file name `envlight convolve` gives map `i` (irradiance.exr, specular_s<S>.exr).
    #[wasm_bindgen(js_name = fileName)]
    pub fn file_name(&self, i: usize) -> String {
        self.files.get(i).cloned().unwrap_or_default()
    }
    /// The `maps.json` the CLI would write for these maps.
    #[wasm_bindgen(js_name = mapsJson)]
    pub fn maps_json(&self) -> String {
        self.json.clone()
    }
}

fn maps_of(c: envlight_convolve::Convolved, backend: &str, gpu: Option<serde_json::Value>) -> Maps {
    let json = core::maps_json(&c, backend, gpu);
    let mut maps = vec![c.maps.irradiance];
    let mut exponents = vec![1.0];
    let mut files = vec!["irradiance.exr".to_string()];
    for l in c.maps.specular {
        exponents.push(l.lobe.exponent());
        files.push(format!("{}.exr", l.lobe.file_stem()));
        maps.push(l.map);
    }
    Maps {
        maps,
        exponents,
        files,
        json,
    }
}

thread_local! {
    // The worker's progress callback: a plain fn reads it, so the kernel's `Sync` bound holds
    // (a js_sys::Function is not Sync; wasm32 here has one thread).
    static CPU_PROGRESS: RefCell<Option<js_sys::Function>> = const { RefCell::new(None) };
}

/// The CPU convolution (blocks: call it from a worker); `progress(done, total)` as output tiles
/// finish; `method` "fast" (default) or "exact"; `tolerance` the fast method's (default 1e-4).
/// Cancelled by terminating the worker.
#[wasm_bindgen(js_name = convolveCpu)]
pub fn convolve_cpu(
    map: &Map,
    out_layout: &str,
    out_size: usize,
    shininess: &[f64],
    progress: Option<js_sys::Function>,
    method: Option<String>,
    tolerance: Option<f64>,
) -> Result<Maps, JsError> {
    let o = core::options(out_layout, out_size, shininess).map_err(err)?;
    let o = core::with_method(o, method.as_deref().unwrap_or("fast")).map_err(err)?;
    let o = core::with_tolerance(o, tolerance).map_err(err)?;
    CPU_PROGRESS.with(|p| *p.borrow_mut() = progress);
    let cb = |d: usize, t: usize| {
        CPU_PROGRESS.with(|p| {
            if let Some(f) = &*p.borrow() {
                let _ = f.call2(
                    &JsValue::NULL,
                    &JsValue::from(d as u32),
                    &JsValue::from(t as u32),
                );
            }
        })
    };
    let r = core::convolve_cpu(&map.map, &o, &cb);
    CPU_PROGRESS.with(|p| *p.borrow_mut() = None);
    Ok(maps_of(r.map_err(err)?, "cpu", None))
}

/// SHA-256 of `bytes`, lower-case hex (what `sha256sum` prints).
#[wasm_bindgen]
pub fn sha256(bytes: &[u8]) -> String {
    core::sha256_hex(bytes)
}

/// `maps.json` naming the environment the maps came from (file name + SHA-256).
#[wasm_bindgen(js_name = tagMapsJson)]
pub fn tag_maps_json(json: &str, file: &str, sha256: &str) -> Result<String, JsError> {
    core::tag_maps_json(json, file, sha256).map_err(err)
}

/// Cancels a GPU convolution between tile passes (it then rejects with "cancelled").
#[wasm_bindgen]
#[derive(Default)]
pub struct Cancel {
    flag: Rc<AtomicBool>,
}

#[wasm_bindgen]
impl Cancel {
    /// A token not yet cancelled.
    #[wasm_bindgen(constructor)]
    pub fn new() -> Cancel {
        Cancel::default()
    }
    /// Asks the convolution holding this token to stop.
    pub fn cancel(&self) {
        self.flag.store(true, std::sync::atomic::Ordering::Relaxed);
    }
    /// A second token on the same flag: `Gpu.convolve` takes (consumes) one, the page keeps this.
    pub fn handle(&self) -> Cancel {
        Cancel {
            flag: self.flag.clone(),
        }
    }
}

/// A GPU device: WebGPU or WebGL2.
#[wasm_bindgen]
pub struct Gpu {
    ctx: Rc<GpuContext>,
}

#[wasm_bindgen]
impl Gpu {
    /// Opens "webgpu" or "webgl2". Rejects with a message when the browser has neither.
    pub async fn open(backend: String) -> Result<Gpu, JsError> {
        let b = match backend.as_str() {
            "webgpu" => WebBackend::WebGpu,
            "webgl2" => WebBackend::WebGl2,
            o => {
                return Err(err(format!(
                    "unknown GPU back end {o:?} (webgpu or webgl2)"
                )))
            }
        };
        let ctx = GpuContext::new_web(b).await.map_err(err)?;
        Ok(Gpu { ctx: Rc::new(ctx) })
    }

    /// The adapter report (JSON).
    pub fn report(&self) -> String {
        serde_json::to_string(&self.ctx.report).unwrap_or_default()
    }

    /// Convolves `map` (copied) on this device; `variant` is "auto", "render" or "compute";
    /// `progress(done, total)` is called as tile passes finish; `cancel` (taken) stops it between passes.
    #[allow(clippy::too_many_arguments)]
    pub fn convolve(
        &self,
        map: &Map,
        out_layout: &str,
        out_size: usize,
        shininess: Vec<f64>,
        variant: &str,
        progress: Option<js_sys::Function>,
        cancel: Option<Cancel>,
    ) -> Result<js_sys::Promise, JsError> {
        let o = core::options(out_layout, out_size, &shininess).map_err(err)?;
        let variant = variant_of(variant)?;
        let ctx = self.ctx.clone();
        let input = map.map.clone();
        let flag = cancel.map(|c| c.flag).unwrap_or_default();
        Ok(wasm_bindgen_futures::future_to_promise(async move {
            let g = GpuConvolveOptions {
                variant,
                ..Default::default()
            };
            let cb = |d: usize, t: usize| {
                if let Some(f) = &progress {
                    let _ = f.call2(
                        &JsValue::NULL,
                        &JsValue::from(d as u32),
                        &JsValue::from(t as u32),
                    );
                }
            };
            let (c, r) = envlight_gpu::convolve::convolve_async(&ctx, &input, &o, &g, &cb, &flag)
                .await
                .map_err(|e| JsValue::from(JsError::new(&e.to_string())))?;
            let gpu = serde_json::to_value(&r).ok();
            Ok(JsValue::from(maps_of(c, "gpu", gpu)))
        }))
    }
}

/// A capture: manifest + response (frames are fetched by the page and decoded here).
#[wasm_bindgen]
pub struct Scan {
    scan: Rc<core::Scan>,
}

#[wasm_bindgen]
impl Scan {
    /// Parses `capture.json`; `response_json` is the text of its response file (omit it for "srgb"
    /// and "linear").
    #[wasm_bindgen(constructor)]
    pub fn new(manifest_json: &str, response_json: Option<String>) -> Result<Scan, JsError> {
        Ok(Scan {
            scan: Rc::new(core::scan(manifest_json, response_json.as_deref()).map_err(err)?),
        })
    }
    /// Number of frames.
    #[wasm_bindgen(getter)]
    pub fn frames(&self) -> usize {
        self.scan.manifest.frames.len()
    }
    /// File of frame `i`, relative to the capture folder.
    #[wasm_bindgen(js_name = frameFile)]
    pub fn frame_file(&self, i: usize) -> String {
        self.scan
            .manifest
            .frames
            .get(i)
            .map(|f| f.file.clone())
            .unwrap_or_default()
    }
    /// Decodes frame `i` (PNG/JPEG bytes) to 8-bit RGB as the CLI does.
    pub fn decode(&self, i: usize, bytes: &[u8]) -> Result<Vec<u8>, JsError> {
        core::decode_frame(&self.scan, i, bytes).map_err(err)
    }
    /// A live scan (scan mode): camera size, intrinsics as the manifest's JSON object, and the
    /// response: "srgb", "linear" or the text of a response file. Frames come with `Merger.addFrame`.
    pub fn live(
        width: u32,
        height: u32,
        intrinsics_json: &str,
        response: &str,
    ) -> Result<Scan, JsError> {
        Ok(Scan {
            scan: Rc::new(core::live_scan(width, height, intrinsics_json, response).map_err(err)?),
        })
    }
    /// `envlight capture` on this scan (drift correction if `drift`; exposures estimated when the
    /// manifest has none; holes filled if `fill`), from the frames' file bytes in manifest order;
    /// CPU, blocking: call it from a worker. `progress(stage, done, total)`.
    pub fn capture(
        &self,
        frames: js_sys::Array,
        size: usize,
        drift: bool,
        fill: bool,
        progress: Option<js_sys::Function>,
    ) -> Result<Merged, JsError> {
        let bytes: Vec<Vec<u8>> = frames
            .iter()
            .map(|f| js_sys::Uint8Array::new(&f).to_vec())
            .collect();
        // The pipeline wants a `Sync` callback; wasm32 without threads has one thread, so a JS
        // function is only ever called from it.
        struct OneThread(Option<js_sys::Function>);
        unsafe impl Sync for OneThread {}
        let cb = OneThread(progress);
        let report = |stage: &str, d: usize, t: usize| {
            if let Some(f) = &cb.0 {
                let _ = f.call3(
                    &JsValue::NULL,
                    &JsValue::from_str(stage),
                    &JsValue::from(d as u32),
                    &JsValue::from(t as u32),
                );
            }
        };
        let (map, coverage, rep) =
            core::capture_full(&self.scan, &bytes, size, drift, fill, &report).map_err(err)?;
        Ok(Merged {
            map,
            coverage,
            stats: rep["merge"].to_string(),
            report: rep.to_string(),
        })
    }
    /// The response file the manifest names ("" for the built-in curves).
    #[wasm_bindgen(js_name = responseFile)]
    pub fn response_file(&self) -> String {
        match self.scan.manifest.response.as_str() {
            "srgb" | "linear" => String::new(),
            f => f.to_string(),
        }
    }
}

/// The streaming HDR merge of a capture into an angular map, on the GPU (WebGPU compute) or the CPU.
#[wasm_bindgen]
pub struct Merger {
    scan: Rc<core::Scan>,
    proj: envlight_capture::merge::Projector,
    gpu: Option<Rc<RefCell<envlight_gpu::capture::GpuMerge<Rc<GpuContext>>>>>,
    cpu: Option<envlight_capture::Accumulator>,
}

/// A finished merge: the radiance map, its coverage map (R: Σw, G: observations, B: lower bound)
/// and the statistics (JSON).
#[wasm_bindgen]
pub struct Merged {
    map: EnvMap,
    coverage: EnvMap,
    stats: String,
    report: String,
}

#[wasm_bindgen]
impl Merged {
    /// The merged radiance.
    #[wasm_bindgen(getter)]
    pub fn map(&self) -> Map {
        Map {
            map: self.map.clone(),
            note: String::new(),
        }
    }
    /// The coverage map.
    #[wasm_bindgen(getter)]
    pub fn coverage(&self) -> Map {
        Map {
            map: self.coverage.clone(),
            note: String::new(),
        }
    }
    /// Merge statistics (JSON: frames, covered pixels, coverage, …).
    #[wasm_bindgen(getter)]
    pub fn stats(&self) -> String {
        self.stats.clone()
    }
    /// `Scan.capture`'s full report (JSON: merge, exposures, drift, timings); "" for a `Merger`.
    #[wasm_bindgen(getter)]
    pub fn report(&self) -> String {
        self.report.clone()
    }
}

#[wasm_bindgen]
impl Merger {
    /// A merge into an N×N angular map on the CPU.
    pub fn cpu(scan: &Scan, size: usize) -> Result<Merger, JsError> {
        Merger::make(scan, size, None)
    }
    /// A merge into an N×N angular map on `gpu` (needs compute: WebGPU).
    pub fn gpu(scan: &Scan, size: usize, gpu: &Gpu) -> Result<Merger, JsError> {
        Merger::make(scan, size, Some(gpu.ctx.clone()))
    }
    fn make(scan: &Scan, size: usize, ctx: Option<Rc<GpuContext>>) -> Result<Merger, JsError> {
        if !(8..=2048).contains(&size) {
            return Err(err(format!("map size {size} is outside 8..=2048")));
        }
        let s = scan.scan.clone();
        let [w, h] = s.manifest.image_size;
        let cam = envlight_capture::Camera::new(w, h, s.manifest.intrinsics);
        let proj = envlight_capture::merge::Projector::new(cam, &s.response);
        let shape = envlight_core::MapShape::angular(size);
        let (gpu, cpu) = match ctx {
            Some(c) => (
                Some(Rc::new(RefCell::new(
                    envlight_gpu::capture::GpuMerge::new(c, shape, &proj).map_err(err)?,
                ))),
                None,
            ),
            None => (None, Some(envlight_capture::Accumulator::new(shape, 1))),
        };
        Ok(Merger {
            scan: s,
            proj,
            gpu,
            cpu,
        })
    }
    /// Decodes frame `i` from its file bytes and merges it (the GPU path returns before the GPU is done).
    pub fn add(&mut self, i: usize, bytes: &[u8]) -> Result<(), JsError> {
        let rgb = core::decode_frame(&self.scan, i, bytes).map_err(err)?;
        self.add_rgb(i, &rgb)
    }
    /// Merges frame `i` given as decoded 8-bit RGB (camera size).
    #[wasm_bindgen(js_name = addRgb)]
    pub fn add_rgb(&mut self, i: usize, rgb: &[u8]) -> Result<(), JsError> {
        let m = &self.scan.manifest;
        if i >= m.frames.len() {
            return Err(err(format!("no frame {i}")));
        }
        let exposure = m.frames[i].exposure().ok_or_else(|| {
            err("the capture has no exposure times: merge it with Scan.capture (estimates them)")
        })?;
        self.merge(rgb, m.rotation(i), exposure)
    }
    /// Merges a live frame: 8-bit RGB of the scan's camera size, orientation camera → world as
    /// [w, x, y, z], effective exposure t·g in seconds (1 where unknown: relative radiance).
    #[wasm_bindgen(js_name = addFrame)]
    pub fn add_frame(&mut self, rgb: &[u8], q: &[f64], exposure: f64) -> Result<(), JsError> {
        let [w, h] = self.scan.manifest.image_size;
        if rgb.len() != w as usize * h as usize * 3 {
            return Err(err(format!(
                "frame has {} bytes, a {w}×{h} RGB frame has {}",
                rgb.len(),
                w as usize * h as usize * 3
            )));
        }
        let rot = match q {
            [w, x, y, z] if q.iter().all(|v| v.is_finite()) => {
                glam::DQuat::from_xyzw(*x, *y, *z, *w)
            }
            _ => return Err(err("orientation must be 4 finite numbers [w, x, y, z]")),
        };
        if rot.length() < 0.5 {
            return Err(err("orientation is not a unit quaternion"));
        }
        if !(exposure > 0.0 && exposure.is_finite()) {
            return Err(err(format!("exposure {exposure} must be > 0")));
        }
        self.merge(rgb, rot.normalize(), exposure)
    }
    fn merge(&mut self, rgb: &[u8], rotation: glam::DQuat, exposure: f64) -> Result<(), JsError> {
        let f = envlight_capture::merge::FrameRef {
            rgb,
            rotation,
            exposure,
        };
        if let Some(g) = &self.gpu {
            g.try_borrow_mut()
                .map_err(|_| err("a map read-back is in progress; merge the frame after it"))?
                .add(&f)
                .map_err(err)
        } else if let Some(c) = &mut self.cpu {
            c.add(&self.proj, f);
            Ok(())
        } else {
            Err(err("merger already finished"))
        }
    }
    /// Frames merged so far.
    #[wasm_bindgen(getter)]
    pub fn frames(&self) -> usize {
        match (&self.gpu, &self.cpu) {
            (Some(g), _) => g.try_borrow().map(|g| g.frames()).unwrap_or(0),
            (None, Some(c)) => c.frames(),
            _ => 0,
        }
    }
    /// The map so far (the merge goes on): for the live view. `fill`: fill holes as
    /// `envlight capture --fill-holes` does.
    pub fn preview(&self, fill: bool) -> js_sys::Promise {
        Self::read(
            self.gpu.clone(),
            self.cpu.as_ref().map(|c| c.finish(fill)),
            fill,
        )
    }
    /// Waits for the GPU, reads the planes back and finishes the map (`fill`: fill holes).
    pub fn finish(&mut self, fill: bool) -> js_sys::Promise {
        let cpu = self.cpu.take().map(|c| c.finish(fill));
        Self::read(self.gpu.take(), cpu, fill)
    }
    // The RefCell borrow is held across the read-back's await on purpose: wasm32 has one thread,
    // and `merge` refuses (with a message) rather than panics while it is held.
    #[allow(clippy::await_holding_refcell_ref)]
    fn read(
        gpu: Option<Rc<RefCell<envlight_gpu::capture::GpuMerge<Rc<GpuContext>>>>>,
        cpu: Option<(EnvMap, EnvMap, envlight_capture::MergeStats)>,
        fill: bool,
    ) -> js_sys::Promise {
        wasm_bindgen_futures::future_to_promise(async move {
            let (map, coverage, stats) = match (gpu, cpu) {
                (Some(g), _) => {
                    let g = g
                        .try_borrow()
                        .map_err(|_| JsValue::from(JsError::new("merger busy")))?;
                    g.read_async()
                        .await
                        .map_err(|e| JsValue::from(JsError::new(&e.to_string())))?
                        .finish(fill)
                }
                (None, Some(done)) => done,
                _ => return Err(JsValue::from(JsError::new("merger already finished"))),
            };
            let stats = serde_json::to_string(&stats).unwrap_or_default();
            Ok(JsValue::from(Merged {
                map,
                coverage,
                stats,
                report: String::new(),
            }))
        })
    }
}

/// Robertson calibration from a static bracket (`envlight calibrate`'s settings): `images` are
/// 8-bit RGB arrays of one view, `exposures` their effective exposures (s). Returns
/// [response JSON, summary].
#[wasm_bindgen(js_name = calibrateResponse)]
pub fn calibrate_response(
    images: js_sys::Array,
    exposures: &[f64],
    pixels: usize,
) -> Result<Vec<String>, JsError> {
    let imgs: Vec<Vec<u8>> = images
        .iter()
        .map(|f| js_sys::Uint8Array::new(&f).to_vec())
        .collect();
    let (json, summary) = core::calibrate_response(&imgs, exposures, pixels).map_err(err)?;
    Ok(vec![json, summary])
}

/// Baked ambient occlusion for the AR view: per-vertex A of the model, the floor's shadow ratio.
#[wasm_bindgen]
pub struct AoBaked {
    vertex: Vec<f32>,
    shadow: Vec<f32>,
    size: usize,
    seconds: f64,
}

#[wasm_bindgen]
impl AoBaked {
    /// Per-vertex A (vertex order of the positions given).
    #[wasm_bindgen(getter)]
    pub fn vertex(&self) -> Vec<f32> {
        self.vertex.clone()
    }
    /// Floor shadow ratio A/A_real, size² texels, row 0 at v = 0.
    #[wasm_bindgen(getter)]
    pub fn shadow(&self) -> Vec<f32> {
        self.shadow.clone()
    }
    /// Floor lightmap side.
    #[wasm_bindgen(getter)]
    pub fn size(&self) -> usize {
        self.size
    }
    /// Bake time.
    #[wasm_bindgen(getter)]
    pub fn seconds(&self) -> f64 {
        self.seconds
    }
}

/// Bakes AO (paper §3.4) for a model standing on a floor proxy: positions in envlight world
/// coordinates (+z up, metres), triangle indices, the floor plane z = `floor_z` with half-size
/// `floor_half` centred under the model, `samples` directions per point, a `lightmap`² floor map;
/// `progress(done, total)` per chunk of points (blocks: the page calls it from a worker, and
/// cancels by terminating the worker).
#[wasm_bindgen(js_name = bakeAo)]
pub fn bake_ao(
    positions: &[f32],
    indices: &[u32],
    floor_z: f32,
    floor_half: f32,
    samples: usize,
    lightmap: usize,
    progress: Option<js_sys::Function>,
) -> Result<AoBaked, JsError> {
    CPU_PROGRESS.with(|p| *p.borrow_mut() = progress);
    let cb = |d: usize, t: usize| {
        CPU_PROGRESS.with(|p| {
            if let Some(f) = &*p.borrow() {
                let _ = f.call2(
                    &JsValue::NULL,
                    &JsValue::from(d as u32),
                    &JsValue::from(t as u32),
                );
            }
        })
    };
    let r = core::bake_ao(
        positions, indices, floor_z, floor_half, samples, lightmap, &cb,
    );
    CPU_PROGRESS.with(|p| *p.borrow_mut() = None);
    let (vertex, shadow, seconds) = r.map_err(err)?;
    Ok(AoBaked {
        vertex,
        shadow,
        size: lightmap,
        seconds,
    })
}
