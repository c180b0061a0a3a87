//! Ray casting against all of a scene's triangles: one compressed wide BVH (obvhs' CWBVH8, PLOC
//! build) shared by the AO baker, the map renderer and the path tracer.
//!
//! Why obvhs: it is a maintained BVH library on glam with a parallel PLOC builder and SIMD 8-wide
//! traversal; a million triangles build in about a second on two cores (see `bench-render`).

use glam::{Vec3, Vec3A};
use obvhs::bvh2::reinsertion::ReinsertionOptimizer;
use obvhs::cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh;
use obvhs::cwbvh::CwBvh;
use obvhs::ploc::PlocBuilder;
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;

/// A ray hit: distance, which instance and triangle, and barycentrics (b1, b2) of vertices 1 and 2.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Distance along the (unit) ray direction.
    pub t: f32,
    /// Instance index (into the scene's instance list).
    pub instance: u32,
    /// Triangle index within the instance's mesh.
    pub triangle: u32,
    /// Barycentric weight of the triangle's second vertex.
    pub b1: f32,
    /// Barycentric weight of the triangle's third vertex.
    pub b2: f32,
}

/// The acceleration structure over every instance's world-space triangles.
pub struct Accel {
    bvh: Option<CwBvh>,
    /// Triangles in BVH leaf order (no indirection while traversing).
    tris: Vec<Triangle>,
    /// (instance, triangle) per entry of `tris`.
    ids: Vec<(u32, u32)>,
    /// Scene size (bounding-box diagonal), for self-intersection offsets.
    pub extent: f32,
}

impl Accel {
    /// Builds over `(instance, positions, indices)` triples (world space).
    pub fn build<'a>(
        instances: impl IntoIterator<Item = (u32, &'a [Vec3], &'a [[u32; 3]])>,
    ) -> Accel {
        let mut tris = Vec::new();
        let mut ids = Vec::new();
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for (inst, pos, idx) in instances {
            for (t, tri) in idx.iter().enumerate() {
                let [a, b, c] = tri.map(|i| Vec3A::from(pos[i as usize]));
                tris.push(Triangle {
                    v0: a,
                    v1: b,
                    v2: c,
                });
                ids.push((inst, t as u32));
            }
            for p in pos {
                lo = lo.min(*p);
                hi = hi.max(*p);
            }
        }
        let extent = if tris.is_empty() {
            1.0
        } else {
            (hi - lo).length().max(1e-6)
        };
        if tris.is_empty() {
            return Accel {
                bvh: None,
                tris,
                ids,
                extent,
            };
        }
        // obvhs' `build_cwbvh_from_tris` without its timing: it calls `Instant::now`, which
        // panics on wasm32-unknown-unknown (the web app bakes AO with this). Same steps as its
        // non-split path: PLOC, reinsertion, conversion to the 8-wide BVH.
        let p = BvhBuildParams::medium_build();
        let mut bvh2 = PlocBuilder::with_capacity(tris.len()).build(
            p.ploc_search_distance,
            &tris,
            (0..tris.len() as u32).collect(),
            p.sort_precision,
            p.search_depth_threshold,
        );
        ReinsertionOptimizer::default().run(&mut bvh2, p.reinsertion_batch_ratio, None);
        let bvh = bvh2_to_cwbvh(&bvh2, p.max_prims_per_leaf.clamp(1, 3), true, false);
        let order = &bvh.primitive_indices;
        let tris_sorted = order.iter().map(|&i| tris[i as usize]).collect();
        let ids_sorted = order.iter().map(|&i| ids[i as usize]).collect();
        Accel {
            bvh: Some(bvh),
            tris: tris_sorted,
            ids: ids_sorted,
            extent,
        }
    }

    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.tris.len()
    }

    /// Closest hit along `o + t·d` for t in (tmin, tmax); `d` must be unit length.
    pub fn intersect(&self, o: Vec3, d: Vec3, tmin: f32, tmax: f32) -> Option<Hit> {
        let bvh = self.bvh.as_ref()?;
        let ray = Ray::new(o.into(), d.into(), tmin, tmax);
        let mut hit = RayHit::none();
        if !bvh.ray_traverse(ray, &mut hit, |r, id| self.tris[id].intersect(r)) {
            return None;
        }
        let k = hit.primitive_id as usize;
        let (b1, b2) = barycentric(&self.tris[k], o + d * hit.t);
        let (instance, triangle) = self.ids[k];
        Some(Hit {
            t: hit.t,
            instance,
            triangle,
            b1,
            b2,
        })
    }

    /// Whether anything lies along `o + t·d` for t in (tmin, tmax) (any hit, for AO and shadows).
    pub fn occluded(&self, o: Vec3, d: Vec3, tmin: f32, tmax: f32) -> bool {
        match self.bvh.as_ref() {
            None => false,
            Some(bvh) => {
                let ray = Ray::new(o.into(), d.into(), tmin, tmax);
                !bvh.ray_traverse_miss(ray, |r, id| self.tris[id].intersect(r))
            }
        }
    }

    /// Like [`Accel::occluded`] but only triangles of instances for which `keep` is true count.
    pub fn occluded_by(
        &self,
        o: Vec3,
        d: Vec3,
        tmin: f32,
        tmax: f32,
        keep: &dyn Fn(u32) -> bool,
    ) -> bool {
        match self.bvh.as_ref() {
            None => false,
            Some(bvh) => {
                let ray = Ray::new(o.into(), d.into(), tmin, tmax);
                !bvh.ray_traverse_miss(ray, |r, id| {
                    if keep(self.ids[id].0) {
                        self.tris[id].intersect(r)
                    } else {
                        f32::INFINITY
                    }
                })
            }
        }
    }
}

/// Barycentrics (b1, b2) of `p` in the triangle's plane (least squares on the edge vectors, f64-free
/// but well conditioned for any non-degenerate triangle).
fn barycentric(t: &Triangle, p: Vec3) -> (f32, f32) {
    let (e1, e2, q) = (t.v1 - t.v0, t.v2 - t.v0, Vec3A::from(p) - t.v0);
    let (d11, d12, d22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
    let (q1, q2) = (q.dot(e1), q.dot(e2));
    let det = d11 * d22 - d12 * d12;
    if det <= 0.0 {
        return (1.0 / 3.0, 1.0 / 3.0);
    }
    let b1 = ((d22 * q1 - d12 * q2) / det).clamp(0.0, 1.0);
    let b2 = ((d11 * q2 - d12 * q1) / det).clamp(0.0, 1.0 - b1);
    (b1, b2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Mesh;

    #[test]
    fn hits_match_analytic_sphere_and_plane() {
        let s = Mesh::sphere(1.0, 128);
        let p = Mesh::plane(10.0, 10.0, 1);
        let p = p.transformed(&glam::Affine3A::from_translation(Vec3::new(0.0, 0.0, -2.0)));
        let acc = Accel::build([
            (0, &s.positions[..], &s.indices[..]),
            (1, &p.positions[..], &p.indices[..]),
        ]);
        let h = acc
            .intersect(Vec3::new(0.0, 0.0, 5.0), Vec3::NEG_Z, 0.0, f32::INFINITY)
            .unwrap();
        assert_eq!(h.instance, 0);
        assert!((h.t - 4.0).abs() < 1e-3, "{}", h.t);
        let h = acc
            .intersect(Vec3::new(3.0, 0.0, 5.0), Vec3::NEG_Z, 0.0, f32::INFINITY)
            .unwrap();
        assert_eq!(h.instance, 1);
        assert!((h.t - 7.0).abs() < 1e-5);
        assert!(acc.occluded(Vec3::new(0.0, 0.0, 5.0), Vec3::NEG_Z, 0.0, 10.0));
        assert!(!acc.occluded(Vec3::new(0.0, 0.0, 5.0), Vec3::NEG_Z, 0.0, 3.9));
        assert!(!acc.occluded_by(Vec3::new(0.0, 0.0, 5.0), Vec3::NEG_Z, 0.0, 6.5, &|i| i == 1));
        // Barycentrics reconstruct the hit point.
        let o = Vec3::new(0.3, -0.2, 5.0);
        let h = acc.intersect(o, Vec3::NEG_Z, 0.0, f32::INFINITY).unwrap();
        let [a, b, c] = s.indices[h.triangle as usize].map(|i| s.positions[i as usize]);
        let q = a * (1.0 - h.b1 - h.b2) + b * h.b1 + c * h.b2;
        assert!((q - (o + Vec3::NEG_Z * h.t)).length() < 1e-4);
    }
}
