//! [`EnvMap`]: linear HDR radiance on the sphere in one of the [`Layout`]s, and [`ReflectionMaps`],
//! the convolution's output (paper §3.2, Eq. 4: Ed and Es_s).
//!
//! Radiance is linear RGB (Rec.709 primaries), f32, in the input's units (W·sr⁻¹·m⁻² or whatever the
//! capture used); Ed and Es are in the same units, so kd·Ed + ks·Es is outgoing radiance.

use crate::layout::{Frame, MapShape};
use crate::lobe::Lobe;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Counts of invalid input values found (and replaced by 0) when a map was loaded.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SanitizeStats {
    /// Channel values that were NaN.
    pub nan: u64,
    /// Channel values that were ±Inf.
    pub inf: u64,
    /// Channel values that were negative (e.g. DWA/B ringing around a bright sun).
    pub negative: u64,
}

impl SanitizeStats {
    /// Total number of replaced channel values.
    pub fn total(&self) -> u64 {
        self.nan + self.inf + self.negative
    }
}

impl std::fmt::Display for SanitizeStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} NaN, {} Inf, {} negative channel values set to 0",
            self.nan, self.inf, self.negative
        )
    }
}

/// Replaces NaN, ±Inf and negative channel values of any pixel buffer by 0 and counts them.
pub fn sanitize_pixels(px: &mut [[f32; 3]]) -> SanitizeStats {
    let mut st = SanitizeStats::default();
    for c in px.iter_mut().flatten() {
        if c.is_nan() {
            st.nan += 1;
            *c = 0.0;
        } else if c.is_infinite() {
            st.inf += 1;
            *c = 0.0;
        } else if *c < 0.0 {
            st.negative += 1;
            *c = 0.0;
        }
    }
    st
}

/// An environment map: RGB radiance per pixel of a [`MapShape`], row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvMap {
    shape: MapShape,
    data: Vec<[f32; 3]>,
}

impl EnvMap {
    /// A map filled with one value.
    pub fn constant(shape: MapShape, value: [f32; 3]) -> EnvMap {
        EnvMap {
            shape,
            data: vec![value; shape.pixel_count()],
        }
    }

    /// Wraps pixel data; `None` if the length does not match the shape.
    pub fn from_data(shape: MapShape, data: Vec<[f32; 3]>) -> Option<EnvMap> {
        (data.len() == shape.pixel_count()).then_some(EnvMap { shape, data })
    }

    /// Fills a map by evaluating `f(direction)` at every pixel's centre.
    pub fn from_fn(shape: MapShape, mut f: impl FnMut(DVec3) -> [f32; 3]) -> EnvMap {
        let mut data = Vec::with_capacity(shape.pixel_count());
        for j in 0..shape.height {
            for i in 0..shape.width {
                data.push(f(shape.pixel_dir(i, j)));
            }
        }
        EnvMap { shape, data }
    }

    /// The layout and size.
    pub fn shape(&self) -> MapShape {
        self.shape
    }
    /// Pixel data, row-major.
    pub fn data(&self) -> &[[f32; 3]] {
        &self.data
    }
    /// Mutable pixel data.
    pub fn data_mut(&mut self) -> &mut [[f32; 3]] {
        &mut self.data
    }
    /// Consumes the map, returning its pixels.
    pub fn into_data(self) -> Vec<[f32; 3]> {
        self.data
    }

    /// Replaces NaN, ±Inf and negative channel values by 0 and counts them.
    pub fn sanitize(&mut self) -> SanitizeStats {
        sanitize_pixels(&mut self.data)
    }

    /// Bilinear, seam-free radiance in direction `d` (unit vector, world frame).
    pub fn sample(&self, d: DVec3) -> [f32; 3] {
        let mut out = [0.0f32; 3];
        for (idx, w) in self.shape.bilinear_taps(d) {
            if w != 0.0 {
                let p = self.data[idx];
                for c in 0..3 {
                    out[c] += w * p[c];
                }
            }
        }
        out
    }

    /// Radiant "energy" Σ L·Ω per channel (W·m⁻² for radiance in W·sr⁻¹·m⁻²), in f64.
    pub fn energy(&self) -> [f64; 3] {
        let mut e = [0.0f64; 3];
        for j in 0..self.shape.height {
            for i in 0..self.shape.width {
                let o = self.shape.solid_angle(i, j);
                if o > 0.0 {
                    let p = self.data[j * self.shape.width + i];
                    for c in 0..3 {
                        e[c] += p[c] as f64 * o;
                    }
                }
            }
        }
        e
    }

    /// Resamples into another shape, keeping energy: each output pixel is the solid-angle weighted
    /// mean of `k×k` bilinear samples over its footprint (`k = None` picks enough samples to cover
    /// every input pixel under the footprint). `from` is this map's file frame, `to` the output's.
    pub fn resample(&self, shape: MapShape, k: Option<usize>, from: Frame, to: Frame) -> EnvMap {
        let k = k
            .unwrap_or_else(|| resample_factor(self.shape, shape))
            .max(1);
        let file_in = from.to_world().transpose();
        let to_world = to.to_world();
        let mut data = Vec::with_capacity(shape.pixel_count());
        for j in 0..shape.height {
            for i in 0..shape.width {
                let mut acc = [0.0f64; 3];
                let mut wsum = 0.0;
                shape.footprint_samples(i, j, k, |d, w| {
                    let p = self.sample(file_in * (to_world * d));
                    for c in 0..3 {
                        acc[c] += w * p[c] as f64;
                    }
                    wsum += w;
                });
                if wsum <= 0.0 {
                    // Angular pixel outside the disc: keep a continued value for lookups.
                    let p = self.sample(file_in * (to_world * shape.pixel_dir(i, j)));
                    data.push(p);
                } else {
                    data.push([
                        (acc[0] / wsum) as f32,
                        (acc[1] / wsum) as f32,
                        (acc[2] / wsum) as f32,
                    ]);
                }
            }
        }
        EnvMap { shape, data }
    }

    /// Summary statistics (range, solid-angle weighted mean).
    pub fn stats(&self) -> MapStats {
        let mut st = MapStats {
            min: [f32::INFINITY; 3],
            max: [f32::NEG_INFINITY; 3],
            ..Default::default()
        };
        let mut osum = 0.0;
        let mut mean = [0.0f64; 3];
        for j in 0..self.shape.height {
            for i in 0..self.shape.width {
                let o = self.shape.solid_angle(i, j);
                if o <= 0.0 {
                    continue;
                }
                st.valid_pixels += 1;
                osum += o;
                let p = self.data[j * self.shape.width + i];
                let lum = luminance(p);
                if lum > st.max_luminance {
                    st.max_luminance = lum;
                    st.brightest_dir = self.shape.pixel_dir(i, j).to_array();
                }
                for c in 0..3 {
                    st.min[c] = st.min[c].min(p[c]);
                    st.max[c] = st.max[c].max(p[c]);
                    mean[c] += p[c] as f64 * o;
                }
            }
        }
        st.solid_angle_sum = osum;
        st.mean = mean.map(|m| (m / osum.max(1e-300)) as f32);
        st
    }
}

/// Supersampling factor so that `to`'s pixel footprints see every pixel of `from` at least twice.
pub fn resample_factor(from: MapShape, to: MapShape) -> usize {
    let px = |s: MapShape| (4.0 * std::f64::consts::PI / s.pixel_count() as f64).sqrt();
    ((2.0 * px(to) / px(from)).ceil() as usize).clamp(2, 64)
}

/// Rec.709 luminance of linear RGB.
pub fn luminance(p: [f32; 3]) -> f32 {
    0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]
}

/// What [`EnvMap::stats`] reports.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct MapStats {
    /// Pixels with nonzero solid angle.
    pub valid_pixels: usize,
    /// Per-channel minimum over valid pixels.
    pub min: [f32; 3],
    /// Per-channel maximum over valid pixels.
    pub max: [f32; 3],
    /// Solid-angle weighted mean radiance.
    pub mean: [f32; 3],
    /// Σ Ω over valid pixels (4π for a complete map).
    pub solid_angle_sum: f64,
    /// Highest pixel luminance.
    pub max_luminance: f32,
    /// Direction of that pixel.
    pub brightest_dir: [f64; 3],
}

/// One convolved map: the lobe it was made with and the result.
#[derive(Clone, Debug)]
pub struct LobeMap {
    /// The lobe (irradiance or Phong with shininess s).
    pub lobe: Lobe,
    /// Ed or Es_s, same radiance units as the input.
    pub map: EnvMap,
}

/// The convolution's output (paper Eq. 4): the irradiance map Ed and one specular map Es_s per
/// shininess, all in one output shape.
#[derive(Clone, Debug)]
pub struct ReflectionMaps {
    /// Ed(n), addressed by the surface normal.
    pub irradiance: EnvMap,
    /// Es_s(ωr), addressed by the mirrored view direction, in the order the shininess list was given.
    pub specular: Vec<LobeMap>,
}

impl ReflectionMaps {
    /// Outgoing radiance Lo = kd·ao·Ed(n) + ks·Es_s(ωr) for the specular map at `index`.
    pub fn shade(
        &self,
        index: usize,
        kd: [f32; 3],
        ks: [f32; 3],
        ao: f32,
        n: DVec3,
        wr: DVec3,
    ) -> [f32; 3] {
        let ed = self.irradiance.sample(n);
        let es = self.specular[index].map.sample(wr);
        [0, 1, 2].map(|c| kd[c] * ao * ed[c] + ks[c] * es[c])
    }
}
