//! Diagnostic (issue 15): where the irradiance max error of a simulated scan comes from.
//! `cargo run --release -p envlight-capture --example irr_diag -- MAP.exr [--plain-ae]`
//! Eval settings: 256×192 frames, 2.5 fps, 128² map, true response.
use envlight_capture::eval::{irradiance_errors, map_errors};
use envlight_capture::pipeline::{capture, CaptureOptions};
use envlight_capture::simulate::{simulate, SimConfig};
use envlight_core::envmap::luminance;
use envlight_core::{Frame, MapShape};

#[allow(clippy::needless_range_loop)]
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = std::path::Path::new(&args[1]);
    let plain = args.iter().any(|a| a == "--plain-ae");
    let gt = envlight_core::io::read_map(path, &Default::default())
        .unwrap()
        .map;
    let mut cfg = SimConfig {
        width: 256,
        height: 192,
        fps: 2.5,
        ..SimConfig::default()
    };
    if let Some(i) = args.iter().position(|a| a == "--fps") {
        cfg.fps = args[i + 1].parse().unwrap();
    }
    if plain {
        cfg.sweep_ev.clear();
    }
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let size = 128;
    let shape = MapShape::angular(size);
    let gt_out = gt.resample(shape, None, Frame::Z_UP, Frame::Z_UP);
    let resp = scan.truth.response.inverse();
    let e = &scan.truth.exposures;
    let (emin, emax) = e
        .iter()
        .fold((f64::MAX, 0.0f64), |a, &x| (a.0.min(x), a.1.max(x)));
    println!("frames {} exposures {emin:.3e}…{emax:.3e}", e.len());
    let mut o = CaptureOptions::new(shape);
    o.drift = true;
    o.fill_holes = true;
    let selfcal = args.iter().any(|a| a == "--selfcal");
    if selfcal {
        o.self_calibrate = Some(Default::default());
    }
    let given = if selfcal {
        envlight_capture::Response::srgb()
    } else {
        resp.clone()
    };
    let out = capture(
        &scan.manifest,
        &given,
        &|i| Ok(scan.frames[i].clone()),
        &o,
        &|| false,
        &|_, _, _| {},
    )
    .unwrap();
    println!("stats {:?}", out.stats);
    let mut hist = std::collections::BTreeMap::new();
    for &t in e {
        *hist.entry((t.log2().round()) as i32).or_insert(0) += 1;
    }
    println!("exposure log2 histogram {hist:?}");
    if let Some(sc) = &out.self_calibration {
        let r = &sc.calibration.response;
        println!(
            "selfcal report {:?}; vs true {:?}",
            sc.report,
            r.error_vs(&resp, 32, 224)
        );
        for w in sc.calibration.warnings() {
            println!("  warning: {w}");
        }
        for z in (8..=248).step_by(8) {
            let z = z as u8;
            let line: Vec<String> = (0..3)
                .map(|c| {
                    format!(
                        "{:+.3} n{} se{:.3}",
                        r.inv(c, z) / resp.inv(c, z) - 1.0,
                        r.samples.as_ref().unwrap()[c][z as usize],
                        r.std_error.as_ref().unwrap()[c][z as usize].unwrap_or(-1.0) / r.inv(c, z)
                    )
                })
                .collect();
            println!("  z {z:3}: {}", line.join(" | "));
        }
    }
    // Map error by ground-truth luminance decile.
    {
        let mut v: Vec<(f64, f64)> = (0..shape.pixel_count())
            .filter(|&k| out.coverage.data()[k][1] > 0.0 && out.coverage.data()[k][2] == 0.0)
            .map(|k| {
                let (a, b) = (
                    luminance(out.map.data()[k]) as f64,
                    luminance(gt_out.data()[k]) as f64,
                );
                (b, (a - b) / b.max(1e-9))
            })
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        for d in 0..10 {
            let mut part: Vec<f64> = v[d * v.len() / 10..(d + 1) * v.len() / 10]
                .iter()
                .map(|t| t.1)
                .collect();
            let y = v[d * v.len() / 10].0;
            part.sort_by(|a, b| a.total_cmp(b));
            let mut ab: Vec<f64> = part.iter().map(|x| x.abs()).collect();
            ab.sort_by(|a, b| a.total_cmp(b));
            println!(
                "  decile {d} from Y {y:.3e}: signed median {:+.4}, |median| {:.4}",
                part[part.len() / 2],
                ab[ab.len() / 2]
            );
        }
    }
    let me = map_errors(&out.map, &gt_out, &out.coverage, false);
    println!("map median {:.4} p90 {:.4}", me.median_rel, me.p90_rel);
    let (im, ix) = irradiance_errors(&out.map, &gt_out, 32, 1.0);
    println!("irr median {im:.4} max {ix:.4}");
    // Energy budget: Σ Y·Ω of gt vs rec on sat-only, holes, normal pixels.
    let om = shape.solid_angles();
    let (mut gsat, mut rsat, mut ghole, mut rhole, mut gok, mut rok, mut gall) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut nsat = 0;
    for k in 0..shape.pixel_count() {
        let (i, j) = (k % size, k / size);
        if !shape.is_valid(i, j) {
            continue;
        }
        let g = luminance(gt_out.data()[k]) as f64 * om[k];
        let r = luminance(out.map.data()[k]) as f64 * om[k];
        gall += g;
        let c = out.coverage.data()[k];
        if c[1] == 0.0 {
            ghole += g;
            rhole += r;
        } else if c[2] > 0.0 {
            gsat += g;
            rsat += r;
            nsat += 1;
        } else {
            gok += g;
            rok += r;
        }
    }
    println!("energy: total gt {gall:.4e}; ok gt {gok:.4e} rec {rok:.4e}; sat-only({nsat}) gt {gsat:.4e} rec {rsat:.4e}; holes gt {ghole:.4e} rec {rhole:.4e}");
    // Worst irradiance normals.
    use envlight_convolve::{convolve, ConvolveOptions};
    let opts = ConvolveOptions {
        quadrature_probes: 0,
        ..ConvolveOptions::new(MapShape::angular(32), vec![])
    };
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let run = |m: &envlight_core::EnvMap| {
        convolve(m, &opts, &|_, _| {}, &cancel)
            .unwrap()
            .maps
            .irradiance
    };
    let (a, b) = (run(&out.map), run(&gt_out));
    let s = a.shape();
    let mut v = Vec::new();
    let mut ymax = 0.0f64;
    for j in 0..s.height {
        for i in 0..s.width {
            if !s.is_valid(i, j) {
                continue;
            }
            let k = j * s.width + i;
            let (x, y) = (luminance(a.data()[k]) as f64, luminance(b.data()[k]) as f64);
            ymax = ymax.max(y);
            v.push(((x - y).abs() / y.max(1e-12), s.pixel_dir(i, j), x, y));
        }
    }
    v.sort_by(|p, q| q.0.total_cmp(&p.0));
    let mean_y: f64 = v.iter().map(|t| t.3).sum::<f64>() / v.len() as f64;
    println!("irradiance: gt max {ymax:.4e}, mean {mean_y:.4e}");
    for t in v.iter().take(6) {
        println!(
            "  rel {:.3} n=({:.2},{:.2},{:.2}) rec {:.4e} gt {:.4e} (gt/max {:.2e}) err/max {:.4}",
            t.0,
            t.1.x,
            t.1.y,
            t.1.z,
            t.2,
            t.3,
            t.3 / ymax,
            (t.2 - t.3).abs() / ymax
        );
    }
    let mut nm: Vec<f64> = v.iter().map(|t| (t.2 - t.3).abs() / ymax).collect();
    nm.sort_by(|a, b| b.total_cmp(a));
    println!("error / max irradiance: max {:.4}", nm[0]);
    // Largest energy errors.
    let mut de: Vec<(f64, usize)> = (0..shape.pixel_count())
        .filter(|&k| shape.is_valid(k % size, k / size))
        .map(|k| {
            (
                (luminance(out.map.data()[k]) as f64 - luminance(gt_out.data()[k]) as f64) * om[k],
                k,
            )
        })
        .collect();
    de.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
    for &(d, k) in de.iter().take(8) {
        let dir = shape.pixel_dir(k % size, k / size);
        println!(
            "  energy err {d:+.3e} at ({:.2},{:.2},{:.2}) gt {:.3e} rec {:.3e} cov {:?}",
            dir.x,
            dir.y,
            dir.z,
            luminance(gt_out.data()[k]),
            luminance(out.map.data()[k]),
            out.coverage.data()[k]
        );
    }
    // Brightest gt pixels: coverage status.
    let mut px: Vec<(f32, usize)> = (0..shape.pixel_count())
        .filter(|&k| shape.is_valid(k % size, k / size))
        .map(|k| (luminance(gt_out.data()[k]), k))
        .collect();
    px.sort_by(|a, b| b.0.total_cmp(&a.0));
    for &(y, k) in px.iter().take(8) {
        let d = shape.pixel_dir(k % size, k / size);
        println!(
            "  gt bright {y:.3e} at ({:.2},{:.2},{:.2}) rec {:.3e} cov {:?}",
            d.x,
            d.y,
            d.z,
            luminance(out.map.data()[k]),
            out.coverage.data()[k]
        );
    }
}
