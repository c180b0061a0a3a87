//! The default job: convolve the bundled HDRI (npm `@pmndrs/assets` "venice", CC0, embedded in the
//! binary) into an irradiance map and five Phong maps, and write them with a tone-mapped contact sheet
//! (PNG + HTML) to look at; then scan the same map with a simulated phone (§3.1), reconstruct it
//! (Robertson calibration + merge + drift correction), convolve the reconstruction and show ground
//! truth, reconstruction and error side by side.

use crate::outdir::OutDir;
use anyhow::Result;
use clap::Args;
use envlight_convolve::ConvolveOptions;
use envlight_core::io::{encode_png_rgb8, read_map_bytes, ExrPrecision, ReadOptions};
use envlight_core::tonemap::{to_srgb8, Reinhard};
use envlight_core::{EnvMap, Frame, MapShape};
use std::path::{Path, PathBuf};

/// The embedded default input.
pub const DEFAULT_HDRI: &[u8] = include_bytes!("../../../fixtures/hdri/venice.exr");

#[derive(Args, Default)]
pub struct DemoArgs {
    /// Output folder (default: ./envlight-demo, or the next free ./envlight-demo-N).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace the output folder if it exists.
    #[arg(long)]
    pub force: bool,
    /// Output map size (angular, N×N).
    #[arg(long, default_value_t = 128)]
    pub size: usize,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

fn default_out() -> PathBuf {
    let base = PathBuf::from("envlight-demo");
    if !base.exists() {
        return base;
    }
    (2..)
        .map(|n| PathBuf::from(format!("envlight-demo-{n}")))
        .find(|p| !p.exists())
        .expect("a free name")
}

pub fn run(a: DemoArgs) -> Result<()> {
    let size = if a.size == 0 { 128 } else { a.size };
    let target = a.out.clone().unwrap_or_else(default_out);
    let dir = OutDir::create(&target, a.force, &crate::outdir::DEMO)?;
    let name = Path::new("embedded:fixtures/hdri/venice.exr");
    let loaded = read_map_bytes(DEFAULT_HDRI, name, &ReadOptions::default())?;
    println!(
        "envlight demo: {} ({}×{} {}, {})",
        name.display(),
        loaded.map.shape().width,
        loaded.map.shape().height,
        loaded.map.shape().layout,
        loaded.invalid
    );
    let shape = MapShape::angular(size);
    let opts = ConvolveOptions::new(shape, vec![1.0, 5.0, 20.0, 60.0, 160.0]);
    let out = crate::run_convolution(&loaded.map, &opts, a.quiet)?;
    let lobes = crate::write_maps(&dir, &out, ExrPrecision::F32)?;
    let manifest = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "input": crate::input_json(name, &loaded),
        "output": { "layout": shape.layout, "size": size, "width": shape.width, "height": shape.height, "frame": "z-up" },
        "lobes": lobes, "supersample": 1, "method": out.report.method, "report": out.report,
    });
    dir.write(
        "maps.json",
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;

    // Contact sheet: the input (resampled to the same angular layout) and every output, one exposure.
    let input_view = loaded.map.resample(shape, None, Frame::Z_UP, Frame::Z_UP);
    let mut tiles: Vec<(String, String, &EnvMap)> = vec![(
        "input".into(),
        "input (venice, resampled)".into(),
        &input_view,
    )];
    tiles.push((
        "irradiance".into(),
        "irradiance E<sub>d</sub>".into(),
        &out.maps.irradiance,
    ));
    for m in &out.maps.specular {
        tiles.push((
            m.lobe.file_stem(),
            format!(
                "specular E<sub>s</sub>, s = {}",
                envlight_core::lobe::fmt_shininess(m.lobe.exponent())
            ),
            &m.map,
        ));
    }
    let valid: Vec<[f32; 3]> = (0..shape.pixel_count())
        .filter(|&p| shape.is_valid(p % shape.width, p / shape.width))
        .map(|p| input_view.data()[p])
        .collect();
    let tm = Reinhard::default();
    let gap = 8;
    let mut html = String::from(
        "<!doctype html><meta charset=utf-8><title>envlight demo</title>\n<style>body{background:#202020;color:#ddd;font:14px sans-serif}figure{display:inline-block;margin:6px}img{width:256px;image-rendering:pixelated}</style>\n<h1>envlight demo: exact radiance convolution</h1>\n<p>Angular maps (+z up at the centre, −z on the rim), one Reinhard exposure for all.</p>\n",
    );
    let toned: Vec<(String, String, Vec<u8>)> = tiles
        .iter()
        .map(|(stem, caption, map)| (stem.clone(), caption.clone(), tone(&tm, map, &valid)))
        .collect();
    let (sheet_w, sheet) = write_strip(&dir, &toned, size, gap, &mut html)?;
    let r = &out.report;
    html.push_str(&format!(
        "<p>{} input pixels × {} output pixels × {} lobes in {:.3} s ({:.3e} lobe-pairs/s, {}, {} threads).</p>\n",
        r.input_pixels, r.output_pixels, r.lobes, r.wall_seconds, r.lobe_pairs_per_second, r.isa, r.threads
    ));
    dir.write(
        "contact_sheet.png",
        &encode_png_rgb8(sheet_w, size, &sheet).map_err(anyhow::Error::msg)?,
    )?;
    // Capture (paper §3.1): a simulated 52 s phone scan of the same map, reconstructed and convolved.
    let (_scan, cap) = crate::capture::scan_and_capture(&loaded.map, shape, a.quiet)?;
    let rec_conv = crate::run_convolution(&cap.map, &opts, a.quiet)?;
    let me = envlight_capture::eval::map_errors(&cap.map, &input_view, &cap.coverage, false);
    let (irr_med, irr_max) =
        envlight_capture::eval::irradiance_errors(&cap.map, &input_view, 32.min(size), 1.0);
    write_map_into(&dir, "capture_env.exr", &cap.map)?;
    write_map_into(&dir, "capture_coverage.exr", &cap.coverage)?;
    write_map_into(&dir, "capture_irradiance.exr", &rec_conv.maps.irradiance)?;
    let err_rgb = error_heatmap(&cap.map, &input_view);
    let pairs: Vec<(String, String, Vec<u8>)> = [
        ("cap_truth", "ground truth", tone(&tm, &input_view, &valid)),
        (
            "cap_recon",
            "reconstructed from the scan",
            tone(&tm, &cap.map, &valid),
        ),
        (
            "cap_error",
            "relative error (black 0, white ≥ 10 %)",
            err_rgb,
        ),
        (
            "cap_irr_truth",
            "irradiance of the truth",
            tone(&tm, &out.maps.irradiance, &valid),
        ),
        (
            "cap_irr_recon",
            "irradiance of the reconstruction",
            tone(&tm, &rec_conv.maps.irradiance, &valid),
        ),
    ]
    .into_iter()
    .map(|(stem, caption, rgb)| (stem.to_string(), caption.to_string(), rgb))
    .collect();
    html.push_str("<h2>Capture (§3.1): simulated phone scan → Robertson merge with drift correction → convolution</h2>\n");
    let (cmp_w, cmp) = write_strip(&dir, &pairs, size, gap, &mut html)?;
    let summary = format!(
        "{} frames; median relative error {:.2} % on covered pixels (p90 {:.2} %), irradiance median {:.2} % / max {:.2} %, coverage {:.1} %",
        cap.stats.frames, 100.0 * me.median_rel, 100.0 * me.p90_rel, 100.0 * irr_med, 100.0 * irr_max, 100.0 * cap.stats.coverage_solid_angle
    );
    html.push_str(&format!("<p>{summary}</p>\n"));
    dir.write(
        "capture_comparison.png",
        &encode_png_rgb8(cmp_w, size, &cmp).map_err(anyhow::Error::msg)?,
    )?;
    println!("capture: {summary}");
    // Rendering (§3.3–3.5): a virtual teapot on a real proxy table, lit by the maps, with its
    // contact shadow from the baked AO, tone mapped with Reinhard 2002.
    let (ar_png, ar_exr, ar_summary) = crate::render::ar_picture(&loaded.map, &out.maps, a.quiet)?;
    dir.write("ar_teapot.png", &ar_png)?;
    dir.write("ar_teapot.exr", &ar_exr)?;
    html.push_str(&format!(
        "<h2>Rendering (§3.3–3.5): two map lookups per pixel, AO lightmaps, contact shadow on the real table</h2>\n<figure><img src=\"ar_teapot.png\" style=\"width:960px\"><figcaption>{ar_summary}</figcaption></figure>\n"
    ));
    println!("render: {ar_summary}; ar_teapot.png");
    dir.write("index.html", html.as_bytes())?;
    dir.write("demo.json", b"{\"demo\": true}\n")?;
    let path = dir.commit()?;
    println!(
        "{}: irradiance + {} specular maps ({}×{} angular) in {:.3} s, {:.3e} lobe-pairs/s; open {}/index.html or contact_sheet.png",
        path.display(),
        out.maps.specular.len(),
        size,
        size,
        r.wall_seconds,
        r.lobe_pairs_per_second,
        path.display()
    );
    Ok(())
}

/// Write each tile as `STEM.png`, add its figure to `html`, and return the tiles side by side
/// (width, RGB) for one overview PNG.
fn write_strip(
    dir: &OutDir,
    tiles: &[(String, String, Vec<u8>)],
    size: usize,
    gap: usize,
    html: &mut String,
) -> Result<(usize, Vec<u8>)> {
    let w = tiles.len() * size + (tiles.len() - 1) * gap;
    let mut strip = vec![32u8; w * size * 3];
    for (t, (stem, caption, rgb)) in tiles.iter().enumerate() {
        dir.write(
            &format!("{stem}.png"),
            &encode_png_rgb8(size, size, rgb).map_err(anyhow::Error::msg)?,
        )?;
        for y in 0..size {
            let dst = (y * w + t * (size + gap)) * 3;
            strip[dst..dst + 3 * size].copy_from_slice(&rgb[y * size * 3..(y + 1) * size * 3]);
        }
        html.push_str(&format!(
            "<figure><img src=\"{stem}.png\"><figcaption>{caption}</figcaption></figure>\n"
        ));
    }
    Ok((w, strip))
}

fn tone(tm: &Reinhard, map: &EnvMap, stats: &[[f32; 3]]) -> Vec<u8> {
    let shape = map.shape();
    let mut rgb = to_srgb8(&tm.apply(map.data(), stats));
    for p in 0..shape.pixel_count() {
        if !shape.is_valid(p % shape.width, p / shape.width) {
            rgb[3 * p..3 * p + 3].copy_from_slice(&[32, 32, 32]);
        }
    }
    rgb
}

/// Relative luminance error as grey levels (0 → black, ≥ 10 % → white).
fn error_heatmap(rec: &EnvMap, truth: &EnvMap) -> Vec<u8> {
    use envlight_core::envmap::luminance;
    let shape = rec.shape();
    let mean = truth.data().iter().map(|p| luminance(*p)).sum::<f32>() / truth.data().len() as f32;
    let mut rgb = vec![32u8; shape.pixel_count() * 3];
    for p in 0..shape.pixel_count() {
        if !shape.is_valid(p % shape.width, p / shape.width) {
            continue;
        }
        let (a, b) = (luminance(rec.data()[p]), luminance(truth.data()[p]));
        let e = ((a - b).abs() / b.max(1e-3 * mean) / 0.1).min(1.0);
        let v = (255.0 * e.sqrt()) as u8;
        rgb[3 * p..3 * p + 3].copy_from_slice(&[v, v, v]);
    }
    rgb
}

fn write_map_into(dir: &OutDir, name: &str, map: &EnvMap) -> Result<()> {
    let bytes =
        envlight_core::io::encode_exr(map, ExrPrecision::F32).map_err(anyhow::Error::msg)?;
    dir.write(name, &bytes)
}
