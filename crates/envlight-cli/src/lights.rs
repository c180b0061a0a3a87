//! `envlight lights MAP --out lights.json`: the map's dominant lights (envlight_core::lights) as JSON
//! and the remainder map as an EXR beside it. Loading, printing and atomic output only.

use crate::LayoutArg;
use anyhow::{bail, Context, Result};
use clap::Args;
use envlight_core::io::{write_atomic, write_map, ExrPrecision};
use envlight_core::lights::{extract, match_lights, Extraction, Light, LightOptions, Matching};
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct LightsArgs {
    /// The environment map (.exr, .hdr, …).
    input: PathBuf,
    /// Output JSON; the remainder map is written beside it as <stem>.remainder.exr.
    #[arg(long)]
    out: PathBuf,
    /// Input layout override.
    #[arg(long, value_enum)]
    in_layout: Option<LayoutArg>,
    /// The capture's coverage map (B = 1 where saturated in every frame → lights are lower bounds).
    /// Default: <MAP stem>.coverage.exr beside the map, if it exists.
    #[arg(long)]
    coverage: Option<PathBuf>,
    /// Region pixels are at least this fraction of the peak's luminance.
    #[arg(long, default_value_t = 0.01)]
    relative_threshold: f64,
    /// "Far above the surroundings": peak ≥ this × its ring and × the map's median.
    #[arg(long, default_value_t = 8.0)]
    contrast: f64,
    /// Keep a light only if it gives at least this fraction of a facing surface's irradiance.
    #[arg(long, default_value_t = 0.05)]
    min_share: f64,
    /// At most this many lights.
    #[arg(long, default_value_t = 8)]
    max_lights: usize,
    /// Passes of the 3×3 smoothing of the luminance the regions are grown on (0 = raw pixels).
    #[arg(long, default_value_t = 2)]
    smoothing: usize,
    /// Ground truth to compare with: a map (its lights found with the same options) or a
    /// lights.json; prints the one-to-one matching (greedy by power) and adds it to the JSON.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// --reference: a found light farther than this (degrees) from a truth light is not its match.
    #[arg(long, default_value_t = 5.0)]
    match_angle: f64,
    /// Overwrite existing outputs.
    #[arg(long)]
    force: bool,
}

/// The remainder's path for a lights.json path.
pub fn remainder_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "lights".into());
    out.with_file_name(format!("{stem}.remainder.exr"))
}

/// The lights as the JSON `envlight lights` writes.
pub fn lights_json(input: &Path, ex: &Extraction) -> serde_json::Value {
    let s = ex.remainder.shape();
    serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "input": input.display().to_string(),
        "layout": s.layout, "width": s.width, "height": s.height,
        "conventions": "+z up, directions towards the light; power = ∫(L − surroundings) dω over the light's pixels (radiance·sr = the irradiance it gives a surface facing it); solid angles in sr",
        "lights": ex.lights,
        "report": ex.report,
    })
}

pub fn cmd_lights(a: LightsArgs) -> Result<()> {
    if a.out.extension().and_then(|e| e.to_str()) != Some("json") {
        bail!("{}: --out must name a .json file", a.out.display());
    }
    let rem_path = remainder_path(&a.out);
    for p in [&a.out, &rem_path] {
        if p.exists() && !a.force {
            bail!(
                "{}: already exists (pass --force to overwrite)",
                p.display()
            );
        }
    }
    let l = crate::load(&a.input, a.in_layout)?;
    let map = l.map;
    let cov_path = a.coverage.clone().or_else(|| {
        let stem = a.input.file_stem()?.to_string_lossy().into_owned();
        let p = a.input.with_file_name(format!("{stem}.coverage.exr"));
        p.exists().then_some(p)
    });
    let saturated = match &cov_path {
        None => None,
        Some(p) => {
            let c = crate::load(p, a.in_layout)?.map;
            if c.shape() != map.shape() {
                bail!(
                    "{}: coverage map is {:?} {}×{}, the map {} is {:?} {}×{}",
                    p.display(),
                    c.shape().layout,
                    c.shape().width,
                    c.shape().height,
                    a.input.display(),
                    map.shape().layout,
                    map.shape().width,
                    map.shape().height
                );
            }
            Some(c.data().iter().map(|v| v[2] > 0.5).collect::<Vec<bool>>())
        }
    };
    let opts = LightOptions {
        relative_threshold: a.relative_threshold,
        contrast: a.contrast,
        min_share: a.min_share,
        max_lights: a.max_lights,
        smoothing: a.smoothing,
        ..Default::default()
    };
    if !(a.match_angle > 0.0 && a.match_angle <= 180.0) {
        bail!(
            "--match-angle must be in (0, 180] degrees (got {})",
            a.match_angle
        );
    }
    let ex = extract(&map, saturated.as_deref(), &opts)
        .with_context(|| format!("{}", a.input.display()))?;
    if ex.report.energy_relative_error > 1e-4 {
        bail!(
            "{}: remainder + lights differ from the map's energy by {:.2e} (internal error)",
            a.input.display(),
            ex.report.energy_relative_error
        );
    }
    let reference = match &a.reference {
        None => None,
        Some(p) => {
            let truth = reference_lights(p, a.in_layout, &opts)?;
            let m = match_lights(&truth, &ex.lights, a.match_angle);
            Some((p, truth, m))
        }
    };
    let mut json = lights_json(&a.input, &ex);
    if let Some((p, truth, m)) = &reference {
        json["reference"] = serde_json::json!({
            "path": p.display().to_string(), "lights": truth, "matching": m,
        });
    }
    write_map(&rem_path, &ex.remainder, ExrPrecision::F32, a.force)?;
    write_atomic(
        &a.out,
        serde_json::to_string_pretty(&json)?.as_bytes(),
        a.force,
    )?;
    print_lights(&ex);
    if let Some((p, truth, m)) = &reference {
        println!("matched to {} ({} light(s)):", p.display(), truth.len());
        print_matching(truth, &ex.lights, m);
    }
    if cov_path.is_none() {
        println!("no coverage map: whether a light is clipped (a lower bound) is unknown");
    }
    println!(
        "{} (+ {}): {}",
        a.out.display(),
        rem_path.file_name().unwrap_or_default().to_string_lossy(),
        ex.report.stop
    );
    Ok(())
}

/// The lights as a table on stdout.
pub fn print_lights(ex: &Extraction) {
    println!("| # | direction (x, y, z) | elevation | azimuth | solid angle (sr) | cone | power (RGB) | share | clipped |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (k, l) in ex.lights.iter().enumerate() {
        let d = l.direction;
        println!(
            "| {} | ({:.4}, {:.4}, {:.4}) | {:.2}° | {:.2}° | {:.3e} | {:.2}° | ({:.4}, {:.4}, {:.4}) | {:.1} % | {} |",
            k + 1,
            d[0],
            d[1],
            d[2],
            d[2].clamp(-1.0, 1.0).asin().to_degrees(),
            d[1].atan2(d[0]).to_degrees(),
            l.solid_angle,
            l.cone_half_angle_deg,
            l.power[0],
            l.power[1],
            l.power[2],
            100.0 * l.share,
            match l.clipped {
                Some(true) => "yes (lower bound)",
                Some(false) => "no",
                None => "unknown",
            }
        );
    }
    println!(
        "energy: map ({:.4}, {:.4}, {:.4}), remainder + lights − map: {:.1e} relative",
        ex.report.energy_map[0],
        ex.report.energy_map[1],
        ex.report.energy_map[2],
        ex.report.energy_relative_error
    );
}

/// The reference's lights: read from a lights.json, or found in a map with `opts`.
fn reference_lights(
    p: &Path,
    layout: Option<LayoutArg>,
    opts: &LightOptions,
) -> Result<Vec<Light>> {
    if p.extension().and_then(|e| e.to_str()) == Some("json") {
        let text = std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}", p.display()))?;
        let lights = v
            .get("lights")
            .with_context(|| format!("{}: no \"lights\" (is it a lights.json?)", p.display()))?;
        return serde_json::from_value(lights.clone())
            .with_context(|| format!("{}: \"lights\"", p.display()));
    }
    let map = crate::load(p, layout)?.map;
    Ok(extract(&map, None, opts)
        .with_context(|| format!("{}", p.display()))?
        .lights)
}

/// The matching as a table: each truth light, its match (angle, power ratio) or "unmatched", then
/// the found lights nothing matched.
pub fn print_matching(truth: &[Light], found: &[Light], m: &Matching) {
    let ea = |d: [f64; 3]| {
        (
            d[2].clamp(-1.0, 1.0).asin().to_degrees(),
            d[1].atan2(d[0]).to_degrees(),
        )
    };
    println!("| truth # | elevation, azimuth | share | found # | angle | power found/truth | found share |");
    println!("|---|---|---|---|---|---|---|");
    for p in &m.pairs {
        let t = &truth[p.truth];
        let (e, z) = ea(t.direction);
        match (p.found, p.angle_deg, p.power_ratio) {
            (Some(f), Some(a), Some(r)) => println!(
                "| {} | {e:.2}°, {z:.2}° | {:.1} % | {} | {a:.3}° | {:+.1} % | {:.1} % |",
                p.truth + 1,
                100.0 * t.share,
                f + 1,
                100.0 * (r - 1.0),
                100.0 * found[f].share
            ),
            _ => println!(
                "| {} | {e:.2}°, {z:.2}° | {:.1} % | unmatched (none within {}°) | — | — | — |",
                p.truth + 1,
                100.0 * t.share,
                m.max_angle_deg
            ),
        }
    }
    for &f in &m.unmatched_found {
        let (e, z) = ea(found[f].direction);
        println!(
            "| — | found {} unmatched: {e:.2}°, {z:.2}° | — | {} | — | — | {:.1} % |",
            f + 1,
            f + 1,
            100.0 * found[f].share
        );
    }
    let worst = m
        .pairs
        .iter()
        .filter_map(|p| p.angle_deg)
        .fold(0.0f64, f64::max);
    println!(
        "{} of {} truth light(s) matched, worst angle {worst:.3}°; {} found light(s) unmatched",
        m.pairs.iter().filter(|p| p.found.is_some()).count(),
        m.pairs.len(),
        m.unmatched_found.len()
    );
}
