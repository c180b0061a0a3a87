//! Capture folders on disk: `capture.json` + frames (PNG/JPEG), and writing simulated scans.

use crate::manifest::Manifest;
use crate::response::Response;
use crate::simulate::Scan;
use crate::{CaptureError, Result};
use std::path::{Path, PathBuf};

pub const MANIFEST: &str = "capture.json";

fn io_err(path: &Path, e: std::io::Error) -> CaptureError {
    CaptureError::Io {
        path: path.display().to_string(),
        source: e,
    }
}

/// An opened, validated capture folder. Every frame file is checked to exist before any work.
pub struct CaptureFolder {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub response: Response,
    /// The manifest names a response file that is not there ([`CaptureFolder::open_lenient`]
    /// only; `response` is then sRGB, a stand-in for self-calibration from the scan).
    pub response_missing: bool,
}

impl CaptureFolder {
    pub fn open(dir: &Path) -> Result<CaptureFolder> {
        CaptureFolder::open_with(dir, false)
    }

    /// As [`CaptureFolder::open`], but a missing response file is not an error (the response is
    /// calibrated from the scan instead): `response` is sRGB and `response_missing` is set.
    pub fn open_lenient(dir: &Path) -> Result<CaptureFolder> {
        CaptureFolder::open_with(dir, true)
    }

    fn open_with(dir: &Path, lenient: bool) -> Result<CaptureFolder> {
        let mpath = dir.join(MANIFEST);
        if !dir.is_dir() {
            return Err(CaptureError::Manifest {
                path: dir.display().to_string(),
                msg: "not a folder (a capture is a folder holding capture.json and its frames)"
                    .into(),
            });
        }
        if !mpath.is_file() {
            return Err(CaptureError::Manifest {
                path: dir.display().to_string(),
                msg: format!("no {MANIFEST} in this folder (is it a capture?)"),
            });
        }
        let meta = std::fs::metadata(&mpath).map_err(|e| io_err(&mpath, e))?;
        if meta.len() > 256 << 20 {
            return Err(CaptureError::Manifest {
                path: mpath.display().to_string(),
                msg: format!("{} bytes is too large for a manifest", meta.len()),
            });
        }
        let text = std::fs::read_to_string(&mpath).map_err(|e| io_err(&mpath, e))?;
        let mname = mpath.display().to_string();
        let manifest = Manifest::parse(&text, &mname)?;
        for (i, f) in manifest.frames.iter().enumerate() {
            if !dir.join(&f.file).is_file() {
                return Err(CaptureError::Manifest {
                    path: mname,
                    msg: format!("frame {i} ({}): field `file`: no such file", f.file),
                });
            }
        }
        let builtin = matches!(manifest.response.as_str(), "srgb" | "linear");
        let missing = lenient && !builtin && !dir.join(&manifest.response).is_file();
        let response = if missing {
            Response::srgb()
        } else {
            load_response(dir, &manifest.response, &mname)?
        };
        Ok(CaptureFolder {
            dir: dir.to_path_buf(),
            manifest,
            response,
            response_missing: missing,
        })
    }

    /// Decode frame `i` to 8-bit RGB, checking its size against the manifest.
    pub fn load_frame(&self, i: usize) -> Result<Vec<u8>> {
        let f = &self.manifest.frames[i];
        let path = self.dir.join(&f.file);
        // Both files named: a size mismatch may be the manifest's fault as much as the frame's.
        let manifest = self.dir.join(MANIFEST);
        let ferr = |msg: String| CaptureError::Frame {
            path: path.display().to_string(),
            msg: format!("frame {i} of {}: {msg}", manifest.display()),
        };
        let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
        crate::manifest::decode_frame(&bytes, self.manifest.image_size, 1 << 30).map_err(ferr)
    }
}

/// The manifest's `response`: a built-in name or a file relative to the capture folder.
pub fn load_response(dir: &Path, name: &str, manifest_path: &str) -> Result<Response> {
    match name {
        "srgb" => Ok(Response::srgb()),
        "linear" => Ok(Response::linear()),
        file => {
            let p = dir.join(file);
            if !p.is_file() {
                return Err(CaptureError::Manifest {
                    path: manifest_path.into(),
                    msg: format!(
                        "field `response`: {} does not exist (run `envlight calibrate` on a bracket to make it, or use \"srgb\")",
                        p.display()
                    ),
                });
            }
            let text = std::fs::read_to_string(&p).map_err(|e| io_err(&p, e))?;
            Response::parse(&text, &p.display().to_string())
        }
    }
}

/// Frame file format for written scans.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameFormat {
    Png,
    /// JPEG at the given quality (what phones write).
    Jpeg(u8),
}

pub fn encode_frame(rgb: &[u8], w: u32, h: u32, fmt: FrameFormat) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    let r = match fmt {
        FrameFormat::Png => image::codecs::png::PngEncoder::new_with_quality(
            &mut out,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        )
        .write_image(rgb, w, h, image::ExtendedColorType::Rgb8),
        FrameFormat::Jpeg(q) => image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, q)
            .write_image(rgb, w, h, image::ExtendedColorType::Rgb8),
    };
    r.map_err(|e| CaptureError::Invalid(format!("encoding a frame: {e}")))?;
    Ok(out)
}

fn write(dir: &Path, rel: &str, bytes: &[u8]) -> Result<()> {
    let p = dir.join(rel);
    if let Some(parent) = p.parent() {
        std::fs::create_dir_all(parent).map_err(|e| io_err(parent, e))?;
    }
    std::fs::write(&p, bytes).map_err(|e| io_err(&p, e))
}

/// Write a simulated scan into `dir` (which the caller creates and later renames into place):
/// `capture.json`, `frames/`, `bracket/capture.json` + `bracket/frames/`, `truth.json`.
pub fn write_scan(
    scan: &Scan,
    dir: &Path,
    fmt: FrameFormat,
    cancel: &dyn Fn() -> bool,
    progress: &dyn Fn(usize, usize),
) -> Result<()> {
    let ext = match fmt {
        FrameFormat::Png => "png",
        FrameFormat::Jpeg(_) => "jpg",
    };
    let [w, h] = scan.manifest.image_size;
    let mut manifest = scan.manifest.clone();
    let mut bracket = scan.bracket.clone();
    for f in manifest.frames.iter_mut().chain(bracket.frames.iter_mut()) {
        f.file = f.file.replace(".png", &format!(".{ext}"));
    }
    let total = scan.frames.len() + scan.bracket_frames.len();
    for (i, (f, rgb)) in manifest.frames.iter().zip(&scan.frames).enumerate() {
        if cancel() {
            return Err(CaptureError::Cancelled);
        }
        write(dir, &f.file, &encode_frame(rgb, w, h, fmt)?)?;
        progress(i + 1, total);
    }
    for (i, (f, rgb)) in bracket.frames.iter().zip(&scan.bracket_frames).enumerate() {
        // Calibration wants lossless frames.
        let name = f.file.replace(&format!(".{ext}"), ".png");
        write(
            &dir.join("bracket"),
            &name,
            &encode_frame(rgb, w, h, FrameFormat::Png)?,
        )?;
        progress(scan.frames.len() + i + 1, total);
    }
    for f in bracket.frames.iter_mut() {
        f.file = f.file.replace(&format!(".{ext}"), ".png");
    }
    write(dir, MANIFEST, manifest.to_json().as_bytes())?;
    write(&dir.join("bracket"), MANIFEST, bracket.to_json().as_bytes())?;
    let truth = serde_json::to_string_pretty(&scan.truth).expect("truth serialises");
    write(dir, "truth.json", truth.as_bytes())?;
    write(
        dir,
        "true_response.json",
        scan.truth.response.inverse().to_json().as_bytes(),
    )?;
    Ok(())
}
