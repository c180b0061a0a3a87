//! Ambient occlusion baking (paper §3.4): A(x) = (1/π) ∫_Ω V(x, ω) cos θ dω, V = 0 where a ray from
//! x hits any object (virtual or real proxy) within `max_distance`. Estimated with N cosine-weighted
//! directions (Malley), stratified on a √N×√N grid with a per-point random offset, so A is the
//! fraction of unblocked directions. Deterministic: the offsets come from (seed, instance, point).
//!
//! Storage: a lightmap when the mesh has a lightmap UV set (built-in proxies always do; glTF
//! TEXCOORD_1), else per vertex. Real proxies also get A_real (only real geometry counts) and the
//! shadow ratio A/A_real that darkens the background photo (contact shadows without differential
//! rendering). Noise: each point's binomial standard error √(A(1−A)/N), an upper bound for
//! stratified sampling; the mean and maximum are reported.

use crate::sampling::{cosine_hemisphere, Rng};
use crate::world::World;
use glam::{Vec2, Vec3};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Baking parameters.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AoSettings {
    /// Directions per point (rounded up to a square).
    pub samples: usize,
    /// Occluders farther than this do not count (scene units); `None` = the scene's size.
    pub max_distance: Option<f32>,
    /// Lightmap resolution (texels per side).
    pub lightmap_size: usize,
    /// Seed of the per-point stratification offsets.
    pub seed: u64,
}

impl Default for AoSettings {
    fn default() -> Self {
        AoSettings {
            samples: 256,
            max_distance: None,
            lightmap_size: 256,
            seed: 1,
        }
    }
}

/// One instance's baked AO.
#[derive(Clone, Debug)]
pub enum AoData {
    /// Per vertex, in mesh vertex order.
    Vertex(Vec<f32>),
    /// A `size`×`size` lightmap addressed by the mesh's lightmap UVs (row 0 at v = 0).
    Lightmap {
        /// Texels per side.
        size: usize,
        /// A with every object as occluder.
        ao: Vec<f32>,
        /// A with only real proxies as occluders (real instances only).
        ao_real: Option<Vec<f32>>,
    },
}

/// Per-instance bake plus its noise figures.
#[derive(Clone, Debug)]
pub struct AoBake {
    /// Same order as the world's instances.
    pub data: Vec<AoData>,
    /// Directions per point actually used (N rounded up to a square).
    pub samples: usize,
    /// Resolved max distance.
    pub max_distance: f32,
    /// Per instance: (points baked, mean standard error, max standard error).
    pub noise: Vec<(usize, f32, f32)>,
    /// Seconds.
    pub seconds: f64,
}

/// Errors of baking.
#[derive(Debug, thiserror::Error)]
pub enum AoError {
    /// Interrupted.
    #[error("cancelled")]
    Cancelled,
    /// Bad settings.
    #[error("{0}")]
    Invalid(String),
}

impl AoBake {
    /// A at a surface point of instance `inst` (vertex AO interpolated with the hit's barycentrics).
    pub fn at(
        &self,
        world: &World,
        inst: usize,
        tri: u32,
        b1: f32,
        b2: f32,
        uv: Option<Vec2>,
    ) -> f32 {
        match &self.data[inst] {
            AoData::Vertex(v) => {
                let [a, b, c] = world.instances[inst].mesh.indices[tri as usize];
                v[a as usize] * (1.0 - b1 - b2) + v[b as usize] * b1 + v[c as usize] * b2
            }
            AoData::Lightmap { size, ao, .. } => bilinear(ao, *size, uv.unwrap_or(Vec2::ZERO)),
        }
    }

    /// Shadow ratio A/A_real on a real proxy (1 = no virtual occluder nearby).
    pub fn shadow(&self, inst: usize, uv: Option<Vec2>) -> f32 {
        match &self.data[inst] {
            AoData::Lightmap {
                size,
                ao,
                ao_real: Some(r),
            } => {
                let uv = uv.unwrap_or(Vec2::ZERO);
                let (a, b) = (bilinear(ao, *size, uv), bilinear(r, *size, uv));
                if b <= 1e-3 {
                    1.0
                } else {
                    (a / b).clamp(0.0, 1.0)
                }
            }
            _ => 1.0,
        }
    }

    /// A_real on a real proxy (its own occlusion by the real scene, for the synthetic background).
    pub fn real_ao(&self, inst: usize, uv: Option<Vec2>) -> f32 {
        match &self.data[inst] {
            AoData::Lightmap {
                size,
                ao_real: Some(r),
                ..
            } => bilinear(r, *size, uv.unwrap_or(Vec2::ZERO)),
            _ => 1.0,
        }
    }
}

/// Bilinear lookup with texel centres at (i + ½)/size, clamped at the borders.
pub fn bilinear(tex: &[f32], size: usize, uv: Vec2) -> f32 {
    let x = (uv.x * size as f32 - 0.5).clamp(0.0, (size - 1) as f32);
    let y = (uv.y * size as f32 - 0.5).clamp(0.0, (size - 1) as f32);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(size - 1), (y0 + 1).min(size - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let t = |i: usize, j: usize| tex[j * size + i];
    (t(x0, y0) * (1.0 - fx) + t(x1, y0) * fx) * (1.0 - fy)
        + (t(x0, y1) * (1.0 - fx) + t(x1, y1) * fx) * fy
}

/// AO at one point: (A with everything, A with real proxies only). `k` = √N.
pub fn ao_point(
    world: &World,
    p: Vec3,
    n: Vec3,
    k: usize,
    max_d: f32,
    rng: &mut Rng,
    want_real: bool,
) -> (f32, f32) {
    let eps = world.epsilon();
    let o = p + n * eps;
    let (ou, ov) = (rng.f32(), rng.f32());
    let (mut free, mut free_real) = (0usize, 0usize);
    let real = |i: u32| world.instances[i as usize].real;
    for a in 0..k {
        for b in 0..k {
            let u1 = ((a as f32 + ou) / k as f32).min(0.999_999);
            let u2 = (b as f32 + ov) / k as f32;
            let d = cosine_hemisphere(n, u1, u2);
            if want_real {
                if world.accel.occluded_by(o, d, 0.0, max_d, &real) {
                    continue;
                }
                free_real += 1;
                if !world.accel.occluded_by(o, d, 0.0, max_d, &|i| !real(i)) {
                    free += 1;
                }
            } else if !world.accel.occluded(o, d, 0.0, max_d) {
                free += 1;
            }
        }
    }
    let n = (k * k) as f32;
    (free as f32 / n, free_real as f32 / n)
}

/// Bakes every instance. `progress(done, total)` counts points; `cancel` stops the work.
pub fn bake(
    world: &World,
    settings: &AoSettings,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<AoBake, AoError> {
    let t0 = envlight_core::clock::Stopwatch::start();
    if settings.samples == 0 || settings.samples > 1 << 20 {
        return Err(AoError::Invalid(format!(
            "AO samples must be 1…{} (got {})",
            1 << 20,
            settings.samples
        )));
    }
    if !(1..=8192).contains(&settings.lightmap_size) {
        return Err(AoError::Invalid(format!(
            "lightmap size must be 1…8192 (got {})",
            settings.lightmap_size
        )));
    }
    let k = (settings.samples as f64).sqrt().ceil() as usize;
    let max_d = settings.max_distance.unwrap_or(world.accel.extent);
    if !(max_d > 0.0 && max_d.is_finite()) {
        return Err(AoError::Invalid(format!(
            "AO max distance must be > 0 (got {max_d})"
        )));
    }
    // Work items: per instance, its points (vertices, or lightmap texels covered by triangles).
    struct Job {
        points: Vec<(Vec3, Vec3, usize)>, // position, normal, output slot
        slots: usize,
        lightmap: bool,
        real: bool,
        covered: Vec<bool>,
    }
    let size = settings.lightmap_size;
    let jobs: Vec<Job> = world
        .instances
        .iter()
        .map(|inst| {
            let m = &inst.mesh;
            match &m.lightmap_uv {
                Some(uv) => {
                    let (points, covered) = rasterize(m, uv, size);
                    Job {
                        points,
                        slots: size * size,
                        lightmap: true,
                        real: inst.real,
                        covered,
                    }
                }
                None => Job {
                    points: m
                        .positions
                        .iter()
                        .zip(&m.normals)
                        .enumerate()
                        .map(|(i, (p, n))| (*p, *n, i))
                        .collect(),
                    slots: m.positions.len(),
                    lightmap: false,
                    real: inst.real,
                    covered: Vec::new(),
                },
            }
        })
        .collect();
    let total: usize = jobs.iter().map(|j| j.points.len()).sum();
    let done = AtomicUsize::new(0);
    let mut data = Vec::new();
    let mut noise = Vec::new();
    for (ji, job) in jobs.iter().enumerate() {
        let want_real = job.real && job.lightmap;
        let eval = |&(p, n, slot): &(Vec3, Vec3, usize)| -> (usize, f32, f32) {
            let mut rng = Rng::new(settings.seed, ji as u64, slot as u64);
            let (a, r) = ao_point(world, p, n, k, max_d, &mut rng, want_real);
            (slot, a, r)
        };
        let chunk = 256;
        let results: Vec<Vec<(usize, f32, f32)>> = {
            let chunks: Vec<&[(Vec3, Vec3, usize)]> = job.points.chunks(chunk).collect();
            let run = |c: &&[(Vec3, Vec3, usize)]| -> Option<Vec<(usize, f32, f32)>> {
                if cancel.load(Ordering::Relaxed) {
                    return None;
                }
                let r = c.iter().map(eval).collect();
                let d = done.fetch_add(c.len(), Ordering::Relaxed) + c.len();
                progress(d, total);
                Some(r)
            };
            #[cfg(feature = "parallel")]
            let out: Option<Vec<_>> = {
                use rayon::prelude::*;
                chunks.par_iter().map(run).collect()
            };
            #[cfg(not(feature = "parallel"))]
            let out: Option<Vec<_>> = chunks.iter().map(run).collect();
            out.ok_or(AoError::Cancelled)?
        };
        let mut ao = vec![1.0f32; job.slots];
        let mut ao_real = vec![1.0f32; if want_real { job.slots } else { 0 }];
        let (mut se_sum, mut se_max) = (0.0f64, 0.0f32);
        let nn = (k * k) as f32;
        for &(slot, a, r) in results.iter().flatten() {
            ao[slot] = a;
            if want_real {
                ao_real[slot] = r;
            }
            let se = (a * (1.0 - a) / nn).sqrt();
            se_sum += se as f64;
            se_max = se_max.max(se);
        }
        let npts = job.points.len();
        noise.push((npts, (se_sum / npts.max(1) as f64) as f32, se_max));
        if job.lightmap {
            dilate(&mut ao, &job.covered, size);
            if want_real {
                dilate(&mut ao_real, &job.covered, size);
            }
            data.push(AoData::Lightmap {
                size,
                ao,
                ao_real: want_real.then_some(ao_real),
            });
        } else {
            data.push(AoData::Vertex(ao));
        }
    }
    Ok(AoBake {
        data,
        samples: k * k,
        max_distance: max_d,
        noise,
        seconds: t0.seconds(),
    })
}

/// Texels whose centre lies in a triangle's UV image → (world position, normal, texel index).
fn rasterize(
    m: &crate::mesh::Mesh,
    uv: &[Vec2],
    size: usize,
) -> (Vec<(Vec3, Vec3, usize)>, Vec<bool>) {
    let mut covered = vec![false; size * size];
    let mut pts = Vec::new();
    let s = size as f32;
    for t in &m.indices {
        let [a, b, c] = t.map(|i| i as usize);
        let (ua, ub, uc) = (uv[a] * s, uv[b] * s, uv[c] * s);
        let area = (ub - ua).perp_dot(uc - ua);
        if area.abs() < 1e-12 {
            continue;
        }
        let lo = ua.min(ub).min(uc).floor().max(Vec2::ZERO);
        let hi = ua.max(ub).max(uc).ceil().min(Vec2::splat(s));
        for y in lo.y as usize..hi.y as usize {
            for x in lo.x as usize..hi.x as usize {
                let q = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let w1 = (q - ua).perp_dot(uc - ua) / area;
                let w2 = (ub - ua).perp_dot(q - ua) / area;
                let w0 = 1.0 - w1 - w2;
                let tol = -1e-5;
                if w0 < tol || w1 < tol || w2 < tol {
                    continue;
                }
                let idx = y * size + x;
                if covered[idx] {
                    continue;
                }
                covered[idx] = true;
                let p = m.positions[a] * w0 + m.positions[b] * w1 + m.positions[c] * w2;
                let n = (m.normals[a] * w0 + m.normals[b] * w1 + m.normals[c] * w2)
                    .normalize_or(Vec3::Z);
                pts.push((p, n, idx));
            }
        }
    }
    (pts, covered)
}

/// Fills uncovered texels from covered neighbours (4 rounds), so bilinear lookups at chart edges
/// never mix in unbaked texels.
fn dilate(tex: &mut [f32], covered: &[bool], size: usize) {
    let mut have = covered.to_vec();
    for _ in 0..4 {
        let prev = have.clone();
        let src = tex.to_vec();
        for y in 0..size {
            for x in 0..size {
                let i = y * size + x;
                if prev[i] {
                    continue;
                }
                let (mut s, mut n) = (0.0, 0);
                for (dx, dy) in [
                    (-1i64, 0i64),
                    (1, 0),
                    (0, -1),
                    (0, 1),
                    (-1, -1),
                    (1, 1),
                    (-1, 1),
                    (1, -1),
                ] {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if xx < 0 || yy < 0 || xx >= size as i64 || yy >= size as i64 {
                        continue;
                    }
                    let j = yy as usize * size + xx as usize;
                    if prev[j] {
                        s += src[j];
                        n += 1;
                    }
                }
                if n > 0 {
                    tex[i] = s / n as f32;
                    have[i] = true;
                }
            }
        }
    }
}
