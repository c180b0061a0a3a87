//! Spherical-harmonic transforms of point sums through a non-uniform FFT on the double-Fourier torus
//! (issue 13: the harmonic lobes of the fast method, [`super::sh`]).
//!
//! On the torus θ ∈ [0, 2π), φ ∈ [0, 2π) every Y_lm is a trigonometric polynomial of degree ≤ l in
//! both angles (P̄_l^m(cos θ) = sin^m θ · poly_{l−m}(cos θ) with the signed sine). So
//!
//! * **analysis** (type 1): the torus Fourier sums F(k, m) = Σ_j v_j e^{−i(kθ_j + mφ_j)}, |k|, |m| ≤ L,
//!   come from spreading v_j onto an n × n grid with a compact kernel φ (w taps per axis), a 2-D FFT
//!   and a division by φ̂ (deconvolution); then c_lm = Σ_k a_lmk F(−k, m) with P̄_l^m = Σ_k a_lmk
//!   e^{ikθ} is evaluated exactly by an equispaced quadrature on 2L + 2 rings (degree ≤ 2L), folded
//!   onto the L + 2 rings θ ∈ [0, π] by P̄(2π − θ) = (−1)^m P̄(θ);
//! * **synthesis** (type 2): the reverse — Legendre sums on L + 2 rings, an FFT over the rings gives
//!   the torus coefficients H(k, m) exactly, multiplied by 1/φ̂ and transformed to the grid, which
//!   the kernel interpolates at the output directions.
//!
//! Error: per point and mode the computed sum carries a factor (1 + R_k(u))(1 + R_m(u')), R_k(u) =
//! D_k Σ_i φ(x_i) e^{−ikh x_i} − 1 for the point's fractional offset u (D_k = 1/φ̂(kh), h = 2π/n),
//! so |ΔF(k, m)| ≤ ε·Σ_j|v_j| and |ΔE| ≤ ε·Σ|H| with ε = 2ρ + ρ², ρ = max_{|k|≤L} sup_u |R_k(u)|. ρ
//! is computed for the kernel actually used (a piecewise polynomial fit of the exponential of
//! semicircle, φ(x) = e^{β(√(1 − (2x/w)²) − 1)}, Barnett et al. 2019), not taken from a formula.
//! For analysis the error of E_L(r) = Σ_k K̂_r F is ≤ ε·S·‖K̂_r‖₁ ≤ ε·S·(2L + 1)·A_L (Cauchy–Schwarz
//! over the (2L + 1)² modes, ‖K̂_r‖₂ ≤ sup|K_L| ≤ A_L). Against the equiangular-grid transforms with
//! Lagrange interpolation this needs h·L ≈ π/σ instead of ≈ 0.39, so about 8× fewer grid points per
//! axis-pair and L + 2 Legendre rings instead of ≈ 8L.

// Channel loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

use super::sh::{coef_index, coef_len, Legendre};
use crate::kernel::Isa;
use realfft::num_complex::Complex64;
use realfft::RealFftPlanner;
use rustfft::FftPlanner;
use std::collections::HashMap;
use std::f64::consts::PI;
use std::sync::{Arc, Mutex, OnceLock};

/// Widest kernel (taps per axis).
pub const MAX_W: usize = 16;
/// Kernel widths the planner chooses from.
pub const WIDTHS: [usize; 7] = [4, 6, 8, 10, 12, 14, 16];
/// Grid oversampling factors σ (n ≈ σ·(2L + 2)) the planner chooses from.
pub const SIGMAS: [f64; 4] = [1.5, 2.0, 3.0, 4.0];
/// Columns appended to every grid row, repeating its first ones (a tap run never wraps).
const PAD: usize = MAX_W;

/// The spreading kernel: w taps, each a polynomial in z = 2u − 1 of the point's fractional offset
/// u ∈ [0, 1) (Horner, no exponential per tap).
#[derive(Clone, Debug)]
pub struct Kernel {
    /// Taps per axis.
    pub w: usize,
    /// Shape parameter β of the exponential of semicircle.
    pub beta: f64,
    /// Monomial coefficients, highest degree first: `coef[d][i]` for tap i.
    coef: Vec<[f64; MAX_W]>,
}

impl Kernel {
    /// The kernel of `w` taps for oversampling σ (β = 0.98·π·w·(1 − 1/(2σ)), FINUFFT's choice).
    pub fn new(w: usize, sigma: f64) -> Kernel {
        assert!((2..=MAX_W).contains(&w), "kernel width {w}");
        let beta = 0.98 * PI * w as f64 * (1.0 - 0.5 / sigma);
        let es = |x: f64| {
            let y = 2.0 * x / w as f64;
            if y.abs() < 1.0 {
                (beta * ((1.0 - y * y).sqrt() - 1.0)).exp()
            } else {
                0.0
            }
        };
        // Degree w fits as well as w + 4 as far as ρ shows (σ = 1.5…3, w = 4…16, l = 100).
        let deg = w;
        let nodes: Vec<f64> = (0..=deg)
            .map(|j| (PI * (j as f64 + 0.5) / (deg + 1) as f64).cos())
            .collect();
        let mut coef = vec![[0.0f64; MAX_W]; deg + 1];
        for i in 0..w {
            let f: Vec<f64> = nodes
                .iter()
                .map(|&z| es((z + 1.0) / 2.0 - w as f64 / 2.0 + i as f64))
                .collect();
            // Chebyshev coefficients (stable), then monomials in z (the pieces are smooth, so the
            // coefficients decay and Horner does not cancel).
            let mut cheb = vec![0.0f64; deg + 1];
            for (k, c) in cheb.iter_mut().enumerate() {
                let s: f64 = (0..=deg)
                    .map(|j| f[j] * (PI * k as f64 * (j as f64 + 0.5) / (deg + 1) as f64).cos())
                    .sum();
                *c = s * 2.0 / (deg + 1) as f64 * if k == 0 { 0.5 } else { 1.0 };
            }
            let mut mono = vec![0.0f64; deg + 1];
            let (mut t0, mut t1) = (vec![0.0f64; deg + 1], vec![0.0f64; deg + 1]);
            t0[0] = 1.0;
            t1[1] = 1.0;
            for (k, &c) in cheb.iter().enumerate() {
                let t = if k == 0 {
                    t0.clone()
                } else if k == 1 {
                    t1.clone()
                } else {
                    let mut t2 = vec![0.0f64; deg + 1];
                    for p in 0..deg {
                        t2[p + 1] += 2.0 * t1[p];
                    }
                    for p in 0..=deg {
                        t2[p] -= t0[p];
                    }
                    t0 = std::mem::replace(&mut t1, t2.clone());
                    t2
                };
                for p in 0..=deg {
                    mono[p] += c * t[p];
                }
            }
            for p in 0..=deg {
                coef[deg - p][i] = mono[p];
            }
        }
        Kernel { w, beta, coef }
    }

    /// Tap weights at fractional offset u (tap i sits at x_i = u − w/2 + i grid steps from the
    /// point).
    #[inline(always)]
    pub fn weights(&self, u: f64, out: &mut [f64; MAX_W]) {
        let z = 2.0 * u - 1.0;
        *out = self.coef[0];
        for c in &self.coef[1..] {
            for i in 0..MAX_W {
                out[i] = out[i] * z + c[i];
            }
        }
    }

    /// [`Kernel::weights`] for a width known at compile time (= `self.w`): only its lanes.
    #[inline(always)]
    fn weights_fixed<const W: usize>(&self, u: f64, out: &mut [f64; MAX_W]) {
        let z = 2.0 * u - 1.0;
        out[..W].copy_from_slice(&self.coef[0][..W]);
        for c in &self.coef[1..] {
            for i in 0..W {
                out[i] = out[i] * z + c[i];
            }
        }
    }

    /// First tap index and fractional offset of a point at grid position t.
    #[inline(always)]
    pub fn base(&self, t: f64) -> (i64, f64) {
        let s = t - self.w as f64 / 2.0;
        let b = s.ceil();
        (b as i64, b - s)
    }
}

/// One axis of the torus grid: n points over 2π, the kernel, its deconvolution factors and the
/// error constants.
#[derive(Debug)]
pub struct Axis {
    /// Grid points over 2π (even).
    pub n: usize,
    /// σ the kernel was shaped for.
    pub sigma: f64,
    /// The kernel.
    pub kernel: Kernel,
    /// D_k = 1/φ̂(2πk/n), k = 0..=l (D_{−k} = conj D_k).
    pub d: Vec<Complex64>,
    /// ρ_k, running maximum over k' ≤ k.
    pub rho: Vec<f64>,
    /// Σ_{|k'| ≤ k} ρ_k'² (ρ per mode, not the running maximum).
    rho_sq: Vec<f64>,
}

impl Axis {
    fn build(n: usize, sigma: f64, w: usize, l: usize) -> Axis {
        let kernel = Kernel::new(w, sigma);
        let gl = envlight_core::layout::gauss_legendre_nodes(40);
        // Tap weights at the quadrature nodes and at the sup samples.
        let table = |us: &[f64]| -> Vec<[f64; MAX_W]> {
            us.iter()
                .map(|&u| {
                    let mut o = [0.0; MAX_W];
                    kernel.weights(u, &mut o);
                    o
                })
                .collect()
        };
        let gl_u: Vec<f64> = gl.iter().map(|g| g.0).collect();
        let gl_w = table(&gl_u);
        // R_k(u) is dominated by the first aliases, e^{±2πiu}: 96 samples find its maximum within a
        // fraction of a percent; 5 % margin.
        const NS: usize = 96;
        let su: Vec<f64> = (0..NS).map(|s| s as f64 / NS as f64).collect();
        let sw = table(&su);
        let h = 2.0 * PI / n as f64;
        let half = w as f64 / 2.0;
        let mut d = Vec::with_capacity(l + 1);
        let mut rho = Vec::with_capacity(l + 1);
        let mut run = 0.0f64;
        let mut rho_sq = Vec::with_capacity(l + 1);
        let mut sq = 0.0f64;
        for k in 0..=l {
            let xi = k as f64 * h;
            let step = Complex64::from_polar(1.0, -xi);
            // S(u) = Σ_i P_i(u) e^{−iξ(u − w/2 + i)}.
            let s_of = |u: f64, wts: &[f64; MAX_W]| {
                let mut e = Complex64::from_polar(1.0, -xi * (u - half));
                let mut s = Complex64::new(0.0, 0.0);
                for &p in &wts[..w] {
                    s += e * p;
                    e *= step;
                }
                s
            };
            let ph: Complex64 = gl
                .iter()
                .zip(&gl_w)
                .map(|(g, wts)| s_of(g.0, wts) * g.1)
                .sum();
            let dk = 1.0 / ph;
            let r = su
                .iter()
                .zip(&sw)
                .map(|(&u, wts)| (dk * s_of(u, wts) - 1.0).norm())
                .fold(0.0f64, f64::max);
            let r = 1.05 * r + 1e-15 * w as f64;
            run = run.max(r);
            sq += if k == 0 { r * r } else { 2.0 * r * r };
            d.push(dk);
            rho.push(run);
            rho_sq.push(sq);
        }
        Axis {
            n,
            sigma,
            kernel,
            d,
            rho,
            rho_sq,
        }
    }

    /// The axis for (n, σ, w) up to band l, cached (plans ask for the same ones repeatedly).
    pub fn get(n: usize, sigma: f64, w: usize, l: usize) -> Arc<Axis> {
        type Key = (usize, u64, usize, usize);
        static CACHE: OnceLock<Mutex<HashMap<Key, Arc<Axis>>>> = OnceLock::new();
        let key = (n, sigma.to_bits(), w, l);
        let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
        if let Some(a) = cache.lock().expect("axis cache").get(&key) {
            return a.clone();
        }
        let a = Arc::new(Axis::build(n, sigma, w, l));
        let mut c = cache.lock().expect("axis cache");
        if c.len() > 256 {
            c.clear();
        }
        c.insert(key, a.clone());
        a
    }

    /// ε of the 2-D tensor transform for bands ≤ l: (1 + ρ)² − 1, the bound per mode.
    pub fn eps2(&self, l: usize) -> f64 {
        let r = self.rho[l.min(self.rho.len() - 1)];
        2.0 * r + r * r
    }

    /// Bound of a transform's error for bands ≤ l, per unit of the map's sup `sup` and of its
    /// coefficients' ℓ1 norm `l1`: the factor (1 + R_k)(1 + R_m) − 1 splits into R_k, R_m and
    /// R_k·R_m. The R_k term sums over k against one axis's Fourier coefficients of the map
    /// along a line of the torus, so by Cauchy–Schwarz it is ≤ ‖ρ‖₂·(that line's rms ≤ sup); the
    /// same for R_m; the product term is ≤ ρ²·l1.
    pub fn bound(&self, l: usize, sup: f64, l1: f64) -> f64 {
        let l = l.min(self.rho.len() - 1);
        let r = self.rho[l];
        2.0 * self.rho_sq[l].sqrt() * sup + r * r * l1
    }

    fn h(&self) -> f64 {
        2.0 * PI / self.n as f64
    }

    fn dk(&self, k: i64) -> Complex64 {
        let d = self.d[k.unsigned_abs() as usize];
        if k < 0 {
            d.conj()
        } else {
            d
        }
    }
}

/// The smallest even n' ≥ n whose prime factors are 2, 3 and 5.
pub fn even_smooth5(n: usize) -> usize {
    (n.max(2)..)
        .find(|&k| {
            if k % 2 != 0 {
                return false;
            }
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

/// The cheapest axis for band l that `ok` accepts, by `cost(n, w)`; None if no kernel is accurate
/// enough (`ok` must get easier with w: the first width accepted is the cheapest for its σ). An
/// infinite cost rules the grid out (e.g. over the memory cap).
pub fn choose(
    l: usize,
    cost: impl Fn(usize, usize) -> f64,
    ok: impl Fn(&Axis) -> bool,
) -> Option<(Arc<Axis>, f64)> {
    let mut best: Option<(Arc<Axis>, f64)> = None;
    for sigma in SIGMAS {
        let n = even_smooth5((sigma * (2 * l + 2) as f64).ceil() as usize);
        for w in WIDTHS {
            if w > n / 2 {
                break;
            }
            let c = cost(n, w);
            if !c.is_finite() || best.as_ref().is_some_and(|b| c >= b.1) {
                break;
            }
            let ax = Axis::get(n, sigma, w, l);
            if ok(&ax) {
                best = Some((ax, c));
                break;
            }
        }
    }
    best
}

/// (θ/h, φ/h) grid positions.
fn pos(ax: &Axis, (theta, phi): (f64, f64)) -> (f64, f64) {
    let h = ax.h();
    (theta / h, phi / h)
}

/// Type 1: spreads v_j at (θ_j, φ_j) onto the n × n torus grid, returned as `[row][channel][column]`
/// (rows are θ). Deterministic for any thread count (each band sums its points in input order).
pub fn spread(ax: &Axis, ang: &[(f64, f64)], values: &[[f64; 3]], isa: Isa) -> Vec<f64> {
    let n = ax.n;
    let w = ax.kernel.w;
    // Bands of rows several kernel widths tall: a point whose taps straddle two is visited twice.
    let bands = (n / (4 * w)).clamp(1, 16);
    let per = n.div_ceil(bands);
    // Bands each point's rows touch (w consecutive rows mod n, so consecutive bands mod `bands`),
    // by a counting sort (stable: input order); 4 bytes per point.
    let first: Vec<u32> = super::par_map_vec(ang.len(), |j| {
        let (b, _) = ax.kernel.base(pos(ax, ang[j]).0);
        b.rem_euclid(n as i64) as u32
    });
    let span = |r0: u32| {
        let b0 = r0 as usize / per;
        let b1 = (r0 as usize + w - 1) % n / per;
        (b0, (b1 + bands - b0) % bands + 1)
    };
    let mut count = vec![0usize; bands + 1];
    for &r0 in &first {
        let (b0, k) = span(r0);
        for t in 0..k {
            count[(b0 + t) % bands + 1] += 1;
        }
    }
    for b in 0..bands {
        count[b + 1] += count[b];
    }
    let mut order = vec![0u32; count[bands]];
    let mut fill = count.clone();
    for (j, &r0) in first.iter().enumerate() {
        let (b0, k) = span(r0);
        for t in 0..k {
            let b = (b0 + t) % bands;
            order[fill[b]] = j as u32;
            fill[b] += 1;
        }
    }
    drop(first);
    let mut grid = vec![0.0f64; n * 3 * n];
    super::par_chunks_mut(&mut grid, per * 3 * n, |band, out| {
        let idx = &order[count[band]..count[band + 1]];
        let q0 = band * per;
        #[cfg(target_arch = "x86_64")]
        if isa == Isa::Avx512 && isa.supported() {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { spread_avx512(ax, ang, values, idx, q0, out) };
        }
        #[cfg(target_arch = "x86_64")]
        if isa != Isa::Portable && isa.supported() {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { spread_avx2(ax, ang, values, idx, q0, out) };
        }
        let _ = isa;
        spread_w(ax, ang, values, idx, q0, out)
    });
    grid
}

/// Calls `$f::<W>(args)` for the axis's width W (a compile-time constant in the inner loops).
macro_rules! by_width {
    ($w:expr, $f:ident($($a:expr),*)) => {
        match $w {
            4 => $f::<4>($($a),*),
            6 => $f::<6>($($a),*),
            8 => $f::<8>($($a),*),
            10 => $f::<10>($($a),*),
            12 => $f::<12>($($a),*),
            14 => $f::<14>($($a),*),
            _ => $f::<16>($($a),*),
        }
    };
}

/// `unsafe fn $name` = `$inner` compiled with a target feature: the same operations, no fused
/// multiply-adds (Rust does not contract), element-wise sums in wider registers — the same bits as
/// the portable code.
macro_rules! x86_variant {
    ($name:ident, $feat:literal, $inner:ident, ($($a:ident: $t:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feat)]
        unsafe fn $name($($a: $t),*) {
            $inner($($a),*)
        }
    };
}

/// [`spread_band`] for the axis's width.
#[inline(always)]
fn spread_w(
    ax: &Axis,
    ang: &[(f64, f64)],
    values: &[[f64; 3]],
    idx: &[u32],
    q0: usize,
    out: &mut [f64],
) {
    by_width!(ax.kernel.w, spread_band(ax, ang, values, idx, q0, out))
}

x86_variant!(spread_avx2, "avx2", spread_w, (ax: &Axis, ang: &[(f64, f64)], values: &[[f64; 3]], idx: &[u32], q0: usize, out: &mut [f64]));
x86_variant!(spread_avx512, "avx512f", spread_w, (ax: &Axis, ang: &[(f64, f64)], values: &[[f64; 3]], idx: &[u32], q0: usize, out: &mut [f64]));

/// One band of [`spread`] (rows `q0..`, `out` in its layout), accumulated in a scratch band of rows
/// `[column][channel]` with [`PAD`] columns past the seam folded back at the end.
#[inline(always)]
fn spread_band<const W: usize>(
    ax: &Axis,
    ang: &[(f64, f64)],
    values: &[[f64; 3]],
    idx: &[u32],
    q0: usize,
    out: &mut [f64],
) {
    let n = ax.n;
    let rows = out.len() / (3 * n);
    let stride = (n + PAD) * 3;
    let mut scratch = vec![0.0f64; rows * stride];
    let (mut wt, mut wp) = ([0.0; MAX_W], [0.0; MAX_W]);
    let mut wv = [0.0f64; 3 * MAX_W];
    for &j in idx {
        let j = j as usize;
        let (tt, tp) = pos(ax, ang[j]);
        let (bt, ut) = ax.kernel.base(tt);
        let (bp, up) = ax.kernel.base(tp);
        ax.kernel.weights_fixed::<W>(ut, &mut wt);
        ax.kernel.weights_fixed::<W>(up, &mut wp);
        let v = values[j];
        for k in 0..W {
            for c in 0..3 {
                wv[3 * k + c] = wp[k] * v[c];
            }
        }
        let start = bp.rem_euclid(n as i64) as usize;
        let q_first = bt.rem_euclid(n as i64) as usize;
        for i in 0..W {
            let mut q = q_first + i;
            if q >= n {
                q -= n;
            }
            if q < q0 || q >= q0 + rows {
                continue;
            }
            let o = &mut scratch[(q - q0) * stride + 3 * start..][..3 * W];
            let a = wt[i];
            for (o, &x) in o.iter_mut().zip(&wv[..3 * W]) {
                *o += a * x;
            }
        }
    }
    for r in 0..rows {
        let src = &mut scratch[r * stride..][..stride];
        for t in 0..3 * PAD {
            src[t] += src[3 * n + t];
        }
        for c in 0..3 {
            let dst = &mut out[(r * 3 + c) * n..][..n];
            for (d, s) in dst.iter_mut().zip(src.chunks_exact(3)) {
                *d = s[c];
            }
        }
    }
}

/// Type 1 continued: c_lm (l ≤ leg's band, m ≥ 0, packed by [`coef_index`]) from the spread grid.
pub fn analyse(ax: &Axis, grid: &[f64], leg: &Legendre, l: usize) -> Vec<[Complex64; 3]> {
    let n = ax.n;
    assert!(2 * l < n, "band {l} does not fit a grid of {n}");
    // 1. Real FFT of every row (φ), m = 0..=l kept, stored per (m, channel) as a column over rows.
    let cols = (l + 1) * 3;
    let mut colv = vec![Complex64::new(0.0, 0.0); cols * n];
    {
        let rows: Vec<Vec<Complex64>> = super::par_map_vec(n, |r| {
            let mut out = vec![Complex64::new(0.0, 0.0); cols];
            let rowd = &grid[r * 3 * n..][..3 * n];
            if rowd.iter().all(|&x| x == 0.0) {
                return out;
            }
            thread_local! {
                static PLAN: std::cell::RefCell<RealFftPlanner<f64>> = std::cell::RefCell::new(RealFftPlanner::new());
            }
            let fft = PLAN.with(|p| p.borrow_mut().plan_fft_forward(n));
            let mut input = fft.make_input_vec();
            let mut spec = fft.make_output_vec();
            for c in 0..3 {
                input.copy_from_slice(&rowd[c * n..][..n]);
                fft.process(&mut input, &mut spec).expect("FFT sizes");
                for m in 0..=l {
                    out[m * 3 + c] = spec[m];
                }
            }
            out
        });
        for (r, row) in rows.iter().enumerate() {
            for (i, v) in row.iter().enumerate() {
                colv[i * n + r] = *v;
            }
        }
    }
    // 2. Per (m, channel): FFT over θ, deconvolution, the 2l + 2 equispaced rings folded onto
    // θ ∈ [0, π]: G'(q) = G(q) + (−1)^m G(N − q).
    let nq = 2 * l + 2;
    let half = l + 1;
    let folded: Vec<Vec<Complex64>> = super::par_map_vec(cols, |i| {
        let (m, _c) = (i / 3, i % 3);
        thread_local! {
            static PLAN: std::cell::RefCell<FftPlanner<f64>> = std::cell::RefCell::new(FftPlanner::new());
        }
        let (fwd, inv) = PLAN.with(|p| {
            let mut p = p.borrow_mut();
            (p.plan_fft_forward(n), p.plan_fft_inverse(nq))
        });
        let mut x = colv[i * n..][..n].to_vec();
        fwd.process(&mut x);
        let dm = ax.dk(m as i64);
        let mut g = vec![Complex64::new(0.0, 0.0); nq];
        for k in -(l as i64)..=l as i64 {
            g[k.rem_euclid(nq as i64) as usize] =
                x[k.rem_euclid(n as i64) as usize] * ax.dk(k) * dm;
        }
        inv.process(&mut g);
        let sign = if m % 2 == 0 { 1.0 } else { -1.0 };
        (0..=half)
            .map(|q| {
                if q == 0 || q == half {
                    g[q]
                } else {
                    g[q] + g[nq - q] * sign
                }
            })
            .collect()
    });
    // 3. Legendre sums on the rings, in fixed bands (sums independent of the thread count).
    let rings = half + 1;
    let bands = 16.min(rings);
    let per = rings.div_ceil(bands);
    let scale = 1.0 / nq as f64;
    let parts: Vec<Vec<[Complex64; 3]>> = super::par_map_vec(bands, |b| {
        let mut out = vec![[Complex64::new(0.0, 0.0); 3]; coef_len(l)];
        let mut buf = Vec::with_capacity(l + 1);
        for q in b * per..((b + 1) * per).min(rings) {
            let theta = 2.0 * PI * q as f64 / nq as f64;
            leg.each_m(theta, &mut buf, |m, p| {
                if m > l {
                    return;
                }
                let f = [0, 1, 2].map(|c| folded[m * 3 + c][q] * scale);
                let base = coef_index(l, m, m);
                for (k, &pv) in p.iter().take(l + 1 - m).enumerate() {
                    let o = &mut out[base + k];
                    for c in 0..3 {
                        o[c] += f[c] * pv;
                    }
                }
            });
        }
        out
    });
    let mut c = vec![[Complex64::new(0.0, 0.0); 3]; coef_len(l)];
    for r in parts {
        for (a, b) in c.iter_mut().zip(r) {
            for ch in 0..3 {
                a[ch] += b[ch];
            }
        }
    }
    c
}

/// Torus coefficients of one lobe's band-limited map: H(k, m) for |k| ≤ lk, m = 0..=lk, per
/// channel, as `h[m][k + lk][ch]`, and max over channels of Σ|H| over all modes (m < 0 mirrored).
pub struct TorusCoefs {
    lk: usize,
    h: Vec<[Complex64; 3]>,
    /// Σ_{k,m} |H(k, m)| (both signs of m), the largest channel: the synthesis bound is ε times it.
    pub l1: f64,
}

/// Type 2, first half: Σ_{l ≤ lk} λ_l c_lm P̄_l^m on lk + 2 rings and an FFT over them (exact: the
/// rings' function is a trigonometric polynomial of degree ≤ lk in θ).
pub fn torus_coefs(c: &[[Complex64; 3]], c_lmax: usize, lambda: &[f64], lk: usize) -> TorusCoefs {
    let leg = Legendre::new(lk);
    let nq = 2 * lk + 2;
    let half = lk + 1;
    // Ring sums h_m(θ_q), q = 0..=half, per (m, channel).
    let ringv: Vec<Vec<[Complex64; 3]>> = super::par_map_vec(half + 1, |q| {
        let mut row = vec![[Complex64::new(0.0, 0.0); 3]; lk + 1];
        let mut buf = Vec::with_capacity(lk + 1);
        let theta = 2.0 * PI * q as f64 / nq as f64;
        leg.each_m(theta, &mut buf, |m, p| {
            let base = coef_index(c_lmax, m, m);
            let mut acc = [Complex64::new(0.0, 0.0); 3];
            for (k, &pv) in p.iter().enumerate() {
                let wgt = pv * lambda[m + k];
                let cc = &c[base + k];
                for ch in 0..3 {
                    acc[ch] += cc[ch] * wgt;
                }
            }
            row[m] = acc;
        });
        row
    });
    let cols: Vec<(Vec<[Complex64; 3]>, [f64; 3])> = super::par_map_vec(lk + 1, |m| {
        thread_local! {
            static PLAN: std::cell::RefCell<FftPlanner<f64>> = std::cell::RefCell::new(FftPlanner::new());
        }
        let fwd = PLAN.with(|p| p.borrow_mut().plan_fft_forward(nq));
        let sign = if m % 2 == 0 { 1.0 } else { -1.0 };
        let mut out = vec![[Complex64::new(0.0, 0.0); 3]; 2 * lk + 1];
        let mut l1 = [0.0f64; 3];
        for ch in 0..3 {
            let mut g: Vec<Complex64> = (0..nq)
                .map(|q| {
                    if q <= half {
                        ringv[q][m][ch]
                    } else {
                        ringv[nq - q][m][ch] * sign
                    }
                })
                .collect();
            fwd.process(&mut g);
            for k in -(lk as i64)..=lk as i64 {
                let v = g[k.rem_euclid(nq as i64) as usize] / nq as f64;
                out[(k + lk as i64) as usize][ch] = v;
                l1[ch] += v.norm() * if m == 0 { 1.0 } else { 2.0 };
            }
        }
        (out, l1)
    });
    let mut h = Vec::with_capacity((lk + 1) * (2 * lk + 1));
    let mut l1 = [0.0f64; 3];
    for (col, s) in cols {
        h.extend(col);
        for ch in 0..3 {
            l1[ch] += s[ch];
        }
    }
    TorusCoefs {
        lk,
        h,
        l1: l1.iter().cloned().fold(0.0, f64::max),
    }
}

/// Grid values of a synthesis: `[row][column][channel]`, rows of `n + PAD` columns.
pub struct GridValues {
    vals: Vec<f64>,
    stride: usize,
}

/// Type 2, second half: the deconvolved coefficients on the n × n grid.
pub fn to_grid(ax: &Axis, t: &TorusCoefs) -> GridValues {
    let n = ax.n;
    let lk = t.lk;
    assert!(2 * lk < n, "band {lk} does not fit a grid of {n}");
    // Per (m, channel): Ĥ(k, m) = H·conj(D_k D_m), inverse FFT over θ → C_m(row).
    let cols: Vec<Vec<Complex64>> = super::par_map_vec((lk + 1) * 3, |i| {
        let (m, ch) = (i / 3, i % 3);
        thread_local! {
            static PLAN: std::cell::RefCell<FftPlanner<f64>> = std::cell::RefCell::new(FftPlanner::new());
        }
        let inv = PLAN.with(|p| p.borrow_mut().plan_fft_inverse(n));
        let dm = ax.dk(m as i64).conj();
        let mut x = vec![Complex64::new(0.0, 0.0); n];
        for k in -(lk as i64)..=lk as i64 {
            let hv = t.h[m * (2 * lk + 1) + (k + lk as i64) as usize][ch];
            x[k.rem_euclid(n as i64) as usize] = hv * ax.dk(k).conj() * dm;
        }
        inv.process(&mut x);
        x
    });
    let stride = n + PAD;
    let mut vals = vec![0.0f64; n * stride * 3];
    super::par_chunks_mut(&mut vals, stride * 3, |r, row| {
        thread_local! {
            static PLAN: std::cell::RefCell<RealFftPlanner<f64>> = std::cell::RefCell::new(RealFftPlanner::new());
        }
        let ifft = PLAN.with(|p| p.borrow_mut().plan_fft_inverse(n));
        let mut spec = ifft.make_input_vec();
        let mut x = ifft.make_output_vec();
        for ch in 0..3 {
            spec.fill(Complex64::new(0.0, 0.0));
            for m in 0..=lk {
                spec[m] = cols[m * 3 + ch][r];
            }
            spec[0].im = 0.0;
            // realfft's inverse: X_0 + 2 Re Σ_{m>0} X_m e^{imφ}, the real map of the m ≥ 0 terms.
            ifft.process(&mut spec, &mut x).expect("FFT sizes");
            for (o, v) in row.chunks_exact_mut(3).zip(x.iter().chain(&x[..PAD])) {
                o[ch] = *v;
            }
        }
    });
    GridValues { vals, stride }
}

/// Interpolates the grid at (θ, φ) directions, in parallel.
pub fn interpolate(ax: &Axis, g: &GridValues, tp: &[(f64, f64)], isa: Isa) -> Vec<[f64; 3]> {
    const CHUNK: usize = 2048;
    let mut out = vec![[0.0f64; 3]; tp.len()];
    super::par_chunks_mut(&mut out, CHUNK, |i, o| {
        let a = &tp[i * CHUNK..][..o.len()];
        #[cfg(target_arch = "x86_64")]
        if isa == Isa::Avx512 && isa.supported() {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { interp_avx512(ax, g, a, o) };
        }
        #[cfg(target_arch = "x86_64")]
        if isa != Isa::Portable && isa.supported() {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { interp_avx2(ax, g, a, o) };
        }
        let _ = isa;
        interp_w(ax, g, a, o)
    });
    out
}

#[inline(always)]
fn interp_w(ax: &Axis, g: &GridValues, tp: &[(f64, f64)], out: &mut [[f64; 3]]) {
    by_width!(ax.kernel.w, interp_fixed(ax, g, tp, out))
}

x86_variant!(interp_avx2, "avx2", interp_w, (ax: &Axis, g: &GridValues, tp: &[(f64, f64)], out: &mut [[f64; 3]]));
x86_variant!(interp_avx512, "avx512f", interp_w, (ax: &Axis, g: &GridValues, tp: &[(f64, f64)], out: &mut [[f64; 3]]));

#[inline(always)]
fn interp_fixed<const W: usize>(
    ax: &Axis,
    g: &GridValues,
    tp: &[(f64, f64)],
    out: &mut [[f64; 3]],
) {
    let n = ax.n;
    let (mut wt, mut wp) = ([0.0; MAX_W], [0.0; MAX_W]);
    for (o, &a) in out.iter_mut().zip(tp) {
        let (tt, tq) = pos(ax, a);
        let (bt, ut) = ax.kernel.base(tt);
        let (bp, up) = ax.kernel.base(tq);
        ax.kernel.weights_fixed::<W>(ut, &mut wt);
        ax.kernel.weights_fixed::<W>(up, &mut wp);
        let start = bp.rem_euclid(n as i64) as usize;
        let q_first = bt.rem_euclid(n as i64) as usize;
        let mut acc = [0.0f64; 3 * MAX_W];
        for r in 0..W {
            let mut q = q_first + r;
            if q >= n {
                q -= n;
            }
            let seg = &g.vals[(q * g.stride + start) * 3..][..3 * W];
            let a = wt[r];
            for (s, &x) in acc[..3 * W].iter_mut().zip(seg) {
                *s += a * x;
            }
        }
        let mut v = [0.0f64; 3];
        for k in 0..W {
            for c in 0..3 {
                v[c] += wp[k] * acc[3 * k + c];
            }
        }
        *o = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Points near both poles, across φ = 0 and inside.
    fn points(r: &mut impl FnMut() -> f64, count: usize) -> Vec<(f64, f64)> {
        (0..count)
            .map(|i| match i % 4 {
                0 => (r() * 0.05, r() * 2.0 * PI),
                1 => (PI - r() * 0.05, r() * 2.0 * PI),
                2 => (r() * PI, (2.0 * PI - 0.01 * r()).rem_euclid(2.0 * PI)),
                _ => ((2.0 * r() - 1.0).acos(), r() * 2.0 * PI),
            })
            .collect()
    }

    /// E(r) = Σ_lm λ_l c_lm Y_lm(r) term by term (m ≥ 0 folded).
    fn direct(c: &[[Complex64; 3]], lk: usize, (t, f): (f64, f64)) -> [f64; 3] {
        let leg = Legendre::new(lk);
        let mut buf = Vec::new();
        let mut r = [0.0f64; 3];
        leg.each_m(t, &mut buf, |m, p| {
            let e = Complex64::from_polar(1.0, m as f64 * f);
            for ch in 0..3 {
                let x: Complex64 = p
                    .iter()
                    .enumerate()
                    .map(|(k, &pv)| c[coef_index(lk, m + k, m)][ch] * pv)
                    .sum();
                r[ch] += if m == 0 { x.re } else { 2.0 * (x * e).re };
            }
        });
        r
    }

    #[test]
    fn rho_bounds_the_aliasing_factor_between_its_samples() {
        // ρ_k comes from 96 samples of u with a 5 % margin: a dense sweep must stay below it.
        for (sigma, w, l) in [(2.0, 8, 40), (1.5, 12, 40), (3.0, 10, 30), (4.0, 6, 20)] {
            let n = even_smooth5((sigma * (2 * l + 2) as f64).ceil() as usize);
            let ax = Axis::build(n, sigma, w, l);
            let h = 2.0 * PI / n as f64;
            let mut wts = [0.0; MAX_W];
            let mut run = 0.0f64;
            for k in 0..=l {
                let xi = k as f64 * h;
                for s in 0..2000 {
                    let u = s as f64 / 2000.0;
                    ax.kernel.weights(u, &mut wts);
                    let sum: Complex64 = (0..w)
                        .map(|i| {
                            Complex64::from_polar(wts[i], -xi * (u - w as f64 / 2.0 + i as f64))
                        })
                        .sum();
                    run = run.max((ax.d[k] * sum - 1.0).norm());
                }
                assert!(
                    run <= ax.rho[k],
                    "σ {sigma} w {w} k {k}: {run:e} > ρ {:e}",
                    ax.rho[k]
                );
            }
            assert!(run > 0.5 * ax.rho[l], "ρ loose: {run:e} vs {:e}", ax.rho[l]);
        }
    }

    #[test]
    fn the_kernel_fit_is_the_exponential_of_semicircle() {
        let k = Kernel::new(12, 2.0);
        let mut w = [0.0; MAX_W];
        let mut worst = 0.0f64;
        for s in 0..=1000 {
            let u = s as f64 / 1000.0;
            k.weights(u, &mut w);
            for i in 0..12 {
                let y = 2.0 * (u - 6.0 + i as f64) / 12.0;
                let want = if y.abs() < 1.0 {
                    (k.beta * ((1.0 - y * y).sqrt() - 1.0)).exp()
                } else {
                    0.0
                };
                worst = worst.max((w[i] - want).abs());
            }
        }
        assert!(worst < 1e-9, "fit error {worst:e}");
    }

    #[test]
    fn analysis_matches_the_point_sums_within_its_bound() {
        // c_lm from the NUFFT against Σ_j v_j P̄ e^{−imφ_j} summed directly, through the quantity
        // the bound is about: |E_L(r) − E_L^exact(r)| ≤ ε·S·(2L + 1)·A_L for λ ≡ 1 (A_L = (L+1)²/4π).
        // A deconvolution factor 1e-9 off, a row off by one or a wrong pole fold is far outside.
        let mut r = rng(3);
        let l = 24;
        let ang = points(&mut r, 400);
        let vals: Vec<[f64; 3]> = (0..ang.len())
            .map(|_| [r() - 0.3, r(), 2.0 * r()])
            .collect();
        let s = (0..3)
            .map(|c| vals.iter().map(|v| v[c].abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let leg = Legendre::new(l);
        let mut exact = vec![[Complex64::new(0.0, 0.0); 3]; coef_len(l)];
        let mut buf = Vec::new();
        for (a, v) in ang.iter().zip(&vals) {
            leg.each_m(a.0, &mut buf, |m, p| {
                let e = Complex64::from_polar(1.0, -(m as f64) * a.1);
                for (k, &pv) in p.iter().enumerate() {
                    for c in 0..3 {
                        exact[coef_index(l, m + k, m)][c] += e * (pv * v[c]);
                    }
                }
            });
        }
        let a_l = ((l + 1) * (l + 1)) as f64 / (4.0 * PI);
        for (sigma, w) in [(2.0, 8), (2.0, 12), (1.5, 12), (3.0, 6)] {
            let n = even_smooth5((sigma * (2 * l + 2) as f64).ceil() as usize);
            let ax = Axis::get(n, sigma, w, l);
            let grid = spread(&ax, &ang, &vals, Isa::detect());
            assert_eq!(
                grid,
                spread(&ax, &ang, &vals, Isa::Portable),
                "ISAs disagree"
            );
            let got = analyse(&ax, &grid, &leg, l);
            let bound = ax.bound(l, s * a_l, s * a_l * (2 * l + 1) as f64);
            let diff: Vec<[Complex64; 3]> = got
                .iter()
                .zip(&exact)
                .map(|(g, e)| [0, 1, 2].map(|c| g[c] - e[c]))
                .collect();
            let worst = points(&mut r, 200)
                .iter()
                .map(|&p| {
                    direct(&diff, l, p)
                        .iter()
                        .map(|x| x.abs())
                        .fold(0.0, f64::max)
                })
                .fold(0.0, f64::max);
            assert!(
                worst <= bound,
                "σ {sigma} w {w}: {worst:.3e} > bound {bound:.3e}"
            );
            assert!(
                bound < 1e-3 * s * a_l,
                "σ {sigma} w {w}: bound {bound:.1e} too loose to test"
            );
        }
    }

    #[test]
    fn synthesis_matches_the_band_limited_function_within_its_bound() {
        let mut r = rng(11);
        let lk = 24;
        let c: Vec<[Complex64; 3]> = (0..coef_len(lk))
            .map(|_| [0, 1, 2].map(|_| Complex64::new(r() - 0.5, r() - 0.5)))
            .collect();
        // m = 0 coefficients of a real map are real.
        let mut c = c;
        for l in 0..=lk {
            for ch in 0..3 {
                c[coef_index(lk, l, 0)][ch].im = 0.0;
            }
        }
        let lambda = vec![1.0; lk + 1];
        let t = torus_coefs(&c, lk, &lambda, lk);
        let pts = points(&mut r, 300);
        for (sigma, w) in [(2.0, 8), (2.0, 12), (1.5, 12), (3.0, 6)] {
            let n = even_smooth5((sigma * (2 * lk + 2) as f64).ceil() as usize);
            let ax = Axis::get(n, sigma, w, lk);
            let g = to_grid(&ax, &t);
            let got = interpolate(&ax, &g, &pts, Isa::detect());
            assert_eq!(
                got,
                interpolate(&ax, &g, &pts, Isa::Portable),
                "ISAs disagree"
            );
            let bound = ax.bound(lk, t.l1, t.l1);
            let worst = pts
                .iter()
                .zip(&got)
                .map(|(&p, v)| {
                    let want = direct(&c, lk, p);
                    (0..3)
                        .map(|ch| (v[ch] - want[ch]).abs())
                        .fold(0.0, f64::max)
                })
                .fold(0.0, f64::max);
            assert!(
                worst <= bound,
                "σ {sigma} w {w}: {worst:.3e} > bound {bound:.3e}"
            );
            assert!(
                bound < 1e-3 * t.l1,
                "σ {sigma} w {w}: bound {bound:.1e} too loose"
            );
        }
    }
}
