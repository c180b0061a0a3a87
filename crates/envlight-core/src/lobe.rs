//! The convolution lobes (paper Eq. 2–3, DESIGN.md): for a unit direction r and the cosine
//! c = r·ω to an incoming direction ω,
//!
//! * irradiance: Ed(n) = (1/π) ∫ L(ω) max(0, n·ω) dω — a constant L gives Ed = L;
//! * modified Phong: Es_s(r) = ((s+1)/(2π)) ∫ L(ω) max(0, r·ω)^s dω for any real s ≥ 0 — a constant
//!   L gives Es = L. (The paper divides the Phong term by |n·ωi|, which makes Es depend on r alone.)
//!
//! Note Es_1 equals Ed: the irradiance lobe is the s = 1 Phong lobe.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A convolution kernel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Lobe {
    /// Cosine lobe (1/π)·max(0, c).
    Irradiance,
    /// Normalised Phong lobe ((s+1)/(2π))·max(0, c)^s.
    Phong {
        /// Shininess s ≥ 0 (real).
        shininess: f64,
    },
}

impl Lobe {
    /// Exponent applied to max(0, c).
    pub fn exponent(&self) -> f64 {
        match *self {
            Lobe::Irradiance => 1.0,
            Lobe::Phong { shininess } => shininess,
        }
    }

    /// Normalisation factor, so that the lobe integrates to 1 over the sphere.
    pub fn norm(&self) -> f64 {
        match *self {
            Lobe::Irradiance => 1.0 / PI,
            Lobe::Phong { shininess } => (shininess + 1.0) / (2.0 * PI),
        }
    }

    /// The (normalised) lobe value at cosine `c`, in f64. max(0, c)^0 is 1 for c > 0 and 0 otherwise.
    pub fn eval(&self, c: f64) -> f64 {
        if c <= 0.0 {
            return 0.0;
        }
        let e = self.exponent();
        let p = if e == 0.0 {
            1.0
        } else if e == 1.0 {
            c
        } else {
            c.powf(e)
        };
        self.norm() * p
    }

    /// Angle (radians) at which the lobe falls to half its peak: acos(0.5^(1/s)).
    pub fn half_width(&self) -> f64 {
        let e = self.exponent();
        if e <= 0.0 {
            return PI / 2.0;
        }
        0.5f64.powf(1.0 / e).clamp(-1.0, 1.0).acos()
    }

    /// File-name stem used by `envlight convolve`: `irradiance` or `specular_s<S>`.
    pub fn file_stem(&self) -> String {
        match *self {
            Lobe::Irradiance => "irradiance".to_string(),
            Lobe::Phong { shininess } => format!("specular_s{}", fmt_shininess(shininess)),
        }
    }
}

/// Shininess formatted without trailing zeros (`20`, `2.5`).
pub fn fmt_shininess(s: f64) -> String {
    let t = format!("{s:.6}");
    let t = t.trim_end_matches('0').trim_end_matches('.');
    t.to_string()
}

/// Parses a comma-separated shininess list; every value must be a finite real ≥ 0.
pub fn parse_shininess_list(s: &str) -> Result<Vec<f64>, String> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let v: f64 = part
            .parse()
            .map_err(|_| format!("shininess '{part}' is not a number"))?;
        if !v.is_finite() || v < 0.0 {
            return Err(format!("shininess '{part}' must be a finite number ≥ 0"));
        }
        if v > 1.0e6 {
            return Err(format!(
                "shininess '{part}' is above 1e6, beyond what any map resolves"
            ));
        }
        out.push(v);
    }
    Ok(out)
}
