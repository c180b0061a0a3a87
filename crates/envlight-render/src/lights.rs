//! Extracted lights as direct lighting with shadows (issue 18, beyond the paper's §3.3–3.4): the
//! lights of `envlight_core::lights` become a fixed set of sample directions, each carrying a part
//! of its light's power P = ∫ (L − surroundings) dω (radiance·sr), spread over the light's own pixels
//! (k×k points per pixel footprint, or power-stratified pixels for large lights). The renderer adds
//!
//!   Σ_samples V(x, ω) · (kd/π · max(0, n·ω) + ks · (s+1)/(2π) · max(0, ωr·ω)^s) · P_sample
//!
//! to kd·AO·Ed_rem(n) + ks·Es_rem(ωr) of the remainder's maps — the same integrand as the path
//! tracer's BRDF, so the sum is a deterministic quadrature of what it estimates by sampling, and
//! the shadow's penumbra is the visibility averaged over the light's area (soft shadows).
//! Shadowing the lights' specular lobe needs its counterpart: where the mirror ray ωr hits an
//! object, ks·Es_rem(ωr) becomes ks·L(object), the object shaded by the maps and the lights as
//! points (one bounce of the self-reflection the paper leaves out; `render::trace_primary_lit`).
//! Units: radiance in the map's units; directions +z up, towards the light.

use envlight_core::envmap::luminance;
use envlight_core::lights::Light;
use envlight_core::MapShape;
use glam::Vec3;

/// One sample direction of a light and the RGB power it stands for.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Unit direction towards the light.
    pub dir: Vec3,
    /// Power (radiance·sr) of this part of the light.
    pub power: [f32; 3],
}

/// The lights as sample sets.
#[derive(Clone, Debug, Default)]
pub struct DirectLights {
    /// All samples, light after light.
    pub samples: Vec<LightSample>,
    /// Each light's range in `samples`.
    pub ranges: Vec<std::ops::Range<usize>>,
    /// Each light as one point: its total power at its samples' power-weighted mean direction (how
    /// a surface seen in a mirror ray is lit, [`crate::render::trace_primary_lit`]).
    pub centres: Vec<LightSample>,
}

impl DirectLights {
    /// No lights.
    pub fn none() -> DirectLights {
        DirectLights::default()
    }

    /// Sample sets from an extraction: `excess` is `Extraction::excess` of a map of `shape`; each
    /// light gets k×k points per pixel footprint while its pixels number at most `max_samples`
    /// (k = ⌈√(max_samples / pixels)⌉), otherwise `max_samples` pixels stratified by power.
    pub fn from_lights(
        shape: MapShape,
        lights: &[Light],
        excess: &[[f32; 3]],
        max_samples: usize,
    ) -> DirectLights {
        let counts = vec![max_samples; lights.len()];
        DirectLights::from_lights_each(shape, lights, excess, &counts)
    }

    /// Samples a light of `solid_angle` sr needs under a Phong lobe of shininess `s`: the samples'
    /// spacing √(Ω/N) at most 1/8 of the lobe's half-width at half maximum, acos(½^(1/s)), so the
    /// highlight of a wide light (dawn's 9.5° glow) is not a few point highlights; at least
    /// `min`, at most 16 × `min`. (At s = 60: dawn's 0.57 sr glow 64 → 1024
    /// samples, compare's rel. RMSE 17.1 → 11.4 %; the sky's and hall's lights keep 64.)
    pub fn samples_for_lobe(solid_angle: f64, s: f64, min: usize) -> usize {
        let min = min.max(1);
        let half = 0.5f64.powf(1.0 / s.max(1e-3)).clamp(-1.0, 1.0).acos();
        let spacing = half / 8.0;
        let n = (solid_angle.max(0.0) / (spacing * spacing)).ceil();
        if n.is_finite() {
            (n as usize).clamp(min, 16 * min)
        } else {
            min
        }
    }

    /// The sample sets `render --lights` uses (CLI and Python alike): per light at least `min`
    /// samples, more where the sharpest lobe (shininess `s_max`) resolves a wide light
    /// ([`DirectLights::samples_for_lobe`]).
    pub fn for_lobes(
        shape: MapShape,
        lights: &[Light],
        excess: &[[f32; 3]],
        s_max: f64,
        min: usize,
    ) -> DirectLights {
        let counts: Vec<usize> = lights
            .iter()
            .map(|l| DirectLights::samples_for_lobe(l.region_solid_angle, s_max, min))
            .collect();
        DirectLights::from_lights_each(shape, lights, excess, &counts)
    }

    /// [`DirectLights::from_lights`] with a sample budget per light (`counts[i]` for `lights[i]`).
    pub fn from_lights_each(
        shape: MapShape,
        lights: &[Light],
        excess: &[[f32; 3]],
        counts: &[usize],
    ) -> DirectLights {
        let mut out = DirectLights::default();
        for (l, &max_samples) in lights.iter().zip(counts) {
            let max_samples = max_samples.max(1);
            let start = out.samples.len();
            let px = &l.pixels;
            let w = shape.width;
            if px.len() <= max_samples {
                // k×k points per pixel, k = ⌈√(max / pixels)⌉ (≤ 4× max in all), counting only
                // the pixels with ≥ 1 % of the brightest one's excess power: the region's rim
                // (grown on a smoothed luminance) and mullions carry ~0 and get one point each,
                // pixels with no excess none (each pixel's power stays whole either way).
                let pw: Vec<f64> = px
                    .iter()
                    .map(|&p| luminance(excess[p]) as f64 * shape.solid_angle(p % w, p / w))
                    .collect();
                let top = pw.iter().cloned().fold(0.0, f64::max);
                let major = pw.iter().filter(|&&v| v >= 0.01 * top).count();
                let k = (max_samples as f64 / major.max(1) as f64)
                    .sqrt()
                    .ceil()
                    .max(1.0) as usize;
                for (&p, &pp) in px.iter().zip(&pw) {
                    if excess[p].iter().all(|&e| e <= 0.0) {
                        continue;
                    }
                    let k = if pp >= 0.01 * top { k } else { 1 };
                    let (i, j) = (p % w, p / w);
                    let omega = shape.solid_angle(i, j);
                    let mut pts = Vec::with_capacity(k * k);
                    let mut wsum = 0.0;
                    shape.footprint_samples(i, j, k, |d, wt| {
                        pts.push((d, wt));
                        wsum += wt;
                    });
                    if wsum <= 0.0 {
                        continue;
                    }
                    for (d, wt) in pts {
                        let f = (omega * wt / wsum) as f32;
                        out.samples.push(LightSample {
                            dir: d.as_vec3(),
                            power: excess[p].map(|e| e * f),
                        });
                    }
                }
            } else {
                // Power-stratified pixels: sample m takes the pixel at CDF quantile (m + ½)/M and
                // carries P_lum/M in that pixel's colour.
                let lum: Vec<f64> = px
                    .iter()
                    .map(|&p| luminance(excess[p]) as f64 * shape.solid_angle(p % w, p / w))
                    .collect();
                let total: f64 = lum.iter().sum();
                if total <= 0.0 {
                    out.ranges.push(start..start);
                    continue;
                }
                let m = max_samples;
                let (mut acc, mut q) = (0.0, 0usize);
                for (idx, &y) in lum.iter().enumerate() {
                    acc += y;
                    while q < m && (q as f64 + 0.5) / m as f64 * total <= acc {
                        let p = px[idx];
                        let e = excess[p];
                        let ye = luminance(e).max(1e-30);
                        let f = (total / m as f64) as f32 / ye;
                        out.samples.push(LightSample {
                            dir: shape.sample_dir(p % w, p / w).as_vec3(),
                            power: e.map(|c| c * f),
                        });
                        q += 1;
                    }
                }
            }
            out.ranges.push(start..out.samples.len());
        }
        out.centres = out
            .ranges
            .iter()
            .map(|r| {
                let part = &out.samples[r.clone()];
                let mut power = [0.0f32; 3];
                let mut dir = Vec3::ZERO;
                for s in part {
                    for (a, b) in power.iter_mut().zip(s.power) {
                        *a += b;
                    }
                    dir += s.dir * luminance(s.power);
                }
                LightSample {
                    dir: dir.try_normalize().unwrap_or(Vec3::Z),
                    power,
                }
            })
            .collect();
        out
    }

    /// Whether there is nothing to add.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Total RGB power.
    pub fn power(&self) -> [f64; 3] {
        let mut p = [0.0f64; 3];
        for s in &self.samples {
            for (a, b) in p.iter_mut().zip(s.power) {
                *a += b as f64;
            }
        }
        p
    }
}
