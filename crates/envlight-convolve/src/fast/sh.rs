//! Spherical-harmonic convolution of zonal lobes with a-priori error bounds (Funk–Hecke).
//!
//! A zonal lobe K(r·ω) acts on spherical harmonics diagonally: K(t) = Σ_l (2l+1)/(4π) λ_l P_l(t), so
//! the exact point sum E(r) = Σ_j v_j K(r·ω_j) (v_j = L_j Ω_j) equals Σ_lm λ_l c_lm Y_lm(r) with the
//! *point-sum* coefficients c_lm = Σ_j v_j Y*_lm(ω_j). Truncating at l ≤ L leaves
//! |ΔE| ≤ τ_L · Σ_j |v_j|, τ_L = Σ_{l>L} (2l+1)/(4π) |λ_l| (|P_l| ≤ 1), and sup|K_L| ≤ A_L =
//! Σ_{l≤L} (2l+1)/(4π)|λ_l|. This module holds the Funk–Hecke tables, the bounds and the Legendre
//! recursion; the transforms between point sums, coefficients and output directions (and their
//! error bounds) are in [`super::nufft`].

// Channel loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

use envlight_core::Lobe;
use glam::DVec3;
use std::f64::consts::PI;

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

/// (θ, φ ∈ [0, 2π)) of a unit direction, as the stencils want them.
pub fn angles(d: DVec3) -> (f64, f64) {
    let theta = (d.x * d.x + d.y * d.y).sqrt().atan2(d.z);
    let mut phi = d.y.atan2(d.x);
    if phi < 0.0 {
        phi += 2.0 * PI;
    }
    (theta, phi)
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
