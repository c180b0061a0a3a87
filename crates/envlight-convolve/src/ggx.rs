//! Exact GGX (Trowbridge–Reitz) split-sum prefiltering: the paper's future work ("physically based
//! BRDFs", §5) with envlight's exact method (§3.2: a sum over every input node with its exact solid
//! angle).
//!
//! Under the split-sum assumption N = V = R (Karis 2013) the prefiltered radiance is a zonal
//! convolution around the reflection direction r, like the Phong lobes. With α = roughness² (the
//! perceptual roughness of glTF/Filament), c = r·ω and the half vector h = (r + ω)/|r + ω|, so that
//! (r·h)² = (1 + c)/2:
//!
//! ```text
//! D_α(h)   = α² / (π ((r·h)²(α² − 1) + 1)²)
//! P_α(r)   = (1/W(α)) ∫ L(ω) D_α(h) max(0, r·ω) dω                 (the engines' D·cos weighting)
//! W(α)     = ∫ D_α(h) max(0, r·ω) dω
//!          = 4α²/(α² − 1)² · [2 ln(2α²/(1 + α²)) + (1 − α²)/α²]    (→ 1 at α = 1, → 4 as α → 0)
//! ```
//!
//! This is what glTF-IBL-Sampler, Filament's cmgen and UE4 estimate with GGX importance sampling:
//! samples h ~ D(h)(n·h), l = reflect(−v, h), pdf(l) = D/4 at n = v, estimate Σ L(l)(n·l) / Σ (n·l).
//! Here the integral is the exact sum Σ_j L_j Ω_j D(h_j) max(0, r·ω_j) / W(α) over every input node.
//! In terms of q = |r − ω|²/4 = (1 − c)/2 the kernel is α²(1 − 2q)/(π (α² + q(1 − α²))²) for q < ½,
//! a form that keeps f32 accurate near the peak (no 1 − c cancellation, only sums of positives).
//!
//! Roughness 0 is the mirror (a delta lobe): its level is the input resampled (area-weighted) at the
//! output texels. Radiance units are the input's; a constant L gives P = L up to the quadrature error
//! of the lobe on the input nodes, which [`prefilter`] measures and reports per level.

// Lane loops index several arrays in step on purpose: that is the shape LLVM vectorises.
#![allow(clippy::needless_range_loop)]

use crate::nodes::{InputNodes, OutputBlocks};
use crate::{par_map, ConvolveError};
use envlight_core::{EnvMap, Frame, MapShape};
use glam::DVec3;
use serde::Serialize;
use std::f64::consts::PI;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// GGX α of a perceptual roughness (α = roughness², glTF and Filament).
pub fn alpha(roughness: f64) -> f64 {
    roughness * roughness
}

/// The GGX normal distribution D_α at cos θ_h = `nh` (per steradian of half vectors).
pub fn ggx_d(alpha: f64, nh: f64) -> f64 {
    let a2 = alpha * alpha;
    let t = nh * nh * (a2 - 1.0) + 1.0;
    a2 / (PI * t * t)
}

/// W(α) = ∫ D_α(h) max(0, r·ω) dω, the normalisation of the D·cos lobe (closed form; a power series
/// near α = 1 where the closed form cancels).
pub fn lobe_integral(alpha: f64) -> f64 {
    let a2 = alpha * alpha;
    let k = a2 - 1.0;
    if a2 == 0.0 {
        return 4.0;
    }
    if k.abs() < 0.5 {
        // 4α² Σ_n (n+1)(−k)ⁿ ∫_{½}^{1} (2x − 1) xⁿ dx, from (1 + kx)^−2 = Σ (n+1)(−kx)ⁿ.
        let mut sum = 0.0;
        let mut pk = 1.0;
        for n in 0..80 {
            let nf = n as f64;
            let m = 2.0 * (1.0 - 0.5f64.powi(n + 2)) / (nf + 2.0)
                - (1.0 - 0.5f64.powi(n + 1)) / (nf + 1.0);
            sum += (nf + 1.0) * pk * m;
            pk *= -k;
        }
        return 4.0 * a2 * sum;
    }
    4.0 * a2 / (k * k) * (2.0 * (2.0 * a2 / (1.0 + a2)).ln() + (1.0 - a2) / a2)
}

/// The normalised lobe at cosine c = r·ω: D_α(h)·max(0, c)/W(α); integrates to 1 over the sphere.
/// `alpha` must be > 0.
pub fn lobe(alpha: f64, c: f64) -> f64 {
    if c <= 0.0 {
        return 0.0;
    }
    ggx_d(alpha, ((1.0 + c) / 2.0).sqrt()) * c / lobe_integral(alpha)
}

/// Roughness per mip level as glTF-IBL-Sampler and glTF-Sample-Viewer use them: level k of n holds
/// roughness k/(n − 1) (the viewer reads lod = roughness·(n − 1)).
pub fn gltf_roughness_levels(n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| {
            if n > 1 {
                k as f64 / (n - 1) as f64
            } else {
                0.0
            }
        })
        .collect()
}

/// Roughness per mip level as Filament's cmgen writes them: the shader reads
/// lod = (n − 1)·r(2 − r), so level k holds r = 1 − √(1 − k/(n − 1)).
pub fn filament_roughness_levels(n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| {
            if n > 1 {
                1.0 - (1.0 - k as f64 / (n - 1) as f64).sqrt()
            } else {
                0.0
            }
        })
        .collect()
}

/// Parses `--ggx`: a comma-separated roughness list in [0, 1], or `gltf:N` / `filament:N` for the
/// engines' level mappings with N levels (1..=16).
pub fn parse_roughness_list(s: &str) -> Result<Vec<f64>, String> {
    for (prefix, f) in [
        ("gltf:", gltf_roughness_levels as fn(usize) -> Vec<f64>),
        ("filament:", filament_roughness_levels),
    ] {
        if let Some(n) = s.trim().strip_prefix(prefix) {
            let n: usize = n
                .parse()
                .map_err(|_| format!("'{s}': level count '{n}' is not a whole number"))?;
            if !(1..=16).contains(&n) {
                return Err(format!("'{s}': level count must be in 1..=16"));
            }
            return Ok(f(n));
        }
    }
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let v: f64 = part
            .parse()
            .map_err(|_| format!("roughness '{part}' is not a number"))?;
        if !(0.0..=1.0).contains(&v) {
            return Err(format!("roughness '{part}' must be in [0, 1]"));
        }
        out.push(v);
    }
    if out.is_empty() {
        return Err("empty roughness list".into());
    }
    if out.len() > 16 {
        return Err("at most 16 roughness levels (one per mip level)".into());
    }
    Ok(out)
}

/// What to compute.
#[derive(Clone, Debug)]
pub struct GgxOptions {
    /// Perceptual roughness per level, each in [0, 1].
    pub roughness: Vec<f64>,
    /// Output shape per level (same length as `roughness`).
    pub shapes: Vec<MapShape>,
    /// The outputs' file frame: texel (i, j) of level k holds the prefiltered radiance of world
    /// direction `frame.to_world() · shapes[k].pixel_dir(i, j)`.
    pub frame: Frame,
    /// k×k nodes per input pixel.
    pub supersample: usize,
    /// Probe directions of the white-furnace quadrature check (0 = skip).
    pub quadrature_probes: usize,
}

/// One prefiltered level.
#[derive(Clone, Debug)]
pub struct GgxLevel {
    /// Perceptual roughness.
    pub roughness: f64,
    /// The prefiltered radiance in the level's shape and the options' frame.
    pub map: EnvMap,
}

/// Per-level statistics.
#[derive(Clone, Debug, Serialize)]
pub struct GgxLevelReport {
    /// Perceptual roughness.
    pub roughness: f64,
    /// GGX α = roughness².
    pub alpha: f64,
    /// Output texels.
    pub output_pixels: usize,
    /// Largest |Σ_j Ω_j·lobe(r·ω_j) − 1| over the probe directions (0 for roughness 0).
    pub quadrature_error: f64,
    /// Present when the quadrature error exceeds 1e-3: what to do about it.
    pub warning: Option<String>,
    /// Seconds for this level.
    pub seconds: f64,
}

/// What [`prefilter`] did.
#[derive(Clone, Debug, Serialize)]
pub struct GgxReport {
    /// Worker threads.
    pub threads: usize,
    /// Kernel variant ("avx2+fma" or "portable").
    pub isa: &'static str,
    /// Input nodes.
    pub input_nodes: usize,
    /// Per level.
    pub levels: Vec<GgxLevelReport>,
    /// Seconds for the whole chain.
    pub wall_seconds: f64,
}

/// The prefiltered chain plus its report.
#[derive(Clone, Debug)]
pub struct GgxChain {
    /// One map per roughness level.
    pub levels: Vec<GgxLevel>,
    /// Statistics.
    pub report: GgxReport,
}

fn validate(opts: &GgxOptions) -> Result<(), ConvolveError> {
    if opts.roughness.len() != opts.shapes.len() {
        return Err(ConvolveError::Invalid(
            "one output shape per roughness level".into(),
        ));
    }
    if let Some(r) = opts
        .roughness
        .iter()
        .find(|r| !r.is_finite() || !(0.0..=1.0).contains(*r))
    {
        return Err(ConvolveError::Invalid(format!(
            "roughness {r} is not in [0, 1]"
        )));
    }
    if opts.shapes.iter().any(|s| s.pixel_count() == 0) {
        return Err(ConvolveError::Invalid("empty output map".into()));
    }
    if !(1..=64).contains(&opts.supersample) {
        return Err(ConvolveError::Invalid(
            "supersample must be in 1..=64".into(),
        ));
    }
    Ok(())
}

/// World directions of a level's valid texels, in the nodes' tiled order, in blocks of `lanes`.
fn output_blocks(shape: MapShape, frame: Frame, lanes: usize) -> OutputBlocks {
    let m = frame.to_world();
    let file = OutputBlocks::new(shape, 1);
    let dirs = file.dirs.iter().map(|d| m * *d).collect();
    OutputBlocks::from_dirs(file.pixels, dirs, lanes)
}

/// Exact GGX prefiltering of `map` for every roughness level (f32 SIMD kernel, f64 across chunks,
/// rayon under the `parallel` feature). `progress(done, total)` counts output blocks over all levels.
pub fn prefilter(
    map: &EnvMap,
    opts: &GgxOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<GgxChain, ConvolveError> {
    validate(opts)?;
    let t0 = envlight_core::clock::Stopwatch::start();
    let nodes = crate::input_nodes(map, opts.supersample, 16);
    let soa = Soa::of(&nodes);
    let total: usize = opts
        .roughness
        .iter()
        .zip(&opts.shapes)
        .filter(|(r, _)| **r > 0.0)
        .map(|(_, s)| s.pixel_count().div_ceil(LANES))
        .sum();
    let done = AtomicUsize::new(0);
    let mut levels = Vec::new();
    let mut reports = Vec::new();
    for (&roughness, &shape) in opts.roughness.iter().zip(&opts.shapes) {
        let tl = envlight_core::clock::Stopwatch::start();
        let (map_k, qerr) = if roughness == 0.0 {
            (map.resample(shape, None, Frame::Z_UP, opts.frame), 0.0)
        } else {
            let a = alpha(roughness);
            let out = output_blocks(shape, opts.frame, LANES);
            let sums = exact_sums(
                &nodes,
                &soa,
                &out,
                a,
                &|| {
                    let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                    progress(d, total);
                },
                cancel,
            )?;
            let scale = a * a / (PI * lobe_integral(a));
            let mut m = EnvMap::constant(shape, [0.0; 3]);
            for (slot, s) in sums.iter().enumerate().take(out.valid) {
                m.data_mut()[out.pixels[slot]] = s.map(|v| (v * scale) as f32);
            }
            crate::fill_invalid(shape, std::slice::from_mut(&mut m));
            (m, quadrature_error(&nodes, &out, a, opts.quadrature_probes))
        };
        let warning = (qerr > 1e-3).then(|| {
            format!(
                "GGX roughness {roughness} aliases on this input: the point quadrature misses the lobe's integral by {:.2}%; use --supersample {} or a larger input",
                100.0 * qerr,
                ((qerr / 1e-3).sqrt().ceil() as usize).clamp(2, 16)
            )
        });
        reports.push(GgxLevelReport {
            roughness,
            alpha: alpha(roughness),
            output_pixels: shape.pixel_count(),
            quadrature_error: qerr,
            warning,
            seconds: tl.seconds(),
        });
        levels.push(GgxLevel {
            roughness,
            map: map_k,
        });
    }
    Ok(GgxChain {
        levels,
        report: GgxReport {
            threads: crate::threads(),
            isa: if avx2() { "avx2+fma" } else { "portable" },
            input_nodes: nodes.len(),
            levels: reports,
            wall_seconds: t0.seconds(),
        },
    })
}

/// f64 oracle: P_α at world direction `r` as the plain sum over `nodes` with the f64 lobe
/// ([`lobe`], through the half vector: independent of the kernel's q form).
pub fn reference_at(nodes: &InputNodes, roughness: f64, r: DVec3) -> [f64; 3] {
    let a = alpha(roughness);
    let w = lobe_integral(a);
    let mut acc = [0.0f64; 3];
    for ((d, &om), l) in nodes.dirs.iter().zip(&nodes.weights).zip(&nodes.radiance) {
        let c = r.dot(*d);
        if c <= 0.0 {
            continue;
        }
        let h = (r + *d).normalize();
        let k = ggx_d(a, r.dot(h)) * c / w * om;
        for ch in 0..3 {
            acc[ch] += l[ch] as f64 * k;
        }
    }
    acc
}

/// White-furnace check: max over probe directions of |Σ_j Ω_j lobe(r·ω_j) − 1|, in f64.
fn quadrature_error(nodes: &InputNodes, out: &OutputBlocks, a: f64, probes: usize) -> f64 {
    let n = probes.min(out.valid);
    let Some(step) = out.valid.checked_div(n) else {
        return 0.0;
    };
    let w = lobe_integral(a);
    par_map(n, |p| {
        let r = out.dirs[p * step];
        let s: f64 = nodes
            .dirs
            .iter()
            .zip(&nodes.weights)
            .map(|(d, &om)| {
                let c = r.dot(*d);
                if c <= 0.0 {
                    0.0
                } else {
                    ggx_d(a, ((1.0 + c) / 2.0).sqrt()) * c / w * om
                }
            })
            .sum();
        (s - 1.0).abs()
    })
    .into_iter()
    .fold(0.0, f64::max)
}

const LANES: usize = 8;

/// Most nodes summed in f32 before a flush to f64.
const MAX_RANGE: usize = 512;

/// f32 nodes, L·Ω premultiplied.
struct Soa {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    w: [Vec<f32>; 3],
}

impl Soa {
    fn of(n: &InputNodes) -> Soa {
        let f = |g: &dyn Fn(usize) -> f64| (0..n.len()).map(|j| g(j) as f32).collect::<Vec<_>>();
        Soa {
            x: f(&|j| n.dirs[j].x),
            y: f(&|j| n.dirs[j].y),
            z: f(&|j| n.dirs[j].z),
            w: [0, 1, 2].map(|c| f(&|j| n.radiance[j][c] as f64 * n.weights[j])),
        }
    }
}

fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Σ_j w_j (1 − 2q)/(α² + q(1 − α²))² over `ranges` for the block's 8 lanes; `[channel][lane]`.
#[inline(always)]
fn block_generic(
    o: &[[f32; LANES]; 3],
    a2: f32,
    ranges: &[(usize, usize)],
    s: &Soa,
) -> [[f64; LANES]; 3] {
    let mut out = [[0.0f64; LANES]; 3];
    let b = 1.0 - a2;
    for &(start, end) in ranges {
        let mut acc = [[0.0f32; LANES]; 3];
        for j in start..end {
            let (x, y, z) = (s.x[j], s.y[j], s.z[j]);
            let (wr, wg, wb) = (s.w[0][j], s.w[1][j], s.w[2][j]);
            for l in 0..LANES {
                let dx = o[0][l] - x;
                let dy = o[1][l] - y;
                let dz = o[2][l] - z;
                let q = 0.25 * (dx * dx + dy * dy + dz * dz);
                let den = a2 + q * b;
                let g = (1.0 - 2.0 * q) / (den * den);
                let g = if q < 0.5 { g } else { 0.0 };
                acc[0][l] += g * wr;
                acc[1][l] += g * wg;
                acc[2][l] += g * wb;
            }
        }
        for c in 0..3 {
            for l in 0..LANES {
                out[c][l] += acc[c][l] as f64;
            }
        }
    }
    out
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn block_avx2(
    o: &[[f32; LANES]; 3],
    a2: f32,
    ranges: &[(usize, usize)],
    s: &Soa,
) -> [[f64; LANES]; 3] {
    block_generic(o, a2, ranges, s)
}

fn block(
    use_avx2: bool,
    o: &[[f32; LANES]; 3],
    a2: f32,
    ranges: &[(usize, usize)],
    s: &Soa,
) -> [[f64; LANES]; 3] {
    #[cfg(target_arch = "x86_64")]
    if use_avx2 {
        // SAFETY: the caller checked that the CPU has AVX2 and FMA.
        return unsafe { block_avx2(o, a2, ranges, s) };
    }
    let _ = use_avx2;
    block_generic(o, a2, ranges, s)
}

/// Unnormalised sums Σ_j L_j Ω_j (1 − 2q)/(α² + q(1 − α²))² per output slot.
fn exact_sums(
    nodes: &InputNodes,
    soa: &Soa,
    out: &OutputBlocks,
    a: f64,
    tick: &(dyn Fn() + Sync),
    cancel: &AtomicBool,
) -> Result<Vec<[f64; 3]>, ConvolveError> {
    let a2 = (a * a) as f32;
    let use_avx2 = avx2();
    let blocks = par_map(out.blocks.len(), |b| {
        if cancel.load(Ordering::Relaxed) {
            return [[0.0; LANES]; 3];
        }
        let cone = &out.blocks[b];
        let mut ranges: Vec<(usize, usize)> = Vec::new();
        for ch in &nodes.chunks {
            // Exact cull: the lobe is zero wherever r·ω ≤ 0.
            if !cone.all_negative(ch) {
                match ranges.last_mut() {
                    Some((s, e)) if *e == ch.start && ch.end - *s <= MAX_RANGE => *e = ch.end,
                    _ => ranges.push((ch.start, ch.end)),
                }
            }
        }
        let mut o = [[0.0f32; LANES]; 3];
        for l in 0..LANES {
            let d = out.dirs[b * LANES + l];
            o[0][l] = d.x as f32;
            o[1][l] = d.y as f32;
            o[2][l] = d.z as f32;
        }
        let r = block(use_avx2, &o, a2, &ranges, soa);
        tick();
        r
    });
    if cancel.load(Ordering::Relaxed) {
        return Err(ConvolveError::Cancelled);
    }
    let mut sums = Vec::with_capacity(out.pixels.len());
    for r in blocks {
        for l in 0..LANES {
            sums.push([r[0][l], r[1][l], r[2][l]]);
        }
    }
    sums.truncate(out.valid);
    Ok(sums)
}

/// The split-sum DFG term (Karis 2013) by quadrature: for n·v = `nv` and perceptual roughness
/// `roughness`, returns (A, B) with ∫ f_spec(v, l) (n·l) dl = F0·A + B for Schlick's Fresnel
/// F = F0 + (1 − F0)(1 − v·h)⁵, GGX D and the height-correlated Smith visibility (Heitz 2014, as in
/// Filament). `n` Gauss–Legendre nodes per dimension over the half-vector hemisphere.
pub fn dfg(nv: f64, roughness: f64, n: usize) -> (f64, f64) {
    let a = alpha(roughness).max(1e-6);
    let a2 = a * a;
    let nv = nv.clamp(1e-6, 1.0);
    let sv = (1.0 - nv * nv).max(0.0).sqrt();
    let gl = gauss_legendre(n);
    // Half vectors by t = tan²θ_h mapped through u = t/(α² + t) ∈ [0, 1): D·cosθ_h dω_h = du dφ/(2π),
    // which puts the quadrature nodes where the lobe is. n·l = 2(v·h)(n·h) − n·v > 0 ⇔ cos φ > κ(u):
    // φ runs over [0, φ_max(u)] only (twice, by symmetry about the plane of v), and the u range is
    // split where κ crosses ±1 (kinks of φ_max), so both integrands are smooth for Gauss–Legendre.
    let angles = |u: f64| {
        let t = a2 * u / (1.0 - u).max(1e-300);
        ((1.0 / (1.0 + t)).sqrt(), (t / (1.0 + t)).sqrt())
    };
    let kappa = |u: f64| {
        let (ch, sh) = angles(u);
        let num = nv / (2.0 * ch) - nv * ch;
        if sv * sh > 0.0 {
            num / (sv * sh)
        } else if num < 0.0 {
            -2.0
        } else {
            2.0
        }
    };
    let mut cuts = vec![0.0];
    let grid = 2048;
    for k in 0..grid {
        let (u0, u1) = (k as f64 / grid as f64, (k + 1) as f64 / grid as f64);
        for level in [-1.0, 1.0] {
            let (f0, f1) = (kappa(u0) - level, kappa(u1) - level);
            if f0 * f1 < 0.0 {
                let (mut lo, mut hi) = (u0, u1);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if (kappa(mid) - level) * f0 > 0.0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                cuts.push(0.5 * (lo + hi));
            }
        }
    }
    cuts.push(1.0);
    cuts.sort_by(f64::total_cmp);
    let (mut sa, mut sb) = (0.0, 0.0);
    for seg in cuts.windows(2) {
        let (u0, u1) = (seg[0], seg[1]);
        for &(xu, wu) in &gl {
            let u = u0 + 0.5 * (u1 - u0) * (xu + 1.0);
            let (ch, sh) = angles(u);
            let k = kappa(u);
            if k >= 1.0 {
                continue;
            }
            let phi_max = k.max(-1.0).acos();
            for &(xp, wp) in &gl {
                let phi = 0.5 * phi_max * (xp + 1.0);
                let vh = sv * sh * phi.cos() + nv * ch;
                let nl = 2.0 * vh * ch - nv;
                if vh <= 0.0 || nl <= 0.0 {
                    continue;
                }
                // pdf(h) = D·cosθ_h → pdf(l) = D·cosθ_h/(4 v·h); integrand f·(n·l)/pdf(l)
                // = 4·V·(n·l)·(v·h)/cosθ_h with V = G/(4 n·l n·v).
                let lv = nv * (nl * nl * (1.0 - a2) + a2).sqrt();
                let ll = nl * (nv * nv * (1.0 - a2) + a2).sqrt();
                let g = 4.0 * (0.5 / (lv + ll)) * nl * vh / ch;
                let fc = (1.0 - vh).powi(5);
                // du over the segment, dφ/π over [0, φ_max].
                let w = 0.5 * (u1 - u0) * wu * 0.5 * wp * phi_max / PI;
                sa += w * (1.0 - fc) * g;
                sb += w * fc * g;
            }
        }
    }
    (sa, sb)
}

/// Gauss–Legendre nodes and weights on [−1, 1]: the core's [0, 1] rule, mapped.
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    envlight_core::layout::gauss_legendre_nodes(n)
        .into_iter()
        .map(|(x, w)| (2.0 * x - 1.0, 2.0 * w))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫ f over [0, 1] by composite Simpson with `n` (even) panels.
    fn simpson(f: impl Fn(f64) -> f64, n: usize) -> f64 {
        let h = 1.0 / n as f64;
        let mut s = f(0.0) + f(1.0);
        for i in 1..n {
            s += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * h / 3.0
    }

    #[test]
    fn lobe_integral_matches_quadrature() {
        // W(α) = 2π ∫_0^1 D(√((1+c)/2))·c dc; substitute c = 1 − s² ... plain Simpson is enough for
        // α ≥ 0.2, whose lobe spans many panels of 2e-6.
        for &a in &[0.04, 0.09, 0.2, 0.5, 0.8, 0.99, 1.0, 1.01] {
            let q = 2.0 * PI * simpson(|c| ggx_d(a, ((1.0 + c) / 2.0).sqrt()) * c, 200_000);
            let w = lobe_integral(a);
            assert!(
                (w / q - 1.0).abs() < 1e-7,
                "α={a}: closed form {w}, quadrature {q}"
            );
        }
        assert!((lobe_integral(1.0) - 1.0).abs() < 1e-14);
        // Both branches agree where they meet (|α² − 1| = ½).
        let a = 0.5f64.sqrt();
        let (lo, hi) = (
            lobe_integral(a * (1.0 - 1e-9)),
            lobe_integral(a * (1.0 + 1e-9)),
        );
        assert!((lo / hi - 1.0).abs() < 1e-8, "{lo} {hi}");
    }

    #[test]
    fn level_mappings() {
        assert_eq!(gltf_roughness_levels(6), vec![0.0, 0.2, 0.4, 0.6, 0.8, 1.0]);
        for (k, r) in filament_roughness_levels(5).iter().enumerate() {
            // Filament's shader: lod = (n − 1)·r(2 − r).
            assert!((4.0 * r * (2.0 - r) - k as f64).abs() < 1e-12);
        }
        assert_eq!(
            parse_roughness_list("0, 0.5,1").unwrap(),
            vec![0.0, 0.5, 1.0]
        );
        assert!(parse_roughness_list("0.5,1.5").is_err());
        assert!(parse_roughness_list("gltf:0").is_err());
        assert!(parse_roughness_list("x").is_err());
        assert_eq!(parse_roughness_list("gltf:3").unwrap(), vec![0.0, 0.5, 1.0]);
    }
}
