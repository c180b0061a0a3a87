//! `envlight bench`: the paper's Table 1 — reflection maps for output sizes 32…512 (1024 with
//! `--full`), 8 Phong lobes + irradiance in one pass, from an angular input made from a bundled HDRI
//! (256² on the CPU, 1024² on a GPU) — with the Tegra K1 times the paper reports beside each row.
//! On the CPU a naive scalar baseline (f32 `powf` per pair, one thread) is measured in the same run
//! for the ratio; on a GPU the CPU kernel on the 32² row is.

use anyhow::Result;
use clap::Args;
use envlight_convolve::nodes::InputNodes;
use envlight_convolve::ConvolveOptions;
use envlight_core::io::{read_map_bytes, ReadOptions};
use envlight_core::{Frame, MapShape};
use std::path::Path;
use std::time::Instant;

/// Paper Table 1 (NVIDIA Shield, Tegra K1): output size → seconds for 8 reflection maps.
const TEGRA_K1: [(usize, f64); 6] = [
    (32, 0.040),
    (64, 1.450),
    (128, 6.360),
    (256, 28.090),
    (512, 158.370),
    (1024, 1381.650),
];

#[derive(Args, Clone)]
pub struct BenchArgs {
    /// Include the 1024² row.
    #[arg(long)]
    full: bool,
    /// Input size (angular N×N, resampled from the bundled HDRI); default 256 on the CPU, 1024 on a GPU.
    #[arg(long)]
    input_size: Option<usize>,
    /// Phong shininess values (8 by default, as in the paper).
    #[arg(long, default_value = "1,5,10,20,40,60,100,160")]
    shininess: String,
    /// Output sizes to run (default 32,64,128,256,512).
    #[arg(long)]
    sizes: Option<String>,
    /// Sizes N of the fast method's rows (N² angular in → N² angular out; default 256,512,1024, and
    /// 2048 with --full; "none" skips the table).
    #[arg(long)]
    fast_sizes: Option<String>,
    /// Tolerance of the fast method's rows.
    #[arg(long, default_value_t = 1e-4)]
    tolerance: f64,
    /// Run the exact method beside a fast row when its lobe-pairs are at most this (the same-run
    /// baseline; larger rows print the spot check only).
    #[arg(long, default_value_t = 2e11)]
    exact_budget: f64,
    #[command(flatten)]
    device: crate::gpu::GpuArgs,
}

pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

pub fn run(a: BenchArgs) -> Result<()> {
    let shininess =
        envlight_core::lobe::parse_shininess_list(&a.shininess).map_err(anyhow::Error::msg)?;
    let loaded = read_map_bytes(
        crate::demo::DEFAULT_HDRI,
        Path::new("embedded:venice.exr"),
        &ReadOptions::default(),
    )?;
    let device = crate::gpu::open(&a.device, envlight_convolve::Method::Exact, false)?;
    let on_gpu = matches!(device, crate::gpu::Device::Gpu(_));
    let input_size = a.input_size.unwrap_or(if on_gpu { 1024 } else { 256 });
    if !(8..=4096).contains(&input_size) {
        anyhow::bail!("--input-size must be between 8 and 4096");
    }
    let input = loaded.map.resample(
        MapShape::angular(input_size),
        None,
        Frame::Z_UP,
        Frame::Z_UP,
    );
    let mut sizes: Vec<usize> = match &a.sizes {
        Some(s) => s
            .split(',')
            .map(|v| v.trim().parse())
            .collect::<std::result::Result<_, _>>()?,
        None => vec![32, 64, 128, 256, 512],
    };
    if a.full && !sizes.contains(&1024) {
        sizes.push(1024);
    }
    if let crate::gpu::Device::Gpu(ctx) = &device {
        return gpu_table(ctx, &a, &input, &shininess, &sizes);
    }
    let isa = envlight_convolve::kernel::Isa::detect();
    println!("envlight bench — paper Table 1 analogue");
    println!(
        "CPU: {} | {} threads | kernel {} | input: venice (bundled) → {}² angular | lobes: irradiance + {} Phong (s = {})",
        cpu_name(),
        envlight_convolve::threads(),
        isa.name(),
        input_size,
        shininess.len(),
        a.shininess
    );
    println!("lobe-pairs = valid input px × valid output px × lobes (irradiance counted); wall = whole convolve() call");
    println!();
    println!(
        "| output | valid in px | valid out px | lobe-pairs | wall (s) | lobe-pairs/s | culled | Tegra K1 (s, paper) | vs K1 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut last_rate = 0.0;
    for &n in &sizes {
        let opts = ConvolveOptions::new(MapShape::angular(n), shininess.clone());
        let out = crate::run_convolution(&input, &opts, true)?;
        let r = &out.report;
        let k1 = TEGRA_K1.iter().find(|(s, _)| *s == n).map(|(_, t)| *t);
        println!(
            "| {n}² | {} | {} | {:.3e} | {:.3} | {:.3e} | {:.0}% | {} | {} |",
            r.input_pixels,
            r.output_pixels,
            r.lobe_pairs,
            r.wall_seconds,
            r.lobe_pairs_per_second,
            100.0 * r.culled_fraction,
            k1.map(|t| format!("{t:.3}")).unwrap_or("–".into()),
            k1.map(|t| format!("{:.1}×", t / r.wall_seconds))
                .unwrap_or("–".into()),
        );
        last_rate = r.lobe_pairs_per_second;
    }
    // Baseline in the same run: scalar f32, powf per pair, one thread, on 64 output directions.
    let nodes = InputNodes::new(&input, 1, 16, &input.shape().solid_angles());
    let probe = MapShape::angular(64);
    let dirs: Vec<_> = (0..64)
        .map(|k| probe.pixel_dir(8 + (k % 8) * 6, 8 + (k / 8) * 6))
        .collect();
    let t = Instant::now();
    let mut sink = 0.0f32;
    for d in &dirs {
        let (dx, dy, dz) = (d.x as f32, d.y as f32, d.z as f32);
        let mut acc = vec![[0.0f32; 3]; 1 + shininess.len()];
        for j in 0..nodes.len() {
            let w = nodes.dirs[j];
            let c = dx * w.x as f32 + dy * w.y as f32 + dz * w.z as f32;
            if c <= 0.0 {
                continue;
            }
            let l = nodes.radiance[j].map(|v| v * nodes.weights[j] as f32);
            for ch in 0..3 {
                acc[0][ch] += c * l[ch];
            }
            for (k, &s) in shininess.iter().enumerate() {
                let p = c.powf(s as f32);
                for ch in 0..3 {
                    acc[k + 1][ch] += p * l[ch];
                }
            }
        }
        sink += acc.iter().map(|a| a[0]).sum::<f32>();
    }
    let el = t.elapsed().as_secs_f64();
    let base_rate =
        nodes.valid_pixels as f64 * dirs.len() as f64 * (1 + shininess.len()) as f64 / el;
    std::hint::black_box(sink);
    println!();
    println!(
        "baseline (scalar f32, powf per pair, 1 thread, {} output directions): {:.3e} lobe-pairs/s; envlight's last row is {:.1}× that",
        dirs.len(),
        base_rate,
        last_rate / base_rate
    );
    fast_table(&a, &loaded.map, &shininess)?;
    Ok(())
}

/// Largest |a − b| / (|b| + 0.01·mean|b|) over the valid pixels of two sets of maps.
fn max_metric(a: &envlight_core::ReflectionMaps, b: &envlight_core::ReflectionMaps) -> f64 {
    let ma = std::iter::once(&a.irradiance).chain(a.specular.iter().map(|m| &m.map));
    let mb = std::iter::once(&b.irradiance).chain(b.specular.iter().map(|m| &m.map));
    let mut worst = 0.0f64;
    for (x, y) in ma.zip(mb) {
        let s = y.shape();
        let valid: Vec<usize> = (0..s.pixel_count())
            .filter(|&p| s.is_valid(p % s.width, p / s.width))
            .collect();
        let mean = valid
            .iter()
            .map(|&p| y.data()[p].iter().map(|v| v.abs() as f64).sum::<f64>())
            .sum::<f64>()
            / (3.0 * valid.len().max(1) as f64);
        for &p in &valid {
            for c in 0..3 {
                let (u, v) = (x.data()[p][c] as f64, y.data()[p][c] as f64);
                worst = worst.max((u - v).abs() / (v.abs() + 0.01 * mean));
            }
        }
    }
    worst
}

fn fast_row(
    label: &str,
    input: &envlight_core::EnvMap,
    out: MapShape,
    shininess: &[f64],
    a: &BenchArgs,
) -> Result<()> {
    let mut opts = ConvolveOptions::new(out, shininess.to_vec());
    opts.method = envlight_convolve::Method::Fast;
    opts.tolerance = a.tolerance;
    let f = crate::run_convolution(input, &opts, true)?;
    let r = &f.report;
    let fr = r.fast.as_ref().expect("fast report");
    let bound = fr.lobes.iter().map(|l| l.bound_metric).fold(0.0, f64::max);
    let strategies: Vec<String> = fr
        .lobes
        .iter()
        .map(|l| match l.l_max {
            Some(lm) => format!("{}{lm}", &l.strategy[..1]),
            None => l.strategy[..1].to_string(),
        })
        .collect();
    let (exact_s, measured) = if r.lobe_pairs <= a.exact_budget {
        let e =
            crate::run_convolution(input, &ConvolveOptions::new(out, shininess.to_vec()), true)?;
        (
            format!("{:.3}", e.report.wall_seconds),
            format!(
                "{:.2e} | {:.1}×",
                max_metric(&f.maps, &e.maps),
                e.report.wall_seconds / r.wall_seconds
            ),
        )
    } else {
        ("–".into(), "– | –".into())
    };
    println!(
        "| {label} | {:.3e} | {exact_s} | {:.3} | {measured} | {:.2e} | {:.2e} | {:.3e} | {} |",
        r.lobe_pairs,
        r.wall_seconds,
        bound,
        fr.spot_check.as_ref().map_or(0.0, |s| s.max_error_all),
        r.lobe_pairs_per_second,
        strategies.join(" ")
    );
    Ok(())
}

/// The fast method beside the exact one (issue: exact maps at harmonic speed).
fn fast_table(a: &BenchArgs, hdri: &envlight_core::EnvMap, shininess: &[f64]) -> Result<()> {
    let sizes: Vec<usize> = match a.fast_sizes.as_deref() {
        Some("none") => return Ok(()),
        Some(s) => s
            .split(',')
            .map(|v| v.trim().parse())
            .collect::<std::result::Result<_, _>>()?,
        None if a.full => vec![256, 512, 1024, 2048],
        None => vec![256, 512, 1024],
    };
    println!();
    println!(
        "fast method (--method fast, tolerance {:.0e}): N² angular in (venice, resampled) → N² angular out, irradiance + s = {}; error = max over every output value of |fast − exact| / (|exact| + 0.01·mean|exact|), exact run in the same process where its lobe-pairs ≤ {:.0e}; bound = the largest a-priori bound (same metric); spot check = 256 seeded pixels against the exact sum; plan: t = tree, hL = harmonics to degree L, c = cap, d = direct",
        a.tolerance,
        a.shininess,
        a.exact_budget
    );
    println!();
    println!("| job | lobe-pairs (exact) | exact (s) | fast (s) | error vs exact | speed-up | bound | spot check | equivalent lobe-pairs/s | plan |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for &n in &sizes {
        if !(8..=4096).contains(&n) {
            anyhow::bail!("--fast-sizes values must be between 8 and 4096");
        }
        let input = hdri.resample(MapShape::angular(n), None, Frame::Z_UP, Frame::Z_UP);
        fast_row(
            &format!("{n}² → {n}²"),
            &input,
            MapShape::angular(n),
            shininess,
            a,
        )?;
    }
    // The job the issue timed cmft on: 512×256 equirect in, 256×128 out, Phong n = 64, a sun.
    let sun = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/hdri/esplanade.exr");
    if let Ok(l) = envlight_core::io::read_map(&sun, &ReadOptions::default()) {
        let input = l
            .map
            .resample(MapShape::equirect(256), None, Frame::Z_UP, Frame::Z_UP);
        let b = BenchArgs {
            exact_budget: f64::INFINITY,
            ..a.clone()
        };
        fast_row(
            "esplanade 512×256 → 256×128 equirect, s = 64 only",
            &input,
            MapShape::equirect(128),
            &[64.0],
            &b,
        )?;
        println!("(cmft on this job, as measured in the issue on this machine: 3.5 s at 36 % max error; cmft is not installable here, so it is not re-run)");
    }
    Ok(())
}

/// Table 1 on a GPU, with the adapter in the header and the CPU kernel's rate (32² row, same run)
/// as the baseline.
fn gpu_table(
    ctx: &envlight_gpu::GpuContext,
    a: &BenchArgs,
    input: &envlight_core::EnvMap,
    shininess: &[f64],
    sizes: &[usize],
) -> Result<()> {
    let rep = &ctx.report;
    println!("envlight bench --backend gpu — paper Table 1 analogue");
    println!(
        "GPU: {} | driver {} | {} colour attachments, {} B/sample | compute: {}",
        rep.headline(),
        rep.chosen.driver,
        rep.max_color_attachments,
        rep.max_color_attachment_bytes_per_sample,
        rep.compute
    );
    if rep.is_cpu {
        println!(
            "(a software rasteriser: these are CPU timings through the GPU code path, not a GPU's)"
        );
    }
    println!(
        "input: venice (bundled) → {}² angular | lobes: irradiance + {} Phong (s = {}) | wall = whole convolve() call incl. upload, shader compile, read-back, quadrature check",
        input.shape().width,
        shininess.len(),
        a.shininess
    );
    let g = a.device.options();
    // CPU kernel on the smallest size, same input and lobes: the same-run baseline.
    let cpu_opts = ConvolveOptions::new(MapShape::angular(32), shininess.to_vec());
    let cpu = crate::run_convolution(input, &cpu_opts, true)?;
    let cpu_rate = cpu.report.lobe_pairs_per_second;
    println!(
        "baseline: CPU kernel ({}, {} threads, {}) on 32²: {:.3} s, {:.3e} lobe-pairs/s",
        cpu_name(),
        envlight_convolve::threads(),
        cpu.report.isa,
        cpu.report.wall_seconds,
        cpu_rate
    );
    // Warm-up (driver start-up, and auto's calibration, which is cached in the context).
    let warm = ConvolveOptions::new(MapShape::angular(8), shininess.to_vec());
    let (_, w) =
        envlight_gpu::convolve::convolve(ctx, input, &warm, &g, &|_, _| {}, &crate::CANCEL)?;
    if let Some(why) = &w.auto_choice {
        println!("variant: {why}");
    }
    println!(
        "fast = --method fast --backend gpu (tolerance {:.0e}: the CPU's plan and harmonic lobes, the GPU's exact kernel for the tree/cap/direct lobes, the CPU's spot check); error = max |fast − exact| / (|exact| + 0.01·mean|exact|) against the GPU exact maps of the same row; CPU fast = the CPU's --method fast on the same job, same run; plan: g = exact on the GPU, hL = harmonics to degree L, c = cap, d = direct (f64 on the CPU)",
        a.tolerance
    );
    println!();
    println!("| output | valid in px | valid out px | lobe-pairs | wall (s) | lobe-pairs/s | variant | lobes/pass | submissions | longest (ms) | Tegra K1 (s, paper) | vs K1 | vs CPU kernel | fast (s) | fast error | spot check | CPU fast (s) | plan |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &n in sizes {
        let opts = ConvolveOptions::new(MapShape::angular(n), shininess.to_vec());
        let (out, r) =
            envlight_gpu::convolve::convolve(ctx, input, &opts, &g, &|_, _| {}, &crate::CANCEL)?;
        let s = &out.report;
        let k1 = TEGRA_K1.iter().find(|(sz, _)| *sz == n).map(|(_, t)| *t);
        let mut fopts = opts.clone();
        fopts.method = envlight_convolve::Method::Fast;
        fopts.tolerance = a.tolerance;
        let (f, _) =
            envlight_gpu::convolve::convolve(ctx, input, &fopts, &g, &|_, _| {}, &crate::CANCEL)?;
        let cf = crate::run_convolution(input, &fopts, true)?;
        let fr = f.report.fast.as_ref().expect("fast report");
        let plan: Vec<String> = fr
            .lobes
            .iter()
            .map(|l| match (l.strategy, l.l_max) {
                (envlight_convolve::fast::EXACT_ELSEWHERE, _) => "g".to_string(),
                (st, Some(lm)) => format!("{}{lm}", &st[..1]),
                (st, None) => st[..1].to_string(),
            })
            .collect();
        let fast_cols = format!(
            "{:.3} | {:.2e} | {:.2e} | {:.3} | {}",
            f.report.wall_seconds,
            max_metric(&f.maps, &out.maps),
            fr.spot_check.as_ref().map_or(0.0, |c| c.max_error_all),
            cf.report.wall_seconds,
            plan.join(" ")
        );
        println!(
            "| {n}² | {} | {} | {:.3e} | {:.3} | {:.3e} | {} | {} | {} | {:.1} | {} | {} | {:.3}× | {fast_cols} |",
            s.input_pixels,
            s.output_pixels,
            s.lobe_pairs,
            s.wall_seconds,
            s.lobe_pairs_per_second,
            r.variant.name(),
            r.lobes_per_pass,
            r.submissions,
            r.longest_submission_ms,
            k1.map(|t| format!("{t:.3}")).unwrap_or("–".into()),
            k1.map(|t| format!("{:.1}×", t / s.wall_seconds))
                .unwrap_or("–".into()),
            s.lobe_pairs_per_second / cpu_rate
        );
    }
    Ok(())
}
