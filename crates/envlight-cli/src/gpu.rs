//! `--backend auto|gpu|cpu` for the convolution: picks the device, runs it with a progress bar and
//! Ctrl-C, and falls back to the CPU kernel (with a message) where auto finds no usable GPU.

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use envlight_convolve::{ConvolveOptions, Convolved, Method};
use envlight_core::EnvMap;
use envlight_gpu::{GpuContext, GpuConvolveOptions, GpuError, GpuOptions, GpuReport, Variant};

/// Where the convolution runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// A hardware GPU if wgpu finds one (software rasterisers are slower than the CPU kernel and
    /// are skipped), else the CPU.
    Auto,
    /// Any GPU adapter, software rasterisers included; fails if there is none.
    Gpu,
    /// The CPU kernel (SIMD, all cores).
    Cpu,
}

/// GPU variant.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum VariantArg {
    /// Compute where available and faster in a short calibration, else render.
    Auto,
    /// Fragment shader, one render target per lobe (the paper's method; WebGL2 too).
    Render,
    /// Compute shader.
    Compute,
}

/// Device options shared by `convolve` and `bench`.
#[derive(Args, Clone, Debug)]
pub struct GpuArgs {
    /// Where to convolve.
    #[arg(long, value_enum, default_value = "auto")]
    pub backend: BackendArg,
    /// Pick the GPU adapter whose name contains this (also ENVLIGHT_GPU).
    #[arg(long)]
    pub gpu: Option<String>,
    /// GPU variant.
    #[arg(long, value_enum, default_value = "auto")]
    pub gpu_variant: VariantArg,
    /// GPU output tile side in pixels.
    #[arg(long, default_value_t = 128)]
    pub gpu_tile: u32,
}

impl GpuArgs {
    /// The GPU options these arguments ask for.
    pub fn options(&self) -> GpuConvolveOptions {
        GpuConvolveOptions {
            variant: match self.gpu_variant {
                VariantArg::Auto => Variant::Auto,
                VariantArg::Render => Variant::Render,
                VariantArg::Compute => Variant::Compute,
            },
            tile: self.gpu_tile,
            ..Default::default()
        }
    }
}

/// The device picked for a run.
pub enum Device {
    /// The CPU kernel.
    Cpu,
    /// A GPU.
    Gpu(Box<GpuContext>),
}

/// Opens the device `args` asks for. `auto` falls back to the CPU with a message; `gpu` fails.
pub fn open(args: &GpuArgs, method: Method, quiet: bool) -> Result<Device> {
    if args.backend == BackendArg::Cpu {
        return Ok(Device::Cpu);
    }
    if method == Method::Reference {
        if args.backend == BackendArg::Gpu {
            bail!("--method reference is the CPU's f64 oracle; it has no GPU version (drop --backend gpu)");
        }
        return Ok(Device::Cpu);
    }
    // Fast on auto stays on the CPU: its GPU form (the CPU's plan and harmonics, the exact kernel
    // for the rest) is only faster where the GPU's brute force beats the CPU's tree, not measured
    // on hardware yet. --backend gpu asks for it explicitly.
    if method == Method::Fast && args.backend == BackendArg::Auto {
        return Ok(Device::Cpu);
    }
    let opts = GpuOptions {
        adapter: args.gpu.clone(),
        deny_cpu: args.backend == BackendArg::Auto,
    };
    match GpuContext::new(&opts) {
        Ok(ctx) => {
            if !quiet {
                eprintln!(
                    "envlight: GPU {} — {}",
                    ctx.report.headline(),
                    ctx.report.reason
                );
            }
            Ok(Device::Gpu(Box::new(ctx)))
        }
        Err(e) if args.backend == BackendArg::Auto => {
            eprintln!("envlight: {e}; convolving on the CPU (--backend gpu uses a software rasteriser, --backend cpu skips this check)");
            Ok(Device::Cpu)
        }
        Err(e) => Err(e.into()),
    }
}

/// Convolves on `device`; an auto-picked GPU that cannot do the job falls back to the CPU.
pub fn convolve(
    device: &Device,
    args: &GpuArgs,
    input: &EnvMap,
    opts: &ConvolveOptions,
    quiet: bool,
) -> Result<(Convolved, Option<GpuReport>)> {
    let Device::Gpu(ctx) = device else {
        return Ok((crate::run_convolution(input, opts, quiet)?, None));
    };
    let unit = if opts.method == envlight_convolve::Method::Fast {
        "steps (plan, GPU passes, spot check)"
    } else {
        "tile passes"
    };
    let pb = crate::progress_bar(quiet, "convolving on the GPU", unit);
    let res = envlight_gpu::convolve::convolve(
        ctx,
        input,
        opts,
        &args.options(),
        &|done, total| {
            pb.set_length(total as u64);
            pb.set_position(done as u64);
        },
        &crate::CANCEL,
    );
    pb.finish_and_clear();
    match res {
        Ok((c, r)) => Ok((c, Some(r))),
        Err(GpuError::Cancelled) => bail!("cancelled"),
        Err(e @ (GpuError::Unsupported(_) | GpuError::Device(_)))
            if args.backend == BackendArg::Auto =>
        {
            eprintln!("envlight: {e}; convolving on the CPU instead");
            Ok((crate::run_convolution(input, opts, quiet)?, None))
        }
        Err(e) => Err(e.into()),
    }
}
