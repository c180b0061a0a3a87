//! Adapter and device selection, with a report of what was picked and why.
//!
//! Native: every adapter wgpu finds (Vulkan, Metal, DX12, GL; `WGPU_BACKEND` narrows them) is ranked
//! by kind — discrete GPU, integrated GPU, virtual GPU, then CPU rasterisers such as lavapipe — then by
//! back end (Vulkan/Metal/DX12 before GL; GL is only probed when the others offer no adapter). `ENVLIGHT_GPU` (or [`GpuOptions::adapter`]) picks by name
//! substring instead. The device is requested with the adapter's own limits: the default WebGPU limits
//! allow only 32 bytes of colour attachments per sample (2 × Rgba32Float), most adapters offer more.

use crate::GpuError;
use serde::Serialize;
use std::sync::{Arc, Mutex};

/// What to ask for.
#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    /// Pick the adapter whose name contains this (case-insensitive); `ENVLIGHT_GPU` when `None`.
    pub adapter: Option<String>,
    /// Allow CPU rasterisers (lavapipe, llvmpipe, SwiftShader, WARP). Default: yes, ranked last.
    pub deny_cpu: bool,
}

/// One adapter that was considered.
#[derive(Clone, Debug, Serialize)]
pub struct AdapterSummary {
    /// Adapter name.
    pub name: String,
    /// Back end (Vulkan, Metal, Dx12, Gl, BrowserWebGpu).
    pub backend: String,
    /// Discrete, integrated, virtual, CPU or other.
    pub device_type: String,
    /// Driver and version.
    pub driver: String,
}

/// What was picked and why, and what it can do.
#[derive(Clone, Debug, Serialize)]
pub struct AdapterReport {
    /// The adapter in use.
    pub chosen: AdapterSummary,
    /// Why it was chosen.
    pub reason: String,
    /// Every adapter found.
    pub candidates: Vec<AdapterSummary>,
    /// Compute shaders available (false on WebGL2).
    pub compute: bool,
    /// Rgba32Float render targets available (the render variant needs them; WebGL2 without
    /// EXT_color_buffer_float, e.g. iOS, has none).
    pub float_targets: bool,
    /// Colour attachments per render pass.
    pub max_color_attachments: u32,
    /// Bytes of colour attachments per sample.
    pub max_color_attachment_bytes_per_sample: u32,
    /// Largest 2D texture side.
    pub max_texture_dimension_2d: u32,
    /// Largest storage buffer binding, bytes (0 without compute).
    pub max_storage_buffer_binding_size: u64,
    /// True for CPU rasterisers: timings are of a CPU, not a GPU.
    pub is_cpu: bool,
}

impl AdapterReport {
    /// One line: name, back end, kind.
    pub fn headline(&self) -> String {
        format!(
            "{} ({}, {}{})",
            self.chosen.name,
            self.chosen.backend,
            self.chosen.device_type,
            if self.is_cpu {
                ", a software rasteriser on the CPU"
            } else {
                ""
            }
        )
    }
}

/// A device and queue with the report, and the first device error seen (validation, lost device).
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Selection report.
    pub report: AdapterReport,
    errors: Arc<Mutex<Option<String>>>,
    auto: Mutex<Option<(crate::Variant, Option<String>)>>,
    // The web GL back end's context belongs to its canvas surface.
    _surface: Option<wgpu::Surface<'static>>,
}

pub(crate) fn summary(info: &wgpu::AdapterInfo) -> AdapterSummary {
    AdapterSummary {
        name: info.name.clone(),
        backend: format!("{:?}", info.backend),
        device_type: match info.device_type {
            wgpu::DeviceType::DiscreteGpu => "discrete GPU",
            wgpu::DeviceType::IntegratedGpu => "integrated GPU",
            wgpu::DeviceType::VirtualGpu => "virtual GPU",
            wgpu::DeviceType::Cpu => "CPU",
            wgpu::DeviceType::Other => "other",
        }
        .into(),
        driver: format!("{} {}", info.driver, info.driver_info)
            .trim()
            .into(),
    }
}

#[cfg(not(target_arch = "wasm32"))]
fn rank(info: &wgpu::AdapterInfo) -> (u32, u32) {
    let kind = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 4,
        wgpu::DeviceType::IntegratedGpu => 3,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 1,
        wgpu::DeviceType::Other => 0,
    };
    let backend = match info.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 2,
        wgpu::Backend::BrowserWebGpu => 2,
        wgpu::Backend::Gl => 1,
        _ => 0,
    };
    (kind, backend)
}

impl GpuContext {
    /// Picks an adapter and opens a device (blocking; native only).
    #[cfg(feature = "native")]
    pub fn new(opts: &GpuOptions) -> Result<GpuContext, GpuError> {
        pollster::block_on(Self::new_async(opts))
    }

    /// Picks an adapter among all native back ends and opens a device.
    #[cfg(not(target_arch = "wasm32"))]
    pub async fn new_async(opts: &GpuOptions) -> Result<GpuContext, GpuError> {
        // GL only where Vulkan/Metal/DX12 offer no adapter at all (or WGPU_BACKEND asks for it):
        // creating a GL instance initialises EGL, which is slow and noisy on headless machines.
        let from_env = std::env::var_os("WGPU_BACKEND").is_some();
        let instance_for = |backends: wgpu::Backends| {
            let mut d = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
            if !from_env {
                d.backends = backends;
            }
            wgpu::Instance::new(d)
        };
        let mut adapters = instance_for(wgpu::Backends::PRIMARY)
            .enumerate_adapters(wgpu::Backends::all())
            .await;
        if adapters.is_empty() && !from_env {
            adapters = instance_for(wgpu::Backends::GL)
                .enumerate_adapters(wgpu::Backends::all())
                .await;
        }
        let infos: Vec<wgpu::AdapterInfo> = adapters.iter().map(|a| a.get_info()).collect();
        let candidates: Vec<AdapterSummary> = infos.iter().map(summary).collect();
        let wanted = opts
            .adapter
            .clone()
            .or_else(|| std::env::var("ENVLIGHT_GPU").ok())
            .filter(|s| !s.is_empty());
        let usable = |i: usize| !(opts.deny_cpu && infos[i].device_type == wgpu::DeviceType::Cpu);
        let (index, reason) = if let Some(w) = &wanted {
            let w = w.to_lowercase();
            let i = (0..infos.len())
                .filter(|&i| usable(i) && infos[i].name.to_lowercase().contains(&w))
                .max_by_key(|&i| rank(&infos[i]))
                .ok_or_else(|| {
                    GpuError::NoAdapter(format!(
                        "no adapter's name contains {w:?} (found: {})",
                        names(&candidates)
                    ))
                })?;
            (i, format!("its name contains {w:?} (ENVLIGHT_GPU / --gpu)"))
        } else {
            let i = (0..infos.len())
                .filter(|&i| usable(i))
                .max_by_key(|&i| rank(&infos[i]))
                .ok_or_else(|| {
                    GpuError::NoAdapter(if infos.is_empty() {
                        "wgpu found no adapter (no Vulkan, Metal, DX12 or GL driver; on Debian `apt-get install mesa-vulkan-drivers` gives lavapipe)".into()
                    } else {
                        format!("only CPU rasterisers were found ({})", names(&candidates))
                    })
                })?;
            let n = infos.len();
            (
                i,
                format!(
                    "best of {n} adapter{}: discrete > integrated > virtual > CPU, then Vulkan/Metal/DX12 > GL",
                    if n == 1 { "" } else { "s" }
                ),
            )
        };
        let adapter = adapters.into_iter().nth(index).expect("index in range");
        Self::open(adapter, candidates, reason).await
    }

    /// Opens a device on a given adapter (the web app requests its adapter from a canvas surface).
    pub async fn open(
        adapter: wgpu::Adapter,
        candidates: Vec<AdapterSummary>,
        reason: String,
    ) -> Result<GpuContext, GpuError> {
        let info = adapter.get_info();
        let limits = adapter.limits();
        let compute = adapter
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
            && limits.max_storage_buffers_per_shader_stage >= 4
            && limits.max_compute_invocations_per_workgroup >= 64;
        // On downlevel back ends (GL, WebGL2) Rgba32Float render targets are an adapter-specific
        // format feature (EXT_color_buffer_float), only usable when this feature is requested.
        let required_features =
            adapter.features() & wgpu::Features::TEXTURE_ADAPTER_SPECIFIC_FORMAT_FEATURES;
        let float_targets = adapter
            .get_texture_format_features(wgpu::TextureFormat::Rgba32Float)
            .allowed_usages
            .contains(wgpu::TextureUsages::RENDER_ATTACHMENT);
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("envlight"),
                required_features,
                required_limits: limits.clone(),
                ..Default::default()
            })
            .await
            .map_err(|e| GpuError::Device(format!("{}: {e}", info.name)))?;
        let errors = Arc::new(Mutex::new(None::<String>));
        let e2 = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut g = e2.lock().unwrap_or_else(|p| p.into_inner());
            g.get_or_insert_with(|| e.to_string());
        }));
        let e3 = errors.clone();
        device.set_device_lost_callback(move |reason, msg| {
            let mut g = e3.lock().unwrap_or_else(|p| p.into_inner());
            g.get_or_insert_with(|| format!("device lost ({reason:?}): {msg}"));
        });
        let report = AdapterReport {
            chosen: summary(&info),
            reason,
            candidates,
            compute,
            float_targets,
            max_color_attachments: limits.max_color_attachments,
            max_color_attachment_bytes_per_sample: limits.max_color_attachment_bytes_per_sample,
            max_texture_dimension_2d: limits.max_texture_dimension_2d,
            max_storage_buffer_binding_size: if compute {
                limits.max_storage_buffer_binding_size
            } else {
                0
            },
            is_cpu: info.device_type == wgpu::DeviceType::Cpu,
        };
        Ok(GpuContext {
            device,
            queue,
            report,
            errors,
            auto: Mutex::new(None),
            _surface: None,
        })
    }

    #[cfg(target_arch = "wasm32")]
    pub(crate) fn keep_alive(&mut self, s: Option<wgpu::Surface<'static>>) {
        self._surface = s;
    }

    pub(crate) fn auto_cache(&self) -> Option<(crate::Variant, Option<String>)> {
        self.auto.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    pub(crate) fn set_auto_cache(&self, v: (crate::Variant, Option<String>)) {
        *self.auto.lock().unwrap_or_else(|p| p.into_inner()) = Some(v);
    }

    /// The first device error since the last call, as an error.
    pub fn check(&self) -> Result<(), GpuError> {
        let mut g = self.errors.lock().unwrap_or_else(|p| p.into_inner());
        match g.take() {
            Some(m) => Err(GpuError::Device(format!(
                "{}: {m}",
                self.report.chosen.name
            ))),
            None => Ok(()),
        }
    }

    /// Waits until the queue is idle (native: blocks; web: polls between short sleeps).
    pub async fn wait_idle(&self) -> Result<(), GpuError> {
        let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let d2 = done.clone();
        self.queue
            .on_submitted_work_done(move || d2.store(true, std::sync::atomic::Ordering::Release));
        self.wait_for(&done).await
    }

    /// Polls the device until `flag` is set by a callback.
    pub(crate) async fn wait_for(
        &self,
        flag: &std::sync::atomic::AtomicBool,
    ) -> Result<(), GpuError> {
        use std::sync::atomic::Ordering;
        #[cfg(not(target_arch = "wasm32"))]
        {
            while !flag.load(Ordering::Acquire) {
                self.device
                    .poll(wgpu::PollType::wait_indefinitely())
                    .map_err(|e| GpuError::Device(format!("{}: {e}", self.report.chosen.name)))?;
                self.check()?;
            }
        }
        #[cfg(target_arch = "wasm32")]
        {
            // WebGPU runs callbacks from the event loop; wgpu's GL back end needs polling.
            while !flag.load(Ordering::Acquire) {
                let _ = self.device.poll(wgpu::PollType::Poll);
                if flag.load(Ordering::Acquire) {
                    break;
                }
                crate::web::sleep_ms(1).await;
                self.check()?;
            }
        }
        self.check()
    }
}

#[cfg(not(target_arch = "wasm32"))]
fn names(c: &[AdapterSummary]) -> String {
    c.iter()
        .map(|a| format!("{} [{}]", a.name, a.backend))
        .collect::<Vec<_>>()
        .join(", ")
}
