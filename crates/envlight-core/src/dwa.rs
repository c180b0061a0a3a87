//! A decoder for OpenEXR's lossy DWAA (32 scanlines per chunk) and DWAB (256) compressions, which
//! the `exr` crate does not implement. Pure computation (no I/O), so it also runs in the web app's
//! wasm build.
//!
//! Written from the format as OpenEXR 3.x implements it (`internal_dwa_*.h`, `internal_huf.c`),
//! to give the same bits as OpenEXR's own decoder:
//!
//! * each chunk starts with 11 little-endian u64 counters, then (version 2) the channel
//!   classification rules, then four streams: UNKNOWN (zlib, channels copied verbatim), AC
//!   (OpenEXR's static Huffman "huf", or zlib), DC (zlib + ZIP's predictor and byte interleave)
//!   and RLE (zlib over EXR RLE over byte planes);
//! * LOSSY_DCT channels are 8×8 blocks of half-float DCT coefficients (zig-zag order, run-length
//!   coded AC), transformed back with OpenEXR's inverse DCT, colour-converted from Y'CbCr to
//!   R'G'B' where R, G, B of one layer are grouped, rounded to half and mapped from DWA's
//!   nonlinear encoding back to linear through the same 65 536-entry table;
//! * OpenEXR's inverse DCT has three code paths (AVX, SSE2, scalar) that differ in the order of
//!   floating-point operations; [`Idct::Avx`] (the default) reproduces the path OpenEXR takes on
//!   any x86-64 CPU with AVX (every such CPU since 2011, and what the fixtures were made with);
//!   the other two are available for files decoded elsewhere.
//!
//! Scanline images only: tiled, deep and multi-part files and subsampled channels are refused
//! with [`DwaError::Unsupported`] naming what is unsupported. Every count and size read from the
//! file is checked against the data and the limits before it is used to index or allocate.

use std::sync::OnceLock;

/// What went wrong; the caller adds the file's name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DwaError {
    /// No OpenEXR magic number.
    #[error("not an OpenEXR file")]
    NotExr,
    /// The header is damaged or truncated.
    #[error("damaged EXR header: {0}")]
    Header(String),
    /// A valid file that uses something this decoder does not implement.
    #[error("unsupported by envlight's DWA decoder: {0}")]
    Unsupported(String),
    /// The image is larger than the limits allow.
    #[error("image of {width}×{height} pixels exceeds the limit ({limit})")]
    TooLarge {
        /// Width from the header.
        width: u64,
        /// Height from the header.
        height: u64,
        /// The limit, in words.
        limit: String,
    },
    /// The chunk offset table is damaged or truncated.
    #[error("damaged EXR chunk offset table: {0}")]
    OffsetTable(String),
    /// A chunk's data is damaged or truncated.
    #[error("damaged DWA chunk for scanline {y}: {what}")]
    Chunk {
        /// First scanline of the chunk (file coordinates).
        y: i64,
        /// What is wrong.
        what: String,
    },
}

/// Limits on what a file may make the decoder allocate.
#[derive(Clone, Copy, Debug)]
pub struct DwaLimits {
    /// Largest accepted width or height.
    pub max_dimension: u64,
    /// Largest accepted pixel count.
    pub max_pixels: u64,
}

impl Default for DwaLimits {
    fn default() -> Self {
        DwaLimits {
            max_dimension: 1 << 16,
            max_pixels: 1 << 27,
        }
    }
}

/// Which of OpenEXR's inverse-DCT code paths to reproduce (they differ in the last bits).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Idct {
    /// OpenEXR on x86-64 with AVX (the usual case today).
    #[default]
    Avx,
    /// OpenEXR on x86-64 without AVX.
    Sse2,
    /// OpenEXR's portable C path (e.g. ARM, or builds without inline assembly).
    Scalar,
}

/// An EXR channel's sample type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelType {
    /// 32-bit unsigned integer.
    Uint,
    /// 16-bit float.
    Half,
    /// 32-bit float.
    Float,
}

impl PixelType {
    fn bytes(self) -> usize {
        match self {
            PixelType::Half => 2,
            _ => 4,
        }
    }
    fn code(self) -> u8 {
        match self {
            PixelType::Uint => 0,
            PixelType::Half => 1,
            PixelType::Float => 2,
        }
    }
}

/// One decoded channel: samples as stored (half bits, f32, u32), row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub enum Samples {
    /// Half-float bit patterns.
    Half(Vec<u16>),
    /// 32-bit floats.
    Float(Vec<f32>),
    /// 32-bit unsigned integers.
    Uint(Vec<u32>),
}

impl Samples {
    /// The sample at `i` as f32.
    pub fn get_f32(&self, i: usize) -> f32 {
        match self {
            Samples::Half(v) => half_to_f32(v[i]),
            Samples::Float(v) => v[i],
            Samples::Uint(v) => v[i] as f32,
        }
    }
}

/// A decoded channel.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    /// Full channel name (e.g. `R`, `diffuse.R`).
    pub name: String,
    /// Sample type.
    pub pixel_type: PixelType,
    /// The `pLinear` flag.
    pub p_linear: bool,
    /// The samples.
    pub samples: Samples,
}

/// A decoded DWAA/DWAB image.
#[derive(Clone, Debug, PartialEq)]
pub struct DwaImage {
    /// Width of the data window.
    pub width: usize,
    /// Height of the data window.
    pub height: usize,
    /// `true` for DWAB (256 lines per chunk), `false` for DWAA (32).
    pub dwab: bool,
    /// Channels in the file's (alphabetical) order.
    pub channels: Vec<Channel>,
}

impl DwaImage {
    /// The channel called `name`.
    pub fn channel(&self, name: &str) -> Option<&Channel> {
        self.channels.iter().find(|c| c.name == name)
    }

    /// Linear RGB pixels from the `R`, `G`, `B` channels, or grey from a lone `Y` channel.
    pub fn rgb(&self) -> Result<Vec<[f32; 3]>, DwaError> {
        let n = self.width * self.height;
        if let (Some(r), Some(g), Some(b)) =
            (self.channel("R"), self.channel("G"), self.channel("B"))
        {
            return Ok((0..n)
                .map(|i| {
                    [
                        r.samples.get_f32(i),
                        g.samples.get_f32(i),
                        b.samples.get_f32(i),
                    ]
                })
                .collect());
        }
        if let Some(y) = self.channel("Y") {
            return Ok((0..n)
                .map(|i| {
                    let v = y.samples.get_f32(i);
                    [v, v, v]
                })
                .collect());
        }
        let names: Vec<&str> = self.channels.iter().map(|c| c.name.as_str()).collect();
        Err(DwaError::Unsupported(format!(
            "no R, G, B (or Y) channels; the file has {}",
            names.join(", ")
        )))
    }
}

/// Whether `bytes` is a single-part EXR whose compression is DWAA (8) or DWAB (9), from a
/// bounded header scan; `None` if the header cannot be read.
pub fn dwa_compression(bytes: &[u8]) -> Option<u8> {
    let h = parse_header(bytes).ok()?;
    (h.compression == 8 || h.compression == 9).then_some(h.compression)
}

/// Decodes a DWAA/DWAB scanline EXR, reproducing OpenEXR's AVX inverse DCT.
pub fn decode(bytes: &[u8], limits: &DwaLimits) -> Result<DwaImage, DwaError> {
    decode_with(bytes, limits, Idct::Avx)
}

/// Decodes a DWAA/DWAB scanline EXR with the given inverse-DCT flavour.
pub fn decode_with(bytes: &[u8], limits: &DwaLimits, idct: Idct) -> Result<DwaImage, DwaError> {
    let h = parse_header(bytes)?;
    let (x0, y0, x1, y1) = h.window;
    let width = (x1 - x0 + 1) as u64;
    let height = (y1 - y0 + 1) as u64;
    let too_large = |limit: String| DwaError::TooLarge {
        width,
        height,
        limit,
    };
    if width > limits.max_dimension || height > limits.max_dimension {
        return Err(too_large(format!(
            "at most {} pixels per side",
            limits.max_dimension
        )));
    }
    if width.saturating_mul(height) > limits.max_pixels {
        return Err(too_large(format!(
            "at most {} pixels in all",
            limits.max_pixels
        )));
    }
    let lines_per_chunk: u64 = match h.compression {
        8 => 32,
        9 => 256,
        c => {
            return Err(DwaError::Unsupported(format!(
                "compression {} (only DWAA and DWAB are decoded here)",
                compression_name(c)
            )))
        }
    };
    let (w, hgt) = (width as usize, height as usize);
    // All channels are decoded: hold their total to 16 bytes per allowed pixel (four f32s).
    let bytes_per_px: u64 = h.channels.iter().map(|c| c.ty.bytes() as u64).sum();
    if bytes_per_px.saturating_mul(width * height) > limits.max_pixels.saturating_mul(16) {
        return Err(too_large(format!(
            "{} channels of {bytes_per_px} bytes per pixel in all; at most {} bytes",
            h.channels.len(),
            limits.max_pixels.saturating_mul(16)
        )));
    }
    let n_chunks = height.div_ceil(lines_per_chunk) as usize;
    let table_end = h
        .header_end
        .checked_add(8 * n_chunks)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| {
            DwaError::OffsetTable(format!("{n_chunks} chunk offsets do not fit in the file"))
        })?;
    let mut out: Vec<Vec<u8>> = h
        .channels
        .iter()
        .map(|c| vec![0u8; w * hgt * c.ty.bytes()])
        .collect();
    let mut seen = vec![false; n_chunks];
    for k in 0..n_chunks {
        let o = h.header_end + 8 * k;
        let off = u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap());
        let start = usize::try_from(off)
            .ok()
            .filter(|&s| s >= table_end && s.checked_add(8).is_some_and(|e| e <= bytes.len()))
            .ok_or_else(|| {
                DwaError::OffsetTable(format!("chunk {k} offset {off} is outside the file"))
            })?;
        let cy = i32::from_le_bytes(bytes[start..start + 4].try_into().unwrap()) as i64;
        let size = i32::from_le_bytes(bytes[start + 4..start + 8].try_into().unwrap());
        let chunk_err = |what: String| DwaError::Chunk { y: cy, what };
        if cy < y0 || cy > y1 || !((cy - y0) as u64).is_multiple_of(lines_per_chunk) {
            return Err(chunk_err(format!(
                "chunk {k} starts at scanline {cy}, not at a chunk boundary of the data window"
            )));
        }
        let idx = ((cy - y0) as u64 / lines_per_chunk) as usize;
        if std::mem::replace(&mut seen[idx], true) {
            return Err(chunk_err("two chunks for the same scanlines".into()));
        }
        let data = usize::try_from(size)
            .ok()
            .and_then(|s| bytes.get(start + 8..(start + 8).checked_add(s)?))
            .ok_or_else(|| {
                chunk_err(format!(
                    "data size {size} is negative or runs past the end of the file"
                ))
            })?;
        let first = (cy - y0) as usize;
        let lines = (hgt - first).min(lines_per_chunk as usize);
        let planes = decode_chunk(data, &h.channels, w, lines, idct).map_err(chunk_err)?;
        for (c, plane) in planes.into_iter().enumerate() {
            let bpp = h.channels[c].ty.bytes();
            let at = first * w * bpp;
            out[c][at..at + plane.len()].copy_from_slice(&plane);
        }
    }
    let channels = h
        .channels
        .iter()
        .zip(out)
        .map(|(c, b)| Channel {
            name: c.name.clone(),
            pixel_type: c.ty,
            p_linear: c.p_linear,
            samples: match c.ty {
                PixelType::Half => Samples::Half(
                    b.chunks_exact(2)
                        .map(|p| u16::from_le_bytes([p[0], p[1]]))
                        .collect(),
                ),
                PixelType::Float => Samples::Float(
                    b.chunks_exact(4)
                        .map(|p| f32::from_le_bytes([p[0], p[1], p[2], p[3]]))
                        .collect(),
                ),
                PixelType::Uint => Samples::Uint(
                    b.chunks_exact(4)
                        .map(|p| u32::from_le_bytes([p[0], p[1], p[2], p[3]]))
                        .collect(),
                ),
            },
        })
        .collect();
    Ok(DwaImage {
        width: w,
        height: hgt,
        dwab: h.compression == 9,
        channels,
    })
}

fn compression_name(c: u8) -> &'static str {
    [
        "none", "RLE", "ZIPS", "ZIP", "PIZ", "PXR24", "B44", "B44A", "DWAA", "DWAB", "HTJ2K256",
        "HTJ2K32", "ZSTD",
    ]
    .get(c as usize)
    .copied()
    .unwrap_or("unknown")
}

// ------------------------------------------------------------------------------------------
// Header
// ------------------------------------------------------------------------------------------

#[derive(Clone, Debug)]
struct ChanInfo {
    name: String,
    ty: PixelType,
    p_linear: bool,
}

struct Header {
    window: (i64, i64, i64, i64),
    compression: u8,
    channels: Vec<ChanInfo>,
    header_end: usize,
}

fn parse_header(b: &[u8]) -> Result<Header, DwaError> {
    let herr = |m: String| DwaError::Header(m);
    if b.len() < 8 || b[..4] != [0x76, 0x2f, 0x31, 0x01] {
        return Err(DwaError::NotExr);
    }
    let flags = u32::from_le_bytes([b[4], b[5], b[6], b[7]]);
    if flags & 0xff != 2 {
        return Err(herr(format!("EXR version {} (expected 2)", flags & 0xff)));
    }
    if flags & 0x200 != 0 {
        return Err(DwaError::Unsupported("tiled EXR images".into()));
    }
    if flags & 0x800 != 0 {
        return Err(DwaError::Unsupported("deep EXR images".into()));
    }
    if flags & 0x1000 != 0 {
        return Err(DwaError::Unsupported("multi-part EXR files".into()));
    }
    let long_names = flags & 0x400 != 0;
    let max_name = if long_names { 255 } else { 31 };
    let mut pos = 8usize;
    let cstr = |pos: &mut usize, what: &str| -> Result<String, DwaError> {
        let rest = b.get(*pos..).unwrap_or(&[]);
        let end = rest
            .iter()
            .take(max_name + 1)
            .position(|&c| c == 0)
            .ok_or_else(|| DwaError::Header(format!("truncated or overlong {what}")))?;
        let s = String::from_utf8_lossy(&rest[..end]).into_owned();
        *pos += end + 1;
        Ok(s)
    };
    let (mut window, mut compression, mut channels, mut tiled) = (None, None, None, false);
    loop {
        let name = cstr(&mut pos, "attribute name")?;
        if name.is_empty() {
            break;
        }
        let ty = cstr(&mut pos, "attribute type")?;
        let size = b
            .get(pos..pos + 4)
            .ok_or_else(|| herr(format!("attribute '{name}': truncated size")))?;
        let size = i32::from_le_bytes([size[0], size[1], size[2], size[3]]);
        pos += 4;
        let val = usize::try_from(size)
            .ok()
            .and_then(|s| b.get(pos..pos + s))
            .ok_or_else(|| {
                herr(format!(
                    "attribute '{name}' has size {size}, beyond the end of the file"
                ))
            })?;
        pos += val.len();
        match (name.as_str(), ty.as_str()) {
            ("dataWindow", "box2i") if val.len() == 16 => {
                let g =
                    |k: usize| i32::from_le_bytes(val[4 * k..4 * k + 4].try_into().unwrap()) as i64;
                window = Some((g(0), g(1), g(2), g(3)));
            }
            ("compression", "compression") if val.len() == 1 => compression = Some(val[0]),
            ("channels", "chlist") => channels = Some(parse_chlist(val)?),
            ("tiles", _) => tiled = true,
            ("type", "string") => {
                let t = String::from_utf8_lossy(val);
                if t != "scanlineimage" {
                    return Err(DwaError::Unsupported(format!("EXR part type '{t}'")));
                }
            }
            _ => {}
        }
    }
    if tiled {
        return Err(DwaError::Unsupported("tiled EXR images".into()));
    }
    let window = window.ok_or_else(|| herr("no dataWindow attribute".into()))?;
    let compression = compression.ok_or_else(|| herr("no compression attribute".into()))?;
    let channels = channels.ok_or_else(|| herr("no channels attribute".into()))?;
    let (x0, y0, x1, y1) = window;
    if x1 < x0 || y1 < y0 {
        return Err(herr(format!(
            "empty or inverted dataWindow ({x0},{y0})–({x1},{y1})"
        )));
    }
    if channels.is_empty() {
        return Err(herr("the channel list is empty".into()));
    }
    Ok(Header {
        window,
        compression,
        channels,
        header_end: pos,
    })
}

fn parse_chlist(v: &[u8]) -> Result<Vec<ChanInfo>, DwaError> {
    let mut out = Vec::new();
    let mut p = 0usize;
    loop {
        let end = v[p.min(v.len())..]
            .iter()
            .position(|&c| c == 0)
            .ok_or_else(|| DwaError::Header("channel list is not terminated".into()))?;
        if end == 0 {
            break;
        }
        let name = String::from_utf8_lossy(&v[p..p + end]).into_owned();
        p += end + 1;
        let rec = v
            .get(p..p + 16)
            .ok_or_else(|| DwaError::Header(format!("channel '{name}' is truncated")))?;
        p += 16;
        let ty = match i32::from_le_bytes(rec[0..4].try_into().unwrap()) {
            0 => PixelType::Uint,
            1 => PixelType::Half,
            2 => PixelType::Float,
            t => {
                return Err(DwaError::Header(format!(
                    "channel '{name}' has pixel type {t}"
                )))
            }
        };
        let xs = i32::from_le_bytes(rec[8..12].try_into().unwrap());
        let ys = i32::from_le_bytes(rec[12..16].try_into().unwrap());
        if xs != 1 || ys != 1 {
            return Err(DwaError::Unsupported(format!(
                "subsampled channel '{name}' ({xs}×{ys})"
            )));
        }
        if out.len() >= 1024 {
            return Err(DwaError::Header("more than 1024 channels".into()));
        }
        out.push(ChanInfo {
            name,
            ty,
            p_linear: rec[4] != 0,
        });
    }
    Ok(out)
}

// ------------------------------------------------------------------------------------------
// One chunk
// ------------------------------------------------------------------------------------------

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Scheme {
    Unknown,
    LossyDct,
    Rle,
}

struct Rule {
    suffix: String,
    scheme: Scheme,
    ty: u8,
    csc: i8,
    case_insensitive: bool,
}

impl Rule {
    fn matches(&self, suffix: &str, ty: PixelType) -> bool {
        self.ty == ty.code()
            && if self.case_insensitive {
                self.suffix.eq_ignore_ascii_case(suffix)
            } else {
                self.suffix == suffix
            }
    }
}

fn default_rule(s: &str, scheme: Scheme, ty: u8, csc: i8, ci: bool) -> Rule {
    Rule {
        suffix: s.into(),
        scheme,
        ty,
        csc,
        case_insensitive: ci,
    }
}

/// The rules of DWA version 0/1 files (before the rules were stored in each chunk).
fn legacy_rules() -> Vec<Rule> {
    let mut r = Vec::new();
    for (s, csc) in [
        ("r", 0),
        ("red", 0),
        ("g", 1),
        ("grn", 1),
        ("green", 1),
        ("b", 2),
        ("blu", 2),
        ("blue", 2),
        ("y", -1),
        ("by", -1),
        ("ry", -1),
    ] {
        r.push(default_rule(s, Scheme::LossyDct, 1, csc, true));
        r.push(default_rule(s, Scheme::LossyDct, 2, csc, true));
    }
    for ty in 0..3 {
        r.push(default_rule("a", Scheme::Rle, ty, -1, true));
    }
    r
}

fn read_rules(d: &[u8]) -> Result<(Vec<Rule>, usize), String> {
    if d.len() <= 2 {
        return Err("no room for the channel rules".into());
    }
    let size = u16::from_le_bytes([d[0], d[1]]) as usize;
    if size < 2 || size > d.len() {
        return Err(format!("channel rules of {size} bytes do not fit"));
    }
    let mut rest = &d[2..size];
    let mut rules = Vec::new();
    while !rest.is_empty() {
        if rest.len() <= 3 {
            return Err("truncated channel rule".into());
        }
        let nul = rest
            .iter()
            .take(129)
            .position(|&c| c == 0)
            .filter(|&n| n + 3 <= rest.len())
            .ok_or("unterminated or overlong channel rule suffix")?;
        let suffix = String::from_utf8_lossy(&rest[..nul]).into_owned();
        let (value, ty) = (rest[nul + 1], rest[nul + 2]);
        rest = &rest[nul + 3..];
        let csc = (value >> 4) as i8 - 1;
        if csc >= 3 {
            return Err(format!("channel rule '{suffix}' has colour index {csc}"));
        }
        let scheme = match (value >> 2) & 3 {
            0 => Scheme::Unknown,
            1 => Scheme::LossyDct,
            2 => Scheme::Rle,
            s => return Err(format!("channel rule '{suffix}' has scheme {s}")),
        };
        if ty >= 3 {
            return Err(format!("channel rule '{suffix}' has pixel type {ty}"));
        }
        rules.push(Rule {
            suffix,
            scheme,
            ty,
            csc,
            case_insensitive: value & 1 != 0,
        });
    }
    Ok((rules, size))
}

fn le64(d: &[u8], i: usize) -> u64 {
    u64::from_le_bytes(d[8 * i..8 * i + 8].try_into().unwrap())
}

fn inflate_exact(data: &[u8], n: usize, what: &str) -> Result<Vec<u8>, String> {
    let out = miniz_oxide::inflate::decompress_to_vec_zlib_with_limit(data, n)
        .map_err(|e| format!("{what}: zlib data is damaged ({:?})", e.status))?;
    if out.len() != n {
        return Err(format!(
            "{what}: zlib data holds {} bytes, the counters say {n}",
            out.len()
        ));
    }
    Ok(out)
}

/// Decodes one chunk of `lines` scanlines into one plane per channel (little-endian samples).
fn decode_chunk(
    data: &[u8],
    chans: &[ChanInfo],
    w: usize,
    lines: usize,
    idct: Idct,
) -> Result<Vec<Vec<u8>>, String> {
    let unpacked: usize = chans.iter().map(|c| w * lines * c.ty.bytes()).sum();
    if data.len() == unpacked {
        // Stored uncompressed (OpenEXR does this when compression would not save space):
        // scanline-interleaved channels.
        let mut planes: Vec<Vec<u8>> = chans
            .iter()
            .map(|c| Vec::with_capacity(w * lines * c.ty.bytes()))
            .collect();
        let mut p = 0;
        for _ in 0..lines {
            for (c, ch) in chans.iter().enumerate() {
                let n = w * ch.ty.bytes();
                planes[c].extend_from_slice(&data[p..p + n]);
                p += n;
            }
        }
        return Ok(planes);
    }
    if data.len() < 88 {
        return Err(format!(
            "{} bytes, shorter than the 88-byte DWA counters",
            data.len()
        ));
    }
    let version = le64(data, 0);
    let unknown_unc = le64(data, 1);
    let unknown_comp = le64(data, 2);
    let ac_comp = le64(data, 3);
    let dc_comp = le64(data, 4);
    let rle_comp = le64(data, 5);
    let rle_unc = le64(data, 6);
    let rle_raw = le64(data, 7);
    let ac_count = le64(data, 8);
    let dc_count = le64(data, 9);
    let ac_compression = le64(data, 10);
    if version > 2 {
        return Err(format!(
            "DWA version {version} (this decoder knows 0, 1 and 2)"
        ));
    }
    let mut rest = &data[88..];
    let rules = if version < 2 {
        legacy_rules()
    } else {
        let (r, n) = read_rules(rest)?;
        rest = &rest[n..];
        r
    };
    // Classify the channels: the last matching rule wins; R, G, B of one prefix form a set.
    let mut scheme = vec![Scheme::Unknown; chans.len()];
    let mut prefixes: Vec<(&str, [Option<usize>; 3])> = Vec::new();
    for (c, ch) in chans.iter().enumerate() {
        let (prefix, suffix) = match ch.name.rfind('.') {
            Some(i) => (&ch.name[..=i], &ch.name[i + 1..]),
            None => ("", ch.name.as_str()),
        };
        let slot = match prefixes.iter().position(|(p, _)| *p == prefix) {
            Some(i) => i,
            None => {
                prefixes.push((prefix, [None; 3]));
                prefixes.len() - 1
            }
        };
        for r in &rules {
            if r.matches(suffix, ch.ty) {
                scheme[c] = r.scheme;
                if r.csc >= 0 {
                    prefixes[slot].1[r.csc as usize] = Some(c);
                }
            }
        }
    }
    let csc_sets: Vec<[usize; 3]> = prefixes
        .iter()
        .filter_map(|(_, s)| Some([s[0]?, s[1]?, s[2]?]))
        .collect();
    for (c, ch) in chans.iter().enumerate() {
        if scheme[c] == Scheme::LossyDct && ch.ty == PixelType::Uint {
            return Err(format!(
                "channel '{}' is UINT but classified lossy",
                ch.name
            ));
        }
    }
    // Streams.
    let take = |rest: &mut &[u8], n: u64, what: &str| -> Result<Vec<u8>, String> {
        let n = usize::try_from(n)
            .ok()
            .filter(|&n| n <= rest.len())
            .ok_or_else(|| format!("{what} of {n} bytes runs past the end of the chunk"))?;
        let (a, b) = rest.split_at(n);
        *rest = b;
        Ok(a.to_vec())
    };
    let unknown_z = take(&mut rest, unknown_comp, "UNKNOWN data")?;
    let ac_z = take(&mut rest, ac_comp, "AC data")?;
    let dc_z = take(&mut rest, dc_comp, "DC data")?;
    let rle_z = take(&mut rest, rle_comp, "RLE data")?;

    let px = w * lines;
    let n_blocks = w.div_ceil(8) * lines.div_ceil(8);
    let n_lossy = (0..chans.len())
        .filter(|&c| scheme[c] == Scheme::LossyDct)
        .count();
    let unknown_size: usize = (0..chans.len())
        .filter(|&c| scheme[c] == Scheme::Unknown)
        .map(|c| px * chans[c].ty.bytes())
        .sum();
    let rle_size: usize = (0..chans.len())
        .filter(|&c| scheme[c] == Scheme::Rle)
        .map(|c| px * chans[c].ty.bytes())
        .sum();

    let unknown = if unknown_comp > 0 {
        if unknown_unc > unknown_size as u64 {
            return Err(format!(
                "UNKNOWN data of {unknown_unc} bytes, more than its channels hold ({unknown_size})"
            ));
        }
        inflate_exact(&unknown_z, unknown_unc as usize, "UNKNOWN data")?
    } else {
        Vec::new()
    };
    let max_ac = (n_blocks * 63 * n_lossy) as u64;
    let ac: Vec<u16> = if ac_comp > 0 {
        if ac_count > max_ac {
            return Err(format!("{ac_count} AC values, more than {max_ac} possible"));
        }
        match ac_compression {
            0 => huf_decompress(&ac_z, ac_count as usize)?,
            1 => inflate_exact(&ac_z, 2 * ac_count as usize, "AC data")?
                .chunks_exact(2)
                .map(|p| u16::from_le_bytes([p[0], p[1]]))
                .collect(),
            c => return Err(format!("unknown AC compression {c}")),
        }
    } else {
        Vec::new()
    };
    let max_dc = (n_blocks * n_lossy) as u64;
    let dc: Vec<u16> = if dc_comp > 0 {
        if dc_count > max_dc {
            return Err(format!("{dc_count} DC values, more than {max_dc} possible"));
        }
        let raw = inflate_exact(&dc_z, 2 * dc_count as usize, "DC data")?;
        let bytes = zip_reconstruct(raw);
        bytes
            .chunks_exact(2)
            .map(|p| u16::from_le_bytes([p[0], p[1]]))
            .collect()
    } else {
        if dc_count != 0 {
            return Err(format!("{dc_count} DC values but no DC data"));
        }
        Vec::new()
    };
    let rle = if rle_raw > 0 {
        if rle_unc > 2 * rle_size as u64 || rle_raw > rle_size as u64 {
            return Err(format!(
                "RLE sizes ({rle_unc} packed, {rle_raw} raw) exceed what the RLE channels hold ({rle_size})"
            ));
        }
        let packed = inflate_exact(&rle_z, rle_unc as usize, "RLE data")?;
        rle_decode(&packed, rle_raw as usize)?
    } else {
        Vec::new()
    };

    // Outputs.
    let mut planes: Vec<Vec<u8>> = chans.iter().map(|c| vec![0u8; px * c.ty.bytes()]).collect();
    let mut done = vec![false; chans.len()];
    let mut ac_pos = 0usize;
    let mut dc_pos = 0usize;
    let table = to_linear_table();
    for set in &csc_sets {
        if set.iter().any(|&c| scheme[c] != Scheme::LossyDct) {
            return Err("an R, G, B set is not classified lossy".into());
        }
        let mut halves = vec![vec![0u16; px]; 3];
        lossy_dct(
            &ac,
            &mut ac_pos,
            &dc,
            &mut dc_pos,
            Some(table),
            w,
            lines,
            &mut halves,
            idct,
        )?;
        for (k, &c) in set.iter().enumerate() {
            planes[c] = halves_to_plane(&halves[k], chans[c].ty);
            done[c] = true;
        }
    }
    let mut unknown_pos = 0usize;
    let mut rle_pos = 0usize;
    for (c, ch) in chans.iter().enumerate() {
        if done[c] {
            continue;
        }
        let bpp = ch.ty.bytes();
        match scheme[c] {
            Scheme::LossyDct => {
                let mut halves = vec![vec![0u16; px]];
                let lut = if ch.p_linear { None } else { Some(table) };
                lossy_dct(
                    &ac,
                    &mut ac_pos,
                    &dc,
                    &mut dc_pos,
                    lut,
                    w,
                    lines,
                    &mut halves,
                    idct,
                )?;
                planes[c] = halves_to_plane(&halves[0], ch.ty);
            }
            Scheme::Rle => {
                // Byte planes: all first bytes of the chunk's samples, then all second bytes…
                let n = px * bpp;
                if rle_pos + n > rle.len() {
                    return Err(format!("RLE data too short for channel '{}'", ch.name));
                }
                let src = &rle[rle_pos..rle_pos + n];
                for i in 0..px {
                    for k in 0..bpp {
                        planes[c][i * bpp + k] = src[k * px + i];
                    }
                }
                rle_pos += n;
            }
            Scheme::Unknown => {
                let n = px * bpp;
                if unknown_pos + n > unknown.len() {
                    return Err(format!("UNKNOWN data too short for channel '{}'", ch.name));
                }
                planes[c].copy_from_slice(&unknown[unknown_pos..unknown_pos + n]);
                unknown_pos += n;
            }
        }
    }
    Ok(planes)
}

fn halves_to_plane(h: &[u16], ty: PixelType) -> Vec<u8> {
    match ty {
        PixelType::Float => h
            .iter()
            .flat_map(|&v| half_to_f32(v).to_le_bytes())
            .collect(),
        _ => h.iter().flat_map(|&v| v.to_le_bytes()).collect(),
    }
}

/// Undoes ZIP's byte preparation: the delta predictor, then the split into two halves.
fn zip_reconstruct(mut t: Vec<u8>) -> Vec<u8> {
    for i in 1..t.len() {
        t[i] = (t[i - 1] as i32 + t[i] as i32 - 128) as u8;
    }
    let n = t.len();
    let half = n.div_ceil(2);
    let mut out = Vec::with_capacity(n);
    for i in 0..half {
        out.push(t[i]);
        if half + i < n {
            out.push(t[half + i]);
        }
    }
    out
}

/// EXR's byte RLE: a signed count byte, negative → that many literal bytes, else one byte
/// repeated count + 1 times.
fn rle_decode(src: &[u8], n: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(n);
    let mut p = 0;
    while p < src.len() {
        let count = src[p] as i8;
        p += 1;
        if count < 0 {
            let k = (-(count as i32)) as usize;
            let lit = src.get(p..p + k).ok_or("RLE literal run past the end")?;
            if out.len() + k > n {
                return Err("RLE data expands beyond its raw size".into());
            }
            out.extend_from_slice(lit);
            p += k;
        } else {
            let k = count as usize + 1;
            let v = *src.get(p).ok_or("RLE run past the end")?;
            if out.len() + k > n {
                return Err("RLE data expands beyond its raw size".into());
            }
            out.resize(out.len() + k, v);
            p += 1;
        }
    }
    if out.len() != n {
        return Err(format!(
            "RLE data expands to {} bytes, expected {n}",
            out.len()
        ));
    }
    Ok(out)
}

// ------------------------------------------------------------------------------------------
// Lossy DCT
// ------------------------------------------------------------------------------------------

/// Position in the 8×8 block (row-major) of each zig-zag index.
const ZIGZAG_TO_RASTER: [usize; 64] = {
    // raster index → zig-zag index, as OpenEXR documents it.
    const R2Z: [usize; 64] = [
        0, 1, 5, 6, 14, 15, 27, 28, 2, 4, 7, 13, 16, 26, 29, 42, 3, 8, 12, 17, 25, 30, 41, 43, 9,
        11, 18, 24, 31, 40, 44, 53, 10, 19, 23, 32, 39, 45, 52, 54, 20, 22, 33, 38, 46, 51, 55, 60,
        21, 34, 37, 47, 50, 56, 59, 61, 35, 36, 48, 49, 57, 58, 62, 63,
    ];
    let mut z = [0usize; 64];
    let mut i = 0;
    while i < 64 {
        z[R2Z[i]] = i;
        i += 1;
    }
    z
};

#[allow(clippy::too_many_arguments)]
fn lossy_dct(
    ac: &[u16],
    ac_pos: &mut usize,
    dc: &[u16],
    dc_pos: &mut usize,
    lut: Option<&[u16]>,
    w: usize,
    h: usize,
    out: &mut [Vec<u16>],
    idct: Idct,
) -> Result<(), String> {
    let n_comp = out.len();
    let nbx = w.div_ceil(8);
    let nby = h.div_ceil(8);
    let per_comp = nbx * nby;
    if dc.len() - *dc_pos < n_comp * per_comp {
        return Err(format!(
            "{} DC values left, {} needed",
            dc.len() - *dc_pos,
            n_comp * per_comp
        ));
    }
    let dc_base = *dc_pos;
    let mut row_block = vec![0u16; n_comp * nbx * 64];
    let mut dct = [[0f32; 64]; 3];
    let mut zig = [0u16; 64];
    for by in 0..nby {
        let max_y = if by == nby - 1 { h - 8 * by } else { 8 };
        for bx in 0..nbx {
            let mut constant = true;
            for comp in 0..n_comp {
                zig.fill(0);
                zig[0] = dc[dc_base + comp * per_comp + by * nbx + bx];
                // Un-RLE the AC coefficients: 0xff00 ends the block, 0xffNN skips NN zeros.
                let mut k = 1usize;
                let mut last_nz = 0usize;
                while k < 64 {
                    let v = *ac.get(*ac_pos).ok_or("AC data ends inside a block")?;
                    *ac_pos += 1;
                    if v == 0xff00 {
                        k = 64;
                    } else if v >> 8 == 0xff {
                        k += (v & 0xff) as usize;
                    } else {
                        zig[k] = v;
                        last_nz = k;
                        k += 1;
                    }
                }
                let d = &mut dct[comp];
                if last_nz == 0 {
                    let v = half_to_f32(zig[0]) * 3.535536e-01f32 * 3.535536e-01f32;
                    d.fill(v);
                } else {
                    constant = false;
                    for (z, &r) in ZIGZAG_TO_RASTER.iter().enumerate() {
                        d[r] = half_to_f32(zig[z]);
                    }
                    let zeroed = match last_nz {
                        0..=1 => 7,
                        2 => 6,
                        3..=8 => 5,
                        9 => 4,
                        10..=19 => 3,
                        20 => 2,
                        21..=34 => 1,
                        _ => 0,
                    };
                    match idct {
                        Idct::Avx => idct_avx(d, 8 - zeroed),
                        Idct::Sse2 => idct_sse2(d, 8 - zeroed),
                        Idct::Scalar => idct_scalar(d, 8 - zeroed),
                    }
                }
            }
            if n_comp == 3 {
                let n = if constant { 1 } else { 64 };
                let [c0, c1, c2] = &mut dct;
                for i in 0..n {
                    let (y, cb, cr) = (c0[i], c1[i], c2[i]);
                    c0[i] = y + 1.5747f32 * cr;
                    c1[i] = y - 0.1873f32 * cb - 0.4682f32 * cr;
                    c2[i] = y + 1.8556f32 * cb;
                }
            }
            for comp in 0..n_comp {
                let dst = &mut row_block[(comp * nbx + bx) * 64..(comp * nbx + bx) * 64 + 64];
                if constant {
                    dst.fill(f32_to_half(dct[comp][0]));
                } else {
                    for (o, &v) in dst.iter_mut().zip(dct[comp].iter()) {
                        *o = f32_to_half(v);
                    }
                }
            }
        }
        for (comp, plane) in out.iter_mut().enumerate() {
            for yy in 0..max_y {
                let row = &mut plane[(8 * by + yy) * w..(8 * by + yy + 1) * w];
                for (x, o) in row.iter_mut().enumerate() {
                    let v = row_block[(comp * nbx + x / 8) * 64 + yy * 8 + (x & 7)];
                    *o = match lut {
                        Some(t) => t[v as usize],
                        None => v,
                    };
                }
            }
        }
    }
    *dc_pos += n_comp * per_comp;
    Ok(())
}

// OpenEXR's SSE2/AVX constants.
const A: f32 = 3.535536e-01;
const B: f32 = 4.903927e-01;
const C: f32 = 4.619398e-01;
const D: f32 = 4.157349e-01;
const E: f32 = 2.777855e-01;
const F: f32 = 1.913422e-01;
const G: f32 = 9.754573e-02;

const M1: [[f32; 4]; 4] = [[A, A, A, A], [C, F, -F, -C], [A, -A, -A, A], [F, -C, C, -F]];
const M2: [[f32; 4]; 4] = [[B, D, E, G], [D, -G, -B, -E], [E, -B, G, D], [G, -E, D, -B]];

/// OpenEXR's AVX inverse DCT; rows at and below `n` are known to be zero.
fn idct_avx(d: &mut [f32; 64], n: usize) {
    // Rows: pairwise sums of the broadcast products.
    for r in 0..n {
        let x = &mut d[r * 8..r * 8 + 8];
        let mut out = [0f32; 8];
        for k in 0..4 {
            let even = (x[0] * M1[0][k] + x[2] * M1[1][k]) + (x[4] * M1[2][k] + x[6] * M1[3][k]);
            let odd = (x[1] * M2[0][k] + x[3] * M2[1][k]) + (x[5] * M2[2][k] + x[7] * M2[3][k]);
            out[k] = even + odd;
            out[7 - k] = even - odd;
        }
        x.copy_from_slice(&out);
    }
    if n == 1 {
        for r in 1..8 {
            for c in 0..8 {
                d[r * 8 + c] = d[c] * A;
            }
        }
        for v in d.iter_mut().take(8) {
            *v *= A;
        }
        return;
    }
    let p = |r: usize| r < n;
    for col in 0..8 {
        let r = |i: usize| d[i * 8 + col];
        let (r0, r1, r2, r3, r4, r5, r6, r7) = (r(0), r(1), r(2), r(3), r(4), r(5), r(6), r(7));
        // Odd outputs.
        let mut b0 = r1 * B;
        if p(3) {
            b0 += r3 * D;
        }
        if p(5) {
            let mut t = r5 * E;
            if p(7) {
                t += r7 * G;
            }
            b0 += t;
        }
        let mut b1 = r1 * D;
        if p(3) {
            let mut t = r3 * G;
            if p(5) {
                t += r5 * B;
            }
            b1 -= t;
        }
        if p(7) {
            b1 -= r7 * E;
        }
        let mut b2 = r1 * E;
        if p(3) {
            b2 -= r3 * B;
        }
        if p(5) {
            b2 += r5 * G;
        }
        if p(7) {
            b2 += r7 * D;
        }
        let mut b3 = r1 * G;
        let mut t3 = 0.0;
        if p(3) {
            t3 = r3 * E;
        }
        if p(5) {
            b3 += r5 * D;
        }
        if p(7) {
            t3 += r7 * B;
        }
        if p(3) {
            b3 -= t3;
        }
        // Even outputs.
        let mut s = r0 * A;
        let mut dif = s;
        if p(4) {
            let t = r4 * A;
            s += t;
            dif -= t;
        }
        let (mut e0, mut e1, mut e2, mut e3) = (s, dif, dif, s);
        if p(2) {
            let mut t = r2 * C;
            if p(6) {
                t += r6 * F;
            }
            e0 = s + t;
            e3 = s - t;
            let mut u = r2 * F;
            if p(6) {
                u -= r6 * C;
            }
            e1 = dif + u;
            e2 = dif - u;
        }
        let o = [
            e0 + b0,
            e1 + b1,
            e2 + b2,
            e3 + b3,
            e3 - b3,
            e2 - b2,
            e1 - b1,
            e0 - b0,
        ];
        for (i, v) in o.into_iter().enumerate() {
            d[i * 8 + col] = v;
        }
    }
}

/// OpenEXR's SSE2 inverse DCT.
fn idct_sse2(d: &mut [f32; 64], n: usize) {
    for r in 0..n {
        let x = &mut d[r * 8..r * 8 + 8];
        let mut out = [0f32; 8];
        for k in 0..4 {
            let mut even = 0.0f32;
            even += x[0] * M1[0][k];
            even += x[2] * M1[1][k];
            even += x[4] * M1[2][k];
            even += x[6] * M1[3][k];
            let mut odd = 0.0f32;
            odd += x[1] * M2[0][k];
            odd += x[3] * M2[1][k];
            odd += x[5] * M2[2][k];
            odd += x[7] * M2[3][k];
            out[k] = even + odd;
            out[7 - k] = even - odd;
        }
        x.copy_from_slice(&out);
    }
    for col in 0..8 {
        let i = |k: usize| d[k * 8 + col];
        let (i0, i1, i2, i3, i4, i5, i6, i7) = (i(0), i(1), i(2), i(3), i(4), i(5), i(6), i(7));
        let alpha = [C * i2, F * i2, C * i6, F * i6];
        let beta = [
            (i1 * B + i3 * D) + (i5 * E + i7 * G),
            (i1 * D - i3 * G) - (i5 * B + i7 * E),
            (i1 * E - i3 * B) + (i5 * G + i7 * D),
            (i1 * G - i3 * E) + (i5 * D - i7 * B),
        ];
        let theta = [
            A * (i0 + i4),
            alpha[0] + alpha[3],
            alpha[1] - alpha[2],
            A * (i0 - i4),
        ];
        let gamma = [
            theta[0] + theta[1],
            theta[3] + theta[2],
            theta[3] - theta[2],
            theta[0] - theta[1],
        ];
        let o = [
            gamma[0] + beta[0],
            gamma[1] + beta[1],
            gamma[2] + beta[2],
            gamma[3] + beta[3],
            gamma[3] - beta[3],
            gamma[2] - beta[2],
            gamma[1] - beta[1],
            gamma[0] - beta[0],
        ];
        for (k, v) in o.into_iter().enumerate() {
            d[k * 8 + col] = v;
        }
    }
}

/// OpenEXR's portable inverse DCT (its own, more precise constants).
#[allow(clippy::excessive_precision)]
fn idct_scalar(d: &mut [f32; 64], n: usize) {
    const SA: f32 = 0.35355362513961314;
    const SB: f32 = 0.4903926563794112;
    const SC: f32 = 0.4619398297234211;
    const SD: f32 = 0.4157349443626743;
    const SE: f32 = 0.2777854612564676;
    const SF: f32 = 0.19134217585694352;
    const SG: f32 = 0.09754573032714427;
    let pass = |v: [f32; 8]| -> [f32; 8] {
        let alpha = [SC * v[2], SF * v[2], SC * v[6], SF * v[6]];
        let beta = [
            SB * v[1] + SD * v[3] + SE * v[5] + SG * v[7],
            SD * v[1] - SG * v[3] - SB * v[5] - SE * v[7],
            SE * v[1] - SB * v[3] + SG * v[5] + SD * v[7],
            SG * v[1] - SE * v[3] + SD * v[5] - SB * v[7],
        ];
        let theta = [
            SA * (v[0] + v[4]),
            alpha[0] + alpha[3],
            alpha[1] - alpha[2],
            SA * (v[0] - v[4]),
        ];
        let gamma = [
            theta[0] + theta[1],
            theta[3] + theta[2],
            theta[3] - theta[2],
            theta[0] - theta[1],
        ];
        [
            gamma[0] + beta[0],
            gamma[1] + beta[1],
            gamma[2] + beta[2],
            gamma[3] + beta[3],
            gamma[3] - beta[3],
            gamma[2] - beta[2],
            gamma[1] - beta[1],
            gamma[0] - beta[0],
        ]
    };
    for r in 0..n {
        let v: [f32; 8] = d[r * 8..r * 8 + 8].try_into().unwrap();
        d[r * 8..r * 8 + 8].copy_from_slice(&pass(v));
    }
    for col in 0..8 {
        let v: [f32; 8] = std::array::from_fn(|k| d[k * 8 + col]);
        for (k, o) in pass(v).into_iter().enumerate() {
            d[k * 8 + col] = o;
        }
    }
}

// ------------------------------------------------------------------------------------------
// Half floats and the nonlinear table
// ------------------------------------------------------------------------------------------

/// Half bits → f32 (exact).
pub fn half_to_f32(h: u16) -> f32 {
    let sign = ((h as u32) & 0x8000) << 16;
    let exp = ((h >> 10) & 0x1f) as u32;
    let man = (h & 0x3ff) as u32;
    let bits = if exp == 0 {
        if man == 0 {
            sign
        } else {
            // Subnormal: normalise.
            let mut e = 113u32;
            let mut m = man;
            while m & 0x400 == 0 {
                m <<= 1;
                e -= 1;
            }
            sign | (e << 23) | ((m & 0x3ff) << 13)
        }
    } else if exp == 31 {
        sign | 0x7f80_0000 | (man << 13)
    } else {
        sign | ((exp + 112) << 23) | (man << 13)
    };
    f32::from_bits(bits)
}

/// f32 → half bits, rounding to nearest even (as F16C's `vcvtps2ph $0` and OpenEXR's C path).
pub fn f32_to_half(f: f32) -> u16 {
    let x = f.to_bits();
    let sign = ((x >> 16) & 0x8000) as u16;
    let ax = x & 0x7fff_ffff;
    if ax >= 0x7f80_0000 {
        return if ax > 0x7f80_0000 {
            sign | 0x7e00 | ((ax >> 13) & 0x3ff) as u16
        } else {
            sign | 0x7c00
        };
    }
    if ax >= 0x477f_f000 {
        return sign | 0x7c00;
    }
    if ax < 0x3880_0000 {
        let e = ax >> 23;
        if e < 101 {
            return sign;
        }
        let m = (ax & 0x7f_ffff) | 0x80_0000;
        let s = 126 - e;
        let mut q = m >> s;
        let rem = m & ((1 << s) - 1);
        let halfway = 1 << (s - 1);
        if rem > halfway || (rem == halfway && q & 1 == 1) {
            q += 1;
        }
        return sign | q as u16;
    }
    let mut h = (ax >> 13) - (112 << 10);
    let rem = ax & 0x1fff;
    if rem > 0x1000 || (rem == 0x1000 && h & 1 == 1) {
        h += 1;
    }
    sign | h as u16
}

/// DWA's nonlinear → linear half table (`dwa_convertToLinear` in OpenEXR 3.x).
fn to_linear_table() -> &'static [u16] {
    static T: OnceLock<Vec<u16>> = OnceLock::new();
    T.get_or_init(|| (0..=u16::MAX).map(to_linear).collect())
}

#[allow(clippy::excessive_precision)]
fn to_linear(x: u16) -> u16 {
    if x == 0 || x & 0x7c00 == 0x7c00 {
        return 0;
    }
    let f = half_to_f32(x);
    let sign = if f < 0.0 { -1.0f32 } else { 1.0 };
    let f = f.abs();
    let (px, py) = if f <= 1.0 {
        (f, 2.2f32)
    } else {
        (9.02501329156_f32, f - 1.0)
    };
    // powf of the exact f32 operands, evaluated in f64 and rounded once to f32.
    let z = ((px as f64).powf(py as f64)) as f32;
    f32_to_half(sign * z)
}

// ------------------------------------------------------------------------------------------
// OpenEXR's static Huffman coder ("huf")
// ------------------------------------------------------------------------------------------

const HUF_ENCSIZE: usize = 65537;
const LOOKUP_BITS: u32 = 12;

struct BitReader<'a> {
    data: &'a [u8],
    pos: u64,
    end: u64,
}

impl BitReader<'_> {
    fn bit(&mut self) -> Option<u64> {
        if self.pos >= self.end {
            return None;
        }
        let b = self.data[(self.pos / 8) as usize] >> (7 - (self.pos % 8)) & 1;
        self.pos += 1;
        Some(b as u64)
    }
    fn bits(&mut self, n: u32) -> Option<u64> {
        let mut v = 0;
        for _ in 0..n {
            v = (v << 1) | self.bit()?;
        }
        Some(v)
    }
    /// The next `n` bits without consuming them, zero-padded past the end.
    fn peek(&self, n: u32) -> u64 {
        let mut v = 0u64;
        for i in 0..n as u64 {
            let p = self.pos + i;
            let b = if p < self.end {
                (self.data[(p / 8) as usize] >> (7 - (p % 8)) & 1) as u64
            } else {
                0
            };
            v = (v << 1) | b;
        }
        v
    }
}

/// Decodes OpenEXR's Huffman-coded u16 stream into exactly `n` values.
fn huf_decompress(data: &[u8], n: usize) -> Result<Vec<u16>, String> {
    if data.len() < 20 {
        return Err("Huffman AC data shorter than its 20-byte header".into());
    }
    let rd = |i: usize| u32::from_le_bytes(data[4 * i..4 * i + 4].try_into().unwrap()) as usize;
    let (im, i_max, _table_len, n_bits) = (rd(0), rd(1), rd(2), rd(3));
    if im >= HUF_ENCSIZE || i_max >= HUF_ENCSIZE || im > i_max {
        return Err(format!("Huffman symbol range {im}..{i_max} is invalid"));
    }
    // Code lengths, 6 bits each, with runs of zeros.
    let mut lens = vec![0u8; HUF_ENCSIZE];
    let table = &data[20..];
    let mut br = BitReader {
        data: table,
        pos: 0,
        end: 8 * table.len() as u64,
    };
    let mut i = im;
    while i <= i_max {
        let l = br.bits(6).ok_or("Huffman code table is truncated")? as u8;
        if l == 63 {
            let run = br.bits(8).ok_or("Huffman code table is truncated")? as usize + 6;
            if i + run > i_max + 1 {
                return Err("Huffman code table zero run overflows".into());
            }
            i += run;
        } else if l >= 59 {
            let run = (l - 59) as usize + 2;
            if i + run > i_max + 1 {
                return Err("Huffman code table zero run overflows".into());
            }
            i += run;
        } else {
            lens[i] = l;
            i += 1;
        }
    }
    let table_bytes = br.pos.div_ceil(8) as usize;
    let stream = &table[table_bytes..];
    if n_bits as u64 > 8 * stream.len() as u64 {
        return Err(format!(
            "Huffman data says {n_bits} bits, only {} present",
            8 * stream.len()
        ));
    }
    // Canonical codes: longest codes get the smallest values.
    let mut count = [0u64; 59];
    for &l in &lens {
        count[l as usize] += 1;
    }
    let mut start = [0u64; 59];
    let mut c = 0u64;
    for l in (1..=58).rev() {
        start[l] = c;
        c = (c + count[l]) >> 1;
    }
    // Symbols of each length in increasing order; a lookup table for short codes.
    let mut by_len: Vec<Vec<u32>> = vec![Vec::new(); 59];
    let mut lookup = vec![(0u32, 0u8); 1 << LOOKUP_BITS];
    let mut next = start;
    for (sym, &l) in lens.iter().enumerate() {
        if l == 0 {
            continue;
        }
        let l = l as usize;
        let code = next[l];
        next[l] += 1;
        if code >> l != 0 {
            return Err("Huffman code table is not a valid prefix code".into());
        }
        by_len[l].push(sym as u32);
        if l as u32 <= LOOKUP_BITS {
            let shift = LOOKUP_BITS - l as u32;
            let base = (code << shift) as usize;
            for e in &mut lookup[base..base + (1usize << shift)] {
                *e = (sym as u32, l as u8);
            }
        }
    }
    let rlc = i_max as u32;
    let mut out: Vec<u16> = Vec::with_capacity(n);
    let mut br = BitReader {
        data: stream,
        pos: 0,
        end: n_bits as u64,
    };
    while br.pos < br.end {
        let (e_sym, e_len) = lookup[br.peek(LOOKUP_BITS) as usize];
        let sym = if e_len > 0 && br.pos + e_len as u64 <= br.end {
            br.pos += e_len as u64;
            e_sym
        } else {
            let mut code = 0u64;
            let mut found = None;
            for l in 1..=58usize {
                code = (code << 1) | br.bit().ok_or("Huffman data ends inside a code")?;
                if count[l] > 0 && code >= start[l] && code < start[l] + count[l] {
                    found = Some(by_len[l][(code - start[l]) as usize]);
                    break;
                }
            }
            found.ok_or("invalid Huffman code")?
        };
        if sym == rlc {
            let k = br.bits(8).ok_or("Huffman run length is truncated")? as usize;
            let &last = out.last().ok_or("Huffman run before any value")?;
            if out.len() + k > n {
                return Err("Huffman data decodes to more values than expected".into());
            }
            out.resize(out.len() + k, last);
        } else {
            if out.len() >= n {
                return Err("Huffman data decodes to more values than expected".into());
            }
            out.push(sym as u16);
        }
    }
    if out.len() != n {
        return Err(format!(
            "Huffman data decodes to {} values, expected {n}",
            out.len()
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_round_trip_and_rounding() {
        for h in 0..=u16::MAX {
            let f = half_to_f32(h);
            if f.is_nan() {
                assert!(f32_to_half(f) & 0x7c00 == 0x7c00);
                continue;
            }
            assert_eq!(f32_to_half(f), h, "{h:#x}");
        }
        assert_eq!(f32_to_half(65520.0), 0x7c00);
        assert_eq!(f32_to_half(65519.0), 0x7bff);
        assert_eq!(f32_to_half(2.0f32.powi(-25)), 0);
        assert_eq!(f32_to_half(2.0f32.powi(-25) * 1.5), 1);
        assert_eq!(f32_to_half(1.0 + 2.0f32.powi(-11)), 0x3c00);
        assert_eq!(f32_to_half(1.0 + 3.0 * 2.0f32.powi(-11)), 0x3c02);
    }
}
