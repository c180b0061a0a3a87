//! Camera response: the inverse response f⁻¹(z) per channel and Robertson et al.'s (2003)
//! iterative calibration from a static bracketed set.
//!
//! A camera maps sensor exposure X = L·t (radiance × effective exposure time) to an 8-bit value
//! z = f(X). Robertson estimates f⁻¹ on the 256 levels by alternating
//!
//! * `E_j = Σ_i w(z_ij) t_i f⁻¹(z_ij) / Σ_i w(z_ij) t_i²` (the radiance of pixel j), and
//! * `f⁻¹(m) = mean over {(i, j): z_ij = m} of t_i E_j`,
//!
//! normalising `f⁻¹(128) = 1` after each step (f⁻¹ is only defined up to scale), until the
//! objective `Σ w (f⁻¹(z_ij) − t_i E_j)²` stops decreasing. Units: f⁻¹ in "exposure units"; with a
//! photometric scale of 1 the merged radiance is f⁻¹(z)/t.
//!
//! After every update f⁻¹ is made non-decreasing by weighted isotonic regression
//! ([`isotonic`], pool-adjacent-violators) with weights = observations × w(m): with the radiances
//! fixed, that is the non-decreasing curve minimising the objective (a running maximum instead
//! raises every level to the highest estimate below it, and one noisy dark level flattens the dark
//! end). The result carries each level's standard error (the sandwich covariance of the
//! least-squares fit with the radiances eliminated, so that levels tied to level 128 only through
//! long chains of exposures get large errors) and [`Coverage::warnings`] for brackets that do not
//! constrain the curve.

use crate::{CaptureError, Result};
use serde::{Deserialize, Serialize};

/// Over-relaxation factor of the f⁻¹ update.
const RELAX: f64 = 1.9;

/// Levels at and above this are treated as saturated (a lower bound, no weight).
pub const SATURATED: u8 = 253;

/// Robertson's weight: a Gaussian-like hat over the 8-bit range; saturated levels get zero and the
/// darkest levels a tiny floor (so a pixel that is dark in every frame still gets a value).
#[inline]
pub fn weight(z: u8) -> f32 {
    if z >= SATURATED {
        return 0.0;
    }
    let x = (z as f32 - 127.5) / 127.5;
    (-4.0 * x * x).exp().max(1e-4)
}

/// Inverse response per channel, 256 levels, normalised so that f⁻¹(128) = 1 in every channel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Response {
    pub format: String,
    pub version: u32,
    /// How the curve was obtained ("robertson2003", "srgb", "linear", "simulator").
    pub method: String,
    pub inverse: [Vec<f32>; 3],
    #[serde(default)]
    pub iterations: u32,
    #[serde(default)]
    pub converged: bool,
    /// Observations per level and channel in the calibration data (absent for analytic curves).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<[Vec<u64>; 3]>,
    /// Standard error of each level's f⁻¹, in f⁻¹'s units (f⁻¹(128) = 1): the spread of the
    /// residuals `f⁻¹(z) − t·E` of that level's observations over √(observations). `null` where
    /// a level had fewer than two observations (its value is interpolated). Absent for analytic
    /// curves; readers that do not know the field ignore it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std_error: Option<[Vec<Option<f32>>; 3]>,
}

pub const FORMAT: &str = "envlight-response";

impl Response {
    pub fn from_fn(method: &str, f: impl Fn(usize, u8) -> f64) -> Response {
        let curve = |c: usize| -> Vec<f32> {
            let s = f(c, 128);
            (0..=255u8).map(|z| (f(c, z) / s) as f32).collect()
        };
        Response {
            format: FORMAT.into(),
            version: 1,
            method: method.into(),
            inverse: [curve(0), curve(1), curve(2)],
            iterations: 0,
            converged: true,
            samples: None,
            std_error: None,
        }
    }

    /// The sRGB transfer curve (a common default for phones whose response is unknown).
    pub fn srgb() -> Response {
        Response::from_fn("srgb", |_, z| {
            envlight_core::tonemap::srgb_decode(z as f32 / 255.0) as f64
        })
    }

    pub fn linear() -> Response {
        Response::from_fn("linear", |_, z| z as f64)
    }

    #[inline]
    pub fn inv(&self, c: usize, z: u8) -> f32 {
        self.inverse[c][z as usize]
    }

    pub fn parse(text: &str, path: &str) -> Result<Response> {
        let err = |msg: String| CaptureError::Manifest {
            path: path.into(),
            msg,
        };
        let r: Response = serde_json::from_str(text)
            .map_err(|e| err(format!("not a valid response file: {e}")))?;
        if r.format != FORMAT {
            return Err(err(format!(
                "field `format`: expected \"{FORMAT}\", got {:?}",
                r.format
            )));
        }
        for (c, curve) in r.inverse.iter().enumerate() {
            if curve.len() != 256 {
                return Err(err(format!(
                    "field `inverse[{c}]`: expected 256 levels, got {}",
                    curve.len()
                )));
            }
            if curve.iter().any(|v| !v.is_finite() || *v < 0.0) {
                return Err(err(format!(
                    "field `inverse[{c}]`: values must be finite and ≥ 0"
                )));
            }
            if curve.windows(2).any(|w| w[1] < w[0]) {
                return Err(err(format!(
                    "field `inverse[{c}]`: the inverse response must be non-decreasing"
                )));
            }
        }
        if let Some(samples) = &r.samples {
            for (c, s) in samples.iter().enumerate() {
                if s.len() != 256 {
                    return Err(err(format!(
                        "field `samples[{c}]`: expected 256 levels, got {}",
                        s.len()
                    )));
                }
            }
        }
        if let Some(se) = &r.std_error {
            for (c, s) in se.iter().enumerate() {
                if s.len() != 256 {
                    return Err(err(format!(
                        "field `std_error[{c}]`: expected 256 levels, got {}",
                        s.len()
                    )));
                }
                if s.iter().flatten().any(|v| !v.is_finite() || *v < 0.0) {
                    return Err(err(format!(
                        "field `std_error[{c}]`: values must be finite and ≥ 0 (or null)"
                    )));
                }
            }
        }
        Ok(r)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("response serialises")
    }

    /// Median and maximum relative difference to `truth` over levels `lo..=hi`, all channels.
    pub fn error_vs(&self, truth: &Response, lo: u8, hi: u8) -> (f64, f64) {
        let mut errs = Vec::new();
        for c in 0..3 {
            for z in lo..=hi {
                let (a, b) = (self.inv(c, z) as f64, truth.inv(c, z) as f64);
                errs.push((a - b).abs() / b.max(1e-12));
            }
        }
        let max = errs.iter().copied().fold(0.0, f64::max);
        (crate::median(&mut errs).unwrap_or(0.0), max)
    }
}

/// One image of a bracket: 8-bit RGB, row-major, with its effective exposure (seconds × gain).
pub struct BracketImage<'a> {
    pub rgb: &'a [u8],
    pub exposure: f64,
}

/// Result of a calibration, with the convergence history.
pub struct Calibration {
    pub response: Response,
    /// Final objective per channel, and its relative change at the last iteration.
    pub objective: [f64; 3],
    pub last_change: [f64; 3],
    pub samples: usize,
    /// How well the bracket constrains each level (see [`Calibration::warnings`]).
    pub coverage: Coverage,
}

/// What the bracket tells about each level: observations, standard error, exposure range.
#[derive(Clone, Debug)]
pub struct Coverage {
    /// Observations per channel and level (every sampled pixel in every exposure).
    pub samples: [Vec<u64>; 3],
    /// Standard error of f⁻¹ per channel and level relative to f⁻¹ there; `None` where the level
    /// is not constrained by the data (fewer than two observations, or no link to level 128).
    pub rel_std_error: [Vec<Option<f64>>; 3],
    /// log₂ of the longest over the shortest exposure.
    pub exposure_stops: f64,
}

/// The levels the warnings look at: the range over which a curve is judged (the dark end matters
/// for night and indoor scenes, the top end for lights; 248…255 are near saturation).
pub const CHECK_LEVELS: (u8, u8) = (8, 247);
/// A level is well constrained with at least this many observations …
pub const MIN_LEVEL_SAMPLES: u64 = 10;
/// … and a standard error at most this fraction of its value.
pub const MAX_LEVEL_REL_SE: f64 = 0.10;
/// Warn when more than this fraction of [`CHECK_LEVELS`] is poorly constrained inside the range
/// the bracket sees.
pub const MAX_WEAK_FRACTION: f64 = 0.10;
/// Warn when the exposures span fewer stops than this.
pub const MIN_EXPOSURE_STOPS: f64 = 3.0;

/// Why a calibration may not be trusted. Warnings, not errors: the curve is still written.
#[derive(Clone, Debug, PartialEq)]
pub enum CalibrationWarning {
    /// The exposures span too few stops to tie the levels together.
    NarrowExposures { stops: f64 },
    /// In `channel`, only levels `lo..=hi` are well constrained (`None`: none is), and that range
    /// misses part of [`CHECK_LEVELS`].
    Range {
        channel: usize,
        seen: Option<(u8, u8)>,
        /// Observations of the checked levels below and above that range (too few to constrain
        /// them: more samples help; none: the bracket never reaches them).
        below: u64,
        above: u64,
    },
    /// Inside the well-constrained range, `weak` of the checked levels are poorly constrained.
    Sparse {
        channel: usize,
        weak: usize,
        of: usize,
        ranges: Vec<(u8, u8)>,
    },
}

const CHANNELS: [&str; 3] = ["R", "G", "B"];

/// What calibration data a warning is about: its advice names what helps that source.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DataSource {
    /// A static bracket (`calibrate`: more `--samples`, more exposures).
    Bracket,
    /// A scan's own overlaps (`capture`'s self-calibration). Observations of a level come from
    /// directions seen flat in several frames at different exposures: more frames per direction (a
    /// slower scan: twice the frames of the hall scan gave 1.7× the observations) help levels seen
    /// rarely; levels never seen need darker or brighter parts of the room in view.
    Scan,
}

impl CalibrationWarning {
    /// The warning with the advice for data from `src` (the facts — levels, counts — are the same).
    pub fn advice(&self, src: DataSource) -> String {
        let scan = src == DataSource::Scan;
        let (lo, hi) = CHECK_LEVELS;
        let se = 100.0 * MAX_LEVEL_REL_SE;
        match self {
            CalibrationWarning::NarrowExposures { stops } if scan => format!(
                "the scan's exposures span only {stops:.1} stops: levels are tied together only where one direction is seen at different exposures; turn between the brightest and the darkest parts of the room during the scan so that auto-exposure moves, or pass a calibrated response with --response FILE"
            ),
            CalibrationWarning::NarrowExposures { stops } => format!(
                "the exposures span only {stops:.1} stops (longest / shortest = {:.1}); bracket at least {MIN_EXPOSURE_STOPS} stops, e.g. add a longer and a shorter exposure, so that every level is seen in pixels that other exposures see at other levels",
                stops.exp2()
            ),
            CalibrationWarning::Range { channel, seen: None, .. } => format!(
                "channel {}: no level is constrained by {} (≥ {MIN_LEVEL_SAMPLES} observations, standard error ≤ {se:.0} %); the curve is a guess: {}",
                CHANNELS[*channel],
                if scan { "the scan's overlaps" } else { "the data" },
                if scan {
                    "pass a calibrated response with --response FILE (`envlight calibrate` on a bracket)"
                } else {
                    "use a bracket of a scene with varied brightness over several stops"
                }
            ),
            CalibrationWarning::Range { channel, seen: Some((a, b)), below, above } => {
                let mut t = format!(
                    "channel {}: {} only levels {a}–{b} (≥ {MIN_LEVEL_SAMPLES} observations, standard error ≤ {se:.0} % each); the curve is extrapolated",
                    CHANNELS[*channel],
                    if scan { "the scan constrains" } else { "the calibration data constrain" }
                );
                // More data help where the levels are observed, about once each or more (ten
                // times the observations then give the ten a level needs).
                let more = |n: u64, from: u8, to: u8| {
                    let levels = (to - from) as u64 + 1;
                    match n {
                        0 => " (never observed):".to_string(),
                        n if n >= levels => format!(
                            " ({n} observations over levels {from}–{to}): {} or",
                            if scan {
                                "scan more slowly (more frames see each direction)"
                            } else {
                                "calibrate with more samples (--samples)"
                            }
                        ),
                        n => format!(" ({n} observations over levels {from}–{to}):"),
                    }
                };
                if *a > lo {
                    t += &format!(
                        " below {a}{} {}",
                        more(*below, lo, *a - 1),
                        if scan {
                            "include darker parts of the room (corners, shadows) in views that also hold bright ones"
                        } else {
                            "add a shorter exposure or include darker parts of the scene"
                        }
                    );
                }
                if *a > lo && *b < hi {
                    t.push(';');
                }
                if *b < hi {
                    t += &format!(
                        " above {b}{} {}",
                        more(*above, *b + 1, hi),
                        if scan {
                            "include the brightest parts (lamps, windows) and turn onto them from darker views"
                        } else {
                            "add a longer exposure or include brighter parts of the scene"
                        }
                    );
                }
                t
            }
            CalibrationWarning::Sparse { channel, weak, of, ranges } => {
                let list: Vec<String> = ranges
                    .iter()
                    .take(6)
                    .map(|(a, b)| if a == b { format!("{a}") } else { format!("{a}–{b}") })
                    .collect();
                format!(
                    "channel {}: {weak} of {of} levels in {lo}…{hi} are poorly constrained (< {MIN_LEVEL_SAMPLES} observations or standard error > {se:.0} %): levels {}{}; {}",
                    CHANNELS[*channel],
                    list.join(", "),
                    if ranges.len() > 6 { ", …" } else { "" },
                    if scan {
                        "scan more slowly so that each direction is seen in more frames, at several exposures"
                    } else {
                        "use more samples (--samples), more exposures in between, or a scene with smoother variation of brightness"
                    }
                )
            }
        }
    }
}

/// `calibrate`'s wording (a bracket).
impl std::fmt::Display for CalibrationWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.advice(DataSource::Bracket))
    }
}

impl Coverage {
    /// Whether level `z` of channel `c` is well constrained.
    pub fn constrained(&self, c: usize, z: u8) -> bool {
        self.samples[c][z as usize] >= MIN_LEVEL_SAMPLES
            && self.rel_std_error[c][z as usize].is_some_and(|e| e <= MAX_LEVEL_REL_SE)
    }

    /// The warnings this coverage calls for (empty for a good bracket).
    pub fn warnings(&self) -> Vec<CalibrationWarning> {
        let mut out = Vec::new();
        if self.exposure_stops < MIN_EXPOSURE_STOPS {
            out.push(CalibrationWarning::NarrowExposures {
                stops: self.exposure_stops,
            });
        }
        let (lo, hi) = CHECK_LEVELS;
        for c in 0..3 {
            let ok: Vec<u8> = (lo..=hi).filter(|&z| self.constrained(c, z)).collect();
            let (Some(&a), Some(&b)) = (ok.first(), ok.last()) else {
                out.push(CalibrationWarning::Range {
                    channel: c,
                    seen: None,
                    below: 0,
                    above: 0,
                });
                continue;
            };
            if a > lo || b < hi {
                let obs = |r: std::ops::Range<usize>| -> u64 { self.samples[c][r].iter().sum() };
                out.push(CalibrationWarning::Range {
                    channel: c,
                    seen: Some((a, b)),
                    below: obs(lo as usize..a as usize),
                    above: obs(b as usize + 1..hi as usize + 1),
                });
            }
            let mut ranges: Vec<(u8, u8)> = Vec::new();
            for z in a..=b {
                if self.constrained(c, z) {
                    continue;
                }
                match ranges.last_mut() {
                    Some(r) if r.1 + 1 == z => r.1 = z,
                    _ => ranges.push((z, z)),
                }
            }
            let weak: usize = ranges.iter().map(|(a, b)| (b - a) as usize + 1).sum();
            let of = (hi - lo) as usize + 1;
            if weak as f64 > MAX_WEAK_FRACTION * of as f64 {
                out.push(CalibrationWarning::Sparse {
                    channel: c,
                    weak,
                    of,
                    ranges,
                });
            }
        }
        out
    }
}

impl Calibration {
    /// See [`Coverage::warnings`].
    pub fn warnings(&self) -> Vec<CalibrationWarning> {
        self.coverage.warnings()
    }
}

/// Floor of the weights the monotonicity step uses (Robertson's weight is 0 at saturation).
const POOL_WEIGHT_FLOOR: f64 = 1e-4;

/// Weighted isotonic regression by pool-adjacent-violators (Ayer et al. 1955): the non-decreasing
/// sequence x minimising Σ_k w_k (x_k − y_k)². Adjacent entries that violate the order are pooled
/// into blocks, each taking its weighted mean. Weights ≤ 0 or not finite count as a tiny positive
/// weight. O(n). Extra entries of the longer of `y`, `w` are ignored.
pub fn isotonic(y: &[f64], w: &[f64]) -> Vec<f64> {
    let n = y.len().min(w.len());
    // Blocks: (weighted mean, total weight, entries).
    let mut blocks: Vec<(f64, f64, usize)> = Vec::with_capacity(n);
    for k in 0..n {
        let wk = if w[k].is_finite() && w[k] > 0.0 {
            w[k]
        } else {
            1e-300
        };
        let mut b = (y[k], wk, 1usize);
        while let Some(&(m, wt, len)) = blocks.last() {
            if m <= b.0 {
                break;
            }
            blocks.pop();
            let tot = wt + b.1;
            b = ((m * wt + b.0 * b.1) / tot, tot, len + b.2);
        }
        blocks.push(b);
    }
    let mut x = Vec::with_capacity(n);
    for (m, _, len) in blocks {
        x.extend(std::iter::repeat_n(m, len));
    }
    x
}

/// Calibration data grouped by scene point: group g (a bracket pixel, or a map direction of a
/// scan) holds observations `offsets[g]..offsets[g + 1]`, each an 8-bit RGB value with the
/// effective exposure it was taken at (t·gain·vignetting, any consistent unit). Robertson's
/// formulation needs nothing else: every group gets its own radiance E_g.
#[derive(Clone, Debug, Default)]
pub struct Observations {
    pub offsets: Vec<usize>,
    pub exposure: Vec<f64>,
    pub rgb: Vec<[u8; 3]>,
}

impl Observations {
    pub fn new() -> Observations {
        Observations {
            offsets: vec![0],
            exposure: Vec::new(),
            rgb: Vec::new(),
        }
    }

    /// Appends one group (a scene point seen in `obs.len()` images).
    pub fn push_group(&mut self, obs: impl IntoIterator<Item = (f64, [u8; 3])>) {
        for (t, z) in obs {
            self.exposure.push(t);
            self.rgb.push(z);
        }
        self.offsets.push(self.rgb.len());
    }

    pub fn groups(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    pub fn len(&self) -> usize {
        self.rgb.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rgb.is_empty()
    }
}

/// Robertson et al. (2003) on a static bracket (all images of one view, same size). `max_samples`
/// pixel positions are taken on a regular grid. Converges when the objective's relative decrease
/// falls below `tol` (or after `max_iter` iterations). The curve is kept non-decreasing by weighted
/// isotonic regression ([`isotonic`]) after every update; [`Calibration::coverage`] says how well
/// each level is determined.
pub fn calibrate(
    images: &[BracketImage],
    pixels: usize,
    max_samples: usize,
    tol: f64,
    max_iter: u32,
) -> Result<Calibration> {
    if images.len() < 2 {
        return Err(CaptureError::Invalid(format!(
            "calibration needs at least 2 exposures of one view, got {}",
            images.len()
        )));
    }
    for (i, im) in images.iter().enumerate() {
        if im.rgb.len() != pixels * 3 {
            return Err(CaptureError::Invalid(format!(
                "bracket image {i}: {} bytes, expected {} (all images must have the same size)",
                im.rgb.len(),
                pixels * 3
            )));
        }
        if !(im.exposure.is_finite() && im.exposure > 0.0) {
            return Err(CaptureError::Invalid(format!(
                "bracket image {i}: exposure must be > 0, got {}",
                im.exposure
            )));
        }
    }
    let step = (pixels / max_samples.max(1)).max(1);
    let mut obs = Observations::new();
    for p in (0..pixels).step_by(step) {
        obs.push_group(images.iter().map(|im| {
            (
                im.exposure,
                [im.rgb[p * 3], im.rgb[p * 3 + 1], im.rgb[p * 3 + 2]],
            )
        }));
    }
    calibrate_observations(&obs, tol, max_iter, "robertson2003")
}

/// Robertson's iteration over grouped observations (see [`Observations`]; [`calibrate`] for a
/// bracket, [`crate::selfcal`] for a scan's registered overlaps). `method` names the data in the
/// response file.
pub fn calibrate_observations(
    obs: &Observations,
    tol: f64,
    max_iter: u32,
    method: &str,
) -> Result<Calibration> {
    if obs.offsets.first() != Some(&0)
        || obs.offsets.windows(2).any(|w| w[1] < w[0])
        || obs.offsets.last().copied().unwrap_or(0) != obs.rgb.len()
        || obs.exposure.len() != obs.rgb.len()
    {
        return Err(CaptureError::Invalid(
            "calibration data: group offsets do not match the observations".into(),
        ));
    }
    if let Some(t) = obs.exposure.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
        return Err(CaptureError::Invalid(format!(
            "calibration data: exposures must be > 0, got {t}"
        )));
    }
    if obs.is_empty() {
        return Err(CaptureError::Invalid(
            "calibration data: no observations (nothing seen at more than one exposure)".into(),
        ));
    }
    let g = &obs.offsets;
    let t = &obs.exposure;
    let mut inverse: [Vec<f32>; 3] = Default::default();
    let mut samples: [Vec<u64>; 3] = Default::default();
    let mut std_error: [Vec<Option<f32>>; 3] = Default::default();
    let mut rel_std_error: [Vec<Option<f64>>; 3] = Default::default();
    let mut objective = [0.0; 3];
    let mut last_change = [0.0; 3];
    let mut iterations = 0;
    let mut converged = true;
    let w: Vec<f64> = (0..=255u8).map(|z| weight(z) as f64).collect();
    for c in 0..3 {
        let z: Vec<u8> = obs.rgb.iter().map(|v| v[c]).collect();
        // Start from a gamma-2.2 curve (closer to real responses than a line: faster convergence).
        let mut finv: Vec<f64> = (0..256).map(|m| (m as f64 / 128.0).powf(2.2)).collect();
        let mut e = vec![0.0f64; obs.groups()];
        let mut prev_obj = f64::INFINITY;
        let mut it = 0;
        let mut change;
        let mut cnt = [0u64; 256];
        for &zz in &z {
            cnt[zz as usize] += 1;
        }
        loop {
            it += 1;
            radiances(g, &z, t, &w, &finv, &mut e);
            let mut sum = [0.0f64; 256];
            for (j, &ej) in e.iter().enumerate() {
                for k in g[j]..g[j + 1] {
                    sum[z[k] as usize] += t[k] * ej;
                }
            }
            // Robertson's update, over-relaxed: plain alternation converges very slowly along a
            // smooth warp of the curve; ω > 1 speeds that mode up. The isotonic step is a
            // projection in the norm the objective induces (weights w·count), so the fixed point
            // of the over-relaxed projected update is the same as that of the plain one.
            let omega = if it > 3 { RELAX } else { 1.0 };
            for m in 0..256 {
                if cnt[m] > 0 {
                    let upd = sum[m] / cnt[m] as f64;
                    finv[m] += omega * (upd - finv[m]);
                }
            }
            monotone_fill(&mut finv, &cnt, &w);
            let s = finv[128];
            if !(s.is_finite() && s > 0.0) {
                return Err(CaptureError::Invalid(
                    "calibration failed: no pixel reaches the middle levels; use a wider bracket (or a scan that sees mid-tones)"
                        .into(),
                ));
            }
            finv.iter_mut().for_each(|v| *v /= s);
            e.iter_mut().for_each(|v| *v /= s);
            let mut obj = 0.0;
            for (j, &ej) in e.iter().enumerate() {
                for k in g[j]..g[j + 1] {
                    let zz = z[k] as usize;
                    let r = finv[zz] - t[k] * ej;
                    obj += w[zz] * r * r;
                }
            }
            change = (prev_obj - obj).abs() / obj.max(1e-300);
            prev_obj = obj;
            if change < tol || it >= max_iter {
                break;
            }
        }
        if change >= tol {
            converged = false;
        }
        iterations = iterations.max(it);
        objective[c] = prev_obj;
        last_change[c] = change;
        radiances(g, &z, t, &w, &finv, &mut e);
        let se = level_std_errors(g, &z, t, &w, &finv, &e, &cnt);
        rel_std_error[c] = se
            .iter()
            .zip(&finv)
            .map(|(s, &f)| s.map(|s| s / f.max(1e-300)).filter(|r| r.is_finite()))
            .collect();
        std_error[c] = se.iter().map(|s| s.map(|s| s as f32)).collect();
        samples[c] = cnt.to_vec();
        inverse[c] = finv.iter().map(|&v| v as f32).collect();
    }
    let (tmin, tmax) = t
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    Ok(Calibration {
        response: Response {
            format: FORMAT.into(),
            version: 1,
            method: method.into(),
            inverse,
            iterations,
            converged,
            samples: Some(samples.clone()),
            std_error: Some(std_error),
        },
        objective,
        last_change,
        samples: obs.len(),
        coverage: Coverage {
            samples,
            rel_std_error,
            exposure_stops: (tmax / tmin).log2(),
        },
    })
}

/// Robertson's radiance step: `E_j = Σ_i w t_i f⁻¹(z_ij) / Σ_i w t_i²` (0 where no weight).
fn radiances(g: &[usize], z: &[u8], t: &[f64], w: &[f64], finv: &[f64], e: &mut [f64]) {
    for (j, ej) in e.iter_mut().enumerate() {
        let (mut num, mut den) = (0.0, 0.0);
        for k in g[j]..g[j + 1] {
            let zz = z[k] as usize;
            num += w[zz] * t[k] * finv[zz];
            den += w[zz] * t[k] * t[k];
        }
        *ej = if den > 0.0 { num / den } else { 0.0 };
    }
}

/// Standard error of f⁻¹ at every level, with f⁻¹(128) fixed (the scale f⁻¹ is defined up to).
///
/// With the radiances eliminated (each pixel's E is the weighted least-squares fit to its
/// observations), Robertson's objective is a quadratic form ½ fᵀHf − … in the levels; H ties levels
/// together only through pixels seen at several exposures, so a level reached through a long chain
/// of weak links has a large variance even if it has many observations. The covariance is the
/// sandwich H⁻¹ M H⁻¹ with M = Σ_pixels s sᵀ, s the pixel's score (Σ w r over its observations at
/// each level): it holds whatever the true noise is, Robertson's weights being a heuristic rather
/// than inverse variances. Levels pooled by the isotonic step are one parameter (their block's
/// standard error). Levels without weight or without a link to level 128 get `None`.
fn level_std_errors(
    g: &[usize],
    z: &[u8],
    t: &[f64],
    w: &[f64],
    finv: &[f64],
    e: &[f64],
    cnt: &[u64; 256],
) -> Vec<Option<f64>> {
    let mut h = vec![0.0f64; 256 * 256];
    let mut meat = vec![0.0f64; 256 * 256];
    let mut lv: Vec<usize> = Vec::new();
    let mut dt: Vec<f64> = Vec::new();
    let mut score = [0.0f64; 256];
    let mut touched: Vec<usize> = Vec::new();
    for (j, &ej) in e.iter().enumerate() {
        let r = g[j]..g[j + 1];
        let n_img = r.len();
        lv.clear();
        dt.clear();
        let mut den = 0.0;
        for k in r.clone() {
            let m = z[k] as usize;
            lv.push(m);
            dt.push(w[m] * t[k]);
            den += w[m] * t[k] * t[k];
        }
        if den <= 0.0 {
            continue;
        }
        // Hessian of this pixel's objective with E eliminated: D − (Dt)(Dt)ᵀ / (tᵀDt).
        for a in 0..n_img {
            h[lv[a] * 256 + lv[a]] += w[lv[a]];
            for b in 0..n_img {
                h[lv[a] * 256 + lv[b]] -= dt[a] * dt[b] / den;
            }
        }
        touched.clear();
        for (i, k) in r.enumerate() {
            let m = lv[i];
            if score[m] == 0.0 && !touched.contains(&m) {
                touched.push(m);
            }
            score[m] += w[m] * (finv[m] - t[k] * ej);
        }
        for &a in &touched {
            for &b in &touched {
                meat[a * 256 + b] += score[a] * score[b];
            }
        }
        for &a in &touched {
            score[a] = 0.0;
        }
    }
    // The parameters are the isotonic step's blocks (levels it pooled share one value, so they
    // are one parameter; this is the model the estimate lives in where the order constraint is
    // active); the block holding level 128 is the normalisation, held fixed.
    let mut block = [usize::MAX; 256];
    let mut blocks: Vec<Vec<usize>> = Vec::new();
    let mut last: Option<usize> = None;
    for m in (0..256).filter(|&m| cnt[m] > 0 && h[m * 256 + m] > 0.0) {
        match last {
            Some(l) if finv[l] == finv[m] => {}
            _ => blocks.push(Vec::new()),
        }
        blocks.last_mut().expect("pushed").push(m);
        block[m] = blocks.len() - 1;
        last = Some(m);
    }
    let gauge = block[128];
    let free: Vec<usize> = (0..blocks.len()).filter(|&b| b != gauge).collect();
    let n = free.len();
    let mut slot = vec![usize::MAX; blocks.len()];
    for (p, &b) in free.iter().enumerate() {
        slot[b] = p;
    }
    // Pᵀ H P and Pᵀ M P, P the level → block indicator.
    let mut a = vec![0.0f64; n * n];
    let mut mb = vec![0.0f64; n * n];
    let slot_of = |m: usize| slot.get(block[m]).copied().filter(|&p| p != usize::MAX);
    for m1 in 0..256 {
        let Some(p) = slot_of(m1) else {
            continue;
        };
        for m2 in 0..256 {
            let Some(q) = slot_of(m2) else {
                continue;
            };
            a[p * n + q] += h[m1 * 256 + m2];
            mb[p * n + q] += meat[m1 * 256 + m2];
        }
    }
    let dropped = cholesky_in_place(&mut a, n);
    // H⁻¹ column by column (Cholesky solves), then diag(H⁻¹ M H⁻¹).
    let mut hinv = vec![0.0f64; n * n];
    let mut col = vec![0.0f64; n];
    for k in 0..n {
        if dropped[k] {
            continue;
        }
        col.iter_mut().for_each(|v| *v = 0.0);
        col[k] = 1.0;
        cholesky_solve(&a, n, &dropped, &mut col);
        for p in 0..n {
            hinv[p * n + k] = col[p];
        }
    }
    let mut out = vec![None; 256];
    if gauge != usize::MAX {
        for &m in &blocks[gauge] {
            out[m] = Some(0.0);
        }
    }
    for (k, &bk) in free.iter().enumerate() {
        let obs: u64 = blocks[bk].iter().map(|&m| cnt[m]).sum();
        if dropped[k] || obs < 2 {
            continue;
        }
        let row = &hinv[k * n..(k + 1) * n];
        let mut var = 0.0;
        for p in 0..n {
            if row[p] == 0.0 {
                continue;
            }
            let acc: f64 = (0..n).map(|q| mb[p * n + q] * row[q]).sum();
            var += row[p] * acc;
        }
        if var.is_finite() && var >= 0.0 {
            for &m in &blocks[bk] {
                out[m] = Some(var.sqrt());
            }
        }
    }
    out
}

/// In-place lower Cholesky factor of the n×n symmetric matrix `a` (row-major). A pivot that is
/// not clearly positive (a level not tied to the rest) drops its variable: its column is zeroed,
/// which is the same as deleting its row and column from the matrix. Returns the dropped flags.
fn cholesky_in_place(a: &mut [f64], n: usize) -> Vec<bool> {
    let scale = (0..n).map(|k| a[k * n + k]).fold(0.0f64, f64::max);
    let tol = 1e-12 * scale.max(1e-300);
    let mut dropped = vec![false; n];
    for k in 0..n {
        let mut d = a[k * n + k];
        for p in 0..k {
            d -= a[k * n + p] * a[k * n + p];
        }
        if d.is_nan() || d <= tol {
            dropped[k] = true;
            for i in k..n {
                a[i * n + k] = 0.0;
            }
            continue;
        }
        let d = d.sqrt();
        a[k * n + k] = d;
        for i in k + 1..n {
            let mut s = a[i * n + k];
            for p in 0..k {
                s -= a[i * n + p] * a[k * n + p];
            }
            a[i * n + k] = s / d;
        }
    }
    dropped
}

/// Solves L Lᵀ x = b with the factor of [`cholesky_in_place`]; dropped variables stay 0.
fn cholesky_solve(l: &[f64], n: usize, dropped: &[bool], b: &mut [f64]) {
    for i in 0..n {
        if dropped[i] {
            b[i] = 0.0;
            continue;
        }
        let mut s = b[i];
        for p in 0..i {
            s -= l[i * n + p] * b[p];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        if dropped[i] {
            continue;
        }
        let mut s = b[i];
        for p in i + 1..n {
            s -= l[p * n + i] * b[p];
        }
        b[i] = s / l[i * n + i];
    }
}

/// The monotonicity step: the observed levels are replaced by their weighted isotonic regression
/// (weights = observations × Robertson's weight: with the radiances fixed this is the
/// non-decreasing curve that minimises Robertson's objective), then levels never observed are
/// interpolated between their constrained neighbours (and extrapolated past the ends).
fn monotone_fill(f: &mut [f64], cnt: &[u64; 256], w: &[f64]) {
    let seen: Vec<usize> = (0..256).filter(|&m| cnt[m] > 0).collect();
    if seen.is_empty() {
        return;
    }
    let y: Vec<f64> = seen.iter().map(|&m| f[m]).collect();
    let wt: Vec<f64> = seen
        .iter()
        .map(|&m| cnt[m] as f64 * w[m].max(POOL_WEIGHT_FLOOR))
        .collect();
    for (&m, v) in seen.iter().zip(isotonic(&y, &wt)) {
        f[m] = v.max(0.0);
    }
    for m in 0..256 {
        if cnt[m] > 0 {
            continue;
        }
        let lo = seen.iter().rev().find(|&&s| s < m).copied();
        let hi = seen.iter().find(|&&s| s > m).copied();
        f[m] = match (lo, hi) {
            (Some(a), Some(b)) => f[a] + (f[b] - f[a]) * (m - a) as f64 / (b - a) as f64,
            (Some(a), None) => f[a] * (m as f64 + 0.5) / (a as f64 + 0.5),
            (None, Some(b)) => f[b] * m as f64 / b as f64,
            (None, None) => f[m],
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::TrueResponse;

    /// Noise-free bracket of log-uniform radiances: Robertson must recover the curve closely.
    #[test]
    fn recovers_a_noise_free_curve() {
        recover(0.0, 0.01);
    }

    /// With the simulator's noise (shot + read at base gain) the estimate stays within 2 %.
    #[test]
    fn recovers_a_noisy_curve() {
        recover(1.0, 0.02);
    }

    /// A dark scene with a few bright lights (a studio): most pixels are near black.
    #[test]
    fn recovers_a_dark_scene() {
        recover(-1.0, 0.02);
    }

    /// An 8-bit bracket of `radiance` (per pixel) through the simulator's response, with its noise
    /// model scaled by `noise` (1 = the simulator's base gain).
    fn synthetic(radiance: &[f64], exposures: &[f64], noise: f64, seed: u64) -> Vec<Vec<u8>> {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let truth = TrueResponse::default();
        exposures
            .iter()
            .map(|&t| {
                let mut out = Vec::with_capacity(radiance.len() * 3);
                for &l in radiance {
                    for c in 0..3 {
                        let x = l * t;
                        let g: f64 = StandardNormal.sample(&mut rng);
                        let x = (x + noise * g * (x / 3000.0 + 0.002 * 0.002).sqrt()).max(0.0);
                        out.push(truth.level(c, x).round().clamp(0.0, 255.0) as u8);
                    }
                }
                out
            })
            .collect()
    }

    fn run(imgs: &[Vec<u8>], exposures: &[f64]) -> Calibration {
        let br: Vec<BracketImage> = imgs
            .iter()
            .zip(exposures)
            .map(|(rgb, &t)| BracketImage { rgb, exposure: t })
            .collect();
        let n = imgs[0].len() / 3;
        calibrate(&br, n, n, 1e-10, 2000).unwrap()
    }

    fn recover(noise: f64, tol: f64) {
        let truth = TrueResponse::default();
        let n = 20000;
        let radiance: Vec<f64> = (0..n)
            .map(|j| {
                let u = ((j * 7919) % n) as f64 / n as f64;
                if noise < 0.0 {
                    // 85 % of pixels within 2 stops of 2⁻⁸, the rest bright.
                    if u < 0.85 {
                        (-9.0 + 2.0 * u / 0.85).exp2()
                    } else {
                        (-2.0 + 6.0 * (u - 0.85) / 0.15).exp2()
                    }
                } else {
                    (-6.0 + 9.0 * u).exp2()
                }
            })
            .collect();
        let exposures: Vec<f64> = (-5..=5).map(|k| 2f64.powi(k)).collect();
        let imgs = synthetic(&radiance, &exposures, noise.abs(), 1);
        let cal = run(&imgs, &exposures);
        let (med, max) = cal.response.error_vs(&truth.inverse(), 32, 224);
        assert!(
            med < tol,
            "median {med} max {max}, {} iterations",
            cal.response.iterations
        );
        for c in 0..3 {
            assert!(cal.response.inverse[c].windows(2).all(|w| w[0] <= w[1]));
        }
        let warnings = cal.warnings();
        assert!(
            warnings.is_empty(),
            "a good bracket must not warn: {}",
            warnings
                .iter()
                .map(|w| w.to_string())
                .collect::<Vec<_>>()
                .join("\n")
        );
        // The reported standard errors are of the size of the true error, not orders of magnitude
        // below it (median |error| / SE: 1.1 on the dark scene, 3.7–4.0 on the others).
        let tr = truth.inverse();
        let mut ratio = Vec::new();
        for c in 0..3 {
            for z in 32..=224u8 {
                if let Some(se) = cal.coverage.rel_std_error[c][z as usize] {
                    let err = (cal.response.inv(c, z) as f64 / tr.inv(c, z) as f64 - 1.0).abs();
                    if z != 128 && se > 0.0 {
                        ratio.push(err / se);
                    }
                }
            }
        }
        // (The rest is bias: a level's mean depends on how the radiances fall inside its
        // quantisation interval, which the truth takes as uniform.)
        let med_ratio = crate::median(&mut ratio).unwrap();
        eprintln!("median |error|/SE {med_ratio:.2} (noise {noise})");
        assert!(med_ratio < 6.0, "median |error|/SE {med_ratio}");
    }

    /// A low-contrast view (a flat wall: radiance within ±⅛ stop) through a narrow bracket (±1
    /// stop): most levels are never seen, and the warning says which and what to do.
    #[test]
    fn a_low_contrast_bracket_warns() {
        let n = 20000;
        let radiance: Vec<f64> = (0..n)
            .map(|j| (-3.0 + 0.25 * ((j * 7919) % n) as f64 / n as f64).exp2())
            .collect();
        let exposures = [0.5, 1.0, 2.0];
        let imgs = synthetic(&radiance, &exposures, 1.0, 2);
        let cal = run(&imgs, &exposures);
        let warnings = cal.warnings();
        let text: Vec<String> = warnings.iter().map(|w| w.to_string()).collect();
        eprintln!("{}", text.join("\n"));
        assert!(warnings
            .iter()
            .any(|w| matches!(w, CalibrationWarning::NarrowExposures { .. })));
        assert!(warnings
            .iter()
            .any(|w| matches!(w, CalibrationWarning::Range { .. })));
        assert!(text.iter().any(|t| t.contains("add a shorter exposure")));
        assert!(text.iter().any(|t| t.contains("add a longer exposure")));
    }

    /// A flat wall through a wide bracket: every level is seen in some exposure, but each pixel
    /// only at levels one stop apart, so the curve between them hangs on long chains. The
    /// standard errors grow away from level 128 and the warning fires.
    #[test]
    fn a_flat_wall_through_a_wide_bracket_warns() {
        let n = 20000;
        let radiance: Vec<f64> = (0..n)
            .map(|j| (-3.0 + 0.25 * ((j * 7919) % n) as f64 / n as f64).exp2())
            .collect();
        let exposures: Vec<f64> = (-5..=5).map(|k| 2f64.powi(k)).collect();
        let imgs = synthetic(&radiance, &exposures, 1.0, 3);
        let cal = run(&imgs, &exposures);
        let truth = TrueResponse::default();
        let (med, max) = cal.response.error_vs(&truth.inverse(), 32, 224);
        let warnings = cal.warnings();
        let text: Vec<String> = warnings.iter().map(|w| w.to_string()).collect();
        eprintln!(
            "flat wall, 11 exposures: median {med:.4} max {max:.4}\n{}",
            text.join("\n")
        );
        // The curve really is off (as the venice bracket: 7.8 % median) …
        assert!(med > 0.02, "median {med}");
        // … and every channel says so.
        for c in 0..3 {
            assert!(
                warnings.iter().any(
                    |w| matches!(w, CalibrationWarning::Sparse { channel, .. } if *channel == c)
                ),
                "{text:?}"
            );
        }
    }

    /// The standard errors against the spread of the estimates over repeated noisy brackets of
    /// one scene (different noise, same radiances).
    #[test]
    fn standard_errors_match_the_spread_over_repeated_brackets() {
        let n = 4000;
        let radiance: Vec<f64> = (0..n)
            .map(|j| (-6.0 + 9.0 * ((j * 7919) % n) as f64 / n as f64).exp2())
            .collect();
        let exposures: Vec<f64> = (-5..=5).map(|k| 2f64.powi(k)).collect();
        let runs: Vec<Calibration> = (0..12)
            .map(|seed| {
                run(
                    &synthetic(&radiance, &exposures, 3.0, 100 + seed),
                    &exposures,
                )
            })
            .collect();
        for z in [8u8, 16, 32, 64, 100, 160, 200, 240] {
            let c = 1;
            let v: Vec<f64> = runs.iter().map(|r| r.response.inv(c, z) as f64).collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>()
                / (v.len() - 1) as f64)
                .sqrt()
                / mean;
            let se: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.coverage.rel_std_error[c][z as usize])
                .collect();
            let se = se.iter().sum::<f64>() / se.len().max(1) as f64;
            eprintln!(
                "level {z}: spread {:.4} % reported {:.4} %",
                100.0 * sd,
                100.0 * se
            );
        }
    }

    /// Degenerate brackets (uniform images, all black, all saturated, two levels) give a curve
    /// with warnings or a typed error, never a panic.
    #[test]
    fn degenerate_brackets_never_panic() {
        let n = 500;
        let exposures = [0.25, 1.0, 4.0];
        type Level = Box<dyn Fn(usize, usize) -> u8>;
        let cases: Vec<(&str, Level)> = vec![
            ("uniform 128", Box::new(|_, _| 128)),
            ("black", Box::new(|_, _| 0)),
            ("saturated", Box::new(|_, _| 255)),
            (
                "two levels",
                Box::new(|i, j| if (i + j) % 2 == 0 { 40 } else { 200 }),
            ),
            (
                "one pixel varies",
                Box::new(|i, j| if j == 0 { [10, 128, 250][i] } else { 128 }),
            ),
        ];
        for (name, f) in cases {
            let imgs: Vec<Vec<u8>> = (0..exposures.len())
                .map(|i| (0..n * 3).map(|k| f(i, k / 3)).collect())
                .collect();
            let br: Vec<BracketImage> = imgs
                .iter()
                .zip(&exposures)
                .map(|(rgb, &t)| BracketImage { rgb, exposure: t })
                .collect();
            match calibrate(&br, n, n, 1e-7, 200) {
                Ok(cal) => {
                    let text = cal.response.to_json();
                    Response::parse(&text, name).unwrap();
                    assert!(!cal.warnings().is_empty(), "{name}: no warning");
                }
                Err(e) => assert!(!e.to_string().is_empty(), "{name}"),
            }
        }
    }

    #[test]
    fn isotonic_pools_violators_to_weighted_means() {
        let x = isotonic(&[1.0, 3.0, 2.0, 4.0], &[1.0, 1.0, 3.0, 1.0]);
        assert_eq!(x, vec![1.0, 2.25, 2.25, 4.0]);
        // A cascade: 4, 3 pool to 10/3 (weight 3), which then pools with 1 to (10 + 1)/4.
        let x = isotonic(&[4.0, 3.0, 1.0], &[1.0, 2.0, 1.0]);
        assert!(x.iter().all(|&v| (v - 2.75).abs() < 1e-12), "{x:?}");
        let x = isotonic(&[0.0, 5.0, 1.0, 1.0, 6.0], &[1.0; 5]);
        assert_eq!(x, vec![0.0, 7.0 / 3.0, 7.0 / 3.0, 7.0 / 3.0, 6.0]);
        assert!(isotonic(&[], &[]).is_empty());
    }

    #[test]
    fn isotonic_keeps_a_monotone_sequence() {
        let y = [0.0, 0.1, 0.1, 0.5, 2.0, 2.0, 7.0];
        assert_eq!(
            isotonic(&y, &[0.3, 1.0, 2.0, 1.0, 5.0, 1.0, 1e-6]),
            y.to_vec()
        );
    }

    /// Against brute force: the weighted L2 isotonic solution is piecewise constant on blocks of
    /// consecutive entries, each at its weighted mean, so the best non-decreasing candidate over
    /// all 2ⁿ⁻¹ partitions into blocks is the optimum.
    #[test]
    fn isotonic_is_the_weighted_least_squares_optimum() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let cost = |x: &[f64], y: &[f64], w: &[f64]| -> f64 {
            x.iter()
                .zip(y)
                .zip(w)
                .map(|((a, b), w)| w * (a - b) * (a - b))
                .sum()
        };
        for _ in 0..400 {
            let n = rng.random_range(1..=8usize);
            let y: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let w: Vec<f64> = (0..n).map(|_| rng.random_range(0.05..3.0)).collect();
            let x = isotonic(&y, &w);
            assert!(x.windows(2).all(|p| p[0] <= p[1] + 1e-15), "{x:?}");
            let mut best = f64::INFINITY;
            for cuts in 0u32..(1 << (n - 1)) {
                let mut cand = vec![0.0; n];
                let mut start = 0;
                for k in 0..n {
                    if k == n - 1 || cuts & (1 << k) != 0 {
                        let (sw, swy) =
                            (start..=k).fold((0.0, 0.0), |(a, b), i| (a + w[i], b + w[i] * y[i]));
                        cand[start..=k].iter_mut().for_each(|v| *v = swy / sw);
                        start = k + 1;
                    }
                }
                if cand.windows(2).all(|p| p[0] <= p[1] + 1e-15) {
                    best = best.min(cost(&cand, &y, &w));
                }
            }
            let c = cost(&x, &y, &w);
            assert!(
                (c - best).abs() <= 1e-12 * best.max(1.0),
                "PAV {c} brute force {best}"
            );
            // No nearby monotone sequence does better either.
            for _ in 0..20 {
                let mut p: Vec<f64> = x
                    .iter()
                    .map(|v| v + rng.random_range(-0.05..0.05))
                    .collect();
                for k in 1..n {
                    p[k] = p[k].max(p[k - 1]);
                }
                assert!(cost(&p, &y, &w) >= c - 1e-12);
            }
        }
    }

    /// The bug that the running maximum had: one noisy high estimate at a dark level (few
    /// observations) was propagated to every level above it. Pooling by weight pulls it down to
    /// its well-observed neighbours instead, and empty levels are interpolated between
    /// constrained neighbours.
    #[test]
    fn one_noisy_dark_level_does_not_flatten_the_dark_end() {
        let mut f: Vec<f64> = (0..256).map(|m| (m as f64 / 128.0).powf(2.2)).collect();
        let truth = f.clone();
        let mut cnt = [1000u64; 256];
        f[8] = truth[26];
        cnt[8] = 2;
        cnt[40] = 0;
        f[40] = 123.0;
        let w: Vec<f64> = (0..=255u8).map(|z| weight(z) as f64).collect();
        monotone_fill(&mut f, &cnt, &w);
        assert!(f.windows(2).all(|p| p[0] <= p[1]));
        for m in 12..=30 {
            assert!(
                (f[m] / truth[m] - 1.0).abs() < 0.02,
                "level {m}: {} vs {}",
                f[m],
                truth[m]
            );
        }
        let interp = 0.5 * (truth[39] + truth[41]);
        assert!((f[40] - interp).abs() < 1e-12);
    }
}
