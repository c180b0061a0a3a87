//! Browser helpers: a timer to yield to the event loop while wgpu's GL back end is polled.

use wasm_bindgen::prelude::*;

#[wasm_bindgen]
extern "C" {
    // The global setTimeout exists in windows and workers alike.
    #[wasm_bindgen(js_name = setTimeout)]
    fn set_timeout(cb: &js_sys::Function, ms: i32) -> JsValue;
}

/// Resolves after about `ms` milliseconds.
pub(crate) async fn sleep_ms(ms: i32) {
    let p = js_sys::Promise::new(&mut |resolve, _| {
        let _ = set_timeout(&resolve, ms);
    });
    let _ = wasm_bindgen_futures::JsFuture::from(p).await;
}

/// The display handle wgpu's GL back end needs on the web (it borrows nothing).
#[derive(Debug)]
struct WebDisplay;

impl raw_window_handle::HasDisplayHandle for WebDisplay {
    fn display_handle(
        &self,
    ) -> Result<raw_window_handle::DisplayHandle<'_>, raw_window_handle::HandleError> {
        Ok(raw_window_handle::DisplayHandle::web())
    }
}

/// Which browser API to drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WebBackend {
    /// WebGPU (compute and render variants).
    WebGpu,
    /// WebGL2 through wgpu's GL back end (render variant only; needs EXT_color_buffer_float).
    WebGl2,
}

impl crate::GpuContext {
    /// Opens a device in the browser (window or worker) on `backend`.
    pub async fn new_web(backend: WebBackend) -> Result<crate::GpuContext, crate::GpuError> {
        use crate::GpuError;
        let (adapter, surface) = match backend {
            WebBackend::WebGpu => {
                let mut d = wgpu::InstanceDescriptor::new_without_display_handle();
                d.backends = wgpu::Backends::BROWSER_WEBGPU;
                let instance = wgpu::Instance::new(d);
                let a = instance
                    .request_adapter(&wgpu::RequestAdapterOptions {
                        power_preference: wgpu::PowerPreference::HighPerformance,
                        ..Default::default()
                    })
                    .await
                    .map_err(|_| {
                        GpuError::NoAdapter(
                            "WebGPU: the browser offers no adapter (WebGPU is off or unsupported here)"
                                .into(),
                        )
                    })?;
                (a, None)
            }
            WebBackend::WebGl2 => {
                let mut d = wgpu::InstanceDescriptor::new_with_display_handle(Box::new(WebDisplay));
                d.backends = wgpu::Backends::GL;
                let instance = wgpu::Instance::new(d);
                // An adapter on the GL back end comes from a context, which comes from a canvas.
                let canvas = web_sys::OffscreenCanvas::new(1, 1).map_err(|e| {
                    GpuError::NoAdapter(format!("WebGL2: no OffscreenCanvas: {e:?}"))
                })?;
                let surface = instance
                    .create_surface(wgpu::SurfaceTarget::OffscreenCanvas(canvas))
                    .map_err(|e| GpuError::NoAdapter(format!("WebGL2: {e}")))?;
                let a = instance
                    .request_adapter(&wgpu::RequestAdapterOptions {
                        compatible_surface: Some(&surface),
                        ..Default::default()
                    })
                    .await
                    .map_err(|e| GpuError::NoAdapter(format!("WebGL2: {e}")))?;
                (a, Some(surface))
            }
        };
        let info = adapter.get_info();
        let summary = crate::context::summary(&info);
        let mut ctx = crate::GpuContext::open(
            adapter,
            vec![summary],
            format!("{backend:?} requested by the page"),
        )
        .await?;
        ctx.keep_alive(surface);
        Ok(ctx)
    }
}

/// The fast method (issue 13) on WebGPU or WebGL2: `opts` with [`Method::Fast`], its tolerance and
/// spot check. The CPU stages (plan, harmonic lobes, spot check) run on the calling thread — call it
/// from a worker; the exact lobes (irradiance, s ≤ 100 the harmonics do not serve) run on `ctx`
/// with `variant` (WebGL2: render). Yields to the event loop before the stages. `progress(done,
/// total)` as [`crate::convolve::FAST_STEPS`] says: it moves during the CPU's stages too.
///
/// [`Method::Fast`]: envlight_convolve::Method::Fast
pub async fn convolve_fast(
    ctx: &crate::GpuContext,
    map: &envlight_core::EnvMap,
    opts: &envlight_convolve::ConvolveOptions,
    variant: crate::Variant,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &std::sync::atomic::AtomicBool,
) -> Result<(envlight_convolve::Convolved, crate::GpuReport), crate::GpuError> {
    let mut o = opts.clone();
    o.method = envlight_convolve::Method::Fast;
    sleep_ms(0).await;
    let g = crate::GpuConvolveOptions {
        variant,
        ..Default::default()
    };
    crate::convolve::convolve_fast_sync(ctx, map, &o, &g, progress, cancel).await
}
