//! KTX 2.0 cube maps with mip chains (Khronos KTX 2.0 specification), the container engines load
//! prefiltered environments from (three.js `KTX2Loader`, Filament, Babylon.js, glTF-IBL-Sampler).
//!
//! Written: uncompressed `VK_FORMAT_R16G16B16A16_SFLOAT` (97) or `VK_FORMAT_R32G32B32A32_SFLOAT`
//! (109), faceCount 6 in the KTX/Vulkan order +X −X +Y −Y +Z −Z, each face's rows top to bottom as the
//! Vulkan cube table orients them (the same table as envlight's [`Layout::Cube`]), alpha = 1, a basic
//! data format descriptor (RGBSDA, BT.709 primaries, linear transfer), levels stored smallest first
//! with their 8/16-byte alignment, key/value data sorted by key. Radiance units are the maps'.
//!
//! The maps handed to [`encode_cube`] are cube-layout [`EnvMap`]s already in the file frame; the
//! callers put them in the engines' y-up frame ([`Frame::Y_UP`]: texel direction c holds envlight's
//! radiance from (c_x, −c_z, c_y)). [`decode_cube`] reads back exactly these files (any other format,
//! supercompression or layout is a typed error), with every allocation bounded by the file's size.
//!
//! [`Layout::Cube`]: crate::Layout::Cube
//! [`Frame::Y_UP`]: crate::Frame::Y_UP

use crate::{EnvMap, MapShape};

/// The 12-byte KTX 2.0 identifier.
pub const IDENTIFIER: [u8; 12] = [
    0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A,
];

/// Texel formats envlight writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Ktx2Format {
    /// `VK_FORMAT_R16G16B16A16_SFLOAT`: half floats (values above 65504 are refused).
    Rgba16F,
    /// `VK_FORMAT_R32G32B32A32_SFLOAT`: lossless for envlight's f32 maps.
    Rgba32F,
}

impl Ktx2Format {
    /// The Vulkan format number.
    pub fn vk_format(self) -> u32 {
        match self {
            Ktx2Format::Rgba16F => 97,
            Ktx2Format::Rgba32F => 109,
        }
    }

    fn of_vk(v: u32) -> Option<Ktx2Format> {
        match v {
            97 => Some(Ktx2Format::Rgba16F),
            109 => Some(Ktx2Format::Rgba32F),
            _ => None,
        }
    }

    /// Bytes per channel (the header's typeSize).
    pub fn type_size(self) -> usize {
        match self {
            Ktx2Format::Rgba16F => 2,
            Ktx2Format::Rgba32F => 4,
        }
    }

    /// Bytes per texel.
    pub fn texel_size(self) -> usize {
        4 * self.type_size()
    }

    /// The Vulkan name.
    pub fn name(self) -> &'static str {
        match self {
            Ktx2Format::Rgba16F => "R16G16B16A16_SFLOAT",
            Ktx2Format::Rgba32F => "R32G32B32A32_SFLOAT",
        }
    }
}

/// A decoded cube map: levels as cube-layout maps (N × 6N, in the file's frame) and key/value pairs.
#[derive(Clone, Debug)]
pub struct Ktx2Cube {
    /// Texel format.
    pub format: Ktx2Format,
    /// Mip levels, largest first.
    pub levels: Vec<EnvMap>,
    /// Key/value entries in file order; values without their trailing NUL.
    pub key_values: Vec<(String, Vec<u8>)>,
}

impl Ktx2Cube {
    /// The value of `key` as UTF-8 text, if present.
    pub fn value(&self, key: &str) -> Option<&str> {
        self.key_values
            .iter()
            .find(|(k, _)| k == key)
            .and_then(|(_, v)| std::str::from_utf8(v).ok())
    }
}

/// Most mip levels accepted (a 32768² face has 16).
pub const MAX_LEVELS: usize = 16;

fn pad_to(buf: &mut Vec<u8>, align: usize) {
    while buf.len() % align != 0 {
        buf.push(0);
    }
}

fn lcm4(n: usize) -> usize {
    if n % 4 == 0 {
        n
    } else {
        n * 4
    }
}

/// What `envlight:frame` says of the files envlight writes (the engines' y-up frame, engine =
/// envlight (x, z, −y)).
pub const FRAME_Y_UP: &str =
    "y-up: texel direction c of the Vulkan cube table holds envlight's radiance from direction (c_x, -c_z, c_y)";

/// A z-up cube map re-indexed into the y-up file frame. Exact: the frame change is a rotation of
/// the cube onto itself, so every texel maps onto one texel (a permutation, no resampling).
pub fn cube_to_frame(map: &crate::EnvMap, frame: crate::Frame) -> crate::EnvMap {
    let s = map.shape();
    let m = frame.to_world();
    let mut out = crate::EnvMap::constant(s, [0.0; 3]);
    for j in 0..s.height {
        for i in 0..s.width {
            let (si, sj) = s.nearest_pixel(m * s.pixel_dir(i, j));
            out.data_mut()[j * s.width + i] = map.data()[sj * s.width + si];
        }
    }
    out
}

/// The files of [`encode_engine_set`]: (the Phong chain, the irradiance), each absent without its maps.
pub type EngineSet = (Option<Vec<u8>>, Option<Vec<u8>>);

/// A z-up map as a y-up cube of face size `n` for the engine files: a cube of that size is
/// re-indexed exactly ([`cube_to_frame`]), anything else resampled.
pub fn engine_cube(m: &crate::EnvMap, n: usize) -> crate::EnvMap {
    use crate::{Frame, Layout, MapShape};
    if m.shape() == MapShape::cube(n) && m.shape().layout == Layout::Cube {
        cube_to_frame(m, Frame::Y_UP)
    } else {
        m.resample(MapShape::cube(n), None, Frame::Z_UP, Frame::Y_UP)
    }
}

/// The engine files of a map set (`envlight export MAPS --format ktx2`, and the web app's export):
/// the Phong maps as one cube whose mip chain holds one lobe per level, sharpest first, at face
/// size `size` halving per level (None without Phong maps), and the irradiance as its own cube of
/// face size min(its size, `size`). Maps are envlight's z-up.
pub fn encode_engine_set(
    irradiance: Option<&crate::EnvMap>,
    phong: &[(f64, &crate::EnvMap)],
    size: usize,
    format: Ktx2Format,
) -> Result<EngineSet, String> {
    let mut spec: Vec<(f64, &crate::EnvMap)> = phong.to_vec();
    spec.sort_by(|x, y| y.0.total_cmp(&x.0));
    if !(1..=8192).contains(&size) || (!spec.is_empty() && size >> (spec.len() - 1) == 0) {
        return Err(format!(
            "face size {size} cannot hold {} mip levels",
            spec.len()
        ));
    }
    let phong = if spec.is_empty() {
        None
    } else {
        let maps: Vec<crate::EnvMap> = spec
            .iter()
            .enumerate()
            .map(|(k, (_, m))| engine_cube(m, size >> k))
            .collect();
        let lj: Vec<_> = spec
            .iter()
            .enumerate()
            .map(|(k, (s, _))| {
                serde_json::json!({"level": k, "lobe": "phong", "shininess": s, "size": size >> k})
            })
            .collect();
        Some(encode_envlight_cube(&maps, format, &serde_json::json!(lj))?)
    };
    let irr = match irradiance {
        Some(m) => {
            let n = m.shape().size().min(size).max(1);
            let lj = serde_json::json!([{"level": 0, "lobe": "irradiance", "size": n}]);
            Some(encode_envlight_cube(&[engine_cube(m, n)], format, &lj)?)
        }
        None => None,
    };
    Ok((phong, irr))
}

/// [`encode_cube`] with envlight's two key/value entries: `envlight:frame` ([`FRAME_Y_UP`]) and
/// `envlight:levels` (per level its lobe, roughness or shininess, as JSON).
pub fn encode_envlight_cube(
    levels: &[crate::EnvMap],
    format: Ktx2Format,
    levels_json: &serde_json::Value,
) -> Result<Vec<u8>, String> {
    let refs: Vec<&crate::EnvMap> = levels.iter().collect();
    let kv = [
        ("envlight:frame", FRAME_Y_UP.to_string()),
        ("envlight:levels", levels_json.to_string()),
    ];
    encode_cube(&refs, format, &kv)
}

/// Encodes cube-layout `levels` (level k must have faces of max(1, N >> k) texels) as a KTX2 cube
/// map; `key_values` (keys other than `KTXwriter`) are written as NUL-terminated UTF-8, sorted.
pub fn encode_cube(
    levels: &[&EnvMap],
    format: Ktx2Format,
    key_values: &[(&str, String)],
) -> Result<Vec<u8>, String> {
    let Some(first) = levels.first() else {
        return Err("a KTX2 cube needs at least one level".into());
    };
    if levels.len() > MAX_LEVELS {
        return Err(format!(
            "{} mip levels (at most {MAX_LEVELS})",
            levels.len()
        ));
    }
    let n = first.shape().width;
    for (k, m) in levels.iter().enumerate() {
        let want = MapShape::cube((n >> k).max(1));
        if m.shape() != want {
            return Err(format!(
                "level {k} is {:?} {}×{}, a mip chain needs a cube of {}² faces",
                m.shape().layout,
                m.shape().width,
                m.shape().height,
                want.width
            ));
        }
    }
    if format == Ktx2Format::Rgba16F {
        for (k, m) in levels.iter().enumerate() {
            if let Some(v) = m.data().iter().flatten().find(|v| v.abs() > 65504.0) {
                return Err(format!(
                    "level {k} holds {v}, beyond half float's 65504: use R32G32B32A32_SFLOAT"
                ));
            }
        }
    }
    let mut kv: Vec<(String, Vec<u8>)> = vec![(
        "KTXwriter".to_string(),
        format!("envlight {}", env!("CARGO_PKG_VERSION")).into_bytes(),
    )];
    for (k, v) in key_values {
        if k.starts_with("KTX") || k.is_empty() || k.contains('\0') {
            return Err(format!("key '{k}' is reserved or invalid"));
        }
        kv.push((k.to_string(), v.clone().into_bytes()));
    }
    kv.sort_by(|a, b| a.0.as_bytes().cmp(b.0.as_bytes()));
    let nlev = levels.len();
    let texel = format.texel_size();
    let header_len = 80 + 24 * nlev;
    let dfd = dfd(format);
    let mut kvd = Vec::new();
    for (k, v) in &kv {
        let len = k.len() + 1 + v.len() + 1;
        kvd.extend_from_slice(&(len as u32).to_le_bytes());
        kvd.extend_from_slice(k.as_bytes());
        kvd.push(0);
        kvd.extend_from_slice(v);
        kvd.push(0);
        pad_to(&mut kvd, 4);
    }
    let dfd_off = header_len;
    let kvd_off = dfd_off + dfd.len();
    let mut data = Vec::new();
    let data_start = kvd_off + kvd.len();
    let align = lcm4(texel);
    let mut index = vec![(0usize, 0usize); nlev];
    for k in (0..nlev).rev() {
        while (data_start + data.len()) % align != 0 {
            data.push(0);
        }
        let off = data_start + data.len();
        for p in levels[k].data() {
            match format {
                Ktx2Format::Rgba32F => {
                    for v in [p[0], p[1], p[2], 1.0] {
                        data.extend_from_slice(&v.to_le_bytes());
                    }
                }
                Ktx2Format::Rgba16F => {
                    for v in [p[0], p[1], p[2], 1.0] {
                        data.extend_from_slice(&half::f16::from_f32(v).to_le_bytes());
                    }
                }
            }
        }
        index[k] = (off, data_start + data.len() - off);
    }
    let mut out = Vec::with_capacity(data_start + data.len());
    out.extend_from_slice(&IDENTIFIER);
    let n32 = n as u32;
    for v in [
        format.vk_format(),
        format.type_size() as u32,
        n32,
        n32,
        0, // pixelDepth
        0, // layerCount: not an array
        6, // faceCount
        nlev as u32,
        0, // supercompressionScheme
        dfd_off as u32,
        dfd.len() as u32,
        kvd_off as u32,
        kvd.len() as u32,
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&0u64.to_le_bytes()); // sgdByteOffset
    out.extend_from_slice(&0u64.to_le_bytes()); // sgdByteLength
    for &(off, len) in &index {
        for v in [off as u64, len as u64, len as u64] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out.extend_from_slice(&dfd);
    out.extend_from_slice(&kvd);
    out.extend_from_slice(&data);
    Ok(out)
}

/// The basic data format descriptor of an RGBA float format (KDF 1.3 §5).
fn dfd(format: Ktx2Format) -> Vec<u8> {
    let bits = 8 * format.type_size() as u32;
    let mut w: Vec<u32> = vec![
        0,                          // vendorId 0 (Khronos), descriptorType 0 (basic)
        2 | (88 << 16),             // versionNumber 2, descriptorBlockSize 24 + 4·16
        1 | (1 << 8) | (1 << 16),   // colorModel RGBSDA, primaries BT.709, transfer linear, flags 0
        0,                          // texel block 1×1×1×1
        format.texel_size() as u32, // bytesPlane0
        0,
    ];
    for (i, ch) in [0u32, 1, 2, 15].iter().enumerate() {
        let dtype = 0x80 | 0x40 | ch; // FLOAT | SIGNED | channel id
        w.push((i as u32 * bits) | ((bits - 1) << 16) | (dtype << 24));
        w.push(0); // sample position
        w.push(0xBF80_0000); // sampleLower −1.0f
        w.push(0x3F80_0000); // sampleUpper 1.0f
    }
    let mut out = Vec::with_capacity(4 + 4 * w.len());
    out.extend_from_slice(&((4 + 4 * w.len()) as u32).to_le_bytes());
    for v in w {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

fn u32_at(b: &[u8], off: usize) -> Result<u32, String> {
    b.get(off..off + 4)
        .map(|s| u32::from_le_bytes(s.try_into().expect("4 bytes")))
        .ok_or_else(|| format!("truncated at byte {off}"))
}

fn u64_at(b: &[u8], off: usize) -> Result<u64, String> {
    b.get(off..off + 8)
        .map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
        .ok_or_else(|| format!("truncated at byte {off}"))
}

/// Decodes a KTX2 cube map of the kind [`encode_cube`] writes. Errors name the problem.
pub fn decode_cube(b: &[u8]) -> Result<Ktx2Cube, String> {
    if b.len() < 80 || b[..12] != IDENTIFIER {
        return Err("not a KTX 2.0 file (identifier missing)".into());
    }
    let h: Vec<u32> = (0..9)
        .map(|i| u32_at(b, 12 + 4 * i))
        .collect::<Result<_, _>>()?;
    let (vk, _type_size, w, ht, depth, layers, faces, nlev, sc) =
        (h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let format = Ktx2Format::of_vk(vk).ok_or_else(|| {
        format!("vkFormat {vk} is not one envlight reads (97 R16G16B16A16_SFLOAT, 109 R32G32B32A32_SFLOAT)")
    })?;
    if faces != 6 || w != ht || depth != 0 || layers > 1 {
        return Err(format!(
            "not a cube map (faces {faces}, {w}×{ht}, depth {depth}, layers {layers})"
        ));
    }
    if sc != 0 {
        return Err(format!("supercompression scheme {sc} is not supported"));
    }
    if w == 0 || w > 32768 {
        return Err(format!("face size {w} outside 1..=32768"));
    }
    let nlev = nlev.max(1) as usize;
    if nlev > MAX_LEVELS || (w as usize >> (nlev - 1)) == 0 {
        return Err(format!("{nlev} mip levels for a face of {w}"));
    }
    let kvd_off = u32_at(b, 56)? as usize;
    let kvd_len = u32_at(b, 60)? as usize;
    let mut levels = Vec::with_capacity(nlev);
    for k in 0..nlev {
        let off = u64_at(b, 80 + 24 * k)?;
        let len = u64_at(b, 88 + 24 * k)?;
        let n = (w as usize >> k).max(1);
        let want = (6 * n * n * format.texel_size()) as u64;
        if len != want {
            return Err(format!(
                "level {k}: {len} bytes, a {n}² cube of {} needs {want}",
                format.name()
            ));
        }
        // The level must lie inside the file: allocations stay bounded by the file's size.
        let end = off
            .checked_add(len)
            .filter(|&e| e <= b.len() as u64)
            .ok_or_else(|| {
                format!("level {k} ({len} bytes at {off}) runs past the end of the file")
            })?;
        let bytes = &b[off as usize..end as usize];
        let ts = format.type_size();
        let data: Vec<[f32; 3]> = bytes
            .chunks_exact(format.texel_size())
            .map(|t| {
                let ch = |c: usize| -> f32 {
                    let s = &t[c * ts..(c + 1) * ts];
                    match format {
                        Ktx2Format::Rgba32F => f32::from_le_bytes(s.try_into().expect("4 bytes")),
                        Ktx2Format::Rgba16F => {
                            half::f16::from_le_bytes(s.try_into().expect("2 bytes")).to_f32()
                        }
                    }
                };
                [ch(0), ch(1), ch(2)]
            })
            .collect();
        levels.push(EnvMap::from_data(MapShape::cube(n), data).expect("sized above"));
    }
    let mut key_values = Vec::new();
    let kvd = b
        .get(kvd_off..kvd_off.saturating_add(kvd_len))
        .ok_or("key/value data runs past the end of the file")?;
    let mut p = 0;
    while p + 4 <= kvd.len() {
        let len = u32_at(kvd, p)? as usize;
        let entry = kvd
            .get(p + 4..p + 4 + len)
            .ok_or("key/value entry runs past its block")?;
        let nul = entry
            .iter()
            .position(|&c| c == 0)
            .ok_or("key/value entry without a NUL after the key")?;
        let key = String::from_utf8(entry[..nul].to_vec()).map_err(|_| "key is not UTF-8")?;
        let mut val = entry[nul + 1..].to_vec();
        if val.last() == Some(&0) {
            val.pop();
        }
        key_values.push((key, val));
        p += 4 + len;
        p = p.div_ceil(4) * 4;
    }
    Ok(Ktx2Cube {
        format,
        levels,
        key_values,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain(n: usize, levels: usize) -> Vec<EnvMap> {
        (0..levels)
            .map(|k| {
                let s = MapShape::cube((n >> k).max(1));
                let mut i = 0u32;
                EnvMap::from_fn(s, |d| {
                    i += 1;
                    [d.x as f32 + k as f32, i as f32 * 0.37, 1e-3 * d.z as f32]
                })
            })
            .collect()
    }

    #[test]
    fn round_trip_f32_is_bit_exact_and_f16_within_rounding() {
        let maps = chain(8, 4);
        let refs: Vec<&EnvMap> = maps.iter().collect();
        let kv = [("envlight:levels", "[1,2,3,4]".to_string())];
        let b = encode_cube(&refs, Ktx2Format::Rgba32F, &kv).unwrap();
        let c = decode_cube(&b).unwrap();
        assert_eq!(c.levels.len(), 4);
        for (a, m) in c.levels.iter().zip(&maps) {
            assert_eq!(a.data(), m.data());
        }
        assert_eq!(c.value("envlight:levels"), Some("[1,2,3,4]"));
        assert!(c.value("KTXwriter").unwrap().starts_with("envlight"));
        let b = encode_cube(&refs, Ktx2Format::Rgba16F, &kv).unwrap();
        let c = decode_cube(&b).unwrap();
        for (a, m) in c.levels.iter().zip(&maps) {
            for (p, q) in a.data().iter().flatten().zip(m.data().iter().flatten()) {
                // Half floats: 11 significant bits, relative rounding ≤ 2^-11 (normal range).
                assert!((p - q).abs() <= q.abs() * 4.9e-4 + 6.1e-5 * 0.5, "{p} {q}");
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let maps = chain(8, 2);
        assert!(encode_cube(&[&maps[0], &maps[0]], Ktx2Format::Rgba32F, &[]).is_err());
        assert!(encode_cube(&[], Ktx2Format::Rgba32F, &[]).is_err());
        let big = EnvMap::constant(MapShape::cube(2), [1e6, 0.0, 0.0]);
        assert!(encode_cube(&[&big], Ktx2Format::Rgba16F, &[]).is_err());
        let good = encode_cube(&[&maps[0], &maps[1]], Ktx2Format::Rgba32F, &[]).unwrap();
        for cut in [0, 11, 79, 200, good.len() - 1] {
            assert!(decode_cube(&good[..cut]).is_err(), "truncated at {cut}");
        }
        let mut bad = good.clone();
        bad[12] = 37; // vkFormat R8G8B8A8_UNORM
        assert!(decode_cube(&bad).is_err());
        let mut bad = good.clone();
        bad[88..96].copy_from_slice(&u64::MAX.to_le_bytes()); // level 0 byteLength absurd
        assert!(decode_cube(&bad).is_err());
    }
}
