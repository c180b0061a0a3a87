//! `SplitFast` and `TreePart`: one fast convolution over several workers (`crate::split`), the
//! same maps and maps.json as `convolveCpu`. A child of `bindings` (it reads `Map` and builds
//! `Maps`); declared there with `#[path = "split_bindings.rs"] mod split_bindings;`.

use super::{err, maps_of, Map, Maps};
use crate::{core, split};
use std::cell::Cell;
use wasm_bindgen::prelude::*;

fn fast_options(
    out_layout: &str,
    out_size: usize,
    shininess: &[f64],
    tolerance: Option<f64>,
) -> Result<envlight_convolve::ConvolveOptions, JsError> {
    let o = core::options(out_layout, out_size, shininess).map_err(err)?;
    let o = core::with_method(o, "fast").map_err(err)?;
    core::with_tolerance(o, tolerance).map_err(err)
}

/// The planning worker's part: every lobe planned, the non-tree lobes summed; `finish` takes the
/// tree lobes' sums from the `TreePart`s.
#[wasm_bindgen]
pub struct SplitFast {
    job: Option<split::SplitJob>,
}

#[wasm_bindgen]
impl SplitFast {
    /// Plans `convolveCpu(map, outLayout, outSize, shininess, _, "fast", tolerance)` for a split;
    /// `undefined` where it cannot be split bit-identically (run it whole then). Blocks.
    pub fn plan(
        map: &Map,
        out_layout: &str,
        out_size: usize,
        shininess: &[f64],
        tolerance: Option<f64>,
    ) -> Result<Option<SplitFast>, JsError> {
        let o = fast_options(out_layout, out_size, shininess, tolerance)?;
        Ok(split::plan(&map.map, &o)
            .map_err(err)?
            .map(|job| SplitFast { job: Some(job) }))
    }

    /// The spot check's plan as JSON, for `splitSpot` in any worker of the job (its exact sums
    /// then run beside the tree sums); `spotGroups` then counts its groups.
    #[wasm_bindgen(js_name = spotPlan)]
    pub fn spot_plan(&mut self) -> Result<String, JsError> {
        let job = self
            .job
            .as_mut()
            .ok_or_else(|| err("this split is already finished"))?;
        job.spot_plan().map_err(err)
    }

    /// Groups of the spot plan (`splitSpot` takes ranges of them).
    #[wasm_bindgen(getter, js_name = spotGroups)]
    pub fn spot_groups(&self) -> usize {
        self.job.as_ref().map_or(0, split::SplitJob::spot_groups)
    }

    /// The maps: `sums` every unit's tree sums in unit order (`TreePart.sums`, concatenated),
    /// `direct` their `direct` counts added, `quadrature` what `splitQuadrature` returned, `spot`
    /// every spot group's `splitSpot` sums in group order (absent: the spot check runs here).
    /// Once; an error where the spot check exceeds the tolerance.
    pub fn finish(
        &mut self,
        sums: &[f64],
        direct: f64,
        quadrature: &str,
        spot: Option<Vec<f64>>,
    ) -> Result<Maps, JsError> {
        let job = self
            .job
            .take()
            .ok_or_else(|| err("this split is already finished"))?;
        Ok(maps_of(
            job.finish(sums, direct, quadrature, spot.as_deref())
                .map_err(err)?,
            "cpu",
            None,
        ))
    }
}

/// The white-furnace quadrature check of a split convolution (JSON for `SplitFast.finish`), run by
/// another worker beside the tree sums.
#[wasm_bindgen(js_name = splitQuadrature)]
pub fn split_quadrature(
    map: &Map,
    out_layout: &str,
    out_size: usize,
    shininess: &[f64],
) -> Result<String, JsError> {
    let o = fast_options(out_layout, out_size, shininess, None)?;
    split::quadrature(&map.map, &o).map_err(err)
}

/// The spot check's exact sums at groups `from..to` of `plan` (`SplitFast.spotPlan`) for the
/// convolution `SplitFast.plan` was given the same arguments for (f64, per pixel, per lobe, RGB).
#[wasm_bindgen(js_name = splitSpot)]
pub fn split_spot(
    map: &Map,
    out_layout: &str,
    out_size: usize,
    shininess: &[f64],
    plan: &str,
    from: usize,
    to: usize,
) -> Result<Vec<f64>, JsError> {
    let o = fast_options(out_layout, out_size, shininess, None)?;
    split::spot(&map.map, &o, plan, from, to).map_err(err)
}

/// One worker's tree for a split convolution, summed over ranges of units.
#[wasm_bindgen]
pub struct TreePart {
    part: split::TreePart,
    direct: Cell<f64>,
}

#[wasm_bindgen]
impl TreePart {
    /// The input's tree for the convolution `SplitFast.plan` was given the same arguments for.
    #[wasm_bindgen(constructor)]
    pub fn new(
        map: &Map,
        out_layout: &str,
        out_size: usize,
        shininess: &[f64],
    ) -> Result<TreePart, JsError> {
        let o = fast_options(out_layout, out_size, shininess, None)?;
        Ok(TreePart {
            part: split::TreePart::new(&map.map, &o),
            direct: Cell::new(0.0),
        })
    }

    /// Units of work (ranges of output slots).
    #[wasm_bindgen(getter)]
    pub fn units(&self) -> usize {
        self.part.units()
    }

    /// The tree sums of units `from..to` (f64, per slot the irradiance, then s = 0 and s = 2
    /// where asked for, RGB each); `direct` is then their count of directly summed nodes.
    pub fn sums(&self, from: usize, to: usize) -> Result<Vec<f64>, JsError> {
        let (v, d) = self.part.sums(from, to, &|_, _| {}).map_err(err)?;
        self.direct.set(d);
        Ok(v)
    }

    /// The last `sums` call's count of nodes summed directly (for `SplitFast.finish`).
    #[wasm_bindgen(getter)]
    pub fn direct(&self) -> f64 {
        self.direct.get()
    }
}
