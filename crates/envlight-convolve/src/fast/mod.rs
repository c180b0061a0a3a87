//! The error-bounded fast convolution (`Method::Fast`): the exact method's point sums (paper §3.2,
//! every input node with its solid angle) to a stated tolerance, proven per lobe a priori and
//! checked a posteriori, at a fraction of the O(N_in·N_out) cost.
//!
//! Tolerance metric (per output value, per channel): |fast − exact| / (|exact| + 0.01·m), m the mean
//! |exact| over the map's valid pixels and channels. Every lobe is built to an absolute bound
//! B ≤ T·0.01·m, which implies the metric ≤ T. Strategies, chosen per lobe by a cost model:
//!
//! * **tree** (irradiance, Phong s ∈ {0, 1, 2}): exact up to rounding, see [`tree`];
//! * **harmonics** (every other s whose Funk–Hecke tail allows it): B = S·τ_L + the analysis and
//!   synthesis errors of the torus NUFFT, S = Σ_j |L_j| Ω_j; see [`sh`] and [`nufft`];
//! * **cap** (narrow lobes): the exact kernel over the input cells within θ_cut of r, B = K(cos θ_cut)·S
//!   for the part of the sphere left out;
//! * **direct**: the exact method's kernel (lobes none of the others serve cheaper, e.g. s = 0.5).
//!
//! m is not known before the maps exist: the plan uses a lower estimate from the input's energy and
//! the output grid's solid angles, and after the maps are made each harmonic lobe's bound is checked
//! against its own map's mean (minus the bound); a lobe that fails is rebuilt tighter, then direct.
//! Finally a **spot check** evaluates the exact method at K seeded random output pixels and a measured
//! error above T is an error.

// Channel loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

pub mod gpu_api;
pub mod nufft;
pub mod sh;
mod spot;
pub mod tree;

use crate::kernel::Isa;
use crate::nodes::OutputBlocks;
use crate::{ConvolveError, ConvolveOptions, Sums};
use envlight_core::{EnvMap, Lobe};
use serde::Serialize;
use std::f64::consts::PI;
use std::sync::atomic::{AtomicBool, Ordering};

/// Runs `f(i, chunk)` over the `chunk`-sized pieces of `v`, in parallel with rayon when enabled.
pub(crate) fn par_chunks_mut<T: Send>(
    v: &mut [T],
    chunk: usize,
    f: impl Fn(usize, &mut [T]) + Sync + Send,
) {
    #[cfg(feature = "parallel")]
    {
        use rayon::prelude::*;
        v.par_chunks_mut(chunk.max(1))
            .enumerate()
            .for_each(|(i, c)| f(i, c));
    }
    #[cfg(not(feature = "parallel"))]
    {
        v.chunks_mut(chunk.max(1))
            .enumerate()
            .for_each(|(i, c)| f(i, c));
    }
}

pub(crate) fn par_map_vec<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync + Send) -> Vec<T> {
    crate::par_map(n, f)
}

/// How one lobe was computed and to what bound.
#[derive(Clone, Debug, Serialize)]
pub struct LobePlan {
    /// The lobe.
    pub lobe: Lobe,
    /// "tree", "harmonics", "cap", "direct" or "zero" (a black map).
    pub strategy: &'static str,
    /// Band limit (harmonics).
    pub l_max: Option<usize>,
    /// A-priori absolute bound per output value (radiance units; 0 = exact up to rounding).
    pub bound: f64,
    /// The bound in the tolerance metric's units: bound / (0.01·m) with m this map's mean (from the
    /// fast map, minus the bound). ≤ tolerance by construction.
    pub bound_metric: f64,
    /// Parts of the bound: truncation S·τ_L, analysis (spreading) and synthesis (interpolation).
    pub parts: Option<[f64; 3]>,
    /// Analysis torus grid (θ × φ points over 2π each) and kernel taps per axis.
    pub grid_in: Option<(usize, usize, usize)>,
    /// Synthesis torus grid and kernel taps.
    pub grid_out: Option<(usize, usize, usize)>,
    /// Cap: the angle around r beyond which the lobe is dropped (degrees).
    pub cap_deg: Option<f64>,
    /// Cap: nodes summed per output direction.
    pub cap_nodes_per_output: Option<f64>,
    /// Times the lobe was re-planned after the a-posteriori check.
    pub replans: usize,
}

/// The spot check against the exact method.
#[derive(Clone, Debug, Serialize)]
pub struct SpotCheck {
    /// Output pixels checked.
    pub pixels: usize,
    /// RNG seed of the pixel choice.
    pub seed: u64,
    /// Largest measured error per lobe (tolerance metric; irradiance first).
    pub max_error: Vec<f64>,
    /// Largest over all lobes.
    pub max_error_all: f64,
}

/// What the fast method did.
#[derive(Clone, Debug, Serialize)]
pub struct FastReport {
    /// Requested tolerance.
    pub tolerance: f64,
    /// Per lobe (irradiance first).
    pub lobes: Vec<LobePlan>,
    /// Nodes summed one by one per output direction by the tree (the rest came from moments).
    pub tree_direct_nodes_per_output: f64,
    /// The spot check (absent when disabled).
    pub spot_check: Option<SpotCheck>,
    /// Seconds: tree, harmonics, direct, spot check.
    pub seconds: [f64; 4],
}

/// Smallest tolerance accepted: below it the f32 exact method the result is checked against has
/// rounding errors of the same size.
pub const MIN_TOLERANCE: f64 = 5e-5;

/// Largest band limit and grid the harmonics strategy uses (beyond: direct).
const L_CAP: usize = 2048;
const GRID_CAP: usize = 1 << 24;

/// Work units of one direct lobe-pair relative to one flop of the harmonic transforms.
const DIRECT_PAIR_COST: f64 = 4.0;
/// The same for the f64 cap kernel (a logarithm and an exponential per pair).
const CAP_PAIR_COST: f64 = 40.0;
/// Above this shininess the f32 kernel's cosine rounding (s·6e-8 relative) is no longer far below
/// the tolerances offered: such lobes are summed in f64 (direct fallback and spot check alike).
pub const F64_SHININESS: f64 = 100.0;

struct Harm {
    k: usize,
    lambda: Vec<f64>,
    tails: Vec<f64>,
    l: usize,
    a: f64,
    e: f64,
    eps: f64,
}

/// Strategy name of the lobes an outside back end sums with its exact kernel ([`gpu_api`]).
pub const EXACT_ELSEWHERE: &str = "exact-gpu";

/// The fast method between its stages: every lobe the CPU serves is summed; `deferred` lobes (only
/// when staged with `defer`) wait for an exact kernel elsewhere to fill their column of `sums`.
pub(crate) struct Staged {
    pub(crate) lobes: Vec<Lobe>,
    pub(crate) sums: Sums,
    pub(crate) plans: Vec<LobePlan>,
    /// Lobe indices, ascending.
    pub(crate) deferred: Vec<usize>,
    pub(crate) std_nodes: crate::nodes::InputNodes,
    pub(crate) seconds: [f64; 4],
    pub(crate) tree_direct_nodes_per_output: f64,
}

/// Runs the fast method; returns the unnormalised sums per output slot (the exact method's
/// contract) and the report.
pub(crate) fn run(
    map: &EnvMap,
    opts: &ConvolveOptions,
    out: &OutputBlocks,
    isa: Isa,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<(Sums, FastReport, crate::nodes::InputNodes), ConvolveError> {
    let st = stage(map, opts, out, isa, false, progress, cancel)?;
    finish(st, opts, out, isa, None, cancel)
}

/// Plans every lobe and sums those the CPU serves. With `defer`, the lobes an exact kernel serves
/// (tree lobes, direct and cap lobes up to [`F64_SHININESS`]) are left to the caller instead: a GPU
/// sums them exactly in f32 at O(N_in·N_out) faster than the CPU's tree (issue 13, part 3).
pub(crate) fn stage(
    map: &EnvMap,
    opts: &ConvolveOptions,
    out: &OutputBlocks,
    isa: Isa,
    defer: bool,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Staged, ConvolveError> {
    let tol = opts.tolerance;
    if !(MIN_TOLERANCE..=0.5).contains(&tol) {
        return Err(ConvolveError::Invalid(format!(
            "tolerance {tol} is outside [{MIN_TOLERANCE}, 0.5]"
        )));
    }
    let lobes = crate::lobes_of(&opts.shininess);
    let shape = map.shape();
    let omega = crate::solid_angles(shape);
    let std_nodes = crate::nodes::InputNodes::new(map, opts.supersample, 16, &omega);
    let n_in = std_nodes.len() as f64;
    let n_out = out.valid as f64;
    // S per channel (radiance is sanitised ≥ 0 on load; abs() keeps the bound valid regardless).
    let mut s_ch = [0.0f64; 3];
    for (l, w) in std_nodes.radiance.iter().zip(&std_nodes.weights) {
        for c in 0..3 {
            s_ch[c] += (l[c] as f64).abs() * w;
        }
    }
    let s_max = s_ch.iter().cloned().fold(0.0, f64::max);
    let s_avg = (s_ch[0] + s_ch[1] + s_ch[2]) / 3.0;
    // Lower estimate of each map's pixel mean: Σ_o E_o/N ≥ min_o 1/(N Ω_o) · Σ_o E_o Ω_o ≈ … · S/(4π)·4π.
    let oshape = opts.output;
    let omega_out = crate::solid_angles(oshape);
    let omega_max = out.pixels[..out.valid]
        .iter()
        .map(|&p| omega_out[p])
        .fold(0.0f64, f64::max);
    drop(omega_out);
    let rho_min = if omega_max > 0.0 {
        1.0 / (n_out * omega_max)
    } else {
        0.0
    };
    let m_est0 = 0.5 * rho_min * s_avg;

    let is_tree =
        |l: &Lobe| matches!(l, Lobe::Irradiance) || [0.0, 1.0, 2.0].contains(&l.exponent());
    let mut plans: Vec<LobePlan> = lobes
        .iter()
        .map(|&lobe| LobePlan {
            lobe,
            strategy: "direct",
            l_max: None,
            bound: 0.0,
            bound_metric: 0.0,
            parts: None,
            grid_in: None,
            grid_out: None,
            cap_deg: None,
            cap_nodes_per_output: None,
            replans: 0,
        })
        .collect();
    let mut sums: Sums = vec![vec![[0.0f64; 3]; lobes.len()]; out.valid];
    let mut seconds = [0.0f64; 4];

    // 1. Tree lobes.
    let t0 = crate::now();
    let need_s0 = lobes
        .iter()
        .any(|l| matches!(l, Lobe::Phong { shininess } if *shininess == 0.0));
    let need_s2 = lobes
        .iter()
        .any(|l| matches!(l, Lobe::Phong { shininess } if *shininess == 2.0));
    // Deferring, the tree serves only the f64 lobes above F64_SHININESS (caps, narrow direct).
    let need_tree = !defer
        || lobes
            .iter()
            .any(|l| !is_tree(l) && l.exponent() > F64_SHININESS);
    let tree_built = need_tree.then(|| tree::Tree::new(map, opts.supersample, &omega));
    let tree_of = || tree_built.as_ref().expect("tree built for these lobes");
    // Antipodal grids (cube, equirect): max(0, t) − max(0, −t) = t and max(0, t)² + max(0, −t)² =
    // t², so the sums at −n follow from those at n and the map's first and second moments, in f64
    // (the tree's f32 part is only the horizon band, far below the budget either way). Not for
    // s = 0: its step at t = 0 is decided by rounding in the exact method, not by an identity.
    let partner = if need_s0 || defer {
        vec![None; out.valid]
    } else {
        antipodes(&oshape, out)
    };
    let primary: Vec<usize> = (0..out.valid)
        .filter(|&o| partner[o].is_none_or(|p| o < p))
        .collect();
    let ts = if defer {
        tree::TreeSums {
            sums: Vec::new(),
            direct_nodes_per_output: 0.0,
        }
    } else if primary.len() < out.valid {
        let sub = OutputBlocks::from_dirs(
            primary.clone(),
            primary.iter().map(|&o| out.dirs[o]).collect(),
            out.lanes,
        );
        let sub_sums = tree::sums(tree_of(), &sub, need_s0, need_s2, isa, progress, cancel)?;
        let (m1, m2) = tree_of().total_moments();
        let mut full = vec![[[0.0f64; 3]; 3]; out.valid];
        for (i, &o) in primary.iter().enumerate() {
            let s = sub_sums.sums[i];
            full[o] = s;
            if let Some(p) = partner[o] {
                let n = out.dirs[o];
                for ch in 0..3 {
                    let m = &m1[ch];
                    full[p][0][ch] = s[0][ch] - (n.x * m[0] + n.y * m[1] + n.z * m[2]);
                    let m = &m2[ch];
                    let q = n.x * n.x * m[0]
                        + n.y * n.y * m[1]
                        + n.z * n.z * m[2]
                        + 2.0 * (n.x * n.y * m[3] + n.x * n.z * m[4] + n.y * n.z * m[5]);
                    full[p][2][ch] = q - s[2][ch];
                }
            }
        }
        tree::TreeSums {
            sums: full,
            direct_nodes_per_output: sub_sums.direct_nodes_per_output * primary.len() as f64
                / out.valid as f64,
        }
    } else {
        tree::sums(tree_of(), out, need_s0, need_s2, isa, progress, cancel)?
    };
    for (k, lobe) in lobes.iter().enumerate() {
        if !is_tree(lobe) {
            continue;
        }
        let e = lobe.exponent();
        let idx = if e == 0.0 {
            1
        } else if e == 2.0 {
            2
        } else {
            0
        };
        for (slot, s) in ts.sums.iter().enumerate() {
            sums[slot][k] = s[idx];
        }
        plans[k].strategy = if defer { EXACT_ELSEWHERE } else { "tree" };
    }
    seconds[0] = crate::secs(t0);

    // 2. The other lobes: harmonics, a cap around r, or the direct sum, by a cost model.
    let t1 = crate::now();
    let leaf_half = tree_built.as_ref().map_or(0.0, |t| t.leaf_half_angle());
    let mut direct: Vec<usize> = Vec::new();
    let mut pending: Vec<(usize, f64)> = lobes
        .iter()
        .enumerate()
        .filter(|(_, l)| !is_tree(l))
        .map(|(k, _)| (k, m_est0))
        .collect();
    let direct_cost = n_in * n_out * 0.5 * DIRECT_PAIR_COST;
    for round in 0..4 {
        if pending.is_empty() {
            break;
        }
        if cancel.load(Ordering::Relaxed) {
            return Err(ConvolveError::Cancelled);
        }
        let mut harm: Vec<Harm> = Vec::new();
        let mut caps: Vec<(usize, f64, f64)> = Vec::new(); // (lobe, cos θ_cut, eps)
        for &(k, m_est) in &pending {
            let lobe = lobes[k];
            let s = lobe.exponent();
            let eps = tol * 0.01 * m_est;
            if s_max <= 0.0 {
                // A black map: every sum is exactly 0.
                plans[k].strategy = "zero";
                continue;
            }
            if round == 3 || eps <= 0.0 {
                direct.push(k);
                continue;
            }
            // Cap: K(c)·S ≤ eps beyond the cut.
            let cap = (s > 0.0)
                .then(|| (eps / (s_max * lobe.norm())).powf(1.0 / s))
                .filter(|c| *c > 0.0 && *c < 1.0)
                .map(|c| {
                    let reach = (c.acos() + 2.0 * leaf_half).min(PI);
                    (c, n_in * n_out * 0.5 * (1.0 - reach.cos()) * CAP_PAIR_COST)
                });
            // Harmonics: slow Funk–Hecke decay below s = 3 (kinked at the horizon).
            let h = (s >= 3.0)
                .then(|| {
                    let lambda = sh::funk_hecke(lobe);
                    let tails = sh::tails(&lambda, s);
                    let l = (0..sh::L_TABLE.min(L_CAP)).find(|&l| s_max * tails[l] <= 0.5 * eps)?;
                    let a = sh::sup_bound(&lambda, l);
                    let e = eps / (4.0 * a * s_max);
                    let hm = Harm {
                        k,
                        lambda,
                        tails,
                        l,
                        a,
                        e,
                        eps,
                    };
                    let (_, c) = plan_synthesis(&hm, n_out)?;
                    let (_, ci) = plan_analysis(std::slice::from_ref(&hm), n_in)?;
                    Some((hm, c + ci))
                })
                .flatten();
            let c_cap = cap.map_or(f64::INFINITY, |c| c.1);
            match h {
                Some((hm, c_h))
                    if opts.prefer_harmonics || (c_h <= c_cap && c_h <= direct_cost) =>
                {
                    harm.push(hm)
                }
                // An exact kernel elsewhere beats a cap where it is accurate enough.
                _ if defer && s <= F64_SHININESS => direct.push(k),
                _ if c_cap <= direct_cost => caps.push((k, cap.expect("finite cost").0, eps)),
                _ => direct.push(k),
            }
        }
        pending.clear();
        // Harmonics: one analysis for the group.
        if !harm.is_empty() {
            let (ax_in, _) = plan_analysis(&harm, n_in).expect("planned above");
            let l_all = harm.iter().map(|h| h.l).max().expect("non-empty");
            let values: Vec<[f64; 3]> = std_nodes
                .radiance
                .iter()
                .zip(&std_nodes.weights)
                .map(|(l, w)| [0, 1, 2].map(|c| l[c] as f64 * w))
                .collect();
            let ang_in = par_map_vec(std_nodes.len(), |j| sh::angles(std_nodes.dirs[j]));
            let spread = nufft::spread(&ax_in, &ang_in, &values, isa);
            drop((values, ang_in));
            if cancel.load(Ordering::Relaxed) {
                return Err(ConvolveError::Cancelled);
            }
            let leg = sh::Legendre::new(l_all);
            let coef = nufft::analyse(&ax_in, &spread, &leg, l_all);
            drop(spread);
            // Outputs in bands of θ swept in φ: consecutive stencils then share grid rows and
            // columns in cache for every lobe's grid (in slot order they missed on most rows).
            let mut order: Vec<u32> = (0..out.valid as u32).collect();
            let angles0 = par_map_vec(out.valid, |o| sh::angles(out.dirs[o]));
            order.sort_unstable_by(|&a, &b| {
                let (ta, pa) = angles0[a as usize];
                let (tb, pb) = angles0[b as usize];
                let band = |t: f64| (t * (256.0 / PI)) as u32;
                band(ta)
                    .cmp(&band(tb))
                    .then(pa.total_cmp(&pb))
                    .then(a.cmp(&b))
            });
            let angles: Vec<(f64, f64)> = order.iter().map(|&o| angles0[o as usize]).collect();
            drop(angles0);
            for (i, h) in harm.iter().enumerate() {
                // Per lobe: the harmonics are seconds on large jobs (the page's bar would sit still).
                progress(i, harm.len());
                if cancel.load(Ordering::Relaxed) {
                    return Err(ConvolveError::Cancelled);
                }
                let tc = nufft::torus_coefs(&coef, l_all, &h.lambda, h.l);
                // The synthesis kernel from this map's own coefficients (Σ|H| ≤ (2L+1)·A·S, the
                // planner's a-priori figure, is usually far above it).
                // The synthesis kernel from this map's own coefficients: sup|E_L| ≤ min(A·S, Σ|H|).
                let sup = tc.l1.min(h.a * s_max);
                let (ax_out, _) = nufft::choose(
                    h.l,
                    |n, w| synthesis_cost(n, w, h.l, n_out),
                    |ax| ax.bound(h.l, sup, tc.l1) <= 0.25 * h.eps,
                )
                .or_else(|| plan_synthesis(h, n_out))
                .expect("planned above");
                let vals = nufft::to_grid(&ax_out, &tc);
                let res = nufft::interpolate(&ax_out, &vals, &angles, isa);
                drop(vals);
                let norm = lobes[h.k].norm();
                for (&slot, v) in order.iter().zip(&res) {
                    sums[slot as usize][h.k] = v.map(|x| x / norm);
                }
                let trunc = s_max * h.tails[h.l];
                let e_in = ax_in.bound(h.l, h.a * s_max, (2 * h.l + 1) as f64 * h.a * s_max);
                let e_out = ax_out.bound(h.l, sup, tc.l1);
                let plan = &mut plans[h.k];
                plan.strategy = "harmonics";
                plan.l_max = Some(h.l);
                plan.bound = trunc + e_in + e_out;
                plan.parts = Some([trunc, e_in, e_out]);
                plan.grid_in = Some((ax_in.n, ax_in.n, ax_in.kernel.w));
                plan.grid_out = Some((ax_out.n, ax_out.n, ax_out.kernel.w));
                debug_assert!(plan.bound <= h.eps * 1.0001);
            }
            progress(1, 1);
        }
        // Caps: one traversal, cut at the widest cap.
        if !caps.is_empty() {
            let cos_cut = caps.iter().map(|c| c.1).fold(1.0, f64::min);
            let shin: Vec<f64> = caps.iter().map(|c| lobes[c.0].exponent()).collect();
            let (cs, per_out) =
                tree::cap_sums_f64(tree_of(), out, &shin, cos_cut, progress, cancel)?;
            for (slot, v) in cs.iter().enumerate() {
                for (i, c) in caps.iter().enumerate() {
                    sums[slot][c.0] = v[i];
                }
            }
            for c in &caps {
                let lobe = lobes[c.0];
                let plan = &mut plans[c.0];
                plan.strategy = "cap";
                plan.bound = lobe.norm() * cos_cut.powf(lobe.exponent()) * s_max;
                plan.cap_deg = Some(cos_cut.acos().to_degrees());
                plan.cap_nodes_per_output = Some(per_out);
            }
        }
        // A-posteriori: each bound against its own map's mean (minus the bound); the means of
        // every lobe in one pass over the slots (a pass per lobe cost ~15 ms each at 1024²).
        let checked: Vec<usize> = harm
            .iter()
            .map(|h| h.k)
            .chain(caps.iter().map(|c| c.0))
            .collect();
        let mut means = vec![0.0f64; lobes.len()];
        if !checked.is_empty() {
            for s in &sums {
                for &k in &checked {
                    means[k] += s[k].iter().map(|x| x.abs()).sum::<f64>();
                }
            }
        }
        for &k in &checked {
            let mean = means[k] * lobes[k].norm() / (3.0 * n_out);
            let plan = &mut plans[k];
            let floor = mean - plan.bound;
            plan.bound_metric = if floor > 0.0 {
                plan.bound / (0.01 * floor)
            } else {
                f64::INFINITY
            };
            if plan.bound_metric > tol {
                // The map's mean is below the plan's estimate: rebuild to the measured floor.
                plan.replans += 1;
                pending.push((k, if floor > 0.0 { 0.5 * floor } else { 0.0 }));
            }
        }
    }
    seconds[1] = crate::secs(t1);

    // 3. Direct lobes with the exact kernel.
    let t2 = crate::now();
    direct.sort_unstable();
    direct.dedup();
    let (wide, narrow): (Vec<usize>, Vec<usize>) = direct
        .iter()
        .partition(|&&k| lobes[k].exponent() <= F64_SHININESS);
    if !wide.is_empty() && !defer {
        let shin: Vec<f64> = wide.iter().map(|&k| lobes[k].exponent()).collect();
        let soa = crate::soa(&std_nodes, false);
        let (ds, _) = crate::exact_sums(&std_nodes, &soa, out, &shin, isa, progress, cancel)?;
        for (slot, s) in ds.iter().enumerate() {
            for (i, &k) in wide.iter().enumerate() {
                sums[slot][k] = s[1 + i];
            }
        }
    }
    if !narrow.is_empty() {
        let shin: Vec<f64> = narrow.iter().map(|&k| lobes[k].exponent()).collect();
        let (ds, _) = tree::cap_sums_f64(tree_of(), out, &shin, 0.0, progress, cancel)?;
        for (slot, s) in ds.iter().enumerate() {
            for (i, &k) in narrow.iter().enumerate() {
                sums[slot][k] = s[i];
            }
        }
    }
    for &k in &direct {
        let p = &mut plans[k];
        p.strategy = if defer && wide.contains(&k) {
            EXACT_ELSEWHERE
        } else {
            "direct"
        };
        p.l_max = None;
        p.bound = 0.0;
        p.bound_metric = 0.0;
        p.parts = None;
        p.grid_in = None;
        p.grid_out = None;
        p.cap_deg = None;
        p.cap_nodes_per_output = None;
    }
    drop(tree_built);
    seconds[2] = crate::secs(t2);
    let mut deferred: Vec<usize> = Vec::new();
    if defer {
        deferred = (0..lobes.len())
            .filter(|&k| plans[k].strategy == EXACT_ELSEWHERE)
            .collect();
    }
    Ok(Staged {
        lobes,
        sums,
        plans,
        deferred,
        std_nodes,
        seconds,
        tree_direct_nodes_per_output: ts.direct_nodes_per_output,
    })
}

/// The spot check against the exact method and the report, once every lobe's sums are in.
/// Runs the spot check (or compares with `spot`: its plan and the exact sums at every one of its
/// pixels, computed elsewhere) and builds the report.
pub(crate) fn finish(
    st: Staged,
    opts: &ConvolveOptions,
    out: &OutputBlocks,
    isa: Isa,
    spot: Option<(&spot::SpotPlan, &[Vec<[f64; 3]>])>,
    cancel: &AtomicBool,
) -> Result<(Sums, FastReport, crate::nodes::InputNodes), ConvolveError> {
    let Staged {
        lobes,
        sums,
        plans,
        std_nodes,
        mut seconds,
        tree_direct_nodes_per_output,
        ..
    } = st;
    let tol = opts.tolerance;
    // 4. Spot check against the exact method.
    let t3 = crate::now();
    let spot_check = if let Some((sp, exact)) = spot {
        Some(spot::compare(sp, exact, &lobes, &sums, opts)?)
    } else if opts.spot_check > 0 {
        Some(spot::spot_check(
            &std_nodes,
            out,
            &lobes,
            &opts.shininess,
            &sums,
            opts,
            isa,
            cancel,
        )?)
    } else {
        None
    };
    seconds[3] = crate::secs(t3);
    let report = FastReport {
        tolerance: tol,
        lobes: plans,
        tree_direct_nodes_per_output,
        spot_check: spot_check.clone(),
        seconds,
    };
    if let Some(sc) = &spot_check {
        if sc.max_error_all > tol {
            let k = (0..sc.max_error.len())
                .max_by(|&a, &b| sc.max_error[a].total_cmp(&sc.max_error[b]))
                .unwrap_or(0);
            return Err(ConvolveError::SpotCheck(format!(
                "the fast method's spot check failed: lobe {} is {:.3e} off the exact sum at one of {} pixels (tolerance {tol:.1e}); use --method exact",
                lobes[k].file_stem(),
                sc.max_error[k],
                sc.pixels
            )));
        }
    }
    Ok((sums, report, std_nodes))
}

/// For each output slot, the slot whose pixel direction is its exact antipode (to 1e-12), if any.
fn antipodes(shape: &envlight_core::MapShape, out: &OutputBlocks) -> Vec<Option<usize>> {
    let mut slot_of = std::collections::HashMap::with_capacity(out.valid);
    for (o, &px) in out.pixels.iter().take(out.valid).enumerate() {
        slot_of.insert(px, o);
    }
    (0..out.valid)
        .map(|o| {
            let d = out.dirs[o];
            let (i, j) = shape.nearest_pixel(-d);
            let p = *slot_of.get(&(j * shape.width + i))?;
            ((out.dirs[p] + d).length() < 1e-12 && p != o).then_some(p)
        })
        .collect()
}

/// FFT work of an n × n torus transform with bands ≤ l: rows (about half hold points or are
/// needed) and the (l + 1) columns, three channels.
fn fft_cost(n: usize, l: usize) -> f64 {
    let nf = n as f64;
    (0.6 * nf + 2.0 * (l + 1) as f64) * nf * 3.0 * 2.5 * nf.log2()
}

/// Legendre sums on the l + 2 rings θ ∈ [0, π].
fn legendre_cost(l: usize) -> f64 {
    (l + 2) as f64 * (l * l) as f64 * 0.5 * 9.0
}

/// Work of spreading or interpolating one point: w² taps × 3 channels and 2 Horner runs.
fn tap_cost(w: usize) -> f64 {
    (3 * w * w + 2 * w * (w + 4)) as f64
}

fn synthesis_cost(n: usize, w: usize, l: usize, n_out: f64) -> f64 {
    if n * n > GRID_CAP {
        return f64::INFINITY;
    }
    n_out * tap_cost(w) + fft_cost(n, l) + legendre_cost(l)
}

/// The analysis axis shared by the group: every lobe's (2l + 1)·ε(l) ≤ e (its analysis share of
/// the budget, relative to A·S), and its cost; None if no kernel is accurate enough.
fn plan_analysis(harm: &[Harm], n_in: f64) -> Option<(std::sync::Arc<nufft::Axis>, f64)> {
    let l_all = harm.iter().map(|h| h.l).max()?;
    nufft::choose(
        l_all,
        |n, w| {
            if n * n > GRID_CAP {
                return f64::INFINITY;
            }
            n_in * tap_cost(w) * 1.5 + fft_cost(n, l_all) + legendre_cost(l_all)
        },
        |ax| {
            harm.iter()
                .all(|h| ax.bound(h.l, 1.0, (2 * h.l + 1) as f64) <= h.e)
        },
    )
}

/// A synthesis axis by the a-priori Σ|H| ≤ (2L + 1)·A·S (the run re-chooses with the map's own).
fn plan_synthesis(h: &Harm, n_out: f64) -> Option<(std::sync::Arc<nufft::Axis>, f64)> {
    nufft::choose(
        h.l,
        |n, w| synthesis_cost(n, w, h.l, n_out),
        |ax| ax.bound(h.l, 1.0, (2 * h.l + 1) as f64) <= h.e,
    )
}
