//! Quick experiment: simulate a scan of a fixture and report reconstruction errors.
use envlight_capture::eval::*;
use envlight_capture::pipeline::{capture, CaptureOptions};
use envlight_capture::simulate::{simulate, SimConfig};
use envlight_core::io::{read_map, ReadOptions};
use envlight_core::{Frame, MapShape};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).cloned().unwrap_or("fixtures/hdri/sky.exr".into());
    let size: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(256);
    let gt = read_map(std::path::Path::new(&path), &ReadOptions::default()).unwrap().map;
    let mut cfg = SimConfig::default();
    if let Some(w) = args.get(3).and_then(|s| s.parse::<u32>().ok()) {
        cfg.width = w;
        cfg.height = w * 3 / 4;
    }
    let t = std::time::Instant::now();
    let scan = simulate(&gt, &cfg, &|_, _| {});
    eprintln!("simulated {} frames in {:.1}s", scan.frames.len(), t.elapsed().as_secs_f64());
    {
        let e = &scan.truth.exposures;
        let mut s = e.clone(); s.sort_by(|a,b| a.partial_cmp(b).unwrap());
        let med = s[s.len()/2];
        println!("exposures: min {:.2e} median {:.2e} max {:.2e}, short (<1/8 med) {}", s[0], med, s[s.len()-1], e.iter().filter(|&&x| x < med/8.0).count());
        // constant-scene sanity check
        let flat = envlight_core::EnvMap::from_fn(MapShape::equirect(64), |d| if d.x > 0.9 { [100.0; 3] } else if d.y > 0.5 { [10.0; 3] } else { [0.3; 3] });
        let sc = simulate(&flat, &SimConfig { duration_s: 8.0, ..cfg.clone() }, &|_, _| {});
        let mut o = CaptureOptions::new(MapShape::angular(64)); o.drift = false;
        let out = capture(&sc.manifest, &sc.truth.response.inverse(), &|i| Ok(sc.frames[i].clone()), &o, &|| false, &|_, _, _| {}).unwrap();
        let v: Vec<f32> = out.map.data().iter().zip(out.coverage.data()).filter(|(_, c)| c[1] > 0.0).map(|(p, _)| p[1]).collect();
        dbg_maps(&out.map, &flat.resample(MapShape::angular(64), None, envlight_core::Frame::default(), envlight_core::Frame::default()));
        let v: Vec<f32> = out.map.data().iter().zip(out.coverage.data()).zip(MapShape::angular(64).solid_angles()).filter(|((_, c), _)| c[1] > 0.0).map(|((p, _), _)| p[1]).filter(|&x| x > 50.0).collect();
        println!("bright px {}: mean {}", v.len(), v.iter().sum::<f32>() / v.len() as f32);
        println!("flat: mean {} min {} max {}", v.iter().sum::<f32>() / v.len() as f32, v.iter().cloned().fold(9.0, f32::min), v.iter().cloned().fold(0.0, f32::max));
    }
    if std::env::var_os("SUNTEST").is_some() {
        let sun = glam::DVec3::new(0.3, 0.5, 0.6).normalize();
        let src = envlight_core::EnvMap::from_fn(MapShape::equirect(512), |d| if d.dot(sun) > (1.0f64).to_radians().cos() { [3e4; 3] } else { [0.5 + 0.3 * d.z as f32; 3] });
        let sc = simulate(&src, &SimConfig { drift_deg: 0.0, calibration_error_deg: 0.0, imu_noise_deg: 0.0, ..cfg.clone() }, &|_, _| {});
        let shape = MapShape::angular(size);
        let g = src.resample(shape, None, Frame::default(), Frame::default());
        {
            let cam = sc.camera();
            for (f, rgb) in sc.frames.iter().enumerate() {
                let q = sc.truth.orientations[f].to_dquat();
                if let Some((u, v)) = cam.project(q.inverse() * sun) {
                    let p = (v as usize * cam.width as usize + u as usize) * 3;
                    println!("     frame {f} t {:.3e} z {:?} at {u:.0},{v:.0}", sc.truth.exposures[f], &rgb[p..p + 3]);
                }
            }
        }
        for drift in [false, true] {
            let mut o = CaptureOptions::new(shape); o.drift = drift;
            let out = capture(&sc.manifest, &sc.truth.response.inverse(), &|i| Ok(sc.frames[i].clone()), &o, &|| false, &|_, _, _| {}).unwrap();
            let (l1, e1) = brightest_light(&out.map, 5.0); let (l2, e2) = brightest_light(&g, 5.0);
            {
                let (ci, cj) = shape.nearest_pixel(sun);
                for j in cj - 2..=cj + 2 {
                    let mut line = String::new();
                    for i in ci - 2..=ci + 2 {
                        let k = j * shape.width + i;
                        line += &format!(" {:8.1}/{:8.1} ({:5.0},{:3.0})", out.map.data()[k][1], g.data()[k][1], out.coverage.data()[k][0], out.coverage.data()[k][1]);
                    }
                    println!("{line}");
                }
            }
            let (_, e3) = brightest_light(&src, 5.0);
            let g8 = src.resample(shape, Some(8), Frame::default(), Frame::default());
            let (_, e4) = brightest_light(&g8, 5.0);
            println!("src cone energy {e3:.4} gt(None) {e2:.4} gt(k=8) {e4:.4} rec {e1:.4}");
            println!("sun test drift={drift}: energy ratio {:.4}, angle {:.3}°, sat_only {}", e1 / e2, l1.angle_between(l2).to_degrees(), out.stats.saturated_only);
            let me = map_errors(&out.map, &g, &out.coverage, false);
            println!("   median {:.4}", me.median_rel);
        }
        return;
    }
    if std::env::var_os("PEEK").is_some() {
        for f in 200..230 {
            let rgb = &scan.frames[f];
            let sat = rgb.iter().filter(|&&z| z >= 253).count() as f64 / rgb.len() as f64;
            let dark = rgb.iter().filter(|&&z| z <= 12).count() as f64 / rgb.len() as f64;
            println!("frame {f}: t {:.3e} sat {sat:.3} dark {dark:.3} we {:.3}", scan.truth.exposures[f], envlight_capture::drift::well_exposed_fraction(rgb));
            if f == 211 || f == 214 {
                let img = image::RgbImage::from_raw(cfg.width, cfg.height, rgb.clone()).unwrap();
                img.save(format!("/tmp/frame{f}.png")).unwrap();
            }
        }
        return;
    }
    let shape = MapShape::angular(size);
    let gt_out = gt.resample(shape, None, Frame::default(), Frame::default());
    let truth: Vec<glam::DQuat> = scan.truth.orientations.iter().map(|q| q.to_dquat()).collect();
    let resp = scan.truth.response.inverse();
    for (drift, ignore) in [(false, false), (true, false), (true, true)] {
        let mut o = CaptureOptions::new(shape);
        o.drift = drift;
        o.ignore_exposures = ignore;
        o.fill_holes = true;
        let t = std::time::Instant::now();
        let out = capture(&scan.manifest, &resp, &|i| Ok(scan.frames[i].clone()), &o, &|| false, &|_, _, _| {}).unwrap();
        let el = t.elapsed().as_secs_f64();
        let me = map_errors(&out.map, &gt_out, &out.coverage, ignore);
        let (im, ix) = irradiance_errors(&out.map, &gt_out, 32, me.scale);
        let (l2, e2) = brightest_light(&gt_out, 5.0); let (l1, e1) = light_near(&out.map, l2, 5.0); let b = l1.angle_between(l2).to_degrees(); println!("   light energy ratio {:.4}", e1 * me.scale / e2);
        let oe = orientation_errors(&out.rotations, &truth);
        println!("drift={drift} unknown_t={ignore}: {el:.1}s cov {:.4} sat_only {} | median rel {:.4} p90 {:.4} scale {:.4} | irr med {:.4} max {:.4} | bright {:.3}° | orient med {:.3}° gf {:.3}° max {:.3}°",
            out.stats.coverage, out.stats.saturated_only, me.median_rel, me.p90_rel, me.scale, im, ix, b, oe.median_deg, oe.median_gauge_free_deg, oe.max_deg);
        dbg_maps(&out.map, &gt_out);
        {
            let l = |p: &[f32; 3]| envlight_core::envmap::luminance(*p);
            let mut idx: Vec<usize> = (0..gt_out.data().len()).filter(|&k| out.coverage.data()[k][1] > 0.0).collect();
            idx.sort_by(|&a, &b| l(&gt_out.data()[b]).partial_cmp(&l(&gt_out.data()[a])).unwrap());
            {
                let k = idx[0];
                let sh = gt_out.shape();
                let d = sh.pixel_dir(k % sh.width, k / sh.width);
                println!("   dir {d:?} gt.sample {:?}", gt.sample(d));
                let cam = scan.camera();
                let mut shown = 0;
                for (f, rgb) in scan.frames.iter().enumerate() {
                    let q = out.rotations[f];
                    if let Some((u, v)) = cam.project(q.inverse() * d) {
                        let p = (v as usize * cam.width as usize + u as usize) * 3;
                        if shown < 40 { println!("     frame {f} t {:.3e} z {:?}", scan.truth.exposures[f], &rgb[p..p + 3]); }
                        shown += 1;
                    }
                }
            }
            for band in [0usize, 100, 300, 1000, 3000, 10000, 30000] {
                let k = idx[band];
                println!("   rank {band}: gt {:.3} rec {:.3} cov {:?}", l(&gt_out.data()[k]), l(&out.map.data()[k]), out.coverage.data()[k]);
            }
        }
        if let Some(d) = &out.drift { println!("   {:?}", d); }
        {
            use envlight_convolve::{convolve, ConvolveOptions};
            let opts = ConvolveOptions { quadrature_probes: 0, ..ConvolveOptions::new(MapShape::angular(32), vec![]) };
            let c = std::sync::atomic::AtomicBool::new(false);
            let a = convolve(&out.map, &opts, &|_, _| {}, &c).unwrap().maps.irradiance;
            let b = convolve(&gt_out, &opts, &|_, _| {}, &c).unwrap().maps.irradiance;
            let sh = a.shape();
            let mut worst = (0.0, 0usize);
            for k in 0..a.data().len() { if !sh.is_valid(k % 32, k / 32) { continue; } let (x, y) = (envlight_core::envmap::luminance(a.data()[k]) as f64 * me.scale, envlight_core::envmap::luminance(b.data()[k]) as f64); let e = (x - y).abs() / y; if e > worst.0 { worst = (e, k); } }
            println!("   worst irr {:.3} at n = {:?}", worst.0, sh.pixel_dir(worst.1 % 32, worst.1 / 32));
        }
        {
            let n = truth.len();
            let mut line = String::new();
            for r in 0..12 {
                let e: Vec<f64> = (r * n / 12..(r + 1) * n / 12).map(|i| out.rotations[i].angle_between(truth[i]).to_degrees()).collect();
                let imu: Vec<f64> = (r * n / 12..(r + 1) * n / 12).map(|i| scan.manifest.rotation(i).angle_between(truth[i]).to_degrees()).collect();
                line += &format!(" {:.2}/{:.1}", e.iter().sum::<f64>() / e.len() as f64, imu.iter().sum::<f64>() / imu.len() as f64);
            }
            println!("   per twelfth (est/imu): {line}");
        }
        if let Some(e) = &out.exposure { println!("   {:?}", e); }
    }
}
#[allow(dead_code)]
fn dbg_maps(rec: &envlight_core::EnvMap, gt: &envlight_core::EnvMap) {
    let e1 = rec.energy();
    let e2 = gt.energy();
    let m1 = rec.data().iter().map(|p| envlight_core::envmap::luminance(*p)).fold(0.0f32, f32::max);
    let m2 = gt.data().iter().map(|p| envlight_core::envmap::luminance(*p)).fold(0.0f32, f32::max);
    println!("   energy rec {:?} gt {:?} max {m1} {m2}", e1, e2);
}
