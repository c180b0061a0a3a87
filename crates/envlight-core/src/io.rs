//! HDR and LDR map I/O: OpenEXR (via the `exr` crate), Radiance `.hdr` and 8/16-bit PNG/JPEG (via
//! `image`), with allocation limits checked *before* decoding, NaN/Inf/negative radiance replaced by 0
//! and counted, the layout recorded in an EXR attribute (`envlight:layout`), and atomic writes that
//! never overwrite without permission.
//!
//! EXR: every compression the `exr` crate decodes is accepted (none, RLE, ZIPS, ZIP, PIZ, PXR24, B44,
//! B44A), and DWAA/DWAB through envlight's own decoder ([`crate::dwa`], bit-identical to OpenEXR's);
//! newer compressions (HTJ2K, ZSTD) are refused with an error naming the compression. The header is
//! pre-scanned by a small bounded parser here so the limits and this check run before a decoder
//! allocates anything.
//! PNG/JPEG are treated as sRGB-encoded display values and linearised.

use crate::envmap::{EnvMap, SanitizeStats};
use crate::error::{Error, Result};
use crate::layout::{Layout, MapShape};
use crate::tonemap::srgb_decode;
use std::io::{Cursor, Write};
use std::path::{Path, PathBuf};

/// The name of the EXR header attribute that records a map's layout.
pub const LAYOUT_ATTRIBUTE: &str = "envlight:layout";

/// Limits on what a file may make the reader allocate.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Largest accepted width or height.
    pub max_dimension: u64,
    /// Largest accepted pixel count (2^27 ≈ 134 M pixels ≈ 1.6 GB as RGB f32).
    pub max_pixels: u64,
    /// Largest accepted file size in bytes.
    pub max_file_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_dimension: 1 << 16,
            max_pixels: 1 << 27,
            max_file_bytes: 4 << 30,
        }
    }
}

impl Limits {
    fn check(&self, path: &Path, w: u64, h: u64) -> Result<()> {
        let too_large = |limit: String| Error::TooLarge {
            path: path.to_path_buf(),
            width: w,
            height: h,
            limit,
        };
        if w == 0 || h == 0 {
            return Err(Error::Decode {
                path: path.to_path_buf(),
                message: format!("image has no pixels ({w}×{h})"),
            });
        }
        if w > self.max_dimension || h > self.max_dimension {
            return Err(too_large(format!(
                "at most {} pixels per side",
                self.max_dimension
            )));
        }
        if w.saturating_mul(h) > self.max_pixels {
            return Err(too_large(format!(
                "at most {} pixels in all",
                self.max_pixels
            )));
        }
        Ok(())
    }
}

/// How to read a map.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReadOptions {
    /// Layout given by the user; overrides the file's attribute and its shape.
    pub layout: Option<Layout>,
    /// Allocation limits.
    pub limits: Limits,
}

/// The file formats envlight reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FileFormat {
    /// OpenEXR.
    Exr,
    /// Radiance RGBE (.hdr, .pic).
    Hdr,
    /// PNG (8 or 16 bit, sRGB).
    Png,
    /// JPEG (sRGB).
    Jpeg,
}

/// Where a loaded map's layout came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LayoutSource {
    /// `--in-layout` / [`ReadOptions::layout`].
    Explicit,
    /// The EXR `envlight:layout` attribute.
    Attribute,
    /// The image's proportions.
    Shape,
}

/// A map as read from a file.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The (sanitised) map, cube maps rearranged into envlight's vertical strip.
    pub map: EnvMap,
    /// Invalid values found and replaced by 0.
    pub invalid: SanitizeStats,
    /// The format.
    pub format: FileFormat,
    /// Where the layout came from.
    pub layout_source: LayoutSource,
    /// Image dimensions as stored in the file.
    pub file_dims: (usize, usize),
    /// EXR compression name, if EXR.
    pub compression: Option<String>,
    /// Things the user should know (e.g. an explicit layout that contradicts the attribute).
    pub warnings: Vec<String>,
}

/// Reads a map from a file.
pub fn read_map(path: &Path, opts: &ReadOptions) -> Result<Loaded> {
    let bytes = read_limited(path, &opts.limits)?;
    read_map_bytes(&bytes, path, opts)
}

/// Reads a whole file after checking its size against the limits.
fn read_limited(path: &Path, limits: &Limits) -> Result<Vec<u8>> {
    let io_err = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let len = std::fs::metadata(path).map_err(io_err)?.len();
    if len > limits.max_file_bytes {
        return Err(Error::TooLarge {
            path: path.to_path_buf(),
            width: 0,
            height: 0,
            limit: format!(
                "file of {len} bytes is larger than {} bytes",
                limits.max_file_bytes
            ),
        });
    }
    std::fs::read(path).map_err(io_err)
}

/// Reads a map from bytes; `path` names it in messages.
pub fn read_map_bytes(bytes: &[u8], path: &Path, opts: &ReadOptions) -> Result<Loaded> {
    let decode_err = |message: String| Error::Decode {
        path: path.to_path_buf(),
        message,
    };
    let format = sniff(bytes).ok_or_else(|| {
        decode_err("not an EXR, Radiance .hdr, PNG or JPEG file (unrecognised signature)".into())
    })?;
    let mut warnings = Vec::new();
    let (w, h, data, attr, compression) = match format {
        FileFormat::Exr => {
            let hdr =
                exr_prescan(bytes).map_err(|m| decode_err(format!("damaged EXR header: {m}")))?;
            if hdr.compression >= 10 {
                return Err(Error::UnsupportedCompression {
                    path: path.to_path_buf(),
                    compression: compression_name(hdr.compression).to_string(),
                });
            }
            if hdr.deep {
                return Err(decode_err(
                    "deep EXR images are not environment maps".into(),
                ));
            }
            opts.limits.check(path, hdr.width, hdr.height)?;
            // A 1.4 kB file declaring huge tiles made the exr crate allocate 1 GB for one block
            // (found by fuzzing): tiles are held to the same limits as the image.
            if let Some((tw, th)) = hdr.tile {
                opts.limits.check(path, tw, th)?;
            }
            let (w, h, data) = if is_dwa(hdr.compression) {
                decode_dwa(bytes, &opts.limits).map_err(decode_err)?
            } else {
                decode_exr(bytes, &opts.limits).map_err(decode_err)?
            };
            let attr = match hdr.layout_attr.as_deref() {
                None => None,
                Some(s) => match Layout::parse(s) {
                    Some(l) => Some(l),
                    None => {
                        warnings.push(format!(
                            "{}: unknown {LAYOUT_ATTRIBUTE} '{s}' ignored",
                            path.display()
                        ));
                        None
                    }
                },
            };
            (
                w,
                h,
                data,
                attr,
                Some(compression_name(hdr.compression).to_string()),
            )
        }
        _ => {
            let (w, h, data) = decode_with_image(bytes, path, format, &opts.limits)?;
            (w, h, data, None, None)
        }
    };
    let (layout, layout_source) = match (opts.layout, attr) {
        (Some(l), a) => {
            if let Some(a) = a.filter(|a| *a != l) {
                warnings.push(format!(
                    "{}: file says layout '{a}', using '{l}' as asked",
                    path.display()
                ));
            }
            (l, LayoutSource::Explicit)
        }
        (None, Some(a)) => (a, LayoutSource::Attribute),
        (None, None) => (layout_from_shape(w, h).ok_or_else(|| Error::Layout {
            path: path.to_path_buf(),
            message: format!(
                "cannot tell the layout of a {w}×{h} image (2:1 is equirect, 1:1 angular, 1:6/6:1/4:3/3:4 cube); pass --in-layout"
            ),
        })?, LayoutSource::Shape),
    };
    let (shape, data) = arrange(layout, w, h, data).ok_or_else(|| Error::Layout {
        path: path.to_path_buf(),
        message: format!("a {w}×{h} image cannot be a {layout} map"),
    })?;
    let mut map = EnvMap::from_data(shape, data).expect("arranged data matches its shape");
    let invalid = map.sanitize();
    let values = 3 * map.shape().pixel_count() as u64;
    if invalid.total() == values {
        return Err(Error::Decode {
            path: path.to_path_buf(),
            message: format!(
                "no usable radiance: every channel value is NaN, Inf or negative ({invalid})"
            ),
        });
    }
    Ok(Loaded {
        map,
        invalid,
        format,
        layout_source,
        file_dims: (w, h),
        compression,
        warnings,
    })
}

fn sniff(b: &[u8]) -> Option<FileFormat> {
    if b.starts_with(&[0x76, 0x2f, 0x31, 0x01]) {
        Some(FileFormat::Exr)
    } else if b.starts_with(b"#?") {
        Some(FileFormat::Hdr)
    } else if b.starts_with(&[0x89, b'P', b'N', b'G']) {
        Some(FileFormat::Png)
    } else if b.starts_with(&[0xff, 0xd8, 0xff]) {
        Some(FileFormat::Jpeg)
    } else {
        None
    }
}

fn layout_from_shape(w: usize, h: usize) -> Option<Layout> {
    if w == 2 * h {
        Some(Layout::Equirect)
    } else if w == h {
        Some(Layout::Angular)
    } else if h == 6 * w || w == 6 * h || 3 * w == 4 * h || 4 * w == 3 * h {
        Some(Layout::Cube)
    } else {
        None
    }
}

/// Brings image data into the layout's storage (cube crosses and strips → vertical strip).
fn arrange(
    layout: Layout,
    w: usize,
    h: usize,
    data: Vec<[f32; 3]>,
) -> Option<(MapShape, Vec<[f32; 3]>)> {
    if layout != Layout::Cube {
        return MapShape::from_dims(layout, w, h).map(|s| (s, data));
    }
    // (column, row, rotated 180°) of each face, in GL order +X −X +Y −Y +Z −Z, per arrangement.
    let (n, cells): (usize, [(usize, usize, bool); 6]) = if h == 6 * w {
        return Some((MapShape::cube(w), data));
    } else if w == 6 * h {
        (
            h,
            [
                (0, 0, false),
                (1, 0, false),
                (2, 0, false),
                (3, 0, false),
                (4, 0, false),
                (5, 0, false),
            ],
        )
    } else if 3 * w == 4 * h && w.is_multiple_of(4) {
        (
            w / 4,
            [
                (2, 1, false),
                (0, 1, false),
                (1, 0, false),
                (1, 2, false),
                (1, 1, false),
                (3, 1, false),
            ],
        )
    } else if 4 * w == 3 * h && w.is_multiple_of(3) {
        (
            w / 3,
            [
                (2, 1, false),
                (0, 1, false),
                (1, 0, false),
                (1, 2, false),
                (1, 1, false),
                (1, 3, true),
            ],
        )
    } else {
        return None;
    };
    let mut out = Vec::with_capacity(6 * n * n);
    for &(cx, cy, rot) in &cells {
        for y in 0..n {
            for x in 0..n {
                let (sx, sy) = if rot { (n - 1 - x, n - 1 - y) } else { (x, y) };
                out.push(data[(cy * n + sy) * w + cx * n + sx]);
            }
        }
    }
    Some((MapShape::cube(n), out))
}

/// What the bounded EXR header pre-scan extracts.
#[derive(Debug, Clone)]
struct ExrHeader {
    width: u64,
    height: u64,
    compression: u8,
    deep: bool,
    layout_attr: Option<String>,
    /// Tile size (`tiles` attribute), if tiled: the exr crate sizes block buffers by it.
    tile: Option<(u64, u64)>,
}

fn compression_name(c: u8) -> &'static str {
    [
        "none", "RLE", "ZIPS", "ZIP", "PIZ", "PXR24", "B44", "B44A", "DWAA", "DWAB",
    ]
    .get(c as usize)
    .copied()
    .unwrap_or("unknown")
}

/// Parses the first header of an EXR file without allocating more than the attribute names.
fn exr_prescan(b: &[u8]) -> std::result::Result<ExrHeader, String> {
    if b.len() < 8 {
        return Err("file is shorter than the EXR signature".into());
    }
    let flags = u32::from_le_bytes([b[4], b[5], b[6], b[7]]);
    if flags & 0xff != 2 {
        return Err(format!("EXR version {} (expected 2)", flags & 0xff));
    }
    let deep = flags & 0x800 != 0;
    let mut pos = 8usize;
    let cstr = |pos: &mut usize| -> std::result::Result<String, String> {
        let rest = b.get(*pos..).ok_or("truncated")?;
        let end = rest
            .iter()
            .take(256)
            .position(|&c| c == 0)
            .ok_or("truncated or overlong attribute name")?;
        let s = String::from_utf8_lossy(&rest[..end]).into_owned();
        *pos += end + 1;
        Ok(s)
    };
    let (mut window, mut compression, mut layout_attr, mut tile) = (None, None, None, None);
    loop {
        let name = cstr(&mut pos)?;
        if name.is_empty() {
            break;
        }
        let ty = cstr(&mut pos)?;
        let size = b.get(pos..pos + 4).ok_or("truncated attribute size")?;
        let size = i32::from_le_bytes([size[0], size[1], size[2], size[3]]);
        pos += 4;
        if size < 0 || pos + size as usize > b.len() {
            return Err(format!(
                "attribute '{name}' has size {size}, beyond the end of the file"
            ));
        }
        let val = &b[pos..pos + size as usize];
        pos += size as usize;
        match (name.as_str(), ty.as_str()) {
            ("dataWindow", "box2i") if val.len() == 16 => {
                let g = |k: usize| {
                    i32::from_le_bytes([val[4 * k], val[4 * k + 1], val[4 * k + 2], val[4 * k + 3]])
                        as i64
                };
                window = Some((g(0), g(1), g(2), g(3)));
            }
            ("compression", "compression") if val.len() == 1 => compression = Some(val[0]),
            ("tiles", "tiledesc") if val.len() == 9 => {
                let g = |k: usize| {
                    u32::from_le_bytes([val[4 * k], val[4 * k + 1], val[4 * k + 2], val[4 * k + 3]])
                        as u64
                };
                tile = Some((g(0), g(1)));
            }
            (LAYOUT_ATTRIBUTE, "string") => {
                layout_attr = Some(String::from_utf8_lossy(val).into_owned())
            }
            _ => {}
        }
    }
    let (x0, y0, x1, y1) = window.ok_or("no dataWindow attribute")?;
    let compression = compression.ok_or("no compression attribute")?;
    if x1 < x0 || y1 < y0 {
        return Err(format!(
            "empty or inverted dataWindow ({x0},{y0})–({x1},{y1})"
        ));
    }
    Ok(ExrHeader {
        width: (x1 - x0 + 1) as u64,
        height: (y1 - y0 + 1) as u64,
        compression,
        deep,
        layout_attr,
        tile,
    })
}

type Pixels = (usize, usize, Vec<[f32; 3]>);

/// DWAA (8) or DWAB (9): decoded by [`crate::dwa`], not the `exr` crate.
fn is_dwa(compression: u8) -> bool {
    compression == 8 || compression == 9
}

/// A DWAA/DWAB scanline EXR → RGB (R, G, B channels, or grey from a lone Y).
fn decode_dwa(bytes: &[u8], limits: &Limits) -> std::result::Result<Pixels, String> {
    let l = crate::dwa::DwaLimits {
        max_dimension: limits.max_dimension,
        max_pixels: limits.max_pixels,
    };
    let img = crate::dwa::decode(bytes, &l).map_err(|e| e.to_string())?;
    let rgb = img.rgb().map_err(|e| e.to_string())?;
    Ok((img.width, img.height, rgb))
}

fn decode_exr(bytes: &[u8], limits: &Limits) -> std::result::Result<Pixels, String> {
    use exr::prelude::*;
    // The layer the exr crate picks can be larger than the first header the pre-scan checked
    // (a fuzzed file with a second header asked for 8 GB): such a layer gets no buffer, its
    // pixels are dropped and the size mismatch below becomes the error.
    let max_pixels = limits.max_pixels;
    // The decoder is a third-party parser fed user input: contain any panic as an error.
    let result = std::panic::catch_unwind(|| {
        read()
            .no_deep_data()
            .largest_resolution_level()
            .rgb_channels(
                |res, _| {
                    let n = (res.width() as u64).saturating_mul(res.height() as u64);
                    let n = if n <= max_pixels { n as usize } else { 0 };
                    (res.width(), vec![[0.0f32; 3]; n])
                },
                |px: &mut (usize, Vec<[f32; 3]>), pos, (r, g, b): (f32, f32, f32)| {
                    if let Some(p) = px.1.get_mut(pos.y() * px.0 + pos.x()) {
                        *p = [r, g, b];
                    }
                },
            )
            .first_valid_layer()
            .all_attributes()
            .from_buffered(Cursor::new(bytes))
    });
    match result {
        Ok(Ok(img)) => {
            let size = img.layer_data.size;
            let (_, data) = img.layer_data.channel_data.pixels;
            if data.len() != size.width() * size.height() {
                return Err(format!(
                    "the EXR layer is {}×{} pixels, beyond the limit of {max_pixels} pixels",
                    size.width(),
                    size.height()
                ));
            }
            Ok((size.width(), size.height(), data))
        }
        Ok(Err(e)) => Err(match e {
            exr::error::Error::NotSupported(m) => format!("unsupported EXR feature: {m}"),
            exr::error::Error::Invalid(m) => {
                format!("invalid EXR: {m} (truncated or damaged, or no R, G, B channels)")
            }
            exr::error::Error::Io(e) => format!("truncated or unreadable EXR data: {e}"),
            other => other.to_string(),
        }),
        Err(_) => Err("the EXR decoder failed on damaged data".into()),
    }
}

fn decode_with_image(
    bytes: &[u8],
    path: &Path,
    format: FileFormat,
    limits: &Limits,
) -> Result<Pixels> {
    let fmt = match format {
        FileFormat::Hdr => image::ImageFormat::Hdr,
        FileFormat::Png => image::ImageFormat::Png,
        FileFormat::Jpeg => image::ImageFormat::Jpeg,
        FileFormat::Exr => unreachable!("EXR is decoded by the exr crate"),
    };
    let decode_err = |e: image::ImageError| match e {
        image::ImageError::Limits(l) => Error::TooLarge {
            path: path.to_path_buf(),
            width: 0,
            height: 0,
            limit: l.to_string(),
        },
        other => Error::Decode {
            path: path.to_path_buf(),
            message: other.to_string(),
        },
    };
    // The header alone gives the dimensions (no pixel allocation); check them against our limits
    // first so the message can name them, then decode under the same limits.
    let (w, h) = image::ImageReader::with_format(Cursor::new(bytes), fmt)
        .into_dimensions()
        .map_err(decode_err)?;
    limits.check(path, w as u64, h as u64)?;
    let mut lim = image::Limits::default();
    lim.max_image_width = Some(limits.max_dimension.min(u32::MAX as u64) as u32);
    lim.max_image_height = Some(limits.max_dimension.min(u32::MAX as u64) as u32);
    lim.max_alloc = Some(limits.max_pixels.saturating_mul(16));
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), fmt);
    reader.limits(lim);
    // A decoder bug must not take the process down with it: zune-jpeg 0.5.15 panics in its AVX2
    // IDCT on some corrupt JPEGs (found by fuzz target map_jpeg). Where panics unwind (not wasm32),
    // such a file becomes a decode error like any other.
    let img = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| reader.decode()))
        .map_err(|_| Error::Decode {
            path: path.to_path_buf(),
            message: format!(
                "the {format:?} decoder failed on this file (a panic inside the decoder: corrupt data)"
            ),
        })?
        .map_err(decode_err)?;
    let rgb = img.to_rgb32f();
    let srgb = format != FileFormat::Hdr;
    let data = rgb
        .pixels()
        .map(|p| if srgb { p.0.map(srgb_decode) } else { p.0 })
        .collect();
    Ok((w as usize, h as usize, data))
}

/// Precision of EXR output channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ExrPrecision {
    /// 32-bit float.
    #[default]
    F32,
    /// 16-bit half float (values above 65504 become Inf — checked and refused).
    F16,
}

/// Encodes a map as a ZIP-compressed (lossless) EXR with the `envlight:layout` attribute.
pub fn encode_exr(map: &EnvMap, precision: ExrPrecision) -> std::result::Result<Vec<u8>, String> {
    let shape = map.shape();
    encode_exr_rgb(
        shape.width,
        shape.height,
        map.data(),
        precision,
        Some(shape.layout),
    )
}

/// Encodes linear RGB pixels (row-major, `w`×`h`) as a ZIP-compressed EXR; `layout` adds the
/// `envlight:layout` attribute (maps), `None` writes a plain image (renders).
pub fn encode_exr_rgb(
    w: usize,
    h: usize,
    data: &[[f32; 3]],
    precision: ExrPrecision,
    layout: Option<Layout>,
) -> std::result::Result<Vec<u8>, String> {
    use exr::prelude::*;
    if data.len() != w * h || data.is_empty() {
        return Err(format!("{} pixels do not make a {w}×{h} image", data.len()));
    }
    let mut attrs = LayerAttributes::named("rgb");
    if let Some(l) = layout {
        attrs.other.insert(
            Text::from(LAYOUT_ATTRIBUTE),
            AttributeValue::Text(Text::from(l.name())),
        );
    }
    let enc = Encoding {
        compression: Compression::ZIP16,
        ..Encoding::FAST_LOSSLESS
    };
    let size = (w, h);
    let mut buf = Cursor::new(Vec::new());
    let res = match precision {
        ExrPrecision::F32 => {
            let ch = SpecificChannels::rgb(|p: Vec2<usize>| {
                let v = data[p.y() * w + p.x()];
                (v[0], v[1], v[2])
            });
            Image::from_layer(Layer::new(size, attrs, enc, ch))
                .write()
                .to_buffered(&mut buf)
        }
        ExrPrecision::F16 => {
            if data.iter().flatten().any(|v| v.abs() > 65504.0) {
                return Err("values above 65504 do not fit half floats; write f32".into());
            }
            let ch = SpecificChannels::rgb(|p: Vec2<usize>| {
                let v = data[p.y() * w + p.x()];
                (
                    f16::from_f32(v[0]),
                    f16::from_f32(v[1]),
                    f16::from_f32(v[2]),
                )
            });
            Image::from_layer(Layer::new(size, attrs, enc, ch))
                .write()
                .to_buffered(&mut buf)
        }
    };
    res.map_err(|e| e.to_string())?;
    Ok(buf.into_inner())
}

/// Reads a plain image (a background photo): EXR, `.hdr`, PNG or JPEG → (width, height, linear RGB).
/// PNG/JPEG are sRGB-decoded; NaN/Inf/negative values become 0 and are counted in the stats.
pub fn read_image(
    path: &Path,
    limits: &Limits,
) -> Result<(usize, usize, Vec<[f32; 3]>, SanitizeStats)> {
    let bytes = read_limited(path, limits)?;
    let decode_err = |message: String| Error::Decode {
        path: path.to_path_buf(),
        message,
    };
    let format = sniff(&bytes).ok_or_else(|| {
        decode_err("not an EXR, Radiance .hdr, PNG or JPEG file (unrecognised signature)".into())
    })?;
    let (w, h, mut data) = match format {
        FileFormat::Exr => {
            let hdr =
                exr_prescan(&bytes).map_err(|m| decode_err(format!("damaged EXR header: {m}")))?;
            if hdr.compression >= 10 {
                return Err(Error::UnsupportedCompression {
                    path: path.to_path_buf(),
                    compression: compression_name(hdr.compression).to_string(),
                });
            }
            if hdr.deep {
                return Err(decode_err("deep EXR images are not supported".into()));
            }
            limits.check(path, hdr.width, hdr.height)?;
            if is_dwa(hdr.compression) {
                decode_dwa(&bytes, limits).map_err(decode_err)?
            } else {
                decode_exr(&bytes, limits).map_err(decode_err)?
            }
        }
        _ => decode_with_image(&bytes, path, format, limits)?,
    };
    let st = crate::envmap::sanitize_pixels(&mut data);
    Ok((w, h, data, st))
}

/// Encodes a map as Radiance RGBE (`.hdr`); the layout is implied by the shape (cube: 1:6 strip).
pub fn encode_hdr(map: &EnvMap) -> std::result::Result<Vec<u8>, String> {
    let shape = map.shape();
    let px: Vec<image::Rgb<f32>> = map.data().iter().map(|p| image::Rgb(*p)).collect();
    let mut buf = Vec::new();
    image::codecs::hdr::HdrEncoder::new(&mut buf)
        .encode(&px, shape.width, shape.height)
        .map_err(|e| e.to_string())?;
    Ok(buf)
}

/// Encodes 8-bit sRGB pixels as PNG.
pub fn encode_png_rgb8(w: usize, h: usize, rgb: &[u8]) -> std::result::Result<Vec<u8>, String> {
    use image::ImageEncoder;
    let mut buf = Vec::new();
    image::codecs::png::PngEncoder::new(&mut buf)
        .write_image(rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(buf)
}

/// Writes a map to `path`, choosing EXR or `.hdr` from the extension.
pub fn write_map(path: &Path, map: &EnvMap, precision: ExrPrecision, force: bool) -> Result<()> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let bytes = match ext.as_str() {
        "exr" => encode_exr(map, precision),
        "hdr" | "pic" => encode_hdr(map),
        _ => {
            return Err(Error::Encode {
                path: path.to_path_buf(),
                message: "unknown output extension (use .exr or .hdr)".into(),
            })
        }
    }
    .map_err(|message| Error::Encode {
        path: path.to_path_buf(),
        message,
    })?;
    write_atomic(path, &bytes, force)
}

/// Writes bytes to `path` atomically: a temporary file beside it, flushed, then renamed over. Refuses
/// to replace an existing file unless `force`.
pub fn write_atomic(path: &Path, bytes: &[u8], force: bool) -> Result<()> {
    if !force && path.exists() {
        return Err(Error::Exists {
            path: path.to_path_buf(),
        });
    }
    let tmp = temp_sibling(path);
    let io_err = |p: &Path, source| Error::Io {
        path: p.to_path_buf(),
        source,
    };
    let res = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_err(path, e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io_err(path, e)
    })
}

/// A hidden temporary name next to `path` (same file system, so rename is atomic).
pub fn temp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_cross_arrangements_agree() {
        // Build a horizontal cross whose faces hold their own index, check the strip.
        let n = 3;
        let (w, h) = (4 * n, 3 * n);
        let cells = [(2, 1), (0, 1), (1, 0), (1, 2), (1, 1), (3, 1)];
        let mut data = vec![[-1.0f32; 3]; w * h];
        for (f, (cx, cy)) in cells.iter().enumerate() {
            for y in 0..n {
                for x in 0..n {
                    data[(cy * n + y) * w + cx * n + x] = [f as f32, x as f32, y as f32];
                }
            }
        }
        let (shape, strip) = arrange(Layout::Cube, w, h, data).unwrap();
        assert_eq!(shape, MapShape::cube(n));
        for f in 0..6 {
            for y in 0..n {
                for x in 0..n {
                    assert_eq!(strip[(f * n + y) * n + x], [f as f32, x as f32, y as f32]);
                }
            }
        }
    }

    #[test]
    fn prescan_rejects_garbage_without_panicking() {
        let mut b = vec![0x76, 0x2f, 0x31, 0x01, 2, 0, 0, 0];
        b.extend_from_slice(b"dataWindow\0box2i\0");
        b.extend_from_slice(&(1_000_000i32).to_le_bytes());
        assert!(exr_prescan(&b).is_err());
        for cut in 0..b.len() {
            let _ = exr_prescan(&b[..cut]);
        }
    }
}
