//! Spherical-harmonic irradiance probes for engines (issue 17, part 3): the exact SH projection of a
//! radiance map up to order 4 (l ≤ 4, 25 coefficients), the clamped-cosine convolution, deringing
//! windows, and the engines' coefficient conventions (three.js `LightProbe`, Filament `sh.txt`).
//!
//! **Basis.** Real, orthonormal on the sphere, *without* the Condon–Shortley phase (Sloan's "Stupid
//! SH" and three.js): index i = l(l+1) + m, Y_00 = ½√(1/π), Y_1,−1 = √(3/4π)·y, Y_10 = √(3/4π)·z,
//! Y_11 = √(3/4π)·x, Y_2,−2 = ½√(15/π)·xy, … In general Y_l0 = K_l0 P_l(z), and for m > 0
//! Y_l,±m = √2 K_lm P_l^m(z)·(cos mφ, sin mφ), K_lm = √((2l+1)/4π · (l−m)!/(l+m)!), P_l^m without
//! the (−1)^m phase. Filament's `CubemapSH` includes the phase: its Y_lm = (−1)^|m| ours.
//!
//! **Projection.** Exactly what envlight's exact convolution sums: one node per valid pixel at its
//! quadrature point ([`MapShape::sample_dir`]) with its exact solid angle Ω_j, so
//! L_lm = Σ_j L_j Ω_j Y_lm(ω_j), accumulated in f64. Because the exact irradiance map is the point
//! sum Ed(n) = (1/π) Σ_j L_j Ω_j max(0, n·ω_j), Funk–Hecke holds for it exactly:
//! Ed(n) = Σ_l (Â_l/π) Σ_m L_lm Y_lm(n) with Â_l the clamped cosine's zonal coefficients
//! (Â_0 = π, Â_1 = 2π/3, Â_2 = π/4, Â_3 = 0, Â_4 = −π/24, [`clamped_cosine_zh`]). The SH irradiance of
//! order L therefore differs from envlight's exact irradiance map by the truncation alone, bounded
//! by [`irradiance_tail_bound`]·Σ_j |L_j| Ω_j (|P_l| ≤ 1).
//!
//! **Windowing** (deringing, [`Window`]): band l is multiplied by σ_l. `Sinc4 { cutoff: w }` is
//! Filament cmgen's window, σ_l = (sin(πl/w)/(πl/w))⁴ for l < w, 0 beyond; `Auto` is cmgen's
//! `--sh-window auto`: per colour channel, a 16-step bisection for the largest w in
//! [order+1, 4(order+1)+1] whose windowed irradiance is ≥ 0 everywhere (cmgen finds the minimum in
//! closed form for l ≤ 2 only; here it is found numerically — a 48×96 grid, then pattern search —
//! for any order ≤ 4), then the smallest w over the channels. Auto windows even a map that never
//! rings (w then ends near 4(order+1)+1: σ_1 ≈ 0.96, σ_2 ≈ 0.86 for order 2), as cmgen does.
//!
//! **Frames.** Coefficients are taken in the frame given to [`ShProbe::project`] (a rotation applied
//! to envlight's world directions). The engines' frame is [`engine_y_up`]: engine (x, y, z) =
//! envlight (x, z, −y), the frame of envlight's KTX2 files.
// Band/coefficient loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

use crate::envmap::EnvMap;
use crate::layout::Frame;
use glam::{DMat3, DVec3};
use std::f64::consts::PI;

/// Highest SH order (band index l) supported.
pub const MAX_ORDER: usize = 4;
/// Coefficients of an order-[`MAX_ORDER`] expansion.
pub const MAX_COEFFS: usize = (MAX_ORDER + 1) * (MAX_ORDER + 1);

/// Errors of SH projection and windowing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShError {
    /// An order outside 0..=4.
    #[error("SH order {0} is not supported (0 to {MAX_ORDER})")]
    Order(usize),
    /// A window that is neither `none`, `auto` nor a finite cutoff > 0.
    #[error("SH window '{0}': give none, auto or a cutoff band > 0")]
    Window(String),
    /// The map has no pixel with a solid angle, or its radiance sums are not finite.
    #[error("the map gives no finite SH projection ({0})")]
    Degenerate(&'static str),
}

/// Number of coefficients of an order-`order` expansion, (order+1)².
pub const fn coeff_count(order: usize) -> usize {
    (order + 1) * (order + 1)
}

/// Coefficient index of (l, m), l(l+1) + m.
pub const fn index(l: usize, m: i64) -> usize {
    ((l * (l + 1)) as i64 + m) as usize
}

fn factorial(n: usize) -> f64 {
    (1..=n).map(|k| k as f64).product()
}

/// K_lm = √((2l+1)/4π · (l−m)!/(l+m)!).
fn k_lm(l: usize, m: usize) -> f64 {
    ((2 * l + 1) as f64 / (4.0 * PI) * factorial(l - m) / factorial(l + m)).sqrt()
}

/// The basis (see the module docs) at the unit direction `d`, orders 0..=`order` (≤ 4), into
/// `out[..coeff_count(order)]`.
pub fn basis(order: usize, d: DVec3, out: &mut [f64; MAX_COEFFS]) {
    let order = order.min(MAX_ORDER);
    let (x, y, z) = (d.x, d.y, d.z);
    // p[l][m] = P_l^m(z) / sin^m θ without the Condon–Shortley phase (polynomials in z).
    let mut p = [[0.0f64; MAX_ORDER + 1]; MAX_ORDER + 1];
    let mut pmm = 1.0;
    for m in 0..=order {
        if m > 0 {
            pmm *= (2 * m - 1) as f64; // (2m−1)!!
        }
        p[m][m] = pmm;
        if m < order {
            p[m + 1][m] = (2 * m + 1) as f64 * z * pmm;
        }
        for l in m + 2..=order {
            p[l][m] = ((2 * l - 1) as f64 * z * p[l - 1][m] - (l + m - 1) as f64 * p[l - 2][m])
                / (l - m) as f64;
        }
    }
    // (x + iy)^m = sin^m θ (cos mφ + i sin mφ).
    let (mut c, mut s) = ([0.0f64; MAX_ORDER + 1], [0.0f64; MAX_ORDER + 1]);
    c[0] = 1.0;
    for m in 1..=order {
        c[m] = c[m - 1] * x - s[m - 1] * y;
        s[m] = s[m - 1] * x + c[m - 1] * y;
    }
    for l in 0..=order {
        out[index(l, 0)] = k_lm(l, 0) * p[l][0];
        for m in 1..=l {
            let k = std::f64::consts::SQRT_2 * k_lm(l, m) * p[l][m];
            out[index(l, m as i64)] = k * c[m];
            out[index(l, -(m as i64))] = k * s[m];
        }
    }
}

/// Â_l, the zonal (Funk–Hecke) coefficient of the clamped cosine max(0, cos θ):
/// Â_0 = π, Â_1 = 2π/3, odd l > 1: 0, even l: 2π (−1)^(l/2−1) / ((l+2)(l−1)) · C(l, l/2)/2^l
/// (so Â_2 = π/4, Â_4 = −π/24). Ed's band l is (Â_l/π) times the radiance's band l.
pub fn clamped_cosine_zh(l: usize) -> f64 {
    match l {
        0 => PI,
        1 => 2.0 * PI / 3.0,
        l if l % 2 == 1 => 0.0,
        l => {
            let sign = if (l / 2) % 2 == 1 { 1.0 } else { -1.0 };
            2.0 * PI * sign / ((l + 2) as f64 * (l - 1) as f64) * central_binomial_over_pow2(l)
        }
    }
}

/// C(l, l/2) / 2^l for even l, by the ratio b_{l+2} = b_l (l+1)/(l+2) (no overflow).
fn central_binomial_over_pow2(l: usize) -> f64 {
    let mut b = 1.0;
    let mut k = 0;
    while k < l {
        b *= (k + 1) as f64 / (k + 2) as f64;
        k += 2;
    }
    b
}

/// τ_L = Σ_{l>L} (2l+1)/(4π) · |Â_l|/π: the SH irradiance of order L differs from the exact
/// point-sum irradiance by at most τ_L · Σ_j |L_j| Ω_j (per channel), since |Y_l-band sum| ≤
/// (2l+1)/(4π) |P_l| and |P_l| ≤ 1. Summed to l = 2·10⁶, the rest bounded by its l^(−3/2) decay.
pub fn irradiance_tail_bound(order: usize) -> f64 {
    const N: usize = 2_000_000;
    let term = |l: usize, b: f64| {
        (2 * l + 1) as f64 / (4.0 * PI) * 2.0 * b / ((l + 2) as f64 * (l - 1) as f64)
    };
    let mut sum = 0.0;
    let mut b = 1.0; // C(l, l/2)/2^l at l = 0
    let mut last = 0.0;
    let mut l = 0;
    while l <= N {
        if l >= 2 {
            last = term(l, b);
            if l > order {
                sum += last;
            }
        }
        b *= (l + 1) as f64 / (l + 2) as f64;
        l += 2;
    }
    if order < 1 {
        sum += (2.0 * 1.0 + 1.0) / (4.0 * PI) * (2.0 / 3.0);
    }
    // Even l > N: terms ≈ c·l^(−3/2) (c growing to its limit from below), sum ≤ last·N·(1 + 1 %).
    sum + 1.01 * last * N as f64
}

/// The rotation from envlight's world (+z up) to the engines' y-up frame: engine (x, y, z) =
/// envlight (x, z, −y) (the inverse of [`Frame::Y_UP`]'s `to_world`; the frame of the KTX2 files).
pub fn engine_y_up() -> DMat3 {
    Frame::Y_UP.to_world().transpose()
}

/// The quadrature nodes of a map as the exact convolution uses them (one per pixel with solid
/// angle > 0): (direction in envlight's frame, solid angle, radiance).
pub fn map_nodes(map: &EnvMap) -> Vec<(DVec3, f64, [f32; 3])> {
    let s = map.shape();
    let mut out = Vec::with_capacity(s.pixel_count());
    for j in 0..s.height {
        for i in 0..s.width {
            if !s.is_valid(i, j) {
                continue;
            }
            let om = s.solid_angle(i, j);
            if om > 0.0 {
                out.push((s.sample_dir(i, j), om, map.data()[j * s.width + i]));
            }
        }
    }
    out
}

/// envlight's exact irradiance of the nodes at the normal `n` (envlight's frame):
/// Ed(n) = (1/π) Σ_j L_j Ω_j max(0, n·ω_j), in f64.
pub fn exact_irradiance(nodes: &[(DVec3, f64, [f32; 3])], n: DVec3) -> [f64; 3] {
    let mut acc = [0.0f64; 3];
    for (d, om, l) in nodes {
        let c = n.dot(*d);
        if c > 0.0 {
            let w = om * c;
            for ch in 0..3 {
                acc[ch] += w * l[ch] as f64;
            }
        }
    }
    acc.map(|v| v / PI)
}

/// Deringing window (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Window {
    /// No windowing: the exact truncated expansion.
    None,
    /// cmgen's sinc⁴ window with the cutoff band w.
    Sinc4 {
        /// Cutoff in bands (σ_l = 0 for l ≥ w).
        cutoff: f64,
    },
    /// cmgen's automatic cutoff: the largest that keeps the irradiance ≥ 0.
    Auto,
}

impl Window {
    /// Parses `none`, `auto` or a cutoff number.
    pub fn parse(s: &str) -> Result<Window, ShError> {
        match s {
            "none" | "no" => Ok(Window::None),
            "auto" => Ok(Window::Auto),
            _ => match s.trim().parse::<f64>() {
                Ok(w) if w.is_finite() && w > 0.0 => Ok(Window::Sinc4 { cutoff: w }),
                _ => Err(ShError::Window(s.to_string())),
            },
        }
    }
}

/// cmgen's window factor σ_l = (sin x / x)⁴, x = πl/w, for 0 < l < w; 1 at l = 0; 0 for l ≥ w.
pub fn sinc4(l: usize, cutoff: f64) -> f64 {
    if l == 0 {
        return 1.0;
    }
    if l as f64 >= cutoff {
        return 0.0;
    }
    let x = PI * l as f64 / cutoff;
    (x.sin() / x).powi(4)
}

/// SH coefficients of a radiance map (L_lm per colour channel) in some frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ShProbe {
    order: usize,
    coeffs: Vec<[f64; 3]>,
}

impl ShProbe {
    /// A probe from coefficients L_lm (`coeffs.len()` must be (order+1)²).
    pub fn from_coeffs(order: usize, coeffs: Vec<[f64; 3]>) -> Result<ShProbe, ShError> {
        if order > MAX_ORDER {
            return Err(ShError::Order(order));
        }
        if coeffs.len() != coeff_count(order) {
            return Err(ShError::Degenerate("wrong coefficient count"));
        }
        Ok(ShProbe { order, coeffs })
    }

    /// Exact projection of `map` (see the module docs); `to_frame` rotates envlight's directions
    /// into the frame the coefficients are wanted in (identity: envlight's; [`engine_y_up`]).
    pub fn project(map: &EnvMap, order: usize, to_frame: DMat3) -> Result<ShProbe, ShError> {
        ShProbe::project_nodes(&map_nodes(map), order, to_frame)
    }

    /// [`ShProbe::project`] for nodes from [`map_nodes`].
    pub fn project_nodes(
        nodes: &[(DVec3, f64, [f32; 3])],
        order: usize,
        to_frame: DMat3,
    ) -> Result<ShProbe, ShError> {
        if order > MAX_ORDER {
            return Err(ShError::Order(order));
        }
        if nodes.is_empty() {
            return Err(ShError::Degenerate("no pixel with a solid angle"));
        }
        let n = coeff_count(order);
        let mut acc = vec![[0.0f64; 3]; n];
        let mut y = [0.0; MAX_COEFFS];
        for (d, om, l) in nodes {
            basis(order, (to_frame * *d).normalize(), &mut y);
            let v = [l[0] as f64 * om, l[1] as f64 * om, l[2] as f64 * om];
            for i in 0..n {
                for ch in 0..3 {
                    acc[i][ch] += v[ch] * y[i];
                }
            }
        }
        if acc.iter().flatten().any(|v| !v.is_finite()) {
            return Err(ShError::Degenerate("radiance sums are not finite"));
        }
        Ok(ShProbe { order, coeffs: acc })
    }

    /// The order L (bands 0..=L).
    pub fn order(&self) -> usize {
        self.order
    }

    /// Radiance coefficients L_lm, index l(l+1)+m.
    pub fn coeffs(&self) -> &[[f64; 3]] {
        &self.coeffs
    }

    /// The expansion cut to a lower order.
    pub fn truncated(&self, order: usize) -> ShProbe {
        let order = order.min(self.order);
        ShProbe {
            order,
            coeffs: self.coeffs[..coeff_count(order)].to_vec(),
        }
    }

    /// Every band l multiplied by `factors[l]` (bands beyond the slice unchanged).
    pub fn windowed(&self, factors: &[f64]) -> ShProbe {
        let mut out = self.clone();
        for l in 0..=self.order {
            let f = factors.get(l).copied().unwrap_or(1.0);
            for m in -(l as i64)..=l as i64 {
                for ch in 0..3 {
                    out.coeffs[index(l, m)][ch] *= f;
                }
            }
        }
        out
    }

    /// Per-band factors σ_0..=σ_L of `window` for this probe, and the cutoff used (None: none).
    pub fn window_factors(&self, window: Window) -> (Vec<f64>, Option<f64>) {
        let cutoff = match window {
            Window::None => return (vec![1.0; self.order + 1], None),
            Window::Sinc4 { cutoff } => cutoff,
            Window::Auto => self.auto_cutoff(),
        };
        (
            (0..=self.order).map(|l| sinc4(l, cutoff)).collect(),
            Some(cutoff),
        )
    }

    /// cmgen's automatic cutoff (see the module docs).
    pub fn auto_cutoff(&self) -> f64 {
        let bands = (self.order + 1) as f64;
        let top = 4.0 * bands + 1.0;
        let mut cutoff = top;
        for ch in 0..3 {
            let (mut lo, mut hi) = (bands, top);
            for _ in 0..16 {
                if lo + 0.1 >= hi {
                    break;
                }
                let mid = 0.5 * (lo + hi);
                let f: Vec<f64> = (0..=self.order).map(|l| sinc4(l, mid)).collect();
                if self.windowed(&f).min_irradiance(ch) < 0.0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            cutoff = cutoff.min(lo);
        }
        cutoff
    }

    /// Irradiance coefficients (Â_l/π)·L_lm: the SH of Ed (a constant L gives Ed = L).
    pub fn irradiance_coeffs(&self) -> Vec<[f64; 3]> {
        let mut out = self.coeffs.clone();
        for l in 0..=self.order {
            let a = clamped_cosine_zh(l) / PI;
            for m in -(l as i64)..=l as i64 {
                for ch in 0..3 {
                    out[index(l, m)][ch] *= a;
                }
            }
        }
        out
    }

    /// The radiance expansion at the unit direction `d` (this probe's frame).
    pub fn radiance_at(&self, d: DVec3) -> [f64; 3] {
        dot(&self.coeffs, self.order, d)
    }

    /// The SH irradiance Ed(n) = Σ (Â_l/π) L_lm Y_lm(n) at the unit normal `n` (this probe's frame).
    pub fn irradiance_at(&self, n: DVec3) -> [f64; 3] {
        dot(&self.irradiance_coeffs(), self.order, n)
    }

    /// Minimum over the sphere of the SH irradiance of channel `ch` (numerical: 48×96 grid, then a
    /// pattern search from the 4 lowest grid points down to 1e-9 rad).
    pub fn min_irradiance(&self, ch: usize) -> f64 {
        let irr = self.irradiance_coeffs();
        let f = |t: f64, p: f64| {
            let d = DVec3::new(t.sin() * p.cos(), t.sin() * p.sin(), t.cos());
            dot(&irr, self.order, d)[ch]
        };
        let (nt, np) = (48, 96);
        let (ht, hp) = (PI / nt as f64, 2.0 * PI / np as f64);
        let mut pts: Vec<(f64, f64, f64)> = Vec::with_capacity(nt * np + 2);
        for j in 0..nt {
            for i in 0..np {
                let (t, p) = ((j as f64 + 0.5) * ht, i as f64 * hp);
                pts.push((f(t, p), t, p));
            }
        }
        pts.push((f(0.0, 0.0), 0.0, 0.0));
        pts.push((f(PI, 0.0), PI, 0.0));
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut best = pts[0].0;
        for &(v0, t0, p0) in pts.iter().take(4) {
            let (mut v, mut t, mut p) = (v0, t0, p0);
            let mut step = ht;
            while step > 1e-9 {
                let mut moved = false;
                for (dt, dp) in [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)] {
                    let (t1, p1) = (t + dt, p + dp);
                    let v1 = f(t1, p1);
                    if v1 < v {
                        (v, t, p, moved) = (v1, t1, p1, true);
                        break;
                    }
                }
                if !moved {
                    step *= 0.5;
                }
            }
            best = best.min(v);
        }
        best
    }

    /// three.js `SphericalHarmonics3` coefficients (order 2 only: 9 × RGB): three's basis is this
    /// one (0.282095, 0.488603·y, …, no phase), and they are *radiance* coefficients — three's
    /// `getIrradianceAt` applies Â_l itself and returns π·Ed. None for an order other than 2.
    pub fn three_coeffs(&self) -> Option<Vec<[f64; 3]>> {
        (self.order == 2).then(|| self.coeffs.clone())
    }

    /// Filament's pre-scaled irradiance SH (cmgen `--sh-shader`, the `sh.txt` of `cmgen --deploy`,
    /// `IndirectLight::Builder::irradiance(3, sh)`): order 2 only, Ed(n) = Σ_i c_i·p_i(n) with
    /// p = (1, y, z, x, yx, yz, 3z²−1, zx, x²−y²) — c_i = (Â_l/π)·L_i·k_i, k_i the positive factors of
    /// Y_i = k_i·p_i (Filament's phase and its signed polynomial factors cancel).
    pub fn filament_prescaled(&self) -> Option<Vec<[f64; 3]>> {
        if self.order != 2 {
            return None;
        }
        let s = (1.0 / PI).sqrt();
        let k = [
            0.5 * s,
            0.5 * 3f64.sqrt() * s,
            0.5 * 3f64.sqrt() * s,
            0.5 * 3f64.sqrt() * s,
            0.5 * 15f64.sqrt() * s,
            0.5 * 15f64.sqrt() * s,
            0.25 * 5f64.sqrt() * s,
            0.5 * 15f64.sqrt() * s,
            0.25 * 15f64.sqrt() * s,
        ];
        let irr = self.irradiance_coeffs();
        Some(irr.iter().zip(k).map(|(c, k)| c.map(|v| v * k)).collect())
    }

    /// Filament's (non-pre-scaled) irradiance SH, cmgen `--sh=N --sh-irradiance` (any order):
    /// c_lm = Â_l · L^F_lm in Filament's basis (with the Condon–Shortley phase, L^F_lm =
    /// (−1)^|m| L_lm); Filament reconstructs Ed(n) = (1/π) Σ c_lm Y^F_lm(n).
    pub fn filament_irradiance(&self) -> Vec<[f64; 3]> {
        let mut out = self.coeffs.clone();
        for l in 0..=self.order {
            let a = clamped_cosine_zh(l);
            for m in -(l as i64)..=l as i64 {
                let sign = if m.unsigned_abs() % 2 == 1 { -1.0 } else { 1.0 };
                for ch in 0..3 {
                    out[index(l, m)][ch] *= a * sign;
                }
            }
        }
        out
    }
}

fn dot(c: &[[f64; 3]], order: usize, d: DVec3) -> [f64; 3] {
    let mut y = [0.0; MAX_COEFFS];
    basis(order, d, &mut y);
    let mut acc = [0.0; 3];
    for i in 0..coeff_count(order) {
        for ch in 0..3 {
            acc[ch] += c[i][ch] * y[i];
        }
    }
    acc
}

/// `n` well-spread unit directions (a Fibonacci sphere), for checks at many normals.
pub fn fibonacci_dirs(n: usize) -> Vec<DVec3> {
    let golden = PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|k| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let p = golden * k as f64;
            DVec3::new(r * p.cos(), r * p.sin(), z)
        })
        .collect()
}

/// A deterministic UUID-shaped id (FNV-1a of the coefficients), so equal probes give equal files.
fn probe_uuid(coeffs: &[[f64; 3]]) -> String {
    let mut h: u128 = 0x6c62272e07bb014262b821756295c58d;
    for v in coeffs.iter().flatten() {
        for b in v.to_le_bytes() {
            h ^= b as u128;
            h = h.wrapping_mul(0x0000000001000000000000000000013B);
        }
    }
    let x = format!("{h:032x}");
    format!(
        "{}-{}-4{}-a{}-{}",
        &x[0..8],
        &x[8..12],
        &x[13..16],
        &x[17..20],
        &x[20..32]
    )
}

/// three.js `LightProbe.toJSON()`'s shape (what `ObjectLoader.parse` reads) for three.js-basis
/// coefficients ([`ShProbe::three_coeffs`]), with envlight's description of the probe in `userData`.
pub fn three_json(coeffs: &[[f64; 3]], user: serde_json::Value) -> serde_json::Value {
    let sh: Vec<f64> = coeffs.iter().flatten().copied().collect();
    serde_json::json!({
        "metadata": {"version": 4.7, "type": "Object", "generator": "envlight export --sh three"},
        "object": {
            "uuid": probe_uuid(coeffs),
            "type": "LightProbe",
            "name": "envlight SH irradiance probe",
            "castShadow": false,
            "receiveShadow": false,
            "visible": true,
            "frustumCulled": true,
            "renderOrder": 0,
            "static": false,
            "matrixAutoUpdate": true,
            "layers": 1,
            "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
            "up": [0, 1, 0],
            "userData": {"envlight": user},
            "color": 16777215,
            "intensity": 1,
            "sh": sh,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::MapShape;

    #[test]
    fn basis_is_orthonormal_and_matches_three_constants() {
        // Gauss–Legendre in z × uniform φ integrates products of degree ≤ 8 exactly.
        let gl = crate::layout::gauss_legendre_nodes(12);
        let np = 32;
        let mut gram = [[0.0f64; MAX_COEFFS]; MAX_COEFFS];
        let mut y = [0.0; MAX_COEFFS];
        for &(u, w) in &gl {
            let z = 2.0 * u - 1.0;
            for i in 0..np {
                let p = 2.0 * PI * i as f64 / np as f64;
                let r = (1.0 - z * z).sqrt();
                basis(4, DVec3::new(r * p.cos(), r * p.sin(), z), &mut y);
                let wt = 2.0 * w * 2.0 * PI / np as f64;
                for a in 0..MAX_COEFFS {
                    for b in 0..MAX_COEFFS {
                        gram[a][b] += wt * y[a] * y[b];
                    }
                }
            }
        }
        for a in 0..MAX_COEFFS {
            for b in 0..MAX_COEFFS {
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((gram[a][b] - want).abs() < 1e-12, "{a},{b}: {}", gram[a][b]);
            }
        }
        let d = DVec3::new(0.3, -0.5, 0.7).normalize();
        basis(2, d, &mut y);
        let (x, yy, z) = (d.x, d.y, d.z);
        let three = [
            0.282095,
            0.488603 * yy,
            0.488603 * z,
            0.488603 * x,
            1.092548 * x * yy,
            1.092548 * yy * z,
            0.315392 * (3.0 * z * z - 1.0),
            1.092548 * x * z,
            0.546274 * (x * x - yy * yy),
        ];
        for i in 0..9 {
            assert!(
                (y[i] - three[i]).abs() < 2e-6,
                "{i}: {} vs {}",
                y[i],
                three[i]
            );
        }
    }

    #[test]
    fn clamped_cosine_coefficients() {
        let want = [
            PI,
            2.0 * PI / 3.0,
            PI / 4.0,
            0.0,
            -PI / 24.0,
            0.0,
            PI / 64.0,
        ];
        for (l, w) in want.iter().enumerate() {
            assert!((clamped_cosine_zh(l) - w).abs() < 1e-15, "l = {l}");
        }
        // Â_l = 2π ∫₀¹ t P_l(t) dt, checked by quadrature for l ≤ 12.
        let gl = crate::layout::gauss_legendre_nodes(24);
        for l in 0..=12 {
            let mut s = 0.0;
            for &(t, w) in &gl {
                let (mut p0, mut p1) = (1.0, t);
                let pl = if l == 0 {
                    1.0
                } else {
                    for k in 1..l {
                        let p2 = ((2 * k + 1) as f64 * t * p1 - k as f64 * p0) / (k + 1) as f64;
                        p0 = p1;
                        p1 = p2;
                    }
                    p1
                };
                s += w * t * pl;
            }
            assert!(
                (2.0 * PI * s - clamped_cosine_zh(l)).abs() < 1e-13,
                "l = {l}"
            );
        }
        let t2 = irradiance_tail_bound(2);
        assert!(t2 > 0.03 && t2 < 1.0, "{t2}");
        assert!(irradiance_tail_bound(4) < t2);
    }

    #[test]
    fn constant_map_and_windows() {
        // A cube's pixel set has the cube's symmetry, so its point sums have no l = 1, 2, 3 part:
        // order 2 is exactly constant. Order 4 holds the l = 4 part of the pixel grid (O(h²)).
        let map = EnvMap::constant(MapShape::cube(16), [2.0, 1.0, 0.5]);
        let p = ShProbe::project(&map, 4, DMat3::IDENTITY).unwrap();
        let (mut e2max, mut e4max) = (0.0f64, 0.0f64);
        for d in fibonacci_dirs(50) {
            let (e2, e4) = (p.truncated(2).irradiance_at(d), p.irradiance_at(d));
            for (ch, want) in [2.0, 1.0, 0.5].iter().enumerate() {
                e2max = e2max.max((e2[ch] - want).abs() / want);
                e4max = e4max.max((e4[ch] - want).abs() / want);
            }
        }
        assert!(e2max < 1e-12, "{e2max}");
        assert!(e4max < 1e-3, "{e4max}");
        // Nothing to dering: auto keeps the largest cutoff it tries, as cmgen does.
        let c = p.truncated(2).auto_cutoff();
        assert!(c > 12.8 && c <= 13.0, "{c}");
        assert_eq!(sinc4(3, 3.0), 0.0);
        assert_eq!(Window::parse("auto"), Ok(Window::Auto));
        assert!(Window::parse("-1").is_err() && Window::parse("x").is_err());
        assert!(ShProbe::project(&map, 5, DMat3::IDENTITY).is_err());
    }
}
