//! The hemisphere tree: exact sums for the lobes that are polynomials on the positive hemisphere —
//! the irradiance (clamped cosine, = Phong s = 1) and Phong s = 0 and s = 2.
//!
//! For these, max(0, r·ω)^s is r·ω-polynomial wherever r·ω > 0, so an input cell whose directions
//! are all in r's open hemisphere contributes a contraction of its moments (Σ v, Σ v ω, Σ v ω ωᵀ;
//! v = L Ω in steradian-weighted radiance), a cell wholly behind r contributes 0, and only cells
//! the horizon of r passes through need the per-node sum (done by the exact method's SIMD kernel on
//! the same f32 nodes, so its in/out decisions are the exact method's). The result equals the exact
//! point sum up to rounding; no approximation is made. Cells form a quadtree over each face's pixel
//! rectangle, so every cell is a contiguous node range. Cost per output ≈ nodes near its horizon,
//! O(√N) instead of O(N).

// Channel loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

use super::super::kernel::{fmadd, BlockJob, BlockOut, Isa, SoaNodes};
use super::super::nodes::{pixel_nodes, Cone, InputNodes, OutputBlocks};
use envlight_core::{EnvMap, Layout};
use glam::DVec3;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Moments of a cell, per channel: [Σv, Σv x, Σv y, Σv z, Σv xx, Σv yy, Σv zz, Σv xy, Σv xz, Σv yz].
type Moments = [[f64; 10]; 3];

#[derive(Clone, Debug)]
struct Cell {
    start: usize,
    end: usize,
    axis: DVec3,
    sin_d: f64,
    cos_d: f64,
    /// Half-angle of the cone (radians).
    half: f64,
    children: Vec<usize>,
    mom: Moments,
}

/// A cell as the traversals read it: 40 bytes, children contiguous (breadth-first layout), so a
/// block's traversal (≈ 5000 cells at 1024²) stays in cache; the axis in f32 is covered by the
/// tests' margins (1e-5 in the cosine, ≫ the 2e-7 the rounding adds).
#[derive(Clone, Copy, Debug)]
struct Flat {
    axis: [f32; 3],
    sin_d: f32,
    cos_d: f32,
    half: f32,
    start: u32,
    end: u32,
    child: u32,
    nchild: u32,
}

/// The input nodes in quadtree order with the cell hierarchy.
pub struct Tree {
    /// Nodes in tree order (the exact method's nodes, reordered).
    pub nodes: InputNodes,
    soa: SoaNodes,
    cells: Vec<Cell>,
    roots: Vec<usize>,
    /// Breadth-first copy of `cells`; the roots are `flat[..n_roots]`.
    flat: Vec<Flat>,
    n_roots: usize,
    /// Per flat cell: Σv (s = 0), Σv ω (irradiance), Σv ωωᵀ (s = 2: xx yy zz xy xz yz), per channel.
    m0: Vec<[f64; 3]>,
    m1: Vec<[[f64; 3]; 3]>,
    m2: Vec<[[f64; 6]; 3]>,
}

const LEAF_NODES: usize = 16;

/// The block walk stops at cells of at most this many nodes and classifies their nodes one by one
/// ([`leaf_pass`]): the band summed lane by lane no longer depends on the cell size, so cells
/// larger than the tree's leaves shorten the walk (measured: 64 beats 16 and 256).
const WALK_LEAF_NODES: usize = 64;

/// Most lanes of any [`Isa`] (the classifier's chunk width).
const MAX_LANES: usize = 16;

impl Tree {
    /// Builds the tree of `map`'s nodes with k×k supersampling.
    pub fn new(map: &EnvMap, supersample: usize, omega: &[f64]) -> Tree {
        let shape = map.shape();
        let k = supersample.max(1);
        let leaf_px = (LEAF_NODES / (k * k)).max(1);
        let mut t = Tree {
            nodes: InputNodes::empty(),
            soa: SoaNodes::default(),
            cells: Vec::new(),
            roots: Vec::new(),
            flat: Vec::new(),
            n_roots: 0,
            m0: Vec::new(),
            m1: Vec::new(),
            m2: Vec::new(),
        };
        let rects: Vec<(usize, usize, usize, usize)> = match shape.layout {
            Layout::Angular => vec![(0, shape.width, 0, shape.height)],
            Layout::Equirect => {
                let h = shape.height;
                vec![(0, h, 0, h), (h, shape.width, 0, h)]
            }
            Layout::Cube => {
                let n = shape.width;
                (0..6).map(|f| (0, n, f * n, (f + 1) * n)).collect()
            }
        };
        for r in rects {
            if let Some(c) = t.build(map, k, omega, r, leaf_px) {
                t.roots.push(c);
            }
        }
        let n = &t.nodes;
        for j in 0..n.len() {
            let d = n.dirs[j];
            let w = n.weights[j];
            let l = n.radiance[j];
            t.soa.x.push(d.x as f32);
            t.soa.y.push(d.y as f32);
            t.soa.z.push(d.z as f32);
            t.soa.r.push((l[0] as f64 * w) as f32);
            t.soa.g.push((l[1] as f64 * w) as f32);
            t.soa.b.push((l[2] as f64 * w) as f32);
        }
        // Zero padding, so the leaf classifier reads whole chunks of `MAX_LANES` at any start.
        for v in [
            &mut t.soa.x,
            &mut t.soa.y,
            &mut t.soa.z,
            &mut t.soa.r,
            &mut t.soa.g,
            &mut t.soa.b,
        ] {
            v.extend([0.0; MAX_LANES]);
        }
        t.flatten();
        t
    }

    /// Lays the cells out breadth first with each cell's children contiguous.
    fn flatten(&mut self) {
        let mut order: Vec<usize> = self.roots.clone();
        let mut first_child = vec![0u32; 0];
        let mut i = 0;
        while i < order.len() {
            let c = order[i];
            first_child.push(order.len() as u32);
            order.extend(self.cells[c].children.iter().copied());
            i += 1;
        }
        self.n_roots = self.roots.len();
        self.flat = Vec::with_capacity(order.len());
        for (i, &c) in order.iter().enumerate() {
            let cell = &self.cells[c];
            let m = &cell.mom;
            self.flat.push(Flat {
                axis: [cell.axis.x as f32, cell.axis.y as f32, cell.axis.z as f32],
                sin_d: cell.sin_d as f32,
                cos_d: cell.cos_d as f32,
                half: cell.half as f32,
                start: cell.start as u32,
                end: cell.end as u32,
                child: first_child[i],
                nchild: cell.children.len() as u32,
            });
            self.m0.push([m[0][0], m[1][0], m[2][0]]);
            self.m1
                .push([0, 1, 2].map(|ch| [m[ch][1], m[ch][2], m[ch][3]]));
            self.m2.push(
                [0, 1, 2].map(|ch| [m[ch][4], m[ch][5], m[ch][6], m[ch][7], m[ch][8], m[ch][9]]),
            );
        }
    }

    fn build(
        &mut self,
        map: &EnvMap,
        k: usize,
        omega: &[f64],
        (x0, x1, y0, y1): (usize, usize, usize, usize),
        leaf_px: usize,
    ) -> Option<usize> {
        let w = map.shape().width;
        let start = self.nodes.len();
        let mut children = Vec::new();
        if (x1 - x0) * (y1 - y0) <= leaf_px {
            for j in y0..y1 {
                for i in x0..x1 {
                    if pixel_nodes(map, i, j, k, omega[j * w + i], &mut self.nodes) {
                        self.nodes.valid_pixels += 1;
                    }
                }
            }
            if self.nodes.len() == start {
                return None;
            }
        } else {
            let xm = if x1 - x0 > 1 { (x0 + x1) / 2 } else { x1 };
            let ym = if y1 - y0 > 1 { (y0 + y1) / 2 } else { y1 };
            for (a, b) in [(x0, xm), (xm, x1)] {
                for (c, d) in [(y0, ym), (ym, y1)] {
                    if a < b && c < d {
                        if let Some(ch) = self.build(map, k, omega, (a, b, c, d), leaf_px) {
                            children.push(ch);
                        }
                    }
                }
            }
            match children.len() {
                0 => return None,
                1 => return Some(children[0]),
                _ => {}
            }
        }
        let end = self.nodes.len();
        let mut mom = [[0.0f64; 10]; 3];
        if children.is_empty() {
            for j in start..end {
                let d = self.nodes.dirs[j];
                let wj = self.nodes.weights[j];
                let l = self.nodes.radiance[j];
                let basis = [
                    1.0,
                    d.x,
                    d.y,
                    d.z,
                    d.x * d.x,
                    d.y * d.y,
                    d.z * d.z,
                    d.x * d.y,
                    d.x * d.z,
                    d.y * d.z,
                ];
                for c in 0..3 {
                    let v = l[c] as f64 * wj;
                    for (m, b) in mom[c].iter_mut().zip(basis) {
                        *m += v * b;
                    }
                }
            }
        } else {
            for &ch in &children {
                for c in 0..3 {
                    for (m, v) in mom[c].iter_mut().zip(self.cells[ch].mom[c]) {
                        *m += v;
                    }
                }
            }
        }
        let cone = Cone::of(&self.nodes.dirs, start, end);
        self.cells.push(Cell {
            start,
            end,
            axis: cone.axis,
            sin_d: cone.half_angle.sin(),
            cos_d: cone.half_angle.cos(),
            half: cone.half_angle,
            children,
            mom,
        });
        Some(self.cells.len() - 1)
    }

    /// Σv ω and Σv ωωᵀ (xx yy zz xy xz yz) over every node, per channel.
    pub fn total_moments(&self) -> ([[f64; 3]; 3], [[f64; 6]; 3]) {
        let (mut m1, mut m2) = ([[0.0f64; 3]; 3], [[0.0f64; 6]; 3]);
        for r in 0..self.n_roots {
            for ch in 0..3 {
                for i in 0..3 {
                    m1[ch][i] += self.m1[r][ch][i];
                }
                for i in 0..6 {
                    m2[ch][i] += self.m2[r][ch][i];
                }
            }
        }
        (m1, m2)
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// True without nodes.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }
}

/// What the tree computes: unnormalised sums per output slot for the irradiance lobe and for Phong
/// s = 0 and s = 2 (`[slot] → [irr, s0, s2]`), and the nodes summed directly per output slot.
pub struct TreeSums {
    /// `[slot][0..3]`: irradiance, s = 0, s = 2, per channel.
    pub sums: Vec<[[f64; 3]; 3]>,
    /// Mean number of nodes summed one by one per output direction.
    pub direct_nodes_per_output: f64,
}

/// Unnormalised sums `[slot][lobe]` per channel.
pub type LobeSums = Vec<Vec<[f64; 3]>>;

/// Most nodes summed in f32 before a flush to f64 (as in the exact method).
const MAX_RANGE: usize = 512;

/// Walks the cells on `stack` against a cone of output directions: a cell wholly in front of every
/// direction of the cone goes to `front`, one wholly behind is dropped, and one the horizon may cross
/// is offered to `keep`, which takes it (true) or has its children walked (false; it must take leaves).
#[inline(always)]
fn walk(
    tree: &Tree,
    stack: &mut Vec<u32>,
    cone: &Cone,
    mut front: impl FnMut(usize),
    mut keep: impl FnMut(u32, &Flat) -> bool,
) {
    // Cell tests in f32 (see `Flat`): sin(δ + ρ) plus this margin, far above f32 rounding of the
    // node directions and of the test, so "all positive" here is all positive in the kernel too.
    const MARGIN: f32 = 1e-5;
    let (sr, cr) = (cone.half_angle.sin() as f32, cone.half_angle.cos() as f32);
    let a = cone.axis.as_vec3();
    let h = cone.half_angle as f32;
    while let Some(ci) = stack.pop() {
        let c = &tree.flat[ci as usize];
        if c.half + h < std::f32::consts::FRAC_PI_2 - 1e-4 {
            let dot = c.axis[0] * a.x + c.axis[1] * a.y + c.axis[2] * a.z;
            let s = c.sin_d * cr + c.cos_d * sr + MARGIN;
            if dot > s {
                front(ci as usize);
                continue;
            }
            if dot < -s {
                continue;
            }
        }
        if !keep(ci, c) {
            stack.extend((c.child..c.child + c.nchild).rev());
        }
    }
}

/// One block's straddling leaves, as the leaf pass reads them.
struct LeafJob<'a> {
    nodes: &'a SoaNodes,
    /// Merged node ranges of the leaves the block's horizon band may cross.
    ranges: &'a [(usize, usize)],
    /// Block cone axis (f32) and the classifier's threshold: sin(half-angle) + [`NODE_MARGIN`].
    axis: [f32; 3],
    thr: f32,
    ox: &'a [f32],
    oy: &'a [f32],
    oz: &'a [f32],
}

/// What the leaf pass adds: the moments of the nodes in front of the whole block, and per lane
/// (`[channel · lanes + lane]`) the exact sums of the band nodes.
struct LeafOut {
    m0: [f64; 3],
    m1: [[f64; 3]; 3],
    m2: [[f64; 6]; 3],
    irr: Vec<f64>,
    s0: Vec<f64>,
    s2: Vec<f64>,
    /// Scratch: band node indices, the first `n_band` valid.
    band: Vec<u32>,
    n_band: usize,
}

/// A node with block_axis·ω > sin(h) + this is in front of every lane, < −(sin(h) + this) behind
/// every lane: the same margin as the cell tests (see [`walk`]), far above the f32 rounding of the
/// test and of the kernel's cosines, so the split agrees with the kernel's own max(0, c) and c > 0.
const NODE_MARGIN: f32 = 1e-5;

/// The leaf pass of one block (`L` lanes): each node of the straddling leaves is classified against
/// the block cone, `L` nodes at a time. In front: its v, v ω, v ωωᵀ go to the block's moments (f32
/// within a range of ≤ [`MAX_RANGE`] nodes, then f64), O(1) per node instead of O(L). Behind:
/// dropped. Only the band within the block's own half-angle of its horizon is summed lane by lane,
/// with the exact method's f32 cosine (same operations, so the same max(0, c) and c > 0). Why: the
/// band is then ±h_block wide instead of ±(h_block + h_leaf).
#[cfg_attr(
    all(target_arch = "wasm32", target_feature = "simd128"),
    allow(dead_code)
)]
#[inline(always)]
fn leaf_pass<const L: usize, const S0: bool, const S2: bool, const FMA: bool>(
    job: &LeafJob,
    out: &mut LeafOut,
) {
    classify::<L, S0, S2, FMA>(job, out);
    band_pass::<L, S0, S2, FMA>(job, out);
}

/// The first half of [`leaf_pass`]: front nodes into the moments, band node indices into
/// `out.band[..out.n_band]`.
#[cfg_attr(
    all(target_arch = "wasm32", target_feature = "simd128"),
    allow(dead_code)
)]
#[inline(always)]
fn classify<const L: usize, const S0: bool, const S2: bool, const FMA: bool>(
    job: &LeafJob,
    out: &mut LeafOut,
) {
    let n = job.nodes;
    let [ax, ay, az] = job.axis;
    let thr = job.thr;
    // Sized up front: a reallocation (a call) inside the loop would keep the accumulators in memory.
    let total: usize = job.ranges.iter().map(|&(s, e)| e - s).sum();
    if out.band.len() < total + L {
        out.band.resize(total + L, 0);
    }
    let band = &mut out.band[..];
    let mut k = 0;
    // f32 within ≤ MAX_RANGE nodes per lane, then f64 lane by lane, then across lanes at the end.
    let mut a1 = [[[0.0f32; L]; 3]; 3];
    let mut a0 = [[0.0f32; L]; 3];
    let mut a2 = [[[0.0f32; L]; 6]; 3];
    let mut d1 = [[[0.0f64; L]; 3]; 3];
    let mut d0 = [[0.0f64; L]; 3];
    let mut d2 = [[[0.0f64; L]; 6]; 3];
    let mut since_flush = 0;
    let lane_f: [f32; L] = std::array::from_fn(|i| i as f32);
    for &(s, e) in job.ranges {
        // Whole chunks of L (the arrays are padded); lanes past `e` are masked off.
        let m = (e - s).div_ceil(L) * L;
        let (x, y, z) = (&n.x[s..s + m], &n.y[s..s + m], &n.z[s..s + m]);
        let (r, g, b) = (&n.r[s..s + m], &n.g[s..s + m], &n.b[s..s + m]);
        let chunks = x
            .chunks_exact(L)
            .zip(y.chunks_exact(L))
            .zip(z.chunks_exact(L))
            .zip(
                r.chunks_exact(L)
                    .zip(g.chunks_exact(L))
                    .zip(b.chunks_exact(L)),
            );
        for (c, (((xs, ys), zs), ((rs, gs), bs))) in chunks.enumerate() {
            let j0 = s + c * L;
            let cnt = (e - j0) as f32;
            since_flush += 1;
            if since_flush * L > MAX_RANGE {
                since_flush = 1;
                flush::<L, S0, S2>(&mut a0, &mut a1, &mut a2, &mut d0, &mut d1, &mut d2);
            }
            let mut bits = 0u32;
            for i in 0..L {
                let d = fmadd::<FMA>(ax, xs[i], fmadd::<FMA>(ay, ys[i], az * zs[i]));
                let ok = lane_f[i] < cnt;
                let front = ok && d > thr;
                bits |= ((ok && d <= thr && d >= -thr) as u32) << i;
                let v = [rs[i], gs[i], bs[i]].map(|v| if front { v } else { 0.0 });
                for ch in 0..3 {
                    a1[ch][0][i] = fmadd::<FMA>(v[ch], xs[i], a1[ch][0][i]);
                    a1[ch][1][i] = fmadd::<FMA>(v[ch], ys[i], a1[ch][1][i]);
                    a1[ch][2][i] = fmadd::<FMA>(v[ch], zs[i], a1[ch][2][i]);
                    if S0 {
                        a0[ch][i] += v[ch];
                    }
                    if S2 {
                        let (vx, vy) = (v[ch] * xs[i], v[ch] * ys[i]);
                        a2[ch][0][i] = fmadd::<FMA>(vx, xs[i], a2[ch][0][i]);
                        a2[ch][1][i] = fmadd::<FMA>(vy, ys[i], a2[ch][1][i]);
                        a2[ch][2][i] = fmadd::<FMA>(v[ch] * zs[i], zs[i], a2[ch][2][i]);
                        a2[ch][3][i] = fmadd::<FMA>(vx, ys[i], a2[ch][3][i]);
                        a2[ch][4][i] = fmadd::<FMA>(vx, zs[i], a2[ch][4][i]);
                        a2[ch][5][i] = fmadd::<FMA>(vy, zs[i], a2[ch][5][i]);
                    }
                }
            }
            // Branch-free compaction: every lane is written, the count advances on band lanes
            // (a bit-scan loop mispredicts; the buffer has L spare slots).
            for i in 0..L {
                band[k] = (j0 + i) as u32;
                k += (bits >> i) as usize & 1;
            }
        }
    }
    flush::<L, S0, S2>(&mut a0, &mut a1, &mut a2, &mut d0, &mut d1, &mut d2);
    for ch in 0..3 {
        for c in 0..3 {
            out.m1[ch][c] += d1[ch][c].iter().sum::<f64>();
        }
        if S0 {
            out.m0[ch] += d0[ch].iter().sum::<f64>();
        }
        if S2 {
            for c in 0..6 {
                out.m2[ch][c] += d2[ch][c].iter().sum::<f64>();
            }
        }
    }
    out.n_band = k;
}

/// The second half of [`leaf_pass`]: the band nodes `out.band[..out.n_band]` summed lane by lane.
#[cfg_attr(
    all(target_arch = "wasm32", target_feature = "simd128"),
    allow(dead_code)
)]
#[inline(always)]
fn band_pass<const L: usize, const S0: bool, const S2: bool, const FMA: bool>(
    job: &LeafJob,
    out: &mut LeafOut,
) {
    let n = job.nodes;
    let k = out.n_band;
    // The band, lane by lane: two nodes per step into separate accumulators (as the kernel).
    let band = &out.band[..k];
    let len = n.x.len();
    // Band indices increase (sorted, disjoint ranges), so the last bounds them all.
    debug_assert!(band.windows(2).all(|w| w[0] < w[1]));
    assert!(
        [&n.y, &n.z, &n.r, &n.g, &n.b]
            .iter()
            .all(|v| v.len() == len)
            && band.last().is_none_or(|&j| (j as usize) < len),
        "band index out of range"
    );
    let ox: [f32; L] = job.ox.try_into().expect("lane count");
    let oy: [f32; L] = job.oy.try_into().expect("lane count");
    let oz: [f32; L] = job.oz.try_into().expect("lane count");
    let mut irr64 = [[0.0f64; L]; 3];
    let mut s064 = [[0.0f64; L]; 3];
    let mut s264 = [[0.0f64; L]; 3];
    // One node into one set of accumulators.
    #[inline(always)]
    fn one<const L: usize, const S0: bool, const S2: bool, const FMA: bool>(
        n: &SoaNodes,
        j: usize,
        o: (&[f32; L], &[f32; L], &[f32; L]),
        irr: &mut [[f32; L]; 3],
        s0: &mut [[f32; L]; 3],
        s2: &mut [[f32; L]; 3],
    ) {
        // SAFETY: every band index is below the arrays' common length (asserted above).
        let (wx, wy, wz, v) = unsafe {
            (
                *n.x.get_unchecked(j),
                *n.y.get_unchecked(j),
                *n.z.get_unchecked(j),
                [
                    *n.r.get_unchecked(j),
                    *n.g.get_unchecked(j),
                    *n.b.get_unchecked(j),
                ],
            )
        };
        for l in 0..L {
            let c = fmadd::<FMA>(o.0[l], wx, fmadd::<FMA>(o.1[l], wy, o.2[l] * wz));
            let pos = c > 0.0;
            let cp = if pos { c } else { 0.0 };
            for ch in 0..3 {
                irr[ch][l] = fmadd::<FMA>(cp, v[ch], irr[ch][l]);
                if S0 {
                    s0[ch][l] += if pos { v[ch] } else { 0.0 };
                }
                if S2 {
                    s2[ch][l] = fmadd::<FMA>(cp * cp, v[ch], s2[ch][l]);
                }
            }
        }
    }
    for chunk in band.chunks(MAX_RANGE) {
        let (mut ia, mut ib) = ([[0.0f32; L]; 3], [[0.0f32; L]; 3]);
        let (mut za, mut zb) = ([[0.0f32; L]; 3], [[0.0f32; L]; 3]);
        let (mut qa, mut qb) = ([[0.0f32; L]; 3], [[0.0f32; L]; 3]);
        let o = (&ox, &oy, &oz);
        let mut it = chunk.chunks_exact(2);
        for p in &mut it {
            one::<L, S0, S2, FMA>(n, p[0] as usize, o, &mut ia, &mut za, &mut qa);
            one::<L, S0, S2, FMA>(n, p[1] as usize, o, &mut ib, &mut zb, &mut qb);
        }
        if let [j] = it.remainder() {
            one::<L, S0, S2, FMA>(n, *j as usize, o, &mut ib, &mut zb, &mut qb);
        }
        for ch in 0..3 {
            for l in 0..L {
                irr64[ch][l] += ia[ch][l] as f64 + ib[ch][l] as f64;
                if S0 {
                    s064[ch][l] += za[ch][l] as f64 + zb[ch][l] as f64;
                }
                if S2 {
                    s264[ch][l] += qa[ch][l] as f64 + qb[ch][l] as f64;
                }
            }
        }
    }
    for ch in 0..3 {
        for l in 0..L {
            out.irr[ch * L + l] = irr64[ch][l];
            out.s0[ch * L + l] = s064[ch][l];
            out.s2[ch * L + l] = s264[ch][l];
        }
    }
}

/// Adds the f32 lane accumulators of [`leaf_pass`] into its f64 ones and clears them.
#[cfg_attr(
    all(target_arch = "wasm32", target_feature = "simd128"),
    allow(dead_code)
)]
#[inline(always)]
#[allow(clippy::type_complexity)]
fn flush<const L: usize, const S0: bool, const S2: bool>(
    a0: &mut [[f32; L]; 3],
    a1: &mut [[[f32; L]; 3]; 3],
    a2: &mut [[[f32; L]; 6]; 3],
    d0: &mut [[f64; L]; 3],
    d1: &mut [[[f64; L]; 3]; 3],
    d2: &mut [[[f64; L]; 6]; 3],
) {
    for ch in 0..3 {
        for l in 0..L {
            for c in 0..3 {
                d1[ch][c][l] += a1[ch][c][l] as f64;
                a1[ch][c][l] = 0.0;
            }
            if S0 {
                d0[ch][l] += a0[ch][l] as f64;
                a0[ch][l] = 0.0;
            }
            if S2 {
                for c in 0..6 {
                    d2[ch][c][l] += a2[ch][c][l] as f64;
                    a2[ch][c][l] = 0.0;
                }
            }
        }
    }
}

#[cfg_attr(
    all(target_arch = "wasm32", target_feature = "simd128"),
    allow(unused_macros)
)]
macro_rules! dispatch_leaf {
    ($lanes:literal, $fma:literal, $s0:expr, $s2:expr, $job:expr, $out:expr) => {
        match ($s0, $s2) {
            (false, false) => leaf_pass::<$lanes, false, false, $fma>($job, $out),
            (true, false) => leaf_pass::<$lanes, true, false, $fma>($job, $out),
            (false, true) => leaf_pass::<$lanes, false, true, $fma>($job, $out),
            (true, true) => leaf_pass::<$lanes, true, true, $fma>($job, $out),
        }
    };
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma,popcnt")]
unsafe fn leaf_pass_avx512(s0: bool, s2: bool, job: &LeafJob, out: &mut LeafOut) {
    // SAFETY: this function's target features include the callee's.
    unsafe {
        match (s0, s2) {
            (false, false) => classify_avx512::<false, false>(job, out),
            (true, false) => classify_avx512::<true, false>(job, out),
            (false, true) => classify_avx512::<false, true>(job, out),
            (true, true) => classify_avx512::<true, true>(job, out),
        }
    }
    match (s0, s2) {
        (false, false) => band_pass::<16, false, false, true>(job, out),
        (true, false) => band_pass::<16, true, false, true>(job, out),
        (false, true) => band_pass::<16, false, true, true>(job, out),
        (true, true) => band_pass::<16, true, true, true>(job, out),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn leaf_pass_avx2(s0: bool, s2: bool, job: &LeafJob, out: &mut LeafOut) {
    // SAFETY: this function's target features are the callee's.
    unsafe {
        match (s0, s2) {
            (false, false) => classify_x86::<1, false, false>(job, out),
            (true, false) => classify_x86::<1, true, false>(job, out),
            (false, true) => classify_x86::<1, false, true>(job, out),
            (true, true) => classify_x86::<1, true, true>(job, out),
        }
    }
    match (s0, s2) {
        (false, false) => band_pass::<8, false, false, true>(job, out),
        (true, false) => band_pass::<8, true, false, true>(job, out),
        (false, true) => band_pass::<8, false, true, true>(job, out),
        (true, true) => band_pass::<8, true, true, true>(job, out),
    }
}

/// [`leaf_pass`] with the generic classifier: the oracle of [`classify_x86`].
#[cfg(all(test, target_arch = "x86_64"))]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
unsafe fn leaf_pass_avx512_generic(s0: bool, s2: bool, job: &LeafJob, out: &mut LeafOut) {
    dispatch_leaf!(16, true, s0, s2, job, out)
}

/// As [`leaf_pass_avx512_generic`], 8 lanes.
#[cfg(all(test, target_arch = "x86_64"))]
#[target_feature(enable = "avx2,fma")]
unsafe fn leaf_pass_avx2_generic(s0: bool, s2: bool, job: &LeafJob, out: &mut LeafOut) {
    dispatch_leaf!(8, true, s0, s2, job, out)
}

/// Band index offsets of each 8-lane mask: row m lists the set bits of m, then zeros.
#[cfg(target_arch = "x86_64")]
static COMPACT: [[u32; 8]; 256] = {
    let mut t = [[0u32; 8]; 256];
    let mut m = 0;
    while m < 256 {
        let (mut i, mut k) = (0, 0);
        while i < 8 {
            if m >> i & 1 == 1 {
                t[m][k] = i as u32;
                k += 1;
            }
            i += 1;
        }
        m += 1;
    }
    t
};

/// [`classify`] for `8·H` lanes in AVX2 intrinsics (AVX-512 CPUs use [`classify_avx512`]): a
/// compare and `movemask` give each 8 lanes' bits, and the band indices
/// are compacted by one table row and one 8-wide store. LLVM had built the generic version's mask
/// by a horizontal reduction and compacted lane by lane: 70 % of the leaf pass. The same operations
/// in the same order as `classify::<{8·H}, S0, S2, true>`, so the same sums bit for bit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn classify_x86<const H: usize, const S0: bool, const S2: bool>(
    job: &LeafJob,
    out: &mut LeafOut,
) {
    use std::arch::x86_64::*;
    let l = 8 * H;
    let n = job.nodes;
    let total: usize = job.ranges.iter().map(|&(s, e)| e - s).sum();
    if out.band.len() < total + l {
        out.band.resize(total + l, 0);
    }
    let len = n.x.len();
    assert!(
        [&n.y, &n.z, &n.r, &n.g, &n.b]
            .iter()
            .all(|v| v.len() == len)
            && job
                .ranges
                .iter()
                .all(|&(s, e)| s <= e && s + (e - s).div_ceil(l) * l <= len),
        "node range out of the padded arrays"
    );
    let band = out.band.as_mut_ptr();
    let mut k = 0usize;
    let z = _mm256_setzero_ps();
    let mut a0 = [[z; H]; 3];
    let mut a1 = [[[z; H]; 3]; 3];
    let mut a2 = [[[z; H]; 6]; 3];
    // f64 accumulators per lane: two of 4 per 8 lanes.
    let zd = _mm256_setzero_pd();
    let mut d0 = [[[zd; 2]; H]; 3];
    let mut d1 = [[[[zd; 2]; H]; 3]; 3];
    let mut d2 = [[[[zd; 2]; H]; 6]; 3];
    #[inline(always)]
    fn fl<const H: usize>(a: &mut [__m256; H], d: &mut [[__m256d; 2]; H]) {
        for h in 0..H {
            // SAFETY: only called from `classify_x86`, whose CPU has AVX.
            unsafe {
                let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(a[h]));
                let hi = _mm256_cvtps_pd(_mm256_extractf128_ps(a[h], 1));
                d[h][0] = _mm256_add_pd(d[h][0], lo);
                d[h][1] = _mm256_add_pd(d[h][1], hi);
                a[h] = _mm256_setzero_ps();
            }
        }
    }
    macro_rules! flush_all {
        () => {
            for ch in 0..3 {
                for c in 0..3 {
                    fl(&mut a1[ch][c], &mut d1[ch][c]);
                }
                if S0 {
                    fl(&mut a0[ch], &mut d0[ch]);
                }
                if S2 {
                    for c in 0..6 {
                        fl(&mut a2[ch][c], &mut d2[ch][c]);
                    }
                }
            }
        };
    }
    let (ax, ay, az) = (
        _mm256_set1_ps(job.axis[0]),
        _mm256_set1_ps(job.axis[1]),
        _mm256_set1_ps(job.axis[2]),
    );
    let thr = _mm256_set1_ps(job.thr);
    let nthr = _mm256_set1_ps(-job.thr);
    let iota = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
    let mut since_flush = 0;
    // Pointers in locals: the band store could alias the vectors' fields, which were reloaded
    // from memory on every chunk.
    let (px, py, pz) = (n.x.as_ptr(), n.y.as_ptr(), n.z.as_ptr());
    let (pr, pg, pb) = (n.r.as_ptr(), n.g.as_ptr(), n.b.as_ptr());
    let table = COMPACT.as_ptr() as *const __m256i;
    for &(s, e) in job.ranges {
        let mut j0 = s;
        while j0 < e {
            since_flush += 1;
            if since_flush * l > MAX_RANGE {
                since_flush = 1;
                flush_all!();
            }
            for h in 0..H {
                let j = j0 + 8 * h;
                // Lanes past `e` masked off, as the generic `lane < cnt` (an f32 compare).
                let cnt = _mm256_set1_ps(e.saturating_sub(j) as f32);
                // SAFETY: j + 8 ≤ the padded length (asserted above); the table has 256 rows.
                let (x, y, zz, r, g, b) = unsafe {
                    (
                        _mm256_loadu_ps(px.add(j)),
                        _mm256_loadu_ps(py.add(j)),
                        _mm256_loadu_ps(pz.add(j)),
                        _mm256_loadu_ps(pr.add(j)),
                        _mm256_loadu_ps(pg.add(j)),
                        _mm256_loadu_ps(pb.add(j)),
                    )
                };
                let ok = _mm256_cmp_ps::<_CMP_LT_OQ>(iota, cnt);
                let d = _mm256_fmadd_ps(ax, x, _mm256_fmadd_ps(ay, y, _mm256_mul_ps(az, zz)));
                let front = _mm256_and_ps(ok, _mm256_cmp_ps::<_CMP_GT_OQ>(d, thr));
                let inband = _mm256_and_ps(
                    ok,
                    _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_LE_OQ>(d, thr),
                        _mm256_cmp_ps::<_CMP_GE_OQ>(d, nthr),
                    ),
                );
                let v = [
                    _mm256_and_ps(front, r),
                    _mm256_and_ps(front, g),
                    _mm256_and_ps(front, b),
                ];
                for ch in 0..3 {
                    a1[ch][0][h] = _mm256_fmadd_ps(v[ch], x, a1[ch][0][h]);
                    a1[ch][1][h] = _mm256_fmadd_ps(v[ch], y, a1[ch][1][h]);
                    a1[ch][2][h] = _mm256_fmadd_ps(v[ch], zz, a1[ch][2][h]);
                    if S0 {
                        a0[ch][h] = _mm256_add_ps(a0[ch][h], v[ch]);
                    }
                    if S2 {
                        let (vx, vy) = (_mm256_mul_ps(v[ch], x), _mm256_mul_ps(v[ch], y));
                        a2[ch][0][h] = _mm256_fmadd_ps(vx, x, a2[ch][0][h]);
                        a2[ch][1][h] = _mm256_fmadd_ps(vy, y, a2[ch][1][h]);
                        a2[ch][2][h] = _mm256_fmadd_ps(_mm256_mul_ps(v[ch], zz), zz, a2[ch][2][h]);
                        a2[ch][3][h] = _mm256_fmadd_ps(vx, y, a2[ch][3][h]);
                        a2[ch][4][h] = _mm256_fmadd_ps(vx, zz, a2[ch][4][h]);
                        a2[ch][5][h] = _mm256_fmadd_ps(vy, zz, a2[ch][5][h]);
                    }
                }
                let m = _mm256_movemask_ps(inband) as usize;
                // SAFETY: m < 256; k + 8 ≤ total + l ≤ band.len() (a whole row is stored, the
                // count advances by the row's set bits).
                unsafe {
                    let idx = _mm256_add_epi32(
                        _mm256_set1_epi32(j as i32),
                        _mm256_loadu_si256(table.add(m)),
                    );
                    _mm256_storeu_si256(band.add(k) as *mut __m256i, idx);
                }
                k += m.count_ones() as usize;
            }
            j0 += l;
        }
    }
    flush_all!();
    // Lane order as the generic code's sum: lanes 0..8·H.
    let lanes = |d: &[[__m256d; 2]; H]| -> f64 {
        let mut t = [0.0f64; 16];
        for h in 0..H {
            // SAFETY: 8·h + 8 ≤ 16.
            unsafe {
                _mm256_storeu_pd(t.as_mut_ptr().add(8 * h), d[h][0]);
                _mm256_storeu_pd(t.as_mut_ptr().add(8 * h + 4), d[h][1]);
            }
        }
        t[..8 * H].iter().sum::<f64>()
    };
    for ch in 0..3 {
        for c in 0..3 {
            out.m1[ch][c] += lanes(&d1[ch][c]);
        }
        if S0 {
            out.m0[ch] += lanes(&d0[ch]);
        }
        if S2 {
            for c in 0..6 {
                out.m2[ch][c] += lanes(&d2[ch][c]);
            }
        }
    }
    out.n_band = k;
}

/// [`classify`] for 16 lanes in AVX-512 intrinsics: one compare gives the 16-lane masks, the
/// band indices are compacted by `vpcompressd` (register form, then one full store: the memory
/// form is microcoded on Intel cores), the front nodes' radiance masked by a zeroing move. The
/// same operations in the same order as `classify::<16, S0, S2, true>`, so the same sums bit for
/// bit. Why: the AVX2 version (two 8-lane halves) was half of the leaf pass.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma,popcnt")]
unsafe fn classify_avx512<const S0: bool, const S2: bool>(job: &LeafJob, out: &mut LeafOut) {
    use std::arch::x86_64::*;
    const L: usize = 16;
    let n = job.nodes;
    let total: usize = job.ranges.iter().map(|&(s, e)| e - s).sum();
    if out.band.len() < total + L {
        out.band.resize(total + L, 0);
    }
    let len = n.x.len();
    assert!(
        [&n.y, &n.z, &n.r, &n.g, &n.b]
            .iter()
            .all(|v| v.len() == len)
            && job
                .ranges
                .iter()
                .all(|&(s, e)| s <= e && s + (e - s).div_ceil(L) * L <= len),
        "node range out of the padded arrays"
    );
    let band = out.band.as_mut_ptr();
    let mut k = 0usize;
    let z = _mm512_setzero_ps();
    let mut a0 = [z; 3];
    let mut a1 = [[z; 3]; 3];
    let mut a2 = [[z; 6]; 3];
    // f64 accumulators: lanes 0..8 and 8..16.
    let zd = _mm512_setzero_pd();
    let mut d0 = [[zd; 2]; 3];
    let mut d1 = [[[zd; 2]; 3]; 3];
    let mut d2 = [[[zd; 2]; 6]; 3];
    #[inline(always)]
    fn fl(a: &mut __m512, d: &mut [__m512d; 2]) {
        // SAFETY: only called from `classify_avx512`, whose CPU has AVX-512F.
        unsafe {
            let lo = _mm512_cvtps_pd(_mm512_castps512_ps256(*a));
            let hi = _mm512_cvtps_pd(_mm256_castpd_ps(_mm512_extractf64x4_pd(
                _mm512_castps_pd(*a),
                1,
            )));
            d[0] = _mm512_add_pd(d[0], lo);
            d[1] = _mm512_add_pd(d[1], hi);
            *a = _mm512_setzero_ps();
        }
    }
    macro_rules! flush_all {
        () => {
            for ch in 0..3 {
                for c in 0..3 {
                    fl(&mut a1[ch][c], &mut d1[ch][c]);
                }
                if S0 {
                    fl(&mut a0[ch], &mut d0[ch]);
                }
                if S2 {
                    for c in 0..6 {
                        fl(&mut a2[ch][c], &mut d2[ch][c]);
                    }
                }
            }
        };
    }
    let (ax, ay, az) = (
        _mm512_set1_ps(job.axis[0]),
        _mm512_set1_ps(job.axis[1]),
        _mm512_set1_ps(job.axis[2]),
    );
    let thr = _mm512_set1_ps(job.thr);
    let nthr = _mm512_set1_ps(-job.thr);
    let iota_f = _mm512_setr_ps(
        0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0,
    );
    let iota_i = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let mut since_flush = 0;
    let (px, py, pz) = (n.x.as_ptr(), n.y.as_ptr(), n.z.as_ptr());
    let (pr, pg, pb) = (n.r.as_ptr(), n.g.as_ptr(), n.b.as_ptr());
    for &(s, e) in job.ranges {
        let mut j = s;
        while j < e {
            since_flush += 1;
            if since_flush * L > MAX_RANGE {
                since_flush = 1;
                flush_all!();
            }
            let cnt = _mm512_set1_ps((e - j) as f32);
            // SAFETY: j + 16 ≤ the padded length (asserted above).
            let (x, y, zz, r, g, b) = unsafe {
                (
                    _mm512_loadu_ps(px.add(j)),
                    _mm512_loadu_ps(py.add(j)),
                    _mm512_loadu_ps(pz.add(j)),
                    _mm512_loadu_ps(pr.add(j)),
                    _mm512_loadu_ps(pg.add(j)),
                    _mm512_loadu_ps(pb.add(j)),
                )
            };
            let ok = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(iota_f, cnt);
            let d = _mm512_fmadd_ps(ax, x, _mm512_fmadd_ps(ay, y, _mm512_mul_ps(az, zz)));
            let front = ok & _mm512_cmp_ps_mask::<_CMP_GT_OQ>(d, thr);
            let inband = ok
                & _mm512_cmp_ps_mask::<_CMP_LE_OQ>(d, thr)
                & _mm512_cmp_ps_mask::<_CMP_GE_OQ>(d, nthr);
            let v = [
                _mm512_maskz_mov_ps(front, r),
                _mm512_maskz_mov_ps(front, g),
                _mm512_maskz_mov_ps(front, b),
            ];
            for ch in 0..3 {
                a1[ch][0] = _mm512_fmadd_ps(v[ch], x, a1[ch][0]);
                a1[ch][1] = _mm512_fmadd_ps(v[ch], y, a1[ch][1]);
                a1[ch][2] = _mm512_fmadd_ps(v[ch], zz, a1[ch][2]);
                if S0 {
                    a0[ch] = _mm512_add_ps(a0[ch], v[ch]);
                }
                if S2 {
                    let (vx, vy) = (_mm512_mul_ps(v[ch], x), _mm512_mul_ps(v[ch], y));
                    a2[ch][0] = _mm512_fmadd_ps(vx, x, a2[ch][0]);
                    a2[ch][1] = _mm512_fmadd_ps(vy, y, a2[ch][1]);
                    a2[ch][2] = _mm512_fmadd_ps(_mm512_mul_ps(v[ch], zz), zz, a2[ch][2]);
                    a2[ch][3] = _mm512_fmadd_ps(vx, y, a2[ch][3]);
                    a2[ch][4] = _mm512_fmadd_ps(vx, zz, a2[ch][4]);
                    a2[ch][5] = _mm512_fmadd_ps(vy, zz, a2[ch][5]);
                }
            }
            let idx = _mm512_maskz_compress_epi32(
                inband,
                _mm512_add_epi32(_mm512_set1_epi32(j as i32), iota_i),
            );
            // SAFETY: k + 16 ≤ total + 16 ≤ band.len() (a whole vector is stored, the count
            // advances by the mask's set bits).
            unsafe { _mm512_storeu_si512(band.add(k) as *mut __m512i, idx) };
            k += inband.count_ones() as usize;
            j += L;
        }
    }
    flush_all!();
    // Lane order as the generic code's sum: lanes 0..16.
    let lanes = |d: &[__m512d; 2]| -> f64 {
        let mut t = [0.0f64; 16];
        // SAFETY: two stores of 8 into 16.
        unsafe {
            _mm512_storeu_pd(t.as_mut_ptr(), d[0]);
            _mm512_storeu_pd(t.as_mut_ptr().add(8), d[1]);
        }
        t.iter().sum::<f64>()
    };
    for ch in 0..3 {
        for c in 0..3 {
            out.m1[ch][c] += lanes(&d1[ch][c]);
        }
        if S0 {
            out.m0[ch] += lanes(&d0[ch]);
        }
        if S2 {
            for c in 0..6 {
                out.m2[ch][c] += lanes(&d2[ch][c]);
            }
        }
    }
    out.n_band = k;
}

/// Band index offsets of each 4-lane mask: row m lists the set bits of m, then zeros.
#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
static COMPACT4: [[u32; 4]; 16] = {
    let mut t = [[0u32; 4]; 16];
    let mut m = 0;
    while m < 16 {
        let (mut i, mut k) = (0, 0);
        while i < 4 {
            if m >> i & 1 == 1 {
                t[m][k] = i as u32;
                k += 1;
            }
            i += 1;
        }
        m += 1;
    }
    t
};

/// [`classify`] for 4 lanes in wasm SIMD: LLVM left the generic version scalar on wasm32 (lane by
/// lane compares and compaction). A compare and `bitmask` give the band bits, one table row and
/// one v128 store the band indices. The same operations in the same order as
/// `classify::<4, S0, S2, false>` (no FMA), so the same sums bit for bit.
#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
fn classify_wasm<const S0: bool, const S2: bool>(job: &LeafJob, out: &mut LeafOut) {
    use core::arch::wasm32::*;
    const L: usize = 4;
    let n = job.nodes;
    let total: usize = job.ranges.iter().map(|&(s, e)| e - s).sum();
    if out.band.len() < total + L {
        out.band.resize(total + L, 0);
    }
    let len = n.x.len();
    assert!(
        [&n.y, &n.z, &n.r, &n.g, &n.b]
            .iter()
            .all(|v| v.len() == len)
            && job
                .ranges
                .iter()
                .all(|&(s, e)| s <= e && s + (e - s).div_ceil(L) * L <= len),
        "node range out of the padded arrays"
    );
    let band = out.band.as_mut_ptr();
    let mut k = 0usize;
    let z = f32x4_splat(0.0);
    let mut a0 = [z; 3];
    let mut a1 = [[z; 3]; 3];
    let mut a2 = [[z; 6]; 3];
    let mut d0 = [[0.0f64; L]; 3];
    let mut d1 = [[[0.0f64; L]; 3]; 3];
    let mut d2 = [[[0.0f64; L]; 6]; 3];
    // Lane by lane into f64, as the generic `flush` (rare: once per MAX_RANGE nodes).
    #[inline(always)]
    fn fl(a: &mut v128, d: &mut [f64; 4]) {
        d[0] += f32x4_extract_lane::<0>(*a) as f64;
        d[1] += f32x4_extract_lane::<1>(*a) as f64;
        d[2] += f32x4_extract_lane::<2>(*a) as f64;
        d[3] += f32x4_extract_lane::<3>(*a) as f64;
        *a = f32x4_splat(0.0);
    }
    macro_rules! flush_all {
        () => {
            for ch in 0..3 {
                for c in 0..3 {
                    fl(&mut a1[ch][c], &mut d1[ch][c]);
                }
                if S0 {
                    fl(&mut a0[ch], &mut d0[ch]);
                }
                if S2 {
                    for c in 0..6 {
                        fl(&mut a2[ch][c], &mut d2[ch][c]);
                    }
                }
            }
        };
    }
    let (ax, ay, az) = (
        f32x4_splat(job.axis[0]),
        f32x4_splat(job.axis[1]),
        f32x4_splat(job.axis[2]),
    );
    let thr = f32x4_splat(job.thr);
    let iota = f32x4(0.0, 1.0, 2.0, 3.0);
    let mut since_flush = 0;
    let (px, py, pz) = (n.x.as_ptr(), n.y.as_ptr(), n.z.as_ptr());
    let (pr, pg, pb) = (n.r.as_ptr(), n.g.as_ptr(), n.b.as_ptr());
    let table = COMPACT4.as_ptr() as *const v128;
    let pv = [pr, pg, pb];
    // One chunk of 4 nodes at `j`; `$tail`: lanes past `e` masked off, as the generic `lane <
    // cnt` (an f32 compare); whole chunks skip the mask (the generic test is true there).
    macro_rules! chunk {
        ($j:expr, $e:expr, $tail:expr) => {{
            let j: usize = $j;
            since_flush += 1;
            if since_flush * L > MAX_RANGE {
                since_flush = 1;
                flush_all!();
            }
            // SAFETY: j + 4 ≤ the padded length (asserted above).
            let (x, y, zz) = unsafe {
                (
                    v128_load(px.add(j) as *const v128),
                    v128_load(py.add(j) as *const v128),
                    v128_load(pz.add(j) as *const v128),
                )
            };
            // ax x + (ay y + az z), unfused as the generic code without FMA.
            let d = f32x4_add(
                f32x4_mul(ax, x),
                f32x4_add(f32x4_mul(ay, y), f32x4_mul(az, zz)),
            );
            let mut front = f32x4_gt(d, thr);
            // |d| ≤ thr ⟺ −thr ≤ d ≤ thr (both false for NaN).
            let mut inband = f32x4_le(f32x4_abs(d), thr);
            if $tail {
                let ok = f32x4_lt(iota, f32x4_splat(($e - j) as f32));
                front = v128_and(ok, front);
                inband = v128_and(ok, inband);
            }
            for ch in 0..3 {
                // SAFETY: as above.
                let v = v128_and(front, unsafe { v128_load(pv[ch].add(j) as *const v128) });
                a1[ch][0] = f32x4_add(f32x4_mul(v, x), a1[ch][0]);
                a1[ch][1] = f32x4_add(f32x4_mul(v, y), a1[ch][1]);
                a1[ch][2] = f32x4_add(f32x4_mul(v, zz), a1[ch][2]);
                if S0 {
                    a0[ch] = f32x4_add(a0[ch], v);
                }
                if S2 {
                    let (vx, vy) = (f32x4_mul(v, x), f32x4_mul(v, y));
                    a2[ch][0] = f32x4_add(f32x4_mul(vx, x), a2[ch][0]);
                    a2[ch][1] = f32x4_add(f32x4_mul(vy, y), a2[ch][1]);
                    a2[ch][2] = f32x4_add(f32x4_mul(f32x4_mul(v, zz), zz), a2[ch][2]);
                    a2[ch][3] = f32x4_add(f32x4_mul(vx, y), a2[ch][3]);
                    a2[ch][4] = f32x4_add(f32x4_mul(vx, zz), a2[ch][4]);
                    a2[ch][5] = f32x4_add(f32x4_mul(vy, zz), a2[ch][5]);
                }
            }
            let m = i32x4_bitmask(inband) as usize;
            // SAFETY: m < 16 (the table's rows); k + 4 ≤ total + 4 ≤ band.len() (a whole row is
            // stored, the count advances by the row's set bits).
            unsafe {
                let idx = i32x4_add(u32x4_splat(j as u32), v128_load(table.add(m)));
                v128_store(band.add(k) as *mut v128, idx);
            }
            k += m.count_ones() as usize;
        }};
    }
    for &(s, e) in job.ranges {
        let full = s + (e - s) / L * L;
        let mut j = s;
        while j < full {
            chunk!(j, e, false);
            j += L;
        }
        if j < e {
            chunk!(j, e, true);
        }
    }
    flush_all!();
    for ch in 0..3 {
        for c in 0..3 {
            out.m1[ch][c] += d1[ch][c].iter().sum::<f64>();
        }
        if S0 {
            out.m0[ch] += d0[ch].iter().sum::<f64>();
        }
        if S2 {
            for c in 0..6 {
                out.m2[ch][c] += d2[ch][c].iter().sum::<f64>();
            }
        }
    }
    out.n_band = k;
}

/// [`band_pass`] for 4 lanes in wasm SIMD (LLVM left the generic one scalar there): per node one
/// v128 of the 4 lanes' cosines. The same operations in the same order as
/// `band_pass::<4, S0, S2, false>`.
#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
fn band_pass_wasm<const S0: bool, const S2: bool>(job: &LeafJob, out: &mut LeafOut) {
    use core::arch::wasm32::*;
    let n = job.nodes;
    let band = &out.band[..out.n_band];
    let len = n.x.len();
    assert!(
        [&n.y, &n.z, &n.r, &n.g, &n.b]
            .iter()
            .all(|v| v.len() == len)
            && band.iter().all(|&j| (j as usize) < len)
            && job.ox.len() == 4
            && job.oy.len() == 4
            && job.oz.len() == 4,
        "band index out of range"
    );
    let ld = |v: &[f32]| f32x4(v[0], v[1], v[2], v[3]);
    let (ox, oy, oz) = (ld(job.ox), ld(job.oy), ld(job.oz));
    let zero = f32x4_splat(0.0);
    let hi = |v: v128| i32x4_shuffle::<2, 3, 0, 1>(v, v);
    let (px, py, pz) = (n.x.as_ptr(), n.y.as_ptr(), n.z.as_ptr());
    let (pr, pg, pb) = (n.r.as_ptr(), n.g.as_ptr(), n.b.as_ptr());
    // f64 per lane: [lo, hi] of each channel.
    let mut irr64 = [[f64x2_splat(0.0); 2]; 3];
    let mut s064 = [[f64x2_splat(0.0); 2]; 3];
    let mut s264 = [[f64x2_splat(0.0); 2]; 3];
    #[inline(always)]
    fn one<const S0: bool, const S2: bool>(
        p: [*const f32; 6],
        j: usize,
        o: (v128, v128, v128),
        irr: &mut [v128; 3],
        s0: &mut [v128; 3],
        s2: &mut [v128; 3],
    ) {
        // SAFETY: every band index is below the arrays' common length (asserted above).
        let (wx, wy, wz, v) = unsafe {
            (
                *p[0].add(j),
                *p[1].add(j),
                *p[2].add(j),
                [*p[3].add(j), *p[4].add(j), *p[5].add(j)],
            )
        };
        let c = f32x4_add(
            f32x4_mul(o.0, f32x4_splat(wx)),
            f32x4_add(
                f32x4_mul(o.1, f32x4_splat(wy)),
                f32x4_mul(o.2, f32x4_splat(wz)),
            ),
        );
        let zero = f32x4_splat(0.0);
        let pos = f32x4_gt(c, zero);
        // pmax(0, c) = 0 < c ? c : 0, the generic `if c > 0.0 { c } else { 0.0 }`.
        let cp = f32x4_pmax(zero, c);
        for ch in 0..3 {
            let vv = f32x4_splat(v[ch]);
            irr[ch] = f32x4_add(f32x4_mul(cp, vv), irr[ch]);
            if S0 {
                s0[ch] = f32x4_add(s0[ch], v128_and(pos, vv));
            }
            if S2 {
                s2[ch] = f32x4_add(f32x4_mul(f32x4_mul(cp, cp), vv), s2[ch]);
            }
        }
    }
    let p = [px, py, pz, pr, pg, pb];
    let o = (ox, oy, oz);
    let wide = |a: v128, b: v128, d: &mut [v128; 2]| {
        d[0] = f64x2_add(
            d[0],
            f64x2_add(f64x2_promote_low_f32x4(a), f64x2_promote_low_f32x4(b)),
        );
        d[1] = f64x2_add(
            d[1],
            f64x2_add(
                f64x2_promote_low_f32x4(hi(a)),
                f64x2_promote_low_f32x4(hi(b)),
            ),
        );
    };
    for chunk in band.chunks(MAX_RANGE) {
        let (mut ia, mut ib) = ([zero; 3], [zero; 3]);
        let (mut za, mut zb) = ([zero; 3], [zero; 3]);
        let (mut qa, mut qb) = ([zero; 3], [zero; 3]);
        let mut it = chunk.chunks_exact(2);
        for q in &mut it {
            one::<S0, S2>(p, q[0] as usize, o, &mut ia, &mut za, &mut qa);
            one::<S0, S2>(p, q[1] as usize, o, &mut ib, &mut zb, &mut qb);
        }
        if let [j] = it.remainder() {
            one::<S0, S2>(p, *j as usize, o, &mut ib, &mut zb, &mut qb);
        }
        for ch in 0..3 {
            wide(ia[ch], ib[ch], &mut irr64[ch]);
            if S0 {
                wide(za[ch], zb[ch], &mut s064[ch]);
            }
            if S2 {
                wide(qa[ch], qb[ch], &mut s264[ch]);
            }
        }
    }
    let put = |d: &[v128; 2], o: &mut [f64]| {
        o[0] = f64x2_extract_lane::<0>(d[0]);
        o[1] = f64x2_extract_lane::<1>(d[0]);
        o[2] = f64x2_extract_lane::<0>(d[1]);
        o[3] = f64x2_extract_lane::<1>(d[1]);
    };
    for ch in 0..3 {
        put(&irr64[ch], &mut out.irr[ch * 4..ch * 4 + 4]);
        put(&s064[ch], &mut out.s0[ch * 4..ch * 4 + 4]);
        put(&s264[ch], &mut out.s2[ch * 4..ch * 4 + 4]);
    }
}

fn leaf_pass_portable(s0: bool, s2: bool, job: &LeafJob, out: &mut LeafOut) {
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    {
        match (s0, s2) {
            (false, false) => classify_wasm::<false, false>(job, out),
            (true, false) => classify_wasm::<true, false>(job, out),
            (false, true) => classify_wasm::<false, true>(job, out),
            (true, true) => classify_wasm::<true, true>(job, out),
        }
        match (s0, s2) {
            (false, false) => band_pass_wasm::<false, false>(job, out),
            (true, false) => band_pass_wasm::<true, false>(job, out),
            (false, true) => band_pass_wasm::<false, true>(job, out),
            (true, true) => band_pass_wasm::<true, true>(job, out),
        }
    }
    #[cfg(all(target_arch = "wasm32", not(target_feature = "simd128")))]
    dispatch_leaf!(4, false, s0, s2, job, out);
    #[cfg(not(target_arch = "wasm32"))]
    dispatch_leaf!(8, false, s0, s2, job, out)
}

/// Runs [`leaf_pass`] with `isa`'s lanes (`job.ox.len()` must be `isa.lanes()`).
fn run_leaf_pass(isa: Isa, s0: bool, s2: bool, job: &LeafJob, out: &mut LeafOut) {
    assert!(
        isa.supported(),
        "{} is not supported on this CPU",
        isa.name()
    );
    assert_eq!(job.ox.len(), isa.lanes(), "lane count");
    match isa {
        // SAFETY: the CPU supports the target features (checked just above).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { leaf_pass_avx512(s0, s2, job, out) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { leaf_pass_avx2(s0, s2, job, out) },
        _ => leaf_pass_portable(s0, s2, job, out),
    }
}

/// Sums of the tree lobes at every output slot of `out`. `need_s0`/`need_s2` add those lobes.
#[allow(clippy::too_many_arguments)]
pub fn sums(
    tree: &Tree,
    out: &OutputBlocks,
    need_s0: bool,
    need_s2: bool,
    isa: Isa,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<TreeSums, crate::ConvolveError> {
    // Everywhere, wasm32 included (its classifier and band pass in simd128: 1.08–1.13× at 256² to
    // 512² in node; LLVM had left the generic ones scalar, 1.8× slower than no split).
    let split = true;
    sums_with(tree, out, need_s0, need_s2, isa, split, progress, cancel)
}

/// [`sums`]; `split`: classify the nodes of straddling cells (≤ [`WALK_LEAF_NODES`]) against the
/// block cone ([`leaf_pass`]), else sum whole leaves lane by lane with the exact method's kernel.
#[allow(clippy::too_many_arguments)]
fn sums_with(
    tree: &Tree,
    out: &OutputBlocks,
    need_s0: bool,
    need_s2: bool,
    isa: Isa,
    split: bool,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<TreeSums, crate::ConvolveError> {
    let lanes = out.lanes;
    let mut shin: Vec<f32> = Vec::new();
    if need_s0 {
        shin.push(0.0);
    }
    if need_s2 {
        shin.push(2.0);
    }
    let nblocks = out.blocks.len();
    let tiles = nblocks.div_ceil(8);
    let done = AtomicUsize::new(0);
    let direct = AtomicUsize::new(0);
    let acc = |ci: usize, m0: &mut [f64; 3], m1: &mut [[f64; 3]; 3], m2: &mut [[f64; 6]; 3]| {
        for ch in 0..3 {
            for i in 0..3 {
                m1[ch][i] += tree.m1[ci][ch][i];
            }
        }
        if need_s0 {
            for ch in 0..3 {
                m0[ch] += tree.m0[ci][ch];
            }
        }
        if need_s2 {
            for ch in 0..3 {
                for i in 0..6 {
                    m2[ch][i] += tree.m2[ci][ch][i];
                }
            }
        }
    };
    let res = super::par_map_vec(tiles, |t| {
        let mut res: Vec<[[f64; 3]; 3]> = Vec::new();
        if cancel.load(Ordering::Relaxed) {
            return res;
        }
        let mut stack: Vec<u32> = Vec::new();
        let mut leaves: Vec<(usize, usize)> = Vec::new();
        let mut ranges: Vec<(usize, usize)> = Vec::new();
        let (mut ox, mut oy, mut oz) = (vec![0f32; lanes], vec![0f32; lanes], vec![0f32; lanes]);
        let mut lo = LeafOut {
            m0: [0.0; 3],
            m1: [[0.0; 3]; 3],
            m2: [[0.0; 6]; 3],
            irr: vec![0.0; 3 * lanes],
            s0: vec![0.0; 3 * lanes],
            s2: vec![0.0; 3 * lanes],
            band: Vec::new(),
            n_band: 0,
        };
        let b_end = ((t + 1) * 8).min(nblocks);
        // The tile's cells: what is decided for the cone of all its blocks is shared by them (the
        // upper levels), the rest (`frontier`) is refined per block.
        let tc = Cone::of(&out.dirs, t * 8 * lanes, b_end * lanes);
        let (tm0, tm1, tm2, frontier) = {
            let (mut m0, mut m1, mut m2) = ([0.0f64; 3], [[0.0f64; 3]; 3], [[0.0f64; 6]; 3]);
            let mut frontier: Vec<u32> = Vec::new();
            let th = tc.half_angle as f32;
            stack.clear();
            stack.extend((0..tree.n_roots as u32).rev());
            walk(
                tree,
                &mut stack,
                &tc,
                |ci| acc(ci, &mut m0, &mut m1, &mut m2),
                |ci, c| {
                    let keep = c.nchild == 0 || c.half < th;
                    if keep {
                        frontier.push(ci);
                    }
                    keep
                },
            );
            (m0, m1, m2, frontier)
        };
        for b in t * 8..b_end {
            let (mut m0, mut m1, mut m2) = (tm0, tm1, tm2);
            leaves.clear();
            stack.clear();
            stack.extend(frontier.iter().rev().copied());
            walk(
                tree,
                &mut stack,
                &out.blocks[b],
                |ci| acc(ci, &mut m0, &mut m1, &mut m2),
                |_, c| {
                    let leaf =
                        c.nchild == 0 || (split && (c.end - c.start) as usize <= WALK_LEAF_NODES);
                    if leaf {
                        leaves.push((c.start as usize, c.end as usize));
                    }
                    leaf
                },
            );
            leaves.sort_unstable();
            ranges.clear();
            for &(s, e) in &leaves {
                match ranges.last_mut() {
                    Some((rs, re)) if *re == s && e - *rs <= MAX_RANGE => *re = e,
                    _ => ranges.push((s, e)),
                }
            }
            for l in 0..lanes {
                let d = out.dirs[b * lanes + l];
                ox[l] = d.x as f32;
                oy[l] = d.y as f32;
                oz[l] = d.z as f32;
            }
            let cone = &out.blocks[b];
            let a = cone.axis.as_vec3();
            lo.m0 = m0;
            lo.m1 = m1;
            lo.m2 = m2;
            let job = LeafJob {
                nodes: &tree.soa,
                ranges: &ranges,
                axis: [a.x, a.y, a.z],
                // sin is increasing only up to π/2: beyond, nothing is in front or behind.
                thr: if cone.half_angle < std::f64::consts::FRAC_PI_2 - 1e-4 {
                    cone.half_angle.sin() as f32 + NODE_MARGIN
                } else {
                    2.0
                },
                ox: &ox,
                oy: &oy,
                oz: &oz,
            };
            if split {
                run_leaf_pass(isa, need_s0, need_s2, &job, &mut lo);
            } else {
                let mut bo = BlockOut {
                    irr: vec![0.0; 3 * lanes],
                    spec: vec![0.0; 3 * lanes * shin.len()],
                };
                if !ranges.is_empty() {
                    let job = BlockJob {
                        ox: &ox,
                        oy: &oy,
                        oz: &oz,
                        shininess: &shin,
                        ranges: &ranges,
                        nodes: &tree.soa,
                        accurate: false,
                    };
                    isa.run(&job, &mut bo);
                }
                lo.irr.copy_from_slice(&bo.irr);
                let mut k = 0;
                if need_s0 {
                    lo.s0.copy_from_slice(&bo.spec[..3 * lanes]);
                    k += 1;
                }
                if need_s2 {
                    lo.s2
                        .copy_from_slice(&bo.spec[3 * k * lanes..3 * (k + 1) * lanes]);
                }
                lo.n_band = ranges.iter().map(|&(s, e)| e - s).sum();
            }
            direct.fetch_add(lo.n_band * lanes, Ordering::Relaxed);
            let (m0, m1, m2) = (lo.m0, lo.m1, lo.m2);
            for l in 0..lanes {
                let r = out.dirs[b * lanes + l];
                let mut s = [[0.0f64; 3]; 3];
                for ch in 0..3 {
                    let m = &m1[ch];
                    s[0][ch] = lo.irr[ch * lanes + l] + r.x * m[0] + r.y * m[1] + r.z * m[2];
                    if need_s0 {
                        s[1][ch] = lo.s0[ch * lanes + l] + m0[ch];
                    }
                    if need_s2 {
                        let m = &m2[ch];
                        let q = r.x * r.x * m[0]
                            + r.y * r.y * m[1]
                            + r.z * r.z * m[2]
                            + 2.0 * (r.x * r.y * m[3] + r.x * r.z * m[4] + r.y * r.z * m[5]);
                        s[2][ch] = lo.s2[ch * lanes + l] + q;
                    }
                }
                res.push(s);
            }
        }
        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
        progress(d, tiles);
        res
    });
    if cancel.load(Ordering::Relaxed) {
        return Err(crate::ConvolveError::Cancelled);
    }
    let mut sums: Vec<[[f64; 3]; 3]> = res.into_iter().flatten().collect();
    sums.truncate(out.valid);
    Ok(TreeSums {
        sums,
        direct_nodes_per_output: direct.load(Ordering::Relaxed) as f64
            / (nblocks * lanes).max(1) as f64,
    })
}

impl Tree {
    /// Mean half-angle of the leaf cells (radians): the cap strategy's cost model widens caps by it.
    pub fn leaf_half_angle(&self) -> f64 {
        let (mut s, mut n) = (0.0, 0usize);
        for c in &self.cells {
            if c.children.is_empty() {
                s += c.half;
                n += 1;
            }
        }
        if n > 0 {
            s / n as f64
        } else {
            0.0
        }
    }
}

/// Sums of narrow Phong lobes over the input cells within angle θ_cut of each output direction, in
/// f64 (`[slot][lobe]`, unnormalised): for narrow lobes the f32 cosine's rounding alone
/// (s·6e-8 relative) would exceed the tolerance (3e-4 at s = 5000). Nodes with r·ω below `cos_cut`
/// are left out (the bound covers them); `cos_cut` ≤ 0 sums the whole hemisphere (exact).
pub fn cap_sums_f64(
    tree: &Tree,
    out: &OutputBlocks,
    shininess: &[f64],
    cos_cut: f64,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<(LobeSums, f64), crate::ConvolveError> {
    let theta_cut = cos_cut.clamp(0.0, 1.0).acos();
    let vals: Vec<[f64; 3]> = tree
        .nodes
        .radiance
        .iter()
        .zip(&tree.nodes.weights)
        .map(|(l, w)| [0, 1, 2].map(|c| l[c] as f64 * w))
        .collect();
    let chunk = 64;
    let tiles = out.valid.div_ceil(chunk);
    let done = AtomicUsize::new(0);
    let visited = AtomicUsize::new(0);
    let res = super::par_map_vec(tiles, |t| {
        let mut res = Vec::new();
        if cancel.load(Ordering::Relaxed) {
            return res;
        }
        let mut stack = Vec::new();
        let mut seen = 0usize;
        for o in t * chunk..((t + 1) * chunk).min(out.valid) {
            let r = out.dirs[o];
            let mut acc = vec![[0.0f64; 3]; shininess.len()];
            stack.clear();
            stack.extend(tree.roots.iter().rev().copied());
            while let Some(ci) = stack.pop() {
                let c = &tree.cells[ci];
                let reach = theta_cut + c.half;
                if reach < std::f64::consts::PI && c.axis.dot(r) < reach.cos() - 1e-12 {
                    continue;
                }
                if !c.children.is_empty() {
                    stack.extend(c.children.iter().rev().copied());
                    continue;
                }
                for j in c.start..c.end {
                    let cs = r.dot(tree.nodes.dirs[j]);
                    if cs <= 0.0 || cs < cos_cut {
                        continue;
                    }
                    seen += 1;
                    let lc = cs.ln();
                    let v = vals[j];
                    for (a, &s) in acc.iter_mut().zip(shininess) {
                        let p = if s == 0.0 { 1.0 } else { (s * lc).exp() };
                        for ch in 0..3 {
                            a[ch] += v[ch] * p;
                        }
                    }
                }
            }
            res.push(acc);
        }
        visited.fetch_add(seen, Ordering::Relaxed);
        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
        progress(d, tiles);
        res
    });
    if cancel.load(Ordering::Relaxed) {
        return Err(crate::ConvolveError::Cancelled);
    }
    let sums: Vec<Vec<[f64; 3]>> = res.into_iter().flatten().collect();
    let per_output = visited.load(Ordering::Relaxed) as f64 / out.valid.max(1) as f64;
    Ok((sums, per_output))
}

#[cfg(test)]
mod tests {
    use super::*;
    use envlight_core::MapShape;

    /// Irradiance, s = 0 and s = 2 of every output slot of `out`, in f64 from the tree's own nodes.
    fn reference(tree: &Tree, out: &OutputBlocks) -> Vec<[[f64; 3]; 3]> {
        let n = &tree.nodes;
        out.dirs[..out.valid]
            .iter()
            .map(|&r| {
                let mut s = [[0.0f64; 3]; 3];
                for j in 0..n.len() {
                    let c = r.dot(n.dirs[j]);
                    if c > 0.0 {
                        for ch in 0..3 {
                            let v = n.radiance[j][ch] as f64 * n.weights[j];
                            s[0][ch] += v * c;
                            s[1][ch] += v;
                            s[2][ch] += v * c * c;
                        }
                    }
                }
                s
            })
            .collect()
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn x86_classifiers_equal_the_generic_one_bit_for_bit() {
        // Ranges of odd lengths (masked tails), lobes on and off, blocks of a coarse output (wide
        // bands) and a fine one: moments, band indices and band sums must be identical.
        let map = random_map(MapShape::angular(96), 11);
        let omega = crate::solid_angles(map.shape());
        let tree = Tree::new(&map, 1, &omega);
        let mut ranges = Vec::new();
        let (mut s, mut len) = (0usize, 1usize);
        while s < tree.len() {
            let e = (s + len).min(tree.len());
            ranges.push((s, e));
            s = e + len % 7;
            len = len * 5 % 301 + 1;
        }
        type Pass = unsafe fn(bool, bool, &LeafJob, &mut LeafOut);
        let mut kinds: Vec<(Isa, Pass, Pass)> = Vec::new();
        if Isa::Avx512.supported() {
            kinds.push((Isa::Avx512, leaf_pass_avx512, leaf_pass_avx512_generic));
        }
        if Isa::Avx2.supported() {
            kinds.push((Isa::Avx2, leaf_pass_avx2, leaf_pass_avx2_generic));
        }
        for (isa, fast, generic) in kinds {
            let lanes = isa.lanes();
            for osh in [MapShape::angular(12), MapShape::angular(64)] {
                let out = OutputBlocks::new(osh, lanes);
                let mut banded = 0;
                for (b, cone) in out.blocks.iter().enumerate().step_by(3) {
                    let lane = |f: fn(DVec3) -> f64| -> Vec<f32> {
                        (0..lanes)
                            .map(|l| f(out.dirs[b * lanes + l]) as f32)
                            .collect()
                    };
                    let (ox, oy, oz) = (lane(|d| d.x), lane(|d| d.y), lane(|d| d.z));
                    let a = cone.axis.as_vec3();
                    let job = LeafJob {
                        nodes: &tree.soa,
                        ranges: &ranges,
                        axis: [a.x, a.y, a.z],
                        thr: cone.half_angle.sin() as f32 + NODE_MARGIN,
                        ox: &ox,
                        oy: &oy,
                        oz: &oz,
                    };
                    for (s0, s2) in [(false, false), (true, false), (false, true), (true, true)] {
                        let fresh = || LeafOut {
                            m0: [0.5; 3],
                            m1: [[0.25; 3]; 3],
                            m2: [[0.125; 6]; 3],
                            irr: vec![0.0; 3 * lanes],
                            s0: vec![0.0; 3 * lanes],
                            s2: vec![0.0; 3 * lanes],
                            band: Vec::new(),
                            n_band: 0,
                        };
                        let (mut x, mut y) = (fresh(), fresh());
                        // SAFETY: the instruction set is supported (checked above).
                        unsafe {
                            fast(s0, s2, &job, &mut x);
                            generic(s0, s2, &job, &mut y);
                        }
                        assert!(x.n_band < tree.len(), "{}", x.n_band);
                        banded += x.n_band;
                        assert_eq!(x.n_band, y.n_band);
                        assert_eq!(x.band[..x.n_band], y.band[..y.n_band]);
                        assert_eq!((x.m0, x.m1, x.m2), (y.m0, y.m1, y.m2), "{s0} {s2}");
                        assert_eq!((&x.irr, &x.s0, &x.s2), (&y.irr, &y.s0, &y.s2));
                    }
                }
                assert!(banded > 0, "{}: no band nodes to compare", isa.name());
            }
        }
    }

    /// A map of random radiance in [0, 10) per channel.
    pub(super) fn random_map(shape: MapShape, seed: u64) -> EnvMap {
        let mut st = seed;
        let mut m = EnvMap::constant(shape, [0.0; 3]);
        for p in m.data_mut() {
            *p = [0, 1, 2].map(|_| {
                st = st
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (st >> 40) as f32 / (1u64 << 24) as f32 * 10.0
            });
        }
        m
    }

    #[test]
    fn tree_equals_point_sums_with_bright_nodes_at_horizons_and_band_edges() {
        // Bright pixels (1e4 on 1e-3) where the split is decided: the input pixel nearest each
        // output's horizon, and for each block the pixels nearest a·ω = ±sin(h), the edge between
        // "moments" and "lane by lane". A wrong side costs a whole bright node (s = 0) or v·|a·ω|.
        let (ish, osh) = (MapShape::angular(64), MapShape::angular(24));
        let mut map = EnvMap::constant(ish, [1e-3, 2e-3, 5e-4]);
        let px: Vec<(usize, DVec3)> = (0..ish.pixel_count())
            .filter(|&p| ish.is_valid(p % ish.width, p / ish.width))
            .map(|p| (p, ish.pixel_dir(p % ish.width, p / ish.width)))
            .collect();
        let nearest = |f: &dyn Fn(DVec3) -> f64| {
            px.iter()
                .min_by(|a, b| f(a.1).total_cmp(&f(b.1)))
                .expect("pixels")
                .0
        };
        let isas: Vec<Isa> = [Isa::Avx512, Isa::Avx2, Isa::Portable]
            .into_iter()
            .filter(|i| i.supported())
            .collect();
        for isa in &isas {
            let out = OutputBlocks::new(osh, isa.lanes());
            for (o, &r) in out.dirs[..out.valid].iter().enumerate().step_by(5) {
                map.data_mut()[nearest(&|d| d.dot(r).abs())] = [1e4, 5e3, 2e3];
                let cone = &out.blocks[o / out.lanes];
                let sh = cone.half_angle.sin();
                for sign in [-1.0, 1.0] {
                    let p = nearest(&|d| (d.dot(cone.axis) - sign * sh).abs());
                    map.data_mut()[p] = [3e3, 1e4, 1e3];
                }
            }
        }
        let omega = crate::solid_angles(ish);
        let tree = Tree::new(&map, 1, &omega);
        let never = AtomicBool::new(false);
        for isa in isas {
            let out = OutputBlocks::new(osh, isa.lanes());
            let want = reference(&tree, &out);
            let mean: Vec<f64> = (0..3)
                .map(|k| want.iter().map(|s| s[k].iter().sum::<f64>()).sum::<f64>())
                .map(|t| t / (3 * want.len()) as f64)
                .collect();
            for (s0, s2, split) in [
                (false, false, true),
                (true, true, true),
                (true, false, true),
                (false, true, true),
                (false, false, false),
                (true, true, false),
            ] {
                let got =
                    sums_with(&tree, &out, s0, s2, isa, split, &|_, _| {}, &never).expect("sums");
                let mut worst = 0.0f64;
                for (g, w) in got.sums.iter().zip(&want) {
                    for k in [Some(0), s0.then_some(1), s2.then_some(2)]
                        .into_iter()
                        .flatten()
                    {
                        for ch in 0..3 {
                            let e = (g[k][ch] - w[k][ch]).abs() / (w[k][ch].abs() + 0.01 * mean[k]);
                            worst = worst.max(e);
                        }
                    }
                }
                // f32 nodes and sums: ~1e-7 relative per term; a misplaced bright node is ≥ 1e-3.
                assert!(
                    worst < 1e-5,
                    "{} {split}: s0 {s0} s2 {s2}: {worst:e}",
                    isa.name()
                );
                // Coarse outputs (4×4 blocks of a 24² map): the band is wide, but not everything.
                assert!(
                    got.direct_nodes_per_output < 0.7 * tree.len() as f64,
                    "{} of {}",
                    got.direct_nodes_per_output,
                    tree.len()
                );
            }
        }
    }
}
