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

use super::super::kernel::{BlockJob, BlockOut, Isa, SoaNodes};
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
                    let leaf = c.nchild == 0;
                    if leaf {
                        leaves.push((c.start as usize, c.end as usize));
                    }
                    leaf
                },
            );
            leaves.sort_unstable();
            ranges.clear();
            let mut visited = 0;
            for &(s, e) in &leaves {
                visited += e - s;
                match ranges.last_mut() {
                    Some((rs, re)) if *re == s && e - *rs <= MAX_RANGE => *re = e,
                    _ => ranges.push((s, e)),
                }
            }
            direct.fetch_add(visited * lanes, Ordering::Relaxed);
            for l in 0..lanes {
                let d = out.dirs[b * lanes + l];
                ox[l] = d.x as f32;
                oy[l] = d.y as f32;
                oz[l] = d.z as f32;
            }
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
            for l in 0..lanes {
                let r = out.dirs[b * lanes + l];
                let mut s = [[0.0f64; 3]; 3];
                for ch in 0..3 {
                    let m = &m1[ch];
                    s[0][ch] = bo.irr[ch * lanes + l] + r.x * m[0] + r.y * m[1] + r.z * m[2];
                    let mut k = 0;
                    if need_s0 {
                        s[1][ch] = bo.spec[(k * 3 + ch) * lanes + l] + m0[ch];
                        k += 1;
                    }
                    if need_s2 {
                        let m = &m2[ch];
                        let q = r.x * r.x * m[0]
                            + r.y * r.y * m[1]
                            + r.z * r.z * m[2]
                            + 2.0 * (r.x * r.y * m[3] + r.x * r.z * m[4] + r.y * r.z * m[5]);
                        s[2][ch] = bo.spec[(k * 3 + ch) * lanes + l] + q;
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
