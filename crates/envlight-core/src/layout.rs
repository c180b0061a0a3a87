//! Spherical map layouts: pixel ↔ direction, exact per-pixel solid angles, bilinear lookups.
//!
//! Conventions (DESIGN.md, binding): right-handed world, **+z up**, directions point from the centre of
//! the sphere towards the light. Solid angles are in steradians and every layout's sum to 4π.
//!
//! * **Angular** (the paper's layout, Debevec's light probe re-oriented): W×W, pixel (i, j) has centre
//!   u = 2(i+½)/W − 1, v = 1 − 2(j+½)/W; r = √(u²+v²), θ = π·r from +z, φ = atan2(v, u). The rim r = 1 is
//!   −z; the solid-angle density is π·sin(πr)/r per unit (u, v) area. A rim pixel's solid angle is the
//!   density integrated over the part of its square inside the disc (computed exactly, see
//!   [`angular_region_solid_angle`]); pixels wholly outside the disc have solid angle 0 and are invalid.
//! * **Equirect**: W = 2H; column i ↦ φ = 2π(i+½)/W, row j ↦ θ = π(j+½)/H, row 0 at +z.
//! * **Cube**: six N×N faces stored as a vertical strip (N wide, 6N tall) in the GL order
//!   +X −X +Y −Y +Z −Z, each face oriented by the GL cube-map table (s right, t down) applied to the
//!   world axes as they are. GL engines are y-up: export with a y-up frame ([`Frame::YUp`]) to hand them
//!   a cube map whose +Y face is the sky.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::sync::OnceLock;

/// Which parameterisation of the sphere a map uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// The paper's angular map (+z at the centre, −z on the rim).
    Angular,
    /// Equirectangular, 2:1, row 0 is +z.
    Equirect,
    /// Cube map, six faces in a vertical strip, GL order and orientation.
    Cube,
}

impl Layout {
    /// The name used in files (`envlight:layout` EXR attribute) and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Angular => "angular",
            Layout::Equirect => "equirect",
            Layout::Cube => "cube",
        }
    }

    /// Parses [`Layout::name`] (case-insensitive; "equirectangular", "latlong" and "cubemap" accepted).
    pub fn parse(s: &str) -> Option<Layout> {
        match s.trim().to_ascii_lowercase().as_str() {
            "angular" | "probe" => Some(Layout::Angular),
            "equirect" | "equirectangular" | "latlong" => Some(Layout::Equirect),
            "cube" | "cubemap" => Some(Layout::Cube),
            _ => None,
        }
    }
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A layout together with its pixel dimensions. `width × height` pixels, row-major, row 0 at the top.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct MapShape {
    /// The parameterisation.
    pub layout: Layout,
    /// Pixels per row.
    pub width: usize,
    /// Rows (6·face for cube maps).
    pub height: usize,
}

/// Cube faces in GL order: (major axis, s axis, t axis); direction = ma + a·s + b·t for a, b ∈ [−1, 1].
const CUBE_FACES: [([f64; 3], [f64; 3], [f64; 3]); 6] = [
    ([1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]),
    ([-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]),
    ([0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
    ([0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]),
    ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]),
    ([0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]),
];

fn face_axes(face: usize) -> (DVec3, DVec3, DVec3) {
    let (m, s, t) = CUBE_FACES[face];
    (DVec3::from(m), DVec3::from(s), DVec3::from(t))
}

/// Face and face coordinates (a, b) ∈ [−1, 1]² of a direction (GL face selection).
pub fn cube_face_coords(d: DVec3) -> (usize, f64, f64) {
    let a = d.abs();
    let face = if a.x >= a.y && a.x >= a.z {
        if d.x >= 0.0 {
            0
        } else {
            1
        }
    } else if a.y >= a.z {
        if d.y >= 0.0 {
            2
        } else {
            3
        }
    } else if d.z >= 0.0 {
        4
    } else {
        5
    };
    let (m, s, t) = face_axes(face);
    let ma = d.dot(m);
    (face, d.dot(s) / ma, d.dot(t) / ma)
}

/// Angular-map coordinates (u, v) of a unit direction.
pub fn angular_uv(d: DVec3) -> (f64, f64) {
    let rho = (d.x * d.x + d.y * d.y).sqrt();
    let theta = rho.atan2(d.z);
    let r = theta / PI;
    if rho <= 0.0 {
        return if d.z >= 0.0 { (0.0, 0.0) } else { (1.0, 0.0) };
    }
    (r * d.x / rho, r * d.y / rho)
}

/// Direction of angular-map coordinates (u, v); defined for r > 1 too (it continues past −z), which
/// keeps bilinear lookups smooth across the rim.
pub fn angular_dir(u: f64, v: f64) -> DVec3 {
    let r = (u * u + v * v).sqrt();
    if r <= 0.0 {
        return DVec3::Z;
    }
    let theta = PI * r;
    let s = theta.sin() / r;
    DVec3::new(s * u, s * v, theta.cos())
}

/// Equirect direction of (θ, φ).
pub fn spherical_dir(theta: f64, phi: f64) -> DVec3 {
    let st = theta.sin();
    DVec3::new(st * phi.cos(), st * phi.sin(), theta.cos())
}

/// Gauss–Legendre nodes and weights on [0, 1]: 8 points for short pieces (pixel edges, where the
/// analytic integrand makes 8 points exact to rounding), 24 for long ones (computed once).
fn gauss_legendre(long: bool) -> &'static [(f64, f64)] {
    static GL8: OnceLock<Vec<(f64, f64)>> = OnceLock::new();
    static GL24: OnceLock<Vec<(f64, f64)>> = OnceLock::new();
    if long {
        GL24.get_or_init(|| gauss_legendre_nodes(24))
    } else {
        GL8.get_or_init(|| gauss_legendre_nodes(8))
    }
}

/// n-point Gauss–Legendre nodes and weights on [0, 1] (Newton on the Legendre recurrence).
pub fn gauss_legendre_nodes(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let k = k as f64;
                let p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
                p0 = p1;
                p1 = p2;
            }
            dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        out.push((0.5 * (x + 1.0), 0.5 * w));
    }
    out
}

/// g(q) = (1 − cos(π√q)) / q, the angular map's solid angle as a boundary form: for any region R,
/// Ω(R) = ∮_∂R g(u²+v²)·(u dv − v du) (Green's theorem on π·sin(πr) dr dφ). Smooth at q = 0.
fn g_boundary(q: f64) -> f64 {
    if q < 1e-14 {
        return 0.5 * PI * PI;
    }
    let s = (0.5 * PI * q.sqrt()).sin();
    2.0 * s * s / q
}

/// Exact solid angle of the axis-aligned (u, v) rectangle [u0, u1] × [v0, v1] intersected with the
/// unit disc of the angular map. Straight boundary pieces are integrated with 24-point Gauss–Legendre
/// (the integrand is analytic, so this is exact to rounding for pixel-sized pieces); arcs of the unit
/// circle contribute 2·Δφ in closed form.
pub fn angular_region_solid_angle(u0: f64, u1: f64, v0: f64, v1: f64) -> f64 {
    let corners = [(u0, v0), (u1, v0), (u1, v1), (u0, v1)];
    // Pieces of the rectangle's boundary (CCW) that lie inside the disc.
    let mut pieces: Vec<((f64, f64), (f64, f64))> = Vec::with_capacity(4);
    for k in 0..4 {
        let p = corners[k];
        let q = corners[(k + 1) % 4];
        let d = (q.0 - p.0, q.1 - p.1);
        let a = d.0 * d.0 + d.1 * d.1;
        let b = 2.0 * (p.0 * d.0 + p.1 * d.1);
        let c = p.0 * p.0 + p.1 * p.1 - 1.0;
        let disc = b * b - 4.0 * a * c;
        if a <= 0.0 || disc <= 0.0 {
            continue;
        }
        let sq = disc.sqrt();
        let (t0, t1) = ((-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a));
        let (s0, s1) = (t0.max(0.0), t1.min(1.0));
        if s1 <= s0 {
            continue;
        }
        let at = |t: f64| (p.0 + t * d.0, p.1 + t * d.1);
        pieces.push((at(s0), at(s1)));
    }
    if pieces.is_empty() {
        // Either the rectangle misses the disc, or it contains the whole disc.
        return if u0 <= -1.0 && u1 >= 1.0 && v0 <= -1.0 && v1 >= 1.0 {
            4.0 * PI
        } else {
            0.0
        };
    }
    let mut total = 0.0;
    for (p, q) in &pieces {
        let d = (q.0 - p.0, q.1 - p.1);
        let gl = gauss_legendre(d.0 * d.0 + d.1 * d.1 > 0.01);
        let cross = p.0 * d.1 - p.1 * d.0;
        if cross == 0.0 {
            continue;
        }
        let s: f64 = gl
            .iter()
            .map(|&(t, w)| {
                let x = p.0 + t * d.0;
                let y = p.1 + t * d.1;
                w * g_boundary(x * x + y * y)
            })
            .sum();
        total += cross * s;
    }
    // Arcs of the unit circle close the boundary wherever one inside piece ends at a different point
    // from where the next one starts (both are then on the circle), CCW.
    let n = pieces.len();
    for k in 0..n {
        let end = pieces[k].1;
        let start = pieces[(k + 1) % n].0;
        if (end.0 - start.0).abs() + (end.1 - start.1).abs() < 1e-14 {
            continue;
        }
        let mut dphi = start.1.atan2(start.0) - end.1.atan2(end.0);
        if dphi < 0.0 {
            dphi += 2.0 * PI;
        }
        total += 2.0 * dphi;
    }
    total
}

impl MapShape {
    /// A W×W angular map.
    pub fn angular(w: usize) -> MapShape {
        MapShape {
            layout: Layout::Angular,
            width: w,
            height: w,
        }
    }
    /// A 2H×H equirect map.
    pub fn equirect(h: usize) -> MapShape {
        MapShape {
            layout: Layout::Equirect,
            width: 2 * h,
            height: h,
        }
    }
    /// A cube map with N×N faces (stored N × 6N).
    pub fn cube(n: usize) -> MapShape {
        MapShape {
            layout: Layout::Cube,
            width: n,
            height: 6 * n,
        }
    }
    /// The shape the CLI's `--size N` means: N×N angular maps and cube faces, 2N×N equirect.
    pub fn with_size(layout: Layout, n: usize) -> MapShape {
        match layout {
            Layout::Angular => MapShape::angular(n),
            Layout::Equirect => MapShape::equirect(n),
            Layout::Cube => MapShape::cube(n),
        }
    }
    /// The shape of a `width × height` image in `layout`, if the proportions fit.
    pub fn from_dims(layout: Layout, width: usize, height: usize) -> Option<MapShape> {
        let ok = width > 0
            && height > 0
            && match layout {
                Layout::Angular => width == height,
                Layout::Equirect => width == 2 * height,
                Layout::Cube => height == 6 * width,
            };
        ok.then_some(MapShape {
            layout,
            width,
            height,
        })
    }
    /// The "size" in the CLI's sense (angular width, equirect height, cube face).
    pub fn size(&self) -> usize {
        match self.layout {
            Layout::Angular | Layout::Cube => self.width,
            Layout::Equirect => self.height,
        }
    }
    /// Number of pixels, valid or not.
    pub fn pixel_count(&self) -> usize {
        self.width * self.height
    }

    /// Direction of pixel (i, j)'s centre. Angular pixels whose centre lies outside the disc get the
    /// continued direction (θ = πr > π), which is what their value means for bilinear lookups.
    pub fn pixel_dir(&self, i: usize, j: usize) -> DVec3 {
        let (fi, fj) = (i as f64 + 0.5, j as f64 + 0.5);
        match self.layout {
            Layout::Angular => {
                let w = self.width as f64;
                angular_dir(2.0 * fi / w - 1.0, 1.0 - 2.0 * fj / w)
            }
            Layout::Equirect => spherical_dir(
                PI * fj / self.height as f64,
                2.0 * PI * fi / self.width as f64,
            ),
            Layout::Cube => {
                let n = self.width;
                let face = j / n;
                let jj = (j % n) as f64 + 0.5;
                let (m, s, t) = face_axes(face);
                let nf = n as f64;
                (m + s * (2.0 * fi / nf - 1.0) + t * (2.0 * jj / nf - 1.0)).normalize()
            }
        }
    }

    /// Exact solid angle of pixel (i, j) in steradians.
    pub fn solid_angle(&self, i: usize, j: usize) -> f64 {
        match self.layout {
            Layout::Angular => {
                let (u0, u1, v0, v1) = self.angular_square(i, j);
                angular_region_solid_angle(u0, u1, v0, v1)
            }
            Layout::Equirect => {
                let h = self.height as f64;
                let t0 = PI * j as f64 / h;
                let t1 = PI * (j + 1) as f64 / h;
                2.0 * PI / self.width as f64 * (t0.cos() - t1.cos())
            }
            Layout::Cube => {
                let n = self.width as f64;
                let jj = (j % self.width) as f64;
                let a0 = 2.0 * i as f64 / n - 1.0;
                let a1 = 2.0 * (i + 1) as f64 / n - 1.0;
                let b0 = 2.0 * jj / n - 1.0;
                let b1 = 2.0 * (jj + 1.0) / n - 1.0;
                let f = |a: f64, b: f64| (a * b).atan2((a * a + b * b + 1.0).sqrt());
                f(a1, b1) - f(a0, b1) - f(a1, b0) + f(a0, b0)
            }
        }
    }

    /// All pixels' solid angles, row-major.
    pub fn solid_angles(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.pixel_count());
        for j in 0..self.height {
            for i in 0..self.width {
                out.push(self.solid_angle(i, j));
            }
        }
        out
    }

    /// The (u, v) square [u0, u1] × [v0, v1] of angular pixel (i, j).
    fn angular_square(&self, i: usize, j: usize) -> (f64, f64, f64, f64) {
        let w = self.width as f64;
        let (u0, u1) = (2.0 * i as f64 / w - 1.0, 2.0 * (i + 1) as f64 / w - 1.0);
        let (v0, v1) = (1.0 - 2.0 * (j + 1) as f64 / w, 1.0 - 2.0 * j as f64 / w);
        (u0, u1, v0, v1)
    }

    /// Whether pixel (i, j) carries data (nonzero solid angle); cheap, no integration.
    pub fn is_valid(&self, i: usize, j: usize) -> bool {
        if self.layout != Layout::Angular {
            return true;
        }
        // The square meets the open disc iff its closest point to the origin is inside.
        let (u0, u1, v0, v1) = self.angular_square(i, j);
        let cu = 0.0f64.clamp(u0, u1);
        let cv = 0.0f64.clamp(v0, v1);
        cu * cu + cv * cv < 1.0
    }

    /// Calls `f(direction, weight)` for a k×k grid of sub-points over pixel (i, j)'s footprint, with
    /// weights proportional to the solid-angle density (they sum to ≈ the pixel's solid angle). Points
    /// outside the angular disc are skipped. Used for supersampled resampling and quadrature.
    pub fn footprint_samples(&self, i: usize, j: usize, k: usize, mut f: impl FnMut(DVec3, f64)) {
        let kf = k as f64;
        for sj in 0..k {
            for si in 0..k {
                let fi = i as f64 + (si as f64 + 0.5) / kf;
                let fj = j as f64 + (sj as f64 + 0.5) / kf;
                match self.layout {
                    Layout::Angular => {
                        let w = self.width as f64;
                        let (u, v) = (2.0 * fi / w - 1.0, 1.0 - 2.0 * fj / w);
                        let r = (u * u + v * v).sqrt();
                        if r >= 1.0 {
                            continue;
                        }
                        let dens = if r < 1e-12 {
                            PI * PI
                        } else {
                            PI * (PI * r).sin() / r
                        };
                        let area = (2.0 / (w * kf)).powi(2);
                        f(angular_dir(u, v), dens * area);
                    }
                    Layout::Equirect => {
                        let h = self.height as f64;
                        let theta = PI * fj / h;
                        let phi = 2.0 * PI * fi / self.width as f64;
                        let area = (PI / (h * kf)) * (2.0 * PI / (self.width as f64 * kf));
                        f(spherical_dir(theta, phi), theta.sin() * area);
                    }
                    Layout::Cube => {
                        let n = self.width;
                        let nf = n as f64;
                        let face = j / n;
                        let jj = fj - (face * n) as f64;
                        let (m, s, t) = face_axes(face);
                        let (a, b) = (2.0 * fi / nf - 1.0, 2.0 * jj / nf - 1.0);
                        let p = m + s * a + t * b;
                        let area = (2.0 / (nf * kf)).powi(2);
                        let l2 = p.length_squared();
                        f(p / l2.sqrt(), area / (l2 * l2.sqrt()));
                    }
                }
            }
        }
    }

    /// The quadrature node of pixel (i, j): its centre direction, except for angular rim pixels, where
    /// it is the solid-angle centroid of the part inside the disc (their centre may lie outside).
    pub fn sample_dir(&self, i: usize, j: usize) -> DVec3 {
        if self.layout == Layout::Angular {
            let (u0, u1, v0, v1) = self.angular_square(i, j);
            let far = u0.abs().max(u1.abs()).powi(2) + v0.abs().max(v1.abs()).powi(2);
            if far > 1.0 {
                let mut acc = DVec3::ZERO;
                self.footprint_samples(i, j, 16, |d, w| acc += d * w);
                if acc.length_squared() > 0.0 {
                    return acc.normalize();
                }
            }
        }
        self.pixel_dir(i, j)
    }

    /// Continuous pixel coordinates (x, y) of a direction, in units where pixel (i, j)'s centre is
    /// (i + ½, j + ½). For cube maps y includes the face offset.
    pub fn dir_to_pixel(&self, d: DVec3) -> (f64, f64) {
        match self.layout {
            Layout::Angular => {
                let (u, v) = angular_uv(d);
                let w = self.width as f64;
                ((u + 1.0) * 0.5 * w, (1.0 - v) * 0.5 * w)
            }
            Layout::Equirect => {
                let theta = (d.x * d.x + d.y * d.y).sqrt().atan2(d.z);
                let mut phi = d.y.atan2(d.x);
                if phi < 0.0 {
                    phi += 2.0 * PI;
                }
                (
                    phi / (2.0 * PI) * self.width as f64,
                    theta / PI * self.height as f64,
                )
            }
            Layout::Cube => {
                let (face, a, b) = cube_face_coords(d);
                let n = self.width as f64;
                (
                    (a + 1.0) * 0.5 * n,
                    (b + 1.0) * 0.5 * n + (face * self.width) as f64,
                )
            }
        }
    }

    /// Nearest pixel (i, j) for a direction.
    pub fn nearest_pixel(&self, d: DVec3) -> (usize, usize) {
        let (x, y) = self.dir_to_pixel(d);
        let i = (x.floor().max(0.0) as usize).min(self.width - 1);
        let j = (y.floor().max(0.0) as usize).min(self.height - 1);
        if self.layout == Layout::Cube {
            // Keep the row inside the direction's own face.
            let (face, _, _) = cube_face_coords(d);
            let n = self.width;
            return (i, j.clamp(face * n, face * n + n - 1));
        }
        (i, j)
    }

    /// Bilinear taps (pixel index, weight) for a direction; weights sum to 1. Seam-free: equirect wraps
    /// in φ and continues across the poles, cube taps past a face edge are re-projected onto the
    /// neighbouring face, and angular taps outside the image or the disc are replaced by the valid
    /// pixel that holds their centre's continued direction.
    pub fn bilinear_taps(&self, d: DVec3) -> [(usize, f32); 4] {
        let (x, y) = self.dir_to_pixel(d);
        let (x, y) = (x - 0.5, y - 0.5);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let ws = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ];
        let offs = [(0, 0), (1, 0), (0, 1), (1, 1)];
        let mut taps = [(0usize, 0.0f32); 4];
        match self.layout {
            Layout::Equirect => {
                let (w, h) = (self.width as i64, self.height as i64);
                for k in 0..4 {
                    let (mut i, mut j) = (x0 + offs[k].0, y0 + offs[k].1);
                    if j < 0 {
                        j = -1 - j;
                        i += w / 2;
                    } else if j >= h {
                        j = 2 * h - 1 - j;
                        i += w / 2;
                    }
                    let i = i.rem_euclid(w);
                    taps[k] = ((j * w + i) as usize, ws[k] as f32);
                }
            }
            Layout::Cube => {
                // Work in the lookup direction's own face; y0 already includes its row offset.
                let n = self.width as i64;
                let (face, _, _) = cube_face_coords(d);
                let (m, s, t) = face_axes(face);
                for k in 0..4 {
                    let i = x0 + offs[k].0;
                    let jl = y0 + offs[k].1 - face as i64 * n;
                    let idx = if (0..n).contains(&i) && (0..n).contains(&jl) {
                        ((face as i64 * n + jl) * n + i) as usize
                    } else {
                        let nf = n as f64;
                        let a = 2.0 * (i as f64 + 0.5) / nf - 1.0;
                        let b = 2.0 * (jl as f64 + 0.5) / nf - 1.0;
                        let (pi, pj) = self.nearest_pixel((m + s * a + t * b).normalize());
                        pj * self.width + pi
                    };
                    taps[k] = (idx, ws[k] as f32);
                }
            }
            Layout::Angular => {
                // Taps outside the image or the disc stand for the continued direction of their
                // centre (θ = πr > π wraps past −z), which some valid pixel inside the disc holds.
                let w = self.width as i64;
                let wf = self.width as f64;
                for k in 0..4 {
                    let (i, j) = (x0 + offs[k].0, y0 + offs[k].1);
                    let inside = (0..w).contains(&i)
                        && (0..w).contains(&j)
                        && self.is_valid(i as usize, j as usize);
                    let idx = if inside {
                        (j * w + i) as usize
                    } else {
                        let u = 2.0 * (i as f64 + 0.5) / wf - 1.0;
                        let v = 1.0 - 2.0 * (j as f64 + 0.5) / wf;
                        let (pi, pj) = self.nearest_pixel(angular_dir(u, v));
                        pj * self.width + pi
                    };
                    taps[k] = (idx, ws[k] as f32);
                }
            }
        }
        taps
    }
}

/// Orientation convention of a map file relative to envlight's world (+z up).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// The file's up axis is +y (three.js, GL, Unity, glTF) instead of +z.
    pub y_up: bool,
    /// Rotation of the file's azimuth origin about the up axis, in degrees (counter-clockwise seen
    /// from above), for tools whose φ = 0 points elsewhere.
    pub yaw_deg: f64,
}

impl Default for Frame {
    fn default() -> Self {
        Frame::Z_UP
    }
}

impl Frame {
    /// envlight's own convention.
    pub const Z_UP: Frame = Frame {
        y_up: false,
        yaw_deg: 0.0,
    };
    /// A right-handed y-up convention (x right, y up, z towards the viewer).
    pub const Y_UP: Frame = Frame {
        y_up: true,
        yaw_deg: 0.0,
    };

    /// Rotation taking file-frame directions to world directions.
    pub fn to_world(&self) -> DMat3 {
        let yaw = DMat3::from_rotation_z(self.yaw_deg.to_radians());
        // y-up file: its +y is our +z, its +z is our −y (rotation by +90° about x).
        let up = if self.y_up {
            DMat3::from_rotation_x(PI / 2.0)
        } else {
            DMat3::IDENTITY
        };
        yaw * up
    }
}
