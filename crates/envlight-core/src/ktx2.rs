//! KTX 2.0 cube maps with mip chains (Khronos KTX 2.0 specification), the container engines load
//! prefiltered environments from (three.js `KTX2Loader`, Filament, Babylon.js, glTF-IBL-Sampler).
//!
//! Written: uncompressed `VK_FORMAT_R16G16B16A16_SFLOAT` (97), `VK_FORMAT_R32G32B32A32_SFLOAT`
//! (109) or `VK_FORMAT_B10G11R11_UFLOAT_PACK32` (122), faceCount 6 in the KTX/Vulkan order
//! +X −X +Y −Y +Z −Z, each face's rows top to bottom as the Vulkan cube table orients them (the same
//! table as envlight's [`Layout::Cube`]), alpha = 1 (the RGBA formats), a basic data format
//! descriptor (RGBSDA, BT.709 primaries, linear transfer), levels stored smallest first with their
//! 4/8/16-byte alignment, key/value data sorted by key. Radiance units are the maps'.
//!
//! `B10G11R11_UFLOAT_PACK32` packs R, G and B into one little-endian u32 (R bits 0–10, G 11–21,
//! B 22–31) as the unsigned floats of the Khronos Data Format spec (§10.3/10.4, "Unsigned 11-bit /
//! 10-bit floating-point numbers"): 5-bit exponent (bias 15), no sign, 6-bit (R, G) or 5-bit (B)
//! mantissa, rounded to nearest even — relative error ≤ 2⁻⁷ (R, G) and 2⁻⁶ (B) above 2⁻¹⁴. It holds
//! no negative or non-finite radiance: NaN, ±Inf and negative values become 0 and values above a
//! channel's largest finite value (65024 for R/G, 64512 for B) become that value, both counted
//! ([`PackStats`]).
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
    /// `VK_FORMAT_B10G11R11_UFLOAT_PACK32`: 4 bytes per texel, unsigned 11/11/10-bit floats
    /// (values clamped to [0, 65024] and counted, [`PackStats`]).
    B10G11R11UFloat,
}

impl Ktx2Format {
    /// The Vulkan format number.
    pub fn vk_format(self) -> u32 {
        match self {
            Ktx2Format::Rgba16F => 97,
            Ktx2Format::Rgba32F => 109,
            Ktx2Format::B10G11R11UFloat => 122,
        }
    }

    fn of_vk(v: u32) -> Option<Ktx2Format> {
        match v {
            97 => Some(Ktx2Format::Rgba16F),
            109 => Some(Ktx2Format::Rgba32F),
            122 => Some(Ktx2Format::B10G11R11UFloat),
            _ => None,
        }
    }

    /// The header's typeSize: bytes per channel, or per packed word for `_PACK32` (KTX 2.0 §3.2).
    pub fn type_size(self) -> usize {
        match self {
            Ktx2Format::Rgba16F => 2,
            Ktx2Format::Rgba32F | Ktx2Format::B10G11R11UFloat => 4,
        }
    }

    /// Bytes per texel.
    pub fn texel_size(self) -> usize {
        match self {
            Ktx2Format::B10G11R11UFloat => 4,
            _ => 4 * self.type_size(),
        }
    }

    /// The Vulkan name.
    pub fn name(self) -> &'static str {
        match self {
            Ktx2Format::Rgba16F => "R16G16B16A16_SFLOAT",
            Ktx2Format::Rgba32F => "R32G32B32A32_SFLOAT",
            Ktx2Format::B10G11R11UFloat => "B10G11R11_UFLOAT_PACK32",
        }
    }
}

/// What packing into an unsigned format changed (only `B10G11R11_UFLOAT_PACK32` changes values):
/// channel values that were NaN, ±Inf or negative (written as 0, [`crate::SanitizeStats`]'s
/// counts) and finite values above the channel's largest finite value (written as that value).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct PackStats {
    /// NaN / ±Inf / negative channel values written as 0.
    pub invalid: crate::SanitizeStats,
    /// Channel values above 65024 (R, G) or 64512 (B) written as that maximum.
    pub clamped: u64,
}

impl PackStats {
    /// Whether any value was changed beyond rounding.
    pub fn any(&self) -> bool {
        self.clamped > 0 || self.invalid.total() > 0
    }

    fn add(&mut self, o: PackStats) {
        self.clamped += o.clamped;
        self.invalid.nan += o.invalid.nan;
        self.invalid.inf += o.invalid.inf;
        self.invalid.negative += o.invalid.negative;
    }
}

impl std::fmt::Display for PackStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} channel values above the format's maximum clamped to it (65024 R/G, 64512 B); {}",
            self.clamped, self.invalid
        )
    }
}

/// Largest finite unsigned 11-bit float (exponent 30, mantissa 63): 2¹⁵·(1 + 63/64).
pub const UF11_MAX: f32 = 65024.0;
/// Largest finite unsigned 10-bit float (exponent 30, mantissa 31): 2¹⁵·(1 + 31/32).
pub const UF10_MAX: f32 = 64512.0;

/// An f32 in [0, the format's max] as an unsigned float with a 5-bit exponent (bias 15) and
/// `mbits` mantissa bits (6: 11-bit, 5: 10-bit), rounded to nearest, ties to even. Values outside
/// that range are the caller's ([`pack_b10g11r11`] clamps and counts them).
pub fn f32_to_ufloat(v: f32, mbits: u32) -> u32 {
    debug_assert!(v >= 0.0 && v.is_finite());
    let bits = v.to_bits();
    let exp = (bits >> 23) & 0xFF;
    let man = bits & 0x7F_FFFF;
    // Round-to-nearest-even of `x` shifted right by `shift` bits.
    let rne = |x: u32, shift: u32| -> u32 {
        if shift == 0 {
            return x;
        }
        if shift > 24 {
            return 0; // x < 2^24 ≤ half an output step
        }
        let q = x >> shift;
        let r = x & ((1 << shift) - 1);
        let half = 1 << (shift - 1);
        q + u32::from(r > half || (r == half && q & 1 == 1))
    };
    if exp >= 113 {
        // Normal in the target (unbiased exponent ≥ −14): exponent and mantissa side by side, so a
        // mantissa carry moves into the exponent.
        let e = exp - 112;
        rne((e << 23) | man, 23 - mbits)
    } else if exp == 0 {
        0 // f32 subnormals are below 2⁻¹²⁶, far under half the smallest subnormal (2⁻²¹)
    } else {
        // Subnormal in the target: M = value · 2^(14 + mbits), from the full 24-bit significand.
        rne(man | 0x80_0000, 136 - mbits - exp)
    }
}

/// The unsigned float `code` (5-bit exponent, `mbits` mantissa bits) as an f32 (exact).
pub fn ufloat_to_f32(code: u32, mbits: u32) -> f32 {
    let e = code >> mbits;
    let m = code & ((1 << mbits) - 1);
    match e {
        0 => m as f32 * (2f32).powi(-14 - mbits as i32),
        31 if m == 0 => f32::INFINITY,
        31 => f32::NAN,
        _ => (1.0 + m as f32 / (1u32 << mbits) as f32) * (2f32).powi(e as i32 - 15),
    }
}

/// Packs linear RGB as `B10G11R11_UFLOAT_PACK32` (R in bits 0–10, G 11–21, B 22–31), counting in
/// `st` the values that are not representable (NaN/±Inf/negative → 0, above max → max).
pub fn pack_b10g11r11(rgb: [f32; 3], st: &mut PackStats) -> u32 {
    let mut word = 0;
    for (c, &v) in rgb.iter().enumerate() {
        let (mbits, max, shift) = [(6, UF11_MAX, 0), (6, UF11_MAX, 11), (5, UF10_MAX, 22)][c];
        let v = if v.is_nan() {
            st.invalid.nan += 1;
            0.0
        } else if v.is_infinite() {
            st.invalid.inf += 1;
            0.0
        } else if v < 0.0 {
            st.invalid.negative += 1;
            0.0
        } else if v > max {
            st.clamped += 1;
            max
        } else {
            v
        };
        word |= f32_to_ufloat(v, mbits) << shift;
    }
    word
}

/// Unpacks a `B10G11R11_UFLOAT_PACK32` word.
pub fn unpack_b10g11r11(word: u32) -> [f32; 3] {
    [
        ufloat_to_f32(word & 0x7FF, 6),
        ufloat_to_f32((word >> 11) & 0x7FF, 6),
        ufloat_to_f32(word >> 22, 5),
    ]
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
    while !buf.len().is_multiple_of(align) {
        buf.push(0);
    }
}

fn lcm4(n: usize) -> usize {
    if n.is_multiple_of(4) {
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
    encode_engine_set_counted(irradiance, phong, size, format).map(|(set, _)| set)
}

/// [`encode_engine_set`], also returning what packing changed over both files ([`PackStats`]).
pub fn encode_engine_set_counted(
    irradiance: Option<&crate::EnvMap>,
    phong: &[(f64, &crate::EnvMap)],
    size: usize,
    format: Ktx2Format,
) -> Result<(EngineSet, PackStats), String> {
    let mut stats = PackStats::default();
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
        let (b, st) = encode_envlight_cube_counted(&maps, format, &serde_json::json!(lj))?;
        stats.add(st);
        Some(b)
    };
    let irr = match irradiance {
        Some(m) => {
            let n = m.shape().size().min(size).max(1);
            let lj = serde_json::json!([{"level": 0, "lobe": "irradiance", "size": n}]);
            let (b, st) = encode_envlight_cube_counted(&[engine_cube(m, n)], format, &lj)?;
            stats.add(st);
            Some(b)
        }
        None => None,
    };
    Ok(((phong, irr), stats))
}

/// [`encode_cube`] with envlight's two key/value entries: `envlight:frame` ([`FRAME_Y_UP`]) and
/// `envlight:levels` (per level its lobe, roughness or shininess, as JSON).
pub fn encode_envlight_cube(
    levels: &[crate::EnvMap],
    format: Ktx2Format,
    levels_json: &serde_json::Value,
) -> Result<Vec<u8>, String> {
    encode_envlight_cube_counted(levels, format, levels_json).map(|(b, _)| b)
}

/// [`encode_envlight_cube`], also returning what packing changed ([`PackStats`]).
pub fn encode_envlight_cube_counted(
    levels: &[crate::EnvMap],
    format: Ktx2Format,
    levels_json: &serde_json::Value,
) -> Result<(Vec<u8>, PackStats), String> {
    let refs: Vec<&crate::EnvMap> = levels.iter().collect();
    let kv = [
        ("envlight:frame", FRAME_Y_UP.to_string()),
        ("envlight:levels", levels_json.to_string()),
    ];
    encode_cube_counted(&refs, format, &kv)
}

/// Encodes cube-layout `levels` (level k must have faces of max(1, N >> k) texels) as a KTX2 cube
/// map; `key_values` (keys other than `KTXwriter`) are written as NUL-terminated UTF-8, sorted.
/// What `B10G11R11_UFLOAT_PACK32` could not hold is dropped silently here: callers that report it
/// use [`encode_cube_counted`].
pub fn encode_cube(
    levels: &[&EnvMap],
    format: Ktx2Format,
    key_values: &[(&str, String)],
) -> Result<Vec<u8>, String> {
    encode_cube_counted(levels, format, key_values).map(|(b, _)| b)
}

/// [`encode_cube`], also returning what packing changed (all zero for the RGBA float formats).
pub fn encode_cube_counted(
    levels: &[&EnvMap],
    format: Ktx2Format,
    key_values: &[(&str, String)],
) -> Result<(Vec<u8>, PackStats), String> {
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
    let mut stats = PackStats::default();
    let mut index = vec![(0usize, 0usize); nlev];
    for k in (0..nlev).rev() {
        while !(data_start + data.len()).is_multiple_of(align) {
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
                Ktx2Format::B10G11R11UFloat => {
                    data.extend_from_slice(&pack_b10g11r11(*p, &mut stats).to_le_bytes());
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
    Ok((out, stats))
}

/// The basic data format descriptor (KDF 1.3 §5): one sample per channel, FLOAT; SIGNED with
/// sampleLower −1.0 for the SFLOAT formats, unsigned with sampleLower 0.0 for the UFLOAT one
/// (KDF §5.18: float samples give the values that map to the [0, 1] / [−1, 1] range, here 1.0).
fn dfd(format: Ktx2Format) -> Vec<u8> {
    // (bit offset, bit length, channel id) per sample; RGBSDA ids R 0, G 1, B 2, A 15.
    let (samples, signed): (Vec<(u32, u32, u32)>, bool) = match format {
        Ktx2Format::B10G11R11UFloat => (vec![(0, 11, 0), (11, 11, 1), (22, 10, 2)], false),
        _ => {
            let bits = 8 * format.type_size() as u32;
            let s = [0u32, 1, 2, 15]
                .iter()
                .enumerate()
                .map(|(i, &ch)| (i as u32 * bits, bits, ch))
                .collect();
            (s, true)
        }
    };
    let mut w: Vec<u32> = vec![
        0,                                            // vendorId 0 (Khronos), descriptorType 0 (basic)
        2 | ((24 + 16 * samples.len() as u32) << 16), // versionNumber 2, descriptorBlockSize
        1 | (1 << 8) | (1 << 16), // colorModel RGBSDA, primaries BT.709, transfer linear, flags 0
        0,                        // texel block 1×1×1×1
        format.texel_size() as u32, // bytesPlane0
        0,
    ];
    for (off, len, ch) in samples {
        let dtype = 0x80 | if signed { 0x40 } else { 0 } | ch; // FLOAT [| SIGNED] | channel id
        w.push(off | ((len - 1) << 16) | (dtype << 24));
        w.push(0); // sample position
        w.push(if signed { 0xBF80_0000 } else { 0 }); // sampleLower −1.0f / 0.0f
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
        format!("vkFormat {vk} is not one envlight reads (97 R16G16B16A16_SFLOAT, 109 R32G32B32A32_SFLOAT, 122 B10G11R11_UFLOAT_PACK32)")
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
                let s = |c: usize| &t[c * ts..(c + 1) * ts];
                match format {
                    Ktx2Format::Rgba32F => {
                        [0, 1, 2].map(|c| f32::from_le_bytes(s(c).try_into().expect("4 bytes")))
                    }
                    Ktx2Format::Rgba16F => [0, 1, 2].map(|c| {
                        half::f16::from_le_bytes(s(c).try_into().expect("2 bytes")).to_f32()
                    }),
                    Ktx2Format::B10G11R11UFloat => {
                        unpack_b10g11r11(u32::from_le_bytes(s(0).try_into().expect("4 bytes")))
                    }
                }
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

    /// The Khronos Data Format spec's unsigned float (§10.3/10.4), in f64, written from the
    /// formula and independent of [`ufloat_to_f32`]: E = 0 → 2⁻¹⁴·M/2^m; 0 < E < 31 →
    /// 2^(E−15)·(1 + M/2^m); E = 31 → Inf (M = 0) / NaN.
    fn spec_decode(code: u32, mbits: u32) -> f64 {
        let (e, m) = (code >> mbits, code & ((1 << mbits) - 1));
        let frac = m as f64 / f64::from(1u32 << mbits);
        if e == 0 {
            2f64.powi(-14) * frac
        } else if e < 31 {
            2f64.powi(e as i32 - 15) * (1.0 + frac)
        } else if m == 0 {
            f64::INFINITY
        } else {
            f64::NAN
        }
    }

    /// The nearest finite code by exhaustive search; ties to the even code.
    fn brute_nearest(v: f64, mbits: u32) -> u32 {
        let mut best = 0u32;
        for c in 1..(31u32 << mbits) {
            let (d, db) = (
                (spec_decode(c, mbits) - v).abs(),
                (spec_decode(best, mbits) - v).abs(),
            );
            if d < db || (d == db && c % 2 == 0) {
                best = c;
            }
        }
        best
    }

    #[test]
    fn ufloat_known_bit_patterns() {
        // 1.0 = 2^0: E = 15, M = 0.
        assert_eq!(f32_to_ufloat(1.0, 6), 15 << 6);
        assert_eq!(f32_to_ufloat(1.0, 5), 15 << 5);
        assert_eq!(f32_to_ufloat(0.5, 6), 0x380);
        // Largest finite: E = 30, M all ones.
        assert_eq!(f32_to_ufloat(UF11_MAX, 6), 0x7BF);
        assert_eq!(f32_to_ufloat(UF10_MAX, 5), 0x3DF);
        // Smallest normal 2⁻¹⁴ and smallest subnormal 2⁻¹⁴·2⁻ᵐ.
        assert_eq!(f32_to_ufloat(2f32.powi(-14), 6), 0x40);
        assert_eq!(f32_to_ufloat(2f32.powi(-14), 5), 0x20);
        assert_eq!(f32_to_ufloat(2f32.powi(-20), 6), 1);
        assert_eq!(f32_to_ufloat(2f32.powi(-19), 5), 1);
        // Half the smallest subnormal is a tie: to even, 0; just above it, 1.
        assert_eq!(f32_to_ufloat(2f32.powi(-21), 6), 0);
        assert_eq!(f32_to_ufloat(2f32.powi(-21).next_up(), 6), 1);
        assert_eq!(f32_to_ufloat(0.0, 6), 0);
        // (1, 1, 1) packed: R 0x3C0 | G 0x3C0 << 11 | B 0x1E0 << 22.
        let mut st = PackStats::default();
        assert_eq!(pack_b10g11r11([1.0; 3], &mut st), 0x781E_03C0);
        assert!(!st.any());
        assert_eq!(unpack_b10g11r11(0x781E_03C0), [1.0; 3]);
        assert_eq!(ufloat_to_f32(0x7C0, 6), f32::INFINITY);
        assert!(ufloat_to_f32(0x7C1, 6).is_nan());
    }

    #[test]
    fn ufloat_rounds_to_the_nearest_code_ties_to_even() {
        for mbits in [6u32, 5] {
            // The decoder against the spec formula on every code.
            for c in 0..(32u32 << mbits) {
                let (a, b) = (ufloat_to_f32(c, mbits) as f64, spec_decode(c, mbits));
                assert!(
                    a == b || (a.is_nan() && b.is_nan()),
                    "code {c:#x}: {a} vs {b}"
                );
            }
            // Every midpoint between neighbouring finite codes (exact in f32: m + 1 bits), the
            // f32 values either side of it, and log-uniform values over the whole range.
            let mut vals = Vec::new();
            for c in 0..(31u32 << mbits) - 1 {
                let mid = (0.5 * (spec_decode(c, mbits) + spec_decode(c + 1, mbits))) as f32;
                vals.extend([mid, mid.next_up(), mid.next_down()]);
            }
            let mut x = 0x9E37_79B9_7F4A_7C15u64;
            for _ in 0..4000 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let u = (x >> 11) as f64 / (1u64 << 53) as f64;
                vals.push(2f64.powf(-24.0 + 40.0 * u).min(64512.0) as f32);
            }
            for v in vals {
                let want = brute_nearest(v as f64, mbits);
                assert_eq!(
                    f32_to_ufloat(v, mbits),
                    want,
                    "{v:e} with {mbits} mantissa bits"
                );
            }
        }
    }

    #[test]
    fn b10g11r11_counts_what_it_cannot_hold() {
        let mut st = PackStats::default();
        let w = pack_b10g11r11([f32::NAN, f32::INFINITY, -1.0], &mut st);
        assert_eq!(w, 0);
        assert_eq!(
            (
                st.invalid.nan,
                st.invalid.inf,
                st.invalid.negative,
                st.clamped
            ),
            (1, 1, 1, 0)
        );
        let mut st = PackStats::default();
        let w = pack_b10g11r11([UF11_MAX, 65025.0, 64600.0], &mut st);
        assert_eq!(unpack_b10g11r11(w), [UF11_MAX, UF11_MAX, UF10_MAX]);
        assert_eq!(
            (st.clamped, st.invalid.total()),
            (2, 0),
            "65025 (G) and 64600 (B) clamped"
        );
        let mut st = PackStats::default();
        pack_b10g11r11([f32::NEG_INFINITY, 1e30, UF10_MAX], &mut st);
        assert_eq!((st.invalid.inf, st.clamped), (1, 1));
    }

    #[test]
    fn b10g11r11_round_trip_within_its_rounding_and_its_dfd() {
        let mut maps = chain(8, 4);
        maps[1].data_mut()[3] = [3e-7, 1e4, 7e-5]; // subnormal R, large G
        let refs: Vec<&EnvMap> = maps.iter().collect();
        let (b, st) = encode_cube_counted(&refs, Ktx2Format::B10G11R11UFloat, &[]).unwrap();
        // chain() has negative x and z components: those are counted, the rest round-trips.
        let negatives = maps
            .iter()
            .flat_map(|m| m.data().iter().flatten())
            .filter(|v| **v < 0.0)
            .count();
        assert_eq!(st.invalid.negative as usize, negatives);
        assert!(negatives > 0 && st.clamped == 0);
        let c = decode_cube(&b).unwrap();
        assert_eq!(c.format, Ktx2Format::B10G11R11UFloat);
        for (a, m) in c.levels.iter().zip(&maps) {
            for (p, q) in a.data().iter().zip(m.data()) {
                for ch in 0..3 {
                    let mbits = if ch == 2 { 5 } else { 6 };
                    let q = q[ch].max(0.0);
                    // Round to nearest: half a step, 2^-(m+1) relative above 2⁻¹⁴ (2⁻⁷ for
                    // R/G, 2⁻⁶ for B), half the subnormal step 2^-(15+m) below.
                    let tol = q * 2f32.powi(-mbits - 1) + 2f32.powi(-15 - mbits);
                    assert!((p[ch] - q).abs() <= tol, "{} vs {q}", p[ch]);
                }
            }
        }
        // Header: vkFormat 122, typeSize 4; level 0 holds 6·8² 4-byte words.
        assert_eq!(u32_at(&b, 12).unwrap(), 122);
        assert_eq!(u32_at(&b, 16).unwrap(), 4);
        assert_eq!(u64_at(&b, 88).unwrap(), 6 * 64 * 4);
        // DFD: totalSize 76, block size 72, RGBSDA/BT.709/linear, bytesPlane0 4, three samples
        // R [0, 11), G [11, 22), B [22, 32), FLOAT and unsigned, lower 0.0, upper 1.0.
        let d = u32_at(&b, 48).unwrap() as usize;
        assert_eq!(u32_at(&b, 52).unwrap(), 76);
        let w: Vec<u32> = (0..19).map(|i| u32_at(&b, d + 4 * i).unwrap()).collect();
        assert_eq!(&w[..7], &[76, 0, 2 | (72 << 16), 0x0001_0101, 0, 4, 0]);
        for (k, (off, len, ch)) in [(0u32, 11u32, 0u32), (11, 11, 1), (22, 10, 2)]
            .into_iter()
            .enumerate()
        {
            let s = &w[7 + 4 * k..11 + 4 * k];
            assert_eq!(
                s,
                &[
                    off | ((len - 1) << 16) | ((0x80 | ch) << 24),
                    0,
                    0,
                    0x3F80_0000
                ]
            );
        }
    }
}
