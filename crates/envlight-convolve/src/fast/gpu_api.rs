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
    crate::validate(opts)?;
    if opts.method != Method::Fast {
        return Err(ConvolveError::Invalid(
            "fast::gpu_api::plan needs Method::Fast".into(),
        ));
    }
    let t0 = crate::now();
    let isa = crate::cpu_isa(opts)?;
    let out = OutputBlocks::new(opts.output, isa.lanes());
    let staged = stage(map, opts, &out, isa, true, &|_, _| {}, cancel)?;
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
