//! The path-traced reference of Fig. 4: the same modified Phong BRDF as the maps (paper Eq. 2),
//! fr = kd/π + ks·(s+1)/(2π)·cos^s α / |n·ωi|, so the reflected-radiance integrand is
//! fr·|n·ωi| = kd/π·cos θi + ks·(s+1)/(2π)·cos^s α over the upper hemisphere — with visibility,
//! self-occlusion and self-reflection (interreflection between objects), which the map renderer
//! approximates by AO or leaves out.
//!
//! Estimator per bounce: next-event estimation from the environment's importance sampler and a BRDF
//! sample (mixture of the cosine and Phong lobes, picked by luminance of kd and ks), combined with
//! the power heuristic (multiple importance sampling, Veach). Russian roulette after 3 bounces.
//! The environment is the map's pixels as a piecewise-constant function ([`EnvLight`]), which is
//! exactly what the convolution integrates. Primary-ray misses show the map bilinearly, as in the
//! map renderer, so backgrounds agree pixel for pixel.
//!
//! Convergence: passes of `batch` samples per pixel until the noise — the RMS standard error of the
//! pixel means over pixels that see an object, divided by their mean luminance — is ≤ `target_noise`
//! (or `max_spp`). It is the floor a relative RMSE against the reference cannot go below.

use crate::sampling::{cosine_hemisphere, phong_lobe, phong_pdf, EnvLight, Rng};
use crate::world::{reflect, Camera, Material, World};
use envlight_core::envmap::luminance;
use envlight_core::EnvMap;
use glam::Vec3;
use std::f32::consts::PI;
use std::sync::atomic::{AtomicBool, Ordering};

/// Path tracer settings.
#[derive(Clone, Copy, Debug)]
pub struct PtSettings {
    /// Samples per pixel per pass.
    pub batch: usize,
    /// Stop after this many samples per pixel.
    pub max_spp: usize,
    /// Stop when the RMS standard error over object pixels, relative to their mean, is at most this.
    pub target_noise: f32,
    /// Maximum path length (bounces).
    pub max_depth: usize,
    /// Seed.
    pub seed: u64,
}

impl Default for PtSettings {
    fn default() -> Self {
        PtSettings {
            batch: 16,
            max_spp: 4096,
            target_noise: 0.01,
            max_depth: 8,
            seed: 1,
        }
    }
}

/// A converged (or capped) path-traced image.
pub struct PtImage {
    /// Mean radiance per pixel.
    pub image: crate::render::Image,
    /// Standard error of each pixel's mean luminance.
    pub std_error: Vec<f32>,
    /// Samples per pixel taken.
    pub spp: usize,
    /// RMS standard error over object pixels relative to their mean luminance, at the end.
    pub noise: f32,
    /// Seconds.
    pub seconds: f64,
}

fn mis(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 <= 0.0 {
        0.0
    } else {
        a2 / (a2 + b2)
    }
}

/// Probability of choosing the diffuse lobe when sampling the BRDF.
fn p_diffuse(m: &Material) -> f32 {
    let (d, s) = (luminance(m.kd).max(0.0), luminance(m.ks).max(0.0));
    if d + s <= 0.0 {
        1.0
    } else {
        d / (d + s)
    }
}

/// The integrand fr·|n·ωi| (per channel) and the BRDF sampling pdf at `wi`.
fn eval(m: &Material, n: Vec3, r: Vec3, wi: Vec3) -> ([f32; 3], f32) {
    let c = n.dot(wi);
    if c <= 0.0 {
        return ([0.0; 3], 0.0);
    }
    let s = m.shininess as f32;
    let spec = phong_pdf(r, s, wi);
    let diff = c / PI;
    let pd = p_diffuse(m);
    (
        [0, 1, 2].map(|k| m.kd[k] * diff + m.ks[k] * spec),
        pd * diff + (1.0 - pd) * spec,
    )
}

/// Radiance along a camera ray (one path sample). `bg` is the bilinear map for primary misses.
pub fn radiance(
    world: &World,
    env: &EnvLight,
    bg: &EnvMap,
    o: Vec3,
    d: Vec3,
    max_depth: usize,
    rng: &mut Rng,
) -> ([f32; 3], bool) {
    let eps = world.epsilon();
    let mut l = [0.0f32; 3];
    let mut beta = [1.0f32; 3];
    let (mut o, mut d) = (o, d);
    let mut pdf_prev = 0.0f32; // BRDF pdf of the last bounce (0 = primary ray)
    let mut hit_any = false;
    for depth in 0..max_depth {
        let Some(hit) = world.accel.intersect(o, d, 0.0, f32::INFINITY) else {
            let le = if depth == 0 {
                bg.sample(d.as_dvec3())
            } else {
                env.radiance(d)
            };
            let w = if depth == 0 {
                1.0
            } else {
                mis(pdf_prev, env.pdf(d))
            };
            for c in 0..3 {
                l[c] += beta[c] * le[c] * w;
            }
            break;
        };
        if depth == 0 {
            hit_any = true;
        }
        let inst = &world.instances[hit.instance as usize];
        let m = inst.material;
        let sp = world.surface(&hit, d);
        let n = sp.ns;
        let r = reflect(d, n);
        let p = sp.p + sp.ng * eps;
        // Next-event estimation from the environment.
        let (wi, pe, le) = env.sample(rng.f32(), rng.f32(), rng.f32(), rng.f32());
        if pe > 0.0 && wi.dot(sp.ng) > 0.0 {
            let (f, pb) = eval(&m, n, r, wi);
            if f.iter().any(|&x| x > 0.0) && !world.accel.occluded(p, wi, 0.0, f32::INFINITY) {
                let w = mis(pe, pb) / pe;
                for c in 0..3 {
                    l[c] += beta[c] * f[c] * le[c] * w;
                }
            }
        }
        // BRDF sample for the next segment.
        let pd = p_diffuse(&m);
        let (u0, u1, u2) = (rng.f32(), rng.f32(), rng.f32());
        let wi = if u0 < pd {
            cosine_hemisphere(n, u1, u2)
        } else {
            phong_lobe(r, m.shininess as f32, u1, u2)
        };
        if wi.dot(sp.ng) <= 0.0 {
            break;
        }
        let (f, pb) = eval(&m, n, r, wi);
        if pb <= 0.0 {
            break;
        }
        for c in 0..3 {
            beta[c] *= f[c] / pb;
        }
        if depth >= 3 {
            let q = beta.iter().cloned().fold(0.0f32, f32::max).min(0.95);
            if rng.f32() >= q {
                break;
            }
            beta = beta.map(|b| b / q);
        }
        pdf_prev = pb;
        o = p;
        d = wi;
    }
    (l, hit_any)
}

/// Renders to convergence. `progress(spp done, max_spp, noise)`; `cancel` stops it (`None`).
pub fn path_trace(
    world: &World,
    camera: &Camera,
    env_map: &EnvMap,
    settings: &PtSettings,
    progress: &(dyn Fn(usize, usize, f32) + Sync),
    cancel: &AtomicBool,
) -> Option<PtImage> {
    let t0 = envlight_core::clock::Stopwatch::start();
    let env = EnvLight::new(env_map);
    let (w, h) = (camera.width, camera.height);
    let npx = w * h;
    let mut sum = vec![[0.0f64; 3]; npx];
    let mut sum_y = vec![0.0f64; npx];
    let mut sum_y2 = vec![0.0f64; npx];
    let mut hits = vec![0u32; npx];
    let mut spp = 0usize;
    let batch = settings.batch.max(1);
    let mut noise = f32::INFINITY;
    while spp < settings.max_spp {
        let n_this = batch.min(settings.max_spp - spp);
        let pass = spp as u64;
        let px = |k: usize| -> Option<([f64; 3], f64, f64, u32)> {
            if k.is_multiple_of(w) && cancel.load(Ordering::Relaxed) {
                return None;
            }
            let (i, j) = (k % w, k / w);
            let mut rng = Rng::new(settings.seed, k as u64, pass + 1);
            let mut acc = ([0.0f64; 3], 0.0f64, 0.0f64, 0u32);
            for _ in 0..n_this {
                let x = i as f32 + rng.f32();
                let y = j as f32 + rng.f32();
                let d = camera.ray(x, y);
                let (l, hit) = radiance(
                    world,
                    &env,
                    env_map,
                    camera.position,
                    d,
                    settings.max_depth,
                    &mut rng,
                );
                let yl = luminance(l) as f64;
                for (a, v) in acc.0.iter_mut().zip(l) {
                    *a += v as f64;
                }
                acc.1 += yl;
                acc.2 += yl * yl;
                acc.3 += hit as u32;
            }
            Some(acc)
        };
        #[cfg(feature = "parallel")]
        let res: Option<Vec<_>> = {
            use rayon::prelude::*;
            (0..npx).into_par_iter().map(px).collect()
        };
        #[cfg(not(feature = "parallel"))]
        let res: Option<Vec<_>> = (0..npx).map(px).collect();
        let res = res?;
        for (k, r) in res.into_iter().enumerate() {
            for (a, v) in sum[k].iter_mut().zip(r.0) {
                *a += v;
            }
            sum_y[k] += r.1;
            sum_y2[k] += r.2;
            hits[k] += r.3;
        }
        spp += n_this;
        // RMS standard error of the pixel means over pixels that see an object, relative to their
        // mean luminance: the noise floor of a relative RMSE against this image.
        let (mut var_sum, mut y_sum, mut cnt) = (0.0f64, 0.0f64, 0usize);
        let nn = spp as f64;
        for k in 0..npx {
            if hits[k] == 0 {
                continue;
            }
            let mean = sum_y[k] / nn;
            let var = (sum_y2[k] / nn - mean * mean).max(0.0) * nn / (nn - 1.0).max(1.0);
            var_sum += var / nn;
            y_sum += mean;
            cnt += 1;
        }
        noise = if cnt > 0 && y_sum > 0.0 {
            ((var_sum / cnt as f64).sqrt() / (y_sum / cnt as f64)) as f32
        } else {
            0.0
        };
        progress(spp, settings.max_spp, noise);
        if spp >= 2 * batch && noise <= settings.target_noise {
            break;
        }
    }
    let nn = spp as f64;
    let data = sum.iter().map(|s| s.map(|v| (v / nn) as f32)).collect();
    let std_error = (0..npx)
        .map(|k| {
            let mean = sum_y[k] / nn;
            let var = (sum_y2[k] / nn - mean * mean).max(0.0) * nn / (nn - 1.0).max(1.0);
            (var / nn).sqrt() as f32
        })
        .collect();
    let coverage = hits.iter().map(|&c| c as f32 / nn as f32).collect();
    Some(PtImage {
        image: crate::render::Image {
            width: w,
            height: h,
            data,
            coverage,
        },
        std_error,
        spp,
        noise,
        seconds: t0.seconds(),
    })
}
