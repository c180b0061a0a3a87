//! envlight-convolve: the exact radiance convolution of paper §3.2 (Eq. 1–4) on the CPU.
//!
//! For every valid output direction r and every lobe, the kernels compute
//!
//! ```text
//! Ed(r)   = (1/π)       Σ_j L_j Ω_j max(0, r·ω_j)
//! Es_s(r) = ((s+1)/2π)  Σ_j L_j Ω_j max(0, r·ω_j)^s        (any real s ≥ 0)
//! ```
//!
//! over **every** valid input node j, with Ω_j the exact solid angle of the input pixel (not the
//! paper's equal-weight 2π/N), in one pass over the input for all lobes. Radiance units are the
//! input's; a constant environment L gives Ed = Es = L up to the quadrature error of the lobe on the
//! input grid, which [`convolve`] measures (the white-furnace sum Σ_j Ω_j·lobe) and reports.
//!
//! Two implementations with one contract: [`reference`] (f64, `powf`, the test oracle) and
//! [`convolve`] (f32 SIMD, cache-blocked, multi-threaded with rayon under the `parallel` feature).
//! The only shortcut is exact: pairs of node chunks whose bounding cones are more than 90° apart
//! contribute exactly zero to every lobe and are skipped.

#![warn(missing_docs)]

pub mod fast;
pub mod ggx;
pub mod kernel;
pub mod nodes;

use envlight_core::{EnvMap, Lobe, LobeMap, MapShape, ReflectionMaps};
use kernel::{
    BlockJob, BlockOut, Isa, SoaNodes, ACCURATE_SHININESS, MAX_ACCURATE_LOBES, MAX_LOBES,
};
use nodes::{InputNodes, OutputBlocks};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Which implementation to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Production f32 SIMD kernel.
    Exact,
    /// f64 reference (slow; for tests and verification).
    Reference,
    /// The exact sums to a proven tolerance at a fraction of the cost ([`fast`]).
    Fast,
}

/// What to compute.
#[derive(Clone, Debug)]
pub struct ConvolveOptions {
    /// Output layout and size.
    pub output: MapShape,
    /// Phong shininess values (any real ≥ 0). The irradiance map is always computed.
    pub shininess: Vec<f64>,
    /// k×k nodes per input pixel (1 = the paper's one node per pixel).
    pub supersample: usize,
    /// Which implementation.
    pub method: Method,
    /// Force an instruction set (default: the best available).
    pub isa: Option<Isa>,
    /// Number of probe directions for the white-furnace quadrature check (0 = skip).
    pub quadrature_probes: usize,
    /// [`Method::Fast`]: tolerance in the metric |fast − exact| / (|exact| + 0.01·mean|exact|).
    pub tolerance: f64,
    /// [`Method::Fast`]: output pixels checked against the exact method (0 = none).
    pub spot_check: usize,
    /// [`Method::Fast`]: seed of the spot check's pixel choice.
    pub seed: u64,
    /// [`Method::Fast`]: use harmonics for every lobe they can bound, whatever the cost model says
    /// (tests and benchmarks of that strategy).
    pub prefer_harmonics: bool,
}

impl ConvolveOptions {
    /// Defaults: exact kernel, no supersampling, 32 quadrature probes.
    pub fn new(output: MapShape, shininess: Vec<f64>) -> ConvolveOptions {
        ConvolveOptions {
            output,
            shininess,
            supersample: 1,
            method: Method::Exact,
            isa: None,
            quadrature_probes: 32,
            tolerance: 1e-4,
            spot_check: 256,
            seed: 1,
            prefer_harmonics: false,
        }
    }
}

/// Errors of the convolution.
#[derive(Debug, thiserror::Error)]
pub enum ConvolveError {
    /// Interrupted through the cancel flag; nothing was produced.
    #[error("cancelled")]
    Cancelled,
    /// Invalid options.
    #[error("{0}")]
    Invalid(String),
    /// The fast method's spot check measured an error above the tolerance.
    #[error("{0}")]
    SpotCheck(String),
}

/// Quadrature quality of one lobe on the input nodes.
#[derive(Clone, Debug, Serialize)]
pub struct LobeQuadrature {
    /// The lobe.
    pub lobe: Lobe,
    /// Largest |Σ_j Ω_j·lobe(r·ω_j) − 1| over the probe directions (0 for an exact quadrature).
    pub max_error: f64,
    /// Lobe half-width at half maximum, degrees.
    pub half_width_deg: f64,
    /// Present when the error exceeds 1e-3: what to do about it.
    pub warning: Option<String>,
}

/// What a convolution did and how fast.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Implementation.
    pub method: Method,
    /// Instruction set of the exact kernel.
    pub isa: String,
    /// Worker threads.
    pub threads: usize,
    /// Valid input pixels.
    pub input_pixels: usize,
    /// Input nodes (pixels × supersample²).
    pub input_nodes: usize,
    /// Valid output pixels.
    pub output_pixels: usize,
    /// Lobes including irradiance.
    pub lobes: usize,
    /// valid input pixels × valid output pixels × lobes.
    pub lobe_pairs: f64,
    /// Fraction of node-block pairs skipped by the exact hemisphere cull.
    pub culled_fraction: f64,
    /// Seconds in the kernel.
    pub kernel_seconds: f64,
    /// Seconds for the whole call (node set-up, kernel, quadrature check).
    pub wall_seconds: f64,
    /// lobe_pairs / wall_seconds.
    pub lobe_pairs_per_second: f64,
    /// Per-lobe quadrature check (irradiance first).
    pub quadrature: Vec<LobeQuadrature>,
    /// [`Method::Fast`]: the plan, bounds and spot check.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fast: Option<fast::FastReport>,
}

/// Maps plus report.
#[derive(Clone, Debug)]
pub struct Convolved {
    /// The irradiance and specular maps.
    pub maps: ReflectionMaps,
    /// Statistics.
    pub report: Report,
}

/// The options' instruction set (or the best this CPU runs), refused where the CPU lacks it.
pub(crate) fn cpu_isa(opts: &ConvolveOptions) -> Result<Isa, ConvolveError> {
    let isa = opts.isa.unwrap_or_else(Isa::detect);
    if !isa.supported() {
        return Err(ConvolveError::Invalid(format!(
            "instruction set {} is not available on this CPU",
            isa.name()
        )));
    }
    Ok(isa)
}

/// `count / seconds`, or 0 where there is no clock (wasm32) or no time passed.
pub fn per_second(count: f64, seconds: f64) -> f64 {
    if seconds > 0.0 {
        count / seconds
    } else {
        0.0
    }
}

/// Lobes in output order: irradiance, then one Phong lobe per shininess.
pub fn lobes_of(shininess: &[f64]) -> Vec<Lobe> {
    std::iter::once(Lobe::Irradiance)
        .chain(shininess.iter().map(|&s| Lobe::Phong { shininess: s }))
        .collect()
}

impl ConvolveOptions {
    /// Checks the options (shininess finite and ≥ 0, non-empty output, supersample in 1..=64).
    pub fn validate(&self) -> Result<(), ConvolveError> {
        validate(self)
    }
}

/// The quadrature nodes of `map` as every back end sees them: one node per valid pixel (k×k with
/// supersampling) in spatially coherent chunks of about `chunk` nodes.
pub fn input_nodes(map: &EnvMap, supersample: usize, chunk: usize) -> InputNodes {
    InputNodes::new(map, supersample, chunk, &solid_angles(map.shape()))
}

/// Every pixel's exact solid angle ([`MapShape::solid_angle`]), row-major. The angular map's
/// region integrals (0.5 s of one thread at 1024²) are computed for one eighth of the pixels: the
/// disc and its density are symmetric under u → −u, v → −v and (u, v) → (−v, −u), which map
/// pixel squares onto pixel squares ((i, j) → (W−1−i, j), (i, W−1−j), (j, i)).
pub fn solid_angles(shape: MapShape) -> Vec<f64> {
    let (w, h) = (shape.width, shape.height);
    if shape.layout != envlight_core::Layout::Angular || w != h {
        return par_map(h, |j| {
            (0..w).map(|i| shape.solid_angle(i, j)).collect::<Vec<_>>()
        })
        .concat();
    }
    let half = w.div_ceil(2);
    // Rows j < half, columns j ≤ i < half: the canonical pixel of each symmetry class.
    let tri: Vec<Vec<f64>> = par_map(half, |j| {
        (j..half).map(|i| shape.solid_angle(i, j)).collect()
    });
    let canon = |i: usize, j: usize| {
        let (a, b) = (i.min(w - 1 - i), j.min(w - 1 - j));
        let (a, b) = (a.max(b), a.min(b));
        tri[b][a - b]
    };
    let mut out = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            out.push(canon(i, j));
        }
    }
    out
}

/// The white-furnace quadrature check of [`convolve`] for nodes built by another back end.
pub fn quadrature_of(
    nodes: &InputNodes,
    input: MapShape,
    opts: &ConvolveOptions,
    cancel: &AtomicBool,
) -> Result<Vec<LobeQuadrature>, ConvolveError> {
    let isa = Isa::detect();
    let out = OutputBlocks::new(opts.output, isa.lanes());
    quadrature_check(
        nodes,
        &out,
        &opts.shininess,
        isa,
        opts.quadrature_probes,
        input,
        cancel,
    )
}

/// Maps from unnormalised per-pixel sums (`sums(lobe, pixel)` = Σ_j L_j Ω_j lobe-kernel, without the
/// lobe's normalisation), normalised in f64 and with the angular rim filled as [`convolve`] does.
pub fn maps_from_sums(
    shape: MapShape,
    lobes: &[Lobe],
    sums: impl Fn(usize, usize) -> [f64; 3],
) -> ReflectionMaps {
    let pixels: Vec<usize> = (0..shape.pixel_count())
        .filter(|&p| shape.is_valid(p % shape.width, p / shape.width))
        .collect();
    let per_slot: Sums = pixels
        .iter()
        .map(|&p| (0..lobes.len()).map(|k| sums(k, p)).collect())
        .collect();
    let valid = pixels.len();
    let out = OutputBlocks {
        pixels,
        dirs: vec![],
        blocks: vec![],
        lanes: 1,
        valid,
    };
    assemble(shape, &out, lobes, &per_slot)
}

fn validate(opts: &ConvolveOptions) -> Result<(), ConvolveError> {
    if let Some(s) = opts.shininess.iter().find(|s| !s.is_finite() || **s < 0.0) {
        return Err(ConvolveError::Invalid(format!(
            "shininess {s} is not a finite number ≥ 0"
        )));
    }
    if opts.output.pixel_count() == 0 {
        return Err(ConvolveError::Invalid("empty output map".into()));
    }
    if !(1..=64).contains(&opts.supersample) {
        return Err(ConvolveError::Invalid(
            "supersample must be in 1..=64".into(),
        ));
    }
    Ok(())
}

/// Number of worker threads the parallel loops use.
pub fn threads() -> usize {
    #[cfg(feature = "parallel")]
    {
        rayon::current_num_threads()
    }
    #[cfg(not(feature = "parallel"))]
    {
        1
    }
}

/// Runs `f` over `0..n` work items, in parallel with rayon when enabled, collecting results in order.
fn par_map<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync + Send) -> Vec<T> {
    #[cfg(feature = "parallel")]
    {
        use rayon::prelude::*;
        (0..n).into_par_iter().map(f).collect()
    }
    #[cfg(not(feature = "parallel"))]
    {
        (0..n).map(f).collect()
    }
}

fn now() -> envlight_core::clock::Stopwatch {
    envlight_core::clock::Stopwatch::start()
}

fn secs(t: envlight_core::clock::Stopwatch) -> f64 {
    t.seconds()
}

/// Progress as callers see it: worker threads report `fetch_add` counts in whatever order they get
/// scheduled, so a stale (3, 7) could arrive after (7, 7). Calls are serialised and only forwarded
/// when `done` grows (or a new stage starts with another total), so the last call of a stage is
/// (total, total).
struct Monotonic<'a> {
    inner: &'a (dyn Fn(usize, usize) + Sync),
    last: std::sync::Mutex<(usize, usize)>,
}

impl Monotonic<'_> {
    fn report(&self, done: usize, total: usize) {
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if total != last.1 || done > last.0 {
            *last = (done, total);
            (self.inner)(done, total);
        }
    }
}

/// Convolves `map` into irradiance and specular maps. `progress(done, total)` is called as output
/// tiles finish (serialised, `done` increasing within a stage, each stage ending at (total,
/// total)); setting `cancel` stops the work and returns [`ConvolveError::Cancelled`].
pub fn convolve(
    map: &EnvMap,
    opts: &ConvolveOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Convolved, ConvolveError> {
    let mono = Monotonic {
        inner: progress,
        last: std::sync::Mutex::new((0, 0)),
    };
    let progress: &(dyn Fn(usize, usize) + Sync) = &|d, t| mono.report(d, t);
    validate(opts)?;
    let t0 = now();
    let isa = cpu_isa(opts)?;
    let lobes = lobes_of(&opts.shininess);
    let lanes = if opts.method == Method::Reference {
        1
    } else {
        isa.lanes()
    };
    let out = OutputBlocks::new(opts.output, lanes);
    let t_kernel = now();
    let mut fast_report = None;
    let (sums, culled, nodes) = match opts.method {
        Method::Exact => {
            let nodes = input_nodes(map, opts.supersample, 16);
            let (s, c) = exact_sums(
                &nodes,
                &soa(&nodes, false),
                &out,
                &opts.shininess,
                isa,
                progress,
                cancel,
            )?;
            (s, c, nodes)
        }
        Method::Reference => {
            let nodes = input_nodes(map, opts.supersample, 16);
            let s = reference_sums(&nodes, &out, &lobes, progress, cancel)?;
            (s, 0.0, nodes)
        }
        Method::Fast => {
            let (s, r, nodes) = fast::run(map, opts, &out, isa, progress, cancel)?;
            fast_report = Some(r);
            (s, 0.0, nodes)
        }
    };
    let kernel_seconds = secs(t_kernel);
    let maps = assemble(opts.output, &out, &lobes, &sums);
    let quadrature = quadrature_check(
        &nodes,
        &out,
        &opts.shininess,
        isa,
        opts.quadrature_probes,
        map.shape(),
        cancel,
    )?;
    let wall_seconds = secs(t0);
    let lobe_pairs = nodes.valid_pixels as f64 * out.valid as f64 * lobes.len() as f64;
    let report = Report {
        method: opts.method,
        isa: if opts.method == Method::Reference {
            "f64".into()
        } else {
            isa.name().into()
        },
        threads: threads(),
        input_pixels: nodes.valid_pixels,
        input_nodes: nodes.len(),
        output_pixels: out.valid,
        lobes: lobes.len(),
        lobe_pairs,
        culled_fraction: culled,
        kernel_seconds,
        wall_seconds,
        lobe_pairs_per_second: per_second(lobe_pairs, wall_seconds),
        quadrature,
        fast: fast_report,
    };
    Ok(Convolved { maps, report })
}

/// f64 reference: the definition evaluated directly (`powf` per pair). Same contract as [`convolve`].
pub fn reference(
    map: &EnvMap,
    output: MapShape,
    shininess: &[f64],
    supersample: usize,
) -> ReflectionMaps {
    let mut opts = ConvolveOptions::new(output, shininess.to_vec());
    opts.method = Method::Reference;
    opts.supersample = supersample;
    opts.quadrature_probes = 0;
    convolve(map, &opts, &|_, _| {}, &AtomicBool::new(false))
        .expect("valid reference options")
        .maps
}

/// Unnormalised sums per output slot: `[slot][lobe][channel]`.
type Sums = Vec<Vec<[f64; 3]>>;

fn reference_sums(
    nodes: &InputNodes,
    out: &OutputBlocks,
    lobes: &[Lobe],
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Sums, ConvolveError> {
    let done = AtomicUsize::new(0);
    let total = out.valid;
    let res = par_map(out.valid, |o| {
        if cancel.load(Ordering::Relaxed) {
            return vec![];
        }
        let r = out.dirs[o];
        let mut acc = vec![[0.0f64; 3]; lobes.len()];
        for j in 0..nodes.len() {
            let c = r.dot(nodes.dirs[j]);
            if c <= 0.0 {
                continue;
            }
            let l = nodes.radiance[j];
            let w = nodes.weights[j];
            for (k, lobe) in lobes.iter().enumerate() {
                // eval includes the normalisation; divide it out to keep sums unnormalised.
                let v = w * lobe.eval(c) / lobe.norm();
                for ch in 0..3 {
                    acc[k][ch] += v * l[ch] as f64;
                }
            }
        }
        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
        if d.is_multiple_of(64) || d == total {
            progress(d, total);
        }
        acc
    });
    if cancel.load(Ordering::Relaxed) {
        return Err(ConvolveError::Cancelled);
    }
    Ok(res)
}

/// f32 SoA of the nodes with L·Ω premultiplied (`unit`: L = 1, for the quadrature check).
fn soa(nodes: &InputNodes, unit: bool) -> SoaNodes {
    let mut s = SoaNodes::default();
    for j in 0..nodes.len() {
        let d = nodes.dirs[j];
        let w = nodes.weights[j];
        let l = if unit { [1.0; 3] } else { nodes.radiance[j] };
        s.x.push(d.x as f32);
        s.y.push(d.y as f32);
        s.z.push(d.z as f32);
        s.r.push((l[0] as f64 * w) as f32);
        s.g.push((l[1] as f64 * w) as f32);
        s.b.push((l[2] as f64 * w) as f32);
    }
    s
}

/// Most nodes summed in f32 before the block's sums are flushed to f64 (bounds rounding growth).
const MAX_RANGE: usize = 512;

/// Output blocks per progress/cancellation tile.
const BLOCKS_PER_TILE: usize = 8;

fn exact_sums(
    nodes: &InputNodes,
    soa: &SoaNodes,
    out: &OutputBlocks,
    shininess: &[f64],
    isa: Isa,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<(Sums, f64), ConvolveError> {
    let lanes = out.lanes;
    let nblocks = out.blocks.len();
    let ntiles = nblocks.div_ceil(BLOCKS_PER_TILE);
    // Passes: (lobe indices, exponents, accurate). Lobes above ACCURATE_SHININESS get their own
    // slower passes; the irradiance sum is taken from the first pass.
    let mut passes: Vec<(Vec<usize>, Vec<f32>, bool)> = Vec::new();
    for acc in [false, true] {
        let idx: Vec<usize> = (0..shininess.len())
            .filter(|&k| (shininess[k] as f32 > ACCURATE_SHININESS) == acc)
            .collect();
        let per = if acc { MAX_ACCURATE_LOBES } else { MAX_LOBES };
        for c in idx.chunks(per) {
            passes.push((
                c.to_vec(),
                c.iter().map(|&k| shininess[k] as f32).collect(),
                acc,
            ));
        }
    }
    if passes.is_empty() {
        passes.push((Vec::new(), Vec::new(), false));
    }
    let nl = 1 + shininess.len();
    let done = AtomicUsize::new(0);
    let culled = AtomicUsize::new(0);
    let tiles = par_map(ntiles, |t| {
        let mut res: Vec<Vec<[f64; 3]>> = Vec::new();
        if cancel.load(Ordering::Relaxed) {
            return res;
        }
        let mut ranges = Vec::with_capacity(nodes.chunks.len());
        let (mut ox, mut oy, mut oz) = (vec![0f32; lanes], vec![0f32; lanes], vec![0f32; lanes]);
        for b in t * BLOCKS_PER_TILE..((t + 1) * BLOCKS_PER_TILE).min(nblocks) {
            let cone = &out.blocks[b];
            ranges.clear();
            for ch in &nodes.chunks {
                if !cone.all_negative(ch) {
                    // Merge adjacent chunks into one range: fewer f64 flushes, same sums.
                    match ranges.last_mut() {
                        Some((s, e)) if *e == ch.start && ch.end - *s <= MAX_RANGE => *e = ch.end,
                        _ => ranges.push((ch.start, ch.end)),
                    }
                }
            }
            let visited: usize = ranges.iter().map(|(s, e)| e - s).sum();
            culled.fetch_add(nodes.len() - visited, Ordering::Relaxed);
            for l in 0..lanes {
                let d = out.dirs[b * lanes + l];
                ox[l] = d.x as f32;
                oy[l] = d.y as f32;
                oz[l] = d.z as f32;
            }
            let mut block_res = vec![[0.0f64; 3]; lanes * nl];
            for (p, (idx, sh, acc)) in passes.iter().enumerate() {
                let mut bo = BlockOut {
                    irr: vec![0.0; 3 * lanes],
                    spec: vec![0.0; 3 * lanes * sh.len()],
                };
                let job = BlockJob {
                    ox: &ox,
                    oy: &oy,
                    oz: &oz,
                    shininess: sh,
                    ranges: &ranges,
                    nodes: soa,
                    accurate: *acc,
                };
                isa.run(&job, &mut bo);
                for l in 0..lanes {
                    if p == 0 {
                        block_res[l * nl] = [0, 1, 2].map(|c| bo.irr[c * lanes + l]);
                    }
                    for (k, &lobe) in idx.iter().enumerate() {
                        block_res[l * nl + 1 + lobe] =
                            [0, 1, 2].map(|c| bo.spec[(k * 3 + c) * lanes + l]);
                    }
                }
            }
            for l in 0..lanes {
                res.push(block_res[l * nl..(l + 1) * nl].to_vec());
            }
        }
        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
        progress(d, ntiles);
        res
    });
    if cancel.load(Ordering::Relaxed) {
        return Err(ConvolveError::Cancelled);
    }
    let mut sums: Sums = tiles.into_iter().flatten().collect();
    sums.truncate(out.valid);
    let frac = culled.load(Ordering::Relaxed) as f64 / (nblocks as f64 * nodes.len().max(1) as f64);
    Ok((sums, frac))
}

fn assemble(shape: MapShape, out: &OutputBlocks, lobes: &[Lobe], sums: &Sums) -> ReflectionMaps {
    let mut maps: Vec<EnvMap> = lobes
        .iter()
        .map(|_| EnvMap::constant(shape, [0.0; 3]))
        .collect();
    for (slot, s) in sums.iter().enumerate().take(out.valid) {
        let px = out.pixels[slot];
        for (k, lobe) in lobes.iter().enumerate() {
            let n = lobe.norm();
            maps[k].data_mut()[px] = s[k].map(|v| (v * n) as f32);
        }
    }
    // Pixels outside the angular disc keep the value of their continued direction, so that bilinear
    // lookups near the rim see consistent neighbours.
    fill_invalid(shape, &mut maps);
    let mut it = maps.into_iter();
    let irradiance = it.next().expect("irradiance map");
    let specular = lobes[1..]
        .iter()
        .zip(it)
        .map(|(&lobe, map)| LobeMap { lobe, map })
        .collect();
    ReflectionMaps {
        irradiance,
        specular,
    }
}

fn fill_invalid(shape: MapShape, maps: &mut [EnvMap]) {
    if shape.layout != envlight_core::Layout::Angular {
        return;
    }
    for j in 0..shape.height {
        for i in 0..shape.width {
            if shape.is_valid(i, j) {
                continue;
            }
            let (ni, nj) = shape.nearest_pixel(shape.pixel_dir(i, j));
            for m in maps.iter_mut() {
                let v = m.data()[nj * shape.width + ni];
                m.data_mut()[j * shape.width + i] = v;
            }
        }
    }
}

/// White-furnace check of the quadrature: Σ_j Ω_j·lobe(r·ω_j) at `probes` output directions, by the
/// f32 kernel on unit radiance (its ~1e-6 error is far below the 1e-3 it reports on).
fn quadrature_check(
    nodes: &InputNodes,
    out: &OutputBlocks,
    shininess: &[f64],
    isa: Isa,
    probes: usize,
    input: MapShape,
    cancel: &AtomicBool,
) -> Result<Vec<LobeQuadrature>, ConvolveError> {
    let lobes = lobes_of(shininess);
    let n = probes.min(out.valid);
    let sums = if let Some(step) = out.valid.checked_div(n) {
        let dirs: Vec<_> = (0..n).map(|p| out.dirs[p * step]).collect();
        let probe_blocks = OutputBlocks::from_dirs((0..n).collect(), dirs, isa.lanes());
        let (mut s, _) = exact_sums(
            nodes,
            &soa(nodes, true),
            &probe_blocks,
            shininess,
            isa,
            &|_, _| {},
            cancel,
        )?;
        s.truncate(n);
        s
    } else {
        vec![]
    };
    let pixel_deg = (4.0 * std::f64::consts::PI / nodes.len().max(1) as f64)
        .sqrt()
        .to_degrees();
    Ok(lobes
        .iter()
        .enumerate()
        .map(|(k, &lobe)| {
            let max_error = sums.iter().map(|s| (s[k][0] * lobe.norm() - 1.0).abs()).fold(0.0, f64::max);
            let hw = lobe.half_width().to_degrees();
            let warning = (max_error > 1e-3).then(|| {
                let factor = (max_error / 1e-3).sqrt().ceil().clamp(2.0, 16.0) as usize;
                format!(
                    "lobe s={} aliases on this input: the point quadrature misses the lobe's integral by {:.2}% (node spacing ≈ {:.2}°, lobe half-width {:.2}°); use --supersample {} (convolve: or auto, the fewest that pass) or an input of at least size {}",
                    envlight_core::lobe::fmt_shininess(lobe.exponent()),
                    100.0 * max_error,
                    pixel_deg,
                    hw,
                    factor,
                    input.size() * factor
                )
            });
            LobeQuadrature { lobe, max_error, half_width_deg: hw, warning }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_is_serialised_increasing_and_ends_each_stage_at_its_total() {
        // Stale counts are dropped, a new total starts a stage; the callback sees them in order.
        let calls = std::sync::Mutex::new(Vec::new());
        let record = |d: usize, t: usize| calls.lock().unwrap().push((d, t));
        let mono = Monotonic {
            inner: &record,
            last: std::sync::Mutex::new((0, 0)),
        };
        for (d, t) in [
            (1, 7),
            (2, 7),
            (7, 7),
            (3, 7),
            (5, 7),
            (1, 4),
            (4, 4),
            (2, 4),
        ] {
            mono.report(d, t);
        }
        assert_eq!(
            calls.into_inner().unwrap(),
            vec![(1, 7), (2, 7), (7, 7), (1, 4), (4, 4)]
        );
        // Through `convolve` with several threads: within a stage `done` grows, the last is the total.
        let map = EnvMap::from_data(
            MapShape::angular(24),
            (0..24 * 24).map(|k| [k as f32 % 7.0, 1.0, 0.5]).collect(),
        )
        .expect("shape");
        for method in [Method::Exact, Method::Fast] {
            let seen = std::sync::Mutex::new(Vec::new());
            let mut opts = ConvolveOptions::new(MapShape::angular(16), vec![5.0]);
            opts.method = method;
            convolve(
                &map,
                &opts,
                &|d, t| seen.lock().unwrap().push((d, t)),
                &AtomicBool::new(false),
            )
            .expect("convolve");
            let seen = seen.into_inner().unwrap();
            assert!(!seen.is_empty());
            for w in seen.windows(2) {
                assert!(w[1].1 != w[0].1 || w[1].0 > w[0].0, "{method:?}: {seen:?}");
            }
            let (d, t) = *seen.last().unwrap();
            assert_eq!(d, t, "{method:?}: {seen:?}");
        }
    }

    #[test]
    fn symmetric_solid_angles_equal_each_pixels_integral() {
        // Odd and even sizes (the centre row/column is its own mirror); cube and equirect take the
        // direct path.
        for shape in [
            MapShape::angular(37),
            MapShape::angular(64),
            MapShape::equirect(16),
            MapShape::cube(6),
        ] {
            let all = solid_angles(shape);
            assert_eq!(all.len(), shape.width * shape.height);
            // Against a typical pixel's solid angle: the mirrored square's boundary pieces round
            // differently, worst on sliver pixels at the rim (4.5e-16 sr on a 1.3e-7 sr sliver
            // seen, 1e-12 of a typical pixel); a wrong mirror is off by ≥ 1e-4 of one.
            let typical = 4.0 * std::f64::consts::PI / all.len() as f64;
            for j in 0..shape.height {
                for i in 0..shape.width {
                    let want = shape.solid_angle(i, j);
                    let got = all[j * shape.width + i];
                    assert!(
                        (got - want).abs() <= 1e-9 * typical,
                        "{shape:?} ({i}, {j}): {got} vs {want}"
                    );
                }
            }
        }
    }
}
