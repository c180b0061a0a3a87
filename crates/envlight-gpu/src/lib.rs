//! envlight-gpu: the GPU back end, with wgpu and WGSL, so that one shader source runs on Vulkan,
//! Metal, DX12, desktop GL, WebGPU and WebGL2.
//!
//! - [`context`]: adapter selection with a report of what was picked and why.
//! - [`convolve`]: the exact radiance convolution of paper §3.2 as the paper does it (a fragment
//!   shader per output pixel, one render target per lobe, tiled) and as a compute shader; the CPU
//!   kernel's contract ([`envlight_convolve::ConvolveOptions`] in, [`envlight_convolve::Convolved`] out).
//! - [`capture`]: the capture merge of §3.1 (Robertson's Σ w·t·f⁻¹(z), Σ w·t²) per frame as a
//!   compute pass, with the CPU merge's footprint rule, read back into
//!   [`envlight_capture::Accumulator`] for finishing.
//!
//! Units are those of the CPU crates: radiance in the input's units, solid angles in steradians,
//! exposure in seconds.

#![warn(missing_docs)]

pub mod capture;
pub mod context;
pub mod convolve;
#[cfg(target_arch = "wasm32")]
pub mod web;

pub use context::{AdapterReport, GpuContext, GpuOptions};
pub use convolve::{GpuConvolveOptions, GpuReport, Variant};

/// Errors of the GPU back end.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No usable adapter.
    #[error("no usable GPU adapter: {0}")]
    NoAdapter(String),
    /// Device creation failed, the device was lost, or a validation error occurred.
    #[error("GPU device error: {0}")]
    Device(String),
    /// The adapter cannot do what was asked (limits, missing compute).
    #[error("not supported on this GPU: {0}")]
    Unsupported(String),
    /// Invalid options.
    #[error("{0}")]
    Invalid(String),
    /// Interrupted through the cancel flag.
    #[error("cancelled")]
    Cancelled,
}
