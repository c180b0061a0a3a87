//! Development probe: fast vs reference on one map, printing the plan and errors.
use envlight_convolve::{convolve, reference, ConvolveOptions, Method};
use envlight_core::{EnvMap, MapShape};
use std::sync::atomic::AtomicBool;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n_in: usize = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(64);
    let n_out: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(32);
    let tol: f64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(1e-4);
    let ishape = MapShape::angular(n_in);
    let mut map = EnvMap::constant(ishape, [0.1, 0.2, 0.3]);
    for j in 0..ishape.height {
        for i in 0..ishape.width {
            let d = ishape.pixel_dir(i, j);
            let v = (0.5 + 0.5 * d.z).powi(2) as f32;
            map.data_mut()[j * ishape.width + i] = [v, 0.5 * v + 0.1, 0.2];
            if d.dot(glam::DVec3::new(0.3, 0.4, 0.8).normalize()) > 0.999 {
                map.data_mut()[j * ishape.width + i] = [3e4, 2e4, 1e4];
            }
        }
    }
    let out = MapShape::angular(n_out);
    let shin: Vec<f64> = std::env::var("SHIN")
        .unwrap_or("0,0.5,1,2,5,20,60,160".into())
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    let mut opts = ConvolveOptions::new(out, shin.clone());
    opts.method = Method::Fast;
    opts.tolerance = tol;
    opts.prefer_harmonics = args.get(5).map(|s| s == "harm").unwrap_or(false);
    let t = std::time::Instant::now();
    let f = convolve(&map, &opts, &|_, _| {}, &AtomicBool::new(false));
    println!("fast: {:.3} s", t.elapsed().as_secs_f64());
    let f = match f {
        Ok(f) => f,
        Err(e) => {
            println!("error: {e}");
            return;
        }
    };
    println!("{}", serde_json::to_string_pretty(&f.report.fast).unwrap());
    if args.get(4).map(|s| s == "noref").unwrap_or(false) {
        return;
    }
    let t = std::time::Instant::now();
    let r = reference(&map, out, &shin, 1);
    println!("reference: {:.3} s", t.elapsed().as_secs_f64());
    let maps_f = std::iter::once(&f.maps.irradiance).chain(f.maps.specular.iter().map(|m| &m.map));
    let maps_r = std::iter::once(&r.irradiance).chain(r.specular.iter().map(|m| &m.map));
    for (k, (a, b)) in maps_f.zip(maps_r).enumerate() {
        let mut mean = 0.0;
        let mut n = 0.0;
        for j in 0..out.height {
            for i in 0..out.width {
                if out.is_valid(i, j) {
                    let v = b.data()[j * out.width + i];
                    mean += (v[0].abs() + v[1].abs() + v[2].abs()) as f64;
                    n += 3.0;
                }
            }
        }
        mean /= n;
        let mut err = 0.0f64;
        for j in 0..out.height {
            for i in 0..out.width {
                if out.is_valid(i, j) {
                    let x = a.data()[j * out.width + i];
                    let y = b.data()[j * out.width + i];
                    for c in 0..3 {
                        err = err.max(
                            ((x[c] - y[c]) as f64).abs() / ((y[c] as f64).abs() + 0.01 * mean),
                        );
                    }
                }
            }
        }
        println!("lobe {k}: max err {err:.3e} (mean {mean:.4e})");
    }
}
