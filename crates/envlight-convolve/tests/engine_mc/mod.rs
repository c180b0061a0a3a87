//! The engines' GGX prefilter, written here as the independent method the exact one is compared
//! with: glTF-IBL-Sampler / Filament cmgen / UE4 style importance sampling — Hammersley points, half
//! vectors from D(h)(n·h), l = reflect(−r, h) at N = V = R, estimate Σ L(l)(n·l) / Σ (n·l), and
//! optionally mip-filtered lookups (Křivánek & Colbert 2008: lod = ½ log₂(Ω_s/Ω_p) + 1, the +1 being
//! cmgen's K = 4) in a box-filtered cube mip pyramid with trilinear filtering inside each face.
//! Also Karis' DFG LUT generator. Shared by the tests and the `ggx_mc_error` example.

#![allow(dead_code, clippy::needless_range_loop)]

use envlight_core::layout::cube_face_coords;
use envlight_core::{EnvMap, Frame, MapShape};
use glam::DVec3;
use std::f64::consts::PI;

/// SplitMix64 (Steele et al. 2014): a small, well-mixed generator for repeatable tests.
pub struct SplitMix(pub u64);

impl SplitMix {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Hammersley point i of n.
pub fn hammersley(i: u32, n: u32) -> (f64, f64) {
    (i as f64 / n as f64, i.reverse_bits() as f64 / 4294967296.0)
}

fn basis(n: DVec3) -> (DVec3, DVec3) {
    let t = if n.z.abs() < 0.999 {
        DVec3::Z
    } else {
        DVec3::X
    };
    let x = t.cross(n).normalize();
    (x, n.cross(x))
}

/// Half vector around `n` with pdf D_α(h)(n·h) for uniforms (u1, u2).
pub fn sample_ggx_half(n: DVec3, a: f64, u1: f64, u2: f64) -> DVec3 {
    let cos2 = (1.0 - u1) / (1.0 + (a * a - 1.0) * u1);
    let cos_t = cos2.sqrt();
    let sin_t = (1.0 - cos2).max(0.0).sqrt();
    let phi = 2.0 * PI * u2;
    let (x, y) = basis(n);
    (x * (sin_t * phi.cos()) + y * (sin_t * phi.sin()) + n * cos_t).normalize()
}

/// Reflection direction l = reflect(−r, h) with h sampled around r (pdf(l) = D/4 at N = V = R).
pub fn sample_ggx_reflection(r: DVec3, a: f64, u1: f64, u2: f64) -> DVec3 {
    let h = sample_ggx_half(r, a, u1, u2);
    2.0 * r.dot(h) * h - r
}

/// A cube map (GL faces, world frame) with a box-filtered mip pyramid.
pub struct MipCube {
    pub levels: Vec<EnvMap>,
}

impl MipCube {
    /// `map` resampled to a cube with `face`² texels per face (a power of two), then 2×2 box mips.
    pub fn new(map: &EnvMap, face: usize) -> MipCube {
        let base = map.resample(MapShape::cube(face), None, Frame::Z_UP, Frame::Z_UP);
        MipCube::from_cube(base)
    }

    pub fn from_cube(base: EnvMap) -> MipCube {
        let mut levels = vec![base];
        while levels.last().unwrap().shape().width > 1 {
            let prev = levels.last().unwrap();
            let n = prev.shape().width;
            let m = n / 2;
            let shape = MapShape::cube(m);
            let mut next = EnvMap::constant(shape, [0.0; 3]);
            for f in 0..6 {
                for y in 0..m {
                    for x in 0..m {
                        let mut acc = [0.0f32; 3];
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            let p = prev.data()[(f * n + 2 * y + dy) * n + 2 * x + dx];
                            for c in 0..3 {
                                acc[c] += 0.25 * p[c];
                            }
                        }
                        next.data_mut()[(f * m + y) * m + x] = acc;
                    }
                }
            }
            levels.push(next);
        }
        MipCube { levels }
    }

    fn bilinear(&self, level: usize, d: DVec3) -> [f64; 3] {
        let m = &self.levels[level];
        let n = m.shape().width;
        let (face, a, b) = cube_face_coords(d);
        let x = ((a + 1.0) * 0.5 * n as f64 - 0.5).clamp(0.0, n as f64 - 1.0);
        let y = ((b + 1.0) * 0.5 * n as f64 - 0.5).clamp(0.0, n as f64 - 1.0);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(n - 1), (y0 + 1).min(n - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let px = |xx: usize, yy: usize| m.data()[(face * n + yy) * n + xx];
        let mut out = [0.0; 3];
        for c in 0..3 {
            let top = px(x0, y0)[c] as f64 * (1.0 - fx) + px(x1, y0)[c] as f64 * fx;
            let bot = px(x0, y1)[c] as f64 * (1.0 - fx) + px(x1, y1)[c] as f64 * fx;
            out[c] = top * (1.0 - fy) + bot * fy;
        }
        out
    }

    /// Trilinear lookup at fractional `lod`.
    pub fn sample(&self, d: DVec3, lod: f64) -> [f64; 3] {
        let lod = lod.clamp(0.0, (self.levels.len() - 1) as f64);
        let l0 = lod.floor() as usize;
        let l1 = (l0 + 1).min(self.levels.len() - 1);
        let t = lod - l0 as f64;
        let (a, b) = (self.bilinear(l0, d), self.bilinear(l1, d));
        [0, 1, 2].map(|c| a[c] * (1.0 - t) + b[c] * t)
    }
}

/// The engines' prefilter of `cube` into `out` (texel directions through `frame`), `samples`
/// Hammersley samples per texel; `filtered` selects mip-filtered lookups (else level 0 only).
pub fn prefilter(
    cube: &MipCube,
    out: MapShape,
    frame: Frame,
    roughness: f64,
    samples: u32,
    filtered: bool,
) -> EnvMap {
    let a = roughness * roughness;
    let to_world = frame.to_world();
    let face = cube.levels[0].shape().width as f64;
    let omega_p = 4.0 * PI / (6.0 * face * face);
    let mut m = EnvMap::constant(out, [0.0; 3]);
    for j in 0..out.height {
        for i in 0..out.width {
            let r = to_world * out.pixel_dir(i, j);
            let (mut acc, mut wsum) = ([0.0f64; 3], 0.0);
            for s in 0..samples {
                let (u1, u2) = hammersley(s, samples);
                let h = sample_ggx_half(r, a, u1, u2);
                let nh = r.dot(h);
                let l = 2.0 * nh * h - r;
                let nl = r.dot(l);
                if nl <= 0.0 {
                    continue;
                }
                let lod = if filtered && a > 0.0 {
                    let t = nh * nh * (a * a - 1.0) + 1.0;
                    let pdf = a * a / (PI * t * t) / 4.0;
                    let omega_s = 1.0 / (samples as f64 * pdf);
                    0.5 * (omega_s / omega_p).log2() + 1.0
                } else {
                    0.0
                };
                let v = cube.sample(l, lod);
                for c in 0..3 {
                    acc[c] += v[c] * nl;
                }
                wsum += nl;
            }
            m.data_mut()[j * out.width + i] = acc.map(|v| (v / wsum.max(1e-300)) as f32);
        }
    }
    m
}

/// Relative error of the luminance per texel: max and mean over the map.
#[derive(Clone, Copy, Debug)]
pub struct RelError {
    pub max: f64,
    pub mean: f64,
}

pub fn rel_error(got: &EnvMap, want: &EnvMap) -> RelError {
    let (mut max, mut sum) = (0.0f64, 0.0);
    for (g, w) in got.data().iter().zip(want.data()) {
        let (lg, lw) = (
            envlight_core::envmap::luminance(*g) as f64,
            envlight_core::envmap::luminance(*w) as f64,
        );
        let e = (lg - lw).abs() / lw.max(1e-12);
        max = max.max(e);
        sum += e;
    }
    RelError {
        max,
        mean: sum / got.data().len() as f64,
    }
}

/// Karis' DFG LUT generator (2013) with the height-correlated Smith visibility: (A, B).
pub fn dfg_mc(nv: f64, roughness: f64, samples: u32) -> (f64, f64) {
    let a = (roughness * roughness).max(1e-6);
    let a2 = a * a;
    let v = DVec3::new((1.0 - nv * nv).max(0.0).sqrt(), 0.0, nv);
    let (mut sa, mut sb) = (0.0, 0.0);
    for s in 0..samples {
        let (u1, u2) = hammersley(s, samples);
        let h = sample_ggx_half(DVec3::Z, a, u1, u2);
        let vh = v.dot(h);
        let l = 2.0 * vh * h - v;
        let (nl, nh) = (l.z, h.z);
        if nl <= 0.0 || vh <= 0.0 {
            continue;
        }
        let vis = 0.5
            / (nv * (nl * nl * (1.0 - a2) + a2).sqrt() + nl * (nv * nv * (1.0 - a2) + a2).sqrt());
        let g = 4.0 * vis * nl * vh / nh;
        let fc = (1.0 - vh).powi(5);
        sa += (1.0 - fc) * g;
        sb += fc * g;
    }
    (sa / samples as f64, sb / samples as f64)
}
