//! Projection and HDR merge (paper §3.1; Robertson et al. 2003): every camera pixel is linearised
//! with the inverse response and divided by its vignetting; the pixels of one frame whose rays hit
//! one map pixel (its footprint) are averaged, x̄ = mean f⁻¹(z)/V, and each footprint is one
//! observation, accumulated per channel as
//!
//! `num = Σ W·t·x̄`, `den = Σ W·t²`, with W = n² / Σ 1/w(z) over the footprint's n pixels
//!
//! (t = exposure × gain; W is the inverse variance of the mean when Robertson's w is each pixel's),
//! so the radiance is `E = num / den` (units: f⁻¹ units per second; scene radiance when the response
//! is photometrically scaled). Saturated levels carry no weight; they only raise a lower bound (the
//! footprint's mean with its clipped pixels at their clipped value), used where a direction was
//! saturated in every frame. Frames stream through one at a time.
//!
//! GPU-friendly layout: three RGBA f32 planes the size of the map (`num.rgb` + observation count,
//! `den.rgb` + Σw, `sat.rgb` lower bound + saturated count) — each one a float render target with
//! additive (or max) blending. On the CPU each worker owns a copy (frame rows are split in bands),
//! summed at the end, so results do not depend on thread timing.

use crate::camera::Camera;
use crate::response::{weight, Response, SATURATED};
use envlight_core::{EnvMap, Layout, MapShape};
use glam::{DQuat, DVec3, Mat3, Vec3};
use std::f32::consts::PI;

#[derive(Clone)]
struct Planes {
    num: Vec<[f32; 4]>,
    den: Vec<[f32; 4]>,
    sat: Vec<[f32; 4]>,
}

impl Planes {
    fn new(n: usize) -> Planes {
        Planes {
            num: vec![[0.0; 4]; n],
            den: vec![[0.0; 4]; n],
            sat: vec![[0.0; 4]; n],
        }
    }
}

/// One frame ready to merge: 8-bit RGB (row-major, camera size), its camera → world rotation and
/// effective exposure t·g (seconds).
#[derive(Clone, Copy)]
pub struct FrameRef<'a> {
    pub rgb: &'a [u8],
    pub rotation: DQuat,
    pub exposure: f64,
}

/// Per-capture constants: the camera's ray and vignetting tables and per-level weights.
pub struct Projector {
    pub camera: Camera,
    rays: Vec<[f32; 3]>,
    vig: Vec<f32>,
    /// 1/w(z) per channel, f⁻¹(255) per channel.
    b: [[f32; 256]; 3],
    top: [f32; 3],
    response: Response,
}

impl Projector {
    pub fn new(camera: Camera, response: &Response) -> Projector {
        let (rays, vig) = camera.ray_table();
        // 1/w per level (the splat sums reciprocals: see `splat`); the floor keeps saturated
        // levels finite, their channel is left out of the frame anyway.
        let row: [f32; 256] = std::array::from_fn(|z| 1.0 / weight(z as u8).max(1e-4));
        let b = [row; 3];
        let top = [
            response.inv(0, 255),
            response.inv(1, 255),
            response.inv(2, 255),
        ];
        Projector {
            camera,
            rays,
            vig,
            b,
            top,
            response: response.clone(),
        }
    }

    /// The per-pixel camera rays (camera frame) and vignetting factors, row-major.
    pub fn tables(&self) -> (&[[f32; 3]], &[f32]) {
        (&self.rays, &self.vig)
    }

    /// The inverse response (what the merge linearises with) and f⁻¹(255) per channel.
    pub fn response(&self) -> (&Response, [f32; 3]) {
        (&self.response, self.top)
    }

    /// 1/w(z) per level, the reciprocal weights a footprint sums (the GPU merge uploads the same).
    pub fn inverse_weights(&self) -> &[f32; 256] {
        &self.b[0]
    }

    /// Camera ray (camera frame) and vignetting of pixel `p`.
    #[inline]
    pub fn ray(&self, p: usize) -> ([f32; 3], f32) {
        (self.rays[p], self.vig[p])
    }

    /// Linearised radiance estimate of one pixel, f⁻¹(z)/(t·V), and whether every channel is in the
    /// well-exposed range `lo..=hi`.
    #[inline]
    pub fn linear(&self, rgb: &[u8], p: usize, exposure: f64, lo: u8, hi: u8) -> ([f32; 3], bool) {
        let tv = (exposure as f32) * self.vig[p];
        let mut out = [0.0; 3];
        let mut ok = true;
        for c in 0..3 {
            let z = rgb[p * 3 + c];
            ok &= z >= lo && z <= hi;
            out[c] = self.response.inv(c, z) / tv;
        }
        (out, ok)
    }
}

/// Map-pixel index of a world direction, with a fast f32 path for the angular layout.
#[derive(Clone, Copy)]
pub struct Indexer {
    shape: MapShape,
}

impl Indexer {
    pub fn new(shape: MapShape) -> Indexer {
        Indexer { shape }
    }

    #[inline]
    pub fn index(&self, d: Vec3) -> usize {
        if self.shape.layout == Layout::Angular {
            let w = self.shape.width;
            let rho = (d.x * d.x + d.y * d.y).sqrt();
            let r = atan2_pos(rho, d.z) / PI;
            let s = if rho > 0.0 { r / rho } else { 0.0 };
            let (u, v) = (d.x * s, d.y * s);
            let fw = w as f32;
            let i = (((u + 1.0) * 0.5 * fw) as usize).min(w - 1);
            let j = (((1.0 - v) * 0.5 * fw) as usize).min(w - 1);
            j * w + i
        } else {
            let (i, j) = self
                .shape
                .nearest_pixel(DVec3::new(d.x as f64, d.y as f64, d.z as f64));
            j * self.shape.width + i
        }
    }
}

/// atan2(y, x) for y ≥ 0 (result in [0, π]) with a degree-9 odd minimax polynomial: |error| <
/// 1.2e-5 rad, 0.2 % of a 1024² angular pixel, far cheaper than libm (it is the splat's
/// hot spot).
#[inline]
fn atan2_pos(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y);
    let (num, den) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if den == 0.0 {
        return 0.0;
    }
    let t = num / den;
    let t2 = t * t;
    let mut a = t
        * (0.999_866
            + t2 * (-0.330_299_5 + t2 * (0.180_141 + t2 * (-0.085_133 + t2 * 0.020_835_1))));
    if ay > ax {
        a = std::f32::consts::FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    a
}

/// Coverage figures of a finished merge.
#[cfg(test)]
mod tests {
    #[test]
    fn fast_atan2_is_accurate() {
        let mut worst = 0.0f64;
        for i in 0..=2000 {
            let a = std::f64::consts::PI * i as f64 / 2000.0;
            let (y, x) = (a.sin() as f32, a.cos() as f32);
            worst = worst.max((super::atan2_pos(y, x) as f64 - (y as f64).atan2(x as f64)).abs());
        }
        assert!(worst < 2e-5, "worst {worst}");
    }
}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct MergeStats {
    pub frames: usize,
    pub valid_pixels: usize,
    pub covered_pixels: usize,
    /// Covered only by saturated observations: their value is a lower bound.
    pub saturated_only: usize,
    pub holes: usize,
    pub filled: usize,
    pub coverage: f64,
    /// Solid-angle-weighted coverage (fraction of the sphere).
    pub coverage_solid_angle: f64,
}

/// The streaming Robertson accumulator over a map.
pub struct Accumulator {
    shape: MapShape,
    parts: Vec<Planes>,
    scratch: Vec<Scratch>,
    frames: usize,
}

/// One frame's footprint sums per map pixel (Σ f⁻¹(z)/V per channel + count, Σ 1/w per channel +
/// saturated-channel bits), and the pixels it touched.
struct Scratch {
    x: Vec<[f32; 4]>,
    w: Vec<[f32; 4]>,
    touched: Vec<u32>,
}

impl Scratch {
    fn new(n: usize) -> Scratch {
        Scratch {
            x: vec![[0.0; 4]; n],
            w: vec![[0.0; 4]; n],
            touched: Vec::new(),
        }
    }
}

/// Scratch flag: the footprint holds a pixel on the frame's border.
const BORDER: u32 = 8;

/// Splat one frame: first sum its pixels per map pixel, then fold each map pixel's footprint into
/// the planes as one observation. A channel that is saturated anywhere in the footprint is left
/// out for this frame (it only raises the lower bound): mixing the unsaturated part of a
/// footprint with the saturated part dropped would bias bright, small lights low. For the same
/// reason a footprint cut by the frame's border is left out (its mean would be of a part only).
fn splat(planes: &mut Planes, scr: &mut Scratch, proj: &Projector, ix: Indexer, frame: &FrameRef) {
    let cam = proj.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    assert_eq!(
        frame.rgb.len(),
        w * h * 3,
        "frame size checked by the reader"
    );
    let rot = Mat3::from_quat(frame.rotation.as_quat());
    let t = frame.exposure as f32;
    for p in 0..w * h {
        let (pi, pj) = (p % w, p / w);
        let border = pi == 0 || pj == 0 || pi == w - 1 || pj == h - 1;
        let d = rot * Vec3::from_array(proj.rays[p]);
        let k = ix.index(d);
        let iv = 1.0 / proj.vig[p];
        let zs = &frame.rgb[p * 3..p * 3 + 3];
        let (x, ww) = (&mut scr.x[k], &mut scr.w[k]);
        if x[3] == 0.0 {
            scr.touched.push(k as u32);
        }
        let mut bits = ww[3] as u32 | if border { BORDER } else { 0 };
        for c in 0..3 {
            let z = zs[c];
            x[c] += proj.response.inv(c, z) * iv;
            ww[c] += proj.b[c][z as usize];
            if z >= SATURATED {
                bits |= 1 << c;
            }
        }
        x[3] += 1.0;
        ww[3] = bits as f32;
    }
    for &k in &scr.touched {
        let k = k as usize;
        let (x, ww) = (scr.x[k], scr.w[k]);
        let bits = ww[3] as u32;
        scr.x[k] = [0.0; 4];
        scr.w[k] = [0.0; 4];
        if bits & BORDER != 0 {
            // The frame's edge cuts this footprint: its mean would be of a part only.
            continue;
        }
        let (num, den) = (&mut planes.num[k], &mut planes.den[k]);
        let inv_n = 1.0 / x[3];
        let mut wsum = 0.0;
        for c in 0..3 {
            // The footprint mean's weight is its inverse variance, n²/Σ(1/w) (w as each pixel's
            // inverse variance), not Σw: Σw grows when a small bright light lands in the
            // footprint, so frames whose registration put a lamp's core there outweighed those
            // that did not, and lamps on a map-pixel border came out up to 6× too bright.
            let wc = x[3] * x[3] / ww[c];
            if bits & (1 << c) != 0 {
                // A lower bound of the footprint's mean (its saturated pixels count at their
                // clipped value): f⁻¹(255)/t bounds only the brightest pixel, and a lamp smaller
                // than the footprint then came out up to 16× too bright.
                let s = &mut planes.sat[k];
                s[c] = s[c].max(x[c] * inv_n / t);
                continue;
            }
            num[c] += wc * t * x[c] * inv_n;
            den[c] += wc * t * t;
            wsum += wc;
        }
        if bits != 0 {
            planes.sat[k][3] += 1.0;
        }
        num[3] += x[3];
        den[3] += wsum;
    }
    scr.touched.clear();
}

impl Accumulator {
    /// `workers` copies of the planes (use the thread count; 1 for a single thread).
    pub fn new(shape: MapShape, workers: usize) -> Accumulator {
        let n = shape.pixel_count();
        Accumulator {
            shape,
            parts: (0..workers.max(1)).map(|_| Planes::new(n)).collect(),
            scratch: Vec::new(),
            frames: 0,
        }
    }

    pub fn shape(&self) -> MapShape {
        self.shape
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    pub fn workers(&self) -> usize {
        self.parts.len()
    }

    /// Add one frame (streaming).
    pub fn add(&mut self, proj: &Projector, frame: FrameRef) {
        self.add_batch(proj, &[frame]);
    }

    /// Add several frames; worker `j` takes frames j, j + W, … of the batch (deterministic).
    pub fn add_batch(&mut self, proj: &Projector, frames: &[FrameRef]) {
        let ix = Indexer::new(self.shape);
        let n = self.shape.pixel_count();
        let workers = self.parts.len();
        if self.scratch.len() != workers {
            self.scratch = (0..workers).map(|_| Scratch::new(n)).collect();
        }
        let work = |(j, (planes, scratch)): (usize, (&mut Planes, &mut Scratch))| {
            for f in frames.iter().skip(j).step_by(workers) {
                splat(planes, scratch, proj, ix, f);
            }
        };
        #[cfg(feature = "parallel")]
        {
            use rayon::prelude::*;
            self.parts
                .par_iter_mut()
                .zip(self.scratch.par_iter_mut())
                .enumerate()
                .for_each(work);
        }
        #[cfg(not(feature = "parallel"))]
        self.parts
            .iter_mut()
            .zip(self.scratch.iter_mut())
            .enumerate()
            .for_each(work);
        self.frames += frames.len();
    }

    /// An accumulator holding planes computed elsewhere (the GPU merge): per map pixel
    /// `num` = (Σ w·t·x̄ per channel, observations), `den` = (Σ w·t² per channel, Σ w),
    /// `sat` = (saturation lower bound per channel, saturated observations). `None` if a plane's
    /// length is not the map's pixel count.
    pub fn from_planes(
        shape: MapShape,
        num: Vec<[f32; 4]>,
        den: Vec<[f32; 4]>,
        sat: Vec<[f32; 4]>,
        frames: usize,
    ) -> Option<Accumulator> {
        let n = shape.pixel_count();
        if num.len() != n || den.len() != n || sat.len() != n {
            return None;
        }
        Some(Accumulator {
            shape,
            parts: vec![Planes { num, den, sat }],
            scratch: Vec::new(),
            frames,
        })
    }

    /// Current merged radiance at map pixel `k`, if it has weight in every channel.
    pub fn value_at(&self, k: usize) -> Option<[f32; 3]> {
        let (mut num, mut den) = ([0.0f32; 3], [0.0f32; 3]);
        for p in &self.parts {
            for c in 0..3 {
                num[c] += p.num[k][c];
                den[c] += p.den[k][c];
            }
        }
        if den.iter().any(|&d| d <= 0.0) {
            return None;
        }
        Some([num[0] / den[0], num[1] / den[1], num[2] / den[2]])
    }

    /// Merged weight (Σ w over channels and observations) at map pixel `k`.
    pub fn confidence_at(&self, k: usize) -> f32 {
        self.parts.iter().map(|p| p.den[k][3]).sum()
    }

    /// Sum the workers' planes into plain per-pixel arrays (num, den, sat).
    fn reduce(&self) -> Planes {
        let mut out = self.parts[0].clone();
        for p in &self.parts[1..] {
            for k in 0..out.num.len() {
                for c in 0..4 {
                    out.num[k][c] += p.num[k][c];
                    out.den[k][c] += p.den[k][c];
                }
                for c in 0..3 {
                    out.sat[k][c] = out.sat[k][c].max(p.sat[k][c]);
                }
                out.sat[k][3] += p.sat[k][3];
            }
        }
        out
    }

    /// The merged map, its coverage map (R: Σw confidence, G: observations, B: 1 where the value is
    /// only a saturation lower bound, 0 in holes) and the figures. Holes stay 0 unless `fill`.
    pub fn finish(&self, fill: bool) -> (EnvMap, EnvMap, MergeStats) {
        let s = self.shape;
        let planes = self.reduce();
        let n = s.pixel_count();
        let mut data = vec![[0.0f32; 3]; n];
        let mut cov = vec![[0.0f32; 3]; n];
        let mut known = vec![false; n];
        let mut st = MergeStats {
            frames: self.frames,
            ..Default::default()
        };
        let omega = s.solid_angles();
        let (mut om_cov, mut om_all) = (0.0, 0.0);
        for j in 0..s.height {
            for i in 0..s.width {
                let k = j * s.width + i;
                if !s.is_valid(i, j) {
                    continue;
                }
                st.valid_pixels += 1;
                om_all += omega[k];
                let (num, den, sat) = (planes.num[k], planes.den[k], planes.sat[k]);
                if num[3] == 0.0 {
                    st.holes += 1;
                    continue;
                }
                st.covered_pixels += 1;
                om_cov += omega[k];
                known[k] = true;
                let mut lower_bound = false;
                for c in 0..3 {
                    if den[c] > 0.0 {
                        data[k][c] = num[c] / den[c];
                    } else {
                        data[k][c] = sat[c];
                        lower_bound = true;
                    }
                }
                if lower_bound {
                    st.saturated_only += 1;
                }
                cov[k] = [den[3], num[3], if lower_bound { 1.0 } else { 0.0 }];
            }
        }
        st.coverage = st.covered_pixels as f64 / st.valid_pixels.max(1) as f64;
        st.coverage_solid_angle = om_cov / om_all.max(1e-300);
        if fill && st.holes > 0 && st.covered_pixels > 0 {
            st.filled = fill_holes(s, &mut data, &mut known);
        }
        (
            EnvMap::from_data(s, data).expect("shape matches"),
            EnvMap::from_data(s, cov).expect("shape matches"),
            st,
        )
    }
}

/// Fill holes by repeated dilation (each pass gives a hole pixel the mean of its known 8-neighbours,
/// neighbours taken on the sphere via each layout's seam-free bilinear taps). Returns the count.
fn fill_holes(s: MapShape, data: &mut [[f32; 3]], known: &mut [bool]) -> usize {
    let mut filled = 0;
    let step = std::f64::consts::PI * 2.0 / s.width.max(s.height) as f64;
    loop {
        let mut new = Vec::new();
        for j in 0..s.height {
            for i in 0..s.width {
                let k = j * s.width + i;
                if known[k] || !s.is_valid(i, j) {
                    continue;
                }
                let d = s.pixel_dir(i, j);
                let (a, b) = d.any_orthonormal_pair();
                let (mut acc, mut n) = ([0.0f32; 3], 0.0f32);
                for (da, db) in [
                    (1.0, 0.0),
                    (-1.0, 0.0),
                    (0.0, 1.0),
                    (0.0, -1.0),
                    (1.0, 1.0),
                    (-1.0, -1.0),
                    (1.0, -1.0),
                    (-1.0, 1.0),
                ] {
                    let q = (d + (a * da + b * db) * step).normalize();
                    let (qi, qj) = s.nearest_pixel(q);
                    let kk = qj * s.width + qi;
                    if known[kk] {
                        for c in 0..3 {
                            acc[c] += data[kk][c];
                        }
                        n += 1.0;
                    }
                }
                if n > 0.0 {
                    new.push((k, [acc[0] / n, acc[1] / n, acc[2] / n]));
                }
            }
        }
        if new.is_empty() {
            break;
        }
        for (k, v) in new {
            data[k] = v;
            known[k] = true;
            filled += 1;
        }
    }
    filled
}
