//! The fast method's progress on a GPU (issue 13): one increasing sequence of `(done, FAST_STEPS)`
//! that moves during the CPU's stages (a value in (0, FAST_PLAN_END] before the GPU passes' first),
//! then per GPU pass, ending at FAST_STEPS; every call on the caller's thread (the CPU's stages run
//! on rayon's); and the maps bit-equal to a run without a progress callback.

use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{Frame, MapShape};
use envlight_gpu::convolve::{convolve as gpu, FAST_GPU_END, FAST_PLAN_END, FAST_STEPS};
use envlight_gpu::GpuConvolveOptions;
use std::cell::RefCell;
use std::path::Path;
use std::sync::atomic::AtomicBool;
mod common;

#[test]
fn gpu_fast_progress_moves_during_the_cpu_stages() {
    let Some(ctx) = common::context() else { return };
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/hdri/esplanade.exr");
    let map = read_map(&p, &ReadOptions::default())
        .expect("fixture")
        .map
        .resample(MapShape::equirect(32), None, Frame::Z_UP, Frame::Z_UP);
    // 1: a tree lobe (the GPU); 10, 60: harmonics (forced); 300: f64 on the CPU (> 100).
    let mut opts = envlight_convolve::ConvolveOptions::new(
        MapShape::angular(24),
        vec![1.0, 10.0, 60.0, 300.0],
    );
    opts.method = envlight_convolve::Method::Fast;
    opts.tolerance = 1e-3;
    opts.prefer_harmonics = true;
    opts.quadrature_probes = 0;
    let g = GpuConvolveOptions::default();
    let no = AtomicBool::new(false);
    let here = std::thread::current().id();
    // A RefCell: the callback need not be Sync.
    let seen = RefCell::new(Vec::new());
    let (a, _) = gpu(
        ctx,
        &map,
        &opts,
        &g,
        &|d, t| seen.borrow_mut().push((d, t, std::thread::current().id())),
        &no,
    )
    .expect("gpu fast");
    let (b, _) = gpu(ctx, &map, &opts, &g, &|_, _| {}, &no).expect("gpu fast, no progress");
    let seen = seen.into_inner();
    let values: Vec<usize> = seen.iter().map(|s| s.0).collect();
    eprintln!("progress: {values:?}");
    assert!(seen.iter().all(|s| s.1 == FAST_STEPS), "{seen:?}");
    assert!(
        seen.iter().all(|s| s.2 == here),
        "a call from another thread"
    );
    assert!(values.windows(2).all(|w| w[0] < w[1]), "{values:?}");
    assert_eq!(values.last(), Some(&FAST_STEPS));
    let first_gpu = values
        .iter()
        .position(|&v| v > FAST_PLAN_END)
        .expect("a GPU pass");
    assert!(values[first_gpu] <= FAST_GPU_END, "{values:?}");
    assert!(
        values[..first_gpu]
            .iter()
            .any(|&v| v > 0 && v < FAST_PLAN_END),
        "no progress during the CPU stages: {values:?}"
    );
    assert_eq!(a.maps.irradiance.data(), b.maps.irradiance.data());
    assert_eq!(a.maps.specular.len(), b.maps.specular.len());
    for (x, y) in a.maps.specular.iter().zip(&b.maps.specular) {
        assert_eq!(x.map.data(), y.map.data());
    }
}
