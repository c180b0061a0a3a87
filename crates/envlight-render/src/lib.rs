//! envlight-render: the paper's §3.3–3.5 and the evaluation of §4 — virtual objects shaded from
//! precomputed reflection maps with two lookups (Lo = kd·AO·Ed(n) + ks·Es_s(ωr)), ambient occlusion
//! baked into lightmaps for the objects and for proxies of the real scene (contact shadows), and the
//! two comparisons of Fig. 4: MIP-mapped reflection maps and a path-traced reference.
//!
//! * [`mesh`] — triangle meshes, validation, normals, built-in shapes; [`meshio`] (feature `io`) —
//!   glTF, OBJ, PLY(.gz) files;
//! * [`scene`] — the scene file; [`world`] — instances, materials, camera;
//! * [`accel`] — the BVH (obvhs) shared by everything below;
//! * [`ao`] — AO baking (lightmaps / per vertex, shadow ratios of real proxies);
//! * [`render`] — the map renderer; [`lights`] — extracted lights as shadowed direct light; [`mip`] — the MIP-mapping baseline;
//! * [`sampling`], [`pathtrace`] — importance sampling and the MIS path tracer;
//! * [`metrics`] — RMSE, SSIM and difference images for `envlight compare`.
//!
//! Units: radiance in the environment map's units; lengths in scene units; angles in radians
//! unless a name says `_deg`. +z up, directions point away from the surface / towards the light.
#![warn(missing_docs)]

pub mod accel;
pub mod ao;
pub mod lights;
pub mod mesh;
#[cfg(feature = "io")]
pub mod meshio;
pub mod metrics;
pub mod mip;
pub mod pathtrace;
pub mod render;
pub mod sampling;
pub mod scene;
pub mod world;

pub use ao::{AoBake, AoSettings};
pub use mesh::Mesh;
pub use render::{Background, Image, Lighting, RenderSettings};
pub use world::{Camera, Instance, Material, World};
