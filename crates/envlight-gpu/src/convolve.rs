//! The exact radiance convolution (paper §3.2, Eq. 1–4) on a GPU, with the CPU kernel's contract:
//! same inputs ([`ConvolveOptions`]), same quadrature nodes (every input pixel with its exact solid
//! angle, k×k with supersampling), same outputs ([`Convolved`]; units of the input's radiance).
//!
//! Two variants drive one set of node data:
//! - **render** (the paper's method; the only one on WebGL2): a full-screen pass per output tile and
//!   input chunk, one fragment per output pixel, one Rgba32Float colour attachment per lobe — as many
//!   lobes per pass as `max_color_attachments` and `max_color_attachment_bytes_per_sample` (16 bytes
//!   each) allow, more lobes in further passes. Chunks accumulate by ping-pong between two texture
//!   sets, so no float blending is needed.
//! - **compute**: one invocation per output pixel, input nodes staged through workgroup memory, all
//!   lobes of a pass (up to 12) in registers, totals in a storage buffer.
//!
//! Work per submission is bounded: a submission holds at most `pairs_per_submit` lobe-pair
//! evaluations (output pixels × lobes × nodes), initially 2²⁶ ≈ 6.7·10⁷ — about 70 ms at 10⁹
//! lobe-pairs/s, a low estimate for a phone GPU (a Mali-G710 or Adreno 640 does ~0.3–1 TFLOPS; a
//! lobe pair is ~8 flops with two transcendentals), which keeps draws clear of the watchdogs that
//! kill long GPU work. After each submission the budget is rescaled towards `target_ms` from the
//! measured rate (native only; the browser keeps the initial budget), so a desktop GPU soon runs
//! large chunks. The exact hemisphere cull of the CPU kernel is applied per output tile on the CPU:
//! input chunks whose cone lies entirely more than 90° from the tile's cone are not drawn.
//!
//! [`Method::Fast`] (issue 13) runs the CPU's plan and its O(N_in + N_out) harmonic lobes, and gives
//! the lobes the CPU would sum by its tree, a cap or directly (irradiance, s ≤ 100 that harmonics do
//! not serve) to this kernel — exact, so within any tolerance; the CPU's spot check (its exact
//! kernel at K seeded pixels) and per-lobe bounds make up the report, as on the CPU.

use crate::context::GpuContext;
use crate::GpuError;
use envlight_convolve::nodes::{tiled_order, InputNodes, OutputBlocks};
use envlight_convolve::{
    input_nodes, lobes_of, maps_from_sums, per_second, quadrature_of, ConvolveOptions, Convolved,
    Method, Report,
};
use envlight_core::{EnvMap, Lobe};
use serde::Serialize;
use std::sync::atomic::AtomicBool;

const COMMON: &str = include_str!("shaders/common.wgsl");
const RENDER: &str = include_str!("shaders/convolve_render.wgsl");
const COMPUTE: &str = include_str!("shaders/convolve_compute.wgsl");

/// Most lobes of one pass in compute (the uniform block holds 12 exponents).
pub const MAX_COMPUTE_LOBES: u32 = 12;
/// Most colour attachments the render variant uses per pass.
pub const MAX_RENDER_LOBES: u32 = 8;
/// Draws or dispatches per submission at most (one uniform slot each).
const SLOTS: usize = 512;

/// Which GPU variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Compute where the adapter has it and a short calibration finds it faster; render otherwise.
    Auto,
    /// Fragment shader with one colour attachment per lobe (the paper's method; WebGL2 too).
    Render,
    /// Compute shader with workgroup-staged inputs.
    Compute,
}

impl Variant {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Auto => "auto",
            Variant::Render => "render",
            Variant::Compute => "compute",
        }
    }
}

/// GPU-specific options.
#[derive(Clone, Debug)]
pub struct GpuConvolveOptions {
    /// Variant to run.
    pub variant: Variant,
    /// Output tile side in pixels (the render targets are this size).
    pub tile: u32,
    /// Cap on lobes per pass (None: as many as the adapter's limits allow).
    pub max_lobes_per_pass: Option<u32>,
    /// Initial lobe-pair budget of one submission.
    pub pairs_per_submit: f64,
    /// Rescale the budget so a submission takes about this long (ms; 0 keeps it fixed).
    pub target_ms: f64,
}

impl Default for GpuConvolveOptions {
    fn default() -> Self {
        GpuConvolveOptions {
            variant: Variant::Auto,
            tile: 128,
            max_lobes_per_pass: None,
            pairs_per_submit: (1u64 << 26) as f64,
            target_ms: 50.0,
        }
    }
}

/// What the GPU run did.
#[derive(Clone, Debug, Serialize)]
pub struct GpuReport {
    /// Adapter headline.
    pub adapter: String,
    /// Variant that ran.
    pub variant: Variant,
    /// How auto chose (calibration timings), if it did.
    pub auto_choice: Option<String>,
    /// Lobes per pass.
    pub lobes_per_pass: u32,
    /// Passes per output tile (lobe groups).
    pub passes: usize,
    /// Output tiles with at least one valid pixel.
    pub tiles: usize,
    /// Draws (render) or dispatches (compute).
    pub draws: usize,
    /// Queue submissions.
    pub submissions: usize,
    /// Longest measured submission, ms.
    pub longest_submission_ms: f64,
    /// Lobe-pair budget per submission at the end (after rescaling).
    pub final_pairs_per_submit: f64,
}

fn now_ms() -> f64 {
    #[cfg(not(target_arch = "wasm32"))]
    {
        use std::sync::OnceLock;
        static T0: OnceLock<std::time::Instant> = OnceLock::new();
        T0.get_or_init(std::time::Instant::now)
            .elapsed()
            .as_secs_f64()
            * 1e3
    }
    #[cfg(target_arch = "wasm32")]
    {
        js_sys::Date::now()
    }
}

fn wgsl_f32(x: f32) -> String {
    // `{:?}` always writes a decimal point or an exponent: a valid WGSL float literal.
    format!("{x:?}")
}

/// The common WGSL with `exps` (the lobes of one pass) written in, one statement per lobe.
fn common_for(exps: &[f32]) -> String {
    let mut s = String::new();
    for line in COMMON.lines() {
        if line.starts_with("const LOBES") {
            s += &format!("const LOBES: u32 = {}u;\n", exps.len());
        } else if line.ends_with("// @LOBES") {
            for (k, &e) in exps.iter().enumerate() {
                if e == 1.0 {
                    s += &format!("        (*part)[{k}] += c * lw;\n");
                } else {
                    s += &format!(
                        "        (*part)[{k}] += exp2(max({} * lc, -126.0)) * lw;\n",
                        wgsl_f32(e)
                    );
                }
            }
        } else {
            s += line;
            s.push('\n');
        }
    }
    s
}

/// WGSL of the render variant for the lobes `exps` of one pass (one attachment and one
/// previous-total texture each).
pub fn render_shader(exps: &[f32]) -> String {
    let k = exps.len();
    let mut s = common_for(exps);
    for line in RENDER.lines() {
        if line.ends_with("// @PREV") {
            for i in 0..k {
                s += &format!(
                    "@group(0) @binding({}) var prev{i}: texture_2d<f32>;\n",
                    4 + i
                );
            }
        } else if line.ends_with("// @OUT") {
            for i in 0..k {
                s += &format!("    @location({i}) l{i}: vec4<f32>,\n");
            }
        } else if line.ends_with("// @STORE") {
            for i in 0..k {
                s +=
                    &format!("    o.l{i} = textureLoad(prev{i}, p, 0) + vec4<f32>(s[{i}], 0.0);\n");
            }
        } else {
            s += line;
            s.push('\n');
        }
    }
    s
}

/// WGSL of the compute variant for the lobes `exps` of one pass.
pub fn compute_shader(exps: &[f32]) -> String {
    format!("{}\n{COMPUTE}", common_for(exps))
}

/// Lobes per pass the render variant can use on this device.
pub fn render_lobes_per_pass(ctx: &GpuContext) -> u32 {
    let l = ctx.device.limits();
    l.max_color_attachments
        .min(l.max_color_attachment_bytes_per_sample / 16)
        .min(MAX_RENDER_LOBES)
}

/// Convolves on the GPU (blocking; native only).
#[cfg(feature = "native")]
pub fn convolve(
    ctx: &GpuContext,
    map: &EnvMap,
    opts: &ConvolveOptions,
    gopts: &GpuConvolveOptions,
    progress: &dyn Fn(usize, usize),
    cancel: &AtomicBool,
) -> Result<(Convolved, GpuReport), GpuError> {
    pollster::block_on(convolve_async(ctx, map, opts, gopts, progress, cancel))
}

/// Convolves on the GPU: the CPU kernel's contract, `progress(done, total)` per finished tile pass,
/// `cancel` checked between submissions.
pub async fn convolve_async(
    ctx: &GpuContext,
    map: &EnvMap,
    opts: &ConvolveOptions,
    gopts: &GpuConvolveOptions,
    progress: &dyn Fn(usize, usize),
    cancel: &AtomicBool,
) -> Result<(Convolved, GpuReport), GpuError> {
    opts.validate()
        .map_err(|e| GpuError::Invalid(e.to_string()))?;
    if !(16..=4096).contains(&gopts.tile) {
        return Err(GpuError::Invalid(format!(
            "tile {} is outside 16..=4096",
            gopts.tile
        )));
    }
    match opts.method {
        Method::Exact => {}
        Method::Fast => return convolve_fast(ctx, map, opts, gopts, progress, cancel).await,
        Method::Reference => {
            return Err(GpuError::Invalid(
                "the GPU back end runs the exact f32 kernel and the fast method; the f64 reference is CPU-only".into(),
            ))
        }
    }
    let t0 = now_ms();
    let (variant, auto_choice) = choose_variant(ctx, gopts, opts.shininess.len() + 1).await?;
    let nodes = input_nodes(map, opts.supersample, 256);
    let lobes = lobes_of(&opts.shininess);
    let mut run = Run::new(ctx, &nodes, opts, gopts, variant, &lobes)?;
    let t_kernel = now_ms();
    let sums = run.execute(progress, cancel).await?;
    let kernel_seconds = (now_ms() - t_kernel) / 1e3;
    let maps = maps_from_sums(opts.output, &lobes, |k, p| {
        let v = sums[k][p];
        [v[0] as f64, v[1] as f64, v[2] as f64]
    });
    let quadrature = quadrature_of(&nodes, map.shape(), opts, cancel)
        .map_err(|e| GpuError::Invalid(e.to_string()))?;
    let wall_seconds = (now_ms() - t0) / 1e3;
    let output_pixels = run.valid_outputs;
    let lobe_pairs = nodes.valid_pixels as f64 * output_pixels as f64 * lobes.len() as f64;
    let report = Report {
        method: Method::Exact,
        isa: format!("gpu-{} on {}", variant.name(), ctx.report.chosen.name),
        threads: 1,
        input_pixels: nodes.valid_pixels,
        input_nodes: nodes.len(),
        output_pixels,
        lobes: lobes.len(),
        lobe_pairs,
        culled_fraction: run.culled_pairs / (run.total_pairs.max(1.0)),
        kernel_seconds,
        wall_seconds,
        lobe_pairs_per_second: per_second(lobe_pairs, wall_seconds),
        quadrature,
        fast: None,
    };
    let gpu = run.report(ctx, variant, auto_choice, lobes.len());
    Ok((Convolved { maps, report }, gpu))
}

/// The variant `gopts` asks for, checked against the adapter (auto: calibrated for `lobes`).
async fn choose_variant(
    ctx: &GpuContext,
    gopts: &GpuConvolveOptions,
    lobes: usize,
) -> Result<(Variant, Option<String>), GpuError> {
    let (variant, auto_choice) = match gopts.variant {
        Variant::Auto => pick_variant(ctx, lobes).await?,
        v => (v, None),
    };
    if variant == Variant::Render && !ctx.report.float_targets {
        return Err(GpuError::Unsupported(format!(
            "{} cannot render to Rgba32Float targets (no EXT_color_buffer_float?)",
            ctx.report.chosen.name
        )));
    }
    if variant == Variant::Compute && !ctx.report.compute {
        return Err(GpuError::Unsupported(format!(
            "{} has no compute shaders (WebGL2?): use the render variant",
            ctx.report.chosen.name
        )));
    }
    Ok((variant, auto_choice))
}

fn from_convolve(e: envlight_convolve::ConvolveError) -> GpuError {
    match e {
        envlight_convolve::ConvolveError::Cancelled => GpuError::Cancelled,
        e => GpuError::Invalid(e.to_string()),
    }
}

/// [`Method::Fast`]'s progress on a GPU: one stage, `progress(done, FAST_STEPS)` with `done`
/// increasing — the CPU's plan and harmonic lobes up to [`FAST_PLAN_END`], the GPU passes up to
/// [`FAST_GPU_END`] (a step per finished pass), the spot check and report the rest.
pub const FAST_STEPS: usize = 1000;
/// See [`FAST_STEPS`]: the CPU's stages (planning, harmonics, narrow f64 lobes) end here.
pub const FAST_PLAN_END: usize = 400;
/// See [`FAST_STEPS`]: the GPU passes end here.
pub const FAST_GPU_END: usize = 950;

/// `d` of `t` as a step of `lo..=hi`.
fn span(lo: usize, hi: usize, d: usize, t: usize) -> usize {
    lo + (hi - lo) * d.min(t) / t.max(1)
}

/// [`Method::Fast`]: the CPU's plan, harmonic transforms and narrow f64 lobes
/// ([`envlight_convolve::fast::gpu_api`]); the tree, cap and direct lobes by this exact kernel; the
/// CPU's spot check over all of it. Progress as [`FAST_STEPS`] says.
async fn convolve_fast(
    ctx: &GpuContext,
    map: &EnvMap,
    opts: &ConvolveOptions,
    gopts: &GpuConvolveOptions,
    progress: &dyn Fn(usize, usize),
    cancel: &AtomicBool,
) -> Result<(Convolved, GpuReport), GpuError> {
    let plan_progress = |d, t| progress(span(0, FAST_PLAN_END, d, t), FAST_STEPS);
    let job = plan_reporting(map, opts, &plan_progress, cancel).map_err(from_convolve)?;
    fast_on_gpu(ctx, map, opts, gopts, job, progress, cancel).await
}

/// [`convolve_fast`] for a `Sync` callback, which the CPU's stages call directly (from rayon's
/// threads where the convolve crate has them): the web's worker.
#[cfg(target_arch = "wasm32")]
pub(crate) async fn convolve_fast_sync(
    ctx: &GpuContext,
    map: &EnvMap,
    opts: &ConvolveOptions,
    gopts: &GpuConvolveOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<(Convolved, GpuReport), GpuError> {
    let plan_progress = |d, t| progress(span(0, FAST_PLAN_END, d, t), FAST_STEPS);
    let job =
        envlight_convolve::fast::gpu_api::plan_with_progress(map, opts, &plan_progress, cancel)
            .map_err(from_convolve)?;
    fast_on_gpu(ctx, map, opts, gopts, job, progress, cancel).await
}

/// The plan, its progress reported on this thread: the CPU's stages report from rayon's threads,
/// and `progress` (a Python or JS callback, not `Sync`) must not be called from those.
#[cfg(not(target_arch = "wasm32"))]
fn plan_reporting(
    map: &EnvMap,
    opts: &ConvolveOptions,
    progress: &dyn Fn(usize, usize),
    cancel: &AtomicBool,
) -> Result<envlight_convolve::fast::gpu_api::FastJob, envlight_convolve::ConvolveError> {
    use envlight_convolve::fast::gpu_api;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::scope(|s| {
        let planner = std::thread::Builder::new()
            .name("envlight-fast-plan".into())
            .stack_size(8 << 20)
            .spawn_scoped(s, move || {
                let send = |d, t| {
                    let _ = tx.send((d, t));
                };
                gpu_api::plan_with_progress(map, opts, &send, cancel)
            });
        let planner = match planner {
            Ok(h) => h,
            // No thread to be had: the plan here, its progress at the end.
            Err(_) => {
                let r = gpu_api::plan(map, opts, cancel);
                progress(gpu_api::PLAN_STEPS, gpu_api::PLAN_STEPS);
                return r;
            }
        };
        // Ends when the planner returns (its sender dropped).
        for (d, t) in rx {
            progress(d, t);
        }
        planner
            .join()
            .unwrap_or_else(|e| std::panic::resume_unwind(e))
    })
}

/// wasm32 has one thread: the plan here, its progress at the end (the web's worker calls
/// [`convolve_fast_sync`], whose plan reports as it goes).
#[cfg(target_arch = "wasm32")]
fn plan_reporting(
    map: &EnvMap,
    opts: &ConvolveOptions,
    progress: &dyn Fn(usize, usize),
    cancel: &AtomicBool,
) -> Result<envlight_convolve::fast::gpu_api::FastJob, envlight_convolve::ConvolveError> {
    use envlight_convolve::fast::gpu_api;
    let r = gpu_api::plan(map, opts, cancel);
    progress(gpu_api::PLAN_STEPS, gpu_api::PLAN_STEPS);
    r
}

/// The exact lobes of `job` on the GPU, then the CPU's spot check and report.
async fn fast_on_gpu(
    ctx: &GpuContext,
    map: &EnvMap,
    opts: &ConvolveOptions,
    gopts: &GpuConvolveOptions,
    job: envlight_convolve::fast::gpu_api::FastJob,
    progress: &dyn Fn(usize, usize),
    cancel: &AtomicBool,
) -> Result<(Convolved, GpuReport), GpuError> {
    let lobes = job.exact_lobes();
    let mut gpu = GpuReport {
        adapter: ctx.report.headline(),
        variant: gopts.variant,
        auto_choice: None,
        lobes_per_pass: 0,
        passes: 0,
        tiles: 0,
        draws: 0,
        submissions: 0,
        longest_submission_ms: 0.0,
        final_pairs_per_submit: gopts.pairs_per_submit,
    };
    let mut sums: Vec<Vec<[f32; 3]>> = Vec::new();
    let mut exact_seconds = 0.0;
    if !lobes.is_empty() {
        let (variant, auto_choice) = choose_variant(ctx, gopts, lobes.len()).await?;
        let nodes = input_nodes(map, opts.supersample, 256);
        let mut run = Run::new(ctx, &nodes, opts, gopts, variant, &lobes)?;
        let t = now_ms();
        let pass = |d, t| progress(span(FAST_PLAN_END, FAST_GPU_END, d, t), FAST_STEPS);
        sums = run.execute(&pass, cancel).await?;
        exact_seconds = (now_ms() - t) / 1e3;
        gpu = run.report(ctx, variant, auto_choice, lobes.len());
    } else {
        progress(FAST_GPU_END, FAST_STEPS);
    }
    let backend = format!("gpu-{} on {}", gpu.variant.name(), ctx.report.chosen.name);
    let c = job
        .finish(
            |i, p| sums[i][p].map(|v| v as f64),
            exact_seconds,
            &backend,
            cancel,
        )
        .map_err(from_convolve)?;
    progress(FAST_STEPS, FAST_STEPS);
    Ok((c, gpu))
}

/// Auto: render where there is no compute; otherwise time both on a small problem (best of two,
/// after a warm-up) and take the faster.
async fn pick_variant(
    ctx: &GpuContext,
    lobes: usize,
) -> Result<(Variant, Option<String>), GpuError> {
    if !ctx.report.compute {
        return Ok((
            Variant::Render,
            Some("render: the adapter has no compute shaders".into()),
        ));
    }
    if !ctx.report.float_targets {
        return Ok((
            Variant::Compute,
            Some("compute: the adapter has no Rgba32Float render targets".into()),
        ));
    }
    if let Some(c) = ctx.auto_cache() {
        return Ok(c);
    }
    use envlight_core::MapShape;
    let input = EnvMap::constant(MapShape::angular(96), [1.0; 3]);
    let shininess: Vec<f64> = (1..lobes.clamp(1, 9)).map(|i| 4.0 * i as f64).collect();
    let mut opts = ConvolveOptions::new(MapShape::angular(48), shininess);
    opts.quadrature_probes = 0;
    let nodes = input_nodes(&input, 1, 256);
    let lobes = lobes_of(&opts.shininess);
    let g = GpuConvolveOptions {
        tile: 48,
        target_ms: 0.0,
        pairs_per_submit: 1e12,
        ..Default::default()
    };
    let mut best = [f64::INFINITY; 2];
    let cancel = AtomicBool::new(false);
    for (i, v) in [Variant::Render, Variant::Compute].into_iter().enumerate() {
        let mut run = Run::new(ctx, &nodes, &opts, &g, v, &lobes)?;
        for _ in 0..3 {
            let t = now_ms();
            run.execute(&|_, _| {}, &cancel).await?;
            best[i] = best[i].min(now_ms() - t);
        }
    }
    let v = if best[1] <= best[0] {
        Variant::Compute
    } else {
        Variant::Render
    };
    let why = format!(
        "{}: calibration (96² → 48², {} lobes) render {:.2} ms, compute {:.2} ms",
        v.name(),
        lobes.len(),
        best[0],
        best[1]
    );
    ctx.set_auto_cache((v, Some(why.clone())));
    Ok((v, Some(why)))
}

/// One output tile: its rectangle, its valid pixels' count and the input ranges it must visit.
struct Tile {
    /// (local x, local y, map pixel index) of the tile's valid pixels.
    pixels: Vec<(usize, usize, usize)>,
    /// Tile directions, side² texels, w = 1 where valid.
    dirs: Vec<[f32; 4]>,
    /// Node ranges not culled, contiguous runs merged.
    ranges: Vec<(u32, u32)>,
}

// One of each per run: the size difference between the variants does not matter.
#[allow(clippy::large_enum_variant)]
enum Backing {
    Render {
        node_width: u32,
        _node_tex: [wgpu::Texture; 2],
        out_dir: wgpu::Texture,
        sets: [Vec<wgpu::Texture>; 2],
        views: [Vec<wgpu::TextureView>; 2],
        /// Per lobe group: pipeline and bind groups (prev = set 0, prev = set 1).
        pipes: Vec<(wgpu::RenderPipeline, [wgpu::BindGroup; 2])>,
    },
    Compute {
        out_dir: wgpu::Buffer,
        acc: wgpu::Buffer,
        /// Per lobe group.
        pipes: Vec<(wgpu::ComputePipeline, wgpu::BindGroup)>,
    },
}

struct Run<'a> {
    ctx: &'a GpuContext,
    exps: Vec<f32>,
    per_pass: u32,
    side: usize,
    tiles: Vec<Tile>,
    valid_outputs: usize,
    output_pixels: usize,
    backing: Backing,
    uniforms: wgpu::Buffer,
    align: usize,
    readback: wgpu::Buffer,
    budget: f64,
    target_ms: f64,
    draws: usize,
    submissions: usize,
    longest_ms: f64,
    culled_pairs: f64,
    total_pairs: f64,
}

const F4: u64 = 16;
/// Size of the WGSL `Params` block.
const PARAMS_BYTES: u64 = 16;

impl<'a> Run<'a> {
    /// What a finished run reports (the exact and the fast path alike).
    fn report(
        &self,
        ctx: &GpuContext,
        variant: Variant,
        auto_choice: Option<String>,
        lobes: usize,
    ) -> GpuReport {
        GpuReport {
            adapter: ctx.report.headline(),
            variant,
            auto_choice,
            lobes_per_pass: self.per_pass,
            passes: lobes.div_ceil(self.per_pass as usize),
            tiles: self.tiles.len(),
            draws: self.draws,
            submissions: self.submissions,
            longest_submission_ms: self.longest_ms,
            final_pairs_per_submit: self.budget,
        }
    }

    fn new(
        ctx: &'a GpuContext,
        nodes: &InputNodes,
        opts: &ConvolveOptions,
        g: &GpuConvolveOptions,
        variant: Variant,
        lobes: &[Lobe],
    ) -> Result<Run<'a>, GpuError> {
        let dev = &ctx.device;
        let limits = dev.limits();
        let cap = g.max_lobes_per_pass.unwrap_or(u32::MAX).max(1);
        let per_pass = match variant {
            Variant::Compute => MAX_COMPUTE_LOBES.min(cap),
            _ => render_lobes_per_pass(ctx).min(cap),
        }
        .min(lobes.len() as u32);
        if per_pass == 0 {
            return Err(GpuError::Unsupported(format!(
                "{} allows no Rgba32Float colour attachment (max_color_attachment_bytes_per_sample = {})",
                ctx.report.chosen.name, limits.max_color_attachment_bytes_per_sample
            )));
        }
        let exps: Vec<f32> = lobes
            .iter()
            .map(|l| match l {
                Lobe::Irradiance => 1.0,
                Lobe::Phong { shininess } => *shininess as f32,
            })
            .collect();
        // Node arrays: direction and L·Ω (premultiplied in f64 like the CPU kernel).
        let n = nodes.len();
        let mut ndir = Vec::with_capacity(n);
        let mut nlw = Vec::with_capacity(n);
        for j in 0..n {
            let d = nodes.dirs[j];
            let w = nodes.weights[j];
            let l = nodes.radiance[j];
            ndir.push([d.x as f32, d.y as f32, d.z as f32, 0.0]);
            nlw.push([
                (l[0] as f64 * w) as f32,
                (l[1] as f64 * w) as f32,
                (l[2] as f64 * w) as f32,
                0.0,
            ]);
        }
        // Output tiles.
        let shape = opts.output;
        let mut tiles = Vec::new();
        let mut side = 16usize;
        let rects: Vec<Vec<(usize, usize)>> = tiled_order(shape, g.tile as usize);
        for t in &rects {
            let x0 = t.iter().map(|p| p.0).min().unwrap_or(0);
            let y0 = t.iter().map(|p| p.1).min().unwrap_or(0);
            let x1 = t.iter().map(|p| p.0).max().unwrap_or(0);
            let y1 = t.iter().map(|p| p.1).max().unwrap_or(0);
            side = side.max((x1 - x0 + 1).max(y1 - y0 + 1).next_multiple_of(16));
        }
        let mut valid_outputs = 0;
        let (mut culled, mut total) = (0.0, 0.0);
        for t in rects {
            let x0 = t.iter().map(|p| p.0).min().unwrap_or(0);
            let y0 = t.iter().map(|p| p.1).min().unwrap_or(0);
            let mut pixels = Vec::new();
            let mut dirs = vec![[0.0f32; 4]; side * side];
            let mut dvec = Vec::new();
            for (x, y) in t {
                if !shape.is_valid(x, y) {
                    continue;
                }
                let d = shape.pixel_dir(x, y);
                dirs[(y - y0) * side + (x - x0)] = [d.x as f32, d.y as f32, d.z as f32, 1.0];
                pixels.push((x - x0, y - y0, y * shape.width + x));
                dvec.push(d);
            }
            if pixels.is_empty() {
                continue;
            }
            valid_outputs += pixels.len();
            let np = pixels.len();
            let cone = OutputBlocks::from_dirs((0..np).collect(), dvec, np).blocks[0];
            let mut ranges: Vec<(u32, u32)> = Vec::new();
            let mut visited = 0usize;
            for ch in &nodes.chunks {
                if cone.all_negative(ch) {
                    continue;
                }
                visited += ch.end - ch.start;
                match ranges.last_mut() {
                    Some((_, e)) if *e as usize == ch.start => *e = ch.end as u32,
                    _ => ranges.push((ch.start as u32, ch.end as u32)),
                }
            }
            culled += ((n - visited) * np) as f64;
            total += (n * np) as f64;
            tiles.push(Tile {
                pixels,
                dirs,
                ranges,
            });
        }
        let align = (PARAMS_BYTES as usize)
            .next_multiple_of(limits.min_uniform_buffer_offset_alignment.max(16) as usize);
        let uniforms = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("envlight params"),
            size: (SLOTS * align) as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let tile_bytes = (side * side) as u64 * F4;
        let readback = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("envlight readback"),
            size: tile_bytes * per_pass as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let backing = match variant {
            Variant::Compute => {
                let bytes = n as u64 * F4;
                let max = limits
                    .max_storage_buffer_binding_size
                    .min(limits.max_buffer_size);
                if bytes > max || tile_bytes * per_pass as u64 > max {
                    return Err(GpuError::Unsupported(format!(
                        "{} input nodes need {bytes} bytes per storage buffer; {} allows {max}",
                        n, ctx.report.chosen.name
                    )));
                }
                let storage = |label: &str, data: &[[f32; 4]], extra: wgpu::BufferUsages| {
                    let b = dev.create_buffer(&wgpu::BufferDescriptor {
                        label: Some(label),
                        size: (data.len().max(1) as u64) * F4,
                        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | extra,
                        mapped_at_creation: false,
                    });
                    if !data.is_empty() {
                        ctx.queue.write_buffer(&b, 0, bytemuck::cast_slice(data));
                    }
                    b
                };
                let node_dir = storage("envlight node dirs", &ndir, wgpu::BufferUsages::empty());
                let node_lw = storage("envlight node L·Ω", &nlw, wgpu::BufferUsages::empty());
                let out_dir = storage(
                    "envlight tile dirs",
                    &vec![[0.0; 4]; side * side],
                    wgpu::BufferUsages::empty(),
                );
                let acc = storage(
                    "envlight totals",
                    &vec![[0.0; 4]; side * side * per_pass as usize],
                    wgpu::BufferUsages::COPY_SRC,
                );
                let mut pipes = Vec::new();
                for group in exps.chunks(per_pass as usize) {
                    let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                        label: Some("envlight convolve compute"),
                        source: wgpu::ShaderSource::Wgsl(compute_shader(group).into()),
                    });
                    let ro = |b: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
                        binding: b,
                        visibility: wgpu::ShaderStages::COMPUTE,
                        ty: wgpu::BindingType::Buffer {
                            ty: wgpu::BufferBindingType::Storage { read_only },
                            has_dynamic_offset: false,
                            min_binding_size: None,
                        },
                        count: None,
                    };
                    let layout = dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                        label: Some("envlight compute"),
                        entries: &[
                            uniform_entry(wgpu::ShaderStages::COMPUTE),
                            ro(1, true),
                            ro(2, true),
                            ro(3, true),
                            ro(4, false),
                        ],
                    });
                    let pl = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                        label: None,
                        bind_group_layouts: &[Some(&layout)],
                        immediate_size: 0,
                    });
                    let pipe = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                        label: Some("envlight convolve compute"),
                        layout: Some(&pl),
                        module: &module,
                        entry_point: Some("cs"),
                        compilation_options: Default::default(),
                        cache: None,
                    });
                    let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
                        label: None,
                        layout: &layout,
                        entries: &[
                            uniform_binding(&uniforms),
                            whole(1, &node_dir),
                            whole(2, &node_lw),
                            whole(3, &out_dir),
                            whole(4, &acc),
                        ],
                    });
                    pipes.push((pipe, bg));
                }
                Backing::Compute {
                    out_dir,
                    acc,
                    pipes,
                }
            }
            _ => {
                let maxdim = limits.max_texture_dimension_2d;
                let node_width = maxdim.min(4096);
                let rows = (n as u32).div_ceil(node_width).max(1);
                if rows > maxdim || side as u32 > maxdim {
                    return Err(GpuError::Unsupported(format!(
                        "{n} input nodes do not fit a {maxdim}×{maxdim} texture on {}",
                        ctx.report.chosen.name
                    )));
                }
                let float_rt = wgpu::TextureUsages::RENDER_ATTACHMENT;
                let fmt = wgpu::TextureFormat::Rgba32Float;
                let make = |label: &str, w: u32, h: u32, usage: wgpu::TextureUsages| {
                    dev.create_texture(&wgpu::TextureDescriptor {
                        label: Some(label),
                        size: wgpu::Extent3d {
                            width: w,
                            height: h,
                            depth_or_array_layers: 1,
                        },
                        mip_level_count: 1,
                        sample_count: 1,
                        dimension: wgpu::TextureDimension::D2,
                        format: fmt,
                        usage,
                        view_formats: &[],
                    })
                };
                let sampled = wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST;
                let node_tex = [
                    make("envlight node dirs", node_width, rows, sampled),
                    make("envlight node L·Ω", node_width, rows, sampled),
                ];
                write_texels(&ctx.queue, &node_tex[0], &ndir, node_width, rows);
                write_texels(&ctx.queue, &node_tex[1], &nlw, node_width, rows);
                let s = side as u32;
                let out_dir = make("envlight tile dirs", s, s, sampled);
                let set_usage =
                    float_rt | wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_SRC;
                let sets: [Vec<wgpu::Texture>; 2] = std::array::from_fn(|_| {
                    (0..per_pass)
                        .map(|_| make("envlight totals", s, s, set_usage))
                        .collect()
                });
                let views: [Vec<wgpu::TextureView>; 2] = std::array::from_fn(|i| {
                    sets[i]
                        .iter()
                        .map(|t| t.create_view(&Default::default()))
                        .collect()
                });
                let node_views = [
                    node_tex[0].create_view(&Default::default()),
                    node_tex[1].create_view(&Default::default()),
                ];
                let out_view = out_dir.create_view(&Default::default());
                let mut pipes = Vec::new();
                for group in exps.chunks(per_pass as usize) {
                    let k = group.len() as u32;
                    let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                        label: Some("envlight convolve render"),
                        source: wgpu::ShaderSource::Wgsl(render_shader(group).into()),
                    });
                    let tex = |b: u32| wgpu::BindGroupLayoutEntry {
                        binding: b,
                        visibility: wgpu::ShaderStages::FRAGMENT,
                        ty: wgpu::BindingType::Texture {
                            sample_type: wgpu::TextureSampleType::Float { filterable: false },
                            view_dimension: wgpu::TextureViewDimension::D2,
                            multisampled: false,
                        },
                        count: None,
                    };
                    let mut entries = vec![uniform_entry(wgpu::ShaderStages::FRAGMENT)];
                    entries.extend((1..4 + k).map(tex));
                    let layout = dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                        label: Some("envlight render"),
                        entries: &entries,
                    });
                    let pl = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                        label: None,
                        bind_group_layouts: &[Some(&layout)],
                        immediate_size: 0,
                    });
                    let targets: Vec<Option<wgpu::ColorTargetState>> = (0..k)
                        .map(|_| {
                            Some(wgpu::ColorTargetState {
                                format: fmt,
                                blend: None,
                                write_mask: wgpu::ColorWrites::ALL,
                            })
                        })
                        .collect();
                    let pipe = dev.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                        label: Some("envlight convolve render"),
                        layout: Some(&pl),
                        vertex: wgpu::VertexState {
                            module: &module,
                            entry_point: Some("vs"),
                            compilation_options: Default::default(),
                            buffers: &[],
                        },
                        primitive: wgpu::PrimitiveState::default(),
                        depth_stencil: None,
                        multisample: wgpu::MultisampleState::default(),
                        fragment: Some(wgpu::FragmentState {
                            module: &module,
                            entry_point: Some("fs"),
                            compilation_options: Default::default(),
                            targets: &targets,
                        }),
                        multiview_mask: None,
                        cache: None,
                    });
                    let bgs: [wgpu::BindGroup; 2] = std::array::from_fn(|prev| {
                        let mut e = vec![
                            uniform_binding(&uniforms),
                            wgpu::BindGroupEntry {
                                binding: 1,
                                resource: wgpu::BindingResource::TextureView(&node_views[0]),
                            },
                            wgpu::BindGroupEntry {
                                binding: 2,
                                resource: wgpu::BindingResource::TextureView(&node_views[1]),
                            },
                            wgpu::BindGroupEntry {
                                binding: 3,
                                resource: wgpu::BindingResource::TextureView(&out_view),
                            },
                        ];
                        for i in 0..k {
                            e.push(wgpu::BindGroupEntry {
                                binding: 4 + i,
                                resource: wgpu::BindingResource::TextureView(
                                    &views[prev][i as usize],
                                ),
                            });
                        }
                        dev.create_bind_group(&wgpu::BindGroupDescriptor {
                            label: None,
                            layout: &layout,
                            entries: &e,
                        })
                    });
                    pipes.push((pipe, bgs));
                }
                Backing::Render {
                    node_width,
                    _node_tex: node_tex,
                    out_dir,
                    sets,
                    views,
                    pipes,
                }
            }
        };
        ctx.check()?;
        Ok(Run {
            ctx,
            exps,
            per_pass,
            side,
            tiles,
            valid_outputs,
            output_pixels: shape.pixel_count(),
            backing,
            uniforms,
            align,
            readback,
            budget: g.pairs_per_submit.max(1.0),
            target_ms: g.target_ms,
            draws: 0,
            submissions: 0,
            longest_ms: 0.0,
            culled_pairs: culled,
            total_pairs: total,
        })
    }

    /// Runs every tile and pass; unnormalised sums `[lobe][map pixel]`.
    async fn execute(
        &mut self,
        progress: &dyn Fn(usize, usize),
        cancel: &AtomicBool,
    ) -> Result<Vec<Vec<[f32; 3]>>, GpuError> {
        let nl = self.exps.len();
        let mut sums = vec![vec![[0.0f32; 3]; self.output_pixels]; nl];
        let groups: Vec<(usize, usize)> = (0..nl)
            .step_by(self.per_pass as usize)
            .map(|s| (s, (s + self.per_pass as usize).min(nl)))
            .collect();
        let total = self.tiles.len() * groups.len();
        let mut done = 0;
        let side = self.side as u32;
        for ti in 0..self.tiles.len() {
            let dirs = std::mem::take(&mut self.tiles[ti].dirs);
            match &self.backing {
                Backing::Render { out_dir, .. } => {
                    write_texels(&self.ctx.queue, out_dir, &dirs, side, side)
                }
                Backing::Compute { out_dir, .. } => {
                    self.ctx
                        .queue
                        .write_buffer(out_dir, 0, bytemuck::cast_slice(&dirs))
                }
            }
            self.tiles[ti].dirs = dirs;
            for &(l0, l1) in &groups {
                if cancel.load(std::sync::atomic::Ordering::Relaxed) {
                    return Err(GpuError::Cancelled);
                }
                self.tile_pass(ti, l0, l1, cancel).await?;
                let tile = &self.tiles[ti];
                let bytes = (self.side * self.side) as u64 * F4 * (l1 - l0) as u64;
                let data = self.read(bytes).await?;
                let texels: &[[f32; 4]] = bytemuck::cast_slice(&data);
                let ss = self.side * self.side;
                for k in l0..l1 {
                    let plane = &texels[(k - l0) * ss..(k - l0 + 1) * ss];
                    for &(x, y, p) in &tile.pixels {
                        let v = plane[y * self.side + x];
                        sums[k][p] = [v[0], v[1], v[2]];
                    }
                }
                done += 1;
                progress(done, total);
            }
        }
        Ok(sums)
    }

    fn params(&self, start: u32, end: u32) -> Vec<u8> {
        let width = match &self.backing {
            Backing::Render { node_width, .. } => *node_width,
            Backing::Compute { .. } => 0,
        };
        let pixels = (self.side * self.side) as u32;
        let mut b: Vec<u8> = Vec::with_capacity(self.align);
        for v in [start, end, width, pixels] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.resize(self.align, 0);
        b
    }

    /// Encodes and submits one (tile, lobe group): clear, one draw/dispatch per input piece, copy the
    /// totals to the read-back buffer.
    async fn tile_pass(
        &mut self,
        ti: usize,
        l0: usize,
        l1: usize,
        cancel: &AtomicBool,
    ) -> Result<(), GpuError> {
        let k = (l1 - l0) as u32;
        let gi = l0 / self.per_pass as usize;
        let np = self.tiles[ti].pixels.len() as f64;
        let pairs_per_node = np * k as f64;
        let dev = &self.ctx.device;
        let new_encoder = || {
            dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("envlight convolve"),
            })
        };
        let mut enc = new_encoder();
        let mut staged: Vec<u8> = Vec::new();
        let mut pairs_in = 0.0;
        // Render: which texture set holds the current totals.
        let mut cur = 0usize;
        match &self.backing {
            Backing::Render { views, .. } => {
                let att = attachments(&views[0][..k as usize]);
                drop(enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("envlight clear"),
                    color_attachments: &att,
                    depth_stencil_attachment: None,
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                }));
            }
            Backing::Compute { acc, .. } => enc.clear_buffer(acc, 0, None),
        }
        let ranges = self.tiles[ti].ranges.clone();
        for (s, e) in ranges {
            let mut a = s;
            while a < e {
                let max_nodes = ((self.budget / pairs_per_node) as u32).max(64);
                let b = e.min(a.saturating_add(max_nodes));
                let draw_pairs = pairs_per_node * (b - a) as f64;
                // Submit what is queued first if this draw would take the submission over budget.
                if pairs_in > 0.0
                    && (pairs_in + draw_pairs > self.budget || staged.len() / self.align == SLOTS)
                {
                    let full = std::mem::replace(&mut enc, new_encoder());
                    self.submit(full, &staged, pairs_in).await?;
                    staged.clear();
                    pairs_in = 0.0;
                    if cancel.load(std::sync::atomic::Ordering::Relaxed) {
                        return Err(GpuError::Cancelled);
                    }
                }
                let slot = staged.len() / self.align;
                staged.extend(self.params(a, b));
                let offset = (slot * self.align) as u32;
                match &self.backing {
                    Backing::Render { views, pipes, .. } => {
                        let (pipe, bgs) = &pipes[gi];
                        let att = attachments(&views[1 - cur][..k as usize]);
                        let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                            label: Some("envlight convolve"),
                            color_attachments: &att,
                            depth_stencil_attachment: None,
                            timestamp_writes: None,
                            occlusion_query_set: None,
                            multiview_mask: None,
                        });
                        pass.set_pipeline(pipe);
                        pass.set_bind_group(0, &bgs[cur], &[offset]);
                        pass.draw(0..3, 0..1);
                        drop(pass);
                        cur = 1 - cur;
                    }
                    Backing::Compute { pipes, .. } => {
                        let (pipe, bg) = &pipes[gi];
                        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                            label: Some("envlight convolve"),
                            timestamp_writes: None,
                        });
                        pass.set_pipeline(pipe);
                        pass.set_bind_group(0, bg, &[offset]);
                        pass.dispatch_workgroups(
                            ((self.side * self.side) as u32).div_ceil(64),
                            1,
                            1,
                        );
                    }
                }
                self.draws += 1;
                pairs_in += draw_pairs;
                a = b;
            }
        }
        let tex_bytes = (self.side * self.side) as u64 * F4;
        match &self.backing {
            Backing::Render { sets, .. } => {
                let side = self.side as u32;
                for (i, tex) in sets[cur].iter().take(k as usize).enumerate() {
                    enc.copy_texture_to_buffer(
                        tex.as_image_copy(),
                        wgpu::TexelCopyBufferInfo {
                            buffer: &self.readback,
                            layout: wgpu::TexelCopyBufferLayout {
                                offset: i as u64 * tex_bytes,
                                bytes_per_row: Some(side * F4 as u32),
                                rows_per_image: Some(side),
                            },
                        },
                        wgpu::Extent3d {
                            width: side,
                            height: side,
                            depth_or_array_layers: 1,
                        },
                    );
                }
            }
            Backing::Compute { acc, .. } => {
                enc.copy_buffer_to_buffer(acc, 0, &self.readback, 0, tex_bytes * k as u64)
            }
        }
        self.submit(enc, &staged, pairs_in).await
    }

    async fn submit(
        &mut self,
        enc: wgpu::CommandEncoder,
        staged: &[u8],
        pairs: f64,
    ) -> Result<(), GpuError> {
        if !staged.is_empty() {
            self.ctx.queue.write_buffer(&self.uniforms, 0, staged);
        }
        let t = now_ms();
        self.ctx.queue.submit([enc.finish()]);
        self.ctx.wait_idle().await?;
        let ms = now_ms() - t;
        self.submissions += 1;
        self.longest_ms = self.longest_ms.max(ms);
        if std::env::var_os("ENVLIGHT_GPU_DEBUG").is_some() {
            eprintln!(
                "submission {}: {pairs:.3e} pairs in {ms:.1} ms (budget {:.3e})",
                self.submissions, self.budget
            );
        }
        // Rescale from submissions big enough to time (native; the web clock is coarse).
        if self.target_ms > 0.0
            && pairs >= self.budget * 0.25
            && ms > 0.5
            && !cfg!(target_arch = "wasm32")
        {
            let want = pairs / ms * self.target_ms;
            self.budget = want
                .clamp(self.budget * 0.25, self.budget * 4.0)
                .clamp((1u64 << 20) as f64, (1u64 << 40) as f64);
        }
        Ok(())
    }

    async fn read(&self, bytes: u64) -> Result<Vec<u8>, GpuError> {
        let slice = self.readback.slice(0..bytes);
        let flag = std::sync::Arc::new(AtomicBool::new(false));
        let result = std::sync::Arc::new(std::sync::Mutex::new(None));
        let (f2, r2) = (flag.clone(), result.clone());
        slice.map_async(wgpu::MapMode::Read, move |r| {
            *r2.lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
            f2.store(true, std::sync::atomic::Ordering::Release);
        });
        self.ctx.wait_for(&flag).await?;
        let r = result.lock().unwrap_or_else(|p| p.into_inner()).take();
        match r {
            Some(Ok(())) => {}
            Some(Err(e)) => return Err(GpuError::Device(format!("read-back failed: {e}"))),
            None => return Err(GpuError::Device("read-back never completed".into())),
        }
        let data = slice.get_mapped_range().to_vec();
        self.readback.unmap();
        Ok(data)
    }
}

/// Writes `data` (padded with zeros to w×h) into an Rgba32Float texture.
fn write_texels(queue: &wgpu::Queue, tex: &wgpu::Texture, data: &[[f32; 4]], w: u32, h: u32) {
    let mut padded = data.to_vec();
    padded.resize((w * h) as usize, [0.0; 4]);
    queue.write_texture(
        tex.as_image_copy(),
        bytemuck::cast_slice(&padded),
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(w * F4 as u32),
            rows_per_image: Some(h),
        },
        wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
}

fn attachments(views: &[wgpu::TextureView]) -> Vec<Option<wgpu::RenderPassColorAttachment<'_>>> {
    views
        .iter()
        .map(|v| {
            Some(wgpu::RenderPassColorAttachment {
                view: v,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                    store: wgpu::StoreOp::Store,
                },
            })
        })
        .collect()
}

fn uniform_entry(visibility: wgpu::ShaderStages) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding: 0,
        visibility,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: true,
            min_binding_size: wgpu::BufferSize::new(PARAMS_BYTES),
        },
        count: None,
    }
}

fn uniform_binding(b: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding: 0,
        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: b,
            offset: 0,
            size: wgpu::BufferSize::new(PARAMS_BYTES),
        }),
    }
}

pub(crate) fn whole(binding: u32, b: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: b.as_entire_binding(),
    }
}
