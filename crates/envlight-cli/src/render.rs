//! `envlight bake-ao`, `render`, `compare` (Fig. 4 as numbers) and `bench-render` (Table 2), and the
//! AR picture of the default job. The math is in `envlight-render`; this is loading, progress bars,
//! Ctrl-C and atomic output.

use crate::outdir::OutDir;
use crate::CANCEL;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use envlight_convolve::ConvolveOptions;
use envlight_core::io::{encode_exr_rgb, encode_png_rgb8, write_atomic, ExrPrecision};
use envlight_core::tonemap::{to_srgb8, Reinhard};
use envlight_core::{EnvMap, Lobe, LobeMap, MapShape, ReflectionMaps};
use envlight_render::ao::{bake, AoBake, AoData, AoSettings};
use envlight_render::lights::DirectLights;
use envlight_render::mesh::MeshReport;
use envlight_render::mip::MipMaps;
use envlight_render::pathtrace::{path_trace, PtImage, PtSettings};
use envlight_render::render::{render, render_lit, Background, Image, Lighting, RenderSettings};
use envlight_render::scene::SceneFile;
use envlight_render::{Camera, Instance, Material, Mesh, World};
use glam::Vec3;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Bakes AO with a progress bar; Ctrl-C → error "cancelled".
pub fn bake_ao(world: &World, s: &AoSettings, quiet: bool) -> Result<AoBake> {
    let pb = crate::progress_bar(quiet, "baking AO", "points");
    let r = bake(
        world,
        s,
        &|d, t| {
            pb.set_length(t as u64);
            pb.set_position(d as u64);
        },
        &CANCEL,
    );
    pb.finish_and_clear();
    Ok(r?)
}

/// Renders with a progress bar.
pub fn render_image(
    world: &World,
    cam: &Camera,
    lighting: &dyn Lighting,
    ao: &AoBake,
    bg: &Background,
    s: &RenderSettings,
    quiet: bool,
) -> Result<Image> {
    let pb = crate::progress_bar(quiet, "rendering", "rows");
    let r = render(
        world,
        cam,
        lighting,
        ao,
        bg,
        s,
        &|d, t| {
            pb.set_length(t as u64);
            pb.set_position(d as u64);
        },
        &CANCEL,
    );
    pb.finish_and_clear();
    r.ok_or_else(|| anyhow::anyhow!("cancelled"))
}

/// Renders with extracted lights (`render_lit`) and a progress bar; `lighting` is the remainder's.
#[allow(clippy::too_many_arguments)]
pub fn render_image_lit(
    world: &World,
    cam: &Camera,
    lighting: &dyn Lighting,
    lights: &DirectLights,
    ao: &AoBake,
    bg: &Background,
    s: &RenderSettings,
    quiet: bool,
) -> Result<Image> {
    let pb = crate::progress_bar(quiet, "rendering (+ lights)", "rows");
    let r = render_lit(
        world,
        cam,
        lighting,
        Some(lights),
        ao,
        bg,
        s,
        &|d, t| {
            pb.set_length(t as u64);
            pb.set_position(d as u64);
        },
        &CANCEL,
    );
    pb.finish_and_clear();
    r.ok_or_else(|| anyhow::anyhow!("cancelled"))
}

/// Extracts the map's lights (default options) and convolves the remainder for `shininess`:
/// (remainder maps, light samples, number of lights). No lights → the map's own maps are not
/// made here; the caller keeps its own.
pub fn lights_for(
    env: &EnvMap,
    shininess: &[f64],
    size: usize,
    samples: usize,
    quiet: bool,
) -> Result<
    Option<(
        ReflectionMaps,
        DirectLights,
        envlight_core::lights::Extraction,
    )>,
> {
    let ex = envlight_core::lights::extract(env, None, &Default::default())?;
    if ex.lights.is_empty() {
        return Ok(None);
    }
    let maps = maps_for(&ex.remainder, shininess, size, quiet)?;
    // At least `samples` per light, more for lights wider than the sharpest lobe resolves.
    let s_max = shininess.iter().cloned().fold(0.0, f64::max);
    let dl = DirectLights::for_lobes(env.shape(), &ex.lights, &ex.excess, s_max, samples);
    Ok(Some((maps, dl, ex)))
}

/// Path traces with a progress bar (samples per pixel and the current noise).
pub fn path_trace_image(
    world: &World,
    cam: &Camera,
    env: &EnvMap,
    s: &PtSettings,
    quiet: bool,
) -> Result<PtImage> {
    let pb = crate::progress_bar(quiet, "path tracing", "spp");
    let r = path_trace(
        world,
        cam,
        env,
        s,
        &|d, t, noise| {
            pb.set_length(t as u64);
            pb.set_position(d as u64);
            pb.set_message(format!("path tracing (noise {:.2} %)", 100.0 * noise));
        },
        &CANCEL,
    );
    pb.finish_and_clear();
    r.ok_or_else(|| anyhow::anyhow!("cancelled"))
}

/// Picks the maps for `shininess` (in that order) out of a convolution's output.
pub fn select_lobes(maps: &ReflectionMaps, shininess: &[f64]) -> Option<ReflectionMaps> {
    let specular = shininess
        .iter()
        .map(|&s| {
            maps.specular
                .iter()
                .find(|m| m.lobe == Lobe::Phong { shininess: s })
                .cloned()
        })
        .collect::<Option<Vec<LobeMap>>>()?;
    Some(ReflectionMaps {
        irradiance: maps.irradiance.clone(),
        specular,
    })
}

/// Convolves `env` for the world's shininess values (cube faces of `size`).
pub fn maps_for(
    env: &EnvMap,
    shininess: &[f64],
    size: usize,
    quiet: bool,
) -> Result<ReflectionMaps> {
    let opts = ConvolveOptions::new(MapShape::cube(size), shininess.to_vec());
    let out = crate::run_convolution(env, &opts, quiet)?;
    let mut warned = false;
    for q in &out.report.quadrature {
        if let Some(w) = &q.warning {
            crate::warn_once(w);
            warned = true;
        }
    }
    if warned {
        // The advice names convolve's flag; here the maps are made without one.
        crate::warn_once(&format!(
            "the maps above are convolved here without supersampling: to follow that advice, run `envlight convolve MAP --shininess {} --supersample N --out MAPS` and give MAPS as the scene's environment.maps in place of environment.map (the background is then MAPS' sharpest map unless background.photo is given), or use a larger map",
            shininess
                .iter()
                .map(|&s| envlight_core::lobe::fmt_shininess(s))
                .collect::<Vec<_>>()
                .join(",")
        ));
    }
    Ok(out.maps)
}

/// Reads a folder written by `envlight convolve` and returns the maps for `shininess`, checking
/// first that its maps.json offers them all (the error lists what it does offer).
fn read_maps_dir(dir: &Path, shininess: &[f64]) -> Result<ReflectionMaps> {
    let index = crate::outdir::read_index(dir)?;
    let offered: Vec<f64> = index.phong().map(|(s, _)| s).collect();
    let missing: Vec<f64> = shininess
        .iter()
        .copied()
        .filter(|s| !offered.contains(s))
        .collect();
    if !missing.is_empty() {
        let fmt = |v: &[f64]| {
            v.iter()
                .map(|&s| envlight_core::lobe::fmt_shininess(s))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let all: Vec<f64> = shininess.iter().chain(&offered).copied().collect();
        bail!(
            "{}: the scene's materials need shininess {}; its maps.json offers irradiance and shininess {} (missing: {}); convolve with --shininess {}",
            dir.display(),
            fmt(shininess),
            if offered.is_empty() { "none".to_string() } else { fmt(&offered) },
            fmt(&missing),
            {
                let mut v = all;
                v.sort_by(f64::total_cmp);
                v.dedup();
                v.iter()
                    .map(|&s| envlight_core::lobe::fmt_shininess(s))
                    .collect::<Vec<_>>()
                    .join(",")
            }
        );
    }
    let mut irradiance = None;
    let mut spec: Vec<LobeMap> = Vec::new();
    for l in &index.lobes {
        let lobe = l.lobe;
        let want = match lobe {
            Lobe::Irradiance => true,
            Lobe::Phong { shininess: s } => shininess.contains(&s),
        };
        if !want {
            continue;
        }
        let map = crate::load(&dir.join(&l.file), None)?.map;
        match lobe {
            Lobe::Irradiance => irradiance = Some(map),
            p => spec.push(LobeMap { lobe: p, map }),
        }
    }
    let irradiance = irradiance.expect("maps_json::parse guarantees an irradiance entry");
    let all = ReflectionMaps {
        irradiance,
        specular: spec,
    };
    select_lobes(&all, shininess)
        .with_context(|| format!("{}: maps.json lists a lobe twice", dir.display()))
}

/// The sharpest map of a convolve folder (highest shininess; the irradiance if there is no Phong
/// map) and its file name: what the web app shows behind the objects of imported maps.
fn sharpest_map(dir: &Path) -> Result<(EnvMap, String)> {
    let index = crate::outdir::read_index(dir)?;
    let file = index
        .phong()
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, f)| f.to_string())
        .unwrap_or_else(|| index.irradiance_file().to_string());
    let map = crate::load(&dir.join(&file), None)?.map;
    Ok((map, file))
}

/// A scene with everything the renderers need.
pub struct LoadedScene {
    pub scene: SceneFile,
    pub world: World,
    pub env: Option<EnvMap>,
    /// The maps from `environment.maps`; with only `environment.map` they are convolved on first
    /// use ([`LoadedScene::maps`]): the MIP baseline, the path tracer and `--lights` (which
    /// convolves the remainder) do not need them.
    maps: Option<ReflectionMaps>,
    pub photo: Option<(usize, usize, Vec<[f32; 3]>)>,
    /// Without a photo or a radiance map: the sharpest map of `environment.maps` and its path.
    bg_map: Option<(EnvMap, PathBuf)>,
    pub reports: Vec<(String, MeshReport)>,
}

impl LoadedScene {
    /// The environment's maps for the world's shininess values, convolving them on first use.
    pub fn maps(&mut self, quiet: bool) -> Result<&ReflectionMaps> {
        if self.maps.is_none() {
            let env = self
                .env
                .as_ref()
                .expect("SceneFile::load requires environment.map or environment.maps");
            let size = self.scene.environment.size.unwrap_or(64);
            self.maps = Some(maps_for(env, &self.world.shininess, size, quiet)?);
        }
        Ok(self.maps.as_ref().expect("set above"))
    }

    pub fn background(&self) -> Result<Background<'_>> {
        match (&self.photo, &self.env) {
            (Some((w, h, d)), _) => Ok(Background::Photo {
                width: *w,
                height: *h,
                data: d,
            }),
            (None, Some(e)) => Ok(Background::Environment(e)),
            (None, None) if self.bg_map.is_some() => {
                let (m, p) = self.bg_map.as_ref().expect("checked");
                eprintln!(
                    "envlight: note: {}: no background photo or environment.map; the background is the sharpest reflection map, {} (blurred: add environment.map for the sharp view, or background.photo)",
                    self.scene.path.display(),
                    p.display()
                );
                Ok(Background::Environment(m))
            }
            (None, None) => bail!(
                "{}: no background photo and no environment map to show behind the objects; add background.photo or environment.map",
                self.scene.path.display()
            ),
        }
    }
}

pub fn load_scene(path: &Path) -> Result<LoadedScene> {
    let scene = SceneFile::load(path)?;
    let placed = scene.instances()?;
    let mut reports = Vec::new();
    let mut instances = Vec::new();
    for (inst, rep) in placed {
        if rep.degenerate_dropped > 0 || rep.normals_repaired > 0 {
            eprintln!(
                "envlight: {}: object '{}': {} degenerate triangles dropped, {} normals repaired",
                path.display(),
                inst.name,
                rep.degenerate_dropped,
                rep.normals_repaired
            );
        }
        reports.push((inst.name.clone(), rep));
        instances.push(inst);
    }
    let world = World::new(instances);
    let e = &scene.environment;
    let env = match &e.map {
        Some(p) => {
            let layout = match e.layout.as_deref() {
                None => None,
                Some(s) => Some(envlight_core::Layout::parse(s).with_context(|| {
                    format!(
                        "{}: environment.layout '{s}' is not angular, equirect or cube",
                        path.display()
                    )
                })?),
            };
            let opts = envlight_core::io::ReadOptions {
                layout,
                ..Default::default()
            };
            let p = scene.resolve(p);
            let l = envlight_core::io::read_map(&p, &opts)?;
            for w in &l.warnings {
                crate::warn_once(w);
            }
            crate::note_invalid(&p, &l.invalid);
            Some(l.map)
        }
        None => None,
    };
    let maps = match (&e.maps, &env) {
        (Some(dir), _) => Some(read_maps_dir(&scene.resolve(dir), &world.shininess)?),
        (None, Some(_)) => None,
        (None, None) => unreachable!("validated"),
    };
    let photo = match &scene.background.photo {
        Some(p) => {
            let p = scene.resolve(p);
            let (w, h, d, st) = envlight_core::io::read_image(&p, &Default::default())?;
            crate::note_invalid(&p, &st);
            Some((w, h, d))
        }
        None => None,
    };
    let bg_map = match (&photo, &env, &e.maps) {
        (None, None, Some(dir)) => {
            let dir = scene.resolve(dir);
            let (m, f) = sharpest_map(&dir)?;
            Some((m, dir.join(f)))
        }
        _ => None,
    };
    Ok(LoadedScene {
        scene,
        world,
        env,
        maps,
        photo,
        bg_map,
        reports,
    })
}

/// Tone maps linear pixels with `stats` setting the key (Reinhard 2002) → sRGB8.
pub fn tone(tm: &Reinhard, px: &[[f32; 3]], stats: &[[f32; 3]]) -> Vec<u8> {
    to_srgb8(&tm.apply(px, stats))
}

fn display(tm: &Reinhard, px: &[[f32; 3]], stats: &[[f32; 3]]) -> Vec<[f32; 3]> {
    tm.apply(px, stats)
        .into_iter()
        .map(|p| p.map(envlight_core::tonemap::srgb_encode))
        .collect()
}

// ---------------------------------------------------------------------------------------------
// bake-ao

#[derive(Args)]
pub struct BakeArgs {
    /// Scene file (JSON).
    scene: PathBuf,
    /// Output folder (ao.json + per object NAME.ao.exr lightmaps or NAME.ao.json vertex AO).
    #[arg(long)]
    out: PathBuf,
    /// Directions per point (overrides the scene's ao.samples). [default: 256]
    #[arg(long)]
    samples: Option<usize>,
    /// Seed (overrides the scene's ao.seed). [default: 1]
    #[arg(long)]
    seed: Option<u64>,
    /// Lightmap size (overrides the scene's ao.lightmap_size). [default: 256]
    #[arg(long)]
    lightmap_size: Option<usize>,
    /// Occlusion distance in scene units (overrides the scene's ao.max_distance). [default: the
    /// scene's size]
    #[arg(long)]
    max_distance: Option<f32>,
    /// Replace the output folder.
    #[arg(long)]
    force: bool,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

fn ao_settings(
    mut s: AoSettings,
    samples: Option<usize>,
    seed: Option<u64>,
    lm: Option<usize>,
    md: Option<f32>,
) -> AoSettings {
    if let Some(v) = samples {
        s.samples = v;
    }
    if let Some(v) = seed {
        s.seed = v;
    }
    if let Some(v) = lm {
        s.lightmap_size = v;
    }
    if md.is_some() {
        s.max_distance = md;
    }
    s
}

pub fn cmd_bake(a: BakeArgs) -> Result<()> {
    let dir = OutDir::create(&a.out, a.force, &crate::outdir::AO)?;
    let scene = SceneFile::load(&a.scene)?;
    let world = World::new(scene.instances()?.into_iter().map(|(i, _)| i).collect());
    let s = ao_settings(scene.ao, a.samples, a.seed, a.lightmap_size, a.max_distance);
    let ao = bake_ao(&world, &s, a.quiet)?;
    let mut objects = Vec::new();
    for (k, inst) in world.instances.iter().enumerate() {
        let (pts, mean_se, max_se) = ao.noise[k];
        let mut entry = serde_json::json!({
            "name": inst.name, "real": inst.real, "points": pts,
            "std_error_mean": mean_se, "std_error_max": max_se,
        });
        match &ao.data[k] {
            AoData::Vertex(v) => {
                let f = format!("{}.ao.json", inst.name);
                dir.write(
                    &f,
                    serde_json::to_string(&serde_json::json!({ "vertices": v.len(), "ao": v }))?
                        .as_bytes(),
                )?;
                entry["kind"] = "vertex".into();
                entry["file"] = f.into();
            }
            AoData::Lightmap {
                size,
                ao: lm,
                ao_real,
            } => {
                let grey = |v: &[f32]| v.iter().map(|&x| [x; 3]).collect::<Vec<_>>();
                let f = format!("{}.ao.exr", inst.name);
                dir.write(
                    &f,
                    &encode_exr_rgb(*size, *size, &grey(lm), ExrPrecision::F32, None)
                        .map_err(anyhow::Error::msg)?,
                )?;
                entry["kind"] = "lightmap".into();
                entry["file"] = f.into();
                entry["size"] = (*size).into();
                if let Some(r) = ao_real {
                    let fr = format!("{}.ao_real.exr", inst.name);
                    dir.write(
                        &fr,
                        &encode_exr_rgb(*size, *size, &grey(r), ExrPrecision::F32, None)
                            .map_err(anyhow::Error::msg)?,
                    )?;
                    let ratio: Vec<f32> = lm
                        .iter()
                        .zip(r)
                        .map(|(&a, &b)| {
                            if b <= 1e-3 {
                                1.0
                            } else {
                                (a / b).clamp(0.0, 1.0)
                            }
                        })
                        .collect();
                    let fs = format!("{}.shadow.exr", inst.name);
                    dir.write(
                        &fs,
                        &encode_exr_rgb(*size, *size, &grey(&ratio), ExrPrecision::F32, None)
                            .map_err(anyhow::Error::msg)?,
                    )?;
                    let png = to_srgb8(&ratio.iter().map(|&x| [x; 3]).collect::<Vec<_>>());
                    dir.write(
                        &format!("{}.shadow.png", inst.name),
                        &encode_png_rgb8(*size, *size, &png).map_err(anyhow::Error::msg)?,
                    )?;
                    entry["ao_real_file"] = fr.into();
                    entry["shadow_file"] = fs.into();
                }
            }
        }
        println!(
            "{:>12}: {} {} points, {} directions each, std. error mean {:.4} / max {:.4}",
            inst.name,
            match ao.data[k] {
                AoData::Vertex(_) => "per-vertex",
                AoData::Lightmap { .. } => "lightmap",
            },
            pts,
            ao.samples,
            mean_se,
            max_se
        );
        objects.push(entry);
    }
    let json = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "scene": a.scene.display().to_string(),
        "samples": ao.samples, "max_distance": ao.max_distance, "seed": s.seed,
        "lightmap_size": s.lightmap_size, "seconds": ao.seconds, "objects": objects,
        "definition": "A = fraction of cosine-weighted directions with no occluder within max_distance; shadow = A / A_real (real proxies)",
    });
    dir.write("ao.json", serde_json::to_string_pretty(&json)?.as_bytes())?;
    let path = dir.commit()?;
    println!(
        "{}: AO of {} objects in {:.2} s ({} triangles, {} directions per point, max distance {:.3})",
        path.display(),
        world.instances.len(),
        ao.seconds,
        world.accel.triangles(),
        ao.samples,
        ao.max_distance
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// render

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum MethodArg {
    /// The paper's exact reflection maps.
    Ours,
    /// MIP-mapped reflection maps (the common approach).
    Mip,
    /// Path-traced reference.
    Path,
}

#[derive(Args)]
pub struct RenderArgs {
    /// Scene file (JSON).
    scene: PathBuf,
    /// Output PNG (tone-mapped); the linear EXR is written beside it (same name, .exr).
    #[arg(long)]
    out: PathBuf,
    /// Which lighting.
    #[arg(long, value_enum, default_value_t = MethodArg::Ours)]
    method: MethodArg,
    /// Override the camera's width (height follows the aspect unless given).
    #[arg(long)]
    width: Option<usize>,
    /// Override the camera's height.
    #[arg(long)]
    height: Option<usize>,
    /// k×k samples per pixel (map renderers). [default: the scene's render.aa, else 2]
    #[arg(long)]
    aa: Option<usize>,
    /// AO directions per point (overrides the scene's ao.samples). [default: 256]
    #[arg(long)]
    ao_samples: Option<usize>,
    /// --method ours: extract the environment's dominant lights (sun, lamps) and add them as
    /// shadowed direct light (soft shadows from the light's area, also on the real proxies).
    #[arg(long)]
    lights: bool,
    /// Sample directions per extracted light (shadow rays, shared by a pixel's k×k rays).
    #[arg(long, default_value_t = 64)]
    light_samples: usize,
    /// Path tracer: target mean relative noise (standard error) over object pixels.
    #[arg(long, default_value_t = 0.01)]
    noise: f32,
    /// Path tracer: cap on samples per pixel.
    #[arg(long, default_value_t = 4096)]
    max_spp: usize,
    /// Overwrite existing outputs.
    #[arg(long)]
    force: bool,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

pub fn cmd_render(a: RenderArgs) -> Result<()> {
    let png = a.out.clone();
    let ext = png
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ext != "png" {
        bail!(
            "{}: --out must name a .png (the linear .exr is written beside it)",
            png.display()
        );
    }
    let exr = png.with_extension("exr");
    for p in [&png, &exr] {
        crate::outdir::check_file_target(p, a.force)?;
    }
    let t0 = Instant::now();
    let mut ls = load_scene(&a.scene)?;
    let cam = ls
        .scene
        .camera()
        .sized(a.width, a.height)
        .map_err(|e| anyhow::anyhow!(e))?;
    if !a.quiet {
        for (name, r) in &ls.reports {
            eprintln!(
                "envlight: {name}: {} vertices, {} triangles{}{}",
                r.vertices,
                r.triangles,
                if r.normals_computed {
                    ", normals computed"
                } else {
                    ""
                },
                if r.has_lightmap_uv {
                    ", lightmap UVs"
                } else {
                    ", per-vertex AO"
                }
            );
        }
    }
    let tm = Reinhard {
        key: ls.scene.tonemap.key,
        white: ls.scene.tonemap.white,
    };
    let (img, what) = match a.method {
        MethodArg::Ours | MethodArg::Mip => {
            let s = ao_settings(ls.scene.ao, a.ao_samples, None, None, None);
            let ao = bake_ao(&ls.world, &s, a.quiet)?;
            let rs = RenderSettings {
                aa: a.aa.unwrap_or(ls.scene.render.aa),
                seed: ls.scene.render.seed,
            };
            if !a.lights && a.method == MethodArg::Ours {
                // Convolved before the timer, as when the maps come from a folder.
                ls.maps(a.quiet)?;
            }
            let t = Instant::now();
            let mut t_lights = None;
            let lit = if a.lights && a.method == MethodArg::Ours {
                let env = ls.env.as_ref().with_context(|| {
                    format!(
                        "{}: --lights needs environment.map (the lights are found in it)",
                        a.scene.display()
                    )
                })?;
                let size = ls.scene.environment.size.unwrap_or(64);
                let r = lights_for(env, &ls.world.shininess, size, a.light_samples, a.quiet)?;
                if !a.quiet {
                    match &r {
                        Some((_, dl, ex)) => {
                            crate::lights::print_lights(ex);
                            eprintln!(
                                "envlight: {} light(s), {} shadow directions; {}",
                                ex.lights.len(),
                                dl.samples.len(),
                                ex.report.stop
                            );
                        }
                        None => eprintln!(
                            "envlight: no dominant light found: rendering with the maps alone"
                        ),
                    }
                }
                t_lights = Some(t.elapsed().as_secs_f64());
                r
            } else {
                if a.lights {
                    bail!("--lights works with --method ours");
                }
                None
            };
            if lit.is_none() && a.method == MethodArg::Ours {
                // --lights found none: the map's own maps.
                ls.maps(a.quiet)?;
            }
            let bg = ls.background()?;
            let img = if let Some((maps, dl, _)) = &lit {
                render_image_lit(&ls.world, &cam, maps, dl, &ao, &bg, &rs, a.quiet)?
            } else if a.method == MethodArg::Ours {
                let maps = ls.maps.as_ref().expect("made above");
                render_image(&ls.world, &cam, maps, &ao, &bg, &rs, a.quiet)?
            } else {
                let env = ls.env.as_ref().with_context(|| {
                    format!(
                        "{}: the MIP baseline needs environment.map",
                        a.scene.display()
                    )
                })?;
                let mip = MipMaps::new(env, 128, &ls.world.shininess);
                render_image(&ls.world, &cam, &mip, &ao, &bg, &rs, a.quiet)?
            };
            (
                img,
                format!(
                    "{}×{} spp, render {:.2} s{}, AO {:.2} s",
                    rs.aa,
                    rs.aa,
                    t.elapsed().as_secs_f64(),
                    match t_lights {
                        // The lights' extraction and remainder maps, apart from the shading.
                        Some(l) => format!(
                            " (lights: extraction + remainder maps {l:.2} s, shading {:.2} s)",
                            t.elapsed().as_secs_f64() - l
                        ),
                        None => String::new(),
                    },
                    ao.seconds
                ),
            )
        }
        MethodArg::Path => {
            let env = ls.env.as_ref().with_context(|| {
                format!(
                    "{}: the path tracer needs environment.map",
                    a.scene.display()
                )
            })?;
            if ls.photo.is_some() {
                eprintln!("envlight: note: the path tracer renders the whole scene (real proxies shaded with their materials); the background photo is not used");
            }
            let s = PtSettings {
                target_noise: a.noise,
                max_spp: a.max_spp.max(1),
                ..Default::default()
            };
            let pt = path_trace_image(&ls.world, &cam, env, &s, a.quiet)?;
            let what = format!(
                "{} spp, noise {:.2} %, {:.1} s",
                pt.spp,
                100.0 * pt.noise,
                pt.seconds
            );
            (pt.image, what)
        }
    };
    let rgb = tone(&tm, &img.data, &img.data);
    write_atomic(
        &png,
        &encode_png_rgb8(img.width, img.height, &rgb).map_err(anyhow::Error::msg)?,
        a.force,
    )?;
    write_atomic(
        &exr,
        &encode_exr_rgb(img.width, img.height, &img.data, ExrPrecision::F32, None)
            .map_err(anyhow::Error::msg)?,
        a.force,
    )?;
    println!(
        "{} (+ {}): {}×{} {:?}, {} triangles, {what}; total {:.2} s",
        png.display(),
        exr.file_name().unwrap_or_default().to_string_lossy(),
        img.width,
        img.height,
        a.method,
        ls.world.accel.triangles(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// compare (Fig. 4)

#[derive(Args)]
pub struct CompareArgs {
    /// HDRIs: names of bundled fixtures (sky, esplanade, studio, hall, venice) or paths, comma-separated.
    #[arg(long, default_value = "sky,esplanade,studio,hall,venice")]
    hdri: String,
    /// Output folder.
    #[arg(long, default_value = "envlight-compare")]
    out: PathBuf,
    /// Image width.
    #[arg(long, default_value_t = 400)]
    width: usize,
    /// Image height.
    #[arg(long, default_value_t = 300)]
    height: usize,
    /// Phong shininess of the teapot (Fig. 4: 60).
    #[arg(long, default_value_t = 60.0)]
    shininess: f64,
    /// Path tracer: target mean relative standard error over object pixels.
    #[arg(long, default_value_t = 0.01)]
    noise: f32,
    /// Path tracer: cap on samples per pixel.
    #[arg(long, default_value_t = 2048)]
    max_spp: usize,
    /// Replace the output folder.
    #[arg(long)]
    force: bool,
    /// No progress bars.
    #[arg(long, short)]
    quiet: bool,
}

/// The bundled HDRIs by name.
pub fn bundled_hdri(name: &str) -> Option<&'static [u8]> {
    Some(match name {
        "sky" => include_bytes!("../../../fixtures/hdri/sky.exr"),
        "esplanade" => include_bytes!("../../../fixtures/hdri/esplanade.exr"),
        "studio" => include_bytes!("../../../fixtures/hdri/studio.exr"),
        "hall" => include_bytes!("../../../fixtures/hdri/hall.exr"),
        "venice" => crate::demo::DEFAULT_HDRI,
        _ => return None,
    })
}

fn load_hdri(spec: &str) -> Result<(String, EnvMap)> {
    let opts = envlight_core::io::ReadOptions::default();
    if let Some(b) = bundled_hdri(spec) {
        let l = envlight_core::io::read_map_bytes(
            b,
            Path::new(&format!("embedded:{spec}.exr")),
            &opts,
        )?;
        return Ok((spec.to_string(), l.map));
    }
    let p = Path::new(spec);
    let l = crate::load(p, None)?;
    let stem = p
        .file_stem()
        .map(|s| {
            s.to_string_lossy()
                .replace(|c: char| !c.is_ascii_alphanumeric(), "_")
        })
        .unwrap_or_else(|| "map".into());
    Ok((stem, l.map))
}

/// The Fig. 4 scene: the teapot (15 872 triangles), glossy, seen from slightly above.
pub fn teapot_world(shininess: f64) -> World {
    let (m, _) = envlight_render::scene::teapot();
    let spec = envlight_render::scene::ObjectSpec::fitted(
        "teapot",
        1.0,
        2,
        Material {
            kd: [0.45, 0.32, 0.22],
            ks: [0.45, 0.45, 0.45],
            shininess,
        },
    );
    World::new(vec![envlight_render::scene::place(
        m,
        &spec,
        "teapot".into(),
    )])
}

/// Paste RGB8 tiles into a grid image (all tiles w×h; `None` stays dark grey).
fn grid(
    tiles: &[Option<&[u8]>],
    cols: usize,
    w: usize,
    h: usize,
    gap: usize,
) -> (usize, usize, Vec<u8>) {
    let rows = tiles.len().div_ceil(cols);
    let (gw, gh) = (cols * w + (cols - 1) * gap, rows * h + (rows - 1) * gap);
    let mut out = vec![24u8; gw * gh * 3];
    for (t, tile) in tiles.iter().enumerate() {
        let Some(rgb) = tile else { continue };
        let (cx, cy) = ((t % cols) * (w + gap), (t / cols) * (h + gap));
        for y in 0..h {
            let dst = ((cy + y) * gw + cx) * 3;
            out[dst..dst + 3 * w].copy_from_slice(&rgb[y * w * 3..(y + 1) * w * 3]);
        }
    }
    (gw, gh, out)
}

pub fn cmd_compare(a: CompareArgs) -> Result<()> {
    if !(16..=4096).contains(&a.width) || !(16..=4096).contains(&a.height) {
        bail!("--width/--height must be 16…4096");
    }
    let specs: Vec<&str> = a
        .hdri
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    if specs.is_empty() {
        bail!("--hdri lists no maps");
    }
    let dir = OutDir::create(&a.out, a.force, &crate::outdir::COMPARE)?;
    let hdris = specs
        .iter()
        .map(|s| load_hdri(s))
        .collect::<Result<Vec<_>>>()?;
    let world = teapot_world(a.shininess);
    let cam = Camera::look_at(
        a.width,
        a.height,
        26.0,
        Vec3::new(0.0, -2.3, 0.95),
        Vec3::new(0.0, 0.0, 0.31),
        Vec3::Z,
    );
    let ao = bake_ao(
        &world,
        &AoSettings {
            samples: 256,
            ..Default::default()
        },
        a.quiet,
    )?;
    let tm = Reinhard::default();
    let mut rows = Vec::new();
    println!(
        "Fig. 4 as numbers: teapot ({} triangles), s = {}, {}×{}; errors against the path-traced reference on object pixels",
        world.accel.triangles(),
        a.shininess,
        a.width,
        a.height
    );
    println!("| HDRI | ours rel. RMSE | ours + lights rel. RMSE | MIP rel. RMSE | ours sRGB RMSE | ours + lights sRGB RMSE | MIP sRGB RMSE | ours SSIM | ours + lights SSIM | MIP SSIM | lights | reference spp (noise) | closer |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut all_ours_closer = true;
    let mut ablation = Vec::new();
    for (name, env) in &hdris {
        let maps = maps_for(env, &world.shininess, 64, a.quiet)?;
        let mip = MipMaps::new(env, 128, &world.shininess);
        let bg = Background::Environment(env);
        let rs = RenderSettings { aa: 4, seed: 1 };
        let ours = render_image(&world, &cam, &maps, &ao, &bg, &rs, a.quiet)?;
        let mipimg = render_image(&world, &cam, &mip, &ao, &bg, &rs, a.quiet)?;
        // Ours + lights: the remainder's maps plus the extracted lights' shadowed direct light
        // (identical to ours when the map has no dominant light).
        let lit = lights_for(env, &world.shininess, 64, 64, a.quiet)?;
        let n_lights = lit.as_ref().map_or(0, |l| l.2.lights.len());
        let ours_l = match &lit {
            Some((m, dl, _)) => render_image_lit(&world, &cam, m, dl, &ao, &bg, &rs, a.quiet)?,
            None => ours.clone(),
        };
        // Ablation: ours with the mirror-ray rule alone (the map's own maps, no lights), to tell
        // what the lights add from what the one bounce of self-reflection adds.
        let ours_mirror = render_image_lit(
            &world,
            &cam,
            &maps,
            &DirectLights::none(),
            &ao,
            &bg,
            &rs,
            a.quiet,
        )?;
        let pt = path_trace_image(
            &world,
            &cam,
            env,
            &PtSettings {
                target_noise: a.noise,
                max_spp: a.max_spp,
                ..Default::default()
            },
            a.quiet,
        )?;
        let mask: Vec<bool> = (0..a.width * a.height)
            .map(|k| ours.coverage[k] >= 1.0 && pt.image.coverage[k] >= 1.0)
            .collect();
        let stats = &pt.image.data;
        let d_ours_l = display(&tm, &ours_l.data, stats);
        let (d_ours, d_mip, d_ref) = (
            display(&tm, &ours.data, stats),
            display(&tm, &mipimg.data, stats),
            display(&tm, &pt.image.data, stats),
        );
        let m = |img: &Image, d: &[[f32; 3]]| {
            (
                envlight_render::metrics::relative_rmse(&img.data, &pt.image.data, &mask),
                envlight_render::metrics::rmse(d, &d_ref, &mask),
                envlight_render::metrics::ssim(d, &d_ref, a.width, a.height, &mask),
            )
        };
        let (o, mp) = (m(&ours, &d_ours), m(&mipimg, &d_mip));
        let ol = m(&ours_l, &d_ours_l);
        let om = m(&ours_mirror, &display(&tm, &ours_mirror.data, stats));
        ablation.push(format!(
            "| {name} | {:.2} % | {:.2} % | {:.2} % | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            100.0 * o.0,
            100.0 * om.0,
            100.0 * ol.0,
            o.1,
            om.1,
            ol.1,
            o.2,
            om.2,
            ol.2
        ));
        let closer = o.0 < mp.0 && o.1 < mp.1 && o.2 > mp.2;
        all_ours_closer &= closer;
        println!(
            "| {name} | {:.2} % | {:.2} % | {:.2} % | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {n_lights} | {} ({:.2} %) | {} |",
            100.0 * o.0,
            100.0 * ol.0,
            100.0 * mp.0,
            o.1,
            ol.1,
            mp.1,
            o.2,
            ol.2,
            mp.2,
            pt.spp,
            100.0 * pt.noise,
            if closer { "ours" } else { "NOT ours" }
        );
        // Images.
        let to8 = |d: &[[f32; 3]]| -> Vec<u8> {
            d.iter()
                .flat_map(|p| p.map(|c| (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
                .collect()
        };
        let (r_ours, r_mip, r_ref) = (to8(&d_ours), to8(&d_mip), to8(&d_ref));
        let gain = 5.0;
        let diff_o = to8(&envlight_render::metrics::difference_image(
            &d_ours, &d_ref, gain,
        ));
        let diff_m = to8(&envlight_render::metrics::difference_image(
            &d_mip, &d_ref, gain,
        ));
        let r_ours_l = to8(&d_ours_l);
        let diff_ol = to8(&envlight_render::metrics::difference_image(
            &d_ours_l, &d_ref, gain,
        ));
        // Bottom row of Fig. 4: the s-map of ours and of MIP, as equirect views.
        let (mw, mh) = (a.width, a.width / 2);
        let eq = MapShape::equirect(mh);
        let ours_map =
            maps.specular[0]
                .map
                .resample(eq, Some(2), Default::default(), Default::default());
        let mip_map = mip.as_map(eq, mip.specular_lod[0]);
        let mstats: Vec<[f32; 3]> = ours_map.data().to_vec();
        let map_o = tone(&tm, ours_map.data(), &mstats);
        let map_m = tone(&tm, mip_map.data(), &mstats);
        let (gw, gh, fig) = grid(
            &[
                Some(&r_ours),
                Some(&r_ours_l),
                Some(&r_mip),
                Some(&r_ref),
                Some(&diff_o),
                Some(&diff_ol),
                Some(&diff_m),
                None,
            ],
            4,
            a.width,
            a.height,
            6,
        );
        let (mgw, mgh, maps_fig) = grid(&[Some(&map_o), Some(&map_m)], 2, mw, mh, 6);
        let sub = |f: &str| format!("{name}_{f}");
        for (f, w, h, rgb) in [
            ("ours.png", a.width, a.height, &r_ours),
            ("mip.png", a.width, a.height, &r_mip),
            ("reference.png", a.width, a.height, &r_ref),
            ("diff_ours.png", a.width, a.height, &diff_o),
            ("diff_mip.png", a.width, a.height, &diff_m),
            ("ours_lights.png", a.width, a.height, &r_ours_l),
            ("diff_ours_lights.png", a.width, a.height, &diff_ol),
            ("figure.png", gw, gh, &fig),
            ("maps.png", mgw, mgh, &maps_fig),
        ] {
            dir.write(
                &sub(f),
                &encode_png_rgb8(w, h, rgb).map_err(anyhow::Error::msg)?,
            )?;
        }
        for (f, img) in [
            ("ours.exr", &ours),
            ("mip.exr", &mipimg),
            ("ours_lights.exr", &ours_l),
            ("reference.exr", &pt.image),
        ] {
            dir.write(
                &sub(f),
                &encode_exr_rgb(img.width, img.height, &img.data, ExrPrecision::F32, None)
                    .map_err(anyhow::Error::msg)?,
            )?;
        }
        rows.push(serde_json::json!({
            "hdri": name,
            "ours": { "relative_rmse": o.0, "srgb_rmse": o.1, "ssim": o.2 },
            "ours_lights": { "relative_rmse": ol.0, "srgb_rmse": ol.1, "ssim": ol.2, "lights": n_lights },
            "ours_mirror_only": { "relative_rmse": om.0, "srgb_rmse": om.1, "ssim": om.2 },
            "mip": { "relative_rmse": mp.0, "srgb_rmse": mp.1, "ssim": mp.2, "irradiance_lod": mip.irradiance_lod, "specular_lod": mip.specular_lod[0] },
            "reference": { "spp": pt.spp, "noise": pt.noise, "seconds": pt.seconds },
            "object_pixels": mask.iter().filter(|&&m| m).count(),
            "ours_closer": closer,
        }));
    }
    let json = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "scene": { "object": "Utah teapot, 2× subdivided", "triangles": world.accel.triangles(),
                    "material": world.instances[0].material, "width": a.width, "height": a.height },
        "metrics": "relative_rmse: linear RMSE / mean reference luminance; srgb_rmse and ssim on Reinhard-tone-mapped sRGB (key from the reference); object pixels only",
        "rows": rows,
    });
    dir.write(
        "compare.json",
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    println!(
        "Ablation: ours | ours + the mirror-ray rule alone (no lights) | ours + lights (which includes it)"
    );
    println!("| HDRI | ours rel. RMSE | mirror only rel. RMSE | ours + lights rel. RMSE | ours sRGB RMSE | mirror only sRGB RMSE | ours + lights sRGB RMSE | ours SSIM | mirror only SSIM | ours + lights SSIM |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for l in &ablation {
        println!("{l}");
    }
    let path = dir.commit()?;
    println!(
        "{}: <hdri>_figure.png (ours | ours + lights | MIP | reference / |ours − ref| | |ours + lights − ref| | |MIP − ref| ×5), <hdri>_maps.png (Es_{} ours | MIP); {}",
        path.display(),
        envlight_core::lobe::fmt_shininess(a.shininess),
        if all_ours_closer { "ours is closer to the reference on every map" } else { "ours is NOT closer on every map" }
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// bench-render (Table 2)

#[derive(Args)]
pub struct BenchRenderArgs {
    /// Dragon mesh (default: the bundled Stanford dragon, res2, 202 520 triangles).
    #[arg(long)]
    dragon: Option<PathBuf>,
    /// Frame width.
    #[arg(long, default_value_t = 1920)]
    width: usize,
    /// Frame height.
    #[arg(long, default_value_t = 1080)]
    height: usize,
    /// Frames timed per model.
    #[arg(long, default_value_t = 5)]
    frames: usize,
    /// AO directions per point for the bake timing.
    #[arg(long, default_value_t = 64)]
    ao_samples: usize,
}

/// Paper Table 2 (NVIDIA Shield, Full HD): model, triangles, frames per second.
const PAPER_TABLE2: [(&str, usize, f64); 3] = [
    ("cup", 25_600, 29.0),
    ("teapot", 15_704, 30.0),
    ("dragon", 229_236, 13.0),
];

pub const DRAGON_PLY_GZ: &[u8] = include_bytes!("../../../fixtures/meshes/dragon_vrip_res2.ply.gz");

pub fn cmd_bench_render(a: BenchRenderArgs) -> Result<()> {
    let dragon = match &a.dragon {
        Some(p) => envlight_render::meshio::load_mesh(p)?.0,
        None => {
            envlight_render::meshio::load_ply_bytes(
                Path::new("embedded:fixtures/meshes/dragon_vrip_res2.ply.gz"),
                DRAGON_PLY_GZ,
            )?
            .0
        }
    };
    let env = envlight_core::io::read_map_bytes(
        crate::demo::DEFAULT_HDRI,
        Path::new("embedded:venice.exr"),
        &Default::default(),
    )?
    .map;
    let models: Vec<(&str, Mesh)> = vec![
        ("cup", Mesh::cup(envlight_render::mesh::CUP_SEGMENTS)),
        ("teapot", envlight_render::scene::teapot().0.subdivided(2)),
        ("dragon", dragon),
    ];
    let maps = maps_for(&env, &[60.0, 20.0], 64, true)?;
    println!(
        "Table 2 on this machine: {} ({} threads), {}×{}, one map-shaded sample per pixel (the paper's rasteriser shades one fragment per pixel); object on a real proxy table",
        crate::bench::cpu_name(),
        envlight_convolve::threads(),
        a.width,
        a.height
    );
    println!("| model | triangles | BVH build | AO bake ({} dirs, per vertex + table lightmap) | render 1 spp | fps | render 2×2 spp | path tracer, 1 spp pass | paper fps (Tegra K1) |", a.ao_samples);
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, mesh) in models {
        let spec = envlight_render::scene::ObjectSpec {
            y_up: name == "dragon" && a.dragon.is_none(),
            ..envlight_render::scene::ObjectSpec::fitted(
                name,
                0.5,
                0,
                Material {
                    kd: [0.5, 0.45, 0.4],
                    ks: [0.4; 3],
                    shininess: 60.0,
                },
            )
        };
        let obj = envlight_render::scene::place(mesh, &spec, name.into());
        let tris = obj.mesh.indices.len();
        let table = Instance {
            name: "table".into(),
            mesh: Mesh::cuboid(Vec3::new(1.6, 1.0, 0.04), false, 1).transformed(
                &glam::Affine3A::from_translation(Vec3::new(0.0, 0.0, -0.02)),
            ),
            material: Material {
                kd: [0.5, 0.4, 0.3],
                ks: [0.05; 3],
                shininess: 20.0,
            },
            real: true,
            lobe: 0,
        };
        let t = Instant::now();
        let world = World::new(vec![obj, table]);
        let t_bvh = t.elapsed().as_secs_f64();
        let ao = bake(
            &world,
            &AoSettings {
                samples: a.ao_samples,
                lightmap_size: 256,
                ..Default::default()
            },
            &|_, _| {},
            &CANCEL,
        )?;
        let cam = Camera::look_at(
            a.width,
            a.height,
            40.0,
            Vec3::new(0.0, -1.2, 0.55),
            Vec3::new(0.0, 0.0, 0.15),
            Vec3::Z,
        );
        let bg = Background::Environment(&env);
        let time_render = |aa: usize| -> Result<f64> {
            let mut best = f64::INFINITY;
            for f in 0..a.frames.max(1) {
                let t = Instant::now();
                render(
                    &world,
                    &cam,
                    &maps,
                    &ao,
                    &bg,
                    &RenderSettings { aa, seed: f as u64 },
                    &|_, _| {},
                    &CANCEL,
                )
                .ok_or_else(|| anyhow::anyhow!("cancelled"))?;
                best = best.min(t.elapsed().as_secs_f64());
            }
            Ok(best)
        };
        let r1 = time_render(1)?;
        let r2 = time_render(2)?;
        let pt = path_trace(
            &world,
            &cam,
            &env,
            &PtSettings {
                batch: 1,
                max_spp: 1,
                ..Default::default()
            },
            &|_, _, _| {},
            &CANCEL,
        )
        .ok_or_else(|| anyhow::anyhow!("cancelled"))?;
        let paper = PAPER_TABLE2
            .iter()
            .find(|p| p.0 == name)
            .map(|p| format!("{} fps ({} tris)", p.2, p.1))
            .unwrap_or_default();
        println!(
            "| {name} | {tris} | {:.3} s | {:.2} s | {:.1} ms | {:.1} | {:.1} ms | {:.2} s | {paper} |",
            t_bvh,
            ao.seconds,
            1e3 * r1,
            1.0 / r1,
            1e3 * r2,
            pt.seconds
        );
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The default job's AR picture.

/// Renders the AR picture of the default job: a teapot on a real proxy table, lit by `maps`
/// (which must include s = 60 and 20), with its contact shadow; returns (png, exr, summary).
pub fn ar_picture(
    env: &EnvMap,
    maps: &ReflectionMaps,
    quiet: bool,
) -> Result<(Vec<u8>, Vec<u8>, String)> {
    let (m, _) = envlight_render::scene::teapot();
    let spec = envlight_render::scene::ObjectSpec {
        transform: envlight_render::scene::TransformSpec {
            translate: [0.0, 0.05, 0.0],
            rotate_deg: [0.0, 0.0, -25.0],
            scale: 1.0,
        },
        ..envlight_render::scene::ObjectSpec::fitted(
            "teapot",
            0.42,
            2,
            Material {
                kd: [0.55, 0.12, 0.08],
                ks: [0.35; 3],
                shininess: 60.0,
            },
        )
    };
    let teapot = envlight_render::scene::place(m, &spec, "teapot".into());
    let table = Instance {
        name: "table".into(),
        mesh: Mesh::cuboid(Vec3::new(1.8, 1.1, 0.05), false, 1).transformed(
            &glam::Affine3A::from_translation(Vec3::new(0.0, 0.1, -0.025)),
        ),
        material: Material {
            kd: [0.46, 0.28, 0.14],
            ks: [0.03; 3],
            shininess: 20.0,
        },
        real: true,
        lobe: 0,
    };
    let world = World::new(vec![teapot, table]);
    let lighting =
        select_lobes(maps, &world.shininess).context("the demo's maps lack s = 60 or s = 20")?;
    let ao = bake_ao(
        &world,
        &AoSettings {
            samples: 256,
            lightmap_size: 256,
            max_distance: Some(0.5),
            seed: 1,
        },
        quiet,
    )?;
    let cam = Camera::look_at(
        1920,
        1080,
        34.0,
        Vec3::new(0.2, -1.05, 0.48),
        Vec3::new(0.0, 0.05, 0.14),
        Vec3::Z,
    );
    let t = Instant::now();
    let img = render_image(
        &world,
        &cam,
        &lighting,
        &ao,
        &Background::Environment(env),
        &RenderSettings { aa: 2, seed: 1 },
        quiet,
    )?;
    let secs = t.elapsed().as_secs_f64();
    let rgb = tone(&Reinhard::default(), &img.data, &img.data);
    let png = encode_png_rgb8(img.width, img.height, &rgb).map_err(anyhow::Error::msg)?;
    let exr = encode_exr_rgb(img.width, img.height, &img.data, ExrPrecision::F32, None)
        .map_err(anyhow::Error::msg)?;
    let summary = format!(
        "AR picture: teapot ({} triangles) on a real proxy table, 1920×1080, 2×2 samples, rendered in {:.2} s; AO baked in {:.2} s ({} directions, std. error mean {:.4})",
        world.instances[0].mesh.indices.len(),
        secs,
        ao.seconds,
        ao.samples,
        ao.noise[0].1
    );
    Ok((png, exr, summary))
}
