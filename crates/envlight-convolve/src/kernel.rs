//! The production kernel: f32, structure of arrays, one block of `L` output directions (one SIMD
//! register per quantity) against a stream of input nodes, all lobes in one pass (the paper's MRT
//! idea: the cosine c = r·ω and log₂ c are computed once per pair and shared by every lobe).
//!
//! Per pair: c by 3 FMAs; the irradiance lobe max(0, c)·L by 3 FMAs; log₂ c once; per Phong lobe
//! 2^(s·log₂ c) by a degree-4 minimax polynomial with exponent bit assembly (relative error ≤ 2.7e-6), masked to 0 where c ≤ 0, and 3 FMAs. Accumulation is f32 within
//! one input chunk (≤ 256 nodes) and f64 across chunks, so the sum over 10⁶ nodes keeps f32 accuracy.
//!
//! The same generic code is instantiated for AVX-512 (16 lanes), AVX2+FMA (8 lanes) and a portable
//! build (8 lanes, no FMA, also wasm32) and chosen at run time.

// Lane loops index several arrays in step on purpose: that is the shape LLVM vectorises.
#![allow(clippy::needless_range_loop)]

/// f32 SoA copy of the input nodes with L·Ω premultiplied.
#[derive(Clone, Debug, Default)]
pub struct SoaNodes {
    /// Direction x.
    pub x: Vec<f32>,
    /// Direction y.
    pub y: Vec<f32>,
    /// Direction z.
    pub z: Vec<f32>,
    /// Red radiance × solid angle.
    pub r: Vec<f32>,
    /// Green radiance × solid angle.
    pub g: Vec<f32>,
    /// Blue radiance × solid angle.
    pub b: Vec<f32>,
}

/// Most lobes one kernel instance evaluates (more are done in further passes).
pub const MAX_LOBES: usize = 8;

/// Most lobes of one accurate pass (the extra live values of q would spill registers beyond).
pub const MAX_ACCURATE_LOBES: usize = 4;

/// Above this shininess the plain f32 cosine's rounding (≈ s·6e-8 relative after the power,
/// 1.2e-5 here) is no longer below the kernel's 1e-5: such lobes get accurate passes.
pub const ACCURATE_SHININESS: f32 = 200.0;

/// Per-block input: directions of the block's lanes, active chunk ranges.
pub struct BlockJob<'a> {
    /// Lane directions x (length = lanes).
    pub ox: &'a [f32],
    /// Lane directions y.
    pub oy: &'a [f32],
    /// Lane directions z.
    pub oz: &'a [f32],
    /// Phong exponents of this pass (≤ [`MAX_LOBES`]).
    pub shininess: &'a [f32],
    /// Node ranges to visit.
    pub ranges: &'a [(usize, usize)],
    /// Narrow lobes: take log₂ c from q = ½|r − ω|² near the peak ([`log2_cos`]; at most
    /// [`MAX_ACCURATE_LOBES`] lobes). Slower, so only passes of lobes above [`ACCURATE_SHININESS`].
    pub accurate: bool,
    /// The nodes.
    pub nodes: &'a SoaNodes,
}

/// Block results: sums Σ L·Ω·max(0,c) (irradiance) and Σ L·Ω·max(0,c)^s per lobe, unnormalised, f64,
/// laid out `[channel][lane]` and `[lobe][channel][lane]` in flat vectors.
pub struct BlockOut {
    /// Irradiance sums, 3 × lanes.
    pub irr: Vec<f64>,
    /// Lobe sums, lobes × 3 × lanes.
    pub spec: Vec<f64>,
}

const SQRT2: f32 = std::f32::consts::SQRT_2;
const MAGIC: f32 = 12_582_912.0; // 1.5·2^23: adding it rounds to an integer in the mantissa.

/// max(a, b) for a non-NaN `b` (NaN `a` gives `b`, as `f32::max` does). Why not `f32::max`: wasm's
/// `f32.max` propagates NaN, so on wasm32 `f32::max` is a call to compiler-builtins' `fmaxf` per
/// lane, which also stops the loop from vectorising; a compare and select is one `f32x4.pmax`.
#[inline(always)]
fn maxf(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

#[inline(always)]
pub(crate) fn fmadd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// log₂ c of a cosine c ∈ (0, 1], given also q = ½|r − ω|², which equals 1 − c for unit vectors
/// but is accurate to f32's *relative* precision where c is near 1: there the cosine's absolute
/// rounding (≈ 6e-8) becomes s·6e-8 relative after the power (3e-4 at s = 5000). For c > 1/√2,
/// ln c = 2 atanh(y) with y = (c − 1)/(c + 1) = −q/(2 − q) (|y| ≤ 0.1716, the same series as
/// the general path); below, the exponent bits + the same atanh series in y = (m−1)/(m+1) of the
/// mantissa m ∈ [1/√2, √2]. Normalisation errors of the f32 vectors
/// cancel in q to first order (½|r−ω|² = 1 − r·ω/(|r||ω|) + O(ε·q)).
#[inline(always)]
fn log2_cos<const FMA: bool>(c: f32, q: f32) -> f32 {
    let bits = c.to_bits() as i32;
    let mut e = (bits >> 23) - 127;
    let mut m = f32::from_bits(((bits & 0x007f_ffff) | 0x3f80_0000) as u32);
    let big = m > SQRT2;
    m = if big { m * 0.5 } else { m };
    e += big as i32;
    let near = q < 0.292_893_2;
    let num = if near { -q } else { m - 1.0 };
    let den = if near { 2.0 - q } else { m + 1.0 };
    let e = if near { 0 } else { e };
    let y = num / den;
    let y2 = y * y;
    // 2/ln2 · (y + y³/3 + y⁵/5 + y⁷/7 + y⁹/9)
    let mut p = fmadd::<FMA>(y2, 0.320_598_5, 0.412_198_57);
    p = fmadd::<FMA>(p, y2, 0.577_078_04);
    p = fmadd::<FMA>(p, y2, 0.961_796_7);
    p = fmadd::<FMA>(p, y2, 2.885_39);
    fmadd::<FMA>(p, y, e as f32)
}

/// Below 2^EXP2_FLUSH a lobe weight is 0. Why: w·L·Ω with w near 2^-125 is a subnormal f32, and
/// every FMA that produces one takes a microcode assist (~100 cycles on x86, and wasm on x86 hosts
/// runs without flush-to-zero): the spot check's scattered pixels ran 8× slower for it. A weight
/// under 2^-60 (8.7e-19 of the lobe's peak) is far below the kernel's 1e-5, and products with any
/// L·Ω ≥ 2^-66 stay normal.
pub const EXP2_FLUSH: f32 = -60.0;

/// 2^t for t ∈ [EXP2_FLUSH, 0] (0 below): k = t + 1.5·2²³ rounds t to n in k's low mantissa bits,
/// f = t − n ∈ [−½, ½], a degree-4 minimax fit of 2^f (relative error 2.7e-6, within the 1e-5 the
/// kernel promises; one FMA fewer per lobe-pair than degree 5, and the kernel is FMA-bound), and
/// 2^n applied by adding n to the result's exponent field (k's bits shifted left by 23 are n·2²³
/// modulo 2³²).
#[inline(always)]
fn exp2_fast<const FMA: bool>(t: f32) -> f32 {
    let keep = t >= EXP2_FLUSH;
    let t = maxf(t, EXP2_FLUSH);
    let k = t + MAGIC;
    let f = t - (k - MAGIC);
    let mut p = fmadd::<FMA>(f, 0.009_570_102, 0.055_917_86);
    p = fmadd::<FMA>(p, f, 0.240_247_44);
    p = fmadd::<FMA>(p, f, 0.693_121_8);
    p = fmadd::<FMA>(p, f, 0.999_999_3);
    let w = f32::from_bits(p.to_bits().wrapping_add(k.to_bits() << 23));
    if keep {
        w
    } else {
        0.0
    }
}

/// Evaluates one block. `L` lanes, `K` Phong lobes (`job.shininess.len() == K`).
#[inline(always)]
fn block<const L: usize, const K: usize, const FMA: bool, const ACC: bool>(
    job: &BlockJob,
    out: &mut BlockOut,
) {
    let ox: [f32; L] = job.ox.try_into().expect("lane count");
    let oy: [f32; L] = job.oy.try_into().expect("lane count");
    let oz: [f32; L] = job.oz.try_into().expect("lane count");
    let s: [f32; K] = job.shininess.try_into().expect("lobe count");
    let n = job.nodes;
    let mut irr64 = [[0.0f64; L]; 3];
    let mut spec64 = [[[0.0f64; L]; 3]; K];
    for &(start, end) in job.ranges {
        let mut irr = [[0.0f32; L]; 3];
        let mut spec = [[[0.0f32; L]; 3]; K];
        let (xs, ys, zs) = (&n.x[start..end], &n.y[start..end], &n.z[start..end]);
        let (rs, gs, bs) = (&n.r[start..end], &n.g[start..end], &n.b[start..end]);
        if K == 0 {
            // Irradiance only (the tree's horizon cells): max(0, c)·L, two nodes per step into
            // separate accumulators (the FMA chains' latency, not their count, bounds this loop).
            let mut irr2 = [[0.0f32; L]; 3];
            let pairs = xs.len() / 2;
            for p in 0..pairs {
                let (j0, j1) = (2 * p, 2 * p + 1);
                for l in 0..L {
                    let c0 =
                        fmadd::<FMA>(ox[l], xs[j0], fmadd::<FMA>(oy[l], ys[j0], oz[l] * zs[j0]));
                    let c1 =
                        fmadd::<FMA>(ox[l], xs[j1], fmadd::<FMA>(oy[l], ys[j1], oz[l] * zs[j1]));
                    let (c0, c1) = (maxf(c0, 0.0), maxf(c1, 0.0));
                    irr[0][l] = fmadd::<FMA>(c0, rs[j0], irr[0][l]);
                    irr[1][l] = fmadd::<FMA>(c0, gs[j0], irr[1][l]);
                    irr[2][l] = fmadd::<FMA>(c0, bs[j0], irr[2][l]);
                    irr2[0][l] = fmadd::<FMA>(c1, rs[j1], irr2[0][l]);
                    irr2[1][l] = fmadd::<FMA>(c1, gs[j1], irr2[1][l]);
                    irr2[2][l] = fmadd::<FMA>(c1, bs[j1], irr2[2][l]);
                }
            }
            if xs.len() % 2 == 1 {
                let j = xs.len() - 1;
                for l in 0..L {
                    let c = fmadd::<FMA>(ox[l], xs[j], fmadd::<FMA>(oy[l], ys[j], oz[l] * zs[j]));
                    let c = maxf(c, 0.0);
                    irr2[0][l] = fmadd::<FMA>(c, rs[j], irr2[0][l]);
                    irr2[1][l] = fmadd::<FMA>(c, gs[j], irr2[1][l]);
                    irr2[2][l] = fmadd::<FMA>(c, bs[j], irr2[2][l]);
                }
            }
            for ch in 0..3 {
                for l in 0..L {
                    irr64[ch][l] += irr[ch][l] as f64 + irr2[ch][l] as f64;
                }
            }
            continue;
        }
        for j in 0..xs.len() {
            let (wx, wy, wz) = (xs[j], ys[j], zs[j]);
            let lr = [rs[j], gs[j], bs[j]];
            for l in 0..L {
                let c = fmadd::<FMA>(ox[l], wx, fmadd::<FMA>(oy[l], wy, oz[l] * wz));
                // Mask the radiance once per pair (not each lobe): every lobe is 0 where c ≤ 0.
                let pos = c > 0.0;
                let lm = lr.map(|v| if pos { v } else { 0.0 });
                let cc = maxf(c, 1e-30);
                for ch in 0..3 {
                    irr[ch][l] = fmadd::<FMA>(cc, lm[ch], irr[ch][l]);
                }
                let q = if ACC {
                    let (dx, dy, dz) = (ox[l] - wx, oy[l] - wy, oz[l] - wz);
                    0.5 * fmadd::<FMA>(dx, dx, fmadd::<FMA>(dy, dy, dz * dz))
                } else {
                    1.0 // the general path of log2_cos: log₂ of the f32 cosine
                };
                let lg = log2_cos::<FMA>(cc, q);
                for k in 0..K {
                    let w = exp2_fast::<FMA>(s[k] * lg);
                    for ch in 0..3 {
                        spec[k][ch][l] = fmadd::<FMA>(w, lm[ch], spec[k][ch][l]);
                    }
                }
            }
        }
        for ch in 0..3 {
            for l in 0..L {
                irr64[ch][l] += irr[ch][l] as f64;
                for k in 0..K {
                    spec64[k][ch][l] += spec[k][ch][l] as f64;
                }
            }
        }
    }
    for ch in 0..3 {
        for l in 0..L {
            out.irr[ch * L + l] += irr64[ch][l];
            for k in 0..K {
                out.spec[(k * 3 + ch) * L + l] += spec64[k][ch][l];
            }
        }
    }
}

macro_rules! dispatch_k {
    ($lanes:literal, $fma:literal, $job:expr, $out:expr) => {
        match ($job.accurate, $job.shininess.len()) {
            (false, 0) => block::<$lanes, 0, $fma, false>($job, $out),
            (false, 1) => block::<$lanes, 1, $fma, false>($job, $out),
            (false, 2) => block::<$lanes, 2, $fma, false>($job, $out),
            (false, 3) => block::<$lanes, 3, $fma, false>($job, $out),
            (false, 4) => block::<$lanes, 4, $fma, false>($job, $out),
            (false, 5) => block::<$lanes, 5, $fma, false>($job, $out),
            (false, 6) => block::<$lanes, 6, $fma, false>($job, $out),
            (false, 7) => block::<$lanes, 7, $fma, false>($job, $out),
            (false, 8) => block::<$lanes, 8, $fma, false>($job, $out),
            (true, 1) => block::<$lanes, 1, $fma, true>($job, $out),
            (true, 2) => block::<$lanes, 2, $fma, true>($job, $out),
            (true, 3) => block::<$lanes, 3, $fma, true>($job, $out),
            (true, 4) => block::<$lanes, 4, $fma, true>($job, $out),
            (a, n) => panic!("{n} lobes in one pass (accurate: {a}; at most {MAX_LOBES}, {MAX_ACCURATE_LOBES})"),
        }
    };
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
unsafe fn run_avx512(job: &BlockJob, out: &mut BlockOut) {
    dispatch_k!(16, true, job, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2(job: &BlockJob, out: &mut BlockOut) {
    dispatch_k!(8, true, job, out)
}

/// The irradiance-only block (K = 0, 4 lanes) in wasm SIMD: LLVM leaves [`block`]'s two-node
/// loop scalar on wasm32 (48 `f32.mul` per step). The same operations in the same order, so the
/// same sums bit for bit.
#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
fn irradiance_wasm(job: &BlockJob, out: &mut BlockOut) {
    use core::arch::wasm32::*;
    let ld = |v: &[f32]| f32x4(v[0], v[1], v[2], v[3]);
    let (ox, oy, oz) = (ld(job.ox), ld(job.oy), ld(job.oz));
    let n = job.nodes;
    let zero = f32x4_splat(0.0);
    let hi = |v: v128| i32x4_shuffle::<2, 3, 0, 1>(v, v);
    let mut acc = [f64x2_splat(0.0); 6];
    for &(start, end) in job.ranges {
        let xs = &n.x[start..end];
        let len = xs.len();
        let (ys, zs) = (&n.y[start..start + len], &n.z[start..start + len]);
        let (rs, gs, bs) = (
            &n.r[start..start + len],
            &n.g[start..start + len],
            &n.b[start..start + len],
        );
        let cos = |j: usize| {
            let c = f32x4_add(
                f32x4_mul(ox, f32x4_splat(xs[j])),
                f32x4_add(
                    f32x4_mul(oy, f32x4_splat(ys[j])),
                    f32x4_mul(oz, f32x4_splat(zs[j])),
                ),
            );
            // pmax(0, c) = 0 < c ? c : 0: max(0, c), and 0 for NaN as f32::max gives.
            f32x4_pmax(zero, c)
        };
        let add = |a: &mut [v128; 3], c: v128, j: usize| {
            a[0] = f32x4_add(f32x4_mul(c, f32x4_splat(rs[j])), a[0]);
            a[1] = f32x4_add(f32x4_mul(c, f32x4_splat(gs[j])), a[1]);
            a[2] = f32x4_add(f32x4_mul(c, f32x4_splat(bs[j])), a[2]);
        };
        let (mut a, mut b) = ([zero; 3], [zero; 3]);
        for p in 0..len / 2 {
            let (j0, j1) = (2 * p, 2 * p + 1);
            let (c0, c1) = (cos(j0), cos(j1));
            add(&mut a, c0, j0);
            add(&mut b, c1, j1);
        }
        if len % 2 == 1 {
            add(&mut b, cos(len - 1), len - 1);
        }
        for ch in 0..3 {
            let lo = f64x2_add(
                f64x2_promote_low_f32x4(a[ch]),
                f64x2_promote_low_f32x4(b[ch]),
            );
            let up = f64x2_add(
                f64x2_promote_low_f32x4(hi(a[ch])),
                f64x2_promote_low_f32x4(hi(b[ch])),
            );
            acc[2 * ch] = f64x2_add(acc[2 * ch], lo);
            acc[2 * ch + 1] = f64x2_add(acc[2 * ch + 1], up);
        }
    }
    for ch in 0..3 {
        out.irr[ch * 4] += f64x2_extract_lane::<0>(acc[2 * ch]);
        out.irr[ch * 4 + 1] += f64x2_extract_lane::<1>(acc[2 * ch]);
        out.irr[ch * 4 + 2] += f64x2_extract_lane::<0>(acc[2 * ch + 1]);
        out.irr[ch * 4 + 3] += f64x2_extract_lane::<1>(acc[2 * ch + 1]);
    }
}

fn run_portable(job: &BlockJob, out: &mut BlockOut) {
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    if job.shininess.is_empty() {
        return irradiance_wasm(job, out);
    }
    // wasm32: 4 lanes, one v128 per row of `irradiance_wasm` (the general kernel costs about the
    // same at 4 and 8 lanes there).
    #[cfg(target_arch = "wasm32")]
    dispatch_k!(4, false, job, out);
    #[cfg(not(target_arch = "wasm32"))]
    dispatch_k!(8, false, job, out)
}

/// An instruction-set variant of the kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512F, 16 lanes.
    Avx512,
    /// AVX2 + FMA, 8 lanes.
    Avx2,
    /// Portable code (SSE2 / wasm32), 8 lanes.
    Portable,
}

impl Isa {
    /// The best variant this CPU runs.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// Whether this CPU can run the variant.
    pub fn supported(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// SIMD lanes (output directions per block).
    pub fn lanes(self) -> usize {
        match self {
            Isa::Avx512 => 16,
            #[cfg(target_arch = "wasm32")]
            Isa::Portable => 4,
            _ => 8,
        }
    }

    /// Name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2+fma",
            Isa::Portable => "portable",
        }
    }

    /// Runs one block; `job` must have `self.lanes()` lanes and ≤ [`MAX_LOBES`] lobes.
    pub fn run(self, job: &BlockJob, out: &mut BlockOut) {
        assert!(
            self.supported(),
            "{} is not supported on this CPU",
            self.name()
        );
        match self {
            // SAFETY: the CPU supports the target features (checked just above).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { run_avx512(job, out) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { run_avx2(job, out) },
            _ => run_portable(job, out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log2_and_exp2_are_accurate() {
        let mut worst_log = 0.0f64;
        let mut x = 1e-30f32;
        while x <= 1.0 {
            let got = log2_cos::<false>(x, 1.0) as f64;
            let want = (x as f64).log2();
            worst_log = worst_log.max((got - want).abs() / want.abs().max(1.0));
            x *= 1.0001;
        }
        assert!(worst_log < 3e-7, "log2 error {worst_log}");
        let mut worst_exp = 0.0f64;
        assert_eq!(exp2_fast::<true>(EXP2_FLUSH - 0.01), 0.0);
        assert_eq!(exp2_fast::<true>(-1e30), 0.0);
        let mut t = EXP2_FLUSH;
        while t <= 0.0 {
            let got = exp2_fast::<true>(t) as f64;
            let want = (t as f64).exp2();
            worst_exp = worst_exp.max((got / want - 1.0).abs());
            t += 0.000_37;
        }
        assert!(worst_exp < 3e-6, "exp2 error {worst_exp}");
    }

    #[test]
    fn narrow_lobes_keep_f32_relative_accuracy_near_the_peak() {
        // (r·ω)^s for f32 unit vectors a small angle θ apart, s up to 1e4, against f64 pow of the
        // f64 cosine of the same f32 vectors: the plain f32 dot would be s·6e-8 off (6e-4 here).
        let mut worst = 0.0f64;
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..20000 {
            let (z, ph) = (2.0 * rnd() - 1.0, 2.0 * std::f64::consts::PI * rnd());
            let r = [
                (1.0 - z * z).sqrt() * ph.cos(),
                (1.0 - z * z).sqrt() * ph.sin(),
                z,
            ];
            let th = 0.05 * rnd();
            // A perpendicular unit vector to tilt r by θ.
            let t0 = if r[2].abs() < 0.9 {
                [0.0, 0.0, 1.0]
            } else {
                [1.0, 0.0, 0.0]
            };
            let mut p = [
                r[1] * t0[2] - r[2] * t0[1],
                r[2] * t0[0] - r[0] * t0[2],
                r[0] * t0[1] - r[1] * t0[0],
            ];
            let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            p = p.map(|v| v / n);
            let w: [f64; 3] = [0, 1, 2].map(|i| r[i] * th.cos() + p[i] * th.sin());
            let (r32, w32) = (r.map(|v| v as f32), w.map(|v| v as f32));
            let c = r32[0] * w32[0] + r32[1] * w32[1] + r32[2] * w32[2];
            let d = [0, 1, 2].map(|i| r32[i] - w32[i]);
            let q = 0.5 * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            let (rf, wf) = (r32.map(|v| v as f64), w32.map(|v| v as f64));
            let dot = rf[0] * wf[0] + rf[1] * wf[1] + rf[2] * wf[2];
            let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let c64 = dot / (norm(rf) * norm(wf));
            for s in [1000.0f32, 5000.0, 10000.0] {
                let want = c64.powf(s as f64);
                if want < 1e-20 {
                    continue;
                }
                let got = exp2_fast::<true>(s * log2_cos::<true>(c.max(1e-30), q)) as f64;
                worst = worst.max((got / want - 1.0).abs());
            }
        }
        assert!(worst < 2e-5, "relative error {worst}");
    }

    #[test]
    fn pow_matches_f64_within_1e5() {
        for &s in &[0.5f32, 1.0, 5.0, 20.0, 60.0, 160.0, 1000.0] {
            for k in 1..1000 {
                let c = k as f32 / 1000.0;
                let got = exp2_fast::<true>(s * log2_cos::<true>(c, 1.0 - c)) as f64;
                let want = (c as f64).powf(s as f64);
                // Weights below 2^EXP2_FLUSH are flushed to 0 (a hair above: rounding of s·log₂ c).
                if want > (EXP2_FLUSH as f64 + 0.01).exp2() {
                    assert!(
                        (got / want - 1.0).abs() < 1e-5 * (1.0 + s as f64 / 160.0),
                        "s={s} c={c} {got} {want}"
                    );
                } else {
                    assert!(
                        got <= (EXP2_FLUSH as f64 + 0.02).exp2(),
                        "s={s} c={c} {got}"
                    );
                }
            }
        }
    }
}
