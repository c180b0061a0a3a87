//! The scene file (JSON, documented in the README): environment, camera, background, objects with
//! transform and material, real proxies, and AO / render / tone-mapping settings. Paths are relative
//! to the scene file. Unknown fields are errors (typos must not be silently ignored).
//!
//! ```json
//! { "environment": { "map": "studio.exr" },
//!   "camera": { "width": 1920, "height": 1080, "vfov_deg": 40,
//!               "position": [0, -3, 1.2], "look_at": [0, 0, 0.4] },
//!   "objects": [
//!     { "name": "teapot", "shape": { "kind": "teapot" }, "fit": 0.6, "subdivide": 2,
//!       "material": { "kd": [0.6, 0.1, 0.1], "ks": [0.3, 0.3, 0.3], "shininess": 60 } },
//!     { "name": "table", "shape": { "kind": "box", "size": [2, 1.2, 0.05] }, "real": true,
//!       "transform": { "translate": [0, 0, -0.025] } } ] }
//! ```

use crate::ao::AoSettings;
use crate::mesh::{Mesh, MeshReport};
use crate::world::{Camera, Instance, Material};
use glam::{Affine3A, EulerRot, Quat, Vec3};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The Utah teapot (npm `teapot`, y-up), bundled so scenes and the demo need no files.
pub const TEAPOT_OBJ: &[u8] = include_bytes!("../../../fixtures/meshes/teapot.obj");

/// A scene file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct SceneError {
    /// The scene file (or the file it refers to).
    pub path: PathBuf,
    /// What is wrong.
    pub message: String,
}

/// Where the light comes from.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSpec {
    /// An environment map to convolve (needed for the MIP baseline and the path tracer too).
    pub map: Option<PathBuf>,
    /// Layout of `map` if its shape does not tell.
    pub layout: Option<String>,
    /// A folder written by `envlight convolve` (maps.json + EXRs) to use instead of convolving.
    pub maps: Option<PathBuf>,
    /// Size of the convolved maps (cube face size), default 64.
    pub size: Option<usize>,
}

/// The camera: pose plus either a vertical field of view or pixel intrinsics.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Image width (default 1920).
    #[serde(default = "default_width")]
    pub width: usize,
    /// Image height (default 1080).
    #[serde(default = "default_height")]
    pub height: usize,
    /// Vertical field of view in degrees (default 40) — or give `intrinsics`.
    pub vfov_deg: Option<f32>,
    /// fx, fy, cx, cy in pixels (OpenCV convention: x right, y down).
    pub intrinsics: Option<[f32; 4]>,
    /// Centre of projection.
    pub position: [f32; 3],
    /// A point the camera looks at.
    pub look_at: [f32; 3],
    /// Up vector (default +z).
    #[serde(default = "default_up")]
    pub up: [f32; 3],
}

fn default_width() -> usize {
    1920
}
fn default_height() -> usize {
    1080
}
fn default_up() -> [f32; 3] {
    [0.0, 0.0, 1.0]
}

/// What is behind the objects.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackgroundSpec {
    /// A photo (PNG/JPEG/EXR/.hdr) taken with the scene's camera; absent = the environment map.
    pub photo: Option<PathBuf>,
}

/// A built-in shape.
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Shape {
    /// Rectangle in z = 0 facing +z.
    Plane {
        /// Side lengths.
        size: [f32; 2],
    },
    /// Axis-aligned box centred at the origin.
    Box {
        /// Side lengths.
        size: [f32; 3],
    },
    /// Sphere at the origin.
    Sphere {
        /// Radius.
        radius: f32,
    },
    /// The Table 2 cup (height 1).
    Cup,
    /// The bundled Utah teapot (y-up file, turned to z-up).
    Teapot,
}

/// Placement.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransformSpec {
    /// Translation.
    pub translate: [f32; 3],
    /// Rotation in degrees about x, then y, then z (world axes).
    pub rotate_deg: [f32; 3],
    /// Uniform scale.
    pub scale: f32,
}

impl Default for TransformSpec {
    fn default() -> Self {
        TransformSpec {
            translate: [0.0; 3],
            rotate_deg: [0.0; 3],
            scale: 1.0,
        }
    }
}

/// One object.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Name (output files are named after it); default `object<N>`.
    pub name: Option<String>,
    /// A mesh file (.obj, .ply, .ply.gz, .gltf, .glb) — or give `shape`.
    pub mesh: Option<PathBuf>,
    /// A built-in shape.
    pub shape: Option<Shape>,
    /// The file is y-up: turn +y into +z first.
    #[serde(default)]
    pub y_up: bool,
    /// Scale so the largest side is this long, centred in x/y, standing on z = 0 (before `transform`).
    pub fit: Option<f32>,
    /// 4-to-1 subdivisions (0…4).
    #[serde(default)]
    pub subdivide: u32,
    /// Placement.
    #[serde(default)]
    pub transform: TransformSpec,
    /// Material (default kd 0.6, ks 0.2, s 60).
    #[serde(default)]
    pub material: Material,
    /// Proxy of the real scene (not drawn; occludes and catches shadows).
    #[serde(default)]
    pub real: bool,
}

impl ObjectSpec {
    /// A virtual object with a mesh given in code: scaled to `fit`, subdivided, no other placement.
    pub fn fitted(name: &str, fit: f32, subdivide: u32, material: Material) -> ObjectSpec {
        ObjectSpec {
            name: Some(name.into()),
            mesh: None,
            shape: None,
            y_up: false,
            fit: Some(fit),
            subdivide,
            transform: TransformSpec::default(),
            material,
            real: false,
        }
    }
}

/// Tone mapping (Reinhard 2002).
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TonemapSpec {
    /// Key value a.
    pub key: f32,
    /// L_white (scaled luminance); absent = the image's maximum.
    pub white: Option<f32>,
}

impl Default for TonemapSpec {
    fn default() -> Self {
        TonemapSpec {
            key: 0.18,
            white: None,
        }
    }
}

/// Map-renderer settings.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderSpec {
    /// k×k samples per pixel.
    pub aa: usize,
    /// Jitter seed.
    pub seed: u64,
}

impl Default for RenderSpec {
    fn default() -> Self {
        RenderSpec { aa: 2, seed: 1 }
    }
}

/// A parsed scene file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Light.
    pub environment: EnvSpec,
    /// Camera.
    pub camera: CameraSpec,
    /// Background.
    #[serde(default)]
    pub background: BackgroundSpec,
    /// Objects.
    pub objects: Vec<ObjectSpec>,
    /// AO baking.
    #[serde(default)]
    pub ao: AoSettings,
    /// Rendering.
    #[serde(default)]
    pub render: RenderSpec,
    /// Tone mapping.
    #[serde(default)]
    pub tonemap: TonemapSpec,
    /// Folder of the scene file (paths are relative to it).
    #[serde(skip)]
    pub base: PathBuf,
    /// The scene file itself (for messages).
    #[serde(skip)]
    pub path: PathBuf,
}

/// Largest scene file accepted.
pub const MAX_SCENE_BYTES: u64 = 16 << 20;

impl SceneFile {
    /// Reads and validates a scene file.
    pub fn load(path: &Path) -> Result<SceneFile, SceneError> {
        let err = |m: String| SceneError {
            path: path.to_path_buf(),
            message: m,
        };
        let len = std::fs::metadata(path)
            .map_err(|e| err(e.to_string()))?
            .len();
        if len > MAX_SCENE_BYTES {
            return Err(err(format!("scene file of {len} bytes is too large")));
        }
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        SceneFile::from_str(&text, path, &base)
    }

    /// Parses a scene from text (paths relative to `base`).
    pub fn from_str(text: &str, path: &Path, base: &Path) -> Result<SceneFile, SceneError> {
        let mut s: SceneFile = serde_json::from_str(text).map_err(|e| SceneError {
            path: path.to_path_buf(),
            message: format!("invalid scene: {e}"),
        })?;
        s.base = base.to_path_buf();
        s.path = path.to_path_buf();
        s.validate()?;
        Ok(s)
    }

    fn err(&self, m: impl Into<String>) -> SceneError {
        SceneError {
            path: self.path.clone(),
            message: m.into(),
        }
    }

    /// Resolves a path relative to the scene file.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base.join(p)
        }
    }

    fn validate(&self) -> Result<(), SceneError> {
        let e = &self.environment;
        if e.map.is_some() == e.maps.is_some() {
            return Err(self.err("environment: give exactly one of \"map\" (an HDR map) or \"maps\" (a convolved folder)"));
        }
        if let Some(s) = e.size {
            if !(1..=2048).contains(&s) {
                return Err(self.err(format!("environment.size must be 1…2048 (got {s})")));
            }
        }
        let c = &self.camera;
        if !(1..=16384).contains(&c.width) || !(1..=16384).contains(&c.height) {
            return Err(self.err(format!(
                "camera: {}×{} is not a usable image size (1…16384 per side)",
                c.width, c.height
            )));
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !finite(&c.position) || !finite(&c.look_at) || !finite(&c.up) {
            return Err(self.err("camera: position, look_at and up must be finite"));
        }
        if Vec3::from(c.position).distance(Vec3::from(c.look_at)) <= 0.0 {
            return Err(self.err("camera: look_at equals position"));
        }
        match (c.vfov_deg, c.intrinsics) {
            (Some(_), Some(_)) => {
                return Err(self.err("camera: give vfov_deg or intrinsics, not both"))
            }
            (Some(f), None) if !(f > 0.0 && f < 179.0) => {
                return Err(self.err(format!("camera.vfov_deg must be in (0, 179) (got {f})")))
            }
            (None, Some(k)) if !(finite(&k) && k[0] > 0.0 && k[1] > 0.0) => {
                return Err(self.err("camera.intrinsics: fx and fy must be positive and finite"))
            }
            _ => {}
        }
        if self.objects.is_empty() {
            return Err(self.err("no objects"));
        }
        if self.objects.len() > 10_000 {
            return Err(self.err(format!(
                "{} objects is more than 10 000",
                self.objects.len()
            )));
        }
        if self.objects.iter().all(|o| o.real) {
            return Err(self.err("every object is a real proxy; nothing virtual to render"));
        }
        let mut names = std::collections::HashSet::new();
        for (k, o) in self.objects.iter().enumerate() {
            let name = self.object_name(k);
            if !names.insert(name.clone()) {
                return Err(self.err(format!("two objects are named '{name}'")));
            }
            if name.is_empty()
                || !name
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
            {
                return Err(self.err(format!(
                    "object name '{name}' must be letters, digits, '_' or '-' (it names output files)"
                )));
            }
            let at = |m: String| self.err(format!("object '{name}': {m}"));
            if o.mesh.is_some() == o.shape.is_some() {
                return Err(at(
                    "give exactly one of \"mesh\" (a file) or \"shape\"".into()
                ));
            }
            let m = &o.material;
            for (what, v) in [("kd", m.kd), ("ks", m.ks)] {
                if !v.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)) {
                    return Err(at(format!("material.{what} must be in [0, 1] (got {v:?})")));
                }
            }
            if (0..3).any(|c| m.kd[c] + m.ks[c] > 1.0 + 1e-6) {
                eprintln!(
                    "envlight: warning: {}: object '{name}': kd + ks > 1 reflects more light than arrives",
                    self.path.display()
                );
            }
            if !(m.shininess.is_finite() && (0.0..=100_000.0).contains(&m.shininess)) {
                return Err(at(format!(
                    "material.shininess must be in [0, 100000] (got {})",
                    m.shininess
                )));
            }
            let t = &o.transform;
            if !(finite(&t.translate)
                && finite(&t.rotate_deg)
                && t.scale.is_finite()
                && t.scale > 0.0)
            {
                return Err(at(
                    "transform: translate/rotate_deg must be finite and scale > 0".into(),
                ));
            }
            if let Some(f) = o.fit {
                if !(f.is_finite() && f > 0.0) {
                    return Err(at(format!("fit must be > 0 (got {f})")));
                }
            }
            if o.subdivide > 4 {
                return Err(at(format!("subdivide must be 0…4 (got {})", o.subdivide)));
            }
            if let Some(s) = &o.shape {
                let ok = match s {
                    Shape::Plane { size } => finite(size) && size.iter().all(|&v| v > 0.0),
                    Shape::Box { size } => finite(size) && size.iter().all(|&v| v > 0.0),
                    Shape::Sphere { radius } => radius.is_finite() && *radius > 0.0,
                    Shape::Cup | Shape::Teapot => true,
                };
                if !ok {
                    return Err(at("shape sizes must be positive and finite".into()));
                }
            }
        }
        Ok(())
    }

    /// The k-th object's name.
    pub fn object_name(&self, k: usize) -> String {
        self.objects[k]
            .name
            .clone()
            .unwrap_or_else(|| format!("object{k}"))
    }

    /// The camera.
    pub fn camera(&self) -> Camera {
        let c = &self.camera;
        let mut cam = Camera::look_at(
            c.width,
            c.height,
            c.vfov_deg.unwrap_or(40.0),
            c.position.into(),
            c.look_at.into(),
            c.up.into(),
        );
        if let Some([fx, fy, cx, cy]) = c.intrinsics {
            cam.fx = fx;
            cam.fy = fy;
            cam.cx = cx;
            cam.cy = cy;
        }
        cam
    }

    /// Loads and places every object (world space), with what validation reported per mesh.
    #[cfg(feature = "io")]
    pub fn instances(&self) -> Result<Vec<(Instance, MeshReport)>, SceneError> {
        let mut out = Vec::new();
        for (k, o) in self.objects.iter().enumerate() {
            let name = self.object_name(k);
            let (mesh, report) = match (&o.mesh, &o.shape) {
                (Some(p), _) => {
                    let p = self.resolve(p);
                    crate::meshio::load_mesh(&p).map_err(|e| SceneError {
                        path: self.path.clone(),
                        message: format!("object '{name}': {e}"),
                    })?
                }
                (None, Some(s)) => builtin(s),
                (None, None) => unreachable!("validated"),
            };
            out.push((place(mesh, o, name), report));
        }
        Ok(out)
    }
}

/// A built-in shape as a mesh (the teapot turned z-up).
pub fn builtin(s: &Shape) -> (Mesh, MeshReport) {
    let m = match s {
        Shape::Plane { size } => Mesh::plane(size[0], size[1], 8),
        Shape::Box { size } => Mesh::cuboid(Vec3::from(*size), false, 4),
        Shape::Sphere { radius } => Mesh::sphere(*radius, 96),
        Shape::Cup => Mesh::cup(crate::mesh::CUP_SEGMENTS),
        Shape::Teapot => return teapot(),
    };
    let (lo, hi) = m.bounds();
    let report = MeshReport {
        vertices: m.positions.len(),
        triangles: m.indices.len(),
        has_lightmap_uv: m.lightmap_uv.is_some(),
        bounds: (lo.to_array(), hi.to_array()),
        ..Default::default()
    };
    (m, report)
}

/// The bundled Utah teapot, turned z-up (the file is y-up), normals computed across patch seams.
pub fn teapot() -> (Mesh, MeshReport) {
    let mut r = std::io::BufReader::new(TEAPOT_OBJ);
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj_buf(&mut r, &opts, |_| Err(tobj::LoadError::OpenFileFailed))
        .expect("bundled teapot parses");
    let m = &models[0].mesh;
    let pos = m
        .positions
        .chunks_exact(3)
        .map(|p| Vec3::new(p[0], -p[2], p[1]))
        .collect();
    let idx = m
        .indices
        .chunks_exact(3)
        .map(|t| [t[0] as u64, t[1] as u64, t[2] as u64])
        .collect();
    Mesh::new(pos, None, None, idx).expect("bundled teapot is valid")
}

/// Applies y-up, fit, subdivision and the transform.
pub fn place(mut mesh: Mesh, o: &ObjectSpec, name: String) -> Instance {
    if o.subdivide > 0 {
        mesh = mesh.subdivided(o.subdivide);
    }
    if o.y_up {
        mesh = mesh.transformed(&Affine3A::from_rotation_x(std::f32::consts::FRAC_PI_2));
    }
    if let Some(f) = o.fit {
        let (lo, hi) = mesh.bounds();
        let s = f / (hi - lo).max_element().max(1e-12);
        let c = Vec3::new(0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), lo.z);
        mesh = mesh
            .transformed(&(Affine3A::from_scale(Vec3::splat(s)) * Affine3A::from_translation(-c)));
    }
    if o.real && mesh.lightmap_uv.is_none() {
        mesh = mesh.with_triangle_atlas(); // proxies always get a lightmap (shadow ratio)
    }
    let t = &o.transform;
    let r = t.rotate_deg.map(f32::to_radians);
    let q = Quat::from_euler(EulerRot::ZYX, r[2], r[1], r[0]);
    let m = Affine3A::from_scale_rotation_translation(Vec3::splat(t.scale), q, t.translate.into());
    Instance {
        name,
        mesh: mesh.transformed(&m),
        material: o.material,
        real: o.real,
        lobe: 0,
    }
}
