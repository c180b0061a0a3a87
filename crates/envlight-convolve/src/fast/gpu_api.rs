//! What a GPU back end needs of the fast method (issue 13, part 3): the CPU plans every lobe and
//! runs the parts whose cost is O(N_in) or O(N_out) with a small constant (the harmonic transforms,
//! narrow caps and f64 sums above [`super::F64_SHININESS`]); the lobes the CPU would serve by the
//! tree, a cap or the direct sum go to an exact kernel elsewhere — exact, so within any tolerance —
//! and the spot check (the independent oracle, the CPU's exact kernel) and the report stay the CPU
//! method's. Units: unnormalised sums Σ_j L_j Ω_j max(0, r·ω_j)^s in the input's radiance units
//! times steradians (irradiance: exponent 1), as the exact kernels return them.
//!
//! Use: [`plan`], sum [`FastJob::exact_lobes`] at every valid output pixel, [`FastJob::finish`].

pub use super::spot::SpotPlan;
use super::{finish, spot, stage, Staged};
use crate::kernel::Isa;
use crate::nodes::OutputBlocks;
use crate::{ConvolveError, ConvolveOptions, Convolved, Method, Report};
use envlight_core::{EnvMap, Lobe};
use std::sync::atomic::AtomicBool;

/// Folds the stage's per-part progress into one increasing `(done, PLAN_STEPS)` (see
/// [`plan_with_progress`]).
#[derive(Default)]
struct Parts(std::sync::Mutex<PartsState>);

#[derive(Default)]
struct PartsState {
    started: bool,
    part: i32,
    last: (usize, usize),
    sent: usize,
}

impl Parts {
    fn report(&self, d: usize, t: usize, progress: &(dyn Fn(usize, usize) + Sync)) {
        if t == 0 {
            return;
        }
        let Ok(mut s) = self.0.lock() else { return };
        // A new part: another total, or the last part had ended. (A parallel part's straggler,
        // (d, t) after (t, t), reads as the next part's: the bar runs ahead, never back.)
        if s.started && (t != s.last.1 || s.last.0 >= s.last.1) {
            s.part += 1;
        } else if s.started && d <= s.last.0 {
            return;
        }
        s.started = true;
        s.last = (d, t);
        let lo = 1.0 - 0.5f64.powi(s.part);
        let f = lo + (1.0 - lo) * 0.5 * (d.min(t) as f64 / t as f64);
        // Below PLAN_STEPS: that one is the plan's end.
        let v = ((f * PLAN_STEPS as f64) as usize).min(PLAN_STEPS - 1);
        if v > s.sent {
            s.sent = v;
            progress(v, PLAN_STEPS);
        }
    }
}

/// The fast method with its exact-kernel lobes left open.
pub struct FastJob {
    staged: Staged,
    out: OutputBlocks,
    opts: ConvolveOptions,
    isa: Isa,
    input: envlight_core::MapShape,
    t0: envlight_core::clock::Stopwatch,
}

/// Validates `opts` (which must ask for [`Method::Fast`]), plans every lobe and sums on the CPU
/// those that do not go to the exact kernel. Blocking; `cancel` is checked between stages.
pub fn plan(
    map: &EnvMap,
    opts: &ConvolveOptions,
    cancel: &AtomicBool,
) -> Result<FastJob, ConvolveError> {
    plan_with_progress(map, opts, &|_, _| {}, cancel)
}

/// [`plan`]'s progress: one stage `(done, PLAN_STEPS)`, `done` increasing, ending at
/// `(PLAN_STEPS, PLAN_STEPS)` when the plan is ready.
pub const PLAN_STEPS: usize = 1000;

/// [`plan`] with `progress(done, PLAN_STEPS)` (possibly from several threads, one call at a
/// time). The CPU's stages report per part (harmonics, caps, narrow lobes), each from 0, and how
/// many parts run is known only at the end: part k fills [1 − 2⁻ᵏ, 1 − 2⁻ᵏ⁻¹) of the range.
pub fn plan_with_progress(
    map: &EnvMap,
    opts: &ConvolveOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<FastJob, ConvolveError> {
    crate::validate(opts)?;
    if opts.method != Method::Fast {
        return Err(ConvolveError::Invalid(
            "fast::gpu_api::plan needs Method::Fast".into(),
        ));
    }
    let t0 = crate::now();
    let isa = crate::cpu_isa(opts)?;
    let out = OutputBlocks::new(opts.output, isa.lanes());
    let parts = Parts::default();
    let staged = stage(
        map,
        opts,
        &out,
        isa,
        true,
        &|d, t| parts.report(d, t, progress),
        cancel,
    )?;
    progress(PLAN_STEPS, PLAN_STEPS);
    Ok(FastJob {
        staged,
        out,
        opts: opts.clone(),
        isa,
        input: map.shape(),
        t0,
    })
}

impl FastJob {
    /// The lobes to sum exactly at every valid output pixel, in [`FastJob::finish`]'s order
    /// (possibly none: then no GPU work is needed).
    pub fn exact_lobes(&self) -> Vec<Lobe> {
        self.staged
            .deferred
            .iter()
            .map(|&k| self.staged.lobes[k])
            .collect()
    }

    /// The per-lobe plan so far (strategy [`super::EXACT_ELSEWHERE`] for the open lobes).
    pub fn plans(&self) -> &[super::LobePlan] {
        &self.staged.plans
    }

    /// Fills the open lobes from `exact(i, p)` (the unnormalised sum of `exact_lobes()[i]` at map
    /// pixel index `p`, every valid pixel of `opts.output`), runs the spot check and the quadrature
    /// check, and returns the maps with the report of [`crate::convolve`] (its kernel and wall
    /// times from [`plan`] on). `exact_seconds` (time the exact kernel took) is added to the fast
    /// report's direct time; `backend` names the kernel in `isa`.
    pub fn finish(
        self,
        exact: impl Fn(usize, usize) -> [f64; 3],
        exact_seconds: f64,
        backend: &str,
        cancel: &AtomicBool,
    ) -> Result<Convolved, ConvolveError> {
        self.finish_with_spot(exact, exact_seconds, backend, None, cancel)
    }

    /// The spot check's plan: its pixels and the narrow lobes' cuts, fixed by what [`plan`] summed.
    /// Its exact sums ([`spot_exact`], in any worker holding the input) can run while the open
    /// lobes are summed; [`FastJob::finish_with_spot`] then compares them.
    pub fn spot_plan(&self) -> SpotPlan {
        spot::plan(
            &self.staged.std_nodes,
            &self.out,
            &self.staged.lobes,
            &self.staged.sums,
            &self.opts,
        )
    }

    /// [`FastJob::finish`] with the spot check's exact sums computed elsewhere: `spot` = the plan
    /// of [`FastJob::spot_plan`] and its exact sums at every pixel, groups in order (the same
    /// values as the spot check computes itself, bit for bit). `None`: the spot check runs here.
    pub fn finish_with_spot(
        self,
        exact: impl Fn(usize, usize) -> [f64; 3],
        exact_seconds: f64,
        backend: &str,
        spot_sums: Option<(SpotPlan, Vec<Vec<[f64; 3]>>)>,
        cancel: &AtomicBool,
    ) -> Result<Convolved, ConvolveError> {
        let FastJob {
            mut staged,
            out,
            opts,
            isa,
            input,
            t0,
        } = self;
        for (i, &k) in staged.deferred.iter().enumerate() {
            for (slot, &p) in out.pixels.iter().take(out.valid).enumerate() {
                staged.sums[slot][k] = exact(i, p);
            }
        }
        staged.seconds[2] += exact_seconds;
        let lobes = staged.lobes.clone();
        let spot = spot_sums.as_ref().map(|(p, e)| (p, e.as_slice()));
        let (sums, fast_report, nodes) = finish(staged, &opts, &out, isa, spot, cancel)?;
        let kernel_seconds = crate::secs(t0);
        let maps = crate::assemble(opts.output, &out, &lobes, &sums);
        let quadrature = crate::quadrature_check(
            &nodes,
            &out,
            &opts.shininess,
            isa,
            opts.quadrature_probes,
            input,
            cancel,
        )?;
        let wall_seconds = crate::secs(t0);
        let lobe_pairs = nodes.valid_pixels as f64 * out.valid as f64 * lobes.len() as f64;
        let report = Report {
            method: Method::Fast,
            isa: format!("{backend} + {}", isa.name()),
            threads: crate::threads(),
            input_pixels: nodes.valid_pixels,
            input_nodes: nodes.len(),
            output_pixels: out.valid,
            lobes: lobes.len(),
            lobe_pairs,
            culled_fraction: 0.0,
            kernel_seconds,
            wall_seconds,
            lobe_pairs_per_second: crate::per_second(lobe_pairs, wall_seconds),
            quadrature,
            fast: Some(fast_report),
        };
        Ok(Convolved { maps, report })
    }
}

/// The spot check's exact sums at `groups` of `plan` (see [`SpotPlan::groups`]), from the input map
/// and the same options [`plan`] ran with: `[pixel][lobe]`, unnormalised, the same values the
/// spot check computes itself. For sharing the spot check out over workers.
pub fn spot_exact(
    map: &EnvMap,
    opts: &ConvolveOptions,
    plan: &SpotPlan,
    groups: std::ops::Range<usize>,
    cancel: &AtomicBool,
) -> Result<Vec<Vec<[f64; 3]>>, ConvolveError> {
    crate::validate(opts)?;
    let isa = crate::cpu_isa(opts)?;
    let out = OutputBlocks::new(opts.output, isa.lanes());
    let omega = crate::solid_angles(map.shape());
    let nodes = crate::nodes::InputNodes::new(map, opts.supersample, 16, &omega);
    let lobes = crate::lobes_of(&opts.shininess);
    spot::exact_at(
        plan,
        groups,
        &nodes,
        &out,
        &lobes,
        &opts.shininess,
        isa,
        cancel,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parts of the stage's progress (each from 1, the same total twice, the harmonics' lone
    /// (1, 1) twice, an out-of-order call) fold into one increasing sequence below PLAN_STEPS,
    /// part k within [1 − 2⁻ᵏ, 1 − 2⁻ᵏ⁻¹)·PLAN_STEPS.
    #[test]
    fn parts_fold_into_one_increasing_stage() {
        let calls: Vec<(usize, usize, i32)> = [(1, 1, 0), (1, 1, 1)]
            .into_iter()
            .chain([(1, 4, 2), (3, 4, 2), (2, 4, 2), (4, 4, 2)])
            .chain((1..=4).map(|d| (d, 4, 3)))
            .chain([(1, 0, 3)])
            .collect();
        let out = std::sync::Mutex::new(Vec::new());
        let record = |d: usize, t: usize| out.lock().unwrap().push((d, t));
        let parts = Parts::default();
        let mut expect_part = Vec::new();
        for &(d, t, k) in &calls {
            let n = out.lock().unwrap().len();
            parts.report(d, t, &record);
            if out.lock().unwrap().len() > n {
                expect_part.push(k);
            }
        }
        let out = out.into_inner().unwrap();
        assert!(out.iter().all(|&(_, t)| t == PLAN_STEPS), "{out:?}");
        assert!(out.windows(2).all(|w| w[0].0 < w[1].0), "{out:?}");
        assert!(out.iter().all(|&(d, _)| d > 0 && d < PLAN_STEPS), "{out:?}");
        for (&(d, _), &k) in out.iter().zip(&expect_part) {
            let lo = (1.0 - 0.5f64.powi(k)) * PLAN_STEPS as f64;
            let hi = (1.0 - 0.5f64.powi(k + 1)) * PLAN_STEPS as f64;
            assert!(
                d as f64 >= lo.floor() && d as f64 <= hi,
                "part {k}: {d} ∉ [{lo}, {hi}]"
            );
        }
        // Every part reported something (the out-of-order (2, 4) and the (1, 0) did not).
        assert_eq!(out.len(), calls.len() - 2, "{out:?}");
    }

    /// `plan_with_progress` ends at (PLAN_STEPS, PLAN_STEPS) after values strictly inside, and
    /// plans exactly what `plan` does (the same maps from the same exact sums).
    #[test]
    fn plan_reports_and_plans_the_same() {
        use envlight_core::MapShape;
        let shape = MapShape::angular(32);
        let mut map = EnvMap::constant(shape, [0.2, 0.3, 0.4]);
        map.data_mut()[16 * 32 + 9] = [500.0; 3];
        // 1: left open; 10: harmonics (forced); 300: f64 narrow lobe on the CPU.
        let mut opts = ConvolveOptions::new(MapShape::angular(16), vec![1.0, 10.0, 300.0]);
        opts.method = Method::Fast;
        opts.tolerance = 1e-3;
        opts.prefer_harmonics = true;
        opts.quadrature_probes = 0;
        opts.spot_check = 0;
        let no = AtomicBool::new(false);
        let seen = std::sync::Mutex::new(Vec::new());
        let a = plan_with_progress(&map, &opts, &|d, t| seen.lock().unwrap().push((d, t)), &no)
            .expect("plan");
        let seen = seen.into_inner().unwrap();
        assert_eq!(seen.last(), Some(&(PLAN_STEPS, PLAN_STEPS)), "{seen:?}");
        assert!(seen.windows(2).all(|w| w[0].0 < w[1].0), "{seen:?}");
        assert!(
            seen.iter().any(|&(d, _)| d > 0 && d < PLAN_STEPS),
            "{seen:?}"
        );
        let b = plan(&map, &opts, &no).expect("plan");
        assert_eq!(a.exact_lobes(), b.exact_lobes());
        // Any exact sums will do (no spot check to reject them): the same for both.
        let exact = |i: usize, p: usize| [(i * 7 + p % 13) as f64 + 1.0; 3];
        let x = a.finish(exact, 0.0, "t", &no).expect("finish");
        let y = b.finish(exact, 0.0, "t", &no).expect("finish");
        assert_eq!(x.maps.irradiance.data(), y.maps.irradiance.data());
        assert_eq!(x.maps.specular.len(), 3);
        for (u, v) in x.maps.specular.iter().zip(&y.maps.specular) {
            assert_eq!(u.map.data(), v.map.data());
        }
    }
}
