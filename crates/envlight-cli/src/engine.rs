//! Maps that engines load: `envlight convolve … --ggx LIST` (exact GGX split-sum mip chains) and
//! `--format ktx2` (KTX 2.0 cube maps in the engines' y-up frame), and `envlight export` between
//! envlight map folders and KTX2 files. See envlight_convolve::ggx and envlight_core::ktx2.

use crate::{load, outdir, progress_bar, ConvolveArgs, CANCEL};
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use envlight_convolve::ggx::{self, GgxOptions};
use envlight_convolve::ConvolveOptions;
use envlight_core::io::{encode_exr, ExrPrecision};
use envlight_core::ktx2::{self, Ktx2Format};
use envlight_core::{sh, EnvMap, Frame, MapShape};
use std::path::PathBuf;

pub use envlight_core::ktx2::{cube_to_frame, FRAME_Y_UP};

/// Output container of `envlight convolve`.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum FormatArg {
    /// One EXR per lobe plus maps.json (envlight's own layouts, +z up).
    Exr,
    /// KTX 2.0 cube maps with the lobes as mip levels, y-up, plus maps.json.
    Ktx2,
}

/// Texel format of the KTX2 files (`--ktx2-format`; `--half` is `f16`).
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum Ktx2FormatArg {
    /// R32G32B32A32_SFLOAT: lossless for envlight's f32 maps (the default).
    #[value(name = "f32", alias = "r32g32b32a32-sfloat")]
    F32,
    /// R16G16B16A16_SFLOAT (as --half): refused if a value exceeds 65504.
    #[value(name = "f16", alias = "r16g16b16a16-sfloat")]
    F16,
    /// B10G11R11_UFLOAT_PACK32: 4 bytes per texel, unsigned floats with 6/6/5 mantissa bits;
    /// values above 65024 (B: 64512) are clamped and NaN/Inf/negative ones set to 0, both counted.
    #[value(name = "b10g11r11", alias = "b10g11r11-ufloat-pack32")]
    B10G11R11,
}

/// SH probe conventions of `envlight export --sh`.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum ShArg {
    /// three.js `LightProbe` JSON (`ObjectLoader` format, order 2): lightprobe.json.
    Three,
    /// Filament cmgen's sh.txt (order 2: pre-scaled for `IndirectLight::irradiance(3, sh)`).
    Filament,
}

/// `envlight export`.
#[derive(Args)]
pub struct ExportArgs {
    /// An envlight map folder (maps.json), a .ktx2 file written by envlight, or (with --sh) a
    /// radiance map (EXR, .hdr, …).
    input: PathBuf,
    /// Output format: ktx2 (from a map folder) or exr (from a .ktx2: one cube-layout EXR per level).
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// SH irradiance probe of a radiance map, exact projection: three (lightprobe.json) or filament
    /// (sh.txt), in the engines' y-up frame (engine (x, y, z) = envlight (x, z, -y)).
    #[arg(long, value_enum)]
    sh: Option<ShArg>,
    /// SH order (highest band l): 2 (9 coefficients; three.js has only this) up to 4 for filament.
    #[arg(long, default_value_t = 2)]
    sh_order: usize,
    /// Deringing window: none (exact truncation), auto (cmgen's default: the largest sinc^4 cutoff
    /// keeping the irradiance >= 0) or a cutoff band (cmgen's sinc^4 window).
    #[arg(long, default_value = "none")]
    sh_window: String,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Face size of level 0 (default: the maps' size); later levels halve it.
    #[arg(long)]
    size: Option<usize>,
    /// Face size of irradiance.ktx2 (map folder → KTX2; irradiance is low-frequency, as in
    /// `convolve --format ktx2` and `export-scene`).
    #[arg(long, default_value_t = 32)]
    irradiance_size: usize,
    /// Half floats (R16G16B16A16_SFLOAT / half EXR); refused if a value exceeds 65504.
    #[arg(long)]
    half: bool,
    /// KTX2 texel format (map folder → KTX2): f32 (default), f16 (= --half) or b10g11r11.
    #[arg(long, value_enum)]
    ktx2_format: Option<Ktx2FormatArg>,
    /// Replace an existing output folder.
    #[arg(long)]
    force: bool,
}

/// The KTX2 texel format of `--half` / `--ktx2-format`.
pub fn ktx_format(half: bool, arg: Option<Ktx2FormatArg>) -> Result<Ktx2Format> {
    Ok(match (half, arg) {
        (_, Some(Ktx2FormatArg::F16)) | (true, None) => Ktx2Format::Rgba16F,
        (false, Some(Ktx2FormatArg::F32)) | (false, None) => Ktx2Format::Rgba32F,
        (false, Some(Ktx2FormatArg::B10G11R11)) => Ktx2Format::B10G11R11UFloat,
        (true, Some(f)) => bail!("--half means --ktx2-format f16, not {f:?}: give one of them"),
    })
}

/// Says what a packed format could not hold (B10G11R11: clamped, NaN/Inf/negative → 0).
fn warn_packing(what: &str, st: &ktx2::PackStats) {
    if st.any() {
        eprintln!("envlight: warning: {what}: {st}");
    }
}

fn write_ktx(
    dir: &outdir::OutDir,
    name: &str,
    levels: &[EnvMap],
    format: Ktx2Format,
    levels_json: serde_json::Value,
) -> Result<ktx2::PackStats> {
    let (bytes, st) = ktx2::encode_envlight_cube_counted(levels, format, &levels_json)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("{}", dir.path().join(name).display()))?;
    warn_packing(&format!("{name} ({})", format.name()), &st);
    dir.write(name, &bytes)?;
    Ok(st)
}

fn irradiance_cube(input: &EnvMap, size: usize, quiet: bool) -> Result<EnvMap> {
    let mut opts = ConvolveOptions::new(MapShape::cube(size), vec![]);
    opts.quadrature_probes = 0;
    let c = crate::run_convolution(input, &opts, quiet)?;
    Ok(cube_to_frame(&c.maps.irradiance, Frame::Y_UP))
}

/// `envlight convolve` with `--ggx` and/or `--format ktx2`.
pub fn cmd_convolve(a: ConvolveArgs) -> Result<()> {
    if !(1..=8192).contains(&a.size) {
        bail!("--size must be between 1 and 8192");
    }
    if !(1..=4096).contains(&a.irradiance_size) {
        bail!("--irradiance-size must be between 1 and 4096");
    }
    let ktx = a.format == FormatArg::Ktx2;
    if !ktx && a.ktx2_format.is_some() {
        bail!("--ktx2-format is for --format ktx2 (EXR output: --half or not)");
    }
    let format = ktx_format(a.half, a.ktx2_format)?;
    if ktx && a.layout != crate::LayoutArg::Angular && a.layout != crate::LayoutArg::Cube {
        bail!("--format ktx2 always writes cube maps; drop --layout");
    }
    // "auto": per Phong level as for the EXR maps; GGX has its own check, whose
    // warning names the number to give.
    let auto = a.supersample == "auto";
    let supersample: usize = if auto {
        1
    } else {
        a.supersample.parse().with_context(|| {
            format!(
                "--supersample '{}' is neither a number nor 'auto'",
                a.supersample
            )
        })?
    };
    // The engine files are computed by the exact method on the CPU (the fast method serves Phong
    // lobes in the EXR path only; GGX has no fast form yet): say so rather than ignore the flags.
    if matches!(
        a.method,
        Some(crate::MethodArg::Fast) | Some(crate::MethodArg::Reference)
    ) || a.device.backend == crate::gpu::BackendArg::Gpu
    {
        eprintln!("envlight: note: --ggx / --format ktx2 maps are computed by the exact method on the CPU; --method and --backend apply to the EXR maps only");
    }
    let dir = outdir::OutDir::create(&a.out, a.force, &outdir::MAPS)?;
    let loaded = load(&a.input, a.in_layout)?;
    let input = &loaded.map;
    let mut files = Vec::new();
    // Per KTX2 file, what its texel format could not hold.
    let mut packing = serde_json::Map::new();
    let report;
    if let Some(list) = &a.ggx {
        let rough = ggx::parse_roughness_list(list).map_err(anyhow::Error::msg)?;
        let (shapes, frame): (Vec<MapShape>, Frame) = if ktx {
            if a.size >> (rough.len() - 1) == 0 {
                bail!(
                    "--size {} has fewer than {} mip levels",
                    a.size,
                    rough.len()
                );
            }
            (
                (0..rough.len())
                    .map(|k| MapShape::cube(a.size >> k))
                    .collect(),
                Frame::Y_UP,
            )
        } else {
            (
                vec![MapShape::with_size(a.layout.into(), a.size); rough.len()],
                Frame::Z_UP,
            )
        };
        let opts = GgxOptions {
            roughness: rough.clone(),
            shapes,
            frame,
            supersample,
            quadrature_probes: 32,
        };
        let pb = progress_bar(a.quiet, "GGX prefilter", "blocks");
        let chain = ggx::prefilter(
            input,
            &opts,
            &|d, t| {
                pb.set_length(t as u64);
                pb.set_position(d as u64);
            },
            &CANCEL,
        );
        pb.finish_and_clear();
        let chain = chain?;
        for l in &chain.report.levels {
            if let Some(w) = &l.warning {
                crate::warn_once(w);
            }
        }
        let levels_json: Vec<_> = chain
            .levels
            .iter()
            .enumerate()
            .map(|(k, l)| serde_json::json!({"level": k, "lobe": "ggx", "roughness": l.roughness, "alpha": ggx::alpha(l.roughness), "size": l.map.shape().width}))
            .collect();
        if ktx {
            let maps: Vec<EnvMap> = chain.levels.iter().map(|l| l.map.clone()).collect();
            let st = write_ktx(
                &dir,
                "specular_ggx.ktx2",
                &maps,
                format,
                serde_json::json!(levels_json),
            )?;
            packing.insert("specular_ggx.ktx2".into(), serde_json::to_value(st)?);
            files.push(serde_json::json!({"file": "specular_ggx.ktx2", "levels": levels_json}));
        } else {
            let precision = if a.half {
                ExrPrecision::F16
            } else {
                ExrPrecision::F32
            };
            for l in &chain.levels {
                let name = format!(
                    "ggx_r{}.exr",
                    envlight_core::lobe::fmt_shininess(l.roughness)
                );
                let bytes = encode_exr(&l.map, precision).map_err(anyhow::Error::msg)?;
                dir.write(&name, &bytes)?;
                files.push(
                    serde_json::json!({"file": name, "lobe": "ggx", "roughness": l.roughness}),
                );
            }
        }
        report = serde_json::to_value(&chain.report)?;
    } else {
        // Phong lobes as mip levels, sharpest first, each convolved exactly at its own size.
        let mut shin =
            envlight_core::lobe::parse_shininess_list(&a.shininess).map_err(anyhow::Error::msg)?;
        shin.sort_by(|x, y| y.total_cmp(x));
        shin.dedup();
        if shin.is_empty() || a.size >> (shin.len() - 1) == 0 {
            bail!("--size {} cannot hold {} mip levels", a.size, shin.len());
        }
        let mut maps = Vec::new();
        for (k, &s) in shin.iter().enumerate() {
            let mut opts = ConvolveOptions::new(MapShape::cube(a.size >> k), vec![s]);
            opts.supersample = if auto {
                crate::parse_supersample("auto", input, &opts)?
            } else {
                supersample
            };
            let c = crate::run_convolution(input, &opts, a.quiet)?;
            maps.push(cube_to_frame(&c.maps.specular[0].map, Frame::Y_UP));
        }
        let levels_json: Vec<_> = shin
            .iter()
            .enumerate()
            .map(|(k, s)| serde_json::json!({"level": k, "lobe": "phong", "shininess": s, "size": a.size >> k}))
            .collect();
        let st = write_ktx(
            &dir,
            "specular_phong.ktx2",
            &maps,
            format,
            serde_json::json!(levels_json),
        )?;
        packing.insert("specular_phong.ktx2".into(), serde_json::to_value(st)?);
        files.push(serde_json::json!({"file": "specular_phong.ktx2", "levels": levels_json}));
        report = serde_json::json!(null);
    }
    if ktx {
        let irr = irradiance_cube(input, a.irradiance_size, a.quiet)?;
        let lj = serde_json::json!([{"level": 0, "lobe": "irradiance", "size": a.irradiance_size}]);
        let st = write_ktx(&dir, "irradiance.ktx2", &[irr], format, lj.clone())?;
        packing.insert("irradiance.ktx2".into(), serde_json::to_value(st)?);
        files.push(serde_json::json!({"file": "irradiance.ktx2", "levels": lj}));
    }
    let manifest = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "input": crate::input_json(&a.input, &loaded),
        "format": if ktx { "ktx2" } else { "exr" },
        "texel_format": if ktx { format.name() } else if a.half { "f16" } else { "f32" },
        "method": "exact",
        "frame": if ktx { FRAME_Y_UP } else { "z-up" },
        "files": files,
        // Counts of values the texel format could not hold (non-zero only for B10G11R11).
        "texel_packing": if ktx { serde_json::Value::Object(packing) } else { serde_json::Value::Null },
        "ggx_report": report,
    });
    dir.write(
        "maps.json",
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    let path = dir.commit()?;
    if !crate::nested() {
        println!("{}: {} files", path.display(), files.len() + 1);
    }
    Ok(())
}

/// `envlight export`.
pub fn cmd_export(a: ExportArgs) -> Result<()> {
    let is_ktx = a.input.extension().and_then(|e| e.to_str()) == Some("ktx2");
    if let Some(sh) = a.sh {
        if a.format.is_some() {
            bail!("--sh writes its own folder: run export once with --format and once with --sh");
        }
        if a.size.is_some() || a.half || a.ktx2_format.is_some() {
            bail!("--size, --half and --ktx2-format are for KTX2/EXR output, not --sh");
        }
        if is_ktx || a.input.is_dir() {
            bail!(
                "{}: SH probes are projected exactly from the radiance map; pass the EXR/.hdr the maps were convolved from",
                a.input.display()
            );
        }
        return export_sh(&a, sh);
    }
    let Some(format) = a.format else {
        bail!("give --format ktx2|exr (map folder / KTX2) or --sh three|filament (radiance map)");
    };
    match (is_ktx, format) {
        (true, FormatArg::Exr) => export_exr(&a),
        (false, FormatArg::Ktx2) => export_ktx(&a),
        (true, FormatArg::Ktx2) => bail!("{}: already KTX2; use --format exr", a.input.display()),
        (false, FormatArg::Exr) => bail!(
            "{}: a map folder is already EXR; use --format ktx2",
            a.input.display()
        ),
    }
}

fn export_exr(a: &ExportArgs) -> Result<()> {
    if a.ktx2_format.is_some() {
        bail!("--ktx2-format is for writing KTX2; the EXRs are f32 (or --half)");
    }
    let bytes = std::fs::read(&a.input).with_context(|| format!("{}", a.input.display()))?;
    let cube = ktx2::decode_cube(&bytes)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("{}", a.input.display()))?;
    let dir = outdir::OutDir::create(&a.out, a.force, &outdir::MAPS)?;
    let precision = if a.half {
        ExrPrecision::F16
    } else {
        ExrPrecision::F32
    };
    let levels: Option<serde_json::Value> = cube
        .value("envlight:levels")
        .and_then(|v| serde_json::from_str(v).ok());
    let names = level_names(levels.as_ref(), cube.levels.len());
    let mut files = Vec::new();
    for (m, name) in cube.levels.iter().zip(&names) {
        let b = encode_exr(m, precision).map_err(anyhow::Error::msg)?;
        dir.write(name, &b)?;
        files.push(name.clone());
    }
    let manifest = serde_json::json!({
        "source": a.input.display().to_string(),
        "texel_format": cube.format.name(),
        "layout": "cube (GL/Vulkan face order, vertical strip)",
        "frame": cube.value("envlight:frame"),
        "levels": levels,
        "files": files,
    });
    dir.write(
        "maps.json",
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    let p = dir.commit()?;
    println!(
        "{}: {} levels ({})",
        p.display(),
        cube.levels.len(),
        files.join(", ")
    );
    Ok(())
}

/// File names of a KTX2's levels as `convolve` names its maps (irradiance.exr,
/// specular_s<S>.exr, ggx_r<R>.exr), from the `envlight:levels` entry; `level<k>.exr` where a
/// level is not described (or two would share a name).
pub fn level_names(levels: Option<&serde_json::Value>, n: usize) -> Vec<String> {
    let fmt = envlight_core::lobe::fmt_shininess;
    let mut names: Vec<String> = Vec::with_capacity(n);
    for k in 0..n {
        let l = levels
            .and_then(|v| v.as_array())
            .and_then(|a| a.iter().find(|l| l["level"].as_u64() == Some(k as u64)));
        let name = l.and_then(|l| match l["lobe"].as_str()? {
            "irradiance" => Some("irradiance.exr".to_string()),
            "phong" => Some(format!("specular_s{}.exr", fmt(l["shininess"].as_f64()?))),
            "ggx" => Some(format!("ggx_r{}.exr", fmt(l["roughness"].as_f64()?))),
            _ => None,
        });
        let name = name
            .filter(|x| !names.contains(x))
            .unwrap_or_else(|| format!("level{k}.exr"));
        names.push(name);
    }
    names
}

/// Whether `path` is a KTX2 file (by its identifier, else its extension).
pub fn is_ktx2(path: &std::path::Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 12];
    match std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut head)) {
        Ok(()) => head == ktx2::IDENTIFIER,
        Err(_) => path.extension().and_then(|e| e.to_str()) == Some("ktx2"),
    }
}

/// `envlight info FILE.ktx2`: texel format, faces, levels with their lobes and sizes (from the
/// file's `envlight:levels`), the frame, per-level range, and what the maps.json beside it says.
pub fn info_ktx2(path: &std::path::Path, json: bool) -> Result<()> {
    let bytes = std::fs::read(path).with_context(|| format!("{}", path.display()))?;
    let cube = ktx2::decode_cube(&bytes)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("{}", path.display()))?;
    let levels_kv: Option<serde_json::Value> = cube
        .value("envlight:levels")
        .and_then(|v| serde_json::from_str(v).ok());
    let names = level_names(levels_kv.as_ref(), cube.levels.len());
    // The maps.json beside the file (convolve --format ktx2 / export-scene list it under "files").
    let index = path
        .parent()
        .map(|d| d.join("maps.json"))
        .filter(|p| p.is_file());
    let file_name = path.file_name().map(|n| n.to_string_lossy().into_owned());
    let index_entry = index.as_ref().and_then(|p| {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()?;
        let files = &v["files"];
        let entry = files
            .as_array()
            .and_then(|a| {
                a.iter()
                    .find(|f| f["file"].as_str() == file_name.as_deref())
                    .cloned()
            })
            .or_else(|| {
                // export-scene: {"irradiance": "irradiance.ktx2", …}
                files.as_object().and_then(|o| {
                    o.iter()
                        .find(|(_, f)| f.as_str() == file_name.as_deref())
                        .map(|(k, _)| serde_json::json!({"role": k}))
                })
            });
        Some((p.clone(), v, entry))
    });
    let per_level: Vec<serde_json::Value> = cube
        .levels
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let st = m.stats();
            let desc = levels_kv
                .as_ref()
                .and_then(|v| v.as_array())
                .and_then(|a| a.iter().find(|l| l["level"].as_u64() == Some(k as u64)))
                .cloned();
            serde_json::json!({"level": k, "face_size": m.shape().width, "lobe": desc,
                "as_exr": names[k], "min": st.min, "max": st.max, "mean": st.mean})
        })
        .collect();
    if json {
        let v = serde_json::json!({
            "file": path.display().to_string(), "container": "ktx2",
            "texel_format": cube.format.name(), "vk_format": cube.format.vk_format(),
            "faces": 6, "levels": per_level, "frame": cube.value("envlight:frame"),
            "key_values": cube.key_values.iter().map(|(k, v)| (k.clone(), String::from_utf8_lossy(v).into_owned())).collect::<std::collections::BTreeMap<_, _>>(),
            "maps_json": index_entry.as_ref().map(|(p, v, e)| serde_json::json!({
                "path": p.display().to_string(), "entry": e, "input": v["input"]["path"],
                "texel_packing": file_name.as_deref().map(|f| v["texel_packing"][f].clone()),
            })),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let size0 = cube.levels.first().map_or(0, |m| m.shape().width);
    println!("file:        {}", path.display());
    println!(
        "format:      KTX2 cube map, {} (VkFormat {}), 6 faces, {} mip level{}, level 0 {size0}×{size0} per face",
        cube.format.name(),
        cube.format.vk_format(),
        cube.levels.len(),
        if cube.levels.len() == 1 { "" } else { "s" }
    );
    if let Some(f) = cube.value("envlight:frame") {
        println!("frame:       {f}");
    }
    for (k, l) in per_level.iter().enumerate() {
        let what = match &l["lobe"] {
            serde_json::Value::Null => "(not described by envlight:levels)".to_string(),
            d => match d["lobe"].as_str() {
                Some("phong") => format!(
                    "Phong s = {}",
                    envlight_core::lobe::fmt_shininess(d["shininess"].as_f64().unwrap_or(f64::NAN))
                ),
                Some("ggx") => format!(
                    "GGX roughness {}",
                    envlight_core::lobe::fmt_shininess(d["roughness"].as_f64().unwrap_or(f64::NAN))
                ),
                Some("irradiance") => "irradiance".to_string(),
                _ => d.to_string(),
            },
        };
        let n = l["face_size"].as_u64().unwrap_or(0);
        let mean = &l["mean"];
        println!(
            "level {k}:     {n}×{n} per face, {what}; mean {:.4e} {:.4e} {:.4e}; as EXR: {}",
            mean[0].as_f64().unwrap_or(0.0),
            mean[1].as_f64().unwrap_or(0.0),
            mean[2].as_f64().unwrap_or(0.0),
            names[k]
        );
    }
    for (k, v) in &cube.key_values {
        if k != "envlight:frame" && k != "envlight:levels" {
            println!("key/value:   {k} = {}", String::from_utf8_lossy(v));
        }
    }
    match &index_entry {
        Some((p, v, e)) => {
            let mut line = format!("maps.json:   {}", p.display());
            if let Some(i) = v["input"]["path"].as_str() {
                line += &format!(", made from {i}");
            }
            match e {
                Some(e) if e.get("role").is_some() => {
                    line += &format!(", listed as {}", e["role"]);
                }
                Some(_) => line += ", lists this file",
                None => line += ", does not list this file",
            }
            if let Some(f) = v["texel_format"].as_str() {
                line += &format!(", texel format {f}");
            }
            if let Some(pk) = file_name.as_deref().map(|f| &v["texel_packing"][f]) {
                let changed = |x: &serde_json::Value| x.as_u64().is_some_and(|n| n > 0);
                let inv = &pk["invalid"];
                if changed(&pk["clamped"])
                    || changed(&inv["nan"])
                    || changed(&inv["inf"])
                    || changed(&inv["negative"])
                {
                    line += &format!(", packing {pk}");
                }
            }
            println!("{line}");
        }
        None => println!("maps.json:   none beside the file"),
    }
    Ok(())
}

fn export_ktx(a: &ExportArgs) -> Result<()> {
    let mj = a.input.join("maps.json");
    let index = crate::outdir::read_index(&a.input)?;
    if let Some(f) = index.frame.as_deref().filter(|f| *f != "z-up") {
        bail!("{}: frame '{f}' is not envlight's z-up", mj.display());
    }
    let read = |file: &str| -> Result<EnvMap> { Ok(load(&a.input.join(file), None)?.map) };
    let irr = Some(read(index.irradiance_file())?);
    let mut spec: Vec<(f64, EnvMap)> = Vec::new();
    for (s, file) in index.phong() {
        spec.push((s, read(file)?));
    }
    let size = a
        .size
        .or(index.json["output"]["size"].as_u64().map(|s| s as usize))
        .unwrap_or(256);
    if !(1..=4096).contains(&a.irradiance_size) {
        bail!("--irradiance-size must be between 1 and 4096");
    }
    let refs: Vec<(f64, &EnvMap)> = spec.iter().map(|(s, m)| (*s, m)).collect();
    let format = ktx_format(a.half, a.ktx2_format)?;
    // Two calls: the irradiance cube has its own (small) face size, the Phong chain `size`.
    let ((phong, _), st) = ktx2::encode_engine_set_counted(None, &refs, size, format)
        .map_err(anyhow::Error::msg)
        .with_context(|| a.input.display().to_string())?;
    warn_packing(
        &format!("{} specular ({})", a.input.display(), format.name()),
        &st,
    );
    let ((_, irr), st) =
        ktx2::encode_engine_set_counted(irr.as_ref(), &[], a.irradiance_size, format)
            .map_err(anyhow::Error::msg)
            .with_context(|| a.input.display().to_string())?;
    warn_packing(
        &format!("{} irradiance ({})", a.input.display(), format.name()),
        &st,
    );
    let dir = outdir::OutDir::create(&a.out, a.force, &outdir::KTX2)?;
    let mut files = Vec::new();
    for (name, bytes) in [("specular_phong.ktx2", phong), ("irradiance.ktx2", irr)] {
        if let Some(b) = bytes {
            dir.write(name, &b)?;
            files.push(name);
        }
    }
    let p = dir.commit()?;
    if !crate::nested() {
        println!("{}: {}", p.display(), files.join(", "));
    }
    Ok(())
}

/// Normals at which `export --sh` reports the SH irradiance against envlight's exact one.
const SH_CHECK_NORMALS: usize = 64;

/// cmgen's `outputSh` text: one `(r, g, b); // Llm, irradiance[, pre-scaled base]` line per
/// coefficient, l(l+1)+m order, 15 decimals in 18 columns.
fn filament_text(coeffs: &[[f64; 3]], order: usize, prescaled: bool) -> String {
    let mut t = String::new();
    for l in 0..=order {
        for m in -(l as i64)..=l as i64 {
            let c = coeffs[sh::index(l, m)];
            t += &format!(
                "({:18.15}, {:18.15}, {:18.15}); // L{l}{m}, irradiance{}\n",
                c[0],
                c[1],
                c[2],
                if prescaled { ", pre-scaled base" } else { "" }
            );
        }
    }
    t
}

fn export_sh(a: &ExportArgs, kind: ShArg) -> Result<()> {
    let order = a.sh_order;
    match kind {
        ShArg::Three if order != 2 => {
            bail!("--sh three: three.js's SphericalHarmonics3 holds order 2 only (got --sh-order {order})")
        }
        ShArg::Filament if !(2..=sh::MAX_ORDER).contains(&order) => {
            bail!("--sh filament: --sh-order must be 2, 3 or 4 (got {order})")
        }
        _ => {}
    }
    let window =
        sh::Window::parse(&a.sh_window).map_err(|e| anyhow::anyhow!("--sh-window: {e}"))?;
    let dir = outdir::OutDir::create(&a.out, a.force, &outdir::MAPS)?;
    let loaded = load(&a.input, None)?;
    let nodes = sh::map_nodes(&loaded.map);
    let to_engine = sh::engine_y_up();
    let probe = sh::ShProbe::project_nodes(&nodes, order, to_engine)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("{}", a.input.display()))?;
    let (factors, cutoff) = probe.window_factors(window);
    let probe = probe.windowed(&factors);
    // The check: SH irradiance (as written) vs envlight's exact irradiance at well-spread normals.
    let to_world = to_engine.transpose();
    let mut check = Vec::new();
    let (mut max_rel, mut sum_rel, mut count) = (0.0f64, 0.0f64, 0usize);
    for n in sh::fibonacci_dirs(SH_CHECK_NORMALS) {
        let exact = sh::exact_irradiance(&nodes, to_world * n);
        let approx = probe.irradiance_at(n);
        let (le, la) = (lum(exact), lum(approx));
        if le > 0.0 {
            let r = (la - le).abs() / le;
            max_rel = max_rel.max(r);
            sum_rel += r;
            count += 1;
        }
        check.push(serde_json::json!({"normal": [n.x, n.y, n.z], "exact": exact, "sh": approx}));
    }
    let mean_rel = sum_rel / count.max(1) as f64;
    let frame = "y-up: engine direction (x, y, z) is envlight's (x, -z, y) (the KTX2 files' frame)";
    let window_json = serde_json::json!({
        "kind": match window { sh::Window::None => "none", sh::Window::Auto => "auto (cmgen)", sh::Window::Sinc4 { .. } => "sinc4 (cmgen)" },
        "cutoff": cutoff,
        "factors": factors,
    });
    let (file, bytes, convention) = match kind {
        ShArg::Three => {
            let c = probe.three_coeffs().expect("order 2 checked above");
            let user = serde_json::json!({
                "frame": frame, "order": order, "window": window_json,
                "source": a.input.display().to_string(),
                "coefficients": "radiance SH L_lm, three.js basis; getIrradianceAt(n) = pi * Ed(n)",
            });
            let j = sh::three_json(&c, user);
            (
                "lightprobe.json",
                serde_json::to_string_pretty(&j)?.into_bytes(),
                "three.js LightProbe (ObjectLoader JSON): sh = 9 radiance coefficients x RGB; three's getIrradianceAt(n) / pi = Ed(n)",
            )
        }
        ShArg::Filament if order == 2 => (
            "sh.txt",
            filament_text(&probe.filament_prescaled().expect("order 2"), 2, true).into_bytes(),
            "Filament cmgen --sh-shader (deploy sh.txt): pre-scaled, Ed(n) = sum c_i p_i(n), p = (1, y, z, x, yx, yz, 3z^2-1, zx, x^2-y^2); IndirectLight::Builder::irradiance(3, sh)",
        ),
        ShArg::Filament => (
            "sh.txt",
            filament_text(&probe.filament_irradiance(), order, false).into_bytes(),
            "Filament cmgen --sh=N --sh-irradiance: c_lm = A_l L_lm in Filament's basis (Condon-Shortley phase); Ed(n) = (1/pi) sum c_lm Y_lm(n); Filament's runtime takes at most 3 bands",
        ),
    };
    dir.write(file, &bytes)?;
    let manifest = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "input": crate::input_json(&a.input, &loaded),
        "sh": {
            "file": file,
            "convention": convention,
            "order": order,
            "frame": frame,
            "window": window_json,
            "truncation_bound": sh::irradiance_tail_bound(order),
            "check": {
                "what": "SH irradiance as written vs envlight's exact irradiance (1/pi) sum L_j Omega_j max(0, n.w_j), at Fibonacci normals in the engine frame; relative error of the luminance",
                "max_rel_error": max_rel,
                "mean_rel_error": mean_rel,
                "normals": check,
            },
        },
    });
    dir.write(
        "maps.json",
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    let p = dir.commit()?;
    if crate::nested() {
        return Ok(());
    }
    println!(
        "{}: {file} (order {order}, window {}); SH vs exact irradiance at {SH_CHECK_NORMALS} normals: max {:.3}%, mean {:.3}%",
        p.display(),
        cutoff.map_or("none".to_string(), |c| format!("sinc4 cutoff {c:.3}")),
        100.0 * max_rel,
        100.0 * mean_rel
    );
    Ok(())
}

fn lum(c: [f64; 3]) -> f64 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}
