//! The baseline the paper compares with (§4, Fig. 4): "the common approach" of MIP-mapped reflection
//! maps. The environment is resampled to a cube map (power-of-two faces), each level is a 2×2 box
//! filter of the one above (per face, as GPU mip generation does), and a lobe is looked up trilinearly
//! at the level whose texel angle matches the lobe's full width at half maximum:
//! lod = log2(FWHM / θ₀) with θ₀ = (π/2)/N the level-0 texel angle. The irradiance lobe (FWHM 120°)
//! lands on the 1×1-per-face level, the usual "blurriest mip for diffuse".
//!
//! Box filtering ignores the cosine/Phong kernel shape and the texels' varying solid angles, which
//! is exactly what the exact convolution fixes.

use crate::render::Lighting;
use envlight_core::{EnvMap, Lobe, MapShape};
use glam::Vec3;

/// A cube mip pyramid of an environment map plus the lod of each lobe in use.
pub struct MipMaps {
    /// Level 0 (N×N faces) to 1×1.
    pub levels: Vec<EnvMap>,
    /// lod for the irradiance lobe.
    pub irradiance_lod: f32,
    /// lod per shininess (the world's order).
    pub specular_lod: Vec<f32>,
}

impl MipMaps {
    /// Builds the pyramid with level-0 faces of `n` texels (rounded up to a power of two).
    pub fn new(env: &EnvMap, n: usize, shininess: &[f64]) -> MipMaps {
        let n = n.max(1).next_power_of_two();
        let base = env.resample(
            MapShape::cube(n),
            None,
            Default::default(),
            Default::default(),
        );
        let mut levels = vec![base];
        let mut size = n;
        while size > 1 {
            let prev = levels.last().unwrap();
            let half = size / 2;
            let src = prev.data();
            let mut data = vec![[0.0f32; 3]; 6 * half * half];
            for f in 0..6 {
                for y in 0..half {
                    for x in 0..half {
                        let mut acc = [0.0f32; 3];
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            let p = src[(f * size + 2 * y + dy) * size + 2 * x + dx];
                            for c in 0..3 {
                                acc[c] += 0.25 * p[c];
                            }
                        }
                        data[(f * half + y) * half + x] = acc;
                    }
                }
            }
            levels.push(EnvMap::from_data(MapShape::cube(half), data).expect("cube data"));
            size = half;
        }
        let theta0 = std::f64::consts::FRAC_PI_2 / n as f64;
        let max_lod = (levels.len() - 1) as f32;
        let lod = |l: Lobe| {
            let fwhm = 2.0 * l.half_width();
            ((fwhm / theta0).log2() as f32).clamp(0.0, max_lod)
        };
        MipMaps {
            irradiance_lod: lod(Lobe::Irradiance),
            specular_lod: shininess
                .iter()
                .map(|&s| lod(Lobe::Phong { shininess: s }))
                .collect(),
            levels,
        }
    }

    /// Trilinear lookup at fractional level `lod`.
    pub fn lookup(&self, d: Vec3, lod: f32) -> [f32; 3] {
        let d = d.as_dvec3();
        let l0 = lod.floor() as usize;
        let t = lod - l0 as f32;
        let a = self.levels[l0].sample(d);
        if t <= 0.0 || l0 + 1 >= self.levels.len() {
            return a;
        }
        let b = self.levels[l0 + 1].sample(d);
        [0, 1, 2].map(|c| a[c] * (1.0 - t) + b[c] * t)
    }

    /// The map a lobe sees, resampled to `shape` (for Fig. 4's bottom row).
    pub fn as_map(&self, shape: MapShape, lod: f32) -> EnvMap {
        EnvMap::from_fn(shape, |d| self.lookup(d.as_vec3(), lod))
    }
}

impl Lighting for MipMaps {
    fn irradiance(&self, n: Vec3) -> [f32; 3] {
        self.lookup(n, self.irradiance_lod)
    }
    fn specular(&self, lobe: usize, r: Vec3) -> [f32; 3] {
        self.lookup(r, self.specular_lod[lobe])
    }
}
