//! Issue 16 (5): `capture` gives the same bits for any thread count (1 vs 2 threads differed in
//! 1 421 values by up to 2.8e-7 relative: the merge's partial sums were split by thread count).

use envlight_capture::pipeline::{capture, CaptureOptions, CaptureOutput};
use envlight_capture::simulate::{simulate, SimConfig};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::MapShape;
use std::path::Path;

fn bits(m: &envlight_core::EnvMap) -> Vec<u32> {
    m.data().iter().flatten().map(|v| v.to_bits()).collect()
}

#[test]
fn capture_is_bit_identical_on_1_and_2_threads() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/hdri/venice.exr");
    let gt = read_map(&p, &ReadOptions::default()).unwrap().map;
    let cfg = SimConfig {
        width: 160,
        height: 120,
        fps: 6.0,
        duration_s: 4.0,
        seed: 3,
        ..SimConfig::default()
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    // Given exposures (the streaming merge) and estimated ones (batches of frames), with drift.
    for unknown in [false, true] {
        let run = |threads: usize| -> CaptureOutput {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                // Options made inside the pool, as the CLI makes them on its machine.
                let mut o = CaptureOptions::new(MapShape::angular(64));
                o.ignore_exposures = unknown;
                o.drift = true;
                capture(
                    &scan.manifest,
                    &scan.truth.response.inverse(),
                    &|i| Ok(scan.frames[i].clone()),
                    &o,
                    &|| false,
                    &|_, _, _| {},
                )
                .unwrap()
            })
        };
        let (a, b) = (run(1), run(2));
        assert!(a.stats.frames > 10, "a real merge");
        assert_eq!(bits(&a.map), bits(&b.map), "unknown exposures: {unknown}");
        assert_eq!(bits(&a.coverage), bits(&b.coverage));
        assert_eq!(a.exposures, b.exposures);
        assert_eq!(a.rotations, b.rotations);
    }
}

/// Issue 16 (7): a frame whose size disagrees with `image_size` names both the frame and the
/// manifest that declared the size.
#[test]
fn a_frame_size_mismatch_names_capture_json() {
    use envlight_capture::folder::{write_scan, CaptureFolder, FrameFormat};
    let gt = envlight_core::EnvMap::constant(MapShape::equirect(16), [0.5; 3]);
    let cfg = SimConfig {
        width: 64,
        height: 48,
        fps: 2.0,
        duration_s: 1.0,
        ..SimConfig::default()
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let dir = tempfile::tempdir().unwrap();
    write_scan(&scan, dir.path(), FrameFormat::Png, &|| false, &|_, _| {}).unwrap();
    let response = scan.truth.response.inverse().to_json();
    std::fs::write(dir.path().join(&scan.manifest.response), response).unwrap();
    let folder = CaptureFolder::open(dir.path()).unwrap();
    let frame = dir.path().join(&folder.manifest.frames[0].file);
    image::RgbImage::new(32, 32).save(&frame).unwrap();
    let msg = folder.load_frame(0).unwrap_err().to_string();
    assert!(msg.contains(&frame.display().to_string()), "{msg}");
    let manifest = dir.path().join("capture.json");
    assert!(msg.contains(&manifest.display().to_string()), "{msg}");
    assert!(msg.contains("32×32") && msg.contains("64×48"), "{msg}");
}
