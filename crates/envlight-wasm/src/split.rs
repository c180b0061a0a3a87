//! The fast method (`Method::Fast`) split across web workers, bit-identical to one call of
//! `envlight_convolve::convolve`: one worker plans every lobe and sums the harmonic, cap and
//! narrow lobes (`fast::gpu_api::plan`, the tree lobes left open); the tree lobes (irradiance,
//! s = 0, 1, 2: the largest part of the time) are summed by every worker over disjoint ranges of
//! output slots (`fast::tree::sums`), one of them also the quadrature check ([`quadrature`]); the
//! planning worker then fills them in and runs the spot check and the report (`FastJob::finish`).
//! The spot check's exact sums can be shared out too: its plan is fixed once the job is planned
//! ([`SplitJob::spot_plan`]), any worker holding the input sums some of its groups ([`spot`]),
//! and the planner compares them all in `finish` (`FastJob::finish_with_spot`, the same report).
//!
//! Why not by lobes: the irradiance is in every call (a worker given only harmonic lobes still
//! sums it with the tree), and the harmonic lobes share one analysis whose grid follows the whole
//! group, so a lobe's result depends on the others in its call.
//!
//! Why it is identical: `tree::sums` decides per tile of 8 blocks of `lanes` slots (the tile's
//! upper levels and moments are shared by its blocks), so ranges of whole units of [`UNIT_BLOCKS`]
//! blocks give each slot the sums of the whole run; the deferred plan's other lobes are planned and
//! summed as in the whole run (checked: a split whose deferred lobes are not exactly the tree
//! lobes, or whose run would use the antipodal shortcut, is refused and the caller runs it whole).

use envlight_convolve::fast::gpu_api::{self, FastJob, SpotPlan};
use envlight_convolve::fast::tree;
use envlight_convolve::kernel::Isa;
use envlight_convolve::nodes::OutputBlocks;
use envlight_convolve::{ConvolveOptions, Convolved, LobeQuadrature};
use envlight_core::{EnvMap, Lobe, MapShape};
use std::sync::atomic::AtomicBool;

/// Blocks per unit of work: a multiple of the tree's tile (8 blocks) and of any power-of-two tile
/// up to 64, so a change of that constant does not silently break the identity (the tests check).
pub const UNIT_BLOCKS: usize = 64;

/// Tree sums kept per slot: irradiance, then s = 0 and s = 2 where asked for.
fn tree_lobes(shininess: &[f64]) -> (bool, bool) {
    (shininess.contains(&0.0), shininess.contains(&2.0))
}

fn is_tree(l: &Lobe) -> bool {
    matches!(l, Lobe::Irradiance) || [0.0, 1.0, 2.0].contains(&l.exponent())
}

/// The output slots as the fast method orders them.
fn blocks(opts: &ConvolveOptions) -> (OutputBlocks, Isa) {
    let isa = opts.isa.unwrap_or_else(Isa::detect);
    (OutputBlocks::new(opts.output, isa.lanes()), isa)
}

/// Units of work of a convolution to `opts.output`.
pub fn units(opts: &ConvolveOptions) -> usize {
    let (out, _) = blocks(opts);
    out.blocks.len().div_ceil(UNIT_BLOCKS)
}

/// Whether some output slot has an exact antipode among the others (the fast method's shortcut
/// for the irradiance and s = 2 when s = 0 is not asked for; the same test as its own).
fn any_antipode(shape: &MapShape, out: &OutputBlocks) -> bool {
    let mut slot_of = std::collections::HashMap::with_capacity(out.valid);
    for (o, &px) in out.pixels.iter().take(out.valid).enumerate() {
        slot_of.insert(px, o);
    }
    (0..out.valid).any(|o| {
        let d = out.dirs[o];
        let (i, j) = shape.nearest_pixel(-d);
        slot_of
            .get(&(j * shape.width + i))
            .is_some_and(|&p| (out.dirs[p] + d).length() < 1e-12 && p != o)
    })
}

/// One worker's tree: built once, summed over any number of unit ranges.
pub struct TreePart {
    tree: tree::Tree,
    out: OutputBlocks,
    isa: Isa,
    need: (bool, bool),
}

impl TreePart {
    /// The input's tree for a convolution with `opts` (Tree::new, as the fast method builds it).
    pub fn new(map: &EnvMap, opts: &ConvolveOptions) -> TreePart {
        let omega = envlight_convolve::solid_angles(map.shape());
        let (out, isa) = blocks(opts);
        TreePart {
            tree: tree::Tree::new(map, opts.supersample, &omega),
            out,
            isa,
            need: tree_lobes(&opts.shininess),
        }
    }

    /// Units of work (see [`units`]).
    pub fn units(&self) -> usize {
        self.out.blocks.len().div_ceil(UNIT_BLOCKS)
    }

    /// The tree sums of the slots of units `from..to`: per slot, the irradiance then s = 0 and
    /// s = 2 where asked for, 3 channels each (f64, unnormalised); and the nodes summed directly.
    pub fn sums(
        &self,
        from: usize,
        to: usize,
        progress: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<(Vec<f64>, f64), String> {
        let unit = UNIT_BLOCKS * self.out.lanes;
        let (a, b) = (from * unit, (to * unit).min(self.out.valid));
        if from >= to || a >= b {
            return Err(format!("units {from}..{to} of {} are empty", self.units()));
        }
        let sub = OutputBlocks::from_dirs(
            self.out.pixels[a..b].to_vec(),
            self.out.dirs[a..b].to_vec(),
            self.out.lanes,
        );
        let (s0, s2) = self.need;
        let ts = tree::sums(
            &self.tree,
            &sub,
            s0,
            s2,
            self.isa,
            progress,
            &AtomicBool::new(false),
        )
        .map_err(|e| e.to_string())?;
        let k = 1 + s0 as usize + s2 as usize;
        let mut v = Vec::with_capacity((b - a) * 3 * k);
        for s in &ts.sums {
            v.extend_from_slice(&s[0]);
            if s0 {
                v.extend_from_slice(&s[1]);
            }
            if s2 {
                v.extend_from_slice(&s[2]);
            }
        }
        // A count (mean × padded slots): parts add up to the whole run's mean exactly.
        let count = (ts.direct_nodes_per_output * (sub.blocks.len() * sub.lanes) as f64).round();
        Ok((v, count))
    }
}

/// The planning worker's half: every lobe planned, the non-tree lobes summed.
pub struct SplitJob {
    job: FastJob,
    out: OutputBlocks,
    pixels: usize,
    need: (bool, bool),
    lobes: Vec<Lobe>,
    spot: Option<SpotPlan>,
}

/// Plans a split convolution (`opts` must ask for the fast method). `None`: this job cannot be
/// split bit-identically (a lobe the whole run sums with the exact kernel, or the antipodal
/// shortcut): run it whole.
pub fn plan(map: &EnvMap, opts: &ConvolveOptions) -> Result<Option<SplitJob>, String> {
    let (out, _) = blocks(opts);
    let need = tree_lobes(&opts.shininess);
    if !need.0 && any_antipode(&opts.output, &out) {
        return Ok(None);
    }
    // The quadrature check runs elsewhere ([`quadrature`]), beside the tree sums.
    let mut o = opts.clone();
    o.quadrature_probes = 0;
    let job = gpu_api::plan(map, &o, &AtomicBool::new(false)).map_err(|e| e.to_string())?;
    let lobes = envlight_convolve::lobes_of(&opts.shininess);
    let want: Vec<Lobe> = lobes.iter().copied().filter(is_tree).collect();
    if job.exact_lobes() != want {
        return Ok(None);
    }
    Ok(Some(SplitJob {
        job,
        out,
        pixels: opts.output.width * opts.output.height,
        need,
        lobes,
        spot: None,
    }))
}

/// Every float of a JSON value as a string of its bits (and back): the helpers' narrow-lobe cuts
/// must be the planner's exactly, and a decimal round trip may move the last bit. A spot plan
/// holds no strings, so the marker is unambiguous.
fn floats_to_bits(v: serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    match v {
        Value::Number(n) if n.is_f64() => match n.as_f64() {
            Some(x) => Value::String(format!("f{}", x.to_bits())),
            None => Value::Number(n),
        },
        Value::Array(a) => Value::Array(a.into_iter().map(floats_to_bits).collect()),
        Value::Object(o) => {
            Value::Object(o.into_iter().map(|(k, v)| (k, floats_to_bits(v))).collect())
        }
        v => v,
    }
}

fn floats_from_bits(v: serde_json::Value) -> Result<serde_json::Value, String> {
    use serde_json::Value;
    Ok(match v {
        Value::String(s) => {
            let x = s
                .strip_prefix('f')
                .and_then(|b| b.parse::<u64>().ok())
                .map(f64::from_bits)
                .and_then(serde_json::Number::from_f64)
                .ok_or_else(|| format!("the spot plan's JSON holds {s:?}"))?;
            Value::Number(x)
        }
        Value::Array(a) => Value::Array(
            a.into_iter()
                .map(floats_from_bits)
                .collect::<Result<_, _>>()?,
        ),
        Value::Object(o) => Value::Object(
            o.into_iter()
                .map(|(k, v)| Ok((k, floats_from_bits(v)?)))
                .collect::<Result<_, String>>()?,
        ),
        v => v,
    })
}

/// The spot check's exact sums at groups `from..to` of `plan` ([`SplitJob::spot_plan`]'s JSON)
/// for the convolution `opts`, in any worker holding the input: flat, per pixel, per lobe
/// (irradiance first), RGB (f64, unnormalised), for [`SplitJob::finish`] in group order.
pub fn spot(
    map: &EnvMap,
    opts: &ConvolveOptions,
    plan: &str,
    from: usize,
    to: usize,
) -> Result<Vec<f64>, String> {
    let v: serde_json::Value =
        serde_json::from_str(plan).map_err(|e| format!("the spot plan's JSON: {e}"))?;
    let p: SpotPlan = serde_json::from_value(floats_from_bits(v)?)
        .map_err(|e| format!("the spot plan's JSON: {e}"))?;
    if from >= to || to > p.groups() {
        return Err(format!("spot groups {from}..{to} of {}", p.groups()));
    }
    let e = gpu_api::spot_exact(map, opts, &p, from..to, &AtomicBool::new(false))
        .map_err(|e| e.to_string())?;
    Ok(e.into_iter().flatten().flatten().collect())
}

/// The quadrature check of the convolution `opts` (what one call reports), as JSON for
/// [`SplitJob::finish`]: another worker runs it while the plan and the tree sums are made.
pub fn quadrature(map: &EnvMap, opts: &ConvolveOptions) -> Result<String, String> {
    let nodes = envlight_convolve::input_nodes(map, opts.supersample, 16);
    let q = envlight_convolve::quadrature_of(&nodes, map.shape(), opts, &AtomicBool::new(false))
        .map_err(|e| e.to_string())?;
    // The floats by their bits: a decimal round trip may move the last bit.
    let v: Vec<serde_json::Value> = q
        .iter()
        .map(|q| {
            serde_json::json!({
                "max_error": q.max_error.to_bits().to_string(),
                "half_width_deg": q.half_width_deg.to_bits().to_string(),
                "warning": q.warning,
            })
        })
        .collect();
    Ok(serde_json::Value::Array(v).to_string())
}

/// [`quadrature`]'s JSON back into the report's entries (its lobes in `lobes`' order).
fn quadrature_from(json: &str, lobes: &[Lobe]) -> Result<Vec<LobeQuadrature>, String> {
    let bad = || "the quadrature check's JSON is not one entry per lobe".to_string();
    let v: Vec<serde_json::Value> = serde_json::from_str(json).map_err(|_| bad())?;
    if v.len() != lobes.len() {
        return Err(bad());
    }
    v.iter()
        .zip(lobes)
        .map(|(q, &lobe)| {
            let f = |k: &str| {
                q[k].as_str()
                    .and_then(|b| b.parse::<u64>().ok())
                    .map(f64::from_bits)
                    .ok_or_else(bad)
            };
            Ok(LobeQuadrature {
                lobe,
                max_error: f("max_error")?,
                half_width_deg: f("half_width_deg")?,
                warning: q["warning"].as_str().map(str::to_string),
            })
        })
        .collect()
}

impl SplitJob {
    /// The spot check's plan as JSON for [`spot`] (fixed by the plan: kept here for `finish`).
    pub fn spot_plan(&mut self) -> Result<String, String> {
        let p = self.job.spot_plan();
        let v = serde_json::to_value(&p).map_err(|e| e.to_string())?;
        self.spot = Some(p);
        Ok(floats_to_bits(v).to_string())
    }

    /// Groups of the spot plan ([`spot`] takes ranges of them); 0 before [`SplitJob::spot_plan`].
    pub fn spot_groups(&self) -> usize {
        self.spot.as_ref().map_or(0, SpotPlan::groups)
    }

    /// Fills the tree lobes from `sums` (every part's [`TreePart::sums`] in unit order) and
    /// `direct` (their counts added), runs the spot check, takes [`quadrature`]'s JSON: the maps
    /// and report of one `convolve` call. `spot`: every group's [`spot`] sums in group order (the
    /// spot check shared out); `None`: it runs here.
    pub fn finish(
        self,
        sums: &[f64],
        direct: f64,
        quadrature: &str,
        spot: Option<&[f64]>,
    ) -> Result<Convolved, String> {
        let SplitJob {
            job,
            out,
            pixels,
            need,
            lobes,
            spot: spot_plan,
        } = self;
        let spot = match (spot, spot_plan) {
            (None, _) => None,
            (Some(_), None) => return Err("spot sums given but no spot plan was made".into()),
            (Some(v), Some(p)) => {
                let (n, l) = (p.slots.len(), lobes.len());
                if v.len() != n * l * 3 {
                    return Err(format!(
                        "{} spot sums for {n} spot pixels × {l} lobes (needs {})",
                        v.len(),
                        n * l * 3
                    ));
                }
                let e: Vec<Vec<[f64; 3]>> = v
                    .chunks_exact(l * 3)
                    .map(|px| px.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
                    .collect();
                Some((p, e))
            }
        };
        let quadrature = quadrature_from(quadrature, &lobes)?;
        let k = 1 + need.0 as usize + need.1 as usize;
        if sums.len() != out.valid * 3 * k {
            return Err(format!(
                "{} tree sums for {} output slots (needs {})",
                sums.len(),
                out.valid,
                out.valid * 3 * k
            ));
        }
        // Map pixel → slot.
        let mut slot_of = vec![u32::MAX; pixels];
        for (s, &p) in out.pixels.iter().take(out.valid).enumerate() {
            slot_of[p] = s as u32;
        }
        // Column of each open lobe in a slot's values.
        let cols: Vec<usize> = job
            .exact_lobes()
            .iter()
            .map(|l| match l.exponent() {
                0.0 => 1,
                2.0 => 1 + need.0 as usize,
                _ => 0, // the irradiance, and s = 1 (its kernel, unnormalised)
            })
            .collect();
        let plans: Vec<bool> = job.plans().iter().map(|p| is_tree(&p.lobe)).collect();
        let exact = |i: usize, p: usize| {
            let s = slot_of[p] as usize;
            let o = (s * k + cols[i]) * 3;
            [sums[o], sums[o + 1], sums[o + 2]]
        };
        let mut c = job
            .finish_with_spot(exact, 0.0, "", spot, &AtomicBool::new(false))
            .map_err(|e| e.to_string())?;
        // The report as one call writes it: the kernel's name, the tree lobes' strategy, the
        // tree's direct nodes per output over the whole output.
        c.report.isa = c.report.isa.trim_start_matches(" + ").to_string();
        c.report.quadrature = quadrature;
        if let Some(f) = c.report.fast.as_mut() {
            for (p, &t) in f.lobes.iter_mut().zip(&plans) {
                if t {
                    p.strategy = "tree";
                }
            }
            f.tree_direct_nodes_per_output = direct / (out.blocks.len() * out.lanes).max(1) as f64;
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::{map_from, maps_json, options, with_method};

    /// `n` split into `parts` uneven ranges, in order.
    fn ranges(n: usize, parts: usize) -> Vec<(usize, usize)> {
        let mut r = Vec::new();
        let mut a = 0;
        for p in 0..parts {
            let b = if p + 1 == parts {
                n
            } else {
                (a + 1 + p).min(n)
            };
            if a < b {
                r.push((a, b));
            }
            a = b;
        }
        r
    }

    /// The whole run through the split: `parts` workers' ranges (uneven), in unit order; with
    /// `shared`, the spot check's groups too (through the plan's JSON, as a helper gets it).
    fn split(
        map: &EnvMap,
        opts: &ConvolveOptions,
        parts: usize,
        shared: bool,
    ) -> Option<Convolved> {
        let mut job = plan(map, opts).unwrap()?;
        let spot_sums = shared.then(|| {
            let json = job.spot_plan().unwrap();
            let mut v = Vec::new();
            for (a, b) in ranges(job.spot_groups(), parts) {
                v.extend(spot(map, opts, &json, a, b).unwrap());
            }
            v
        });
        let t = TreePart::new(map, opts);
        let n = t.units();
        let (mut sums, mut direct) = (Vec::new(), 0.0);
        for (a, b) in ranges(n, parts) {
            let (v, d) = t.sums(a, b, &|_, _| {}).unwrap();
            sums.extend(v);
            direct += d;
        }
        Some(
            job.finish(
                &sums,
                direct,
                &quadrature(map, opts).unwrap(),
                spot_sums.as_deref(),
            )
            .unwrap(),
        )
    }

    fn bits(c: &Convolved) -> Vec<Vec<u32>> {
        std::iter::once(&c.maps.irradiance)
            .chain(c.maps.specular.iter().map(|l| &l.map))
            .map(|m| m.data().iter().flatten().map(|v| v.to_bits()).collect())
            .collect()
    }

    /// maps.json without the wall-clock fields (0 in wasm, not natively).
    fn report(c: &Convolved) -> serde_json::Value {
        let mut j: serde_json::Value = serde_json::from_str(&maps_json(c, "cpu", None)).unwrap();
        let r = &mut j["report"];
        for f in ["kernel_seconds", "wall_seconds", "lobe_pairs_per_second"] {
            r[f] = 0.into();
        }
        r["fast"]["seconds"] = serde_json::json!([0, 0, 0, 0]);
        j
    }

    /// A sun, a bright line and a sky gradient: every strategy has work.
    fn room(n: usize) -> EnvMap {
        let mut rgb = vec![0.0f32; n * n * 3];
        for j in 0..n {
            for i in 0..n {
                let k = 3 * (j * n + i);
                rgb[k] = 0.1 + 0.5 * j as f32 / n as f32;
                rgb[k + 1] = 0.2;
                rgb[k + 2] = 0.3 + 0.2 * i as f32 / n as f32;
                if j == n / 3 {
                    rgb[k] += 20.0;
                }
            }
        }
        let s = 3 * ((n / 5) * n + n / 2);
        rgb[s..s + 3].copy_from_slice(&[3e4, 2.5e4, 2e4]);
        map_from("angular", n, n, &rgb).unwrap()
    }

    /// The split's maps equal one call's bit for bit and its maps.json is the same, for the
    /// app's lobes, the tree lobes s = 0 and 2 with a narrow one, and without any tree lobe but the
    /// irradiance; at several part counts, with the spot check in the planner or shared out.
    #[test]
    fn split_equals_one_call() {
        let map = room(256);
        for shin in [
            vec![1.0, 5.0, 10.0, 20.0, 40.0, 60.0, 100.0, 160.0],
            vec![0.0, 2.0, 10.0, 300.0],
            vec![10.0, 60.0, 300.0],
        ] {
            let o = with_method(options("angular", 96, &shin).unwrap(), "fast").unwrap();
            let one = crate::core::convolve_cpu(&map, &o, &|_, _| {}).unwrap();
            assert!(units(&o) >= 2, "{} units: nothing to split", units(&o));
            for (parts, shared) in [
                (1, false),
                (2, false),
                (3, false),
                (1, true),
                (2, true),
                (3, true),
            ] {
                let s = split(&map, &o, parts, shared).expect("splittable");
                let (a, b) = (bits(&s), bits(&one));
                for (m, (x, y)) in a.iter().zip(&b).enumerate() {
                    let first = x.iter().zip(y).position(|(p, q)| p != q);
                    assert!(
                        first.is_none(),
                        "map {m} value {first:?}, {shin:?}, {parts} parts, shared {shared}"
                    );
                }
                assert_eq!(a.len(), b.len());
                assert_eq!(
                    report(&s),
                    report(&one),
                    "maps.json, {shin:?}, {parts} parts, shared {shared}"
                );
            }
        }
    }

    /// A lobe the whole run sums with the exact kernel (s = 0.5: no tree, no harmonics) is not
    /// split; a wrong number of sums is an error, not a panic.
    #[test]
    fn refuses_what_it_cannot_split() {
        let map = room(32);
        let o = with_method(options("angular", 16, &[0.5, 10.0]).unwrap(), "fast").unwrap();
        assert!(plan(&map, &o).unwrap().is_none());
        let map = room(256);
        // s = 300: a narrow lobe, whose cut is a float in the spot plan.
        let o = with_method(options("angular", 64, &[10.0, 300.0]).unwrap(), "fast").unwrap();
        let job = plan(&map, &o).unwrap().expect("splittable");
        let q = quadrature(&map, &o).unwrap();
        assert!(quadrature_from("[1]", &[Lobe::Irradiance]).is_err());
        // Spot sums: their count checked, a plan's JSON with a float lost refused; one spot sum
        // 10 % off fails the check (the shared sums are compared, not recomputed).
        let mut job = job;
        let json = job.spot_plan().unwrap();
        let g = job.spot_groups();
        assert!(g >= 2, "{g} spot groups");
        assert!(json.contains("\"f"), "no float in {json}");
        assert!(spot(&map, &o, &json.replacen("\"f", "\"x", 1), 0, g).is_err());
        assert!(spot(&map, &o, &json, 0, g + 1).is_err());
        let mut e = spot(&map, &o, &json, 0, g).unwrap();
        let t = TreePart::new(&map, &o);
        let (sums, direct) = t.sums(0, t.units(), &|_, _| {}).unwrap();
        let job2 = plan(&map, &o).unwrap().unwrap();
        assert!(job2
            .finish(&sums, direct, &q, Some(&e))
            .unwrap_err()
            .contains("no spot plan"));
        let mut job3 = plan(&map, &o).unwrap().unwrap();
        job3.spot_plan().unwrap();
        assert!(job3
            .finish(&sums, direct, &q, Some(&e[1..]))
            .unwrap_err()
            .contains("spot sums"));
        e[4] *= 1.1; // pixel 0, lobe 1 (s = 10), green
        assert!(job.finish(&sums, direct, &q, Some(&e)).is_err());
        let job = plan(&map, &o).unwrap().expect("splittable");
        assert!(job
            .finish(&[1.0; 5], 0.0, &q, None)
            .unwrap_err()
            .contains("tree sums"));
        let t = TreePart::new(&map, &o);
        assert!(t.sums(1, 1, &|_, _| {}).is_err());
    }
}
