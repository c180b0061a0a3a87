//! The paper's renderer (§3.3–3.5): two map lookups per shading point,
//! Lo = kd·AO·Ed(n) + ks·Es_s(ωr), with AO from the baked lightmaps / vertex AO. Real proxies are not
//! drawn: where a camera ray hits one, the background photo is multiplied by the proxy's shadow ratio
//! A/A_real (contact shadows of virtual objects on the real table, §3.4). Without a photo the
//! background is synthesised from the environment (and the proxies shaded with their own material
//! and A_real), so the output is a complete "AR picture".
//!
//! Antialiasing: k×k stratified jittered samples per pixel (deterministic per pixel). Output is
//! linear radiance in the environment's units, plus per-pixel coverage of virtual objects.

use crate::ao::AoBake;
use crate::lights::DirectLights;
use crate::sampling::Rng;
use crate::world::{reflect, Material, World};
use envlight_core::{EnvMap, ReflectionMaps};
use glam::Vec3;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The two lookups the shading needs, by whatever method they were made.
pub trait Lighting: Sync {
    /// Ed(n).
    fn irradiance(&self, n: Vec3) -> [f32; 3];
    /// Es_s(ωr) for the world's `lobe`-th shininess.
    fn specular(&self, lobe: usize, r: Vec3) -> [f32; 3];
}

impl Lighting for ReflectionMaps {
    fn irradiance(&self, n: Vec3) -> [f32; 3] {
        self.irradiance.sample(n.as_dvec3())
    }
    fn specular(&self, lobe: usize, r: Vec3) -> [f32; 3] {
        self.specular[lobe].map.sample(r.as_dvec3())
    }
}

/// A linear RGB image, row-major, with the fraction of each pixel covered by virtual objects.
#[derive(Clone, Debug)]
pub struct Image {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Linear RGB.
    pub data: Vec<[f32; 3]>,
    /// Coverage of virtual objects in [0, 1] (an alpha for compositing elsewhere).
    pub coverage: Vec<f32>,
}

/// What is behind the virtual objects.
pub enum Background<'a> {
    /// The environment map seen through the camera (bilinear), with real proxies shaded.
    Environment(&'a EnvMap),
    /// A photo (linear RGB), sampled at the image position (any resolution; bilinear).
    Photo {
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// Linear RGB pixels.
        data: &'a [[f32; 3]],
    },
}

impl Background<'_> {
    /// Background radiance for image position (x, y) in [0,1]² and camera direction d.
    pub fn at(&self, x: f32, y: f32, d: Vec3) -> [f32; 3] {
        match self {
            Background::Environment(m) => m.sample(d.as_dvec3()),
            Background::Photo {
                width,
                height,
                data,
            } => {
                let fx = (x * *width as f32 - 0.5).clamp(0.0, (*width - 1) as f32);
                let fy = (y * *height as f32 - 0.5).clamp(0.0, (*height - 1) as f32);
                let (x0, y0) = (fx as usize, fy as usize);
                let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
                let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
                let p = |i: usize, j: usize| data[j * width + i];
                let mut out = [0.0; 3];
                for (c, o) in out.iter_mut().enumerate() {
                    *o = (p(x0, y0)[c] * (1.0 - ax) + p(x1, y0)[c] * ax) * (1.0 - ay)
                        + (p(x0, y1)[c] * (1.0 - ax) + p(x1, y1)[c] * ax) * ay;
                }
                out
            }
        }
    }
}

/// Render settings.
#[derive(Clone, Copy, Debug)]
pub struct RenderSettings {
    /// k: k×k samples per pixel.
    pub aa: usize,
    /// Seed of the jitter.
    pub seed: u64,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings { aa: 2, seed: 1 }
    }
}

// The scene parts are separate arguments (not a bundle) so callers can mix lighting methods freely.
#[allow(clippy::too_many_arguments)]
/// Radiance along one camera ray (x, y in [0,1]² image coordinates) and whether it hit a virtual object.
pub fn trace_primary(
    world: &World,
    lighting: &dyn Lighting,
    ao: &AoBake,
    bg: &Background,
    x: f32,
    y: f32,
    o: Vec3,
    d: Vec3,
) -> ([f32; 3], bool) {
    trace_primary_lit(world, lighting, None, ao, bg, x, y, o, d)
}

/// Which of the lights' samples one primary ray uses: those with index ≡ `group` (mod `groups`),
/// weighted ×groups, so the k×k primary rays of a pixel share the shadow rays and their mean is
/// the sum over every sample.
#[derive(Clone, Copy, Debug)]
pub struct LightGroup {
    /// This ray's group.
    pub group: usize,
    /// Number of groups (1 = every sample on every ray).
    pub groups: usize,
}

/// The lights' direct term at a surface point: (diffuse-only sum D = Σ V·max(0, n·ω)/π·P,
/// full sum Σ V·(kd/π·cos + ks·Phong)·P), visibility tested with `keep(instance)` occluders.
#[allow(clippy::too_many_arguments)]
pub fn direct_light(
    world: &World,
    lights: &DirectLights,
    g: LightGroup,
    m: Material,
    p: Vec3,
    ng: Vec3,
    n: Vec3,
    r: Vec3,
    keep: &dyn Fn(u32) -> bool,
) -> ([f32; 3], [f32; 3]) {
    let (mut diff, mut full) = ([0.0f32; 3], [0.0f32; 3]);
    let total = lights.samples.len();
    if total == 0 {
        return (diff, full);
    }
    let groups = g.groups.clamp(1, total);
    let gi = g.group % groups;
    // Each sample belongs to one group: ×groups makes the pixel's mean over its groups the full sum.
    let scale = groups as f32;
    let o = p + ng * world.epsilon();
    let s = m.shininess as f32;
    let norm = (s + 1.0) / (2.0 * std::f32::consts::PI);
    for ls in lights.samples.iter().skip(gi).step_by(groups) {
        let w = ls.dir;
        let c = n.dot(w);
        if c <= 0.0 || w.dot(ng) <= 0.0 {
            continue;
        }
        if world.accel.occluded_by(o, w, 0.0, f32::INFINITY, keep) {
            continue;
        }
        let cr = r.dot(w);
        let spec = if cr > 0.0 { norm * cr.powf(s) } else { 0.0 };
        let cd = c / std::f32::consts::PI;
        for k in 0..3 {
            let e = ls.power[k] * scale;
            diff[k] += cd * e;
            full[k] += (m.kd[k] * cd + m.ks[k] * spec) * e;
        }
    }
    (diff, full)
}

/// [`direct_light`] for a real proxy's two occluder sets at once: (D_real, full_real, D_all), the
/// same sums as `direct_light(.., real)` and `direct_light(.., all)` bit for bit, with half the
/// shadow rays where the proxy is lit. Each sample is first traced against every occluder; only a
/// blocked one is traced again against the real ones (a ray nothing blocks is not blocked by the
/// real part either), where two passes traced every sample twice.
#[allow(clippy::too_many_arguments)]
pub fn direct_light_real(
    world: &World,
    lights: &DirectLights,
    g: LightGroup,
    m: Material,
    p: Vec3,
    ng: Vec3,
    n: Vec3,
    r: Vec3,
) -> ([f32; 3], [f32; 3], [f32; 3]) {
    let (mut d_real, mut f_real, mut d_all) = ([0.0f32; 3], [0.0f32; 3], [0.0f32; 3]);
    let total = lights.samples.len();
    if total == 0 {
        return (d_real, f_real, d_all);
    }
    let groups = g.groups.clamp(1, total);
    let gi = g.group % groups;
    let scale = groups as f32;
    let o = p + ng * world.epsilon();
    let s = m.shininess as f32;
    let norm = (s + 1.0) / (2.0 * std::f32::consts::PI);
    let real = |k: u32| world.instances[k as usize].real;
    for ls in lights.samples.iter().skip(gi).step_by(groups) {
        let w = ls.dir;
        let c = n.dot(w);
        if c <= 0.0 || w.dot(ng) <= 0.0 {
            continue;
        }
        let lit_all = !world.accel.occluded(o, w, 0.0, f32::INFINITY);
        let lit_real = lit_all || !world.accel.occluded_by(o, w, 0.0, f32::INFINITY, &real);
        if !lit_real {
            continue;
        }
        let cr = r.dot(w);
        let spec = if cr > 0.0 { norm * cr.powf(s) } else { 0.0 };
        let cd = c / std::f32::consts::PI;
        for k in 0..3 {
            let e = ls.power[k] * scale;
            d_real[k] += cd * e;
            f_real[k] += (m.kd[k] * cd + m.ks[k] * spec) * e;
            if lit_all {
                d_all[k] += cd * e;
            }
        }
    }
    (d_real, f_real, d_all)
}

/// Radiance leaving the hit `h` of a ray along `w` back towards its origin, as the map renderer
/// shades it (kd·AO·Ed + ks·Es of `lighting`) plus each light as one unshadowed point: one bounce
/// of what a mirror ray sees, cheap (two lookups and one term per light).
fn occluder_radiance(
    world: &World,
    lights: &DirectLights,
    lighting: &dyn Lighting,
    ao: &AoBake,
    h: &crate::accel::Hit,
    w: Vec3,
) -> [f32; 3] {
    let inst = h.instance as usize;
    let i = &world.instances[inst];
    let sp = world.surface(h, w);
    let rq = reflect(w, sp.ns);
    let a = if i.real {
        ao.real_ao(inst, sp.uv)
    } else {
        ao.at(world, inst, h.triangle, h.b1, h.b2, sp.uv)
    };
    let mut lo = shade(lighting, i.material, i.lobe, a, sp.ns, rq);
    let m = i.material;
    let s = m.shininess as f32;
    let norm = (s + 1.0) / (2.0 * std::f32::consts::PI);
    for l in &lights.centres {
        let c = sp.ns.dot(l.dir);
        if c <= 0.0 || l.dir.dot(sp.ng) <= 0.0 {
            continue;
        }
        let cr = rq.dot(l.dir);
        let spec = if cr > 0.0 { norm * cr.powf(s) } else { 0.0 };
        for (k, v) in lo.iter_mut().enumerate() {
            *v += (m.kd[k] * c / std::f32::consts::PI + m.ks[k] * spec) * l.power[k];
        }
    }
    lo
}

#[allow(clippy::too_many_arguments)]
/// [`trace_primary`] with extracted lights (issue 18): virtual objects get kd·AO·Ed(n) + ks·Es(ωr)
/// from `lighting` (the remainder's maps) plus the lights' shadowed direct term, and where the
/// mirror ray ωr hits an object, Es(ωr) is replaced by that object's radiance (one bounce, shaded
/// by the maps and the lights as points: [`occluder_radiance`]); a real proxy's photo is
/// multiplied per channel by (A·Ed(n) + D_all) / (A_real·Ed(n) + D_real), D the lights' diffuse
/// term with every occluder or only the real ones — the contact-shadow ratio extended to the
/// lights' shadows. `lights = None` is exactly [`trace_primary`]; lights with no samples give the
/// mirror rule alone (the ablation `envlight compare` prints).
///
/// Why the mirror ray: the paper's Es is unoccluded, which stands in for the self-reflection it
/// leaves out (an occluder in the lobe is assumed to look like the environment behind it). Once a
/// light's lobe is shadowed, that stand-in is gone for the light: on `hall` the handle's inside,
/// which mirrors the body, went black where the reference shows the body's own highlight (+0.4
/// points rel. RMSE against ours before this rule).
pub fn trace_primary_lit(
    world: &World,
    lighting: &dyn Lighting,
    lights: Option<(&DirectLights, LightGroup)>,
    ao: &AoBake,
    bg: &Background,
    x: f32,
    y: f32,
    o: Vec3,
    d: Vec3,
) -> ([f32; 3], bool) {
    let Some(hit) = world.accel.intersect(o, d, 0.0, f32::INFINITY) else {
        return (bg.at(x, y, d), false);
    };
    let inst = hit.instance as usize;
    let i = &world.instances[inst];
    let sp = world.surface(&hit, d);
    let r = reflect(d, sp.ns);
    if i.real {
        let Some((dl, g)) = lights.filter(|(l, _)| !l.is_empty()) else {
            let base = match bg {
                Background::Environment(_) => {
                    let a = ao.real_ao(inst, sp.uv);
                    shade(lighting, i.material, i.lobe, a, sp.ns, r)
                }
                Background::Photo { .. } => bg.at(x, y, d),
            };
            let k = ao.shadow(inst, sp.uv);
            return (base.map(|c| c * k), false);
        };
        let (a_all, a_real) = (
            ao.real_ao(inst, sp.uv) * ao.shadow(inst, sp.uv),
            ao.real_ao(inst, sp.uv),
        );
        let (d_real, f_real, d_all) =
            direct_light_real(world, dl, g, i.material, sp.p, sp.ng, sp.ns, r);
        let ed = lighting.irradiance(sp.ns);
        let k: [f32; 3] = [0, 1, 2].map(|c| {
            let den = a_real * ed[c] + d_real[c];
            if den <= 1e-30 {
                1.0
            } else {
                ((a_all * ed[c] + d_all[c]) / den).clamp(0.0, 1.0)
            }
        });
        let base = match bg {
            Background::Environment(_) => {
                let s = shade(lighting, i.material, i.lobe, a_real, sp.ns, r);
                [0, 1, 2].map(|c| s[c] + f_real[c])
            }
            Background::Photo { .. } => bg.at(x, y, d),
        };
        return ([0, 1, 2].map(|c| base[c] * k[c]), false);
    }
    let a = ao.at(world, inst, hit.triangle, hit.b1, hit.b2, sp.uv);
    let Some((dl, g)) = lights else {
        return (shade(lighting, i.material, i.lobe, a, sp.ns, r), true);
    };
    let m = i.material;
    let ed = lighting.irradiance(sp.ns);
    // The mirror ray: where it hits an object, the specular lobe sees that object instead of the
    // remainder map. The lights' own lobe is shadowed (V), so without this a blocked lobe would see
    // black where the reference sees the object mirroring the same lights (module docs).
    let es = if r.dot(sp.ng) > 0.0 {
        match world
            .accel
            .intersect(sp.p + sp.ng * world.epsilon(), r, 0.0, f32::INFINITY)
        {
            Some(h) => occluder_radiance(world, dl, lighting, ao, &h, r),
            None => lighting.specular(i.lobe, r),
        }
    } else {
        lighting.specular(i.lobe, r)
    };
    let (_, f) = direct_light(world, dl, g, m, sp.p, sp.ng, sp.ns, r, &|_| true);
    let lo = [0, 1, 2].map(|c| m.kd[c] * a * ed[c] + m.ks[c] * es[c] + f[c]);
    (lo, true)
}

/// The paper's Eq. 4 with the AO factor: kd·AO·Ed(n) + ks·Es_s(ωr).
pub fn shade(
    lighting: &dyn Lighting,
    m: Material,
    lobe: usize,
    ao: f32,
    n: Vec3,
    r: Vec3,
) -> [f32; 3] {
    let ed = lighting.irradiance(n);
    let es = lighting.specular(lobe, r);
    [0, 1, 2].map(|c| m.kd[c] * ao * ed[c] + m.ks[c] * es[c])
}

#[allow(clippy::too_many_arguments)]
/// Renders the camera's image. `progress(rows done, rows)`; `cancel` stops it (returns `None`).
pub fn render(
    world: &World,
    camera: &crate::world::Camera,
    lighting: &dyn Lighting,
    ao: &AoBake,
    bg: &Background,
    settings: &RenderSettings,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Option<Image> {
    render_lit(
        world, camera, lighting, None, ao, bg, settings, progress, cancel,
    )
}

#[allow(clippy::too_many_arguments)]
/// [`render`] with extracted lights (see [`trace_primary_lit`]): `lighting` is then the remainder's
/// maps. A pixel's k×k primary rays split the lights' samples between them ([`LightGroup`]).
pub fn render_lit(
    world: &World,
    camera: &crate::world::Camera,
    lighting: &dyn Lighting,
    lights: Option<&DirectLights>,
    ao: &AoBake,
    bg: &Background,
    settings: &RenderSettings,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Option<Image> {
    let (w, h) = (camera.width, camera.height);
    let k = settings.aa.max(1);
    let rows_done = AtomicUsize::new(0);
    let row = |j: usize| -> Option<Vec<([f32; 3], f32)>> {
        if cancel.load(Ordering::Relaxed) {
            return None;
        }
        let out = (0..w)
            .map(|i| {
                let mut rng = Rng::new(settings.seed, (j * w + i) as u64, 0);
                let mut acc = [0.0f32; 3];
                let mut cov = 0.0f32;
                for a in 0..k {
                    for b in 0..k {
                        let px = i as f32 + (a as f32 + rng.f32()) / k as f32;
                        let py = j as f32 + (b as f32 + rng.f32()) / k as f32;
                        let d = camera.ray(px, py);
                        let g = LightGroup {
                            group: a * k + b,
                            groups: k * k,
                        };
                        let (l, virt) = trace_primary_lit(
                            world,
                            lighting,
                            lights.map(|l| (l, g)),
                            ao,
                            bg,
                            px / w as f32,
                            py / h as f32,
                            camera.position,
                            d,
                        );
                        for c in 0..3 {
                            acc[c] += l[c];
                        }
                        cov += virt as u32 as f32;
                    }
                }
                let n = (k * k) as f32;
                (acc.map(|v| v / n), cov / n)
            })
            .collect();
        let d = rows_done.fetch_add(1, Ordering::Relaxed) + 1;
        progress(d, h);
        Some(out)
    };
    #[cfg(feature = "parallel")]
    let rows: Option<Vec<_>> = {
        use rayon::prelude::*;
        (0..h).into_par_iter().map(row).collect()
    };
    #[cfg(not(feature = "parallel"))]
    let rows: Option<Vec<_>> = (0..h).map(row).collect();
    let rows = rows?;
    let mut data = Vec::with_capacity(w * h);
    let mut coverage = Vec::with_capacity(w * h);
    for (l, c) in rows.into_iter().flatten() {
        data.push(l);
        coverage.push(c);
    }
    Some(Image {
        width: w,
        height: h,
        data,
        coverage,
    })
}
