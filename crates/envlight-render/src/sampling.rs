//! Sampling for the AO baker and the path tracer, each with its pdf (per unit solid angle):
//!
//! * cosine-weighted hemisphere (Malley): pdf = cos θ / π;
//! * the modified Phong lobe about the mirror direction r (paper Eq. 2): cos α = u^(1/(s+1)),
//!   pdf = (s+1)/(2π)·cos^s α — exactly the specular integrand, so its weight is ks;
//! * the environment, piecewise constant on an equirect map's pixels: a pixel with probability
//!   ∝ luminance·Ω, then uniformly in solid angle inside it (uniform in cos θ and φ over the pixel),
//!   pdf = p_pixel / Ω_pixel.
//!
//! The chi² tests of these samplers are in this module's tests and `tests/render.rs`.

use envlight_core::{EnvMap, Layout, MapShape};
use glam::Vec3;
use std::f32::consts::PI;

/// A small, fast, seedable generator (PCG-XSH-RR 64/32): deterministic per pixel or per texel.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator for stream `(seed, a, b)` (e.g. seed, pixel index, pass).
    pub fn new(seed: u64, a: u64, b: u64) -> Rng {
        let mut r = Rng(splitmix(
            seed ^ splitmix(a ^ splitmix(b.wrapping_add(0x9e37))),
        ));
        r.next_u32();
        r
    }

    /// Next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let old = self.0;
        self.0 = old
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let x = (((old >> 18) ^ old) >> 27) as u32;
        x.rotate_right((old >> 59) as u32)
    }

    /// Uniform in [0, 1).
    pub fn f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// An orthonormal basis (t, b, n) around unit `n` (Duff et al. 2017, branchless).
pub fn basis(n: Vec3) -> (Vec3, Vec3) {
    let s = 1.0f32.copysign(n.z);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + s * n.x * n.x * a, s * b, -s * n.x),
        Vec3::new(b, s + n.y * n.y * a, -n.y),
    )
}

/// Cosine-weighted direction about `n` from (u1, u2) ∈ [0, 1)²; pdf = max(0, n·ω)/π.
pub fn cosine_hemisphere(n: Vec3, u1: f32, u2: f32) -> Vec3 {
    let r = u1.sqrt();
    let phi = 2.0 * PI * u2;
    let (t, b) = basis(n);
    let z = (1.0 - u1).max(0.0).sqrt();
    (t * (r * phi.cos()) + b * (r * phi.sin()) + n * z).normalize()
}

/// Direction from the modified Phong lobe of shininess `s` about unit `r`; pdf = [`phong_pdf`].
pub fn phong_lobe(r: Vec3, s: f32, u1: f32, u2: f32) -> Vec3 {
    let c = (1.0 - u1).powf(1.0 / (s + 1.0)); // 1 − u1 ∈ (0, 1]: never cos = 0 exactly
    let sn = (1.0 - c * c).max(0.0).sqrt();
    let phi = 2.0 * PI * u2;
    let (t, b) = basis(r);
    (t * (sn * phi.cos()) + b * (sn * phi.sin()) + r * c).normalize()
}

/// pdf of [`phong_lobe`] at `w`: (s+1)/(2π)·max(0, r·w)^s.
pub fn phong_pdf(r: Vec3, s: f32, w: Vec3) -> f32 {
    let c = r.dot(w);
    if c <= 0.0 {
        0.0
    } else {
        (s + 1.0) / (2.0 * PI) * c.powf(s)
    }
}

/// The environment as a light: piecewise-constant radiance on equirect pixels with an importance
/// sampler. Maps in other layouts are resampled to equirect first (energy-preserving).
pub struct EnvLight {
    w: usize,
    h: usize,
    data: Vec<[f32; 3]>,
    /// Cumulative row probabilities (length h + 1).
    row_cdf: Vec<f32>,
    /// Per row, cumulative column probabilities (h × (w + 1)).
    col_cdf: Vec<f32>,
    /// Probability of each pixel (w·h).
    prob: Vec<f32>,
    /// Solid angle of one pixel in each row.
    row_omega: Vec<f32>,
}

impl EnvLight {
    /// Builds the sampler; an all-black map samples uniformly (pdf = 1/4π).
    pub fn new(map: &EnvMap) -> EnvLight {
        let map = if map.shape().layout == Layout::Equirect {
            map.clone()
        } else {
            let h = (map.shape().width.max(map.shape().height) / 2).clamp(16, 2048);
            map.resample(
                MapShape::equirect(h),
                None,
                Default::default(),
                Default::default(),
            )
        };
        let shape = map.shape();
        let (w, h) = (shape.width, shape.height);
        let row_omega: Vec<f32> = (0..h).map(|j| shape.solid_angle(0, j) as f32).collect();
        let data = map.data().to_vec();
        let mut weight: Vec<f64> = data
            .iter()
            .enumerate()
            .map(|(k, p)| {
                envlight_core::envmap::luminance(*p).max(0.0) as f64 * row_omega[k / w] as f64
            })
            .collect();
        let mut total: f64 = weight.iter().sum();
        if total <= 0.0 || !total.is_finite() {
            for (k, x) in weight.iter_mut().enumerate() {
                *x = row_omega[k / w] as f64;
            }
            total = weight.iter().sum();
        }
        let prob: Vec<f32> = weight.iter().map(|x| (x / total) as f32).collect();
        let mut row_cdf = vec![0.0f32; h + 1];
        let mut col_cdf = vec![0.0f32; h * (w + 1)];
        let mut acc = 0.0f64;
        for j in 0..h {
            let row: f64 = weight[j * w..(j + 1) * w].iter().sum();
            let mut c = 0.0f64;
            for i in 0..w {
                c += weight[j * w + i];
                col_cdf[j * (w + 1) + i + 1] = if row > 0.0 {
                    (c / row) as f32
                } else {
                    (i + 1) as f32 / w as f32
                };
            }
            col_cdf[j * (w + 1) + w] = 1.0;
            acc += row;
            row_cdf[j + 1] = (acc / total) as f32;
        }
        row_cdf[h] = 1.0;
        EnvLight {
            w,
            h,
            data,
            row_cdf,
            col_cdf,
            prob,
            row_omega,
        }
    }

    fn pixel_of(&self, d: Vec3) -> (usize, usize) {
        let theta = d.z.clamp(-1.0, 1.0).acos();
        let mut phi = d.y.atan2(d.x);
        if phi < 0.0 {
            phi += 2.0 * PI;
        }
        let j = ((theta / PI * self.h as f32) as usize).min(self.h - 1);
        let i = ((phi / (2.0 * PI) * self.w as f32) as usize).min(self.w - 1);
        (i, j)
    }

    /// Radiance towards direction `d` (the pixel it falls in).
    pub fn radiance(&self, d: Vec3) -> [f32; 3] {
        let (i, j) = self.pixel_of(d);
        self.data[j * self.w + i]
    }

    /// pdf (per steradian) of [`EnvLight::sample`] producing `d`.
    pub fn pdf(&self, d: Vec3) -> f32 {
        let (i, j) = self.pixel_of(d);
        self.prob[j * self.w + i] / self.row_omega[j]
    }

    /// Samples a direction: (direction, pdf, radiance).
    pub fn sample(&self, u1: f32, u2: f32, u3: f32, u4: f32) -> (Vec3, f32, [f32; 3]) {
        let j = find(&self.row_cdf, u1).min(self.h - 1);
        let row = &self.col_cdf[j * (self.w + 1)..(j + 1) * (self.w + 1)];
        let i = find(row, u2).min(self.w - 1);
        // Uniform in solid angle within the pixel: cos θ uniform between the row's edges.
        let (t0, t1) = (
            PI * j as f32 / self.h as f32,
            PI * (j + 1) as f32 / self.h as f32,
        );
        let z = t0.cos() + u3 * (t1.cos() - t0.cos());
        let phi = 2.0 * PI * (i as f32 + u4) / self.w as f32;
        let sz = (1.0 - z * z).max(0.0).sqrt();
        let d = Vec3::new(sz * phi.cos(), sz * phi.sin(), z);
        let k = j * self.w + i;
        (d, self.prob[k] / self.row_omega[j], self.data[k])
    }
}

/// Index k with cdf[k] ≤ u < cdf[k+1] (cdf ascending, cdf[0] = 0), skipping empty bins.
fn find(cdf: &[f32], u: f32) -> usize {
    let k = cdf.partition_point(|&c| c <= u);
    k.saturating_sub(1).min(cdf.len() - 2)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Pearson chi² with bins of expected count < 5 pooled; returns (statistic, degrees of freedom).
    pub fn chi2(observed: &[f64], expected: &[f64]) -> (f64, usize) {
        let mut order: Vec<usize> = (0..observed.len()).collect();
        order.sort_by(|&a, &b| expected[a].partial_cmp(&expected[b]).unwrap());
        let (mut stat, mut dof) = (0.0, 0usize);
        let (mut po, mut pe) = (0.0, 0.0);
        for k in order {
            po += observed[k];
            pe += expected[k];
            if pe >= 5.0 {
                stat += (po - pe) * (po - pe) / pe;
                dof += 1;
                po = 0.0;
                pe = 0.0;
            }
        }
        if pe > 0.0 {
            stat += (po - pe) * (po - pe) / pe;
            dof += 1;
        }
        (stat, dof.saturating_sub(1))
    }

    /// Upper α quantile of χ²(k) by the Wilson–Hilferty approximation (accurate to < 1 % for k ≥ 10).
    pub fn chi2_critical(k: usize, z_alpha: f64) -> f64 {
        let k = k as f64;
        let a = 2.0 / (9.0 * k);
        k * (1.0 - a + z_alpha * a.sqrt()).powi(3)
    }

    /// z for α = 0.01 (one-sided upper tail).
    pub const Z_001: f64 = 2.326_347_874;

    /// Bins directions by (cos θ, φ) about `axis` — z bands between `z_edges` (descending from 1 to
    /// −1), `np` φ bins — and compares with the pdf integrated per bin by a 12×12 midpoint rule.
    pub fn chi2_sphere(
        n: usize,
        axis: Vec3,
        z_edges: &[f64],
        np: usize,
        mut sample: impl FnMut(usize) -> Vec3,
        pdf: impl Fn(Vec3) -> f64,
    ) -> (f64, usize) {
        let nt = z_edges.len() - 1;
        let (t, b) = basis(axis);
        let mut obs = vec![0.0f64; nt * np];
        for k in 0..n {
            let w = sample(k);
            let z = w.dot(axis).clamp(-1.0, 1.0) as f64;
            let mut phi = w.dot(b).atan2(w.dot(t)) as f64;
            if phi < 0.0 {
                phi += std::f64::consts::TAU;
            }
            let it = z_edges[1..].partition_point(|&e| e > z).min(nt - 1);
            let ip = ((phi / std::f64::consts::TAU * np as f64) as usize).min(np - 1);
            obs[it * np + ip] += 1.0;
        }
        let sub = 12;
        let mut exp = vec![0.0f64; nt * np];
        for it in 0..nt {
            let (z0, z1) = (z_edges[it], z_edges[it + 1]);
            for ip in 0..np {
                let mut s = 0.0;
                for a in 0..sub {
                    for c in 0..sub {
                        let z = z0 + (z1 - z0) * (a as f64 + 0.5) / sub as f64;
                        let phi = std::f64::consts::TAU
                            * (ip as f64 + (c as f64 + 0.5) / sub as f64)
                            / np as f64;
                        let r = (1.0 - z * z).max(0.0).sqrt();
                        let w = t * (r * phi.cos()) as f32
                            + b * (r * phi.sin()) as f32
                            + axis * z as f32;
                        s += pdf(w);
                    }
                }
                let area = (z0 - z1) * std::f64::consts::TAU / np as f64;
                exp[it * np + ip] = s / (sub * sub) as f64 * area * n as f64;
            }
        }
        chi2(&obs, &exp)
    }

    /// z band edges: 40 bands uniform in angle up to `theta_max`, then one band to −1.
    pub fn z_edges(theta_max: f64) -> Vec<f64> {
        let tm = theta_max.min(std::f64::consts::PI);
        let mut e: Vec<f64> = (0..=40).map(|k| (tm * k as f64 / 40.0).cos()).collect();
        if tm < std::f64::consts::PI {
            e.push(-1.0);
        }
        e
    }

    #[test]
    fn phong_and_cosine_sampling_pass_chi2() {
        // α = 0.01 per test; 200 000 samples, 3 200 bins (pooled to E ≥ 5).
        let n = 200_000;
        let axis = Vec3::new(0.3, -0.5, 0.8).normalize();
        for s in [1.0f32, 10.0, 60.0, 500.0] {
            let mut rng = Rng::new(7, s as u64, 0);
            // Bands out to 5 lobe widths (the lobe's angular scale is ~1/√s).
            let edges = z_edges(5.0 / (s as f64).sqrt());
            let (stat, dof) = chi2_sphere(
                n,
                axis,
                &edges,
                80,
                |_| phong_lobe(axis, s, rng.f32(), rng.f32()),
                |w| phong_pdf(axis, s, w) as f64,
            );
            let crit = chi2_critical(dof, Z_001);
            assert!(
                stat < crit,
                "Phong s={s}: chi2 {stat:.1} ≥ {crit:.1} (dof {dof})"
            );
        }
        let mut rng = Rng::new(9, 0, 0);
        let (stat, dof) = chi2_sphere(
            n,
            axis,
            &z_edges(std::f64::consts::PI),
            80,
            |_| cosine_hemisphere(axis, rng.f32(), rng.f32()),
            |w| (w.dot(axis).max(0.0) / PI) as f64,
        );
        assert!(
            stat < chi2_critical(dof, Z_001),
            "cosine: chi2 {stat:.1} (dof {dof})"
        );
    }

    #[test]
    fn env_sampling_passes_chi2_and_pdf_matches() {
        // A map with a sun, a gradient and a black region: sampled directions follow the pdf.
        let shape = MapShape::equirect(32);
        let sun = Vec3::new(0.5, 0.2, 0.6).normalize();
        let map = EnvMap::from_fn(shape, |d| {
            let d = d.as_vec3();
            if d.dot(sun) > 0.98 {
                [500.0, 400.0, 300.0]
            } else if d.z < -0.3 {
                [0.0; 3]
            } else {
                [1.0 + d.z, 1.0, 0.5 + d.x.abs()]
            }
        });
        let env = EnvLight::new(&map);
        let n = 400_000;
        let mut rng = Rng::new(3, 0, 0);
        let mut bad = 0;
        // Bands on the map's own rows so that each bin is inside one row of pixels.
        let edges: Vec<f64> = (0..=32)
            .map(|j| (std::f64::consts::PI * j as f64 / 32.0).cos())
            .collect();
        let (stat, dof) = chi2_sphere(
            n,
            Vec3::Z,
            &edges,
            64,
            |_| {
                let (d, p, _) = env.sample(rng.f32(), rng.f32(), rng.f32(), rng.f32());
                if (env.pdf(d) - p).abs() > 1e-3 * p {
                    bad += 1;
                }
                d
            },
            |w| env.pdf(w) as f64,
        );
        assert!(
            stat < chi2_critical(dof, Z_001),
            "env: chi2 {stat:.1} (dof {dof})"
        );
        // pdf reported with a sample equals pdf(direction) except for float ties on pixel edges.
        assert!(bad < n / 10_000, "{bad} mismatching pdfs");
        // The pdf integrates to 1 (sum over pixels of pdf·Ω).
        let total: f64 = (0..shape.height)
            .flat_map(|j| (0..shape.width).map(move |i| (i, j)))
            .map(|(i, j)| env.pdf(shape.pixel_dir(i, j).as_vec3()) as f64 * shape.solid_angle(i, j))
            .sum();
        assert!((total - 1.0).abs() < 1e-4, "{total}");
    }
}
