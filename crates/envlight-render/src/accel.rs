//! Ray casting against all of a scene's triangles: one compressed wide BVH (obvhs' CWBVH8) shared
//! by the AO baker, the map renderer and the path tracer. Units: world space (metres).
//!
//! Why obvhs: it is a maintained BVH library on glam with SIMD 8-wide traversal. The binary BVH it
//! converts from is built here ([`build_bvh2`]: binned SAH, top down) rather than with obvhs' PLOC:
//! PLOC merges mutual nearest neighbours, and when many boxes tie (coincident copies of a face, or
//! an object scaled so small that the f32 areas underflow to 0) only one pair per pass is mutual,
//! so its build went quadratic (30 000 duplicate triangles: 18.5 s, issue 16). A top-down build
//! splits ties by count, and its work is bounded by n·(depth + 1) whatever the input.

use glam::{Vec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::bvh2::node::Bvh2Node;
use obvhs::bvh2::Bvh2;
use obvhs::cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh;
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;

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
    stats: BuildStats,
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
                stats: BuildStats::default(),
            };
        }
        let (bvh2, stats) = build_bvh2(&tris);
        // Up to 3 triangles per 8-wide leaf, as obvhs' own CWBVH builder does.
        let bvh = bvh2_to_cwbvh(&bvh2, 3, true, false);
        let order = &bvh.primitive_indices;
        let tris_sorted = order.iter().map(|&i| tris[i as usize]).collect();
        let ids_sorted = order.iter().map(|&i| ids[i as usize]).collect();
        Accel {
            bvh: Some(bvh),
            tris: tris_sorted,
            ids: ids_sorted,
            extent,
            stats,
        }
    }

    /// What the build did (node count, depth, work), for tests and benchmarks.
    pub fn stats(&self) -> BuildStats {
        self.stats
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

/// Counters of one BVH build: shape of the binary tree and a work measure independent of time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BuildStats {
    /// Binary BVH nodes (2n − 1 for n triangles).
    pub nodes: usize,
    /// Deepest leaf (root = 0).
    pub max_depth: usize,
    /// Primitive visits summed over all split decisions (binning + partitioning): ≤ n·(depth + 1).
    pub work: u64,
}

/// Bins per axis for the SAH split search.
const BINS: usize = 16;
/// Past this depth splits are at the median, so the depth stays ≤ this + log2 n: obvhs' 8-wide
/// traversal has a fixed 32-entry stack, and a chain of lopsided SAH splits (exponentially spaced
/// triangles, say) must not get deep enough to overflow it.
const SAH_MAX_DEPTH: usize = 32;
/// Below this many primitives a subtree is built on the current thread.
#[cfg(feature = "parallel")]
const PARALLEL_MIN: usize = 4096;

struct Prim {
    aabb: Aabb,
    /// Box centre in f64: binning a 1e-30-sized object's centres must not underflow.
    c: [f64; 3],
    index: u32,
}

/// Binary BVH over `tris`, one triangle per leaf (what obvhs' CWBVH conversion expects), node 0 the
/// root and the two children of an inner node adjacent. Binned SAH (costs in f64) on all three
/// axes; where every centre coincides the split is at the count median, and past
/// [`SAH_MAX_DEPTH`] at the median along the widest axis. The tree depends only on the input, not
/// on the thread count.
pub fn build_bvh2(tris: &[Triangle]) -> (Bvh2, BuildStats) {
    let mut prims: Vec<Prim> = tris
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let aabb = t.aabb();
            let c = aabb.center();
            Prim {
                aabb,
                c: [c.x as f64, c.y as f64, c.z as f64],
                index: i as u32,
            }
        })
        .collect();
    let n = prims.len();
    if n == 0 {
        return (Bvh2::default(), BuildStats::default());
    }
    let mut nodes = vec![Bvh2Node::default(); 2 * n - 1];
    let (root, desc) = nodes.split_first_mut().expect("n ≥ 1");
    let (depth, work) = build_node(&mut prims, 0, root, desc, 1, 0);
    let bvh = Bvh2 {
        nodes,
        primitive_indices: prims.iter().map(|p| p.index).collect(),
        max_depth: (depth + 1).max(obvhs::bvh2::DEFAULT_MAX_STACK_DEPTH),
        ..Default::default()
    };
    let stats = BuildStats {
        nodes: bvh.nodes.len(),
        max_depth: depth,
        work,
    };
    (bvh, stats)
}

/// Builds the subtree over `prims` (which start at `prim_base` in the final order): `me` is its
/// root, `desc` (2m − 2 nodes, the first at absolute index `desc_base`) holds its descendants, the
/// two children first. Returns (deepest leaf, work).
fn build_node(
    prims: &mut [Prim],
    prim_base: u32,
    me: &mut Bvh2Node,
    desc: &mut [Bvh2Node],
    desc_base: u32,
    depth: usize,
) -> (usize, u64) {
    let m = prims.len();
    let aabb = prims[1..]
        .iter()
        .fold(prims[0].aabb, |a, p| a.union(&p.aabb));
    if m == 1 {
        *me = Bvh2Node::new(aabb, 1, prim_base);
        return (depth, 1);
    }
    *me = Bvh2Node::new(aabb, 0, desc_base);
    let left = split(prims, depth);
    let (kids, rest) = desc.split_at_mut(2);
    let (lk, rk) = kids.split_at_mut(1);
    let (ld, rd) = rest.split_at_mut(2 * left - 2);
    let (lb, rb) = (desc_base + 2, desc_base + 2 + ld.len() as u32);
    let (lp, rp) = prims.split_at_mut(left);
    let (pl, pr) = (prim_base, prim_base + left as u32);
    let mut l = move || build_node(lp, pl, &mut lk[0], ld, lb, depth + 1);
    let mut r = move || build_node(rp, pr, &mut rk[0], rd, rb, depth + 1);
    #[cfg(feature = "parallel")]
    let ((dl, wl), (dr, wr)) = if m >= PARALLEL_MIN {
        rayon::join(l, r)
    } else {
        (l(), r())
    };
    #[cfg(not(feature = "parallel"))]
    let ((dl, wl), (dr, wr)) = (l(), r());
    (dl.max(dr), wl + wr + m as u64)
}

/// Reorders `prims` (at least 2) into two non-empty parts and returns the size of the first.
fn split(prims: &mut [Prim], depth: usize) -> usize {
    let m = prims.len();
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in prims.iter() {
        for k in 0..3 {
            lo[k] = lo[k].min(p.c[k]);
            hi[k] = hi[k].max(p.c[k]);
        }
    }
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let axis = (0..3)
        .max_by(|&a, &b| ext[a].total_cmp(&ext[b]))
        .expect("3 axes");
    if ext[axis] <= 0.0 || !ext[axis].is_finite() {
        return m / 2; // every centre coincides: any halving is as good as another
    }
    if depth < SAH_MAX_DEPTH {
        if let Some((ax, cut)) = sah_split(prims, &lo, &ext) {
            let left = partition(prims, |p| bin_of(p.c[ax], lo[ax], ext[ax]) <= cut);
            if left > 0 && left < m {
                return left;
            }
        }
    }
    // Median along the widest axis; ties broken by input index so the tree is deterministic.
    let mid = m / 2;
    prims.select_nth_unstable_by(mid, |a, b| {
        a.c[axis].total_cmp(&b.c[axis]).then(a.index.cmp(&b.index))
    });
    mid
}

fn bin_of(c: f64, lo: f64, ext: f64) -> usize {
    (((c - lo) / ext * BINS as f64) as usize).min(BINS - 1)
}

/// Half the surface area in f64 (f32's underflows to 0 for boxes below ~1e-19).
fn half_area(a: &Aabb) -> f64 {
    let d = a.diagonal();
    let (x, y, z) = (d.x as f64, d.y as f64, d.z as f64);
    (x + y) * z + x * y
}

/// Best binned-SAH cut: (axis, last bin of the left side), or None when no cut separates anything.
fn sah_split(prims: &[Prim], lo: &[f64; 3], ext: &[f64; 3]) -> Option<(usize, usize)> {
    let total = prims.len() as u64;
    let mut best: Option<(f64, usize, usize)> = None;
    for ax in 0..3 {
        if ext[ax] <= 0.0 || !ext[ax].is_finite() {
            continue;
        }
        let mut boxes: [Option<Aabb>; BINS] = [None; BINS];
        let mut counts = [0u64; BINS];
        for p in prims {
            let b = bin_of(p.c[ax], lo[ax], ext[ax]);
            counts[b] += 1;
            boxes[b] = Some(boxes[b].map_or(p.aabb, |a| a.union(&p.aabb)));
        }
        // Areas of the right sides (bins b..), then a left-to-right sweep of the costs.
        let mut right_area = [0.0f64; BINS];
        let mut acc: Option<Aabb> = None;
        for b in (1..BINS).rev() {
            if let Some(x) = boxes[b] {
                acc = Some(acc.map_or(x, |a| a.union(&x)));
            }
            right_area[b] = acc.as_ref().map_or(0.0, half_area);
        }
        let (mut lacc, mut lcount) = (None::<Aabb>, 0u64);
        for cut in 0..BINS - 1 {
            if let Some(x) = boxes[cut] {
                lacc = Some(lacc.map_or(x, |a| a.union(&x)));
            }
            lcount += counts[cut];
            if lcount == 0 || lcount == total {
                continue;
            }
            let cost = lacc.as_ref().map_or(0.0, half_area) * lcount as f64
                + right_area[cut + 1] * (total - lcount) as f64;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, ax, cut));
            }
        }
    }
    best.map(|(_, ax, cut)| (ax, cut))
}

/// In-place partition (not stable): elements with `left` true first; returns their count.
fn partition(prims: &mut [Prim], left: impl Fn(&Prim) -> bool) -> usize {
    let mut i = 0;
    for j in 0..prims.len() {
        if left(&prims[j]) {
            prims.swap(i, j);
            i += 1;
        }
    }
    i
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

/// Issue 16 (3): builds on degenerate inputs stay O(n log n) (a work counter, never wall time),
/// and every build agrees with brute force.
#[cfg(test)]
mod degenerate {
    use super::*;
    use crate::mesh::Mesh;

    /// Closest t over all triangles, tested one by one with the same intersection routine.
    fn brute(tris: &[(Vec3, Vec3, Vec3)], o: Vec3, d: Vec3) -> Option<f32> {
        let ray = Ray::new(o.into(), d.into(), 0.0, f32::INFINITY);
        tris.iter()
            .map(|&(a, b, c)| {
                Triangle {
                    v0: a.into(),
                    v1: b.into(),
                    v2: c.into(),
                }
                .intersect(&ray)
            })
            .filter(|t| t.is_finite())
            .min_by(f32::total_cmp)
    }

    /// `rays` deterministic rays aimed at points of `[lo, hi]` from outside it, each checked
    /// against brute force (same t, bit for bit: same routine, the closest of the same set).
    fn agrees(
        acc: &Accel,
        tris: &[(Vec3, Vec3, Vec3)],
        lo: Vec3,
        hi: Vec3,
        rays: usize,
        min_hits: usize,
    ) {
        let mut hits = 0;
        let mut s = 0x9e37_79b9u32;
        let mut u = || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            s as f32 / u32::MAX as f32
        };
        let size = (hi - lo).length().max(1e-30);
        for _ in 0..rays {
            let target = lo + (hi - lo) * Vec3::new(u(), u(), u());
            let dir = Vec3::new(u() - 0.5, u() - 0.5, u() - 0.5).normalize();
            let o = target - dir * 3.0 * size;
            let got = acc.intersect(o, dir, 0.0, f32::INFINITY).map(|h| h.t);
            assert_eq!(got, brute(tris, o, dir), "ray from {o} along {dir}");
            hits += got.is_some() as usize;
        }
        assert!(
            hits >= min_hits,
            "only {hits} of {rays} rays hit: the check is too weak"
        );
    }

    fn tri_list(m: &Mesh) -> Vec<(Vec3, Vec3, Vec3)> {
        m.indices
            .iter()
            .map(|t| t.map(|i| m.positions[i as usize]))
            .map(|[a, b, c]| (a, b, c))
            .collect()
    }

    fn log2_ceil(n: usize) -> usize {
        n.next_power_of_two().trailing_zeros() as usize
    }

    #[test]
    fn many_copies_of_the_same_faces_build_in_n_log_n() {
        // 30 000 copies of a 2-triangle quad (the 18.5 s case), as one index list.
        let quad = Mesh::plane(1.0, 1.0, 1);
        let n = 30_000;
        let idx: Vec<[u32; 3]> = (0..n).map(|k| quad.indices[k % 2]).collect();
        let acc = Accel::build([(0, &quad.positions[..], &idx[..])]);
        let st = acc.stats();
        assert_eq!(st.nodes, 2 * n - 1);
        // One SAH split separates the two faces, then halving: depth ⌈log2 n⌉ + 1 at most.
        assert!(st.max_depth <= log2_ceil(n) + 1, "{st:?}");
        assert!(st.work <= (n * (log2_ceil(n) + 2)) as u64, "{st:?}");
        let tris: Vec<_> = idx
            .iter()
            .map(|t| t.map(|i| quad.positions[i as usize]))
            .map(|[a, b, c]| (a, b, c))
            .collect();
        agrees(&acc, &tris, Vec3::splat(-0.5), Vec3::splat(0.5), 200, 20);
        let h = acc
            .intersect(Vec3::new(0.1, 0.2, 1.0), Vec3::NEG_Z, 0.0, f32::INFINITY)
            .unwrap();
        assert_eq!(h.t, 1.0);
    }

    #[test]
    fn a_1e_30_object_beside_a_floor_builds_balanced_and_hits() {
        // The issue's `fit`/`radius` 1e-30 case: f32 box areas underflow to 0 (every PLOC cost
        // tied); f64 SAH still separates the tiny object's triangles.
        let tiny = Mesh::sphere(1e-30, 64);
        let floor = Mesh::plane(4.0, 4.0, 16);
        let acc = Accel::build([
            (0, &tiny.positions[..], &tiny.indices[..]),
            (1, &floor.positions[..], &floor.indices[..]),
        ]);
        let st = acc.stats();
        let n = tiny.indices.len() + floor.indices.len();
        assert!(st.max_depth <= SAH_MAX_DEPTH + log2_ceil(n), "{st:?}");
        assert!(st.work <= (n * (st.max_depth + 1)) as u64, "{st:?}");
        let tt = tri_list(&tiny);
        // f32 edge cross products of 1e-30 vectors underflow: such triangles cannot be hit at
        // all (brute force agrees), so this checks only that nothing else is reported.
        agrees(&acc, &tt, Vec3::splat(-1e-30), Vec3::splat(1e-30), 200, 0);
        let mut all = tt;
        all.extend(tri_list(&floor));
        agrees(&acc, &all, Vec3::splat(-2.0), Vec3::splat(2.0), 200, 20);
    }

    #[test]
    fn exponentially_spaced_triangles_stay_within_the_depth_bound() {
        // Lopsided SAH splits all the way down, until the median fallback takes over.
        let mut pos = Vec::new();
        let mut idx = Vec::new();
        for k in 0..2000u32 {
            // Four decades (to 2.2e4): at 1.02^k (to 1e17) obvhs' quantised 8-wide nodes miss
            // about 880 of these rays whichever builder made the tree (measured), an f32 limit.
            let x = 1.005f32.powi(k as i32) - 1.0;
            pos.extend([
                Vec3::new(x, 0.0, 0.0),
                Vec3::new(x, 1.0, 0.0),
                Vec3::new(x, 0.0, 1.0),
            ]);
            idx.push([3 * k, 3 * k + 1, 3 * k + 2]);
        }
        let acc = Accel::build([(0, &pos[..], &idx[..])]);
        let st = acc.stats();
        assert!(
            st.max_depth <= SAH_MAX_DEPTH + log2_ceil(idx.len()),
            "{st:?}"
        );
        let tris: Vec<_> = idx
            .iter()
            .map(|t| t.map(|i| pos[i as usize]))
            .map(|[a, b, c]| (a, b, c))
            .collect();
        // Rays along −x from midway between triangles k and k + 1: the first hit is k.
        for k in (0..1999).step_by(7) {
            let mid = (pos[3 * k].x + pos[3 * k + 3].x) / 2.0;
            let o = Vec3::new(mid, 0.3, 0.4);
            let got = acc
                .intersect(o, Vec3::NEG_X, 0.0, f32::INFINITY)
                .map(|h| h.t);
            assert_eq!(got, brute(&tris, o, Vec3::NEG_X), "triangle {k}");
            assert_eq!(got, Some(mid - pos[3 * k].x), "triangle {k}");
        }
    }

    #[cfg(feature = "parallel")]
    #[test]
    fn the_tree_does_not_depend_on_the_thread_count() {
        let s = Mesh::sphere(1.0, 256); // > PARALLEL_MIN triangles: the build forks
        assert!(s.indices.len() > PARALLEL_MIN);
        let tris: Vec<Triangle> = tri_list(&s)
            .into_iter()
            .map(|(a, b, c)| Triangle {
                v0: a.into(),
                v1: b.into(),
                v2: c.into(),
            })
            .collect();
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| build_bvh2(&tris))
        };
        let ((a, sa), (b, sb)) = (run(1), run(2));
        assert_eq!(sa, sb);
        assert_eq!(a.primitive_indices, b.primitive_indices);
        let key = |n: &Bvh2Node| (n.prim_count, n.first_index, n.aabb().min, n.aabb().max);
        assert!(a.nodes.iter().map(key).eq(b.nodes.iter().map(key)));
    }
}
