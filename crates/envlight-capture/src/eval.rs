//! Comparing a reconstruction with the ground truth: per-pixel relative error on covered pixels,
//! the brightest light's direction, irradiance (convolved) error, orientation error.

use envlight_core::envmap::luminance;
use envlight_core::{EnvMap, MapShape};
use glam::{DQuat, DVec3};
use serde::Serialize;

#[derive(Clone, Debug, Default, Serialize)]
pub struct MapErrors {
    pub covered: usize,
    /// Scale applied to the reconstruction before comparing (1 unless fitted).
    pub scale: f64,
    pub median_rel: f64,
    pub p90_rel: f64,
}

/// Relative luminance error |Y_rec − Y_gt| / max(Y_gt, ε) over pixels covered by observations
/// (coverage G channel > 0), ε = 10⁻³ × the mean luminance (so black pixels do not divide by zero).
/// With `fit_scale` the reconstruction is first scaled by the median of Y_gt/Y_rec.
pub fn map_errors(rec: &EnvMap, gt: &EnvMap, coverage: &EnvMap, fit_scale: bool) -> MapErrors {
    let mean = gt.data().iter().map(|p| luminance(*p) as f64).sum::<f64>() / gt.data().len() as f64;
    let eps = 1e-3 * mean;
    let idx: Vec<usize> = (0..rec.data().len())
        .filter(|&k| coverage.data()[k][1] > 0.0 && coverage.data()[k][2] == 0.0)
        .collect();
    let scale = if fit_scale {
        let mut r: Vec<f64> = idx
            .iter()
            .filter_map(|&k| {
                let (a, b) = (
                    luminance(rec.data()[k]) as f64,
                    luminance(gt.data()[k]) as f64,
                );
                (a > eps && b > eps).then(|| (b / a).ln())
            })
            .collect();
        crate::median(&mut r).map(f64::exp).unwrap_or(1.0)
    } else {
        1.0
    };
    let mut e: Vec<f64> = idx
        .iter()
        .map(|&k| {
            let (a, b) = (
                scale * luminance(rec.data()[k]) as f64,
                luminance(gt.data()[k]) as f64,
            );
            (a - b).abs() / b.max(eps)
        })
        .collect();
    let covered = e.len();
    let median_rel = crate::median(&mut e).unwrap_or(f64::NAN);
    e.sort_by(|a, b| a.total_cmp(b));
    let p90_rel = e.get(covered * 9 / 10).copied().unwrap_or(f64::NAN);
    MapErrors {
        covered,
        scale,
        median_rel,
        p90_rel,
    }
}

/// The brightest light: the peak-luminance pixel, refined to the Y·Ω-weighted centroid of the
/// pixels within `cone_deg` of it that are at least 10 % of the peak (robust to a clipped,
/// flat-topped sun and to other lights elsewhere). Returns the direction and the light's energy
/// Σ Y·Ω over that cone (no threshold), for comparing intensities.
pub fn brightest_light(map: &EnvMap, cone_deg: f64) -> (DVec3, f64) {
    let s = map.shape();
    let omega = s.solid_angles();
    let mut peak = (0.0f32, DVec3::Z);
    for j in 0..s.height {
        for i in 0..s.width {
            let y = luminance(map.data()[j * s.width + i]);
            if s.is_valid(i, j) && y > peak.0 {
                peak = (y, s.pixel_dir(i, j));
            }
        }
    }
    let cos_cone = cone_deg.to_radians().cos();
    let (mut acc, mut energy) = (DVec3::ZERO, 0.0);
    for j in 0..s.height {
        for i in 0..s.width {
            let k = j * s.width + i;
            let d = s.pixel_dir(i, j);
            if !s.is_valid(i, j) || d.dot(peak.1) < cos_cone {
                continue;
            }
            let y = luminance(map.data()[k]);
            energy += y as f64 * omega[k];
            if y >= 0.1 * peak.0 {
                acc += d * (y as f64 * omega[k]);
            }
        }
    }
    (acc.normalize_or(peak.1), energy)
}

/// Where `map` puts a light expected near `around`: the Y·Ω-weighted centroid of its pixels within
/// `cone_deg` of `around` that are at least 10 % of the peak there, and their energy Σ Y·Ω.
pub fn light_near(map: &EnvMap, around: DVec3, cone_deg: f64) -> (DVec3, f64) {
    let s = map.shape();
    let omega = s.solid_angles();
    let cos_cone = cone_deg.to_radians().cos();
    let inside: Vec<(usize, DVec3)> = (0..s.pixel_count())
        .filter(|&k| s.is_valid(k % s.width, k / s.width))
        .map(|k| (k, s.pixel_dir(k % s.width, k / s.width)))
        .filter(|(_, d)| d.dot(around) >= cos_cone)
        .collect();
    let peak = inside
        .iter()
        .map(|&(k, _)| luminance(map.data()[k]))
        .fold(0.0f32, f32::max);
    let (mut acc, mut energy) = (DVec3::ZERO, 0.0);
    for &(k, d) in &inside {
        let y = luminance(map.data()[k]);
        energy += y as f64 * omega[k];
        if y >= 0.1 * peak {
            acc += d * (y as f64 * omega[k]);
        }
    }
    (acc.normalize_or(around), energy)
}

/// Irradiance maps of both (angular, `size`²) via the exact convolution; (median, max) relative
/// difference over all output pixels, after `scale` is applied to `rec`.
pub fn irradiance_errors(rec: &EnvMap, gt: &EnvMap, size: usize, scale: f64) -> (f64, f64) {
    let r = irradiance_report(rec, gt, size, scale);
    (r.median, r.max)
}

/// The irradiance comparison in three normalisations, and where the worst normal is.
#[derive(Clone, Debug, Default, Serialize)]
pub struct IrradianceErrors {
    /// |Δ| / E_gt per output pixel (luminance): median and max.
    pub median: f64,
    pub max: f64,
    /// Issue 13's metric: max of |Δ| / (E_gt + 0.01 · mean E_gt).
    pub max_issue13: f64,
    /// max |Δ| / mean E_gt: the error on the map's scale (large relative errors where E_gt is
    /// small weigh little here).
    pub max_of_mean: f64,
    /// The normal with the largest relative error, and E_gt there over the map's mean.
    pub worst_normal: [f64; 3],
    pub worst_over_mean: f64,
}

/// See [`IrradianceErrors`]; `scale` is applied to `rec` first.
pub fn irradiance_report(rec: &EnvMap, gt: &EnvMap, size: usize, scale: f64) -> IrradianceErrors {
    use envlight_convolve::{convolve, ConvolveOptions};
    let opts = ConvolveOptions {
        quadrature_probes: 0,
        ..ConvolveOptions::new(MapShape::angular(size), vec![])
    };
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let run = |m: &EnvMap| {
        convolve(m, &opts, &|_, _| {}, &cancel)
            .expect("valid options")
            .maps
            .irradiance
    };
    let (a, b) = (run(rec), run(gt));
    let s = a.shape();
    let mut v = Vec::new();
    for j in 0..s.height {
        for i in 0..s.width {
            if !s.is_valid(i, j) {
                continue;
            }
            let k = j * s.width + i;
            let (x, y) = (
                scale * luminance(a.data()[k]) as f64,
                luminance(b.data()[k]) as f64,
            );
            v.push((x, y, s.pixel_dir(i, j)));
        }
    }
    let mean = v.iter().map(|t| t.1).sum::<f64>() / v.len().max(1) as f64;
    let mut out = IrradianceErrors::default();
    let mut e = Vec::with_capacity(v.len());
    for &(x, y, n) in &v {
        let d = (x - y).abs();
        let rel = d / y.max(1e-12);
        if rel > out.max {
            out.max = rel;
            out.worst_normal = n.to_array();
            out.worst_over_mean = y / mean.max(1e-300);
        }
        out.max_issue13 = out.max_issue13.max(d / (y.abs() + 0.01 * mean).max(1e-300));
        out.max_of_mean = out.max_of_mean.max(d / mean.max(1e-300));
        e.push(rel);
    }
    out.median = crate::median(&mut e).unwrap_or(f64::NAN);
    out
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct OrientationErrors {
    pub median_deg: f64,
    pub max_deg: f64,
    /// After removing the best single global rotation (the gauge the frames cannot observe).
    pub median_gauge_free_deg: f64,
}

pub fn orientation_errors(est: &[DQuat], truth: &[DQuat]) -> OrientationErrors {
    let mut e: Vec<f64> = est
        .iter()
        .zip(truth)
        .map(|(a, b)| a.angle_between(*b).to_degrees())
        .collect();
    let max = e.iter().copied().fold(0.0, f64::max);
    let median = crate::median(&mut e).unwrap_or(f64::NAN);
    // Chordal mean of G_i = T_i E_i⁻¹ (sign-aligned quaternions).
    let mut acc = glam::DVec4::ZERO;
    for (a, b) in est.iter().zip(truth) {
        let g = *b * a.inverse();
        let v = glam::DVec4::new(g.x, g.y, g.z, g.w);
        acc += if v.w < 0.0 { -v } else { v };
    }
    let g = DQuat::from_vec4(acc).normalize();
    let mut e2: Vec<f64> = est
        .iter()
        .zip(truth)
        .map(|(a, b)| (g * *a).angle_between(*b).to_degrees())
        .collect();
    OrientationErrors {
        median_deg: median,
        max_deg: max,
        median_gauge_free_deg: crate::median(&mut e2).unwrap_or(f64::NAN),
    }
}
