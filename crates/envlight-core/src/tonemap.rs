//! Tone mapping for display: Reinhard et al. 2002, "Photographic Tone Reproduction for Digital
//! Images" (global operator, paper §3.5), and the sRGB transfer function.
//!
//! Input is linear radiance; the log-average luminance sets the key, `key` (a, 0.18 by default) is
//! the target middle grey, `white` (L_white, in scaled units) the smallest luminance mapped to 1.

/// Parameters of the photographic operator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reinhard {
    /// Key value a (middle grey), 0.18 in the paper.
    pub key: f32,
    /// L_white in scaled luminance units; `None` uses the scene's maximum (burn-out at the brightest).
    pub white: Option<f32>,
}

impl Default for Reinhard {
    fn default() -> Self {
        Reinhard {
            key: 0.18,
            white: None,
        }
    }
}

/// Log-average luminance exp(mean(ln(δ + L))) of the given pixels (δ = 1e-6 avoids ln 0).
pub fn log_average_luminance(px: &[[f32; 3]]) -> f32 {
    if px.is_empty() {
        return 0.0;
    }
    let s: f64 = px
        .iter()
        .map(|p| (1e-6 + crate::envmap::luminance(*p).max(0.0) as f64).ln())
        .sum();
    (s / px.len() as f64).exp() as f32
}

impl Reinhard {
    /// Tone maps pixels to display-referred linear values in [0, 1] (apply [`srgb_encode`] after).
    /// `stats_px` gives the pixels the key is measured on (e.g. only the valid ones of a map).
    pub fn apply(&self, px: &[[f32; 3]], stats_px: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let lavg = log_average_luminance(stats_px).max(1e-9);
        let scale = self.key / lavg;
        let lmax = stats_px
            .iter()
            .map(|p| crate::envmap::luminance(*p) * scale)
            .fold(0.0f32, f32::max);
        let white = self.white.unwrap_or(lmax).max(1e-6);
        px.iter()
            .map(|p| {
                let lw = crate::envmap::luminance(*p).max(0.0);
                if lw <= 0.0 {
                    return [0.0; 3];
                }
                let l = lw * scale;
                let ld = l * (1.0 + l / (white * white)) / (1.0 + l);
                p.map(|c| (c.max(0.0) * ld / lw).min(1.0))
            })
            .collect()
    }
}

/// sRGB transfer function (linear [0, 1] → encoded [0, 1]).
pub fn srgb_encode(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// Inverse sRGB transfer function (encoded [0, 1] → linear).
pub fn srgb_decode(x: f32) -> f32 {
    if x <= 0.040_45 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
}

/// Encodes display-referred linear values to 8-bit sRGB.
pub fn to_srgb8(px: &[[f32; 3]]) -> Vec<u8> {
    px.iter()
        .flat_map(|p| p.map(|c| (srgb_encode(c) * 255.0 + 0.5) as u8))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_trip() {
        for k in 0..=100 {
            let x = k as f32 / 100.0;
            assert!((srgb_decode(srgb_encode(x)) - x).abs() < 1e-5);
        }
    }

    #[test]
    fn reinhard_maps_log_average_to_key_region() {
        // A uniform image maps every pixel to a/(1+a) (with L_white → ∞ correction small).
        let px = vec![[2.0f32; 3]; 16];
        let r = Reinhard {
            key: 0.18,
            white: Some(1e9),
        };
        let out = r.apply(&px, &px);
        let expect = 0.18 / 1.18;
        assert!((out[0][0] - expect).abs() < 1e-5, "{:?}", out[0]);
    }
}
