//! envlight-core: the shared vocabulary of envlight, a tool for lighting virtual objects with the real
//! light of a place (Kán et al., *High-Quality Consistent Illumination in Mobile AR by Radiance
//! Convolution on the GPU*).
//!
//! * [`layout`] — the spherical parameterisations (angular, equirect, cube), exact pixel solid
//!   angles, seam-free bilinear lookups, file frames (y-up, yaw);
//! * [`envmap`] — [`EnvMap`] (linear HDR radiance) and [`ReflectionMaps`] (Ed and Es_s, paper Eq. 4);
//! * [`lights`] — dominant-light extraction (sun, lamps) and the remainder map;
//! * [`lobe`] — the irradiance and modified-Phong lobes (paper Eq. 2–3);
//! * [`tonemap`] — Reinhard 2002 and sRGB;
//! * [`sh`] — exact SH projection (l ≤ 4), irradiance SH, deringing, three.js/Filament conventions;
//! * [`dwa`] — a DWAA/DWAB (lossy OpenEXR) decoder, bit-identical to OpenEXR's;
//! * [`ktx2`] (feature `io`) — KTX 2.0 cube maps with mip chains for engines;
//! * [`io`] (feature `io`) — EXR, Radiance `.hdr`, PNG/JPEG with allocation limits and atomic writes.
//!
//! Conventions: right-handed, +z up, directions point towards the light, solid angles in steradians.
#![warn(missing_docs)]

pub mod clock;
pub mod dwa;
pub mod envmap;
pub mod error;
#[cfg(feature = "io")]
pub mod io;
#[cfg(feature = "io")]
pub mod ktx2;
pub mod layout;
pub mod lights;
pub mod lobe;
pub mod maps_json;
pub mod sh;
pub mod tonemap;

pub use envmap::{EnvMap, LobeMap, MapStats, ReflectionMaps, SanitizeStats};
pub use error::{Error, Result};
pub use layout::{Frame, Layout, MapShape};
pub use lobe::Lobe;
