//! Loads a bundled HDRI, resamples it into a 256² angular map and convolves it into an irradiance map
//! and eight Phong maps, printing the report. `cargo run --release --example convolve_fixture [SIZE]`
use envlight_convolve::{convolve, ConvolveOptions};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{Frame, MapShape};
use std::path::Path;
use std::sync::atomic::AtomicBool;

fn main() {
    let size: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(256);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/hdri/venice.exr");
    let loaded = read_map(&path, &ReadOptions::default()).expect("bundled fixture");
    println!(
        "{}: {:?}, {}",
        path.display(),
        loaded.map.shape(),
        loaded.invalid
    );
    let input = loaded
        .map
        .resample(MapShape::angular(size), None, Frame::Z_UP, Frame::Z_UP);
    let opts = ConvolveOptions::new(
        MapShape::angular(size),
        vec![1.0, 5.0, 10.0, 20.0, 40.0, 60.0, 100.0, 160.0],
    );
    let out = convolve(&input, &opts, &|_, _| {}, &AtomicBool::new(false)).expect("convolution");
    let r = &out.report;
    println!(
        "{}² → {}², {} lobes: {:.3} s wall ({:.3} s kernel), {:.3e} lobe-pairs/s, {} ({} threads), culled {:.1}%",
        size, size, r.lobes, r.wall_seconds, r.kernel_seconds, r.lobe_pairs_per_second, r.isa, r.threads,
        100.0 * r.culled_fraction
    );
    for q in &r.quadrature {
        println!(
            "  {:?}: furnace error {:.2e}{}",
            q.lobe,
            q.max_error,
            q.warning
                .as_deref()
                .map(|w| format!(" — {w}"))
                .unwrap_or_default()
        );
    }
}
