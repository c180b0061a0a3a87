//! Spherical-harmonic convolution of zonal lobes with a-priori error bounds (Funk–Hecke).
//!
//! A zonal lobe K(r·ω) acts on spherical harmonics diagonally: K(t) = Σ_l (2l+1)/(4π) λ_l P_l(t), so
//! the exact point sum E(r) = Σ_j v_j K(r·ω_j) (v_j = L_j Ω_j) equals Σ_lm λ_l c_lm Y_lm(r) with the
//! *point-sum* coefficients c_lm = Σ_j v_j Y*_lm(ω_j). Truncating at l ≤ L leaves
//! |ΔE| ≤ τ_L · Σ_j |v_j|, τ_L = Σ_{l>L} (2l+1)/(4π) |λ_l| (|P_l| ≤ 1).
//!
//! The transforms run on an equiangular (θ, φ) grid, θ_q = (q+½)h, φ_n = n·h, h = π/Nθ, so that
//! every ring is separable (FFT in φ, Legendre recursion in θ):
//!
//! * analysis: each input node is *spread* onto the grid with the transpose of tensor p-point
//!   Lagrange interpolation, so c_lm = Σ_q V_q Y*_lm(ω_q) exactly on the grid. The error against the
//!   point sum is the interpolation error of the band-limited function K_L(r, ·) at the nodes;
//! * synthesis: each lobe's band-limited E_L is evaluated on a grid and interpolated to the output
//!   directions with the same interpolant.
//!
//! On the double-Fourier-sphere torus (θ ∈ [−π, π), (−θ, φ) ≡ (θ, φ+π)) both functions are
//! trigonometric polynomials of degree ≤ L in θ and in φ, so Bernstein's inequality gives
//! ‖∂ᵖf‖ ≤ Lᵖ‖f‖ and the tensor interpolation error is ≤ (1 + Λ_p)·(hL)ᵖ·π_p/p!·‖f‖ with π_p the
//! maximum of the nodal polynomial over the central interval and Λ_p the Lebesgue constant — both
//! computed here, not guessed. ‖K_L‖ ≤ A_L = Σ_{l≤L} (2l+1)/(4π)|λ_l| and ‖E_L‖ ≤ A_L·Σ|v_j|.

// Channel loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

use crate::kernel::Isa;
use envlight_core::Lobe;
use glam::DVec3;
use realfft::num_complex::Complex64;
use realfft::RealFftPlanner;
use std::f64::consts::PI;
use std::sync::OnceLock;

/// Highest degree the Funk–Hecke tables go to.
pub const L_TABLE: usize = 8192;

/// λ_l for l = 0..=L_TABLE: λ_l = 2π ∫ K(t) P_l(t) dt for the normalised lobe. For max(0,t)^s the
/// integral over [0, 1] has the closed form I_0 = 1/(s+1), I_1 = 1/(s+2),
/// I_{l+2} = I_l (s − l)/(s + l + 3) (Gradshteyn–Ryzhik 7.126.2), so λ_0 = 1 (white furnace).
pub fn funk_hecke(lobe: Lobe) -> Vec<f64> {
    let s = lobe.exponent();
    let c = 2.0 * PI * lobe.norm();
    let mut i = vec![0.0f64; L_TABLE + 1];
    i[0] = 1.0 / (s + 1.0);
    i[1] = 1.0 / (s + 2.0);
    for l in 0..L_TABLE - 1 {
        let lf = l as f64;
        i[l + 2] = i[l] * (s - lf) / (s + lf + 3.0);
    }
    i.into_iter().map(|v| c * v).collect()
}

/// Truncation tail τ_L = Σ_{l>L} (2l+1)/(4π)|λ_l| for every L (index L), with a bound of the part
/// beyond the table: the terms (2l+1)|λ_l| decay at least like l^{-(s+1/2)} there (s ≥ 3 in use), so the
/// rest is below the last term × L_TABLE/(s − 1/2).
pub fn tails(lambda: &[f64], s: f64) -> Vec<f64> {
    let n = lambda.len();
    let term = |l: usize| (2.0 * l as f64 + 1.0) / (4.0 * PI) * lambda[l].abs();
    let beyond = if s > 0.5 {
        term(n - 1) * n as f64 / (s - 0.5)
    } else {
        f64::INFINITY
    };
    let mut t = vec![0.0; n];
    let mut acc = beyond;
    for l in (0..n).rev() {
        t[l] = acc;
        acc += term(l);
    }
    t
}

/// A_L = Σ_{l≤L} (2l+1)/(4π)|λ_l|: a bound of sup |K_L|.
pub fn sup_bound(lambda: &[f64], l_max: usize) -> f64 {
    (0..=l_max)
        .map(|l| (2.0 * l as f64 + 1.0) / (4.0 * PI) * lambda[l].abs())
        .sum()
}

/// Constants of p-point Lagrange interpolation on the central interval of an equispaced stencil.
#[derive(Clone, Copy, Debug)]
pub struct Interp {
    /// Points per dimension (even).
    pub p: usize,
    /// max over u ∈ [0,1] of Π_i |u − i| / p!, i = −p/2+1..=p/2.
    pub err_coef: f64,
    /// Lebesgue constant max_u Σ_i |ℓ_i(u)|.
    pub lebesgue: f64,
}

/// Stencil sizes the planner chooses from.
pub const STENCILS: [usize; 4] = [6, 8, 10, 12];

fn interp_consts(p: usize) -> Interp {
    static CACHE: OnceLock<Vec<Interp>> = OnceLock::new();
    let all = CACHE.get_or_init(|| {
        STENCILS
            .iter()
            .map(|&p| {
                let half = (p / 2) as i64;
                let nodes: Vec<f64> = (-half + 1..=half).map(|i| i as f64).collect();
                let mut fact = 1.0;
                for k in 2..=p {
                    fact *= k as f64;
                }
                let (mut pi_max, mut leb) = (0.0f64, 0.0f64);
                // Both are polynomials of degree ≤ p on [0, 1]: 4001 samples + a 1 % margin.
                for k in 0..=4000 {
                    let u = k as f64 / 4000.0;
                    let pr: f64 = nodes.iter().map(|x| (u - x).abs()).product();
                    pi_max = pi_max.max(pr);
                    let w = lagrange_weights(&nodes, u);
                    leb = leb.max(w.iter().map(|x| x.abs()).sum());
                }
                Interp {
                    p,
                    err_coef: 1.01 * pi_max / fact,
                    lebesgue: 1.01 * leb,
                }
            })
            .collect()
    });
    *all.iter().find(|c| c.p == p).expect("known stencil")
}

/// Interpolation constants of a stencil size from [`STENCILS`].
pub fn interp(p: usize) -> Interp {
    interp_consts(p)
}

impl Interp {
    /// Bound of the 2-D tensor interpolation error for ‖f‖ = 1 and β = h·L.
    pub fn error(&self, beta: f64) -> f64 {
        (1.0 + self.lebesgue) * self.err_coef * beta.powi(self.p as i32)
    }

    /// Largest β = h·L with error(β) ≤ e.
    pub fn beta_for(&self, e: f64) -> f64 {
        (e / ((1.0 + self.lebesgue) * self.err_coef)).powf(1.0 / self.p as f64)
    }
}

fn lagrange_weights(nodes: &[f64], u: f64) -> Vec<f64> {
    let mut w = [0.0; 12];
    lagrange_into(nodes.len(), u, &mut w);
    w[..nodes.len()].to_vec()
}

/// Lagrange basis of the nodes −p/2+1..=p/2 at u, without allocation: ℓ_i(u) = Π_{k≠i}(u − x_k) /
/// Π_{k≠i}(x_i − x_k), numerators from prefix and suffix products.
fn lagrange_into(p: usize, u: f64, w: &mut [f64; 12]) {
    match p {
        6 => lagrange_fixed::<6>(u, w),
        8 => lagrange_fixed::<8>(u, w),
        10 => lagrange_fixed::<10>(u, w),
        12 => lagrange_fixed::<12>(u, w),
        _ => panic!("stencil {p} is not one of {STENCILS:?}"),
    }
}

/// [`lagrange_into`] for a stencil size known at compile time (the denominators fold to constants).
#[inline(always)]
fn lagrange_fixed<const P: usize>(u: f64, w: &mut [f64; 12]) {
    // k! for k < 12: Π_{k≠i} (x_i − x_k) = (−1)^(p−1−i) · i! · (p−1−i)!
    const FACT: [f64; 12] = [
        1.0, 1.0, 2.0, 6.0, 24.0, 120.0, 720.0, 5040.0, 40320.0, 362880.0, 3628800.0, 39916800.0,
    ];
    let half = (P / 2) as f64;
    let x = |i: usize| i as f64 - half + 1.0;
    let mut pre = [1.0f64; 13];
    for i in 0..P {
        pre[i + 1] = pre[i] * (u - x(i));
    }
    let mut suf = 1.0f64;
    for i in (0..P).rev() {
        // A constant per i once P is known: a multiplication instead of a division per weight.
        let inv = if (P - 1 - i) % 2 == 1 { -1.0 } else { 1.0 } / (FACT[i] * FACT[P - 1 - i]);
        w[i] = pre[i] * suf * inv;
        suf *= u - x(i);
    }
}

/// The smallest n' ≥ n whose prime factors are 2, 3 and 5.
fn smooth5(n: usize) -> usize {
    (n.max(1)..)
        .find(|&k| {
            let mut k = k;
            for p in [2, 3, 5] {
                while k % p == 0 {
                    k /= p;
                }
            }
            k == 1
        })
        .expect("5-smooth numbers are unbounded")
}

/// The equiangular grid: Nθ rings, Nφ = 2Nθ columns, spacing h = π/Nθ.
#[derive(Clone, Copy, Debug)]
pub struct Grid {
    /// Rings.
    pub nt: usize,
    /// Columns (even).
    pub np: usize,
}

impl Grid {
    /// The smallest grid with h·l_max ≤ beta (and Nφ > 2·l_max, so the FFT does not alias).
    pub fn for_band(l_max: usize, beta: f64) -> Grid {
        let nt = ((PI * l_max.max(1) as f64 / beta).ceil() as usize)
            .max(l_max + 2)
            .max(4);
        // 5-smooth sizes: a ring's FFT of 2·Nθ points with a large prime factor (2570 = 2·5·257)
        // runs Rader's algorithm, several times slower than the few percent more points cost.
        let nt = smooth5(nt);
        Grid { nt, np: 2 * nt }
    }

    /// Points.
    pub fn len(&self) -> usize {
        self.nt * self.np
    }

    /// True for an empty grid.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn h(&self) -> f64 {
        PI / self.nt as f64
    }

    fn theta(&self, q: usize) -> f64 {
        (q as f64 + 0.5) * self.h()
    }
}

/// (θ, φ ∈ [0, 2π)) of a unit direction, as the stencils want them.
pub fn angles(d: DVec3) -> (f64, f64) {
    let theta = (d.x * d.x + d.y * d.y).sqrt().atan2(d.z);
    let mut phi = d.y.atan2(d.x);
    if phi < 0.0 {
        phi += 2.0 * PI;
    }
    (theta, phi)
}

/// Spreads weighted values (v_j per channel at ω_j) onto the grid: the transpose of interpolation.
/// Returns the grid values row by row, each row as three channel rows of `np` values
/// (`[ring][channel][column]`, see [`row`]), so that a stencil row is `p` contiguous values (it
/// vectorises) and every ring band is one contiguous slice written in place. Deterministic for any
/// thread count (each band sums its nodes in input order).
pub fn spread(g: &Grid, p: usize, dirs: &[DVec3], values: &[[f64; 3]]) -> Vec<f64> {
    // 16 bytes per node; the stencils themselves are rebuilt per visit (a stored stencil was
    // 392 bytes per node, 320 MB at 1024², and reading it back cost more than building it).
    let ang: Vec<(f64, f64)> = super::par_map_vec(dirs.len(), |j| angles(dirs[j]));
    let bands = 64.min(g.nt);
    let per = g.nt.div_ceil(bands);
    // Bands each node's folded stencil rows touch, by a counting sort (stable: input order).
    let band_set = |(theta, _): (f64, f64)| {
        let (bt, _) = base_frac(theta / g.h() - 0.5);
        let mut seen = [usize::MAX; 12];
        let mut n = 0;
        for off in -((p / 2) as i64) + 1..=(p / 2) as i64 {
            let b = fold(g, bt + off).0 / per;
            if !seen[..n].contains(&b) {
                seen[n] = b;
                n += 1;
            }
        }
        (seen, n)
    };
    let mut count = vec![0usize; bands + 1];
    let sets: Vec<([usize; 12], usize)> = super::par_map_vec(ang.len(), |j| band_set(ang[j]));
    for (set, n) in &sets {
        for &b in &set[..*n] {
            count[b + 1] += 1;
        }
    }
    for b in 0..bands {
        count[b + 1] += count[b];
    }
    let mut order = vec![0u32; count[bands]];
    let mut fill = count.clone();
    for (j, (set, n)) in sets.iter().enumerate() {
        for &b in &set[..*n] {
            order[fill[b]] = j as u32;
            fill[b] += 1;
        }
    }
    drop(sets);
    let np = g.np;
    let mut grid = vec![0.0f64; g.nt * 3 * np];
    super::par_chunks_mut(&mut grid, per * 3 * np, |b, out| {
        let q0 = b * per;
        let idx = &order[count[b]..count[b + 1]];
        match p {
            6 => spread_band::<6>(g, &ang, values, idx, q0, out),
            8 => spread_band::<8>(g, &ang, values, idx, q0, out),
            10 => spread_band::<10>(g, &ang, values, idx, q0, out),
            _ => spread_band::<12>(g, &ang, values, idx, q0, out),
        }
    });
    grid
}

/// One band of [`spread`] (rings `q0..`, `out` in its layout): accumulated in a scratch band of
/// rows `[column][channel]` with [`PAD`] columns past the seam, so that each stencil row is one
/// fixed run of 3p values, p·(v_c·w_k) precomputed once per node (the ring-wrap split and the
/// channel rows had left the inner loops short and of unknown length); the pad is folded back
/// onto the row's first columns at the end.
fn spread_band<const P: usize>(
    g: &Grid,
    ang: &[(f64, f64)],
    values: &[[f64; 3]],
    idx: &[u32],
    q0: usize,
    out: &mut [f64],
) {
    let np = g.np;
    let rows = out.len() / (3 * np);
    let q1 = q0 + rows;
    let stride = (np + PAD) * 3;
    let mut scratch = vec![0.0f64; rows * stride];
    let mut wt = [0.0; 12];
    let mut wp = [0.0; 12];
    let mut wv = [0.0f64; 36];
    for &j in idx {
        let j = j as usize;
        let st = stencil_weights::<P>(g, ang[j], &mut wt, &mut wp);
        let v = values[j];
        for k in 0..P {
            for c in 0..3 {
                wv[3 * k + c] = wp[k] * v[c];
            }
        }
        for i in 0..P {
            let (q, shift) = st.rows[i];
            if q < q0 || q >= q1 {
                continue;
            }
            let mut start = st.c0 + shift;
            if start >= np {
                start -= np;
            }
            let o = &mut scratch[(q - q0) * stride + 3 * start..][..3 * P];
            let w = wt[i];
            for (o, &x) in o.iter_mut().zip(&wv[..3 * P]) {
                *o += w * x;
            }
        }
    }
    for r in 0..rows {
        let src = &mut scratch[r * stride..][..stride];
        // Columns np.. are the seam's continuation: columns 0.. of the ring.
        for t in 0..3 * PAD {
            src[t] += src[3 * np + t];
        }
        for c in 0..3 {
            let dst = &mut out[(r * 3 + c) * np..][..np];
            for (d, s) in dst.iter_mut().zip(src.chunks_exact(3)) {
                *d = s[c];
            }
        }
    }
}

/// Channel `c` of ring `q` of a grid from [`spread`] (`np` columns).
pub fn row(vals: &[f64], np: usize, q: usize, c: usize) -> &[f64] {
    &vals[(q * 3 + c) * np..][..np]
}

/// ⌊u⌋ and u − ⌊u⌋.
fn base_frac(u: f64) -> (i64, f64) {
    let b = u.floor();
    (b as i64, u - b)
}

/// The torus folds onto the sphere: (−θ, φ) ≡ (θ, φ+π) and (π+ε, φ) ≡ (π−ε, φ+π). Ring q of the
/// unfolded θ axis as (ring, column shift).
fn fold(g: &Grid, q: i64) -> (usize, usize) {
    let nt = g.nt as i64;
    if q < 0 {
        ((-1 - q) as usize, g.np / 2)
    } else if q >= nt {
        ((2 * nt - 1 - q) as usize, g.np / 2)
    } else {
        (q as usize, 0)
    }
}

/// Rows and first column of the stencil at (θ, φ); the weights go to `wt` (rows) and `wp`
/// (columns).
struct StencilRows {
    rows: [(usize, usize); 12],
    c0: usize,
}

#[inline(always)]
fn stencil_weights<const P: usize>(
    g: &Grid,
    (theta, phi): (f64, f64),
    wt: &mut [f64; 12],
    wp: &mut [f64; 12],
) -> StencilRows {
    let h = g.h();
    let half = (P / 2) as i64;
    let (bt, ft) = base_frac(theta / h - 0.5);
    let (bp, fp) = base_frac(phi / h);
    lagrange_fixed::<P>(ft, wt);
    lagrange_fixed::<P>(fp, wp);
    let mut s = StencilRows {
        rows: [(0, 0); 12],
        c0: (bp - half + 1).rem_euclid(g.np as i64) as usize,
    };
    for (i, off) in (-half + 1..=half).enumerate() {
        s.rows[i] = fold(g, bt + off);
    }
    s
}

/// Recursion coefficients of the orthonormal associated Legendre functions up to degree `l_max`.
pub struct Legendre {
    l_max: usize,
    /// √((2m+1)/(4π)·Π(2k−1)/(2k)) factors, per m, without sin^m θ.
    mm: Vec<f64>,
    /// a_lm, b_lm, packed per m from l = m+2.
    a: Vec<f64>,
    b: Vec<f64>,
    off: Vec<usize>,
}

impl Legendre {
    /// Tables for degrees ≤ l_max.
    pub fn new(l_max: usize) -> Legendre {
        let mut mm = vec![0.0; l_max + 1];
        let mut acc = 1.0 / (4.0 * PI);
        mm[0] = acc.sqrt();
        for (m, v) in mm.iter_mut().enumerate().skip(1) {
            let mf = m as f64;
            acc *= (2.0 * mf - 1.0) / (2.0 * mf);
            *v = (acc * (2.0 * mf + 1.0)).sqrt();
        }
        let (mut a, mut b, mut off) = (Vec::new(), Vec::new(), Vec::new());
        for m in 0..=l_max {
            off.push(a.len());
            let mf = m as f64;
            for l in m + 2..=l_max {
                let lf = l as f64;
                a.push(((4.0 * lf * lf - 1.0) / (lf * lf - mf * mf)).sqrt());
                b.push((((lf - 1.0).powi(2) - mf * mf) / (4.0 * (lf - 1.0).powi(2) - 1.0)).sqrt());
            }
        }
        Legendre {
            l_max,
            mm,
            a,
            b,
            off,
        }
    }

    /// Calls `f(m, values)` with P̄_l^m(cos θ) for l = m..=l_max (orthonormal: Y_lm = P̄ e^{imφ}).
    /// Values below 1e-280 of the start underflow to 0; they are far below every bound here.
    pub fn each_m(&self, theta: f64, buf: &mut Vec<f64>, mut f: impl FnMut(usize, &[f64])) {
        let (x, st) = (theta.cos(), theta.sin());
        let mut smm = 1.0f64; // sin^m θ
        for m in 0..=self.l_max {
            if m > 0 {
                smm *= st;
            }
            let pmm = self.mm[m] * smm;
            buf.clear();
            buf.push(pmm);
            if m < self.l_max {
                buf.push((2.0 * m as f64 + 3.0).sqrt() * x * pmm);
            }
            let (a, b) = (&self.a[self.off[m]..], &self.b[self.off[m]..]);
            for k in 0..self.l_max.saturating_sub(m + 1) {
                let n = buf.len();
                let v = a[k] * (x * buf[n - 1] - b[k] * buf[n - 2]);
                buf.push(v);
            }
            f(m, buf);
            if pmm == 0.0 {
                // sin^m θ underflowed: every higher m is 0 too.
                break;
            }
        }
    }
}

/// Point-sum coefficients c_lm (m ≥ 0), per channel, packed per m from l = m: index
/// `coef_index(l_max, l, m)`.
pub fn coef_index(l_max: usize, l: usize, m: usize) -> usize {
    // Σ_{k<m} (l_max + 1 − k) + (l − m)
    m * (l_max + 1) - m * m.saturating_sub(1) / 2 + (l - m)
}

/// Number of packed coefficients.
pub fn coef_len(l_max: usize) -> usize {
    (l_max + 1) * (l_max + 2) / 2
}

/// Analysis on the grid: c_lm = Σ_q V_q Y*_lm(ω_q), for l ≤ l_max, m ≥ 0.
pub fn analyse(g: &Grid, vals: &[f64], leg: &Legendre) -> Vec<[Complex64; 3]> {
    let l_max = leg.l_max;
    // Rings in a fixed number of bands, each summing into one coefficient vector (one per ring
    // allocated and summed ~10⁹ bytes at 1024²), with one FFT plan per band; the bands are fixed,
    // so the sums do not depend on the thread count.
    let bands = 32.min(g.nt);
    let per = g.nt.div_ceil(bands);
    let parts: Vec<Vec<[Complex64; 3]>> = super::par_map_vec(bands, |b| {
        let mut planner = RealFftPlanner::<f64>::new();
        let fft = planner.plan_fft_forward(g.np);
        let mut spec = [0, 1, 2].map(|_| fft.make_output_vec());
        let mut input = fft.make_input_vec();
        let mut out = vec![[Complex64::new(0.0, 0.0); 3]; coef_len(l_max)];
        let mut buf = Vec::with_capacity(l_max + 1);
        for q in b * per..((b + 1) * per).min(g.nt) {
            for (c, sp) in spec.iter_mut().enumerate() {
                input.copy_from_slice(row(vals, g.np, q, c));
                fft.process(&mut input, sp).expect("FFT sizes");
            }
            leg.each_m(g.theta(q), &mut buf, |m, p| {
                // realfft's forward transform is Σ_n x_n e^{−2πi mn/N} = Σ_n x_n e^{−imφ_n}.
                let f = [spec[0][m], spec[1][m], spec[2][m]];
                let base = coef_index(l_max, m, m);
                for (k, &pv) in p.iter().enumerate() {
                    let o = &mut out[base + k];
                    for c in 0..3 {
                        o[c] += f[c] * pv;
                    }
                }
            });
        }
        out
    });
    let mut c = vec![[Complex64::new(0.0, 0.0); 3]; coef_len(l_max)];
    for r in parts {
        for (a, b) in c.iter_mut().zip(r) {
            for ch in 0..3 {
                a[ch] += b[ch];
            }
        }
    }
    c
}

/// Columns appended to every synthesis row, repeating its first ones, so that a stencil row is one
/// contiguous run wherever it starts (no wrap-around test per tap).
pub const PAD: usize = 12;

/// Grid values from [`synthesise`]: `[ring][column][channel]`, rows of `np + PAD` columns.
pub struct GridValues {
    /// The values.
    pub vals: Vec<f64>,
    /// Columns per row (`np + PAD`).
    pub stride: usize,
}

/// Synthesis of Σ_{l≤lk} λ_l c_lm Y_lm on the grid `g`.
pub fn synthesise(
    g: &Grid,
    c: &[[Complex64; 3]],
    c_lmax: usize,
    lambda: &[f64],
    lk: usize,
) -> GridValues {
    let leg = Legendre::new(lk);
    let stride = g.np + PAD;
    // Rings in bands with one FFT plan each (a plan per ring recomputed its twiddles every ring).
    let bands = 64.min(g.nt);
    let per = g.nt.div_ceil(bands);
    let mut vals = vec![0.0f64; g.nt * stride * 3];
    super::par_chunks_mut(&mut vals, per * stride * 3, |b, out| {
        let mut planner = RealFftPlanner::<f64>::new();
        let ifft = planner.plan_fft_inverse(g.np);
        let mut spec = [0, 1, 2].map(|_| ifft.make_input_vec());
        let mut buf = Vec::with_capacity(lk + 1);
        let mut x = ifft.make_output_vec();
        let q0 = b * per;
        for (r, row) in out.chunks_exact_mut(stride * 3).enumerate() {
            let q = q0 + r;
            // The inverse FFT uses its input as scratch: clear it for every ring.
            for sp in spec.iter_mut() {
                sp.fill(Complex64::new(0.0, 0.0));
            }
            leg.each_m(g.theta(q), &mut buf, |m, p| {
                let mut acc = [Complex64::new(0.0, 0.0); 3];
                let base = coef_index(c_lmax, m, m);
                for (k, &pv) in p.iter().enumerate() {
                    let w = pv * lambda[m + k];
                    let cc = &c[base + k];
                    for ch in 0..3 {
                        acc[ch] += cc[ch] * w;
                    }
                }
                for ch in 0..3 {
                    spec[ch][m] = acc[ch];
                }
            });
            for (ch, sp) in spec.iter_mut().enumerate() {
                sp[0].im = 0.0;
                if let Some(last) = sp.last_mut() {
                    last.im = 0.0;
                }
                // realfft's inverse is Σ_k X_k e^{+ikφ_n} over the full Hermitian spectrum, i.e.
                // X_0 + 2 Re Σ_{m>0} X_m e^{imφ_n}: the real synthesis of the m ≥ 0 coefficients.
                ifft.process(sp, &mut x).expect("FFT sizes");
                for (o, v) in row.chunks_exact_mut(3).zip(x.iter().chain(&x[..PAD])) {
                    o[ch] = *v;
                }
            }
        }
    });
    GridValues { vals, stride }
}

/// Interpolates the grid values at the directions with [`angles`] `tp` (computed once per output
/// direction and shared by every lobe of a run), in parallel.
pub fn interpolate(
    g: &Grid,
    p: usize,
    v: &GridValues,
    tp: &[(f64, f64)],
    isa: Isa,
) -> Vec<[f64; 3]> {
    const CHUNK: usize = 2048;
    let mut out = vec![[0.0f64; 3]; tp.len()];
    super::par_chunks_mut(&mut out, CHUNK, |i, o| {
        let a = &tp[i * CHUNK..][..o.len()];
        #[cfg(target_arch = "x86_64")]
        if isa != Isa::Portable && isa.supported() {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { interpolate_avx2(g, p, v, a, o) };
        }
        let _ = isa;
        interpolate_p(g, p, v, a, o)
    });
    out
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn interpolate_avx2(
    g: &Grid,
    p: usize,
    v: &GridValues,
    tp: &[(f64, f64)],
    out: &mut [[f64; 3]],
) {
    // SAFETY: the caller's CPU has AVX2.
    unsafe {
        match p {
            6 => interpolate_fixed_avx2::<6>(g, v, tp, out),
            8 => interpolate_fixed_avx2::<8>(g, v, tp, out),
            10 => interpolate_fixed_avx2::<10>(g, v, tp, out),
            12 => interpolate_fixed_avx2::<12>(g, v, tp, out),
            _ => panic!("stencil {p} is not one of {STENCILS:?}"),
        }
    }
}

/// [`interpolate_fixed`] with the row sums in 256-bit registers (LLVM packed them into 128-bit
/// halves and spilled them): the same multiplications and additions in the same order, so the same
/// values bit for bit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn interpolate_fixed_avx2<const P: usize>(
    g: &Grid,
    v: &GridValues,
    tp: &[(f64, f64)],
    out: &mut [[f64; 3]],
) {
    use std::arch::x86_64::*;
    let np = g.np;
    let mut wt = [0.0; 12];
    let mut wc = [0.0; 12];
    let n4 = (3 * P).div_ceil(4);
    for (o, &a) in out.iter_mut().zip(tp) {
        let s = stencil_weights::<P>(g, a, &mut wt, &mut wc);
        let mut acc = [_mm256_setzero_pd(); 9];
        for i in 0..P {
            let (q, shift) = s.rows[i];
            let mut start = s.c0 + shift;
            if start >= np {
                start -= np;
            }
            let seg = &v.vals[(q * v.stride + start) * 3..][..4 * n4];
            let w = _mm256_set1_pd(wt[i]);
            for (k, a) in acc[..n4].iter_mut().enumerate() {
                // SAFETY: k·4 + 4 ≤ seg.len() (sliced above with bounds checks).
                let x = unsafe { _mm256_loadu_pd(seg.as_ptr().add(4 * k)) };
                *a = _mm256_add_pd(*a, _mm256_mul_pd(w, x));
            }
        }
        let mut flat = [0.0f64; 36];
        for (k, a) in acc[..n4].iter().enumerate() {
            // SAFETY: 4·k + 4 ≤ 36.
            unsafe { _mm256_storeu_pd(flat.as_mut_ptr().add(4 * k), *a) };
        }
        let mut r = [0.0f64; 3];
        for k in 0..P {
            for c in 0..3 {
                r[c] += wc[k] * flat[3 * k + c];
            }
        }
        *o = r;
    }
}

#[inline(always)]
fn interpolate_p(g: &Grid, p: usize, v: &GridValues, tp: &[(f64, f64)], out: &mut [[f64; 3]]) {
    match p {
        6 => interpolate_fixed::<6>(g, v, tp, out),
        8 => interpolate_fixed::<8>(g, v, tp, out),
        10 => interpolate_fixed::<10>(g, v, tp, out),
        12 => interpolate_fixed::<12>(g, v, tp, out),
        _ => panic!("stencil {p} is not one of {STENCILS:?}"),
    }
}

/// The tensor stencil as p row sums of one contiguous run of 3p values (channels interleaved, no
/// wrap-around thanks to [`PAD`]) and one weighted sum of the columns: the same interpolant as
/// Σ_i wt_i Σ_k wc_k v_ik, in an order that vectorises. No fused multiply-adds: the sums do not
/// depend on the instruction set.
#[inline(always)]
fn interpolate_fixed<const P: usize>(
    g: &Grid,
    v: &GridValues,
    tp: &[(f64, f64)],
    out: &mut [[f64; 3]],
) {
    let np = g.np;
    let mut wt = [0.0; 12];
    let mut wc = [0.0; 12];
    for (o, &a) in out.iter_mut().zip(tp) {
        let s = stencil_weights::<P>(g, a, &mut wt, &mut wc);
        // 3p values in runs of 4 (one 256-bit vector each); the few values past 3p are read (the
        // padding keeps them inside the row) and never used.
        let n4 = (3 * P).div_ceil(4);
        let mut acc = [[0.0f64; 4]; 9];
        for i in 0..P {
            let (q, shift) = s.rows[i];
            let mut start = s.c0 + shift;
            if start >= np {
                start -= np;
            }
            let seg = &v.vals[(q * v.stride + start) * 3..][..4 * n4];
            let w = wt[i];
            for (a, x) in acc[..n4].iter_mut().zip(seg.chunks_exact(4)) {
                let x: &[f64; 4] = x.try_into().expect("runs of 4");
                for l in 0..4 {
                    a[l] += w * x[l];
                }
            }
        }
        let acc = acc.as_flattened();
        let mut r = [0.0f64; 3];
        for k in 0..P {
            for c in 0..3 {
                r[c] += wc[k] * acc[3 * k + c];
            }
        }
        *o = r;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Σ_{l≤lk} λ_l c_lm Y_lm(θ, φ) summed term by term (m ≥ 0 folded as in [`synthesise`]), and a
    /// bound of its sup norm: Σ w_m |λ_l c_lm| √((2l+1)/4π) ≥ |f| (|P̄_l^m| ≤ √((2l+1)/4π)).
    fn direct(c: &[[Complex64; 3]], lk: usize, lambda: &[f64], (t, f): (f64, f64)) -> [f64; 3] {
        let leg = Legendre::new(lk);
        let mut buf = Vec::new();
        let mut r = [0.0f64; 3];
        leg.each_m(t, &mut buf, |m, p| {
            let e = Complex64::from_polar(1.0, m as f64 * f);
            for ch in 0..3 {
                let x: Complex64 = p
                    .iter()
                    .enumerate()
                    .map(|(k, &pv)| c[coef_index(lk, m + k, m)][ch] * (pv * lambda[m + k]))
                    .sum();
                r[ch] += if m == 0 { x.re } else { 2.0 * (x * e).re };
            }
        });
        r
    }

    #[test]
    fn interpolation_matches_the_band_limited_function_within_its_bound() {
        // Random coefficients to l = 24 on a grid with h·L ≈ 0.6: every stencil's interpolant at
        // points near both poles, across φ = 0 and inside, against the function summed directly,
        // within the a-priori bound (1 + Λ)·π_p/p!·(hL)^p·‖f‖ — an off-by-one column, a wrong pole
        // fold or a stale pad is O(hL·‖f‖) off. The x86 path must equal the portable one bit for bit.
        let lk = 24;
        let mut state = 7u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let c: Vec<[Complex64; 3]> = (0..coef_len(lk))
            .map(|_| [0, 1, 2].map(|_| Complex64::new(rnd(), rnd())))
            .collect();
        let lambda = vec![1.0; lk + 1];
        let mut sup_ch = [0.0f64; 3];
        for m in 0..=lk {
            for l in m..=lk {
                let w = if m == 0 { 1.0 } else { 2.0 };
                let y = ((2 * l + 1) as f64 / (4.0 * PI)).sqrt();
                for ch in 0..3 {
                    sup_ch[ch] += w * c[coef_index(lk, l, m)][ch].norm() * lambda[l] * y;
                }
            }
        }
        let sup = sup_ch.iter().cloned().fold(0.0, f64::max);
        let g = Grid::for_band(lk, 0.6);
        let v = synthesise(&g, &c, lk, &lambda, lk);
        let h = PI / g.nt as f64;
        let pts: Vec<(f64, f64)> = (0..200)
            .map(|i| {
                let u = (rnd() + 0.5, rnd() + 0.5);
                match i % 4 {
                    0 => (u.0 * 2.0 * h, u.1 * 2.0 * PI),
                    1 => (PI - u.0 * 2.0 * h, u.1 * 2.0 * PI),
                    2 => (u.0 * PI, (2.0 * PI - h * u.1).rem_euclid(2.0 * PI)),
                    _ => (u.0 * PI, u.1 * 2.0 * PI),
                }
            })
            .collect();
        for p in STENCILS {
            let bound = interp(p).error(h * lk as f64) * sup;
            let portable = interpolate(&g, p, &v, &pts, Isa::Portable);
            let native = interpolate(&g, p, &v, &pts, Isa::detect());
            assert_eq!(
                portable, native,
                "stencil {p}: the instruction sets disagree"
            );
            let worst = pts
                .iter()
                .zip(&portable)
                .map(|(&a, got)| {
                    let want = direct(&c, lk, &lambda, a);
                    (0..3)
                        .map(|ch| (got[ch] - want[ch]).abs())
                        .fold(0.0, f64::max)
                })
                .fold(0.0, f64::max);
            assert!(
                worst <= bound,
                "stencil {p}: {worst:.3e} > bound {bound:.3e}"
            );
            assert!(
                bound < 1e-3 * sup,
                "stencil {p}: the bound {bound:.1e} is too loose to test"
            );
        }
    }
}
