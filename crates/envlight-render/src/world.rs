//! What the renderers see: world-space instances with their materials, a pinhole camera, and the
//! shared BVH. Built from a scene file ([`crate::scene`]) or directly (tests, benchmarks).

use crate::accel::{Accel, Hit};
use crate::mesh::Mesh;
use glam::{Mat3, Vec2, Vec3};

/// The paper's modified Phong material (Eq. 2): Lo = kd·AO·Ed(n) + ks·Es_s(ωr). kd + ks ≤ 1 per
/// channel conserves energy.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Diffuse albedo (linear RGB).
    pub kd: [f32; 3],
    /// Specular coefficient (linear RGB).
    pub ks: [f32; 3],
    /// Phong shininess s ≥ 0.
    pub shininess: f64,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            kd: [0.6; 3],
            ks: [0.2; 3],
            shininess: 60.0,
        }
    }
}

/// One object in world space.
#[derive(Clone, Debug)]
pub struct Instance {
    /// Name (from the scene file), used for output files.
    pub name: String,
    /// World-space mesh.
    pub mesh: Mesh,
    /// Material.
    pub material: Material,
    /// Proxy geometry of the real scene: not drawn, but occludes and catches shadows.
    pub real: bool,
    /// Index of the material's shininess in [`World::shininess`].
    pub lobe: usize,
}

/// A pinhole camera: intrinsics in pixels, pose camera → world. Camera axes: x right, y down,
/// z forward (the OpenCV convention, which is what phone intrinsics are given in).
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Focal lengths and principal point, pixels.
    pub fx: f32,
    /// See `fx`.
    pub fy: f32,
    /// See `fx`.
    pub cx: f32,
    /// See `fx`.
    pub cy: f32,
    /// Columns: camera x (right), y (down), z (forward) in world coordinates.
    pub rotation: Mat3,
    /// Centre of projection.
    pub position: Vec3,
}

impl Camera {
    /// A camera at `position` looking at `target` with `up` roughly up, vertical field of view in
    /// degrees, principal point at the centre.
    pub fn look_at(
        width: usize,
        height: usize,
        vfov_deg: f32,
        position: Vec3,
        target: Vec3,
        up: Vec3,
    ) -> Camera {
        let f = (target - position).normalize_or(Vec3::Y);
        let right = f
            .cross(up)
            .try_normalize()
            .unwrap_or_else(|| f.any_orthonormal_vector());
        let down = f.cross(right);
        let fy = 0.5 * height as f32 / (0.5 * vfov_deg.to_radians()).tan();
        Camera {
            width,
            height,
            fx: fy,
            fy,
            cx: 0.5 * width as f32,
            cy: 0.5 * height as f32,
            rotation: Mat3::from_cols(right, down, f),
            position,
        }
    }

    /// Unit world direction through image point (x, y) (pixel (i, j) spans [i, i+1) × [j, j+1)).
    pub fn ray(&self, x: f32, y: f32) -> Vec3 {
        let d = Vec3::new((x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0);
        (self.rotation * d).normalize()
    }

    /// The camera at a requested width and/or height, the other side following its aspect (the
    /// CLI's `--width`/`--height`, the Python `render(width=, height=)`); each side 1…16384.
    pub fn sized(&self, width: Option<usize>, height: Option<usize>) -> Result<Camera, String> {
        let (w, h) = match (width, height) {
            (None, None) => return Ok(*self),
            (Some(w), None) => (
                w,
                ((w * self.height) as f64 / self.width as f64)
                    .round()
                    .max(1.0) as usize,
            ),
            (None, Some(h)) => (
                ((h * self.width) as f64 / self.height as f64)
                    .round()
                    .max(1.0) as usize,
                h,
            ),
            (Some(w), Some(h)) => (w, h),
        };
        if !(1..=16384).contains(&w) || !(1..=16384).contains(&h) {
            return Err(format!("image size {w}×{h} must be 1…16384 per side"));
        }
        Ok(self.resized(w, h))
    }

    /// The same camera at another resolution (intrinsics scaled).
    pub fn resized(&self, width: usize, height: usize) -> Camera {
        let (sx, sy) = (
            width as f32 / self.width as f32,
            height as f32 / self.height as f32,
        );
        Camera {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            ..*self
        }
    }
}

/// Local geometry at a hit.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    /// Position.
    pub p: Vec3,
    /// Geometric normal, facing the incoming ray.
    pub ng: Vec3,
    /// Interpolated shading normal, on the same side as `ng`.
    pub ns: Vec3,
    /// Lightmap UV, if the mesh has one.
    pub uv: Option<Vec2>,
}

/// The scene as the renderers use it.
pub struct World {
    /// Objects.
    pub instances: Vec<Instance>,
    /// Distinct shininess values in use, in the order the reflection maps must be given.
    pub shininess: Vec<f64>,
    /// The BVH over every instance.
    pub accel: Accel,
}

impl World {
    /// Builds the BVH and the shininess list (materials' `lobe` indices are filled in).
    pub fn new(mut instances: Vec<Instance>) -> World {
        let mut shininess: Vec<f64> = Vec::new();
        for inst in &mut instances {
            let s = inst.material.shininess;
            inst.lobe = match shininess.iter().position(|&x| x == s) {
                Some(k) => k,
                None => {
                    shininess.push(s);
                    shininess.len() - 1
                }
            };
        }
        let accel = Accel::build(
            instances
                .iter()
                .enumerate()
                .map(|(k, i)| (k as u32, &i.mesh.positions[..], &i.mesh.indices[..])),
        );
        World {
            instances,
            shininess,
            accel,
        }
    }

    /// Offset for secondary rays from a surface (self-intersection guard), in scene units.
    pub fn epsilon(&self) -> f32 {
        1e-4 * self.accel.extent
    }

    /// Geometry at a hit of a ray with direction `d`.
    pub fn surface(&self, hit: &Hit, d: Vec3) -> SurfacePoint {
        let m = &self.instances[hit.instance as usize].mesh;
        let [a, b, c] = m.indices[hit.triangle as usize];
        let (pa, pb, pc) = (
            m.positions[a as usize],
            m.positions[b as usize],
            m.positions[c as usize],
        );
        let w0 = 1.0 - hit.b1 - hit.b2;
        let p = pa * w0 + pb * hit.b1 + pc * hit.b2;
        let mut ng = (pb - pa).cross(pc - pa).normalize_or(Vec3::Z);
        let mut ns = (m.normals[a as usize] * w0
            + m.normals[b as usize] * hit.b1
            + m.normals[c as usize] * hit.b2)
            .normalize_or(ng);
        if ng.dot(d) > 0.0 {
            ng = -ng;
        }
        if ns.dot(ng) < 0.0 {
            ns = -ns;
        }
        let uv = m
            .lightmap_uv
            .as_ref()
            .map(|uv| uv[a as usize] * w0 + uv[b as usize] * hit.b1 + uv[c as usize] * hit.b2);
        SurfacePoint { p, ng, ns, uv }
    }
}

/// Mirror of the view direction `d` (camera → surface) about `n`: ωr = d − 2(d·n)n.
pub fn reflect(d: Vec3, n: Vec3) -> Vec3 {
    (d - 2.0 * d.dot(n) * n).normalize()
}

#[cfg(test)]
mod camera_tests {
    use super::*;

    #[test]
    fn sized_keeps_the_aspect_and_checks_the_range() {
        let c = Camera::look_at(640, 480, 60.0, Vec3::ZERO, Vec3::Z, Vec3::Y);
        let s = c.sized(Some(320), None).expect("width");
        assert_eq!((s.width, s.height), (320, 240));
        assert!((s.fx - c.fx * 0.5).abs() < 1e-6 && (s.cy - c.cy * 0.5).abs() < 1e-6);
        let s = c.sized(None, Some(1)).expect("height");
        assert_eq!((s.width, s.height), (1, 1)); // 4/3 rounds to 1
        assert_eq!(c.sized(None, None).expect("none").width, 640);
        assert_eq!(c.sized(Some(7), Some(9)).expect("both").height, 9);
        let e = c.sized(Some(20000), None).expect_err("too wide");
        assert!(e.contains("20000×15000"), "{e}");
        assert!(c.sized(Some(0), Some(5)).is_err());
    }
}
