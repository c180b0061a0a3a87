//! The fast method's spot check: the exact sum at K seeded random output pixels, compared with the
//! fast maps in the tolerance metric (|fast − exact| / (|exact| + 0.01·mean)). f32 exact kernel for
//! lobes up to [`F64_SHININESS`], an f64 sum for narrower ones.

// Channel loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

use super::{par_map_vec, SpotCheck, F64_SHININESS};
use crate::kernel::Isa;
use crate::nodes::OutputBlocks;
use crate::{ConvolveError, ConvolveOptions, Sums};
use envlight_core::Lobe;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::sync::atomic::AtomicBool;

/// splitmix64: a tiny seeded generator for the spot check's pixel choice.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Pixels per group of the narrow lobes' pass (a multiple of every kernel's lane count).
const GROUP: usize = 16;

/// c^n by repeated squaring, inline: the same multiplications in the same order as compiler-rt's
/// `__powidf2` (what `f64::powi` calls), without the call per pair.
#[inline(always)]
fn powi(mut b: f64, mut n: u32) -> f64 {
    let mut r = 1.0;
    loop {
        if n & 1 == 1 {
            r *= b;
        }
        n >>= 1;
        if n == 0 {
            return r;
        }
        b *= b;
    }
}

/// Adds nodes `range`'s narrow-lobe terms at r to `acc`. `REAL`: some exponent is not an integer
/// (exp(s·ln c)); without it no logarithm is evaluated at all (LLVM speculated `ln` out of a
/// branch on a run-time flag: 12 % of the whole job's time).
#[inline(always)]
fn narrow_sums<const REAL: bool>(
    nodes: &crate::nodes::InputNodes,
    range: std::ops::Range<usize>,
    r: glam::DVec3,
    c_all: f64,
    pow: &[(f64, Option<u32>)],
    c_min: &[f64],
    acc: &mut [[f64; 3]],
) {
    // Eight nodes at a time: the powers' squaring chains are independent across nodes, so they
    // overlap (one node at a time was bound by the chain's latency).
    const B: usize = 8;
    let mut j0 = range.start;
    while j0 < range.end {
        let n = B.min(range.end - j0);
        let mut c = [0.0f64; B];
        let mut any = false;
        for k in 0..n {
            c[k] = r.dot(nodes.dirs[j0 + k]);
            any |= c[k] > c_all;
        }
        if any {
            for ((a, &(e, ip)), &cm) in acc.iter_mut().zip(pow).zip(c_min) {
                let mut p = [0.0f64; B];
                for k in 0..n {
                    let ck = if c[k] > cm { c[k] } else { 0.0 };
                    p[k] = match ip {
                        Some(m) => powi(ck, m),
                        None if REAL && ck > 0.0 => (e * ck.ln()).exp(),
                        None => 0.0,
                    };
                }
                for k in 0..n {
                    if p[k] == 0.0 {
                        continue;
                    }
                    let pw = p[k] * nodes.weights[j0 + k];
                    let l = nodes.radiance[j0 + k];
                    for ch in 0..3 {
                        a[ch] += pw * l[ch] as f64;
                    }
                }
            }
        }
        j0 += n;
    }
}

/// Reorders `slots` by recursive bisection of their directions (along the axis of widest extent,
/// ties by slot), so that each run of `unit` slots is a compact patch of the sphere.
fn spatial_order(slots: &mut [usize], dirs: &[glam::DVec3], unit: usize) {
    if slots.len() <= unit {
        return;
    }
    let (mut lo, mut hi) = (glam::DVec3::INFINITY, glam::DVec3::NEG_INFINITY);
    for &s in slots.iter() {
        lo = lo.min(dirs[s]);
        hi = hi.max(dirs[s]);
    }
    let e = hi - lo;
    let ax = if e.x >= e.y && e.x >= e.z {
        0
    } else if e.y >= e.z {
        1
    } else {
        2
    };
    slots.sort_by(|&a, &b| dirs[a][ax].total_cmp(&dirs[b][ax]).then(a.cmp(&b)));
    let mid = ((slots.len() / 2).div_ceil(unit) * unit).min(slots.len() - 1);
    let (a, b) = slots.split_at_mut(mid);
    spatial_order(a, dirs, unit);
    spatial_order(b, dirs, unit);
}

/// The spot check's pixels and constants, fixed once the lobes other than the tree's are summed:
/// the exact sums at its pixels ([`exact_at`]) can then be computed anywhere the input map is (the
/// web app's helper workers) while the tree lobes are still being summed, and [`compare`]d last.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SpotPlan {
    /// Output slots checked, in the order their groups of [`GROUP`] are summed.
    pub slots: Vec<usize>,
    /// Lobes (indices into the irradiance-first list) summed in f64, with their cut c_min.
    narrow: Vec<usize>,
    c_min: Vec<f64>,
    /// Lobes summed by the f32 kernel, and the Phong s = 1 lobes that take the irradiance column.
    wide: Vec<usize>,
    like_irradiance: Vec<usize>,
    lobes: usize,
}

impl SpotPlan {
    /// Groups of pixels; [`exact_at`] takes whole groups (a group's sums do not depend on the
    /// others, so any split gives the same values).
    pub fn groups(&self) -> usize {
        self.slots.len().div_ceil(GROUP)
    }
}

/// Chooses the spot pixels and the narrow lobes' cuts. `sums` must hold the narrow lobes' (s >
/// [`F64_SHININESS`]) fast sums: their map means set the cut; other lobes' columns are not read.
pub(crate) fn plan(
    nodes: &crate::nodes::InputNodes,
    out: &OutputBlocks,
    lobes: &[Lobe],
    sums: &Sums,
    opts: &ConvolveOptions,
) -> SpotPlan {
    plan_with(nodes, out, lobes, &means(lobes, sums), opts)
}

/// [`plan`] from the lobes' map means (see [`means`]; only the narrow lobes' are read).
fn plan_with(
    nodes: &crate::nodes::InputNodes,
    out: &OutputBlocks,
    lobes: &[Lobe],
    mean: &[f64],
    opts: &ConvolveOptions,
) -> SpotPlan {
    let n = opts.spot_check.min(out.valid);
    let mut state = opts.seed;
    let mut slots: Vec<usize> = if n == out.valid {
        (0..n).collect()
    } else {
        let mut chosen = std::collections::BTreeSet::new();
        while chosen.len() < n {
            chosen.insert((splitmix(&mut state) % out.valid as u64) as usize);
        }
        chosen.into_iter().collect()
    };
    slots.sort_unstable();
    // Spatially coherent groups: with the pixels in slot order, 16 consecutive ones spanned the
    // whole sphere, so neither the kernel's chunk cull nor the narrow lobes' cut skipped anything.
    spatial_order(&mut slots, &out.dirs, GROUP);
    // Narrow lobes are summed in f64; the f32 pass takes only the others.
    let narrow: Vec<usize> = (0..lobes.len())
        .filter(|&k| lobes[k].exponent() > F64_SHININESS)
        .collect();
    // Phong s = 1 has the irradiance's kernel max(0, r·ω) (the sums are unnormalised): the
    // irradiance column of the same exact pass serves it.
    let like_irradiance: Vec<usize> = (1..lobes.len())
        .filter(|&k| lobes[k].exponent() == 1.0)
        .collect();
    let wide: Vec<usize> = (1..lobes.len())
        .filter(|k| !narrow.contains(k) && !like_irradiance.contains(k))
        .collect();
    // Nodes with c < c_min are left out: c^s < e^-60 (≈ 1e-26 of the lobe's peak), and where the
    // map's mean is known, their whole sum S·c_min^s at most 1e-3·T of the metric's 0.01·m, so it
    // moves a measured error by at most 1e-3·T. It spares the power for most of the hemisphere
    // (s = 160 at T = 1e-4: the cap's area 0.16 → 0.08 of the sphere).
    let s_max = (0..3)
        .map(|c| {
            nodes
                .radiance
                .iter()
                .zip(&nodes.weights)
                .map(|(l, w)| (l[c] as f64).abs() * w)
                .sum::<f64>()
        })
        .fold(0.0f64, f64::max);
    let c_min: Vec<f64> = narrow
        .iter()
        .map(|&k| {
            let s = lobes[k].exponent();
            let loose = (-60.0 / s).exp();
            // The unnormalised budget over the unnormalised S.
            let budget = 1e-3 * opts.tolerance * 0.01 * mean[k] / lobes[k].norm();
            let ratio = budget / s_max;
            if ratio.is_finite() && ratio > 0.0 && ratio < 1.0 {
                loose.max((ratio.ln() / s).exp())
            } else {
                loose
            }
        })
        .collect();
    SpotPlan {
        slots,
        narrow,
        c_min,
        wide,
        like_irradiance,
        lobes: lobes.len(),
    }
}

/// Each lobe's mean |value| over the fast map (the metric's 0.01·m), in one pass over the slots
/// (one pass per lobe cost 0.14 s at 1024²).
fn means(lobes: &[Lobe], sums: &Sums) -> Vec<f64> {
    let mut mean = vec![0.0f64; lobes.len()];
    for s in sums {
        for (m, v) in mean.iter_mut().zip(s) {
            *m += v.iter().map(|x| x.abs()).sum::<f64>();
        }
    }
    for (m, lobe) in mean.iter_mut().zip(lobes) {
        *m *= lobe.norm() / (3.0 * sums.len().max(1) as f64);
    }
    mean
}

/// The exact sums of every lobe at the plan's pixels of `groups` (unnormalised, `[pixel][lobe]`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn exact_at(
    sp: &SpotPlan,
    groups: std::ops::Range<usize>,
    nodes: &crate::nodes::InputNodes,
    out: &OutputBlocks,
    lobes: &[Lobe],
    shininess: &[f64],
    isa: Isa,
    cancel: &AtomicBool,
) -> Result<Vec<Vec<[f64; 3]>>, ConvolveError> {
    if sp.lobes != lobes.len() || groups.end > sp.groups() || groups.start > groups.end {
        return Err(ConvolveError::Invalid(
            "spot-check plan does not match this job".into(),
        ));
    }
    let slots = &sp.slots[groups.start * GROUP..(groups.end * GROUP).min(sp.slots.len())];
    let dirs: Vec<_> = slots.iter().map(|&s| out.dirs[s]).collect();
    let blocks = OutputBlocks::from_dirs(slots.to_vec(), dirs, isa.lanes());
    let soa = crate::soa(nodes, false);
    let (narrow, c_min) = (&sp.narrow, &sp.c_min);
    let wide_sh: Vec<f64> = sp.wide.iter().map(|&k| shininess[k - 1]).collect();
    let (wide_sums, _) =
        crate::exact_sums(nodes, &soa, &blocks, &wide_sh, isa, &|_, _| {}, cancel)?;
    let mut exact = vec![vec![[0.0f64; 3]; lobes.len()]; slots.len()];
    for (e, w) in exact.iter_mut().zip(&wide_sums) {
        e[0] = w[0];
        for (p, &k) in sp.wide.iter().enumerate() {
            e[k] = w[p + 1];
        }
        for &k in &sp.like_irradiance {
            e[k] = w[0];
        }
    }
    // Narrow lobes: the f64 sum over every node (the f32 kernel rounds the cosine too coarsely).
    if !narrow.is_empty() {
        let c_all = c_min.iter().cloned().fold(1.0, f64::min);
        let theta_all = c_all.acos();
        // c^s by repeated squaring where s is an integer (relative error ≈ 2·log₂s·ε, and no
        // logarithm or exponential per pair), else exp(s·ln c).
        let pow: Vec<(f64, Option<u32>)> = narrow
            .iter()
            .map(|&k| {
                let e = lobes[k].exponent();
                (e, (e.fract() == 0.0 && e < 1e9).then_some(e as u32))
            })
            .collect();
        // Groups of nearby pixels share each pass over the nodes (one pass per pixel was
        // memory-bound: 24 bytes per node read 256 times); within a group each pixel skips the
        // chunks beyond its own cut.
        let any_real = pow.iter().any(|p| p.1.is_none());
        let groups = par_map_vec(slots.len().div_ceil(GROUP), |g| {
            let rs: Vec<_> = slots[g * GROUP..((g + 1) * GROUP).min(slots.len())]
                .iter()
                .map(|&s| out.dirs[s])
                .collect();
            let mut acc = vec![vec![[0.0f64; 3]; narrow.len()]; rs.len()];
            let mut active = Vec::with_capacity(rs.len());
            for ch in &nodes.chunks {
                // A chunk whose cone lies farther than θ_all from the pixel holds only nodes with
                // c < c_all (conservative: cone margins included).
                let reach = ch.half_angle + theta_all;
                let cos_reach = if reach >= PI {
                    -2.0
                } else {
                    reach.cos() - 1e-12
                };
                active.clear();
                active.extend((0..rs.len()).filter(|&i| rs[i].dot(ch.axis) >= cos_reach));
                for &i in &active {
                    let range = ch.start..ch.end;
                    if any_real {
                        narrow_sums::<true>(nodes, range, rs[i], c_all, &pow, c_min, &mut acc[i]);
                    } else {
                        narrow_sums::<false>(nodes, range, rs[i], c_all, &pow, c_min, &mut acc[i]);
                    }
                }
            }
            acc
        });
        let f64_sums: Vec<Vec<[f64; 3]>> = groups.into_iter().flatten().collect();
        for (i, s) in f64_sums.into_iter().enumerate() {
            for (n, &k) in narrow.iter().enumerate() {
                exact[i][k] = s[n];
            }
        }
    }
    Ok(exact)
}

/// The spot check from the exact sums at every plan pixel (`exact[i]` at `sp.slots[i]`) and the
/// fast sums of every lobe.
pub(crate) fn compare(
    sp: &SpotPlan,
    exact: &[Vec<[f64; 3]>],
    lobes: &[Lobe],
    sums: &Sums,
    opts: &ConvolveOptions,
) -> Result<SpotCheck, ConvolveError> {
    compare_with(sp, exact, lobes, sums, &means(lobes, sums), opts)
}

/// [`compare`] with the lobes' map means of `sums` (see [`means`]).
fn compare_with(
    sp: &SpotPlan,
    exact: &[Vec<[f64; 3]>],
    lobes: &[Lobe],
    sums: &Sums,
    mean: &[f64],
    opts: &ConvolveOptions,
) -> Result<SpotCheck, ConvolveError> {
    if exact.len() != sp.slots.len() || exact.iter().any(|e| e.len() != lobes.len()) {
        return Err(ConvolveError::Invalid(
            "spot-check sums do not match the plan".into(),
        ));
    }
    let mut max_error = vec![0.0f64; lobes.len()];
    for (k, lobe) in lobes.iter().enumerate() {
        let norm = lobe.norm();
        let mean = mean[k];
        for (i, &slot) in sp.slots.iter().enumerate() {
            for c in 0..3 {
                let e = exact[i][k][c] * norm;
                let f = sums[slot][k][c] * norm;
                let err = (f - e).abs() / (e.abs() + 0.01 * mean);
                if err.is_finite() {
                    max_error[k] = max_error[k].max(err);
                } else if (f - e).abs() > 0.0 {
                    max_error[k] = f64::INFINITY;
                }
            }
        }
    }
    let max_error_all = max_error.iter().cloned().fold(0.0, f64::max);
    Ok(SpotCheck {
        pixels: sp.slots.len(),
        seed: opts.seed,
        max_error,
        max_error_all,
    })
}

/// The whole spot check in one place: [`plan`], [`exact_at`] every group, [`compare`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn spot_check(
    nodes: &crate::nodes::InputNodes,
    out: &OutputBlocks,
    lobes: &[Lobe],
    shininess: &[f64],
    sums: &Sums,
    opts: &ConvolveOptions,
    isa: Isa,
    cancel: &AtomicBool,
) -> Result<SpotCheck, ConvolveError> {
    // One pass over the slots for the means, shared by the plan and the comparison.
    let mean = means(lobes, sums);
    let sp = plan_with(nodes, out, lobes, &mean, opts);
    let exact = exact_at(
        &sp,
        0..sp.groups(),
        nodes,
        out,
        lobes,
        shininess,
        isa,
        cancel,
    )?;
    compare_with(&sp, &exact, lobes, sums, &mean, opts)
}
