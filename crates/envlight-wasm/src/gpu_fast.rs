//! `Gpu.convolveFast`: the fast method (issue 13) on WebGPU or WebGL2 — the CPU's plan, harmonic
//! lobes and spot check on this thread (call it from a worker), the exact lobes on the GPU
//! (`envlight_gpu::web::convolve_fast`). A child of `bindings` (it reads `Gpu`'s context); declared
//! there with `#[path = "gpu_fast.rs"] mod gpu_fast;`.

use super::{err, maps_of, Cancel, Gpu, Map};
use crate::core;
use wasm_bindgen::prelude::*;

#[wasm_bindgen]
impl Gpu {
    /// As `convolve`, with the fast method: `tolerance` (|fast − exact| / (|exact| + 0.01·mean),
    /// 5e-5…0.5; 1e-4 when absent) and `spotCheck` pixels checked against the exact sum (256 when
    /// absent; a check above the tolerance rejects). Resolves to `Maps` whose `mapsJson()` holds
    /// the per-lobe plan, bounds and spot check. `progress(done, total, stage)`: one increasing
    /// sequence to (total, total), `stage` "cpu" (plan, harmonics), "gpu" (the exact lobes'
    /// passes) or "finish" (spot check, report).
    #[allow(clippy::too_many_arguments)]
    #[wasm_bindgen(js_name = convolveFast)]
    pub fn convolve_fast(
        &self,
        map: &Map,
        out_layout: &str,
        out_size: usize,
        shininess: Vec<f64>,
        variant: &str,
        tolerance: Option<f64>,
        spot_check: Option<usize>,
        progress: Option<js_sys::Function>,
        cancel: Option<Cancel>,
    ) -> Result<js_sys::Promise, JsError> {
        let o = core::options(out_layout, out_size, &shininess).map_err(err)?;
        let mut o = core::with_method(o, "fast").map_err(err)?;
        if let Some(t) = tolerance {
            o.tolerance = t;
        }
        if let Some(k) = spot_check {
            o.spot_check = k;
        }
        let variant = super::variant_of(variant)?;
        let ctx = self.ctx.clone();
        let input = map.map.clone();
        let flag = cancel.map(|c| c.flag).unwrap_or_default();
        Ok(wasm_bindgen_futures::future_to_promise(async move {
            // The CPU's stages want a `Sync` callback; wasm32 without threads has one thread, so
            // the JS function is only ever called from it.
            struct OneThread(Option<js_sys::Function>);
            unsafe impl Sync for OneThread {}
            let progress = OneThread(progress);
            let cb = |d: usize, t: usize| {
                if let Some(f) = &progress.0 {
                    let _ = f.call3(
                        &JsValue::NULL,
                        &JsValue::from(d as u32),
                        &JsValue::from(t as u32),
                        &JsValue::from_str(stage_of(d)),
                    );
                }
            };
            let (c, r) = envlight_gpu::web::convolve_fast(&ctx, &input, &o, variant, &cb, &flag)
                .await
                .map_err(|e| JsValue::from(JsError::new(&e.to_string())))?;
            let gpu = serde_json::to_value(&r).ok();
            Ok(JsValue::from(maps_of(c, "gpu", gpu)))
        }))
    }
}

/// The part of the fast method's progress `done` (of `FAST_STEPS`) belongs to.
fn stage_of(done: usize) -> &'static str {
    use envlight_gpu::convolve::{FAST_GPU_END, FAST_PLAN_END};
    if done <= FAST_PLAN_END {
        "cpu"
    } else if done <= FAST_GPU_END {
        "gpu"
    } else {
        "finish"
    }
}
