//! Camera response: the inverse response f⁻¹(z) per channel and Robertson et al.'s (2003)
//! iterative calibration from a static bracketed set.
//!
//! A camera maps sensor exposure X = L·t (radiance × effective exposure time) to an 8-bit value
//! z = f(X). Robertson estimates f⁻¹ on the 256 levels by alternating
//!
//! * `E_j = Σ_i w(z_ij) t_i f⁻¹(z_ij) / Σ_i w(z_ij) t_i²` (the radiance of pixel j), and
//! * `f⁻¹(m) = mean over {(i, j): z_ij = m} of t_i E_j`,
//!
//! normalising `f⁻¹(128) = 1` after each step (f⁻¹ is only defined up to scale), until the
//! objective `Σ w (f⁻¹(z_ij) − t_i E_j)²` stops decreasing. Units: f⁻¹ in "exposure units"; with a
//! photometric scale of 1 the merged radiance is f⁻¹(z)/t.

use crate::{CaptureError, Result};
use serde::{Deserialize, Serialize};

/// Over-relaxation factor of the f⁻¹ update.
const RELAX: f64 = 1.9;

/// Levels at and above this are treated as saturated (a lower bound, no weight).
pub const SATURATED: u8 = 253;

/// Robertson's weight: a Gaussian-like hat over the 8-bit range; saturated levels get zero and the
/// darkest levels a tiny floor (so a pixel that is dark in every frame still gets a value).
#[inline]
pub fn weight(z: u8) -> f32 {
    if z >= SATURATED {
        return 0.0;
    }
    let x = (z as f32 - 127.5) / 127.5;
    (-4.0 * x * x).exp().max(1e-4)
}

/// Inverse response per channel, 256 levels, normalised so that f⁻¹(128) = 1 in every channel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Response {
    pub format: String,
    pub version: u32,
    /// How the curve was obtained ("robertson2003", "srgb", "linear", "simulator").
    pub method: String,
    pub inverse: [Vec<f32>; 3],
    #[serde(default)]
    pub iterations: u32,
    #[serde(default)]
    pub converged: bool,
}

pub const FORMAT: &str = "envlight-response";

impl Response {
    pub fn from_fn(method: &str, f: impl Fn(usize, u8) -> f64) -> Response {
        let curve = |c: usize| -> Vec<f32> {
            let s = f(c, 128);
            (0..=255u8).map(|z| (f(c, z) / s) as f32).collect()
        };
        Response {
            format: FORMAT.into(),
            version: 1,
            method: method.into(),
            inverse: [curve(0), curve(1), curve(2)],
            iterations: 0,
            converged: true,
        }
    }

    /// The sRGB transfer curve (a common default for phones whose response is unknown).
    pub fn srgb() -> Response {
        Response::from_fn("srgb", |_, z| {
            envlight_core::tonemap::srgb_decode(z as f32 / 255.0) as f64
        })
    }

    pub fn linear() -> Response {
        Response::from_fn("linear", |_, z| z as f64)
    }

    #[inline]
    pub fn inv(&self, c: usize, z: u8) -> f32 {
        self.inverse[c][z as usize]
    }

    pub fn parse(text: &str, path: &str) -> Result<Response> {
        let err = |msg: String| CaptureError::Manifest {
            path: path.into(),
            msg,
        };
        let r: Response = serde_json::from_str(text)
            .map_err(|e| err(format!("not a valid response file: {e}")))?;
        if r.format != FORMAT {
            return Err(err(format!(
                "field `format`: expected \"{FORMAT}\", got {:?}",
                r.format
            )));
        }
        for (c, curve) in r.inverse.iter().enumerate() {
            if curve.len() != 256 {
                return Err(err(format!(
                    "field `inverse[{c}]`: expected 256 levels, got {}",
                    curve.len()
                )));
            }
            if curve.iter().any(|v| !v.is_finite() || *v < 0.0) {
                return Err(err(format!(
                    "field `inverse[{c}]`: values must be finite and ≥ 0"
                )));
            }
            if curve.windows(2).any(|w| w[1] < w[0]) {
                return Err(err(format!(
                    "field `inverse[{c}]`: the inverse response must be non-decreasing"
                )));
            }
        }
        Ok(r)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("response serialises")
    }

    /// Median and maximum relative difference to `truth` over levels `lo..=hi`, all channels.
    pub fn error_vs(&self, truth: &Response, lo: u8, hi: u8) -> (f64, f64) {
        let mut errs = Vec::new();
        for c in 0..3 {
            for z in lo..=hi {
                let (a, b) = (self.inv(c, z) as f64, truth.inv(c, z) as f64);
                errs.push((a - b).abs() / b.max(1e-12));
            }
        }
        let max = errs.iter().copied().fold(0.0, f64::max);
        (crate::median(&mut errs).unwrap_or(0.0), max)
    }
}

/// One image of a bracket: 8-bit RGB, row-major, with its effective exposure (seconds × gain).
pub struct BracketImage<'a> {
    pub rgb: &'a [u8],
    pub exposure: f64,
}

/// Result of a calibration, with the convergence history.
pub struct Calibration {
    pub response: Response,
    /// Final objective per channel, and its relative change at the last iteration.
    pub objective: [f64; 3],
    pub last_change: [f64; 3],
    pub samples: usize,
}

/// Robertson et al. (2003) on a static bracket (all images of one view, same size). `max_samples`
/// pixel positions are taken on a regular grid. Converges when the objective's relative decrease
/// falls below `tol` (or after `max_iter` iterations).
pub fn calibrate(
    images: &[BracketImage],
    pixels: usize,
    max_samples: usize,
    tol: f64,
    max_iter: u32,
) -> Result<Calibration> {
    if images.len() < 2 {
        return Err(CaptureError::Invalid(format!(
            "calibration needs at least 2 exposures of one view, got {}",
            images.len()
        )));
    }
    for (i, im) in images.iter().enumerate() {
        if im.rgb.len() != pixels * 3 {
            return Err(CaptureError::Invalid(format!(
                "bracket image {i}: {} bytes, expected {} (all images must have the same size)",
                im.rgb.len(),
                pixels * 3
            )));
        }
        if !(im.exposure.is_finite() && im.exposure > 0.0) {
            return Err(CaptureError::Invalid(format!(
                "bracket image {i}: exposure must be > 0, got {}",
                im.exposure
            )));
        }
    }
    let step = (pixels / max_samples.max(1)).max(1);
    let idx: Vec<usize> = (0..pixels).step_by(step).collect();
    let mut inverse: [Vec<f32>; 3] = Default::default();
    let mut objective = [0.0; 3];
    let mut last_change = [0.0; 3];
    let mut iterations = 0;
    let mut converged = true;
    let w: Vec<f64> = (0..=255u8).map(|z| weight(z) as f64).collect();
    for c in 0..3 {
        let z: Vec<Vec<u8>> = images
            .iter()
            .map(|im| idx.iter().map(|&p| im.rgb[p * 3 + c]).collect())
            .collect();
        let t: Vec<f64> = images.iter().map(|im| im.exposure).collect();
        // Start from a gamma-2.2 curve (closer to real responses than a line: faster convergence).
        let mut finv: Vec<f64> = (0..256).map(|m| (m as f64 / 128.0).powf(2.2)).collect();
        let mut e = vec![0.0f64; idx.len()];
        let mut prev_obj = f64::INFINITY;
        let mut it = 0;
        let mut change;
        loop {
            it += 1;
            for (j, ej) in e.iter_mut().enumerate() {
                let (mut num, mut den) = (0.0, 0.0);
                for i in 0..images.len() {
                    let zz = z[i][j] as usize;
                    num += w[zz] * t[i] * finv[zz];
                    den += w[zz] * t[i] * t[i];
                }
                *ej = if den > 0.0 { num / den } else { 0.0 };
            }
            let mut sum = [0.0f64; 256];
            let mut cnt = [0u64; 256];
            for i in 0..images.len() {
                for (j, &ej) in e.iter().enumerate() {
                    let zz = z[i][j] as usize;
                    sum[zz] += t[i] * ej;
                    cnt[zz] += 1;
                }
            }
            // Robertson's update, over-relaxed: plain alternation converges very slowly along a
            // smooth warp of the curve; ω > 1 speeds that mode up without changing the fixed point.
            let omega = if it > 3 { RELAX } else { 1.0 };
            for m in 0..256 {
                if cnt[m] > 0 {
                    let upd = sum[m] / cnt[m] as f64;
                    finv[m] = (finv[m] + omega * (upd - finv[m])).max(0.0);
                }
            }
            fill_and_monotone(&mut finv, &cnt);
            let s = finv[128];
            if s.is_nan() || s <= 0.0 {
                return Err(CaptureError::Invalid(
                    "calibration failed: no bracket pixel reaches the middle levels; use a wider bracket"
                        .into(),
                ));
            }
            finv.iter_mut().for_each(|v| *v /= s);
            e.iter_mut().for_each(|v| *v /= s);
            let mut obj = 0.0;
            for i in 0..images.len() {
                for (j, &ej) in e.iter().enumerate() {
                    let zz = z[i][j] as usize;
                    let r = finv[zz] - t[i] * ej;
                    obj += w[zz] * r * r;
                }
            }
            change = (prev_obj - obj).abs() / obj.max(1e-300);
            prev_obj = obj;
            if change < tol || it >= max_iter {
                break;
            }
        }
        if change >= tol {
            converged = false;
        }
        iterations = iterations.max(it);
        objective[c] = prev_obj;
        last_change[c] = change;
        inverse[c] = finv.iter().map(|&v| v as f32).collect();
    }
    Ok(Calibration {
        response: Response {
            format: FORMAT.into(),
            version: 1,
            method: "robertson2003".into(),
            inverse,
            iterations,
            converged,
        },
        objective,
        last_change,
        samples: idx.len() * images.len(),
    })
}

/// Levels never observed are interpolated from their observed neighbours; then the curve is made
/// non-decreasing (noise can make neighbouring bins cross).
fn fill_and_monotone(f: &mut [f64], cnt: &[u64; 256]) {
    let seen: Vec<usize> = (0..256).filter(|&m| cnt[m] > 0).collect();
    if seen.is_empty() {
        return;
    }
    for m in 0..256 {
        if cnt[m] > 0 {
            continue;
        }
        let lo = seen.iter().rev().find(|&&s| s < m).copied();
        let hi = seen.iter().find(|&&s| s > m).copied();
        f[m] = match (lo, hi) {
            (Some(a), Some(b)) => f[a] + (f[b] - f[a]) * (m - a) as f64 / (b - a) as f64,
            (Some(a), None) => f[a] * (m as f64 + 0.5) / (a as f64 + 0.5),
            (None, Some(b)) => f[b] * m as f64 / b as f64,
            (None, None) => f[m],
        };
    }
    for m in 1..256 {
        if f[m] < f[m - 1] {
            f[m] = f[m - 1];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::TrueResponse;

    /// Noise-free bracket of log-uniform radiances: Robertson must recover the curve closely.
    #[test]
    fn recovers_a_noise_free_curve() {
        recover(0.0, 0.01);
    }

    /// With the simulator's noise (shot + read at base gain) the estimate stays within 2 %.
    #[test]
    fn recovers_a_noisy_curve() {
        recover(1.0, 0.02);
    }

    /// A dark scene with a few bright lights (a studio): most pixels are near black.
    #[test]
    fn recovers_a_dark_scene() {
        recover(-1.0, 0.02);
    }

    fn recover(noise: f64, tol: f64) {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
        let truth = TrueResponse::default();
        let n = 20000;
        let radiance: Vec<f64> = (0..n)
            .map(|j| {
                let u = ((j * 7919) % n) as f64 / n as f64;
                if noise < 0.0 {
                    // 85 % of pixels within 2 stops of 2⁻⁸, the rest bright.
                    if u < 0.85 {
                        (-9.0 + 2.0 * u / 0.85).exp2()
                    } else {
                        (-2.0 + 6.0 * (u - 0.85) / 0.15).exp2()
                    }
                } else {
                    (-6.0 + 9.0 * u).exp2()
                }
            })
            .collect();
        let noise = noise.abs();
        let exposures: Vec<f64> = (-5..=5).map(|k| 2f64.powi(k)).collect();
        let imgs: Vec<Vec<u8>> = exposures
            .iter()
            .map(|&t| {
                let mut out = Vec::with_capacity(n * 3);
                for &l in &radiance {
                    for c in 0..3 {
                        let x = l * t;
                        let g: f64 = StandardNormal.sample(&mut rng);
                        let x = (x + noise * g * (x / 3000.0 + 0.002 * 0.002).sqrt()).max(0.0);
                        out.push(truth.level(c, x).round().clamp(0.0, 255.0) as u8);
                    }
                }
                out
            })
            .collect();
        let br: Vec<BracketImage> = imgs
            .iter()
            .zip(&exposures)
            .map(|(rgb, &t)| BracketImage { rgb, exposure: t })
            .collect();
        let cal = calibrate(&br, n, n, 1e-10, 2000).unwrap();
        let (med, max) = cal.response.error_vs(&truth.inverse(), 32, 224);
        assert!(
            med < tol,
            "median {med} max {max}, {} iterations",
            cal.response.iterations
        );
    }
}
