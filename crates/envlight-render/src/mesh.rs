//! Triangle meshes: validation, vertex normals, subdivision, transforms and the built-in shapes
//! (plane, box, sphere, cup) used for proxies, tests and the Table 2 benchmark.
//!
//! Units are the scene's (metres by convention); +z up as everywhere in envlight.

use glam::{Affine3A, Vec2, Vec3};
use std::collections::HashMap;
use std::f32::consts::PI;

/// Largest accepted vertex and triangle counts (20 M: a 1 M-triangle scan fits 20 times over).
pub const MAX_VERTICES: usize = 20_000_000;
/// See [`MAX_VERTICES`].
pub const MAX_TRIANGLES: usize = 20_000_000;
/// Segments of the benchmark cup: 74·261 + 48·130 = 25 554 triangles (the paper's cup has 25 600).
pub const CUP_SEGMENTS: usize = 261;
/// Largest accepted coordinate magnitude (a mesh in metres reaching 10⁷ m is a unit error).
pub const MAX_COORD: f32 = 1.0e7;

/// What is wrong with a mesh.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MeshError {
    /// No triangles left.
    #[error("mesh has no triangles{0}")]
    Empty(String),
    /// An index points past the vertex array.
    #[error("triangle {triangle} uses vertex {index}, but there are only {vertices} vertices")]
    IndexOutOfRange {
        /// Triangle number.
        triangle: usize,
        /// The bad index.
        index: u64,
        /// Vertex count.
        vertices: usize,
    },
    /// A coordinate is NaN, infinite or absurdly large.
    #[error("vertex {vertex} has a non-finite or out-of-range coordinate {value} (limit ±{MAX_COORD:e})")]
    BadVertex {
        /// Vertex number.
        vertex: usize,
        /// The value.
        value: f32,
    },
    /// Too many elements to be sensible (or a header that lies).
    #[error("{what}: {count} exceeds the limit of {limit}")]
    TooLarge {
        /// What was counted.
        what: &'static str,
        /// How many.
        count: u64,
        /// The limit.
        limit: u64,
    },
    /// An attribute array does not match the vertex count.
    #[error("{what} has {count} entries for {vertices} vertices")]
    AttributeCount {
        /// Which attribute.
        what: &'static str,
        /// Entries.
        count: usize,
        /// Vertices.
        vertices: usize,
    },
}

/// What validation did to a mesh (reported by the CLI).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct MeshReport {
    /// Vertices after validation.
    pub vertices: usize,
    /// Triangles after validation.
    pub triangles: usize,
    /// Zero-area or repeated-index triangles dropped.
    pub degenerate_dropped: usize,
    /// Whether vertex normals were computed (none given, or given ones were invalid).
    pub normals_computed: bool,
    /// Given normals that were zero or non-finite and were replaced.
    pub normals_repaired: usize,
    /// Whether a lightmap UV set (second UV set) is present.
    pub has_lightmap_uv: bool,
    /// Axis-aligned bounds (min, max).
    pub bounds: ([f32; 3], [f32; 3]),
}

/// An indexed triangle mesh with per-vertex normals and an optional lightmap UV set.
#[derive(Clone, Debug)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Unit vertex normals (shading normals).
    pub normals: Vec<Vec3>,
    /// Lightmap coordinates in [0, 1]² (glTF TEXCOORD_1, or generated for built-in shapes).
    pub lightmap_uv: Option<Vec<Vec2>>,
    /// Triangles, counter-clockwise seen from the front (outside).
    pub indices: Vec<[u32; 3]>,
}

impl Mesh {
    /// Validates raw arrays into a mesh: indices in range, finite bounded coordinates, degenerate
    /// triangles dropped (counted), normals computed when absent (or repaired when invalid).
    pub fn new(
        positions: Vec<Vec3>,
        normals: Option<Vec<Vec3>>,
        lightmap_uv: Option<Vec<Vec2>>,
        indices: Vec<[u64; 3]>,
    ) -> Result<(Mesh, MeshReport), MeshError> {
        let nv = positions.len();
        if nv > MAX_VERTICES {
            return Err(MeshError::TooLarge {
                what: "vertices",
                count: nv as u64,
                limit: MAX_VERTICES as u64,
            });
        }
        if indices.len() > MAX_TRIANGLES {
            return Err(MeshError::TooLarge {
                what: "triangles",
                count: indices.len() as u64,
                limit: MAX_TRIANGLES as u64,
            });
        }
        for (i, p) in positions.iter().enumerate() {
            for v in p.to_array() {
                if !v.is_finite() || v.abs() > MAX_COORD {
                    return Err(MeshError::BadVertex {
                        vertex: i,
                        value: v,
                    });
                }
            }
        }
        if let Some(n) = &normals {
            if n.len() != nv {
                return Err(MeshError::AttributeCount {
                    what: "normals",
                    count: n.len(),
                    vertices: nv,
                });
            }
        }
        if let Some(uv) = &lightmap_uv {
            if uv.len() != nv {
                return Err(MeshError::AttributeCount {
                    what: "lightmap UVs",
                    count: uv.len(),
                    vertices: nv,
                });
            }
        }
        let (lo, hi) = bounds_of(&positions);
        // Zero area relative to the mesh's size: |e1 × e2| below (1e-7·extent)² is rounding noise.
        let extent = (hi - lo).max_element().max(f32::MIN_POSITIVE);
        let area_eps = (1e-7 * extent) * (1e-7 * extent);
        let mut tris = Vec::with_capacity(indices.len());
        let mut degenerate = 0;
        for (t, tri) in indices.iter().enumerate() {
            for &i in tri {
                if i >= nv as u64 {
                    return Err(MeshError::IndexOutOfRange {
                        triangle: t,
                        index: i,
                        vertices: nv,
                    });
                }
            }
            let [a, b, c] = tri.map(|i| i as u32);
            let (pa, pb, pc) = (
                positions[a as usize],
                positions[b as usize],
                positions[c as usize],
            );
            if a == b || b == c || a == c || (pb - pa).cross(pc - pa).length() <= area_eps {
                degenerate += 1;
                continue;
            }
            tris.push([a, b, c]);
        }
        if tris.is_empty() {
            return Err(MeshError::Empty(if degenerate > 0 {
                format!(" (all {degenerate} were degenerate)")
            } else {
                String::new()
            }));
        }
        let mut report = MeshReport {
            vertices: nv,
            triangles: tris.len(),
            degenerate_dropped: degenerate,
            has_lightmap_uv: lightmap_uv.is_some(),
            bounds: (lo.to_array(), hi.to_array()),
            ..Default::default()
        };
        let mut mesh = Mesh {
            positions,
            normals: Vec::new(),
            lightmap_uv,
            indices: tris,
        };
        match normals {
            None => {
                mesh.normals = mesh.smooth_normals();
                report.normals_computed = true;
            }
            Some(mut n) => {
                let mut computed: Option<Vec<Vec3>> = None;
                for i in 0..nv {
                    let l = n[i].length();
                    if l.is_finite() && l > 1e-12 {
                        n[i] /= l;
                    } else {
                        let c = computed.get_or_insert_with(|| mesh.smooth_normals());
                        n[i] = c[i];
                        report.normals_repaired += 1;
                    }
                }
                mesh.normals = n;
            }
        }
        Ok((mesh, report))
    }

    /// Area-weighted vertex normals, accumulated over vertices at the same position so that meshes
    /// split at UV or patch seams (the Utah teapot) shade smoothly across them.
    pub fn smooth_normals(&self) -> Vec<Vec3> {
        let mut weld: HashMap<[u32; 3], usize> = HashMap::new();
        let ids: Vec<usize> = self
            .positions
            .iter()
            .map(|p| {
                let key = p.to_array().map(|v| (v + 0.0).to_bits());
                let next = weld.len();
                *weld.entry(key).or_insert(next)
            })
            .collect();
        let mut acc = vec![Vec3::ZERO; weld.len()];
        for t in &self.indices {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            let n = (b - a).cross(c - a); // length = 2·area
            for &i in t {
                acc[ids[i as usize]] += n;
            }
        }
        ids.iter()
            .zip(&self.positions)
            .map(|(&w, _)| acc[w].try_normalize().unwrap_or(Vec3::Z))
            .collect()
    }

    /// Axis-aligned bounds.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        bounds_of(&self.positions)
    }

    /// Applies an affine transform (normals by the inverse transpose).
    pub fn transformed(&self, m: &Affine3A) -> Mesh {
        let nm = m.matrix3.inverse().transpose();
        let flip = m.matrix3.determinant() < 0.0;
        Mesh {
            positions: self
                .positions
                .iter()
                .map(|p| m.transform_point3(*p))
                .collect(),
            normals: self
                .normals
                .iter()
                .map(|n| Vec3::from(nm * glam::Vec3A::from(*n)).normalize_or(Vec3::Z))
                .collect(),
            lightmap_uv: self.lightmap_uv.clone(),
            indices: if flip {
                self.indices.iter().map(|&[a, b, c]| [a, c, b]).collect()
            } else {
                self.indices.clone()
            },
        }
    }

    /// 4-to-1 midpoint subdivision (shared edge midpoints), `levels` times; normals and lightmap UVs
    /// are interpolated. The shape stays the same; the Table 2 benchmark uses it to reach the paper's
    /// triangle counts.
    pub fn subdivided(&self, levels: u32) -> Mesh {
        let mut m = self.clone();
        for _ in 0..levels {
            let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
            let mut tris = Vec::with_capacity(m.indices.len() * 4);
            let mut pos = m.positions.clone();
            let mut nrm = m.normals.clone();
            let mut uv = m.lightmap_uv.clone();
            let mut midpoint = |a: u32, b: u32| -> u32 {
                let key = (a.min(b), a.max(b));
                *mid.entry(key).or_insert_with(|| {
                    let (a, b) = (a as usize, b as usize);
                    pos.push((pos[a] + pos[b]) * 0.5);
                    nrm.push((nrm[a] + nrm[b]).normalize_or(nrm[a]));
                    if let Some(uv) = uv.as_mut() {
                        uv.push((uv[a] + uv[b]) * 0.5);
                    }
                    (pos.len() - 1) as u32
                })
            };
            for &[a, b, c] in &m.indices {
                let (ab, bc, ca) = (midpoint(a, b), midpoint(b, c), midpoint(c, a));
                tris.extend_from_slice(&[[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
            }
            m = Mesh {
                positions: pos,
                normals: nrm,
                lightmap_uv: uv,
                indices: tris,
            };
        }
        m
    }

    /// A lightmap UV set for a mesh without one: every triangle gets its own half of a grid cell
    /// (two per cell, inset by 12 % of the cell so charts do not touch), vertices unshared. Texel
    /// density varies with triangle size; meant for real proxies (few, large triangles), which must
    /// always carry a lightmap for their shadow ratio.
    pub fn with_triangle_atlas(&self) -> Mesh {
        let t = self.indices.len();
        let cells = t.div_ceil(2).max(1);
        let side = (cells as f64).sqrt().ceil() as usize;
        let cell = 1.0 / side as f32;
        let inset = 0.12 * cell;
        let mut positions = Vec::with_capacity(3 * t);
        let mut normals = Vec::with_capacity(3 * t);
        let mut uv = Vec::with_capacity(3 * t);
        let mut indices = Vec::with_capacity(t);
        for (k, tri) in self.indices.iter().enumerate() {
            let c = k / 2;
            let (x0, y0) = ((c % side) as f32 * cell, (c / side) as f32 * cell);
            let (lo, hi) = (inset, cell - inset);
            // Lower-left and upper-right halves, each a right triangle with a gap along the diagonal.
            let corners = if k % 2 == 0 {
                [
                    Vec2::new(lo, lo),
                    Vec2::new(hi - inset, lo),
                    Vec2::new(lo, hi - inset),
                ]
            } else {
                [
                    Vec2::new(hi, hi),
                    Vec2::new(lo + inset, hi),
                    Vec2::new(hi, lo + inset),
                ]
            };
            let base = positions.len() as u32;
            for (v, corner) in tri.iter().zip(corners) {
                positions.push(self.positions[*v as usize]);
                normals.push(self.normals[*v as usize]);
                uv.push(Vec2::new(x0, y0) + corner);
            }
            indices.push([base, base + 1, base + 2]);
        }
        Mesh {
            positions,
            normals,
            lightmap_uv: Some(uv),
            indices,
        }
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.indices
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize]);
                0.5 * (b - a).cross(c - a).length() as f64
            })
            .sum()
    }

    /// A `sx`×`sy` rectangle in the z = 0 plane centred at the origin, facing +z, split into
    /// `n`×`n` quads, with a lightmap UV set covering [0, 1]².
    pub fn plane(sx: f32, sy: f32, n: usize) -> Mesh {
        let n = n.max(1);
        let mut positions = Vec::new();
        let mut uv = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                positions.push(Vec3::new((u - 0.5) * sx, (v - 0.5) * sy, 0.0));
                uv.push(Vec2::new(u, 1.0 - v));
            }
        }
        let idx = |i: usize, j: usize| (j * (n + 1) + i) as u32;
        let mut indices = Vec::new();
        for j in 0..n {
            for i in 0..n {
                indices.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
                indices.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
        let normals = vec![Vec3::Z; positions.len()];
        Mesh {
            positions,
            normals,
            lightmap_uv: Some(uv),
            indices,
        }
    }

    /// An axis-aligned box of size `s` centred at the origin with flat faces (24 vertices), facing
    /// outwards (`inward` = the inside of a room), with a 3×2 lightmap atlas (one cell per face, a
    /// gutter of 1/32 of a cell so bilinear lookups do not bleed between faces).
    pub fn cuboid(s: Vec3, inward: bool, n: usize) -> Mesh {
        let n = n.max(1);
        let h = s * 0.5;
        // (normal, u axis, v axis) per face; u × v = normal.
        let faces = [
            (Vec3::X, Vec3::Y, Vec3::Z),
            (Vec3::NEG_X, Vec3::NEG_Y, Vec3::Z),
            (Vec3::Y, Vec3::NEG_X, Vec3::Z),
            (Vec3::NEG_Y, Vec3::X, Vec3::Z),
            (Vec3::Z, Vec3::X, Vec3::Y),
            (Vec3::NEG_Z, Vec3::X, Vec3::NEG_Y),
        ];
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        let mut uv = Vec::new();
        let mut indices = Vec::new();
        let gutter = 1.0 / 32.0;
        for (f, (nrm, ua, va)) in faces.iter().enumerate() {
            let (cx, cy) = ((f % 3) as f32, (f / 3) as f32);
            let base = positions.len() as u32;
            for j in 0..=n {
                for i in 0..=n {
                    let (a, b) = (i as f32 / n as f32, j as f32 / n as f32);
                    let p = *nrm * h.dot(nrm.abs())
                        + *ua * (a - 0.5) * 2.0 * h.dot(ua.abs())
                        + *va * (b - 0.5) * 2.0 * h.dot(va.abs());
                    positions.push(p);
                    normals.push(if inward { -*nrm } else { *nrm });
                    let span = 1.0 - 2.0 * gutter;
                    uv.push(Vec2::new(
                        (cx + gutter + a * span) / 3.0,
                        (cy + gutter + (1.0 - b) * span) / 2.0,
                    ));
                }
            }
            let idx = |i: usize, j: usize| base + (j * (n + 1) + i) as u32;
            for j in 0..n {
                for i in 0..n {
                    let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
                    if inward {
                        indices.push([a, c, b]);
                        indices.push([a, d, c]);
                    } else {
                        indices.push([a, b, c]);
                        indices.push([a, c, d]);
                    }
                }
            }
        }
        Mesh {
            positions,
            normals,
            lightmap_uv: Some(uv),
            indices,
        }
    }

    /// A UV sphere of radius `r` (smooth normals), `n` segments around, `n/2` rings.
    pub fn sphere(r: f32, n: usize) -> Mesh {
        let n = n.max(4);
        let rings = n / 2;
        let mut positions = Vec::new();
        for j in 0..=rings {
            let th = PI * j as f32 / rings as f32;
            for i in 0..=n {
                let ph = 2.0 * PI * i as f32 / n as f32;
                positions.push(r * Vec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()));
            }
        }
        let normals = positions.iter().map(|p| p.normalize()).collect();
        let idx = |i: usize, j: usize| (j * (n + 1) + i) as u32;
        let mut indices = Vec::new();
        for j in 0..rings {
            for i in 0..n {
                let (a, b, c, d) = (idx(i, j), idx(i, j + 1), idx(i + 1, j + 1), idx(i + 1, j));
                if j != 0 {
                    indices.push([a, b, d]);
                }
                if j + 1 != rings {
                    indices.push([d, b, c]);
                }
            }
        }
        Mesh {
            positions,
            normals,
            lightmap_uv: None,
            indices,
        }
    }

    /// A cup (Table 2's "reflective cup"): a thick-walled surface of revolution, height 1, radius
    /// 0.4, with a torus-segment handle; 74·n + 48·⌊n/2⌋ triangles ([`CUP_SEGMENTS`] gives the paper's ~25.6 k).
    pub fn cup(n: usize) -> Mesh {
        let n = n.max(8);
        // Profile (r, z) from the outer bottom centre, up the outside, over the lip, down the inside.
        let profile: Vec<(f32, f32)> = {
            let mut p = vec![(0.0, 0.0), (0.30, 0.0), (0.34, 0.02)];
            let k = 16;
            for i in 1..=k {
                let t = i as f32 / k as f32;
                p.push((0.34 + 0.06 * t.powf(0.8), 0.02 + 0.96 * t));
            }
            p.push((0.405, 1.0));
            p.push((0.37, 1.0));
            for i in 0..=k {
                let t = 1.0 - i as f32 / k as f32;
                p.push((0.31 + 0.06 * t.powf(0.8), 0.08 + 0.90 * t));
            }
            p.push((0.0, 0.08));
            p
        };
        let mut m = lathe(&profile, n);
        // Handle: a torus segment in the xz plane at x > 0.
        let (big, small) = (0.22f32, 0.035f32);
        let centre = Vec3::new(0.40, 0.0, 0.52);
        let (segs, ring) = (n / 2, 24usize);
        let base = m.positions.len() as u32;
        for i in 0..=segs {
            let a = -0.5 * PI + PI * i as f32 / segs as f32 * 1.0;
            let c = centre + big * Vec3::new(a.cos(), 0.0, a.sin());
            let radial = Vec3::new(a.cos(), 0.0, a.sin());
            for j in 0..=ring {
                let b = 2.0 * PI * j as f32 / ring as f32;
                let d = radial * b.cos() + Vec3::Y * b.sin();
                m.positions.push(c + small * d);
                m.normals.push(d);
            }
        }
        for i in 0..segs {
            for j in 0..ring {
                let idx = |i: usize, j: usize| base + (i * (ring + 1) + j) as u32;
                let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
                m.indices.push([a, b, c]);
                m.indices.push([a, c, d]);
            }
        }
        m
    }
}

/// Surface of revolution of a (r, z) polyline about +z with smooth normals.
fn lathe(profile: &[(f32, f32)], n: usize) -> Mesh {
    let mut positions = Vec::new();
    for &(r, z) in profile {
        for i in 0..=n {
            let a = 2.0 * PI * i as f32 / n as f32;
            positions.push(Vec3::new(r * a.cos(), r * a.sin(), z));
        }
    }
    let idx = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut indices = Vec::new();
    for j in 0..profile.len() - 1 {
        for i in 0..n {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            let (r0, r1) = (profile[j].0, profile[j + 1].0);
            if r0 > 0.0 {
                indices.push([a, b, c]);
            }
            if r1 > 0.0 {
                indices.push([a, c, d]);
            }
        }
    }
    let mut m = Mesh {
        positions,
        normals: Vec::new(),
        lightmap_uv: None,
        indices,
    };
    m.normals = m.smooth_normals();
    m
}

fn bounds_of(p: &[Vec3]) -> (Vec3, Vec3) {
    p.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), v| (lo.min(*v), hi.max(*v)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_catches_bad_input() {
        let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y];
        assert!(matches!(
            Mesh::new(p.clone(), None, None, vec![[0, 1, 3]]),
            Err(MeshError::IndexOutOfRange { index: 3, .. })
        ));
        let mut bad = p.clone();
        bad[1].x = f32::NAN;
        assert!(matches!(
            Mesh::new(bad, None, None, vec![[0, 1, 2]]),
            Err(MeshError::BadVertex { vertex: 1, .. })
        ));
        assert!(matches!(
            Mesh::new(p.clone(), None, None, vec![[0, 1, 1]]),
            Err(MeshError::Empty(_))
        ));
        let (m, r) = Mesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::X * 2.0],
            None,
            None,
            vec![[0, 1, 2], [0, 1, 3]],
        )
        .unwrap();
        assert_eq!((r.triangles, r.degenerate_dropped), (1, 1));
        assert!(r.normals_computed);
        assert!((m.normals[0] - Vec3::Z).length() < 1e-6);
    }

    #[test]
    fn builtin_shapes_are_closed_and_sized() {
        let c = Mesh::cuboid(Vec3::new(2.0, 4.0, 6.0), false, 2);
        assert!((c.area() - 2.0 * (8.0 + 12.0 + 24.0)).abs() < 1e-4);
        // Outward faces: normals agree with the winding.
        for t in &c.indices {
            let [a, b, cc] = t.map(|i| c.positions[i as usize]);
            let ng = (b - a).cross(cc - a).normalize();
            assert!(ng.dot(c.normals[t[0] as usize]) > 0.99);
        }
        let s = Mesh::sphere(1.0, 64);
        // Inscribed polyhedron: area deficit O(1/n²), 0.3 % at 64 segments.
        assert!(
            (s.area() / (4.0 * std::f64::consts::PI) - 1.0).abs() < 0.005,
            "{}",
            s.area()
        );
        // 74 triangles per segment of the body, 48 per two segments of the handle.
        let n = Mesh::cup(CUP_SEGMENTS).indices.len();
        assert_eq!(n, 74 * CUP_SEGMENTS + 48 * (CUP_SEGMENTS / 2));
        assert!((n as f64 / 25_600.0 - 1.0).abs() < 0.01, "{n}");
        let a = Mesh::sphere(1.0, 8).with_triangle_atlas();
        let uv = a.lightmap_uv.as_ref().unwrap();
        assert!(uv
            .iter()
            .all(|p| p.x > 0.0 && p.x < 1.0 && p.y > 0.0 && p.y < 1.0));
        assert!((a.area() - Mesh::sphere(1.0, 8).area()).abs() < 1e-9);
        let t = Mesh::plane(1.0, 1.0, 1).subdivided(2);
        assert_eq!(t.indices.len(), 32);
        assert!((t.area() - 1.0).abs() < 1e-6);
    }
}
