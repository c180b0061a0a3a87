//! Capture commands (paper §3.1): `simulate-scan`, `calibrate`, `capture`, `eval-capture`,
//! `bench-capture`. Thin shells over envlight-capture with progress bars, Ctrl-C and atomic output.

use crate::outdir::OutDir;
use crate::{LayoutArg, CANCEL};
use anyhow::{bail, Context, Result};
use clap::Args;
use envlight_capture::eval::{
    brightest_light, irradiance_errors, irradiance_report, light_near, map_errors,
    orientation_errors,
};
use envlight_capture::folder::{write_scan, CaptureFolder, FrameFormat};
use envlight_capture::pipeline::{capture, CaptureOptions, CaptureOutput};
use envlight_capture::response::{calibrate, BracketImage, CalibrationWarning};
use envlight_capture::simulate::{simulate, Scan, SimConfig};
use envlight_capture::CaptureError;
use envlight_core::io::{write_map, ExrPrecision};
use envlight_core::{EnvMap, Frame, MapShape};
use indicatif::ProgressBar;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::Instant;

fn cancelled() -> bool {
    CANCEL.load(Ordering::Relaxed)
}

fn bar(quiet: bool, what: &str) -> ProgressBar {
    crate::progress_bar(quiet, what, "frames")
}

fn cap_err(e: CaptureError) -> anyhow::Error {
    match e {
        CaptureError::Cancelled => anyhow::anyhow!("cancelled"),
        e => anyhow::anyhow!(e),
    }
}

/// Simulate a scan with a progress bar; Ctrl-C stops after the rendering.
fn simulate_with_bar(gt: &EnvMap, cfg: &SimConfig, quiet: bool, what: &str) -> Result<Scan> {
    let pb = bar(quiet, what);
    let scan = simulate(gt, cfg, &|_, n| {
        pb.set_length(n as u64);
        pb.inc(1);
    });
    pb.finish_and_clear();
    if cancelled() {
        bail!("cancelled");
    }
    Ok(scan)
}

/// The capture pipeline with a progress bar and Ctrl-C.
fn run_capture(
    manifest: &envlight_capture::Manifest,
    response: &envlight_capture::Response,
    load: &(dyn Fn(usize) -> envlight_capture::Result<Vec<u8>> + Sync),
    opts: &CaptureOptions,
    quiet: bool,
) -> Result<CaptureOutput> {
    let pb = bar(quiet, "capture");
    let out = capture(manifest, response, load, opts, &cancelled, &|what, i, n| {
        pb.set_message(what.to_string());
        pb.set_length(n as u64);
        pb.set_position(i as u64);
    })
    .map_err(cap_err);
    pb.finish_and_clear();
    out
}

#[derive(Args, Clone)]
pub struct SimArgs {
    /// Frame width in pixels (4:3 with --height, what phone sensors deliver).
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    /// Frame height in pixels.
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = 65.0)]
    pub hfov: f64,
    /// Scan duration (s) and frame rate kept by the app (frames/s).
    #[arg(long, default_value_t = 52.0)]
    pub duration: f64,
    /// Frames per second kept by the app.
    #[arg(long, default_value_t = 8.0)]
    pub fps: f64,
    /// Largest injected gyro drift over the scan, degrees.
    #[arg(long, default_value_t = 6.0)]
    pub drift_deg: f64,
    /// Plain auto-exposure: no bracketing sweep (what a browser without exposure control gives).
    #[arg(long)]
    pub no_sweep: bool,
    /// Seed of the simulated noise and drift.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl SimArgs {
    pub fn config(&self) -> Result<SimConfig> {
        if !(32..=4096).contains(&self.width) || !(32..=4096).contains(&self.height) {
            bail!("--width/--height must be in 32…4096");
        }
        if !(self.hfov > 10.0 && self.hfov < 150.0) {
            bail!("--hfov must be in (10, 150) degrees");
        }
        let duration_ok = self.duration > 1.0 && self.duration <= 600.0;
        let fps_ok = self.fps > 0.1 && self.fps <= 60.0;
        if !(duration_ok && fps_ok) {
            bail!("--duration must be in (1, 600] s and --fps in (0.1, 60]");
        }
        if !(0.0..=45.0).contains(&self.drift_deg) {
            bail!("--drift-deg must be in 0…45");
        }
        let mut c = SimConfig {
            width: self.width,
            height: self.height,
            hfov_deg: self.hfov,
            duration_s: self.duration,
            fps: self.fps,
            drift_deg: self.drift_deg,
            seed: self.seed,
            ..SimConfig::default()
        };
        if self.no_sweep {
            c.sweep_ev.clear();
        }
        Ok(c)
    }
}

#[derive(Args)]
pub struct SimulateArgs {
    /// Ground-truth HDR environment map (EXR/HDR, any layout).
    pub input: PathBuf,
    /// Output capture folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame files: jpeg (what phones write) or png (lossless).
    #[arg(long, default_value = "jpeg")]
    pub frames: String,
    /// JPEG quality of the frames (1–100).
    #[arg(long, default_value_t = 95)]
    pub quality: u8,
    #[command(flatten)]
    pub sim: SimArgs,
    /// Input layout, if the file does not say.
    #[arg(long, value_enum)]
    pub in_layout: Option<LayoutArg>,
    /// Replace an existing scan folder (one written by simulate-scan).
    #[arg(long)]
    pub force: bool,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn simulate_scan(a: SimulateArgs) -> Result<()> {
    let fmt = match a.frames.as_str() {
        "png" => FrameFormat::Png,
        "jpeg" | "jpg" => FrameFormat::Jpeg(a.quality.clamp(50, 100)),
        other => bail!("--frames: expected jpeg or png, got {other:?}"),
    };
    let cfg = a.sim.config()?;
    let dir = OutDir::create(&a.out, a.force, &crate::outdir::SIMULATED_SCAN)?;
    let gt = crate::load(&a.input, a.in_layout)?.map;
    let scan = simulate_with_bar(&gt, &cfg, a.quiet, "rendering frames")?;
    let pb = bar(a.quiet, "writing frames");
    write_scan(&scan, dir.path(), fmt, &cancelled, &|i, n| {
        pb.set_length(n as u64);
        pb.set_position(i as u64);
    })
    .map_err(cap_err)?;
    pb.finish_and_clear();
    let path = dir.commit()?;
    let drift = scan.truth.imu_error_deg.iter().copied().fold(0.0, f64::max);
    println!(
        "{}: {} frames {}×{} over {:.0} s (+ an {}-shot bracket in bracket/), IMU error up to {:.2}° (truth in truth.json)",
        path.display(),
        scan.frames.len(),
        cfg.width,
        cfg.height,
        cfg.duration_s,
        scan.bracket_frames.len(),
        drift
    );
    println!(
        "next: envlight calibrate {0}/bracket --out {0}/response.json && envlight capture {0} --out env.exr",
        path.display()
    );
    Ok(())
}

/// One line per channel: the levels the bracket constrains and the standard errors there.
fn print_coverage(cal: &envlight_capture::response::Calibration) {
    use envlight_capture::response::{CHECK_LEVELS, MAX_LEVEL_REL_SE, MIN_LEVEL_SAMPLES};
    let (lo, hi) = CHECK_LEVELS;
    let mut parts = Vec::new();
    for (c, name) in ["R", "G", "B"].iter().enumerate() {
        let cov = &cal.coverage;
        let ok = (lo..=hi).filter(|&z| cov.constrained(c, z)).count();
        let mut se: Vec<f64> = (lo..=hi)
            .filter_map(|z| cov.rel_std_error[c][z as usize])
            .collect();
        se.sort_by(|a, b| a.total_cmp(b));
        let med = se.get(se.len() / 2).copied().unwrap_or(f64::NAN);
        let max = se.last().copied().unwrap_or(f64::NAN);
        parts.push(format!(
            "{name} {ok}/{} (standard error median {:.2} %, max {:.1} %)",
            hi - lo + 1,
            100.0 * med,
            100.0 * max
        ));
    }
    println!(
        "levels {lo}…{hi} constrained (≥ {MIN_LEVEL_SAMPLES} observations, standard error ≤ {:.0} %): {}; exposures span {:.1} stops",
        100.0 * MAX_LEVEL_REL_SE,
        parts.join(", "),
        cal.coverage.exposure_stops
    );
}

#[derive(Args)]
pub struct CalibrateArgs {
    /// A capture folder holding a static bracket (same view, several exposures).
    pub bracket: PathBuf,
    /// Output response file (JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// A true response to compare with (default: ../true_response.json of a simulated scan, if any).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Pixel positions sampled from the bracket (more constrain rarely seen levels better).
    #[arg(long, default_value_t = 20000)]
    pub samples: usize,
    /// Replace an existing response file.
    #[arg(long)]
    pub force: bool,
}

pub fn cmd_calibrate(a: CalibrateArgs) -> Result<()> {
    if a.out.exists() && !a.force {
        bail!(
            "{}: already exists (pass --force to replace it)",
            a.out.display()
        );
    }
    let folder = CaptureFolder::open(&a.bracket).map_err(cap_err)?;
    let m = &folder.manifest;
    if !m.has_exposures() {
        bail!(
            "{}: calibration needs every frame's `exposure_s`",
            a.bracket.join("capture.json").display()
        );
    }
    let r0 = m.rotation(0);
    for i in 1..m.frames.len() {
        let ang = m.rotation(i).angle_between(r0).to_degrees();
        if ang > 0.5 {
            eprintln!(
                "envlight: warning: frame {i} ({}) is rotated {ang:.2}° from frame 0; a bracket should be one static view",
                m.frames[i].file
            );
        }
    }
    let imgs: Vec<Vec<u8>> = (0..m.frames.len())
        .map(|i| folder.load_frame(i))
        .collect::<std::result::Result<_, _>>()
        .map_err(cap_err)?;
    let bracket: Vec<BracketImage> = imgs
        .iter()
        .zip(&m.frames)
        .map(|(rgb, f)| BracketImage {
            rgb,
            exposure: f.exposure().expect("checked"),
        })
        .collect();
    let px = (m.image_size[0] * m.image_size[1]) as usize;
    let t0 = Instant::now();
    let cal = calibrate(&bracket, px, a.samples, 1e-7, 1000).map_err(cap_err)?;
    println!(
        "Robertson calibration: {} exposures, {} samples, {} iterations ({}), objective R/G/B {:.3e} {:.3e} {:.3e}, last relative change {:.1e}, {:.2} s",
        bracket.len(),
        cal.samples,
        cal.response.iterations,
        if cal.response.converged { "converged" } else { "NOT converged" },
        cal.objective[0],
        cal.objective[1],
        cal.objective[2],
        cal.last_change.iter().copied().fold(0.0, f64::max),
        t0.elapsed().as_secs_f64()
    );
    print_coverage(&cal);
    // Warnings, not errors: the curve is still written, but the user is told what to change.
    let warnings = cal.warnings();
    let manifest_path = a.bracket.join("capture.json");
    for w in &warnings {
        eprintln!("envlight: warning: {}: {w}", manifest_path.display());
    }
    if !warnings.is_empty() {
        eprintln!(
            "envlight: warning: {}: this bracket does not pin the response down; {} is written anyway, with each level's standard error in its `std_error` field",
            manifest_path.display(),
            a.out.display()
        );
    }
    let truth = a.truth.clone().or_else(|| {
        let p = a.bracket.join("../true_response.json");
        p.is_file().then_some(p)
    });
    if let Some(t) = truth {
        let text = std::fs::read_to_string(&t).with_context(|| format!("{}", t.display()))?;
        let tr =
            envlight_capture::Response::parse(&text, &t.display().to_string()).map_err(cap_err)?;
        let (med, max) = cal.response.error_vs(&tr, 32, 224);
        println!(
            "vs {}: median relative error {:.3} %, max {:.3} % over levels 32…224",
            t.display(),
            100.0 * med,
            100.0 * max
        );
    }
    envlight_core::io::write_atomic(&a.out, cal.response.to_json().as_bytes(), a.force)?;
    println!("{}: written", a.out.display());
    Ok(())
}

#[derive(Args)]
pub struct CaptureArgs {
    /// Capture folder (capture.json + frames).
    pub input: PathBuf,
    /// Output HDR map (.exr or .hdr). The orientations used (per frame: corrected and IMU
    /// quaternions, the drift correction's source and confidence) go beside it as
    /// `STEM.orientations.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Coverage/confidence map (default: OUT with `.coverage.exr`). R: Σ weights, G: observations,
    /// B: 1 where the value is only a lower bound (saturated everywhere).
    #[arg(long)]
    pub coverage: Option<PathBuf>,
    /// Map layout.
    #[arg(long, value_enum, default_value = "angular")]
    pub layout: LayoutArg,
    /// Map size: angular N×N, equirect 2N×N, cube N per face.
    #[arg(long, default_value_t = 256)]
    pub size: usize,
    /// Inverse response: `scan` calibrates it from the scan's registered overlaps after drift
    /// correction (needs exposure times; the scan's curve goes beside OUT as
    /// `STEM.response.json`), a path reads a response file (`envlight calibrate`'s). Default: the
    /// manifest's `response` file, or `scan` where that file does not exist.
    #[arg(long)]
    pub response: Option<String>,
    /// Use the IMU orientations as they are (no feature-based drift correction).
    #[arg(long)]
    pub no_drift: bool,
    /// Fill holes (directions no frame saw) from their neighbours.
    #[arg(long)]
    pub fill: bool,
    /// Ignore the exposure times in the manifest and estimate them (for testing that mode).
    #[arg(long)]
    pub ignore_exposures: bool,
    /// A ground-truth map to compare the reconstruction with (e.g. the one a scan was simulated from).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Replace existing outputs (map, coverage, orientations, response).
    #[arg(long)]
    pub force: bool,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn cmd_capture(a: CaptureArgs) -> Result<()> {
    if !(8..=4096).contains(&a.size) {
        bail!("--size must be in 8…4096");
    }
    let cov_path = a.coverage.clone().unwrap_or_else(|| {
        let stem = a
            .out
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        a.out.with_file_name(format!("{stem}.coverage.exr"))
    });
    // The orientations used, per frame, with the drift correction's confidence.
    let orient_path = {
        let stem = a
            .out
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        a.out.with_file_name(format!("{stem}.orientations.json"))
    };
    for p in [&a.out, &cov_path, &orient_path] {
        if p.exists() && !a.force {
            bail!(
                "{}: already exists (pass --force to replace it)",
                p.display()
            );
        }
    }
    let folder = CaptureFolder::open_lenient(&a.input).map_err(cap_err)?;
    let shape = MapShape::with_size(a.layout.into(), a.size);
    let mut opts = CaptureOptions::new(shape);
    opts.drift = !a.no_drift;
    opts.fill_holes = a.fill;
    opts.ignore_exposures = a.ignore_exposures;
    let from_scan = match a.response.as_deref() {
        Some("scan") => true,
        Some(_) => false,
        None => folder.response_missing,
    };
    let given = match a.response.as_deref() {
        Some(p) if p != "scan" => {
            let text = std::fs::read_to_string(p).with_context(|| format!("--response {p}"))?;
            envlight_capture::Response::parse(&text, p).map_err(cap_err)?
        }
        _ => folder.response.clone(),
    };
    if from_scan {
        if folder.response_missing {
            println!(
                "response: {} not found; calibrating from the scan (drift correction matches features with sRGB in the meantime)",
                a.input.join(&folder.manifest.response).display()
            );
        }
        opts.self_calibrate = Some(Default::default());
    }
    let resp_path = {
        let stem = a
            .out
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        a.out.with_file_name(format!("{stem}.response.json"))
    };
    // Which response the merge uses, for the summary line and the orientations JSON.
    let (response_used, response_json) = if from_scan {
        (
            format!(
                "calibrated from the scan's overlaps ({})",
                resp_path.display()
            ),
            serde_json::json!({"source": "scan", "file": resp_path.display().to_string()}),
        )
    } else if let Some(p) = a.response.as_deref() {
        (
            format!("{p} (--response, {})", given.method),
            serde_json::json!({"source": "file", "file": p, "method": given.method}),
        )
    } else {
        let name = &folder.manifest.response;
        if name == "srgb" || name == "linear" {
            (
                format!("built-in \"{name}\" (capture.json)"),
                serde_json::json!({"source": "builtin", "name": name}),
            )
        } else {
            let f = a.input.join(name);
            (
                format!(
                    "{} (capture.json's response, {})",
                    f.display(),
                    given.method
                ),
                serde_json::json!({"source": "manifest", "file": f.display().to_string(), "method": given.method}),
            )
        }
    };
    if from_scan && resp_path.exists() && !a.force {
        bail!(
            "{}: already exists (pass --force to replace it)",
            resp_path.display()
        );
    }
    let out = run_capture(
        &folder.manifest,
        &given,
        &|i| folder.load_frame(i),
        &opts,
        a.quiet,
    )?;
    print_capture_report(&out, folder.manifest.frames.len());
    if out.stats.holes > out.stats.filled {
        println!(
            "holes: {} pixels no frame saw are black in {}; pass --fill to fill them from their neighbours (the coverage map marks them)",
            out.stats.holes - out.stats.filled,
            a.out.display()
        );
    }
    if let Some(sc) = &out.self_calibration {
        print_self_calibration(sc, &given, &a.input.join("capture.json"));
    }
    if let Some(t) = &a.truth {
        let gt = crate::load(t, None)?
            .map
            .resample(shape, None, Frame::Z_UP, Frame::Z_UP);
        let unknown = out.exposure.is_some();
        let me = map_errors(&out.map, &gt, &out.coverage, unknown);
        let (im, ix) = irradiance_errors(&out.map, &gt, 32, me.scale);
        let (light, energy) = brightest_light(&gt, 5.0);
        let (l, e) = light_near(&out.map, light, 5.0);
        println!(
            "vs {}: median relative error {:.2} % (p90 {:.2} %) on covered pixels{}, irradiance median {:.2} % / max {:.2} %, brightest light {:.3}° off with {:.3}× its energy",
            t.display(),
            100.0 * me.median_rel,
            100.0 * me.p90_rel,
            if unknown { format!(" after fitting the scale ({:.4})", me.scale) } else { String::new() },
            100.0 * im,
            100.0 * ix,
            l.angle_between(light).to_degrees(),
            e * me.scale / energy
        );
    }
    write_map(&a.out, &out.map, ExrPrecision::F32, a.force)?;
    write_map(&cov_path, &out.coverage, ExrPrecision::F32, a.force)?;
    let orient = envlight_capture::orientations::to_json(&folder.manifest, &out);
    // The response used goes into the same JSON (a top-level key older readers ignore).
    let orient = match serde_json::from_str::<serde_json::Value>(&orient) {
        Ok(serde_json::Value::Object(mut o)) => {
            o.insert("response".into(), response_json);
            serde_json::to_string_pretty(&o)?
        }
        _ => orient,
    };
    envlight_core::io::write_atomic(&orient_path, orient.as_bytes(), a.force)?;
    if let Some(sc) = &out.self_calibration {
        let json = sc.calibration.response.to_json();
        envlight_core::io::write_atomic(&resp_path, json.as_bytes(), a.force)?;
        println!(
            "{}: the scan's response (reuse it with --response)",
            resp_path.display()
        );
    }
    println!(
        "{}: map written; {}: coverage; {}: orientations; response: {response_used}",
        a.out.display(),
        cov_path.display(),
        orient_path.display()
    );
    Ok(())
}

/// The scan's calibration: what it used, how well it is constrained, warnings with what to do,
/// and how far the given response (a bracket's, or the sRGB stand-in) is from it.
fn print_self_calibration(
    sc: &envlight_capture::pipeline::SelfCalibrated,
    given: &envlight_capture::Response,
    manifest_path: &Path,
) {
    let r = &sc.report;
    println!(
        "response from the scan: {} directions seen flat in ≥ 2 frames, {} observations ({} left out for local contrast, {} saturated), {} iterations ({})",
        r.directions,
        r.observations,
        r.rejected_texture,
        r.rejected_saturated,
        sc.calibration.response.iterations,
        if sc.calibration.response.converged { "converged" } else { "NOT converged" }
    );
    print_coverage(&sc.calibration);
    if let Some(w) = r.exposure_warning() {
        eprintln!(
            "envlight: warning: {}: self-calibration: {w}",
            manifest_path.display()
        );
    }
    let warnings = sc.calibration.warnings();
    for w in &warnings {
        eprintln!(
            "envlight: warning: {}: self-calibration: {}",
            manifest_path.display(),
            scan_advice(w)
        );
    }
    if !warnings.is_empty() {
        eprintln!(
            "envlight: warning: {}: the scan does not pin the response down everywhere (the levels named above are extrapolated); scan longer so that every part of the room is seen at several exposures, or calibrate a bracket of a scene with varied brightness and pass it with --response",
            manifest_path.display()
        );
    }
    let (med, max) = sc.given_vs_scan;
    if given.method != "srgb" && given.method != "linear" {
        println!(
            "given response ({}) vs the scan's: median {:.2} %, max {:.2} % over levels 32…224",
            given.method,
            100.0 * med,
            100.0 * max
        );
        if med > 0.05 {
            eprintln!(
                "envlight: warning: {}: the given response differs from the scan's by {:.1} % median; the scan's is used (a bracket of a low-contrast view is the usual cause)",
                manifest_path.display(),
                100.0 * med
            );
        }
    }
}

/// A calibration warning with what helps a scan: `calibrate`'s own wording advises its
/// --samples and bracket exposures, which a scan has neither of.
pub fn scan_advice(w: &CalibrationWarning) -> String {
    w.advice(envlight_capture::response::DataSource::Scan)
}

fn print_capture_report(out: &CaptureOutput, frames: usize) {
    let s = &out.stats;
    if let Some(d) = &out.drift {
        println!(
            "drift correction: {} key frames, {:.0} features each, {} of {} pairs matched ({:.0} inliers each, {} rejected), residual {:.3}° rms, largest correction {:.2}°, {:.2} s",
            d.keyframes, d.features_mean, d.edges, d.pairs_tried, d.inliers_mean, d.edges_rejected,
            d.residual_rms_deg, d.max_correction_deg, out.timings.drift_s
        );
    }
    if let Some(e) = &out.exposure {
        println!(
            "exposures estimated ({} passes, {} frames without usable overlap left out): {}",
            e.passes, e.skipped, e.note
        );
    }
    println!(
        "merge: {frames} frames in {:.2} s ({:.1} frames/s); coverage {:.2} % of pixels, {:.2} % of the sphere; {} holes{}; {} pixels saturated in every frame (lower bounds)",
        out.timings.merge_s,
        frames as f64 / out.timings.merge_s.max(1e-9),
        100.0 * s.coverage,
        100.0 * s.coverage_solid_angle,
        s.holes,
        if s.filled > 0 { format!(" ({} filled)", s.filled) } else { String::new() },
        s.saturated_only
    );
}

#[derive(Args)]
pub struct EvalArgs {
    /// Ground-truth HDRIs (default: the fixtures sky, esplanade, studio, hall).
    pub inputs: Vec<PathBuf>,
    /// Reconstruction size (angular N×N).
    #[arg(long, default_value_t = 256)]
    pub size: usize,
    /// The response the user workflow merges with: `scan` (calibrated from the scan's overlaps
    /// after drift correction, what `capture` does without a response file) or `bracket`
    /// (Robertson on the simulated static bracket, `calibrate` + `capture`). The simulator's true
    /// curve is only ever the second, reference row.
    #[arg(long, value_enum, default_value = "scan")]
    pub response: EvalResponse,
    /// Also evaluate a second scan with plain auto-exposure (no adaptive sweep).
    #[arg(long)]
    pub plain_ae: bool,
    /// Where the simulated user aims the static bracket.
    #[arg(long, value_enum, default_value = "brightest")]
    pub bracket_view: EvalBracketView,
    #[command(flatten)]
    pub sim: SimArgs,
    /// No progress bars.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalResponse {
    Scan,
    Bracket,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalBracketView {
    Brightest,
    Flattest,
}

/// One evaluated configuration.
pub struct EvalRow {
    pub mode: String,
    pub median_rel: f64,
    pub p90_rel: f64,
    pub irr_median: f64,
    pub irr_max: f64,
    /// max |Δ| / mean irradiance (the error on the map's scale), and the normal of the largest
    /// relative error with the true irradiance there over the mean.
    pub irr_max_of_mean: f64,
    pub irr_worst: glam::DVec3,
    pub irr_worst_over_mean: f64,
    pub light_deg: f64,
    pub light_energy: f64,
    pub orient_median: f64,
    pub orient_gauge_free: f64,
    /// Median and max relative error of the merged-with response vs the true curve (levels
    /// 32…224); `None` for the true-response row.
    pub response_error: Option<(f64, f64)>,
    /// Warnings of that calibration.
    pub warnings: usize,
}

/// A configuration that could not be evaluated: its mode and the error's message.
pub struct EvalFailure {
    pub mode: String,
    /// A user row (not the true-response reference).
    pub user: bool,
    pub error: String,
}

/// The issue-15 targets for a user row (median ≤ 2 %, light ≤ 0.5°, irradiance max ≤ 3 %,
/// response median ≤ 2 %): the names of those it misses.
pub fn missed_targets(r: &EvalRow) -> Vec<&'static str> {
    // NaN misses its target.
    let within = |x: f64, t: f64| x <= t;
    let mut m = Vec::new();
    if !within(r.median_rel, 0.02) {
        m.push("median");
    }
    if !within(r.light_deg, 0.5) {
        m.push("light");
    }
    if !within(r.irr_max, 0.03) {
        m.push("irradiance");
    }
    if !r.response_error.is_some_and(|(med, _)| within(med, 0.02)) {
        m.push("response");
    }
    m
}

/// Evaluate one scan as a user runs it (drift correction, response calibrated from `source`),
/// then with the simulator's true response as the reference row. `label` prefixes the modes.
/// A row whose calibration or capture fails is an `EvalFailure` and the next row still runs;
/// only Ctrl-C is an `Err`.
pub fn evaluate(
    scan: &Scan,
    gt: &EnvMap,
    size: usize,
    source: EvalResponse,
    label: &str,
) -> Result<Vec<std::result::Result<EvalRow, EvalFailure>>> {
    let shape = MapShape::angular(size);
    let gt_out = gt.resample(shape, None, Frame::Z_UP, Frame::Z_UP);
    let truth: Vec<glam::DQuat> = scan
        .truth
        .orientations
        .iter()
        .map(|q| q.to_dquat())
        .collect();
    let true_resp = scan.truth.response.inverse();
    let (gt_light, gt_energy) = brightest_light(&gt_out, 5.0);
    let mut rows = Vec::new();
    for user in [true, false] {
        let mode = match (user, source) {
            (false, _) => format!("{label}true response (reference)"),
            (true, EvalResponse::Scan) => format!("{label}user: response from the scan"),
            (true, EvalResponse::Bracket) => format!("{label}user: response from the bracket"),
        };
        let row = eval_one(scan, user, source, &true_resp, shape);
        if cancelled() {
            bail!("cancelled");
        }
        let (out, response_error, warnings) = match row {
            Ok(r) => r,
            Err(e) => {
                rows.push(Err(EvalFailure {
                    mode,
                    user,
                    error: crate::error_line(&e),
                }));
                continue;
            }
        };
        let me = map_errors(&out.map, &gt_out, &out.coverage, false);
        let irr = irradiance_report(&out.map, &gt_out, 32, me.scale);
        let (l, e) = light_near(&out.map, gt_light, 5.0);
        let oe = orientation_errors(&out.rotations, &truth);
        rows.push(Ok(EvalRow {
            mode,
            median_rel: me.median_rel,
            p90_rel: me.p90_rel,
            irr_median: irr.median,
            irr_max: irr.max,
            irr_max_of_mean: irr.max_of_mean,
            irr_worst: glam::DVec3::from_array(irr.worst_normal),
            irr_worst_over_mean: irr.worst_over_mean,
            light_deg: l.angle_between(gt_light).to_degrees(),
            light_energy: e * me.scale / gt_energy,
            orient_median: oe.median_deg,
            orient_gauge_free: oe.median_gauge_free_deg,
            response_error,
            warnings,
        }));
    }
    Ok(rows)
}

/// A capture, its response's error (median, max) vs the true curve and the warning count.
type EvalCaptured = (CaptureOutput, Option<(f64, f64)>, usize);

/// One capture of `scan`: with the true response, or as the user runs it. Returns the output, the
/// merged-with response's error vs the true curve (user rows) and its warning count.
fn eval_one(
    scan: &Scan,
    user: bool,
    source: EvalResponse,
    true_resp: &envlight_capture::Response,
    shape: MapShape,
) -> Result<EvalCaptured> {
    let mut o = CaptureOptions::new(shape);
    o.drift = true;
    o.fill_holes = true;
    if !user {
        let out = run_capture(
            &scan.manifest,
            true_resp,
            &|i| Ok(scan.frames[i].clone()),
            &o,
            true,
        )?;
        return Ok((out, None, 0));
    }
    match source {
        EvalResponse::Scan => {
            // The bracket is optional: drift correction sees sRGB, as with no file.
            o.self_calibrate = Some(Default::default());
            let out = run_capture(
                &scan.manifest,
                &envlight_capture::Response::srgb(),
                &|i| Ok(scan.frames[i].clone()),
                &o,
                true,
            )?;
            let sc = out
                .self_calibration
                .as_ref()
                .context("self-calibration gave no curve")?;
            let err = sc.calibration.response.error_vs(true_resp, 32, 224);
            let warnings =
                sc.calibration.warnings().len() + sc.report.exposure_warning().is_some() as usize;
            Ok((out, Some(err), warnings))
        }
        EvalResponse::Bracket => {
            let bracket = scan
                .calibrate()
                .map_err(cap_err)
                .context("calibrating the static bracket")?;
            let out = run_capture(
                &scan.manifest,
                &bracket.response,
                &|i| Ok(scan.frames[i].clone()),
                &o,
                true,
            )?;
            let err = bracket.response.error_vs(true_resp, 32, 224);
            Ok((out, Some(err), bracket.warnings().len()))
        }
    }
}

pub fn cmd_eval(a: EvalArgs) -> Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let inputs: Vec<PathBuf> = if a.inputs.is_empty() {
        ["sky", "esplanade", "studio", "hall"]
            .iter()
            .map(|n| root.join(format!("fixtures/hdri/{n}.exr")))
            .collect()
    } else {
        a.inputs.clone()
    };
    // A mistyped path fails now, not after the maps before it have run.
    for p in &inputs {
        std::fs::metadata(p).with_context(|| format!("{}", p.display()))?;
    }
    let mut cfg = a.sim.config()?;
    cfg.bracket_view = match a.bracket_view {
        EvalBracketView::Brightest => envlight_capture::simulate::BracketView::Brightest,
        EvalBracketView::Flattest => envlight_capture::simulate::BracketView::Flattest,
    };
    println!(
        "Simulated scans: {}×{} frames, {:.0}° hfov, {:.0} s at {} frames/s, drift {:.1}°, bracket {:?} EV{}, static bracket aimed at the {:?} view, seed {}; reconstruction {}² angular; irradiance {}² angular.",
        cfg.width, cfg.height, cfg.hfov_deg, cfg.duration_s, cfg.fps, cfg.drift_deg, cfg.sweep_ev,
        if a.plain_ae { " (and a second scan with plain auto-exposure)" } else { "" },
        a.bracket_view, cfg.seed, a.size, 32
    );
    println!("User workflow: drift correction, response from the {}; the true-response row is the reference. Errors on covered pixels (relative luminance), no scale fitted; light = the ground truth's brightest light (5° cone); response error vs the true curve over levels 32…224.", match a.response { EvalResponse::Scan => "scan's overlaps", EvalResponse::Bracket => "static bracket" });
    println!();
    println!("Irradiance max: relative |Δ|/E per normal; beside it max |Δ|/mean E, and the worst normal with E there / mean E (a large relative error where E is small weighs little).");
    println!("| map | mode | median rel. | p90 rel. | irradiance median | irradiance max | irradiance max / mean (worst n, E/mean) | light Δ° | light energy | response error median / max (warnings) | orientation median° (gauge-free) |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    // Rows that could not run ("map, mode (why)"); user rows that miss a target, failed ones
    // included ("map, mode (what)").
    let mut failed: Vec<String> = Vec::new();
    let mut missed: Vec<String> = Vec::new();
    let (mut user_rows, mut user_met) = (0usize, 0usize);
    let fail_row = |name: &str, mode: &str, error: &str| {
        // The message in one cell: a `|` would split it.
        let error = error.replace('|', "/");
        println!("| {name} | {mode} | **failed**: {error} | — | — | — | — | — | — | — | — |");
    };
    for p in &inputs {
        let name = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let gt = match crate::load(p, None) {
            Ok(l) => l.map,
            Err(e) => {
                let e = crate::error_line(&e);
                fail_row(&name, "(reading the map)", &e);
                failed.push(format!("{name} (reading the map: {e})"));
                missed.push(format!("{name} (could not be read)"));
                user_rows += 1 + a.plain_ae as usize;
                continue;
            }
        };
        let mut scans = vec![("", cfg.clone())];
        if a.plain_ae {
            let mut c = cfg.clone();
            c.sweep_ev.clear();
            scans.push(("plain AE, ", c));
        }
        for (label, c) in scans {
            let scan = simulate_with_bar(&gt, &c, a.quiet, "simulating")?;
            for r in evaluate(&scan, &gt, a.size, a.response, label)? {
                let r = match r {
                    Ok(r) => r,
                    Err(f) => {
                        fail_row(&name, &f.mode, &f.error);
                        if f.user {
                            user_rows += 1;
                            missed.push(format!("{name} / {} (could not run)", f.mode));
                        }
                        failed.push(format!("{name} / {} ({})", f.mode, f.error));
                        continue;
                    }
                };
                println!(
                    "| {name} | {} | {:.2} % | {:.2} % | {:.2} % | {:.2} % | {:.2} % (({:.2}, {:.2}, {:.2}), {:.2}) | {:.3} | {:.3} | {} | {:.3} ({:.3}) |",
                    r.mode,
                    100.0 * r.median_rel,
                    100.0 * r.p90_rel,
                    100.0 * r.irr_median,
                    100.0 * r.irr_max,
                    100.0 * r.irr_max_of_mean,
                    r.irr_worst.x,
                    r.irr_worst.y,
                    r.irr_worst.z,
                    r.irr_worst_over_mean,
                    r.light_deg,
                    r.light_energy,
                    match r.response_error {
                        Some((m, x)) => format!("{:.2} % / {:.1} % ({})", 100.0 * m, 100.0 * x, r.warnings),
                        None => "—".into(),
                    },
                    r.orient_median,
                    r.orient_gauge_free,
                );
                if r.response_error.is_some() {
                    user_rows += 1;
                    let m = missed_targets(&r);
                    if m.is_empty() {
                        user_met += 1;
                    } else {
                        missed.push(format!("{name} / {} ({})", r.mode, m.join(", ")));
                    }
                }
            }
        }
        if cancelled() {
            bail!("cancelled");
        }
    }
    println!();
    println!(
        "Targets (user rows): median rel. ≤ 2 %, light Δ ≤ 0.5°, irradiance max ≤ 3 %, response error median ≤ 2 %. Met by {user_met} of {user_rows} user rows{}",
        if missed.is_empty() { ".".into() } else { format!("; missed by {}.", missed.join("; ")) },
    );
    if !failed.is_empty() {
        bail!(
            "{} row(s) could not be evaluated (the other rows are above): {}",
            failed.len(),
            failed.join("; ")
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct BenchCaptureArgs {
    /// Frames to merge per measurement.
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    /// Map size (angular N×N).
    #[arg(long, default_value_t = 1024)]
    pub size: usize,
    /// Also time the GPU merge: auto = on a hardware GPU if there is one, gpu = on any adapter
    /// (software rasterisers included), cpu = skip it.
    #[arg(long, value_enum, default_value = "auto")]
    pub backend: crate::gpu::BackendArg,
    /// Pick the GPU adapter whose name contains this.
    #[arg(long)]
    pub gpu: Option<String>,
}

pub fn cmd_bench(a: BenchCaptureArgs) -> Result<()> {
    let gt = envlight_core::io::read_map_bytes(
        crate::demo::DEFAULT_HDRI,
        Path::new("embedded:venice.exr"),
        &Default::default(),
    )?
    .map;
    let cfg = SimConfig {
        width: 1280,
        height: 720,
        duration_s: a.frames as f64 / 30.0,
        fps: 30.0,
        ..SimConfig::default()
    };
    println!(
        "simulating {} frames of 1280×720 at 30 frames/s (not timed)…",
        a.frames
    );
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let n = scan.frames.len();
    let shape = MapShape::angular(a.size);
    let resp = scan.truth.response.inverse();
    let threads = envlight_capture::pipeline::default_workers();
    println!(
        "\nCapture throughput: {n} frames 1280×720 → {0}×{0} angular map, {threads} merge workers on {1} threads",
        a.size,
        envlight_convolve::threads()
    );
    println!("| stage | time | frames/s | camera pixels/s |");
    println!("|---|---|---|---|");
    let row = |what: &str, secs: f64| {
        println!(
            "| {what} | {:.3} s | {:.1} | {:.3e} |",
            secs,
            n as f64 / secs,
            n as f64 * 1280.0 * 720.0 / secs
        );
    };
    // JPEG decode, what a folder on disk costs on top.
    let jpeg: Vec<Vec<u8>> = scan
        .frames
        .iter()
        .take(10)
        .map(|f| envlight_capture::folder::encode_frame(f, 1280, 720, FrameFormat::Jpeg(95)))
        .collect::<std::result::Result<_, _>>()
        .map_err(cap_err)?;
    let t = Instant::now();
    for j in &jpeg {
        let _ = image::load_from_memory(j)?.into_rgb8();
    }
    let dec = t.elapsed().as_secs_f64() / jpeg.len() as f64 * n as f64;
    // Streaming accumulation alone: what a phone does per frame while the user turns.
    let proj = envlight_capture::merge::Projector::new(scan.camera(), &resp);
    let mut acc = envlight_capture::Accumulator::new(shape, threads);
    let t = Instant::now();
    for start in (0..n).step_by(threads) {
        let refs: Vec<envlight_capture::merge::FrameRef> = (start..(start + threads).min(n))
            .map(|i| envlight_capture::merge::FrameRef {
                rgb: &scan.frames[i],
                rotation: scan.manifest.rotation(i),
                exposure: scan.manifest.frames[i].exposure().expect("simulated"),
            })
            .collect();
        acc.add_batch(&proj, &refs);
    }
    row(
        "accumulate (per-frame projection + Robertson sums)",
        t.elapsed().as_secs_f64(),
    );
    let t = Instant::now();
    let (cpu_map, _, cpu_stats) = acc.finish(false);
    println!(
        "| finish (once per capture: divide, coverage) | {:.3} s | | |",
        t.elapsed().as_secs_f64()
    );
    let gargs = crate::gpu::GpuArgs {
        backend: a.backend,
        gpu: a.gpu.clone(),
        gpu_variant: crate::gpu::VariantArg::Auto,
        gpu_tile: 128,
    };
    if let crate::gpu::Device::Gpu(ctx) =
        crate::gpu::open(&gargs, envlight_convolve::Method::Exact, true)?
    {
        let mut m = envlight_gpu::capture::GpuMerge::new(&*ctx, shape, &proj)?;
        let t = Instant::now();
        for i in 0..n {
            m.add(&envlight_capture::merge::FrameRef {
                rgb: &scan.frames[i],
                rotation: scan.manifest.rotation(i),
                exposure: scan.manifest.frames[i].exposure().expect("simulated"),
            })?;
        }
        let gacc = m.read()?;
        row(
            &format!(
                "accumulate on the GPU, {} (upload, merge, one read-back)",
                ctx.report.headline()
            ),
            t.elapsed().as_secs_f64(),
        );
        let (gpu_map, _, gpu_stats) = gacc.finish(false);
        let mut close = 0usize;
        for (g, c) in gpu_map.data().iter().zip(cpu_map.data()) {
            if (0..3).all(|ch| (g[ch] - c[ch]).abs() <= 1e-3 * c[ch].abs()) {
                close += 1;
            }
        }
        println!(
            "GPU vs CPU merge: covered {} vs {} pixels; {:.3}% of all map pixels within 1e-3 relative",
            gpu_stats.covered_pixels,
            cpu_stats.covered_pixels,
            100.0 * close as f64 / gpu_map.data().len() as f64
        );
    }
    for (what, drift) in [
        ("whole pipeline, IMU orientations", false),
        ("whole pipeline with drift correction", true),
    ] {
        let mut o = CaptureOptions::new(shape);
        o.drift = drift;
        let t = Instant::now();
        let out = run_capture(
            &scan.manifest,
            &resp,
            &|i| Ok(scan.frames[i].clone()),
            &o,
            true,
        )?;
        let total = t.elapsed().as_secs_f64();
        if drift {
            row(
                "  of which drift correction (key frames: features, matching, pose graph)",
                out.timings.drift_s,
            );
        }
        row(what, total);
    }
    row("JPEG decode (q95, one thread, extrapolated)", dec);
    Ok(())
}

/// Used by the demo: scan → capture of an in-memory map.
pub fn scan_and_capture(
    gt: &EnvMap,
    shape: MapShape,
    quiet: bool,
) -> Result<(Scan, CaptureOutput)> {
    let cfg = SimConfig::default();
    let scan = simulate_with_bar(gt, &cfg, quiet, "simulating a 52 s scan")?;
    // The user workflow without a bracket: the response from the scan's own overlaps.
    let mut o = CaptureOptions::new(shape);
    o.fill_holes = true;
    o.self_calibrate = Some(Default::default());
    let out = run_capture(
        &scan.manifest,
        &envlight_capture::Response::srgb(),
        &|i| Ok(scan.frames[i].clone()),
        &o,
        quiet,
    )?;
    print_capture_report(&out, scan.frames.len());
    Ok((scan, out))
}

#[cfg(test)]
mod advice_tests {
    use super::*;

    /// Every kind of calibration warning, both ends, observed and never observed.
    fn all() -> Vec<CalibrationWarning> {
        let mut v = vec![CalibrationWarning::NarrowExposures { stops: 1.5 }];
        for (below, above) in [(0, 0), (3, 40), (500, 2)] {
            v.push(CalibrationWarning::Range {
                channel: 1,
                seen: Some((20, 230)),
                below,
                above,
            });
        }
        v.push(CalibrationWarning::Range {
            channel: 0,
            seen: None,
            below: 0,
            above: 0,
        });
        v.push(CalibrationWarning::Sparse {
            channel: 2,
            weak: 30,
            of: 240,
            ranges: vec![(40, 50), (60, 60)],
        });
        v
    }

    /// calibrate's wording advises flags and exposures a scan does not have; the scan's names
    /// only what a scan can do, and keeps the facts (levels, counts) of calibrate's.
    #[test]
    fn scan_advice_names_only_what_a_scan_can_do() {
        for w in all() {
            let cal = w.to_string();
            let scan = scan_advice(&w);
            for bad in [
                "--samples",
                "shorter exposure",
                "longer exposure",
                "exposures in between",
            ] {
                assert!(!scan.contains(bad), "{scan}");
            }
            for fact in [
                "levels 20–230",
                "8–19",
                "231–247",
                "never observed",
                "40–50",
            ] {
                assert_eq!(
                    cal.contains(fact),
                    scan.contains(fact),
                    "{fact}: {cal} / {scan}"
                );
            }
            if let CalibrationWarning::Range { below: 500, .. } = w {
                assert!(
                    cal.contains("--samples") && scan.contains("scan more slowly"),
                    "{scan}"
                );
            }
        }
    }
}
