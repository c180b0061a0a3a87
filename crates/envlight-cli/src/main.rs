//! `envlight`: the command-line tool. A thin shell over envlight-core and envlight-convolve: argument
//! parsing, progress bars, Ctrl-C, atomic output. Run without arguments it runs the demo on the
//! embedded default HDRI.

mod bench;
mod capture;
mod demo;
mod engine;
mod gpu;
mod lights;
mod outdir;
mod render;
mod scene_export;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use envlight_convolve::{convolve, kernel::Isa, ConvolveError, ConvolveOptions, Convolved, Method};
use envlight_core::io::{read_map, write_map, ExrPrecision, Loaded, ReadOptions};
use envlight_core::{EnvMap, Frame, Layout, MapShape};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// Set by Ctrl-C; long work polls it and stops without leaving output behind.
pub static CANCEL: AtomicBool = AtomicBool::new(false);

/// Set while a command runs another one as a step (export-scene → convolve/export): the step's
/// summary line names its scratch folder, so only the outer command prints one.
pub static NESTED: AtomicBool = AtomicBool::new(false);

/// Whether the running command is a step of another one ([`NESTED`]).
pub fn nested() -> bool {
    NESTED.load(Ordering::Relaxed)
}

/// Prints `envlight: warning: MSG` once per command run: steps that load or convolve the same
/// map again (export-scene, render) must not repeat it.
pub fn warn_once(msg: &str) {
    static SEEN: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let mut seen = SEEN.lock().unwrap_or_else(|e| e.into_inner());
    if !seen.iter().any(|m| m == msg) {
        seen.push(msg.to_string());
        eprintln!("envlight: warning: {msg}");
    }
}

/// One counted line for the invalid values a read replaced (only the kinds present), once per file.
pub fn note_invalid(path: &Path, st: &envlight_core::SanitizeStats) {
    if st.total() == 0 {
        return;
    }
    let parts: Vec<String> = [(st.nan, "NaN"), (st.inf, "±Inf"), (st.negative, "negative")]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
    warn_once(&format!(
        "{}: {} channel values set to 0",
        path.display(),
        parts.join(", ")
    ));
}

/// The error and its causes as one line, each cause once: a cause already quoted by the message
/// above it ("x.exr: No such file (os error 2)" over "No such file (os error 2)") is left out.
fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if line.contains(&c) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&c);
    }
    line
}

#[derive(Parser)]
#[command(
    name = "envlight",
    version,
    about = "Light virtual objects with the real light of a place: exact radiance convolution of HDR environment maps (Kán et al., §3.2)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Convolve an environment map into an irradiance map and Phong reflection maps.
    Convolve(ConvolveArgs),
    /// Resample a map into another layout and/or size, keeping its energy.
    Convert(ConvertArgs),
    /// Print a map's layout, size, range, mean and invalid-pixel counts.
    Info(InfoArgs),
    /// Benchmark the convolution (the paper's Table 1).
    Bench(bench::BenchArgs),
    /// The default job: scan the bundled HDRI with a simulated phone, reconstruct it, convolve it,
    /// and write maps plus a side-by-side comparison.
    Demo(demo::DemoArgs),
    /// Simulate a phone's rotational scan of an HDR map (frames + capture.json + bracket + truth).
    SimulateScan(capture::SimulateArgs),
    /// Calibrate the camera's inverse response (Robertson 2003) from a static bracket.
    Calibrate(capture::CalibrateArgs),
    /// Merge a capture folder into an HDR environment map (with drift correction).
    Capture(capture::CaptureArgs),
    /// Simulate scans of real HDRIs and print the reconstruction errors (paper §3.1 evaluation).
    ///
    /// A row whose calibration or capture fails (e.g. a scan self-calibration refuses) is printed
    /// as "failed" with the error's message, and the other maps and scans still run; the summary
    /// under the table counts it as missing its targets, and the command then exits with status 1
    /// naming every failed row, so scripts notice.
    EvalCapture(capture::EvalArgs),
    /// Capture throughput: 1280×720 frames merged into a 1024² map per second.
    BenchCapture(capture::BenchCaptureArgs),
    /// Bake ambient occlusion (lightmaps / per vertex) for a scene's objects and proxies.
    BakeAo(render::BakeArgs),
    /// Render a scene: Lo = kd·AO·Ed(n) + ks·Es(ωr) from the maps (or the MIP baseline, or path tracing).
    Render(render::RenderArgs),
    /// The paper's Fig. 4 as numbers: teapot, ours vs MIP-mapping vs a path-traced reference.
    Compare(render::CompareArgs),
    /// The paper's Table 2: render time per Full HD frame, AO bake and path tracer times.
    BenchRender(render::BenchRenderArgs),
    /// Convert a map folder to engine files (KTX2 cube maps with mip chains) or a KTX2 back to EXR.
    Export(engine::ExportArgs),
    /// A scene's virtual objects as glTF (.glb: PBR materials, baked AO) plus KTX2/SH environment.
    ExportScene(scene_export::ExportSceneArgs),
    /// Find the map's dominant lights (sun, lamps): lights.json + the remainder map beside it.
    Lights(lights::LightsArgs),
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum LayoutArg {
    Angular,
    Equirect,
    Cube,
}

impl From<LayoutArg> for Layout {
    fn from(l: LayoutArg) -> Layout {
        match l {
            LayoutArg::Angular => Layout::Angular,
            LayoutArg::Equirect => Layout::Equirect,
            LayoutArg::Cube => Layout::Cube,
        }
    }
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
enum MethodArg {
    /// f32 SIMD, multi-threaded (production).
    Exact,
    /// f64 with powf per pair (slow; verification).
    Reference,
    /// The exact sums to --tolerance, proven per lobe and spot-checked against exact (CPU; with
    /// --backend gpu the GPU's exact kernel takes the tree, cap and direct lobes).
    Fast,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
enum IsaArg {
    Auto,
    Avx512,
    Avx2,
    Portable,
}

#[derive(Args)]
struct ConvolveArgs {
    /// Input map (.exr, .hdr, .png, .jpg).
    input: PathBuf,
    /// Phong shininess values, comma separated (any real ≥ 0).
    #[arg(long, default_value = "1,5,20,60,160")]
    shininess: String,
    /// Output size: N×N angular maps and cube faces, 2N×N equirect.
    #[arg(long, default_value_t = 256)]
    size: usize,
    /// Output layout.
    #[arg(long, value_enum, default_value = "angular")]
    layout: LayoutArg,
    /// Layout of the input, if its EXR attribute and shape do not tell (or to override them).
    #[arg(long, value_enum)]
    in_layout: Option<LayoutArg>,
    /// Output folder (irradiance.exr, specular_s<S>.exr, maps.json).
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing output folder (one written by envlight).
    #[arg(long)]
    force: bool,
    /// Nodes per input pixel side: integrates narrow lobes over each pixel's footprint. "auto": the
    /// fewest (1 where the map does not alias) that pass the quadrature check behind the aliasing
    /// warning, for every lobe at this output. The default 1 is the paper's sum, and what the web
    /// app and the Python package compute: the same file gives the same maps everywhere.
    #[arg(long, default_value = "1")]
    supersample: String,
    /// Implementation: fast (the exact sums to --tolerance, proven per lobe and spot-checked), exact
    /// (the paper's sum, the oracle) or reference (f64). [default: fast; exact with --backend gpu]
    #[arg(long, value_enum)]
    method: Option<MethodArg>,
    /// --method fast: largest |fast − exact| / (|exact| + 0.01·mean|exact|) per output value.
    #[arg(long, default_value_t = 1e-4)]
    tolerance: f64,
    /// --method fast: output pixels re-computed by the exact method as a check (0 = none).
    #[arg(long, default_value_t = 256)]
    spot_check: usize,
    /// --method fast: seed of the spot check's pixel choice.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Force an instruction set of the exact kernel.
    #[arg(long, value_enum, default_value = "auto")]
    isa: IsaArg,
    /// Write half-float EXRs (smaller; refused if a value exceeds 65504).
    #[arg(long)]
    half: bool,
    #[command(flatten)]
    device: gpu::GpuArgs,
    /// GGX roughness levels ("0,0.2,0.4,0.6,0.8,1", or gltf:N / filament:N for the engines' level
    /// mappings): an exact split-sum GGX prefilter instead of Phong lobes (CPU).
    #[arg(long)]
    ggx: Option<String>,
    /// Output container: exr (one map per lobe) or ktx2 (y-up cube maps, lobes as mip levels).
    #[arg(long, value_enum, default_value = "exr")]
    format: engine::FormatArg,
    /// KTX2 texel format with --format ktx2: f32 (R32G32B32A32_SFLOAT, default), f16 (= --half) or
    /// b10g11r11 (B10G11R11_UFLOAT_PACK32: values clamped to [0, 65024], counted).
    #[arg(long, value_enum)]
    ktx2_format: Option<engine::Ktx2FormatArg>,
    /// Face size of the irradiance cube written with --format ktx2.
    #[arg(long, default_value_t = 32)]
    irradiance_size: usize,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(Args)]
struct FrameArgs {
    /// The input file is y-up (three.js, GL, Unity, glTF) rather than envlight's +z up.
    #[arg(long)]
    in_y_up: bool,
    /// The input's azimuth origin is rotated by this many degrees about the up axis.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    in_yaw: f64,
    /// Write the output y-up (what GL engines expect of cube maps).
    #[arg(long)]
    out_y_up: bool,
    /// Rotate the output's azimuth origin by this many degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    out_yaw: f64,
}

#[derive(Args)]
struct ConvertArgs {
    /// Input map.
    input: PathBuf,
    /// Output file (.exr or .hdr).
    #[arg(long)]
    out: PathBuf,
    /// Output layout.
    #[arg(long, value_enum)]
    layout: LayoutArg,
    /// Output size (N×N angular/cube face, 2N×N equirect).
    #[arg(long)]
    size: usize,
    /// Input layout override.
    #[arg(long, value_enum)]
    in_layout: Option<LayoutArg>,
    #[command(flatten)]
    frame: FrameArgs,
    /// Sub-samples per output pixel side (default: enough to see every input pixel twice).
    #[arg(long)]
    supersample: Option<usize>,
    /// Write half floats.
    #[arg(long)]
    half: bool,
    /// Overwrite an existing output file.
    #[arg(long)]
    force: bool,
}

#[derive(Args)]
struct InfoArgs {
    /// The map.
    input: PathBuf,
    /// Input layout override.
    #[arg(long, value_enum)]
    in_layout: Option<LayoutArg>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn main() {
    // `envlight info X | head`: a closed pipe ends the process quietly, as for any Unix tool,
    // instead of println!'s panic (Rust ignores SIGPIPE by default).
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let _ = ctrlc::set_handler(|| {
        if CANCEL.swap(true, Ordering::SeqCst) {
            // Second Ctrl-C: the user insists.
            std::process::exit(130);
        }
        eprintln!("\ninterrupted: stopping, no partial output will be left");
    });
    let res = match cli.cmd {
        Some(Cmd::Convolve(a)) => cmd_convolve(a),
        Some(Cmd::Convert(a)) => cmd_convert(a),
        Some(Cmd::Info(a)) => cmd_info(a),
        Some(Cmd::Bench(a)) => bench::run(a),
        Some(Cmd::Demo(a)) => demo::run(a),
        Some(Cmd::SimulateScan(a)) => capture::simulate_scan(a),
        Some(Cmd::Calibrate(a)) => capture::cmd_calibrate(a),
        Some(Cmd::Capture(a)) => capture::cmd_capture(a),
        Some(Cmd::EvalCapture(a)) => capture::cmd_eval(a),
        Some(Cmd::BenchCapture(a)) => capture::cmd_bench(a),
        Some(Cmd::BakeAo(a)) => render::cmd_bake(a),
        Some(Cmd::Render(a)) => render::cmd_render(a),
        Some(Cmd::Compare(a)) => render::cmd_compare(a),
        Some(Cmd::BenchRender(a)) => render::cmd_bench_render(a),
        Some(Cmd::Export(a)) => engine::cmd_export(a),
        Some(Cmd::Lights(a)) => lights::cmd_lights(a),
        Some(Cmd::ExportScene(a)) => scene_export::cmd_export_scene(a),
        None => demo::run(demo::DemoArgs::default()),
    };
    if let Err(e) = res {
        if CANCEL.load(Ordering::SeqCst) {
            eprintln!("envlight: cancelled");
            std::process::exit(130);
        }
        eprintln!("envlight: error: {}", error_line(&e));
        std::process::exit(1);
    }
}

/// Reads a map and reports what was repaired.
pub fn load(path: &Path, in_layout: Option<LayoutArg>) -> Result<Loaded> {
    let opts = ReadOptions {
        layout: in_layout.map(Layout::from),
        ..Default::default()
    };
    let loaded = read_map(path, &opts)?;
    for w in &loaded.warnings {
        warn_once(w);
    }
    note_invalid(path, &loaded.invalid);
    Ok(loaded)
}

/// The one progress-bar style of the CLI: "what [=====>    ] done/total unit, elapsed (eta)".
/// Hidden when `quiet`; the length is set by the work's progress callback.
pub fn progress_bar(quiet: bool, what: &str, unit: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(0);
    pb.set_style(
        ProgressStyle::with_template(&format!(
            "{{msg}} [{{bar:40}}] {{pos}}/{{len}} {unit}, {{elapsed}} (eta {{eta}})"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// Runs the convolution with a progress bar and Ctrl-C support.
pub fn run_convolution(input: &EnvMap, opts: &ConvolveOptions, quiet: bool) -> Result<Convolved> {
    let pb = progress_bar(quiet, "convolving", "tiles");
    let res = convolve(
        input,
        opts,
        &|done, total| {
            pb.set_length(total as u64);
            pb.set_position(done as u64);
        },
        &CANCEL,
    );
    pb.finish_and_clear();
    match res {
        Ok(c) => Ok(c),
        Err(ConvolveError::Cancelled) => bail!("cancelled"),
        Err(e) => Err(e.into()),
    }
}

/// Most input nodes `--supersample auto` considers (k² per valid pixel): beyond, it stops and the
/// quadrature warning says what is left.
const AUTO_MAX_NODES: usize = 1 << 25;

/// `--supersample`: a number, or `auto`: the smallest k (1 first, so maps that do not alias are
/// unchanged) whose white-furnace check — the one behind convolve's aliasing warning — passes for
/// every lobe at this output.
pub fn parse_supersample(s: &str, input: &EnvMap, opts: &ConvolveOptions) -> Result<usize> {
    if s == "auto" {
        let shape = input.shape();
        let valid = (0..shape.height)
            .map(|j| (0..shape.width).filter(|&i| shape.is_valid(i, j)).count())
            .sum::<usize>();
        let mut k = 1;
        while k < 16 && valid * (k + 1) * (k + 1) <= AUTO_MAX_NODES {
            let nodes = envlight_convolve::input_nodes(input, k, 16);
            let mut o = opts.clone();
            o.supersample = k;
            let q = envlight_convolve::quadrature_of(&nodes, shape, &o, &CANCEL)?;
            if q.iter().all(|l| l.warning.is_none()) {
                break;
            }
            k += 1;
        }
        return Ok(k);
    }
    let k: usize = s
        .parse()
        .with_context(|| format!("--supersample '{s}' is neither a number nor 'auto'"))?;
    if !(1..=64).contains(&k) {
        bail!("--supersample must be between 1 and 64");
    }
    Ok(k)
}

fn cmd_convolve(a: ConvolveArgs) -> Result<()> {
    if a.ggx.is_some() || a.format == engine::FormatArg::Ktx2 {
        return engine::cmd_convolve(a);
    }
    let shininess =
        envlight_core::lobe::parse_shininess_list(&a.shininess).map_err(anyhow::Error::msg)?;
    if !(1..=8192).contains(&a.size) {
        bail!("--size must be between 1 and 8192");
    }
    let shape = MapShape::with_size(a.layout.into(), a.size);
    let dir = outdir::OutDir::create(&a.out, a.force, &outdir::MAPS)?;
    let loaded = load(&a.input, a.in_layout)?;
    let mut opts = ConvolveOptions::new(shape, shininess);
    let supersample = parse_supersample(&a.supersample, &loaded.map, &opts)?;
    opts.supersample = supersample;
    let method = a
        .method
        .unwrap_or(if a.device.backend == gpu::BackendArg::Gpu {
            MethodArg::Exact
        } else {
            MethodArg::Fast
        });
    opts.method = match method {
        MethodArg::Exact => Method::Exact,
        MethodArg::Reference => Method::Reference,
        MethodArg::Fast => Method::Fast,
    };
    if opts.method == Method::Fast {
        let min = envlight_convolve::fast::MIN_TOLERANCE;
        if !(min..=0.5).contains(&a.tolerance) {
            bail!("--tolerance {} is outside [{min}, 0.5] (below {min} the exact method it is checked against rounds at the same size)", a.tolerance);
        }
        opts.tolerance = a.tolerance;
        opts.spot_check = a.spot_check;
        opts.seed = a.seed;
    }
    opts.isa = match a.isa {
        IsaArg::Auto => None,
        IsaArg::Avx512 => Some(Isa::Avx512),
        IsaArg::Avx2 => Some(Isa::Avx2),
        IsaArg::Portable => Some(Isa::Portable),
    };
    let device = gpu::open(&a.device, opts.method, a.quiet)?;
    let (out, gpu_report) = gpu::convolve(&device, &a.device, &loaded.map, &opts, a.quiet)?;
    for q in &out.report.quadrature {
        if let Some(w) = &q.warning {
            warn_once(w);
        }
    }
    let precision = if a.half {
        ExrPrecision::F16
    } else {
        ExrPrecision::F32
    };
    let json = write_maps(&dir, &out, precision)?;
    let manifest = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "input": input_json(&a.input, &loaded),
        "output": { "layout": shape.layout, "size": a.size, "width": shape.width, "height": shape.height,
                    "frame": "z-up", "precision": if a.half { "f16" } else { "f32" } },
        "lobes": json,
        "supersample": supersample,
        "method": out.report.method,
        "tolerance": out.report.fast.as_ref().map(|f| f.tolerance),
        "backend": if gpu_report.is_some() { "gpu" } else { "cpu" },
        "gpu": gpu_report,
        "report": out.report,
    });
    dir.write(
        "maps.json",
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    let path = dir.commit()?;
    let r = &out.report;
    println!(
        "{}: {} maps {}×{} {} in {:.3} s ({:.3e} lobe-pairs/s, {} × {} px × {} lobes, {}, {} threads)",
        path.display(),
        r.lobes,
        shape.width,
        shape.height,
        shape.layout,
        r.wall_seconds,
        r.lobe_pairs_per_second,
        r.input_pixels,
        r.output_pixels,
        r.lobes,
        r.isa,
        r.threads
    );
    Ok(())
}

/// The input part of maps.json.
pub fn input_json(path: &Path, l: &Loaded) -> serde_json::Value {
    let s = l.map.shape();
    serde_json::json!({
        "path": path.display().to_string(), "format": l.format, "layout": s.layout,
        "layout_source": l.layout_source, "width": s.width, "height": s.height,
        "file_dims": l.file_dims, "compression": l.compression, "invalid_values": l.invalid,
    })
}

/// Writes irradiance.exr and specular_s<S>.exr into `dir`; returns the lobes' JSON entries.
pub fn write_maps(
    dir: &outdir::OutDir,
    out: &Convolved,
    precision: ExrPrecision,
) -> Result<Vec<serde_json::Value>> {
    let mut entries = Vec::new();
    let maps =
        std::iter::once(&out.maps.irradiance).chain(out.maps.specular.iter().map(|m| &m.map));
    for (map, q) in maps.zip(&out.report.quadrature) {
        let name = format!("{}.exr", q.lobe.file_stem());
        if entries
            .iter()
            .any(|e: &serde_json::Value| e["file"] == name.as_str())
        {
            continue; // the same shininess listed twice
        }
        write_map(&dir.path().join(&name), map, precision, false)?;
        entries.push(serde_json::json!({
            "lobe": q.lobe, "file": name, "normalization": q.lobe.norm(),
            "quadrature_error": q.max_error, "half_width_deg": q.half_width_deg, "warning": q.warning,
        }));
    }
    Ok(entries)
}

fn cmd_convert(a: ConvertArgs) -> Result<()> {
    if !(1..=16384).contains(&a.size) {
        bail!("--size must be between 1 and 16384");
    }
    if a.out.exists() && !a.force {
        bail!(
            "{}: already exists (pass --force to overwrite)",
            a.out.display()
        );
    }
    let loaded = load(&a.input, a.in_layout)?;
    let shape = MapShape::with_size(a.layout.into(), a.size);
    let from = Frame {
        y_up: a.frame.in_y_up,
        yaw_deg: a.frame.in_yaw,
    };
    let to = Frame {
        y_up: a.frame.out_y_up,
        yaw_deg: a.frame.out_yaw,
    };
    let out = loaded.map.resample(shape, a.supersample, from, to);
    let precision = if a.half {
        ExrPrecision::F16
    } else {
        ExrPrecision::F32
    };
    write_map(&a.out, &out, precision, a.force)?;
    let (e0, e1) = (loaded.map.energy(), out.energy());
    let rel = |a: f64, b: f64| if a.abs() > 0.0 { (b - a) / a } else { 0.0 };
    println!(
        "{}: {} {}×{} (energy change R {:+.2e}, G {:+.2e}, B {:+.2e})",
        a.out.display(),
        shape.layout,
        shape.width,
        shape.height,
        rel(e0[0], e1[0]),
        rel(e0[1], e1[1]),
        rel(e0[2], e1[2])
    );
    Ok(())
}

fn cmd_info(a: InfoArgs) -> Result<()> {
    if engine::is_ktx2(&a.input) {
        if a.in_layout.is_some() {
            bail!("--in-layout is for maps; a KTX2 file is always a cube map");
        }
        return engine::info_ktx2(&a.input, a.json);
    }
    let loaded = load(&a.input, a.in_layout)?;
    let st = loaded.map.stats();
    let s = loaded.map.shape();
    if a.json {
        let v = serde_json::json!({ "input": input_json(&a.input, &loaded), "stats": st });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("file:        {}", a.input.display());
    println!(
        "format:      {:?}{}",
        loaded.format,
        loaded
            .compression
            .as_deref()
            .map(|c| format!(" ({c} compression)"))
            .unwrap_or_default()
    );
    println!(
        "layout:      {} ({:?}), size {} ({}×{} stored)",
        s.layout,
        loaded.layout_source,
        s.size(),
        s.width,
        s.height
    );
    println!(
        "valid px:    {} of {} (solid angles sum to {:.9} sr, 4π = {:.9})",
        st.valid_pixels,
        s.pixel_count(),
        st.solid_angle_sum,
        4.0 * std::f64::consts::PI
    );
    println!(
        "min:         {:.6e} {:.6e} {:.6e}",
        st.min[0], st.min[1], st.min[2]
    );
    println!(
        "max:         {:.6e} {:.6e} {:.6e}",
        st.max[0], st.max[1], st.max[2]
    );
    println!(
        "mean:        {:.6e} {:.6e} {:.6e} (solid-angle weighted)",
        st.mean[0], st.mean[1], st.mean[2]
    );
    let d = st.brightest_dir;
    println!(
        "brightest:   luminance {:.6e} towards ({:.4}, {:.4}, {:.4})",
        st.max_luminance, d[0], d[1], d[2]
    );
    println!(
        "invalid:     {} NaN, {} Inf, {} negative channel values (set to 0)",
        loaded.invalid.nan, loaded.invalid.inf, loaded.invalid.negative
    );
    Ok(())
}
