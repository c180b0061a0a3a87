//! `envlight export-scene SCENE.json --out scene.glb` (issue 17, part 4): the scene's virtual objects
//! as glTF 2.0 (binary), their materials mapped to PBR metallic-roughness, the baked AO as the glTF
//! occlusion texture (lightmap UV set → `TEXCOORD_1`) or per vertex (`COLOR_0`), the scene camera,
//! and the environment for engines written next to it in `scene.env/` by the existing exporters'
//! code paths (`envlight convolve --ggx … --format ktx2`, `… --shininess … --format ktx2`,
//! `envlight export --sh three`, or `envlight export MAPS --format ktx2` for a `maps` folder).
//!
//! Frame: glTF is y-up; positions, normals and the camera are written as glTF (x, y, z) =
//! envlight (x, z, −y), the frame of the KTX2 cubes and the SH probe, so the files fit together
//! without a node rotation. three.js samples every CubeTexture mirrored in x (it premultiplies
//! envMapRotation by diag(−1, 1, 1)); `--cube-frame three` writes the cubes mirrored to match, with
//! `envlight:frame` saying so (web/tests/ktx2_three.mjs shows both).
//!
//! Material mapping (envlight's Lo = kd·AO·Ed(n) + ks·Es_s(ωr) → glTF):
//! * `baseColorFactor` = kd, `metallicFactor` = 0 (a dielectric: the base colour is the diffuse
//!   albedo only);
//! * `roughnessFactor` = the perceptual roughness r whose GGX split-sum prefilter lobe
//!   D_α(h)·(r·ω) (α = r², N = V = R, what the viewers' mip levels hold) has the same half-width at
//!   half maximum as envlight's Phong lobe cos^s(r·ω) ([`roughness_for_shininess`]). The "usual"
//!   s = 2/α² − 2 relates *Blinn*-Phong exponents (half-vector lobes) to Beckmann α; envlight's lobe
//!   is about the reflection vector, about 4× narrower in exponent, so that formula would make every
//!   material about twice as blurry. Both numbers are kept in the material's `extras`;
//! * specular: `KHR_materials_specular` with `specularColorFactor` = ks / 0.04 and `specularFactor`
//!   = 1, so that the dielectric F0 = 0.04·specularColor (IOR 1.5) equals ks at normal incidence.
//!   What does not map: glTF's Fresnel rises to 1 at grazing angles and weights the diffuse by
//!   1 − F; envlight has no Fresnel term. Viewers without the extension show F0 = 0.04;
//! * AO: objects with a lightmap UV set (boxes, planes, glTF meshes with `TEXCOORD_1`) get their
//!   baked lightmap as `occlusionTexture` (8-bit PNG, R = G = B = A, linear, clamp-to-edge,
//!   bilinear, no mips: the lightmap's charts would bleed) on `TEXCOORD_1` (`TEXCOORD_0` holds the
//!   same UVs: glTF wants the sets numbered from 0; nothing samples it); glTF applies occlusion
//!   to the indirect light, which is envlight's kd·AO·Ed only where a viewer keeps it off the
//!   specular (three.js does for non-physical materials; glTF's spec leaves it open). Objects without
//!   (teapot, sphere, cup, meshes without a second UV set) get their per-vertex AO as `COLOR_0`
//!   (VEC3 float), which glTF multiplies into the base colour: exactly kd·AO on the diffuse term.
//!   Real proxies are not exported (they are the real scene), but they occluded during the bake.

use crate::outdir::{check_file_target, OutDir};
use anyhow::{Context, Result};
use clap::{Args, FromArgMatches};
use envlight_core::Lobe;
use envlight_render::ao::{AoData, AoSettings};
use envlight_render::scene::SceneFile;
use envlight_render::{Camera, Instance, World};
use gj::validation::Checked::Valid;
use glam::{Mat3, Quat, Vec3};
use gltf::json as gj;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// `envlight export-scene`.
#[derive(Args)]
pub struct ExportSceneArgs {
    /// Scene file (JSON, as for `envlight render`).
    scene: PathBuf,
    /// Output .glb; the environment goes into the folder beside it named after it (scene.env/).
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing .glb and environment folder.
    #[arg(long)]
    force: bool,
    /// Face size of level 0 of the specular KTX2 cubes (later levels halve it).
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// GGX roughness levels of specular_ggx.ktx2 (as `convolve --ggx`; glTF-Sample-Viewer's
    /// lod = roughness·(levels − 1) mapping by default).
    #[arg(long, default_value = "gltf:6")]
    ggx: String,
    /// Face size of irradiance.ktx2.
    #[arg(long, default_value_t = 32)]
    irradiance_size: usize,
    /// Nodes per input pixel side of the convolutions (as `convolve --supersample`): what the
    /// aliasing warning of a small or sharp map asks for.
    #[arg(long, default_value_t = 1)]
    supersample: usize,
    /// Half-float KTX2 (R16G16B16A16_SFLOAT) instead of R32G32B32A32_SFLOAT.
    #[arg(long)]
    half: bool,
    /// KTX2 texel format: f32 (default), f16 (= --half) or b10g11r11 (B10G11R11_UFLOAT_PACK32).
    #[arg(long, value_enum)]
    ktx2_format: Option<crate::engine::Ktx2FormatArg>,
    /// AO directions per point (overrides the scene's ao.samples). [default: 256]
    #[arg(long)]
    ao_samples: Option<usize>,
    /// AO lightmap size (overrides the scene's ao.lightmap_size). [default: 256]
    #[arg(long)]
    lightmap_size: Option<usize>,
    /// Texel convention of the KTX2 cubes: vulkan (the frame: the Vulkan/GL cube table read
    /// literally in the right-handed y-up engine frame) or three (mirrored in x: three.js samples
    /// every CubeTexture that is not a render target at (−x, y, z), the table being left-handed).
    #[arg(long, value_enum, default_value = "vulkan")]
    cube_frame: CubeFrame,
    /// No progress bars.
    #[arg(long, short)]
    quiet: bool,
}

/// `--cube-frame`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CubeFrame {
    /// Texel direction c holds envlight's radiance from (c_x, −c_z, c_y).
    Vulkan,
    /// Texel direction c holds envlight's radiance from (−c_x, −c_z, c_y): three.js samples cube
    /// textures at (−x, y, z), so it shows engine (x, y, z) = envlight (x, z, −y) like the rest.
    Three,
}

/// What `envlight:frame` says of `--cube-frame three` files.
pub const FRAME_THREE: &str =
    "three.js: texel direction c of the Vulkan cube table holds envlight's radiance from direction (-c_x, -c_z, c_y); three.js samples CubeTextures at (-x, y, z), so in its y-up world direction (x, y, z) shows envlight's (x, -z, y)";

/// A KTX2 cube re-indexed mirrored in x (texel c gets texel (−c_x, c_y, c_z)): exact, the mirror
/// maps the cube's texel grid onto itself (±x faces swap, the other faces flip left-right).
pub fn mirror_ktx2_x(bytes: &[u8], frame: &str) -> Result<Vec<u8>, String> {
    let cube = envlight_core::ktx2::decode_cube(bytes)?;
    let levels: Vec<envlight_core::EnvMap> = cube
        .levels
        .iter()
        .map(|m| {
            let s = m.shape();
            let mut out = m.clone();
            for j in 0..s.height {
                for i in 0..s.width {
                    let d = s.pixel_dir(i, j);
                    let (si, sj) = s.nearest_pixel(glam::DVec3::new(-d.x, d.y, d.z));
                    out.data_mut()[j * s.width + i] = m.data()[sj * s.width + si];
                }
            }
            out
        })
        .collect();
    let kv: Vec<(&str, String)> = cube
        .key_values
        .iter()
        .filter(|(k, _)| k != "KTXwriter")
        .map(|(k, v)| {
            let text = String::from_utf8_lossy(v)
                .trim_end_matches('\0')
                .to_string();
            (
                k.as_str(),
                if k == "envlight:frame" {
                    frame.to_string()
                } else {
                    text
                },
            )
        })
        .collect();
    let refs: Vec<&envlight_core::EnvMap> = levels.iter().collect();
    envlight_core::ktx2::encode_cube(&refs, cube.format, &kv)
}

/// What `export-scene` refuses, each naming the file.
#[derive(Debug, thiserror::Error)]
pub enum ExportSceneError {
    /// `--out` is not a .glb.
    #[error("{0}: --out must name a .glb file (binary glTF)")]
    NotGlb(PathBuf),
    /// The output exists and --force was not given.
    #[error("{0}: already exists (pass --force to overwrite)")]
    Exists(PathBuf),
    /// The scene has nothing to export.
    #[error("{0}: the scene has no virtual object to export")]
    Empty(PathBuf),
    /// An object's mesh is too large for 32-bit glTF indices / one buffer.
    #[error("{path}: object '{object}': {what}")]
    Mesh {
        /// The scene file.
        path: PathBuf,
        /// The object.
        object: String,
        /// What is wrong.
        what: String,
    },
}

/// The environment folder that goes with `out` (`scene.glb` → `scene.env`).
pub fn env_dir_for(out: &Path) -> PathBuf {
    out.with_extension("env")
}

/// glTF direction / position of an envlight (+z up) one: (x, z, −y).
pub fn to_gltf(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.z, -v.y)
}

/// The perceptual GGX roughness whose split-sum prefilter lobe D_α(h)·max(0, r·ω) (α = r²,
/// h = (r + ω)/|r + ω|) falls to half its peak at the same angle from r as the Phong lobe
/// cos^s(r·ω) does. 1 where even r = 1 is narrower (s ≤ 1), 0 for a mirror (s = ∞).
pub fn roughness_for_shininess(s: f64) -> f64 {
    if s.is_nan() || s <= 1.0 {
        return 1.0;
    }
    let c = Lobe::Phong { shininess: s }.half_width().cos();
    let ratio = |r: f64| {
        let a = envlight_convolve::ggx::alpha(r);
        envlight_convolve::ggx::ggx_d(a, ((1.0 + c) / 2.0).sqrt()) * c
            / envlight_convolve::ggx::ggx_d(a, 1.0)
    };
    // ratio grows with r (wider lobe): from 0 (mirror) to c ≥ ½ at r = 1 for s ≥ 1.
    let (mut lo, mut hi) = (1e-6f64, 1.0f64);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if ratio(mid) < 0.5 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The "usual" mapping s = 2/α² − 2 (Blinn-Phong ↔ Beckmann), α = r²: kept in extras for
/// comparison.
pub fn roughness_blinn_formula(s: f64) -> f64 {
    (2.0 / (s + 2.0)).sqrt().sqrt().min(1.0)
}

/// Runs one of the CLI's own subcommands' code paths with these arguments.
fn parse_sub<A: Args + FromArgMatches>(name: &'static str, args: &[OsString]) -> Result<A> {
    let cmd = A::augment_args(clap::Command::new(name).no_binary_name(true));
    let m = cmd
        .try_get_matches_from(args)
        .with_context(|| format!("internal: {name} arguments"))?;
    Ok(A::from_arg_matches(&m)?)
}

fn os(v: &[&str]) -> Vec<OsString> {
    v.iter().map(OsString::from).collect()
}

/// The binary buffer being built, 4-byte aligned views.
#[derive(Default)]
struct Bin {
    data: Vec<u8>,
}

impl Bin {
    fn push(
        &mut self,
        root: &mut gj::Root,
        bytes: &[u8],
        target: Option<gj::buffer::Target>,
    ) -> gj::Index<gj::buffer::View> {
        while !self.data.len().is_multiple_of(4) {
            self.data.push(0);
        }
        let offset = self.data.len();
        self.data.extend_from_slice(bytes);
        root.push(gj::buffer::View {
            buffer: gj::Index::new(0),
            byte_length: bytes.len().into(),
            byte_offset: Some(offset.into()),
            byte_stride: None,
            name: None,
            target: target.map(Valid),
            extensions: None,
            extras: Default::default(),
        })
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[allow(clippy::too_many_arguments)]
fn accessor(
    root: &mut gj::Root,
    view: gj::Index<gj::buffer::View>,
    count: usize,
    comp: gj::accessor::ComponentType,
    ty: gj::accessor::Type,
    min: Option<serde_json::Value>,
    max: Option<serde_json::Value>,
) -> gj::Index<gj::Accessor> {
    root.push(gj::Accessor {
        buffer_view: Some(view),
        byte_offset: Some(0u64.into()),
        count: count.into(),
        component_type: Valid(gj::accessor::GenericComponentType(comp)),
        extensions: None,
        extras: Default::default(),
        type_: Valid(ty),
        min,
        max,
        name: None,
        normalized: false,
        sparse: None,
    })
}

fn extras(v: serde_json::Value) -> gj::extras::Extras {
    Some(serde_json::value::to_raw_value(&v).expect("JSON value serialises"))
}

/// Per exported object, what went into the glb (for the summary and maps.json).
struct Exported {
    name: String,
    ao: &'static str,
    roughness: f64,
}

/// Builds the glb of the scene's virtual objects.
fn build_glb(
    scene: &SceneFile,
    world: &World,
    ao: &envlight_render::ao::AoBake,
    cam: &Camera,
    root_extras: serde_json::Value,
) -> Result<(Vec<u8>, Vec<Exported>)> {
    use gj::accessor::{ComponentType as C, Type as T};
    let mut root = gj::Root {
        asset: gj::Asset {
            generator: Some(format!(
                "envlight {} export-scene",
                env!("CARGO_PKG_VERSION")
            )),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut bin = Bin::default();
    let mut nodes = Vec::new();
    let mut exported = Vec::new();
    let mut uses_specular = false;
    for (k, inst) in world.instances.iter().enumerate() {
        if inst.real {
            continue;
        }
        let merr = |what: String| ExportSceneError::Mesh {
            path: scene.path.clone(),
            object: inst.name.clone(),
            what,
        };
        let m = &inst.mesh;
        let nv = m.positions.len();
        if nv == 0 || m.indices.is_empty() {
            return Err(merr("no triangles".into()).into());
        }
        let pos: Vec<Vec3> = m.positions.iter().map(|&p| to_gltf(p)).collect();
        let (lo, hi) = pos.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), &p| (lo.min(p), hi.max(p)),
        );
        let pv = bin.push(
            &mut root,
            &f32_bytes(&pos.iter().flat_map(|p| p.to_array()).collect::<Vec<_>>()),
            Some(gj::buffer::Target::ArrayBuffer),
        );
        let pa = accessor(
            &mut root,
            pv,
            nv,
            C::F32,
            T::Vec3,
            Some(serde_json::json!(lo.to_array())),
            Some(serde_json::json!(hi.to_array())),
        );
        let nrm: Vec<f32> = m
            .normals
            .iter()
            .flat_map(|&n| to_gltf(n).normalize_or(Vec3::Y).to_array())
            .collect();
        let nview = bin.push(
            &mut root,
            &f32_bytes(&nrm),
            Some(gj::buffer::Target::ArrayBuffer),
        );
        let na = accessor(&mut root, nview, nv, C::F32, T::Vec3, None, None);
        let idx: Vec<u8> = m
            .indices
            .iter()
            .flatten()
            .flat_map(|i| i.to_le_bytes())
            .collect();
        let iv = bin.push(
            &mut root,
            &idx,
            Some(gj::buffer::Target::ElementArrayBuffer),
        );
        let ia = accessor(
            &mut root,
            iv,
            m.indices.len() * 3,
            C::U32,
            T::Scalar,
            None,
            None,
        );
        let mut attributes = BTreeMap::new();
        attributes.insert(Valid(gj::mesh::Semantic::Positions), pa);
        attributes.insert(Valid(gj::mesh::Semantic::Normals), na);
        let mut occlusion = None;
        let ao_kind;
        match (&ao.data[k], &m.lightmap_uv) {
            (AoData::Lightmap { size, ao: lm, .. }, Some(uv)) => {
                let uvb: Vec<f32> = uv.iter().flat_map(|t| t.to_array()).collect();
                let uvv = bin.push(
                    &mut root,
                    &f32_bytes(&uvb),
                    Some(gj::buffer::Target::ArrayBuffer),
                );
                let (ulo, uhi) = uv.iter().fold(
                    (
                        glam::Vec2::splat(f32::INFINITY),
                        glam::Vec2::splat(f32::NEG_INFINITY),
                    ),
                    |(lo, hi), &p| (lo.min(p), hi.max(p)),
                );
                let ua = accessor(
                    &mut root,
                    uvv,
                    nv,
                    C::F32,
                    T::Vec2,
                    Some(serde_json::json!(ulo.to_array())),
                    Some(serde_json::json!(uhi.to_array())),
                );
                attributes.insert(Valid(gj::mesh::Semantic::TexCoords(1)), ua);
                // glTF wants TEXCOORD_n continuous from 0 (Khronos' validator:
                // MESH_PRIMITIVE_INDEXED_SEMANTIC_CONTINUITY): the same UVs as set 0.
                attributes.insert(Valid(gj::mesh::Semantic::TexCoords(0)), ua);
                // Lightmap row 0 is v = 0, which is glTF's first image row: no flip.
                let grey: Vec<u8> = lm
                    .iter()
                    .flat_map(|&a| {
                        let v = (a.clamp(0.0, 1.0) * 255.0).round() as u8;
                        [v, v, v]
                    })
                    .collect();
                let png = envlight_core::io::encode_png_rgb8(*size, *size, &grey)
                    .map_err(|e| merr(format!("AO lightmap PNG: {e}")))?;
                let imv = bin.push(&mut root, &png, None);
                let image = root.push(gj::Image {
                    buffer_view: Some(imv),
                    mime_type: Some(gj::image::MimeType("image/png".into())),
                    name: Some(format!("{}.ao", inst.name)),
                    uri: None,
                    extensions: None,
                    extras: Default::default(),
                });
                let sampler = root.push(gj::texture::Sampler {
                    mag_filter: Some(Valid(gj::texture::MagFilter::Linear)),
                    min_filter: Some(Valid(gj::texture::MinFilter::Linear)),
                    wrap_s: Valid(gj::texture::WrappingMode::ClampToEdge),
                    wrap_t: Valid(gj::texture::WrappingMode::ClampToEdge),
                    ..Default::default()
                });
                let tex = root.push(gj::Texture {
                    name: Some(format!("{}.ao", inst.name)),
                    sampler: Some(sampler),
                    source: image,
                    extensions: None,
                    extras: Default::default(),
                });
                occlusion = Some(gj::material::OcclusionTexture {
                    index: tex,
                    strength: gj::material::StrengthFactor(1.0),
                    tex_coord: 1,
                    extensions: None,
                    extras: Default::default(),
                });
                ao_kind = "occlusion texture (TEXCOORD_1)";
            }
            (AoData::Vertex(v), _) => {
                if v.len() != nv {
                    return Err(merr(format!("{} AO values for {nv} vertices", v.len())).into());
                }
                let col: Vec<f32> = v.iter().flat_map(|&a| [a.clamp(0.0, 1.0); 3]).collect();
                let cv = bin.push(
                    &mut root,
                    &f32_bytes(&col),
                    Some(gj::buffer::Target::ArrayBuffer),
                );
                let ca = accessor(&mut root, cv, nv, C::F32, T::Vec3, None, None);
                attributes.insert(Valid(gj::mesh::Semantic::Colors(0)), ca);
                ao_kind = "per vertex (COLOR_0)";
            }
            (AoData::Lightmap { .. }, None) => {
                return Err(merr("a lightmap bake without lightmap UVs".into()).into())
            }
        }
        let mat = inst.material;
        let rough = roughness_for_shininess(mat.shininess);
        let ks = mat.ks;
        let has_spec = ks.iter().any(|&v| v > 0.0);
        uses_specular = true;
        let material = root.push(gj::Material {
            name: Some(inst.name.clone()),
            pbr_metallic_roughness: gj::material::PbrMetallicRoughness {
                base_color_factor: gj::material::PbrBaseColorFactor([
                    mat.kd[0], mat.kd[1], mat.kd[2], 1.0,
                ]),
                metallic_factor: gj::material::StrengthFactor(0.0),
                roughness_factor: gj::material::StrengthFactor(rough as f32),
                ..Default::default()
            },
            occlusion_texture: occlusion,
            extensions: Some(gj::extensions::material::Material {
                specular: Some(gj::extensions::material::Specular {
                    specular_factor: gj::extensions::material::SpecularFactor(1.0),
                    specular_texture: None,
                    specular_color_factor: gj::extensions::material::SpecularColorFactor(
                        ks.map(|v| v / 0.04),
                    ),
                    specular_color_texture: None,
                    extras: Default::default(),
                }),
                ..Default::default()
            }),
            extras: extras(serde_json::json!({"envlight": {
                "kd": mat.kd, "ks": mat.ks, "shininess": mat.shininess,
                "roughness_half_width_matched": rough,
                "roughness_blinn_formula": roughness_blinn_formula(mat.shininess),
                "phong_half_width_deg": Lobe::Phong { shininess: mat.shininess }.half_width().to_degrees(),
                "specular": if has_spec { "KHR_materials_specular: F0 = 0.04 * specularColorFactor = ks" } else { "ks = 0" },
                "ao": ao_kind,
                "model": "Lo = kd*AO*Ed(n) + ks*Es_s(r) (envlight); glTF adds Fresnel (F -> 1 at grazing) and weights the diffuse by 1 - F",
            }})),
            ..Default::default()
        });
        let mesh = root.push(gj::Mesh {
            name: Some(inst.name.clone()),
            primitives: vec![gj::mesh::Primitive {
                attributes,
                indices: Some(ia),
                material: Some(material),
                mode: Valid(gj::mesh::Mode::Triangles),
                targets: None,
                extensions: None,
                extras: Default::default(),
            }],
            weights: None,
            extensions: None,
            extras: Default::default(),
        });
        nodes.push(root.push(gj::Node {
            mesh: Some(mesh),
            name: Some(inst.name.clone()),
            ..Default::default()
        }));
        exported.push(Exported {
            name: inst.name.clone(),
            ao: ao_kind,
            roughness: rough,
        });
    }
    if exported.is_empty() {
        return Err(ExportSceneError::Empty(scene.path.clone()).into());
    }
    // The camera: glTF cameras look down −z with +y up; envlight's columns are right, down, forward.
    let m = Mat3::from_cols(
        to_gltf(cam.rotation.x_axis),
        -to_gltf(cam.rotation.y_axis),
        -to_gltf(cam.rotation.z_axis),
    );
    let yfov = 2.0 * (0.5 * cam.height as f32 / cam.fy).atan();
    let aspect = (cam.width as f32 / cam.fx) / (cam.height as f32 / cam.fy);
    let centred = (cam.cx - 0.5 * cam.width as f32).abs() < 1e-3
        && (cam.cy - 0.5 * cam.height as f32).abs() < 1e-3;
    let camera = root.push(gj::Camera {
        name: Some("envlight camera".into()),
        orthographic: None,
        perspective: Some(gj::camera::Perspective {
            aspect_ratio: Some(aspect),
            yfov,
            zfar: None,
            znear: 0.01,
            extensions: None,
            extras: Default::default(),
        }),
        type_: Valid(gj::camera::Type::Perspective),
        extensions: None,
        extras: extras(serde_json::json!({"envlight": {
            "width": cam.width, "height": cam.height,
            "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
            "principal_point_centred": centred,
        }})),
    });
    let q = Quat::from_mat3(&m).normalize();
    nodes.push(root.push(gj::Node {
        camera: Some(camera),
        name: Some("camera".into()),
        rotation: Some(gj::scene::UnitQuaternion(q.to_array())),
        translation: Some(to_gltf(cam.position).to_array()),
        ..Default::default()
    }));
    let sc = root.push(gj::Scene {
        name: Some("envlight scene".into()),
        nodes,
        extensions: None,
        extras: Default::default(),
    });
    root.scene = Some(sc);
    if uses_specular {
        root.extensions_used.push("KHR_materials_specular".into());
    }
    root.extras = extras(root_extras);
    while bin.data.len() % 4 != 0 {
        bin.data.push(0);
    }
    root.push(gj::Buffer {
        byte_length: bin.data.len().into(),
        name: None,
        uri: None,
        extensions: None,
        extras: Default::default(),
    });
    let json = root.to_vec().context("glTF JSON")?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0, // to_vec computes it
        },
        json: Cow::Owned(json),
        bin: Some(Cow::Owned(bin.data)),
    };
    Ok((glb.to_vec().context("GLB container")?, exported))
}

/// Moves the files a sub-export wrote in `from` into `dir` under new names.
fn take(dir: &OutDir, from: &Path, files: &[(&str, &str)]) -> Result<serde_json::Value> {
    for (src, dst) in files {
        let bytes = std::fs::read(from.join(src))
            .with_context(|| format!("{}", from.join(src).display()))?;
        dir.write(dst, &bytes)?;
    }
    let manifest = std::fs::read_to_string(from.join("maps.json"))
        .with_context(|| format!("{}", from.join("maps.json").display()))?;
    Ok(serde_json::from_str(&manifest)?)
}

pub fn cmd_export_scene(a: ExportSceneArgs) -> Result<()> {
    if a.out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        != Some("glb".into())
    {
        return Err(ExportSceneError::NotGlb(a.out.clone()).into());
    }
    if !a.force && a.out.exists() {
        return Err(ExportSceneError::Exists(a.out.clone()).into());
    }
    check_file_target(&a.out, a.force)?;
    let env_target = env_dir_for(&a.out);
    let dir = OutDir::create(&env_target, a.force, &crate::outdir::MAPS)?;
    let scene = SceneFile::load(&a.scene)?;
    let instances: Vec<Instance> = scene.instances()?.into_iter().map(|(i, _)| i).collect();
    let world = World::new(instances);
    let mut s: AoSettings = scene.ao;
    if let Some(v) = a.ao_samples {
        s.samples = v;
    }
    if let Some(v) = a.lightmap_size {
        s.lightmap_size = v;
    }
    let ao = crate::render::bake_ao(&world, &s, a.quiet)?;
    // The environment, by the exporters' own code paths, into a scratch folder inside ours.
    let scratch = dir.path().join("work");
    std::fs::create_dir(&scratch).with_context(|| format!("{}", scratch.display()))?;
    let virt_shin: Vec<f64> = {
        let mut v: Vec<f64> = world
            .instances
            .iter()
            .filter(|i| !i.real)
            .map(|i| i.material.shininess)
            .collect();
        v.sort_by(|x, y| y.total_cmp(x));
        v.dedup();
        v
    };
    let shin_list = virt_shin
        .iter()
        .map(|&s| envlight_core::lobe::fmt_shininess(s))
        .collect::<Vec<_>>()
        .join(",");
    if !(1..=64).contains(&a.supersample) {
        anyhow::bail!("--supersample must be between 1 and 64");
    }
    let size = a.size.to_string();
    let irr = a.irradiance_size.to_string();
    let supersample = a.supersample.to_string();
    // The sub-commands check --half against --ktx2-format; this names the format once for them.
    let fmt = crate::engine::ktx_format(a.half, a.ktx2_format)?;
    let fmt_arg = match fmt {
        envlight_core::ktx2::Ktx2Format::Rgba32F => "f32",
        envlight_core::ktx2::Ktx2Format::Rgba16F => "f16",
        envlight_core::ktx2::Ktx2Format::B10G11R11UFloat => "b10g11r11",
    };
    let mut common = vec!["--size", &size, "--irradiance-size", &irr, "--force"];
    // The steps below are whole commands; their own summary lines would name the scratch folder.
    let _nested = Nested::enter();
    common.extend(["--ktx2-format", fmt_arg]);
    if a.quiet {
        common.push("--quiet");
    }
    let mut files = serde_json::Map::new();
    let mut sources = serde_json::Map::new();
    let e = &scene.environment;
    match (&e.map, &e.maps) {
        (Some(map), _) => {
            let map = scene.resolve(map);
            let mp = map.to_string_lossy().into_owned();
            let mut layout = vec![];
            if let Some(l) = &e.layout {
                layout = vec!["--in-layout".to_string(), l.clone()];
            }
            let run_convolve = |extra: &[&str], out: &Path| -> Result<()> {
                let op = out.to_string_lossy().into_owned();
                let mut v: Vec<&str> = vec![&mp, "--format", "ktx2", "--out", &op];
                v.extend_from_slice(&common);
                v.extend(["--supersample", &supersample]);
                v.extend(layout.iter().map(String::as_str));
                v.extend_from_slice(extra);
                crate::engine::cmd_convolve(parse_sub::<crate::ConvolveArgs>("convolve", &os(&v))?)
            };
            let g = scratch.join("ggx");
            run_convolve(&["--ggx", &a.ggx], &g)?;
            sources.insert(
                "ggx".into(),
                take(
                    &dir,
                    &g,
                    &[
                        ("specular_ggx.ktx2", "specular_ggx.ktx2"),
                        ("irradiance.ktx2", "irradiance.ktx2"),
                    ],
                )?,
            );
            files.insert("specular_ggx".into(), "specular_ggx.ktx2".into());
            files.insert("irradiance".into(), "irradiance.ktx2".into());
            let p = scratch.join("phong");
            run_convolve(&["--shininess", &shin_list], &p)?;
            sources.insert(
                "phong".into(),
                take(&dir, &p, &[("specular_phong.ktx2", "specular_phong.ktx2")])?,
            );
            files.insert("specular_phong".into(), "specular_phong.ktx2".into());
            let sh = scratch.join("sh");
            let shp = sh.to_string_lossy().into_owned();
            crate::engine::cmd_export(parse_sub::<crate::engine::ExportArgs>(
                "export",
                &os(&[&mp, "--sh", "three", "--out", &shp, "--force"]),
            )?)?;
            sources.insert(
                "sh".into(),
                take(&dir, &sh, &[("lightprobe.json", "lightprobe.json")])?,
            );
            files.insert("sh_three".into(), "lightprobe.json".into());
        }
        (None, Some(maps)) => {
            let maps = scene.resolve(maps);
            let mp = maps.to_string_lossy().into_owned();
            let k = scratch.join("ktx");
            let kp = k.to_string_lossy().into_owned();
            let mut v: Vec<&str> = vec![
                &mp,
                "--format",
                "ktx2",
                "--out",
                &kp,
                "--size",
                &size,
                "--irradiance-size",
                &irr,
                "--force",
            ];
            v.extend(["--ktx2-format", fmt_arg]);
            crate::engine::cmd_export(parse_sub::<crate::engine::ExportArgs>("export", &os(&v))?)?;
            for f in ["specular_phong.ktx2", "irradiance.ktx2"] {
                if k.join(f).exists() {
                    dir.write(f, &std::fs::read(k.join(f))?)?;
                    files.insert(f.trim_end_matches(".ktx2").into(), f.into());
                }
            }
            eprintln!(
                "envlight: note: {}: environment.maps gives Phong KTX2 cubes only; the GGX chain and the SH probe need the radiance map (environment.map)",
                scene.path.display()
            );
        }
        (None, None) => unreachable!("validated by SceneFile"),
    }
    drop(_nested);
    std::fs::remove_dir_all(&scratch).ok();
    // The Phong levels as the KTX2 holds them (its envlight:levels entry): with a maps folder
    // these are the folder's lobes, not only the materials'.
    let phong_levels: Vec<f64> = {
        let p = dir.path().join("specular_phong.ktx2");
        let b = std::fs::read(&p).with_context(|| format!("{}", p.display()))?;
        let cube = envlight_core::ktx2::decode_cube(&b)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        let lv: serde_json::Value =
            serde_json::from_str(cube.value("envlight:levels").unwrap_or("[]"))?;
        lv.as_array()
            .map(|a| a.iter().filter_map(|l| l["shininess"].as_f64()).collect())
            .unwrap_or_default()
    };
    if let Some(s) = virt_shin.iter().find(|s| !phong_levels.contains(s)) {
        anyhow::bail!(
            "{}: a material has shininess {s}, the environment's Phong levels are {phong_levels:?}",
            scene.path.display()
        );
    }
    let ktx_frame = match a.cube_frame {
        CubeFrame::Vulkan => crate::engine::FRAME_Y_UP,
        CubeFrame::Three => {
            for f in files.values().filter_map(|v| v.as_str()) {
                if f.ends_with(".ktx2") {
                    let p = dir.path().join(f);
                    let b = std::fs::read(&p).with_context(|| format!("{}", p.display()))?;
                    let m = mirror_ktx2_x(&b, FRAME_THREE)
                        .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
                    std::fs::remove_file(&p).with_context(|| format!("{}", p.display()))?;
                    dir.write(f, &m)?;
                }
            }
            FRAME_THREE
        }
    };
    // Which Phong level each material's lobe is (sharpest first, as the KTX2 stores them).
    let env_name = env_target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let rel: serde_json::Map<String, serde_json::Value> = files
        .iter()
        .map(|(k, v)| {
            (
                k.clone(),
                format!("{env_name}/{}", v.as_str().unwrap_or("")).into(),
            )
        })
        .collect();
    let materials: Vec<_> = world
        .instances
        .iter()
        .filter(|i| !i.real)
        .map(|i| {
            serde_json::json!({
                "object": i.name, "shininess": i.material.shininess,
                "phong_level": phong_levels.iter().position(|&s| s == i.material.shininess),
            })
        })
        .collect();
    let frame = ktx_frame;
    let root_extras = serde_json::json!({"envlight": {
        "scene": a.scene.display().to_string(),
        "frame": "glTF (x, y, z) = envlight (x, z, -y), as the SH probe",
        "ktx2_frame": ktx_frame,
        "environment": rel,
        "phong_levels": phong_levels,
        "materials": materials,
        "ao": {"samples": ao.samples, "max_distance": ao.max_distance, "lightmap_size": s.lightmap_size, "seed": s.seed},
    }});
    let cam = scene.camera();
    let (glb, exported) = build_glb(&scene, &world, &ao, &cam, root_extras)?;
    let manifest = serde_json::json!({
        "envlight_version": env!("CARGO_PKG_VERSION"),
        "format": "ktx2",
        "glb": a.out.file_name().map(|n| n.to_string_lossy().into_owned()),
        "scene": a.scene.display().to_string(),
        "ktx2_frame": frame,
        "files": files,
        "phong_levels": phong_levels,
        "materials": materials,
        "sources": sources,
    });
    dir.write(
        "maps.json",
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    let env_path = dir.commit()?;
    envlight_core::io::write_atomic(&a.out, &glb, a.force)?;
    let list: Vec<String> = exported
        .iter()
        .map(|e| format!("{} (roughness {:.3}, AO {})", e.name, e.roughness, e.ao))
        .collect();
    println!(
        "{}: {} bytes, {}; environment in {}",
        a.out.display(),
        glb.len(),
        list.join(", "),
        env_path.display()
    );
    let mut written: Vec<&str> = files.values().filter_map(|v| v.as_str()).collect();
    written.push("maps.json");
    for f in written {
        println!("{}", env_path.join(f).display());
    }
    Ok(())
}

/// Sets [`crate::NESTED`] while alive (also when a step fails and `?` returns early).
struct Nested;

impl Nested {
    fn enter() -> Nested {
        crate::NESTED.store(true, std::sync::atomic::Ordering::Relaxed);
        Nested
    }
}

impl Drop for Nested {
    fn drop(&mut self) {
        crate::NESTED.store(false, std::sync::atomic::Ordering::Relaxed);
    }
}
