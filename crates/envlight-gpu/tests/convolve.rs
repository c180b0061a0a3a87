use envlight_convolve::{convolve as cpu, ConvolveOptions};
use envlight_core::{EnvMap, MapShape};
use envlight_gpu::convolve::convolve as gpu;
use envlight_gpu::{GpuContext, GpuConvolveOptions, GpuOptions, Variant};
use std::sync::atomic::AtomicBool;

#[test]
fn smoke() {
    let ctx = GpuContext::new(&GpuOptions::default()).expect("adapter");
    eprintln!("{:#?}", ctx.report);
    let mut map = EnvMap::constant(MapShape::angular(64), [0.5; 3]);
    //map.data_mut()[64 * 20 + 30] = [100.0, 50.0, 10.0];
    let opts = ConvolveOptions::new(MapShape::angular(32), vec![]);
    let c = cpu(&map, &opts, &|_, _| {}, &AtomicBool::new(false)).unwrap();
    let rf = envlight_convolve::reference(&map, opts.output, &opts.shininess, 1);

    for v in [Variant::Render, Variant::Compute, Variant::Auto] {
        let g = GpuConvolveOptions { variant: v, tile: 16, ..Default::default() };
        let (m, r) = gpu(&ctx, &map, &opts, &g, &|_, _| {}, &AtomicBool::new(false)).unwrap();
        eprintln!("{r:?}");
        let mut worst = (0.0f64, 0, 0, 0.0, 0.0);
        let all = |r: &envlight_core::ReflectionMaps| -> Vec<EnvMap> { std::iter::once(r.irradiance.clone()).chain(r.specular.iter().map(|l| l.map.clone())).collect() };
        for (k, (ma, mb)) in all(&m.maps).iter().zip(all(&c.maps).iter()).enumerate() {
            let peak = mb.data().iter().flat_map(|v| v.iter()).fold(0.0f32, |a, &b| a.max(b.abs()));
            for (p, (a, b)) in ma.data().iter().zip(mb.data()).enumerate() {
                if p / 32 == 12 { eprint!("{:.2} ", a[0] / b[0]); }
                for ch in 0..3 { let e = ((a[ch] - b[ch]) / b[ch].abs().max(1e-6 * peak)).abs() as f64; if e > worst.0 { worst = (e, k, p, a[ch], b[ch]); } }
            }
        }
        eprintln!("{v:?} worst {worst:?}");
    }
}
