//! Engine-facing helpers for the web app (issues 17 and 18): the lights found in a map and the
//! remainder's maps for the AR view's shadowed direct light, and the "Export for engines" files
//! (KTX2 cube maps in the CLI's `envlight export --format ktx2` conventions, the three.js
//! `LightProbe` JSON of `envlight export --sh three`).
//!
//! Units as in envlight-core: radiance in the map's units, solid angles in sr, a light's power
//! ∫ (L − surroundings) dω in radiance·sr; directions +z up (paper §3.1's frame).
//!
//! The remainder's maps: convolution is linear, so the maps of the remainder are the maps of the
//! whole map minus the maps of the lights' excess, and the excess is a few hundred pixels, summed
//! here directly: Ed_rem(d) = Ed(d) − (1/π) Σ_k e_k Ω_k max(0, d·w_k), Es_rem(d) = Es(d) −
//! (s+1)/(2π) Σ_k e_k Ω_k max(0, d·w_k)^s (the lobes of envlight_core::Lobe), clamped at 0 (the
//! page's maps may come from a resampled copy of the map; where a lobe is sharper than its pixels
//! the two differ by that resampling, not by the method).
//!
//! The engine files use envlight-core's writers and frame (`ktx2::encode_envlight_cube`,
//! `ktx2::cube_to_frame`, `sh::three_json`), the same code as `envlight export`, so the page's files
//! equal the CLI's byte for byte.

use envlight_core::ktx2::{self, Ktx2Format};
use envlight_core::lights::{self, LightOptions};
use envlight_core::{sh, EnvMap, Lobe};
use glam::DVec3;

/// One excess pixel of a light: its direction and its excess radiance × solid angle (radiance·sr).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Source {
    /// Unit direction (+z up).
    pub dir: DVec3,
    /// Excess radiance × Ω per channel.
    pub power: [f64; 3],
}

/// What [`find_lights`] returns.
#[derive(Clone, Debug)]
pub struct Found {
    /// `{"lights": [...], "report": {...}}` as `envlight lights` writes it (pixels left out).
    pub json: String,
    /// The lights' excess pixels (all lights together).
    pub sources: Vec<Source>,
    /// The map with the lights replaced by their surroundings.
    pub remainder: EnvMap,
}

/// The map's dominant lights with envlight-core's default options (`envlight lights`' defaults).
pub fn find_lights(map: &EnvMap) -> Result<Found, String> {
    let ex = lights::extract(map, None, &LightOptions::default()).map_err(|e| e.to_string())?;
    let s = map.shape();
    let sources = (0..s.pixel_count())
        .filter_map(|k| {
            let e = ex.excess[k];
            if e == [0.0; 3] {
                return None;
            }
            let (i, j) = (k % s.width, k / s.width);
            let om = s.solid_angle(i, j);
            Some(Source {
                dir: s.pixel_dir(i, j),
                power: e.map(|v| v as f64 * om),
            })
        })
        .collect();
    let json = serde_json::json!({ "lights": ex.lights, "report": ex.report });
    Ok(Found {
        json: json.to_string(),
        sources,
        remainder: ex.remainder,
    })
}

/// `map` (a convolved map of `lobe`) with the sources' contribution removed, clamped at 0.
pub fn without_sources(map: &EnvMap, lobe: Lobe, sources: &[Source]) -> EnvMap {
    let s = map.shape();
    let mut out = map.clone();
    for j in 0..s.height {
        for i in 0..s.width {
            // Texels outside an angular map's disc are never looked up: left as they are.
            if !s.is_valid(i, j) || sources.is_empty() {
                continue;
            }
            let d = s.pixel_dir(i, j);
            let mut acc = [0.0f64; 3];
            for src in sources {
                let w = lobe.eval(d.dot(src.dir)); // normalised: includes 1/π or (s+1)/(2π)
                if w > 0.0 {
                    for (a, p) in acc.iter_mut().zip(src.power) {
                        *a += w * p;
                    }
                }
            }
            let px = &mut out.data_mut()[j * s.width + i];
            for (c, a) in px.iter_mut().zip(acc) {
                *c = (*c as f64 - a).max(0.0) as f32;
            }
        }
    }
    out
}

pub use envlight_core::ktx2::{cube_to_frame, FRAME_Y_UP};

/// The two files `envlight export MAPS --format ktx2 [--size N] [--half]` writes for maps in
/// memory: (specular_phong.ktx2 — empty when there is no specular map —, irradiance.ktx2).
/// `size` None: the maps' own size (`maps.json`'s output size).
pub fn engine_ktx2(
    irradiance: &EnvMap,
    specular: &[(f64, &EnvMap)],
    size: Option<usize>,
    half: bool,
) -> Result<(Vec<u8>, Vec<u8>), String> {
    let size = size.unwrap_or(irradiance.shape().size());
    let format = if half {
        Ktx2Format::Rgba16F
    } else {
        Ktx2Format::Rgba32F
    };
    let (phong, irr) = ktx2::encode_engine_set(Some(irradiance), specular, size, format)?;
    Ok((phong.unwrap_or_default(), irr.unwrap_or_default()))
}

/// `envlight export MAP --sh three` (order 2, no window) of a radiance map in memory: three.js
/// `LightProbe` JSON (ObjectLoader format) in the engines' y-up frame. `source` names the map.
pub fn three_probe_json(map: &EnvMap, source: &str) -> Result<String, String> {
    let probe = sh::ShProbe::project_nodes(&sh::map_nodes(map), 2, sh::engine_y_up())
        .map_err(|e| format!("{source}: {e}"))?;
    let c = probe.three_coeffs().ok_or("order 2")?;
    let frame = "y-up: engine direction (x, y, z) is envlight's (x, -z, y) (the KTX2 files' frame)";
    let user = serde_json::json!({
        "frame": frame, "order": 2,
        "window": {"kind": "none", "cutoff": null, "factors": [1.0, 1.0, 1.0]},
        "source": source,
        "coefficients": "radiance SH L_lm, three.js basis; getIrradianceAt(n) = pi * Ed(n)",
        "generator": "envlight web app (Export for engines)",
    });
    let j = sh::three_json(&c, user);
    serde_json::to_string_pretty(&j).map_err(|e| e.to_string())
}

#[cfg(target_arch = "wasm32")]
mod bind {
    use super::*;
    use crate::core;
    use wasm_bindgen::prelude::*;

    fn err(e: impl std::fmt::Display) -> JsError {
        JsError::new(&e.to_string())
    }

    /// Lights found in a map (see [`find_lights`]).
    #[wasm_bindgen]
    pub struct Lights {
        found: Found,
    }

    #[wasm_bindgen]
    impl Lights {
        /// `{"lights": [...], "report": {...}}`.
        #[wasm_bindgen(getter)]
        pub fn json(&self) -> String {
            self.found.json.clone()
        }
        /// A convolved map (interleaved RGB, `layout`, `width`×`height`) of the whole map, with
        /// the lights' part removed: `shininess` < 0 for the irradiance map.
        #[wasm_bindgen(js_name = withoutLights)]
        pub fn without_lights(
            &self,
            layout: &str,
            width: usize,
            height: usize,
            rgb: &[f32],
            shininess: f64,
        ) -> Result<Vec<f32>, JsError> {
            let m = core::map_from(layout, width, height, rgb).map_err(err)?;
            let lobe = if shininess < 0.0 {
                Lobe::Irradiance
            } else {
                Lobe::Phong { shininess }
            };
            Ok(core::rgb_of(&without_sources(
                &m,
                lobe,
                &self.found.sources,
            )))
        }
    }

    /// The dominant lights of a radiance map (interleaved RGB, `layout`, `width`×`height`).
    #[wasm_bindgen(js_name = findLights)]
    pub fn find_lights_js(
        layout: &str,
        width: usize,
        height: usize,
        rgb: &[f32],
    ) -> Result<Lights, JsError> {
        let m = core::map_from(layout, width, height, rgb).map_err(err)?;
        Ok(Lights {
            found: find_lights(&m).map_err(err)?,
        })
    }

    /// The KTX2 pair of `envlight export --format ktx2` for maps in memory: `maps` is the RGB of
    /// every map, irradiance first, concatenated; `shininess` the specular maps' exponents.
    /// Returns [len(specular file), specular file…, irradiance file…] as one byte vector.
    #[wasm_bindgen(js_name = engineKtx2)]
    pub fn engine_ktx2_js(
        layout: &str,
        width: usize,
        height: usize,
        maps: &[f32],
        shininess: &[f64],
        half: bool,
    ) -> Result<Vec<u8>, JsError> {
        let n = width * height * 3;
        if maps.len() != n * (shininess.len() + 1) {
            return Err(err(format!(
                "{} values for {} maps of {width}×{height}",
                maps.len(),
                shininess.len() + 1
            )));
        }
        let all: Vec<EnvMap> = maps
            .chunks(n)
            .map(|c| core::map_from(layout, width, height, c))
            .collect::<Result<_, _>>()
            .map_err(err)?;
        let spec: Vec<(f64, &EnvMap)> = shininess.iter().copied().zip(all[1..].iter()).collect();
        let (p, i) = engine_ktx2(&all[0], &spec, None, half).map_err(err)?;
        let mut out = (p.len() as u64).to_le_bytes().to_vec();
        out.extend(p);
        out.extend(i);
        Ok(out)
    }

    /// `envlight export MAP --sh three` of a radiance map in memory (see [`three_probe_json`]).
    #[wasm_bindgen(js_name = threeProbeJson)]
    pub fn three_probe_json_js(
        layout: &str,
        width: usize,
        height: usize,
        rgb: &[f32],
        source: &str,
    ) -> Result<String, JsError> {
        let m = core::map_from(layout, width, height, rgb).map_err(err)?;
        three_probe_json(&m, source).map_err(err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use envlight_convolve::{convolve, ConvolveOptions, Method};
    use envlight_core::MapShape;
    use std::sync::atomic::AtomicBool;

    /// A sky (smooth, 0.2…1) with a sun disc of radius `r` radians, radiance `l`, at `sun`.
    fn sunny(shape: MapShape, sun: DVec3, r: f64, l: f32) -> EnvMap {
        EnvMap::from_fn(shape, |d| {
            let sky = 0.2 + 0.8 * d.z.max(0.0) as f32;
            if d.dot(sun) > r.cos() {
                [l, l * 0.9, l * 0.8]
            } else {
                [sky, sky, sky * 1.1]
            }
        })
    }

    fn exact(map: &EnvMap, n: usize, s: &[f64]) -> envlight_core::ReflectionMaps {
        let mut o = ConvolveOptions::new(MapShape::angular(n), s.to_vec());
        o.method = Method::Exact;
        o.quadrature_probes = 0;
        convolve(map, &o, &|_, _| {}, &AtomicBool::new(false))
            .unwrap()
            .maps
    }

    /// Oracle: linearity of the exact convolution — maps(map) − direct sum of the excess equals
    /// maps(remainder), which the exact method computes independently from the remainder map.
    #[test]
    fn remainder_maps_equal_convolved_remainder() {
        let sun = DVec3::new(0.3, -0.4, 0.8).normalize();
        let map = sunny(MapShape::equirect(64), sun, 0.08, 500.0);
        let f = find_lights(&map).unwrap();
        let j: serde_json::Value = serde_json::from_str(&f.json).unwrap();
        assert_eq!(j["lights"].as_array().unwrap().len(), 1, "{}", f.json);
        assert!(!f.sources.is_empty());
        let s = [8.0, 64.0];
        let full = exact(&map, 24, &s);
        let rem = exact(&f.remainder, 24, &s);
        let mut pairs = vec![(Lobe::Irradiance, &full.irradiance, &rem.irradiance)];
        for (k, &sh) in s.iter().enumerate() {
            pairs.push((
                Lobe::Phong { shininess: sh },
                &full.specular[k].map,
                &rem.specular[k].map,
            ));
        }
        for (lobe, fm, rm) in pairs {
            let got = without_sources(fm, lobe, &f.sources);
            let sh = rm.shape();
            let valid: Vec<usize> = (0..sh.pixel_count())
                .filter(|&k| sh.is_valid(k % sh.width, k / sh.width))
                .collect();
            let peak = valid
                .iter()
                .flat_map(|&k| rm.data()[k])
                .fold(0.0f32, f32::max);
            let worst = valid
                .iter()
                .flat_map(|&k| (0..3).map(move |c| (k, c)))
                .map(|(k, c)| (got.data()[k][c] - rm.data()[k][c]).abs() / peak)
                .fold(0.0, f32::max);
            // The subtraction cancels most of a highlight texel (the sun is 500× the sky), so what
            // is left is the f32 rounding of the full map's kernel (c^s in f32: ≈ s·1e-7 relative)
            // at the highlight's peak, measured against that peak.
            let fpeak = valid
                .iter()
                .flat_map(|&k| fm.data()[k])
                .fold(0.0f32, f32::max);
            eprintln!(
                "{lobe:?}: max |Δ| = {:.2e} of the remainder's peak, {:.2e} of the full map's",
                worst,
                worst * peak / fpeak
            );
            assert!(
                worst * peak / fpeak < 1e-5,
                "{lobe:?}: max |Δ| / peak = {worst:e}"
            );
            // And the lights were really there: the full maps differ from the remainder's.
            let diff = valid
                .iter()
                .map(|&k| (fm.data()[k][0] - rm.data()[k][0]).abs() / peak)
                .fold(0.0, f32::max);
            assert!(diff > 0.1, "{lobe:?}: full vs remainder only {diff}");
        }
    }

    #[test]
    fn overcast_has_no_lights_and_nothing_is_removed() {
        let map = EnvMap::from_fn(MapShape::equirect(32), |d| {
            let v = 0.5 + 0.5 * d.z.max(0.0) as f32;
            [v, v, v]
        });
        let f = find_lights(&map).unwrap();
        assert!(f.sources.is_empty(), "{}", f.json);
        let m = exact(&map, 8, &[]).irradiance;
        assert_eq!(
            without_sources(&m, Lobe::Irradiance, &f.sources).data(),
            m.data()
        );
    }

    #[test]
    fn ktx2_levels_frame_and_values() {
        let irr = EnvMap::from_fn(MapShape::cube(8), |d| {
            [d.x as f32 + 2.0, d.y as f32 + 2.0, d.z as f32 + 2.0]
        });
        let s1 = EnvMap::from_fn(MapShape::angular(16), |d| [d.z as f32 + 1.0; 3]);
        let s2 = EnvMap::from_fn(MapShape::angular(16), |d| [d.x as f32 + 1.0; 3]);
        let (p, i) = engine_ktx2(&irr, &[(4.0, &s1), (64.0, &s2)], None, false).unwrap();
        let pc = ktx2::decode_cube(&p).unwrap();
        // Sharpest lobe first (mip 0), halving sizes.
        assert_eq!(pc.levels.len(), 2);
        assert_eq!(pc.levels[0].shape(), MapShape::cube(8));
        assert_eq!(pc.levels[1].shape(), MapShape::cube(4));
        let lv: serde_json::Value =
            serde_json::from_str(pc.value("envlight:levels").unwrap()).unwrap();
        assert_eq!(lv[0]["shininess"], 64.0);
        assert_eq!(pc.value("envlight:frame"), Some(FRAME_Y_UP));
        // The frame: engine direction c holds envlight's (c_x, −c_z, c_y); irradiance is a
        // texel permutation, so the value is exact.
        let ic = ktx2::decode_cube(&i).unwrap();
        let c = DVec3::new(0.2, 0.9, -0.3).normalize();
        let e = DVec3::new(c.x, -c.z, c.y);
        let s = ic.levels[0].shape();
        let (ci, cj) = s.nearest_pixel(c);
        let (ei, ej) = s.nearest_pixel(e);
        assert_eq!(
            ic.levels[0].data()[cj * s.width + ci],
            irr.data()[ej * s.width + ei]
        );
        // Half floats refuse values above 65504 (typed error, no panic).
        let big = EnvMap::constant(MapShape::cube(4), [1e6; 3]);
        assert!(engine_ktx2(&big, &[], None, true).is_err());
        assert!(engine_ktx2(
            &irr,
            &[(1.0, &s1), (2.0, &s1), (3.0, &s1), (4.0, &s1), (5.0, &s1)],
            Some(8),
            false
        )
        .is_err());
    }

    #[test]
    fn three_probe_of_a_constant_map() {
        // L = 1 everywhere: L_00 = ∫ Y_00 dω = 4π · 0.282095, the rest 0.
        let m = EnvMap::constant(MapShape::equirect(64), [1.0; 3]);
        let j: serde_json::Value =
            serde_json::from_str(&three_probe_json(&m, "one").unwrap()).unwrap();
        let sh = j["object"]["sh"].as_array().unwrap();
        assert_eq!(sh.len(), 27);
        let l00 = sh[0].as_f64().unwrap();
        assert!(
            (l00 - 4.0 * std::f64::consts::PI * 0.282_094_791_773_878_1).abs() < 1e-9,
            "{l00}"
        );
        // Higher bands vanish up to the pixel-centre quadrature of the 64-row map (~1e-4 of L_00).
        let worst = sh[3..]
            .iter()
            .map(|v| v.as_f64().unwrap().abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-3 * l00, "{worst:e}");
        assert_eq!(j["object"]["type"], "LightProbe");
    }
}
