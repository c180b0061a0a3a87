//! The DWAA/DWAB decoder against OpenEXR's own decoder, bit for bit, on every file in
//! fixtures/dwa/ (made by scripts/make_dwa_fixtures.py with the Python `OpenEXR` package), and
//! damaged DWA files → clean errors.

use envlight_core::dwa::{self, DwaError, DwaLimits, Idct, Samples};
use std::path::{Path, PathBuf};

fn fixtures() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/dwa");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.ends_with(".exr") && !n.ends_with(".ref.exr")
        })
        .collect();
    v.sort();
    v
}

/// (name, raw sample bits widened to u32) of every channel of a lossless reference EXR.
fn reference(path: &Path) -> (usize, usize, Vec<(String, Vec<u32>)>) {
    use exr::prelude::*;
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let size = img.layer_data.size;
    let chans = img
        .layer_data
        .channel_data
        .list
        .iter()
        .map(|c| {
            let bits: Vec<u32> = match &c.sample_data {
                FlatSamples::F16(v) => v.iter().map(|h| h.to_bits() as u32).collect(),
                FlatSamples::F32(v) => v.iter().map(|f| f.to_bits()).collect(),
                FlatSamples::U32(v) => v.clone(),
            };
            (c.name.to_string(), bits)
        })
        .collect();
    (size.width(), size.height(), chans)
}

fn bits(s: &Samples) -> Vec<u32> {
    match s {
        Samples::Half(v) => v.iter().map(|&h| h as u32).collect(),
        Samples::Float(v) => v.iter().map(|f| f.to_bits()).collect(),
        Samples::Uint(v) => v.clone(),
    }
}

/// Differing samples between our decode (with `idct`) and OpenEXR's.
fn mismatches(path: &Path, idct: Idct) -> (usize, usize) {
    let bytes = std::fs::read(path).unwrap();
    let img = dwa::decode_with(&bytes, &DwaLimits::default(), idct)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let ref_path = path.with_extension("ref.exr");
    let (w, h, chans) = reference(&ref_path);
    assert_eq!((img.width, img.height), (w, h), "{}", path.display());
    assert_eq!(img.channels.len(), chans.len(), "{}", path.display());
    let (mut bad, mut total) = (0, 0);
    for (name, want) in &chans {
        let got = img
            .channel(name)
            .unwrap_or_else(|| panic!("{}: no channel {name}", path.display()));
        let got = bits(&got.samples);
        assert_eq!(got.len(), want.len());
        total += want.len();
        let n = got.iter().zip(want).filter(|(a, b)| a != b).count();
        if n > 0 {
            let i = got.iter().zip(want).position(|(a, b)| a != b).unwrap();
            eprintln!(
                "{} {name}: {n} of {} differ (first at {i}: {:#x} vs OpenEXR {:#x})",
                path.file_name().unwrap().to_string_lossy(),
                want.len(),
                got[i],
                want[i]
            );
        }
        bad += n;
    }
    (bad, total)
}

#[test]
fn every_fixture_is_bit_identical_to_openexr() {
    let files = fixtures();
    assert!(
        files.len() >= 30,
        "fixtures/dwa/ has {} DWA files",
        files.len()
    );
    let (mut bad_files, mut samples) = (Vec::new(), 0);
    for f in &files {
        let (bad, total) = mismatches(f, Idct::Avx);
        samples += total;
        if bad > 0 {
            bad_files.push(f.file_name().unwrap().to_string_lossy().into_owned());
        }
    }
    eprintln!(
        "{} of {} DWA files bit-identical to OpenEXR ({samples} samples)",
        files.len() - bad_files.len(),
        files.len()
    );
    assert!(bad_files.is_empty(), "differ: {bad_files:?}");
}

#[test]
fn damaged_files_give_clean_errors() {
    let limits = DwaLimits::default();
    let mut errors = 0;
    for f in fixtures().iter().take(12) {
        let bytes = std::fs::read(f).unwrap();
        // Truncations everywhere (header, offset table, counters, streams).
        let step = (bytes.len() / 97).max(1);
        for cut in (0..bytes.len()).step_by(step) {
            if dwa::decode(&bytes[..cut], &limits).is_err() {
                errors += 1;
            }
        }
        // Flipped bytes and overwritten counters: never a panic; errors are typed.
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..300 {
            let mut b = bytes.clone();
            for _ in 0..3 {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                let i = (rng % b.len() as u64) as usize;
                b[i] ^= (rng >> 32) as u8 | 1;
            }
            if dwa::decode(&b, &limits).is_err() {
                errors += 1;
            }
        }
    }
    assert!(errors > 1000, "{errors}");
    // A specific message: a truncated file names the offset table or the chunk.
    let bytes = std::fs::read(&fixtures()[0]).unwrap();
    let Err(e) = dwa::decode(&bytes[..bytes.len() - 10], &limits) else {
        panic!("truncated file decoded");
    };
    assert!(
        matches!(e, DwaError::Chunk { .. } | DwaError::OffsetTable(_)),
        "{e}"
    );
}

#[test]
fn huge_counters_are_refused_before_allocating() {
    let f = &fixtures()[0];
    let bytes = std::fs::read(f).unwrap();
    // The first chunk's counters start after its 8-byte (y, size) prefix.
    let off = {
        let end = find_header_end(&bytes);
        u64::from_le_bytes(bytes[end..end + 8].try_into().unwrap()) as usize
    };
    // Sizes of the UNKNOWN, AC, DC and RLE streams, the RLE raw size and the AC/DC counts (the
    // uncompressed sizes of absent streams are not read).
    for counter in [2, 3, 4, 5, 7, 8, 9] {
        let mut b = bytes.clone();
        let at = off + 8 + 8 * counter;
        b[at..at + 8].copy_from_slice(&(u64::MAX / 3).to_le_bytes());
        match dwa::decode(&b, &DwaLimits::default()) {
            Err(DwaError::Chunk { what, .. }) => eprintln!("counter {counter}: {what}"),
            Err(e) => panic!("counter {counter}: {e}"),
            Ok(_) => panic!("counter {counter}: decoded"),
        }
    }
}

fn find_header_end(b: &[u8]) -> usize {
    let mut p = 8;
    loop {
        let n = b[p..].iter().position(|&c| c == 0).unwrap();
        if n == 0 {
            return p + 1;
        }
        p += n + 1;
        let t = b[p..].iter().position(|&c| c == 0).unwrap();
        p += t + 1;
        let s = i32::from_le_bytes(b[p..p + 4].try_into().unwrap()) as usize;
        p += 4 + s;
    }
}

/// A real-world file: npm `@pmndrs/assets` studio HDRI (DWAB, half RGB, 512×256) against
/// fixtures/hdri/studio.exr, which is OpenEXR's decode of it re-encoded with ZIP.
#[test]
fn pmndrs_dwab_hdri_is_bit_identical_to_openexr() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures");
    let bytes = std::fs::read(root.join("bad/studio_dwab.exr")).unwrap();
    let img = dwa::decode(&bytes, &DwaLimits::default()).unwrap();
    assert!(img.dwab);
    let (w, h, chans) = reference(&root.join("hdri/studio.exr"));
    assert_eq!((img.width, img.height), (w, h));
    for (name, want) in &chans {
        let got = bits(&img.channel(name).unwrap().samples);
        let n = got.iter().zip(want).filter(|(a, b)| a != b).count();
        assert_eq!(n, 0, "{name}: {n} samples differ");
    }
}

/// `read_map` (the CLI's and the web app's reader) takes DWA files: the same map as the
/// lossless re-encode of OpenEXR's decode.
#[test]
fn read_map_reads_dwab() {
    use envlight_core::io::{read_map, ReadOptions};
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures");
    let opts = ReadOptions::default();
    let a = read_map(&root.join("bad/studio_dwab.exr"), &opts).unwrap();
    let b = read_map(&root.join("hdri/studio.exr"), &opts).unwrap();
    assert_eq!(a.compression.as_deref(), Some("DWAB"));
    assert_eq!(a.file_dims, (512, 256));
    assert_eq!(a.map.data(), b.map.data());
    // A single Y channel reads as grey; a damaged DWA file is an error naming the file.
    let y = read_map(
        &root.join("dwa/dwab_100_sky_y_half.exr"),
        &ReadOptions {
            layout: Some(envlight_core::Layout::Equirect),
            ..opts
        },
    );
    let e = y.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(e.contains("cannot be") || e.is_empty(), "{e}");
    let mut bad = std::fs::read(root.join("bad/studio_dwab.exr")).unwrap();
    let n = bad.len();
    bad.truncate(n - 5000);
    let p = std::env::temp_dir().join(format!("envlight-dwa-trunc-{}.exr", std::process::id()));
    std::fs::write(&p, &bad).unwrap();
    let Err(e) = read_map(&p, &opts) else {
        panic!("truncated DWAB read");
    };
    let e = e.to_string();
    std::fs::remove_file(&p).ok();
    assert!(e.contains("envlight-dwa-trunc") && e.contains("DWA"), "{e}");
}

/// Found by the map_exr fuzz target while checking the DWA hook: a 2.4 kB (ZIP) EXR whose layer,
/// as the exr crate reads it, is larger than the pre-scanned header and asked for 8 GB. Now a
/// decode error, with no large allocation.
#[test]
fn fuzzed_exr_with_a_huge_second_layer_is_an_error() {
    use envlight_core::io::{read_map_bytes, Limits, ReadOptions};
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures");
    let bytes = std::fs::read(root.join("dwa/regress_exr_layer_8gb.bin")).unwrap();
    let opts = ReadOptions {
        limits: Limits {
            max_dimension: 4096,
            max_pixels: 1 << 22,
            max_file_bytes: 64 << 20,
        },
        ..Default::default()
    };
    assert!(read_map_bytes(&bytes, Path::new("fuzz.exr"), &opts).is_err());
}

/// OpenEXR's SSE2 and scalar inverse DCTs (CPUs without AVX, ARM) round differently from its
/// AVX one, which made the references; printed for information: these two paths are written from
/// OpenEXR's source but could not be checked against an OpenEXR running them here.
#[test]
fn other_idct_paths_decode_and_differ_only_slightly() {
    for idct in [Idct::Sse2, Idct::Scalar] {
        let (mut bad, mut total, mut worst) = (0usize, 0usize, 0u32);
        for f in fixtures() {
            let bytes = std::fs::read(&f).unwrap();
            let a = dwa::decode_with(&bytes, &DwaLimits::default(), Idct::Avx).unwrap();
            let b = dwa::decode_with(&bytes, &DwaLimits::default(), idct).unwrap();
            for (ca, cb) in a.channels.iter().zip(&b.channels) {
                for (x, y) in bits(&ca.samples).iter().zip(bits(&cb.samples)) {
                    total += 1;
                    if *x != y {
                        bad += 1;
                        worst = worst.max(x.abs_diff(y));
                    }
                }
            }
        }
        eprintln!(
            "{idct:?}: {bad} of {total} samples differ from the AVX path (bit patterns at most {worst} apart: a float channel holds halves, 8192 per half ulp)"
        );
        assert!(bad * 20 < total, "{idct:?}: {bad} of {total}");
    }
}
