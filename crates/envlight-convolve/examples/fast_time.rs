//! Development timing of the fast method on a bundled HDRI: `cargo run --release --example fast_time
//! [IN] [OUT] [MAP] [REPEATS]` prints the per-stage seconds and each lobe's plan (env: SHIN, TOL,
//! SPOT, PLAN).
use envlight_convolve::{convolve, ConvolveOptions, Method};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{Frame, MapShape};
use std::path::Path;
use std::sync::atomic::AtomicBool;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let n_in: usize = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(1024);
    let n_out: usize = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(1024);
    let name = a.get(3).map(String::as_str).unwrap_or("esplanade");
    let reps: usize = a.get(4).and_then(|s| s.parse().ok()).unwrap_or(1);
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../fixtures/hdri/{name}.exr"));
    let loaded = read_map(&path, &ReadOptions::default()).expect("bundled fixture");
    let input = loaded
        .map
        .resample(MapShape::angular(n_in), None, Frame::Z_UP, Frame::Z_UP);
    let shin: Vec<f64> = std::env::var("SHIN")
        .unwrap_or("1,5,10,20,40,60,100,160".into())
        .split(',')
        .map(|s| s.parse().expect("shininess"))
        .collect();
    let mut opts = ConvolveOptions::new(MapShape::angular(n_out), shin);
    opts.method = Method::Fast;
    if let Ok(t) = std::env::var("TOL") {
        opts.tolerance = t.parse().expect("tolerance");
    }
    if let Ok(k) = std::env::var("SPOT") {
        opts.spot_check = k.parse().expect("spot");
    }
    for _ in 0..reps {
        let t = std::time::Instant::now();
        let f = convolve(&input, &opts, &|_, _| {}, &AtomicBool::new(false)).expect("fast");
        let fr = f.report.fast.as_ref().expect("fast report");
        println!(
            "{name} {n_in}² → {n_out}²: {:.3} s (tree {:.3}, harmonics {:.3}, direct {:.3}, spot {:.3}), spot max {:.2e}, tree direct nodes/output {:.0}",
            t.elapsed().as_secs_f64(),
            fr.seconds[0],
            fr.seconds[1],
            fr.seconds[2],
            fr.seconds[3],
            fr.spot_check.as_ref().map_or(0.0, |s| s.max_error_all),
            fr.tree_direct_nodes_per_output
        );
        if std::env::var("PLAN").is_ok() {
            for p in &fr.lobes {
                println!(
                    "  {:?} {} l={:?} in={:?} out={:?} cap={:?}",
                    p.lobe, p.strategy, p.l_max, p.grid_in, p.grid_out, p.cap_deg
                );
            }
        }
    }
}
