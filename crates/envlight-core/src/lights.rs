//! Dominant-light extraction: the sun, lamps and windows of an HDR map as separate lights plus a
//! remainder map (issue 18; the paper's §3.3–3.4 shade with convolved maps and AO only, which cannot
//! give the sharp directional shadow of a small bright source).
//!
//! A light is a connected region of pixels far above its surroundings:
//!
//! 1. regions are grown on a smoothed luminance Ys: `smoothing` passes of the Ω-weighted mean over
//!    each pixel and its 8 neighbours on the sphere (default 2, a 5×5 tent). Why: a capture's map is
//!    the scene seen through the frames' footprints and orientation residuals (about a pixel of
//!    blur), and thresholding the raw pixels made the region depend on it: hall's windows are grids of
//!    bright panes parted by 1-pixel mullions (0 in the HDRI, filled by the blur in its scan), so
//!    the HDRI's window split into several lights where the scan's was one (the third window's
//!    direction moved 0.64°, and merged clerestory panes took the place of windows 6–8). Smoothed
//!    at a scale above the capture's blur, both give the same regions (all of hall's windows within
//!    0.13°); power, centroid, peak and ring still come from the unsmoothed pixels;
//! 2. seeds are taken in order of falling Ys among pixels not yet assigned; a seed must be at least
//!    `contrast` × the map's solid-angle weighted median luminance (of the raw Y);
//! 3. the region is every pixel 8-connected to the seed (on the sphere: equirect wraps, cube faces
//!    join) with Ys ≥ max(`relative_threshold` · Ys_seed, `contrast` · median) — by default 1 % of the
//!    peak, which keeps a sun's glow with the sun but stops at the sky;
//! 4. its surroundings are the Ω-weighted mean radiance of the ring of pixels touching the region; a
//!    region whose raw peak is below `contrast` × that ring is not a light (a smooth bright part of
//!    a sky);
//! 5. in the remainder each region pixel keeps min(L, ring) per channel; the light is the excess
//!    L − min(L, ring), so **remainder + lights carries exactly the map's energy** (per channel, the
//!    same f32 values summed in f64);
//! 6. stopping rule: a candidate is kept only if it carries at least `min_share` of the irradiance of a
//!    surface facing it, share = ∫_light L cos dω / ∫_sphere L max(0, cos) dω — a light below that
//!    cannot darken its own shadow by more than `min_share`; at most `max_lights` are kept, the
//!    largest shares first.
//!
//! Units: radiance in the map's units, solid angles in sr, power = ∫ L dω in radiance·sr (the
//! irradiance the light gives a surface facing it). Directions are +z up, towards the light, the
//! radiance-weighted centroid of the excess. A map made by the capture pipeline marks pixels that
//! were saturated in every frame (coverage B channel); a light containing one is `clipped`, and its
//! power and radiance are lower bounds.

use crate::envmap::luminance;
use crate::layout::{Layout, MapShape};
use crate::EnvMap;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Parameters of [`extract`].
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightOptions {
    /// Region pixels are at least this fraction of the seed's luminance (0 < x < 1).
    pub relative_threshold: f64,
    /// "Far above": the seed is ≥ this × its ring and × the map's median; region pixels ≥ this × median.
    pub contrast: f64,
    /// Keep a light only if it carries at least this fraction of the irradiance facing it.
    pub min_share: f64,
    /// At most this many lights.
    pub max_lights: usize,
    /// Regions larger than this (sr) are not lights (a bright half-sky is not a shadow caster).
    pub max_solid_angle: f64,
    /// Passes of the 3×3 (Ω-weighted, on the sphere) mean applied to the luminance the regions are
    /// grown on (0 = the raw pixels, as before; module docs, step 1).
    pub smoothing: usize,
}

impl Default for LightOptions {
    fn default() -> Self {
        LightOptions {
            relative_threshold: 0.01,
            contrast: 8.0,
            min_share: 0.05,
            max_lights: 8,
            max_solid_angle: 1.0,
            smoothing: 2,
        }
    }
}

/// One extracted light.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Light {
    /// Unit direction towards the light (+z up): the centroid of the excess luminance.
    pub direction: [f64; 3],
    /// Equivalent solid angle: luminance power / (peak − ring luminance), sr (a uniform disc's own).
    pub solid_angle: f64,
    /// Half-angle of the cone with that solid angle, degrees.
    pub cone_half_angle_deg: f64,
    /// Σ Ω over the region's pixels, sr.
    pub region_solid_angle: f64,
    /// Pixels in the region.
    pub pixel_count: usize,
    /// RGB power ∫ (L − surroundings) dω, radiance·sr.
    pub power: [f64; 3],
    /// Luminance of `power`.
    pub luminance_power: f64,
    /// Mean excess radiance over the equivalent solid angle (power / solid_angle).
    pub radiance: [f64; 3],
    /// Chromaticity: power scaled to unit luminance.
    pub colour: [f64; 3],
    /// Peak pixel luminance.
    pub peak_luminance: f64,
    /// Radiance of the surroundings (the ring), which the remainder keeps under the light.
    pub surroundings: [f64; 3],
    /// Fraction of a facing surface's irradiance this light gives (the stopping rule's figure).
    pub share: f64,
    /// Pixels saturated in every capture frame (their values are lower bounds).
    pub saturated_pixels: usize,
    /// Power and radiance are lower bounds (a clipped capture); `None` = the map did not say.
    pub clipped: Option<bool>,
    /// Region pixels as row-major indices (the area shape for rendering).
    #[serde(skip)]
    pub pixels: Vec<usize>,
}

impl Light {
    /// Direction as a vector.
    pub fn dir(&self) -> DVec3 {
        DVec3::from(self.direction)
    }
}

/// What [`extract`] returns.
#[derive(Clone, Debug)]
pub struct Extraction {
    /// Lights, largest share first.
    pub lights: Vec<Light>,
    /// The map with the lights' pixels replaced by their surroundings.
    pub remainder: EnvMap,
    /// The map's light pixels' excess: remainder + excess = the input, per pixel (0 elsewhere).
    pub excess: Vec<[f32; 3]>,
    /// Report: energies and why extraction stopped.
    pub report: LightReport,
}

/// Energies and the stopping reason.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LightReport {
    /// Σ L·Ω of the input, per channel.
    pub energy_map: [f64; 3],
    /// Σ L·Ω of the remainder.
    pub energy_remainder: [f64; 3],
    /// Σ of the lights' power.
    pub energy_lights: [f64; 3],
    /// max_c |remainder + lights − map| / map.
    pub energy_relative_error: f64,
    /// Solid-angle weighted median luminance of the input.
    pub median_luminance: f64,
    /// Candidate regions found (before the share rule).
    pub candidates: usize,
    /// Why no more lights were taken, in words.
    pub stop: String,
    /// The options used.
    pub options: LightOptions,
}

/// Bad options or inputs of [`extract`].
#[derive(Debug, thiserror::Error)]
pub enum LightError {
    /// An option out of range.
    #[error("light extraction: {0}")]
    Invalid(String),
}

/// Neighbours of pixel (i, j) on the sphere (8-connected where the layout's grid is; seams joined).
fn neighbours(s: MapShape, i: usize, j: usize, out: &mut Vec<usize>) {
    out.clear();
    let (w, h) = (s.width as isize, s.height as isize);
    let push = |out: &mut Vec<usize>, ii: usize, jj: usize| {
        let k = jj * s.width + ii;
        if !out.contains(&k) && (ii, jj) != (i, j) {
            out.push(k);
        }
    };
    match s.layout {
        Layout::Equirect => {
            for dj in -1isize..=1 {
                for di in -1isize..=1 {
                    let mut jj = j as isize + dj;
                    let mut ii = (i as isize + di).rem_euclid(w);
                    if jj < 0 || jj >= h {
                        // Across a pole: the same row, half a turn round.
                        jj = jj.clamp(0, h - 1);
                        ii = (ii + w / 2).rem_euclid(w);
                    }
                    push(out, ii as usize, jj as usize);
                }
            }
        }
        Layout::Angular => {
            for dj in -1isize..=1 {
                for di in -1isize..=1 {
                    let (ii, jj) = (i as isize + di, j as isize + dj);
                    if ii >= 0
                        && jj >= 0
                        && ii < w
                        && jj < h
                        && s.is_valid(ii as usize, jj as usize)
                    {
                        push(out, ii as usize, jj as usize);
                    }
                }
            }
        }
        Layout::Cube => {
            let n = s.width as isize;
            let face = j as isize / n;
            let (fi, fj) = (i as isize, j as isize - face * n);
            let mut edge = false;
            for dj in -1isize..=1 {
                for di in -1isize..=1 {
                    let (ii, jj) = (fi + di, fj + dj);
                    if ii >= 0 && jj >= 0 && ii < n && jj < n {
                        push(out, ii as usize, (jj + face * n) as usize);
                    } else {
                        edge = true;
                    }
                }
            }
            if edge {
                // Across a face edge: step one pixel angle along each axis and take the nearest pixel.
                let d = s.pixel_dir(i, j);
                let step = 2.0 / s.width as f64;
                for a in [DVec3::X, DVec3::Y, DVec3::Z] {
                    for sgn in [-1.0, 1.0] {
                        let (ii, jj) = s.nearest_pixel((d + a * (sgn * step)).normalize());
                        push(out, ii, jj);
                    }
                }
            }
        }
    }
}

/// Solid-angle weighted median of `y` over pixels with Ω > 0.
fn weighted_median(y: &[f64], omega: &[f64]) -> f64 {
    let mut idx: Vec<usize> = (0..y.len()).filter(|&k| omega[k] > 0.0).collect();
    idx.sort_by(|&a, &b| y[a].total_cmp(&y[b]));
    let total: f64 = idx.iter().map(|&k| omega[k]).sum();
    let mut acc = 0.0;
    for &k in &idx {
        acc += omega[k];
        if acc >= 0.5 * total {
            return y[k];
        }
    }
    0.0
}

/// `passes` of the Ω-weighted mean of `y` over each pixel and its sphere neighbours (`neighbours`).
fn smoothed(s: MapShape, y: &[f64], omega: &[f64], passes: usize) -> Vec<f64> {
    let mut cur = y.to_vec();
    let mut nb = Vec::with_capacity(12);
    for _ in 0..passes {
        let next = (0..cur.len())
            .map(|k| {
                if omega[k] <= 0.0 {
                    return cur[k];
                }
                neighbours(s, k % s.width, k / s.width, &mut nb);
                let (mut a, mut w) = (cur[k] * omega[k], omega[k]);
                for &m in &nb {
                    a += cur[m] * omega[m];
                    w += omega[m];
                }
                a / w
            })
            .collect();
        cur = next;
    }
    cur
}

/// Finds the map's dominant lights and the remainder. `saturated` (one flag per pixel, e.g. the
/// capture's coverage B channel > ½) marks values that are lower bounds. The map should be sanitised
/// (no NaN/Inf/negative: [`EnvMap::sanitize`]); any left are treated as 0.
pub fn extract(
    map: &EnvMap,
    saturated: Option<&[bool]>,
    opts: &LightOptions,
) -> Result<Extraction, LightError> {
    let o = opts;
    if !(o.relative_threshold > 0.0 && o.relative_threshold < 1.0) {
        return Err(LightError::Invalid(format!(
            "relative threshold must be in (0, 1) (got {})",
            o.relative_threshold
        )));
    }
    if !(o.contrast >= 1.0 && o.contrast.is_finite()) {
        return Err(LightError::Invalid(format!(
            "contrast must be ≥ 1 (got {})",
            o.contrast
        )));
    }
    if !(0.0..=1.0).contains(&o.min_share) {
        return Err(LightError::Invalid(format!(
            "minimum share must be in [0, 1] (got {})",
            o.min_share
        )));
    }
    if o.max_solid_angle.is_nan() || o.max_solid_angle <= 0.0 {
        return Err(LightError::Invalid(format!(
            "maximum solid angle must be > 0 (got {})",
            o.max_solid_angle
        )));
    }
    let s = map.shape();
    let n = s.pixel_count();
    if let Some(m) = saturated {
        if m.len() != n {
            return Err(LightError::Invalid(format!(
                "saturation mask has {} entries for a map of {n} pixels",
                m.len()
            )));
        }
    }
    let clean = |v: f32| if v.is_finite() && v > 0.0 { v } else { 0.0 };
    let px: Vec<[f32; 3]> = map.data().iter().map(|p| p.map(clean)).collect();
    let omega = s.solid_angles();
    let dirs: Vec<DVec3> = (0..n)
        .map(|k| s.sample_dir(k % s.width, k / s.width))
        .collect();
    let y: Vec<f64> = px.iter().map(|&p| luminance(p) as f64).collect();
    let median = weighted_median(&y, &omega);
    let floor = o.contrast * median;
    let ys = smoothed(s, &y, &omega, o.smoothing);

    let mut order: Vec<usize> = (0..n).filter(|&k| omega[k] > 0.0).collect();
    order.sort_by(|&a, &b| ys[b].total_cmp(&ys[a]));
    // Region id + 1 of every examined pixel (candidates and rejected regions); 0 = free.
    let mut owner = vec![0u32; n];
    let mut in_light = vec![false; n];
    let mut cands: Vec<(Vec<usize>, [f64; 3])> = Vec::new();
    let mut nb = Vec::with_capacity(9);
    let mut stop = String::new();
    let mut regions = 0u32;
    for &seed in &order {
        if owner[seed] != 0 {
            continue;
        }
        if ys[seed] <= floor || ys[seed] <= 0.0 {
            stop = format!(
                "no further pixel is above {} × the median luminance ({:.4e})",
                o.contrast, median
            );
            break;
        }
        if cands.len() >= 64 {
            stop = "64 candidate regions examined".into();
            break;
        }
        let thr = (o.relative_threshold * ys[seed]).max(floor);
        // Flood fill.
        regions += 1;
        let id = regions;
        let mut region = vec![seed];
        owner[seed] = id;
        let mut q = 0;
        let (mut area, mut peak) = (0.0, 0.0f64);
        while q < region.len() {
            let k = region[q];
            q += 1;
            area += omega[k];
            peak = peak.max(y[k]);
            neighbours(s, k % s.width, k / s.width, &mut nb);
            for &m in &nb {
                if owner[m] == 0 && omega[m] > 0.0 && ys[m] >= thr {
                    owner[m] = id;
                    region.push(m);
                }
            }
        }
        // The ring: pixels touching the region, outside it and outside any light.
        let mut ring = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for &k in &region {
            neighbours(s, k % s.width, k / s.width, &mut nb);
            for &m in &nb {
                if omega[m] > 0.0 && owner[m] != id && !in_light[m] && seen.insert(m) {
                    ring.push(m);
                }
            }
        }
        let (mut fill, mut wsum) = ([0.0f64; 3], 0.0);
        for &m in &ring {
            for c in 0..3 {
                fill[c] += px[m][c] as f64 * omega[m];
            }
            wsum += omega[m];
        }
        if wsum > 0.0 {
            fill = fill.map(|v| v / wsum);
        }
        let y_ring = luminance(fill.map(|v| v as f32)) as f64;
        if peak < o.contrast * y_ring || area > o.max_solid_angle {
            continue; // not a light: its pixels stay taken so they seed nothing
        }
        for &k in &region {
            in_light[k] = true;
        }
        cands.push((region, fill));
    }
    if stop.is_empty() {
        stop = "every pixel examined".into();
    }
    let ncand = cands.len();

    // Lights from the candidates; remainder keeps min(L, ring) under each.
    let mut rem = px.clone();
    let mut excess = vec![[0.0f32; 3]; n];
    let mut lights: Vec<Light> = Vec::new();
    for (region, fill) in &cands {
        let mut power = [0.0f64; 3];
        let mut centroid = DVec3::ZERO;
        let mut peak = 0.0f64;
        let mut area = 0.0;
        let mut sat = 0;
        for &k in region {
            let r = [0, 1, 2].map(|c| px[k][c].min(fill[c] as f32));
            let e = [0, 1, 2].map(|c| px[k][c] - r[c]);
            rem[k] = r;
            excess[k] = e;
            for c in 0..3 {
                power[c] += (px[k][c] as f64 - r[c] as f64) * omega[k];
            }
            centroid += dirs[k] * (luminance(e) as f64 * omega[k]);
            peak = peak.max(y[k]);
            area += omega[k];
            if saturated.is_some_and(|m| m[k]) {
                sat += 1;
            }
        }
        let lum = lum64(power);
        let dir = if centroid.length_squared() > 0.0 {
            centroid.normalize()
        } else {
            dirs[region[0]]
        };
        let y_ring = lum64(*fill);
        let sa = if peak > y_ring {
            (lum / (peak - y_ring)).min(area)
        } else {
            area
        };
        // Share of a facing surface's irradiance (cosine-weighted, both integrals over the same pixels).
        let (mut e_all, mut e_light) = (0.0f64, 0.0f64);
        for k in 0..n {
            let c = dirs[k].dot(dir);
            if c > 0.0 && omega[k] > 0.0 {
                e_all += y[k] * omega[k] * c;
            }
        }
        for &k in region {
            let c = dirs[k].dot(dir).max(0.0);
            e_light += luminance(excess[k]) as f64 * omega[k] * c;
        }
        let share = if e_all > 0.0 { e_light / e_all } else { 0.0 };
        let cos_a = (1.0 - sa / (2.0 * std::f64::consts::PI)).clamp(-1.0, 1.0);
        lights.push(Light {
            direction: dir.to_array(),
            solid_angle: sa,
            cone_half_angle_deg: cos_a.acos().to_degrees(),
            region_solid_angle: area,
            pixel_count: region.len(),
            power,
            luminance_power: lum,
            radiance: power.map(|p| p / sa.max(1e-300)),
            colour: power.map(|p| p / lum.max(1e-300)),
            peak_luminance: peak,
            surroundings: *fill,
            share,
            saturated_pixels: sat,
            clipped: saturated.map(|_| sat > 0),
            pixels: region.clone(),
        });
    }
    // Stopping rule: largest shares first, keep those above min_share, at most max_lights; pixels of
    // dropped candidates go back into the remainder unchanged.
    let mut idx: Vec<usize> = (0..lights.len()).collect();
    idx.sort_by(|&a, &b| lights[b].share.total_cmp(&lights[a].share));
    let mut kept = Vec::new();
    let mut dropped_share = 0;
    let mut dropped_count = 0;
    for &k in &idx {
        if lights[k].share < o.min_share {
            dropped_share += 1;
        } else if kept.len() >= o.max_lights {
            dropped_count += 1;
        } else {
            kept.push(k);
            continue;
        }
        for &p in &lights[k].pixels {
            rem[p] = px[p];
            excess[p] = [0.0; 3];
        }
    }
    let mut out_lights: Vec<Light> = kept.iter().map(|&k| lights[k].clone()).collect();
    out_lights.sort_by(|a, b| b.share.total_cmp(&a.share));
    let mut why = format!(
        "{} light(s) from {ncand} candidate region(s); search stopped: {stop}",
        out_lights.len()
    );
    if dropped_share > 0 {
        why += &format!(
            "; {dropped_share} candidate(s) carried less than {:.1} % of the irradiance facing them",
            100.0 * o.min_share
        );
    }
    if dropped_count > 0 {
        why += &format!("; {dropped_count} more above the limit of {}", o.max_lights);
    }
    let remainder = EnvMap::from_data(s, rem).expect("shape matches");
    let energy_map = energy(&px, &omega);
    let energy_remainder = energy(remainder.data(), &omega);
    let mut energy_lights = [0.0f64; 3];
    for l in &out_lights {
        for (e, p) in energy_lights.iter_mut().zip(l.power) {
            *e += p;
        }
    }
    let energy_relative_error = (0..3)
        .map(|c| {
            (energy_remainder[c] + energy_lights[c] - energy_map[c]).abs()
                / energy_map[c].max(1e-300)
        })
        .fold(0.0, f64::max);
    Ok(Extraction {
        lights: out_lights,
        remainder,
        excess,
        report: LightReport {
            energy_map,
            energy_remainder,
            energy_lights,
            energy_relative_error,
            median_luminance: median,
            candidates: ncand,
            stop: why,
            options: *o,
        },
    })
}

/// A ground-truth light and the found light matched to it ([`match_lights`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LightMatch {
    /// Index into the truth's lights.
    pub truth: usize,
    /// Index into the found lights; `None` = no found light within the angle limit was left.
    pub found: Option<usize>,
    /// Angle between the two directions, degrees.
    pub angle_deg: Option<f64>,
    /// Found luminance power / the truth's.
    pub power_ratio: Option<f64>,
}

/// One-to-one matching of found lights to ground-truth lights.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Matching {
    /// One entry per truth light, in the truth's order.
    pub pairs: Vec<LightMatch>,
    /// Found lights matched to no truth light (indices).
    pub unmatched_found: Vec<usize>,
    /// The angle limit used, degrees.
    pub max_angle_deg: f64,
}

/// Matches `found` to `truth` one to one, greedily by power: the truth's lights in order of falling
/// luminance power each take the nearest found light not yet taken, if it is within
/// `max_angle_deg`. Why greedy by power rather than a least-total-angle assignment: the strongest
/// light's shadow is the one that shows, so it must not give up its match to improve weaker ones.
/// Nearest-per-truth matching (what was reported before) let several truth lights claim the same
/// found light and hid the ones the capture missed.
pub fn match_lights(truth: &[Light], found: &[Light], max_angle_deg: f64) -> Matching {
    let mut order: Vec<usize> = (0..truth.len()).collect();
    order.sort_by(|&a, &b| {
        truth[b]
            .luminance_power
            .total_cmp(&truth[a].luminance_power)
    });
    let mut taken = vec![false; found.len()];
    let mut pairs: Vec<LightMatch> = (0..truth.len())
        .map(|t| LightMatch {
            truth: t,
            found: None,
            angle_deg: None,
            power_ratio: None,
        })
        .collect();
    for &t in &order {
        let best = (0..found.len())
            .filter(|&f| !taken[f])
            .map(|f| {
                let c = truth[t].dir().dot(found[f].dir()).clamp(-1.0, 1.0);
                (f, c.acos().to_degrees())
            })
            .filter(|&(_, a)| a <= max_angle_deg)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((f, a)) = best {
            taken[f] = true;
            pairs[t].found = Some(f);
            pairs[t].angle_deg = Some(a);
            pairs[t].power_ratio =
                Some(found[f].luminance_power / truth[t].luminance_power.max(1e-300));
        }
    }
    Matching {
        pairs,
        unmatched_found: (0..found.len()).filter(|&f| !taken[f]).collect(),
        max_angle_deg,
    }
}

/// Rec.709 luminance in f64.
fn lum64(p: [f64; 3]) -> f64 {
    0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]
}

fn energy(px: &[[f32; 3]], omega: &[f64]) -> [f64; 3] {
    let mut e = [0.0f64; 3];
    for (p, &w) in px.iter().zip(omega) {
        if w > 0.0 {
            for c in 0..3 {
                e[c] += p[c] as f64 * w;
            }
        }
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A map of `sky(d)` plus uniform discs (centre, angular radius, radiance), each pixel the
    /// footprint mean over 16×16 sub-points where a disc is near (exact to ≪ 1 % for the power).
    fn disc_map(
        s: MapShape,
        sky: impl Fn(DVec3) -> [f32; 3],
        discs: &[(DVec3, f64, [f32; 3])],
    ) -> EnvMap {
        let px_angle = (4.0 * PI / s.pixel_count() as f64).sqrt() * 3.0;
        let mut data = Vec::with_capacity(s.pixel_count());
        for j in 0..s.height {
            for i in 0..s.width {
                let d0 = s.pixel_dir(i, j);
                let near = discs
                    .iter()
                    .any(|(c, r, _)| d0.dot(*c).clamp(-1.0, 1.0).acos() < r + px_angle);
                if !near {
                    data.push(sky(d0));
                    continue;
                }
                let (mut acc, mut ws) = ([0.0f64; 3], 0.0);
                s.footprint_samples(i, j, 16, |d, w| {
                    let mut v = sky(d).map(|x| x as f64);
                    for (c, r, l) in discs {
                        if d.dot(*c) >= r.cos() {
                            for k in 0..3 {
                                v[k] += l[k] as f64;
                            }
                        }
                    }
                    for k in 0..3 {
                        acc[k] += w * v[k];
                    }
                    ws += w;
                });
                data.push(if ws > 0.0 {
                    acc.map(|v| (v / ws) as f32)
                } else {
                    sky(d0)
                });
            }
        }
        EnvMap::from_data(s, data).unwrap()
    }

    fn sky(d: DVec3) -> [f32; 3] {
        if d.z > 0.0 {
            let g = 1.0 + 0.5 * d.z as f32;
            [0.3 * g, 0.5 * g, 1.0 * g]
        } else {
            [0.2, 0.18, 0.15]
        }
    }

    fn dir(elev_deg: f64, az_deg: f64) -> DVec3 {
        let (e, a) = (elev_deg.to_radians(), az_deg.to_radians());
        DVec3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin())
    }

    fn cap(r: f64) -> f64 {
        2.0 * PI * (1.0 - r.cos())
    }

    fn check_sun(s: MapShape, sun: DVec3) {
        let r = 1.5f64.to_radians();
        let l = [3.0e4f32, 2.8e4, 2.5e4];
        let map = disc_map(s, sky, &[(sun, r, l)]);
        let ex = extract(&map, None, &LightOptions::default()).unwrap();
        assert_eq!(ex.lights.len(), 1, "{:?}", ex.report.stop);
        let lt = &ex.lights[0];
        let ang = lt.dir().dot(sun).clamp(-1.0, 1.0).acos().to_degrees();
        assert!(ang < 0.1, "{:?}: direction off by {ang}°", s.layout);
        let mut worst = 0.0f64;
        for (c, lc) in l.iter().enumerate() {
            let want = *lc as f64 * cap(r);
            let e = (lt.power[c] - want).abs() / want;
            worst = worst.max(e);
            assert!(
                e < 0.01,
                "{:?}: power[{c}] {} vs {want} ({e})",
                s.layout,
                lt.power[c]
            );
        }
        let e = (lt.solid_angle - cap(r)).abs() / cap(r);
        eprintln!(
            "{:?}: direction {ang:.4}°, power {:.3} %, solid angle {:.2} %, energy {:.1e}",
            s.layout,
            100.0 * worst,
            100.0 * e,
            ex.report.energy_relative_error
        );
        assert!(
            e < 0.05,
            "{:?}: solid angle {} vs {} ({e})",
            s.layout,
            lt.solid_angle,
            cap(r)
        );
        assert!(ex.report.energy_relative_error < 1e-4, "{:?}", ex.report);
        assert!(lt.share > 0.5 && lt.clipped.is_none());
        // The remainder is the sky where the sun was (within the gradient across the disc).
        let rp = ex.remainder.sample(sun);
        let want = sky(sun);
        for c in 0..3 {
            assert!(
                (rp[c] - want[c]).abs() < 0.02 * want[c],
                "{rp:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn known_sun_on_a_sky_is_found_with_its_direction_power_and_size() {
        check_sun(MapShape::equirect(256), dir(35.3, 40.7));
        check_sun(MapShape::angular(384), dir(21.0, -113.0));
        // On a cube edge and corner region: the region must join across faces.
        check_sun(MapShape::cube(128), DVec3::new(1.0, 1.0, 0.9).normalize());
    }

    #[test]
    fn energy_of_remainder_plus_lights_is_the_maps() {
        let map = disc_map(
            MapShape::equirect(128),
            sky,
            &[
                (dir(60.0, 10.0), 0.04, [500.0, 400.0, 300.0]),
                (dir(10.0, 200.0), 0.1, [80.0, 90.0, 100.0]),
            ],
        );
        let ex = extract(&map, None, &LightOptions::default()).unwrap();
        assert!(!ex.lights.is_empty());
        let em = map.energy();
        let er = ex.remainder.energy();
        for c in 0..3 {
            let lights: f64 = ex.lights.iter().map(|l| l.power[c]).sum();
            let e = (er[c] + lights - em[c]).abs() / em[c];
            assert!(e < 1e-4, "channel {c}: {e}");
        }
        // Per pixel too: remainder + excess = map.
        for k in 0..map.data().len() {
            for c in 0..3 {
                let s = ex.remainder.data()[k][c] + ex.excess[k][c];
                assert!((s - map.data()[k][c]).abs() <= 1e-6 * map.data()[k][c].abs().max(1.0));
            }
        }
    }

    #[test]
    fn two_lamps_in_a_dark_room_are_two_lights() {
        let room = |d: DVec3| {
            let v = 0.05 + 0.02 * d.x as f32;
            [v, v, v * 0.9]
        };
        let (a, b) = (dir(40.0, 30.0), dir(25.0, 150.0));
        let r = 3.0f64.to_radians();
        let map = disc_map(
            MapShape::equirect(128),
            room,
            &[(a, r, [50.0, 45.0, 40.0]), (b, r, [30.0, 30.0, 30.0])],
        );
        let ex = extract(&map, None, &LightOptions::default()).unwrap();
        assert_eq!(ex.lights.len(), 2, "{}", ex.report.stop);
        // Largest share first: the brighter lamp.
        for (lt, (d, l)) in ex.lights.iter().zip([(a, 50.0), (b, 30.0)]) {
            let ang = lt.dir().dot(d).acos().to_degrees();
            assert!(ang < 0.2, "{ang}");
            let want = l * cap(r);
            assert!(
                (lt.power[0] - want).abs() < 0.02 * want,
                "{} vs {want}",
                lt.power[0]
            );
        }
    }

    #[test]
    fn overcast_sky_has_no_lights() {
        // CIE standard overcast: L(θ) ∝ (1 + 2 cos θ)/3; a darker ground.
        let overcast = |d: DVec3| {
            let v = if d.z > 0.0 {
                (1.0 + 2.0 * d.z as f32) / 3.0
            } else {
                0.1
            };
            [v, v, v * 1.05]
        };
        for s in [MapShape::equirect(128), MapShape::cube(64)] {
            let map = EnvMap::from_fn(s, overcast);
            let ex = extract(&map, None, &LightOptions::default()).unwrap();
            assert!(ex.lights.is_empty(), "{:?}", ex.lights);
            assert_eq!(ex.remainder.data(), map.data());
            assert!(ex.report.stop.contains("0 light"), "{}", ex.report.stop);
        }
    }

    #[test]
    fn weak_light_is_refused_by_the_share_rule() {
        // A small disc far above the sky but carrying ~2.5 % of the irradiance facing it.
        let d = dir(50.0, 0.0);
        let map = disc_map(
            MapShape::equirect(128),
            sky,
            &[(d, 0.02, [40.0, 40.0, 40.0])],
        );
        let ex = extract(&map, None, &LightOptions::default()).unwrap();
        assert!(ex.lights.is_empty());
        assert_eq!(ex.report.candidates, 1);
        assert!(
            ex.report.stop.contains("less than 5.0 %"),
            "{}",
            ex.report.stop
        );
        // With no share threshold it is kept.
        let o = LightOptions {
            min_share: 0.0,
            ..Default::default()
        };
        assert_eq!(extract(&map, None, &o).unwrap().lights.len(), 1);
    }

    #[test]
    fn saturated_capture_pixels_flag_a_clipped_light() {
        let sun = dir(30.0, 0.0);
        let s = MapShape::equirect(64);
        let map = disc_map(s, sky, &[(sun, 0.05, [1.0e3; 3])]);
        let mut mask = vec![false; s.pixel_count()];
        let (i, j) = s.nearest_pixel(sun);
        mask[j * s.width + i] = true;
        let ex = extract(&map, Some(&mask), &LightOptions::default()).unwrap();
        assert_eq!(ex.lights[0].clipped, Some(true));
        assert_eq!(ex.lights[0].saturated_pixels, 1);
        let none = vec![false; s.pixel_count()];
        let ex = extract(&map, Some(&none), &LightOptions::default()).unwrap();
        assert_eq!(ex.lights[0].clipped, Some(false));
        assert!(extract(&map, Some(&none[1..]), &LightOptions::default()).is_err());
    }

    /// A `cols`×`rows` grid of 3×3-pixel panes of radiance `l` parted by 1-pixel mullions of 0
    /// (hall's windows: DWAB ringing clamped to 0 between panes), drawn into an equirect sky.
    fn pane_window(s: MapShape, i0: usize, j0: usize, cols: usize, rows: usize, l: f32) -> EnvMap {
        let mut map = EnvMap::from_fn(s, sky);
        for j in j0..j0 + 4 * rows - 1 {
            for i in i0..i0 + 4 * cols - 1 {
                let pane = (i - i0) % 4 != 3 && (j - j0) % 4 != 3;
                map.data_mut()[j * s.width + i] = if pane { [l, l, l * 0.9] } else { [0.0; 3] };
            }
        }
        map
    }

    /// The 3×3 Ω-weighted mean of the radiance on the sphere (energy kept to ~1e-3): about the blur
    /// a capture's splatting and orientation residuals leave.
    fn blurred(map: &EnvMap) -> EnvMap {
        let s = map.shape();
        let om = s.solid_angles();
        let mut nb = Vec::new();
        let data = (0..s.pixel_count())
            .map(|k| {
                neighbours(s, k % s.width, k / s.width, &mut nb);
                let (mut a, mut w) = ([0.0f64; 3], 0.0);
                for &m in nb.iter().chain([k].iter()) {
                    for (ac, &v) in a.iter_mut().zip(&map.data()[m]) {
                        *ac += v as f64 * om[m];
                    }
                    w += om[m];
                }
                a.map(|v| (v / w) as f32)
            })
            .collect();
        EnvMap::from_data(s, data).unwrap()
    }

    #[test]
    fn a_window_of_panes_is_one_light_and_its_blurred_capture_agrees() {
        // 4×3 panes of 60 at 1.4°/pixel (a 21°×15° window) on the sky gradient.
        let s = MapShape::equirect(128);
        let sharp = pane_window(s, 40, 40, 4, 3, 60.0);
        let soft = blurred(&sharp);
        let o = LightOptions::default();
        let (a, b) = (
            extract(&sharp, None, &o).unwrap(),
            extract(&soft, None, &o).unwrap(),
        );
        assert_eq!(a.lights.len(), 1, "{}", a.report.stop);
        assert_eq!(b.lights.len(), 1, "{}", b.report.stop);
        let ang = a.lights[0].dir().dot(b.lights[0].dir()).acos().to_degrees();
        let pr = b.lights[0].luminance_power / a.lights[0].luminance_power;
        eprintln!("pane window: sharp vs blurred {ang:.4}°, power ratio {pr:.4}");
        assert!(ang < 0.1, "{ang}°");
        assert!((pr - 1.0).abs() < 0.01, "{pr}");
        // Grown on the raw pixels (the old rule) the sharp window falls apart into its panes.
        let raw = LightOptions {
            smoothing: 0,
            min_share: 0.0,
            max_lights: 64,
            ..o
        };
        assert!(extract(&sharp, None, &raw).unwrap().lights.len() >= 6);
    }

    #[test]
    fn matching_is_one_to_one_and_by_power() {
        let light = |el: f64, az: f64, p: f64| Light {
            direction: dir(el, az).to_array(),
            solid_angle: 1e-3,
            cone_half_angle_deg: 1.0,
            region_solid_angle: 1e-3,
            pixel_count: 1,
            power: [p; 3],
            luminance_power: p,
            radiance: [p; 3],
            colour: [1.0; 3],
            peak_luminance: p,
            surroundings: [0.0; 3],
            share: 0.1,
            saturated_pixels: 0,
            clipped: None,
            pixels: vec![],
        };
        // Two truth lights 2° apart, one found light between them, nearer the weaker one; a found
        // light far from everything.
        let truth = [light(30.0, 0.0, 1.0), light(30.0, 2.0, 3.0)];
        let found = [light(30.0, 0.8, 2.9), light(-20.0, 90.0, 1.0)];
        let m = match_lights(&truth, &found, 5.0);
        // The stronger truth light (index 1) takes it although it is farther; the weaker is unmatched.
        assert_eq!(m.pairs[1].found, Some(0));
        assert!((m.pairs[1].angle_deg.unwrap() - 1.04).abs() < 0.02);
        assert!((m.pairs[1].power_ratio.unwrap() - 2.9 / 3.0).abs() < 1e-12);
        assert_eq!(m.pairs[0].found, None);
        assert_eq!(m.unmatched_found, vec![1]);
        assert_eq!(
            match_lights(&truth, &found, 0.5).unmatched_found,
            vec![0, 1]
        );
    }

    #[test]
    fn bad_values_and_options() {
        let s = MapShape::equirect(32);
        let mut map = EnvMap::constant(s, [1.0; 3]);
        map.data_mut()[5] = [f32::NAN, f32::INFINITY, -3.0];
        let ex = extract(&map, None, &LightOptions::default()).unwrap();
        assert!(ex.lights.is_empty());
        for o in [
            LightOptions {
                relative_threshold: 0.0,
                ..Default::default()
            },
            LightOptions {
                contrast: f64::NAN,
                ..Default::default()
            },
            LightOptions {
                min_share: 2.0,
                ..Default::default()
            },
        ] {
            assert!(extract(&map, None, &o).is_err());
        }
    }
}
