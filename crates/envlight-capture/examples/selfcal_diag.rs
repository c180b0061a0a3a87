//! Diagnostic (issue 15): where the self-calibrated response's bias on a map comes from.
//! `cargo run --release -p envlight-capture --example selfcal_diag -- MAP.exr [--window-mean]
//! [--noise-free] [--no-vignetting] [--plain-ae] [--requantize] [--spread LEVELS FRAC]` — eval
//! settings (256×192 frames, 2.5 fps), true orientations, the sampling of `selfcal` re-done here
//! with each observation's noise-free exposure kept. Observed level: the centre pixel's (the old
//! sampling) or, with `--window-mean`, the flat window's mean (the library's now).
//! Prints per level (green): the curve against the true one, observations, the mean noise-free
//! exposure of the observations at that level; one Robertson step from the true curve (with the
//! group radiance in full, left-one-out, noise-free); the objective at the truth and at the
//! estimate; E[(h(z) − X)/X | X] per exposure class; and plain Robertson with other weights.
//! `--requantize` gives the same observations their noise-free levels (green only).
#![allow(clippy::needless_range_loop, clippy::type_complexity)]
use envlight_capture::response::{calibrate_observations, Observations, SATURATED};
use envlight_capture::selfcal::{fibonacci_dir, SelfCalOptions};
use envlight_capture::simulate::{simulate, SimConfig};
use glam::{DVec3, Vec3};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = std::path::Path::new(&args[1]);
    let has = |a: &str| args.iter().any(|x| x == a);
    let gt = envlight_core::io::read_map(path, &Default::default())
        .unwrap()
        .map;
    let mut cfg = SimConfig {
        width: 256,
        height: 192,
        fps: 2.5,
        ..SimConfig::default()
    };
    if has("--noise-free") {
        cfg.electrons_per_unit = 1e15;
        cfg.read_noise = 0.0;
    }
    if has("--no-vignetting") {
        cfg.vignetting = [0.0, 0.0];
    }
    if has("--plain-ae") {
        cfg.sweep_ev.clear();
    }
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let truth = scan.truth.response.inverse();
    let cam = scan.camera();
    let (rays, vig) = cam.ray_table();
    let rots: Vec<_> = scan
        .truth
        .orientations
        .iter()
        .map(|q| q.to_dquat())
        .collect();
    let mut hist = std::collections::BTreeMap::new();
    for &t in &scan.truth.exposures {
        *hist.entry((t.log2() * 2.0).round() as i32).or_insert(0) += 1;
    }
    println!("exposure (half-stop log2) histogram {hist:?}");
    let mut opts = SelfCalOptions::default();
    if let Some(i) = args.iter().position(|a| a == "--spread") {
        opts.spread_levels = args[i + 1].parse().unwrap();
        opts.spread_frac = args[i + 2].parse().unwrap();
    }
    let nd = opts.directions;
    let r = opts.radius;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let wmean = has("--window-mean");
    let cos_half = cam.half_angle().min(std::f64::consts::FRAC_PI_2).cos();
    // Per direction: (t·V, rgb, noise-free X per channel, frame).
    type Ob = (f64, [u8; 3], [f64; 3], usize);
    let mut per_dir: Vec<Vec<Ob>> = vec![Vec::new(); nd];
    for (i, rgb) in scan.frames.iter().enumerate() {
        let t = scan.manifest.frames[i].exposure().unwrap();
        let inv = rots[i].inverse();
        let axis = rots[i] * DVec3::Z;
        let rot = glam::Mat3::from_quat(rots[i].as_quat());
        for k in 0..nd {
            let d = fibonacci_dir(k, nd);
            if d.dot(axis) < cos_half {
                continue;
            }
            let Some((u, v)) = cam.project(inv * d) else {
                continue;
            };
            let (pi, pj) = (u as usize, v as usize);
            if pi < r || pj < r || pi + r >= w || pj + r >= h {
                continue;
            }
            let p = pj * w + pi;
            let z = [rgb[3 * p], rgb[3 * p + 1], rgb[3 * p + 2]];
            if z.iter().any(|&v| v >= SATURATED) {
                continue;
            }
            let (mut lo, mut hi) = (z, z);
            for jj in pj - r..=pj + r {
                for ii in pi - r..=pi + r {
                    let q = 3 * (jj * w + ii);
                    for c in 0..3 {
                        lo[c] = lo[c].min(rgb[q + c]);
                        hi[c] = hi[c].max(rgb[q + c]);
                    }
                }
            }
            if !(0..3).all(|c| {
                (hi[c] - lo[c]) as f64 <= opts.spread_levels + opts.spread_frac * z[c] as f64
            }) {
                continue;
            }
            let l = gt.sample({
                let x = rot * Vec3::from_array(rays[p]);
                DVec3::new(x.x as f64, x.y as f64, x.z as f64)
            });
            let tv = t * vig[p] as f64;
            let mut z = z;
            if wmean {
                let mut acc = [0u32; 3];
                for jj in pj - r..=pj + r {
                    for ii in pi - r..=pi + r {
                        let q = 3 * (jj * w + ii);
                        for c in 0..3 {
                            acc[c] += rgb[q + c] as u32;
                        }
                    }
                }
                let nw = ((2 * r + 1) * (2 * r + 1)) as f64;
                z = std::array::from_fn(|c| (acc[c] as f64 / nw).round() as u8);
            }
            per_dir[k].push((tv, z, std::array::from_fn(|c| l[c] as f64 * tv), i));
        }
    }
    // X is in sensor units; f⁻¹ is normalised to f⁻¹(128) = 1 with X_sat chosen so: same units.
    // The observations' noise: h_true(z) − X (noise-free), relative to X, by exposure class.
    {
        let mut by: std::collections::BTreeMap<i32, (f64, f64, usize)> = Default::default();
        for v in per_dir.iter().filter(|v| v.len() >= 2) {
            for o in v {
                let z = o.1[1];
                if !(40..=200).contains(&z) {
                    continue;
                }
                let d = truth.inv(1, z) as f64 - o.2[1];
                let e = by.entry((o.0.log2()).round() as i32).or_default();
                e.0 += d / o.2[1];
                e.1 += d;
                e.2 += 1;
            }
        }
        for (k, (r, d, n)) in by {
            println!("  log2 t·V ≈ {k}: {n} obs (G levels 40…200), mean (h(z) − X)/X {:+.4}, mean h(z) − X {:+.5}", r / n as f64, d / n as f64);
        }
    }
    // E[h(z) − X | X]: binned by the noise-free level of X (16 levels), per exposure class.
    {
        let tr = scan.truth.response;
        let mut tab: std::collections::BTreeMap<(i32, usize), (f64, usize)> = Default::default();
        for v in per_dir.iter().filter(|v| v.len() >= 2) {
            for o in v {
                let lx = tr.level(1, o.2[1]);
                let e = tab
                    .entry((o.0.log2().round() as i32, (lx / 16.0) as usize))
                    .or_default();
                e.0 += (truth.inv(1, o.1[1]) as f64 - o.2[1]) / o.2[1];
                e.1 += 1;
            }
        }
        let classes: std::collections::BTreeSet<i32> = tab.keys().map(|k| k.0).collect();
        for c in classes {
            let row: Vec<String> = (0..16)
                .map(|b| match tab.get(&(c, b)) {
                    Some(&(s, n)) if n >= 20 => format!("{:+5.1}", 100.0 * s / n as f64),
                    _ => "    .".into(),
                })
                .collect();
            println!("  E[(h(z)−X)/X | X] % class {c:+}: {}", row.join(" "));
        }
    }
    let mut obs = Observations::new();
    let mut groups_multi = 0usize;
    let mut xtrue: Vec<f64> = Vec::new();
    let mut gains: Vec<f64> = Vec::new();
    let mut cnt = vec![[0u64; 2]; 256];
    let mut xsum = vec![0.0f64; 256];
    for v in per_dir.iter().filter(|v| v.len() >= 2) {
        let m = v.len().min(opts.max_per_direction);
        let sel: Vec<&Ob> = (0..m).map(|q| &v[q * v.len() / m]).collect();
        let t0 = sel[0].0;
        let multi = sel.iter().any(|o| (o.0 / t0).log2().abs() > 0.5);
        groups_multi += multi as usize;
        obs.push_group(sel.iter().map(|o| (o.0, o.1)));
        xtrue.extend(sel.iter().map(|o| o.2[1]));
        gains.extend(
            sel.iter()
                .map(|o| scan.manifest.frames[o.3].gain.unwrap_or(1.0)),
        );
        for o in &sel {
            let z = o.1[1] as usize;
            cnt[z][multi as usize] += 1;
            xsum[z] += o.2[1];
        }
    }
    println!(
        "groups {} ({} see exposures > ½ stop apart), observations {}",
        obs.groups(),
        groups_multi,
        obs.len()
    );
    if has("--requantize") {
        // Same observations, levels from the noise-free exposure of each (G channel only
        // meaningful; R and B keep theirs).
        let tr = scan.truth.response;
        for (k, z) in obs.rgb.iter_mut().enumerate() {
            z[1] = tr.level(1, xtrue[k]).round().min(252.0) as u8;
        }
    }
    let cal = calibrate_observations(&obs, opts.tol, opts.max_iter, "diag").unwrap();
    let (med, max) = cal.response.error_vs(&truth, 32, 224);
    println!("self-calibrated (true orientations): median {med:.4} max {max:.4}");
    println!(
        "f⁻¹ at level 160, R G B: {:.3?} (true {:.3?})",
        (0..3).map(|c| cal.response.inv(c, 160)).collect::<Vec<_>>(),
        (0..3).map(|c| truth.inv(c, 160)).collect::<Vec<_>>()
    );
    println!("level | est f⁻¹ G | true | obs (single-exposure groups, multi) | mean noise-free X at level | SE");
    for z in (8..=248).step_by(8) {
        let zz = z as usize;
        println!(
            "{z:3} | {:.4} | {:.4} | {} {} | {:.4} | {:?}",
            cal.response.inv(1, z as u8),
            truth.inv(1, z as u8),
            cnt[zz][0],
            cnt[zz][1],
            if cnt[zz][0] + cnt[zz][1] > 0 {
                xsum[zz] / (cnt[zz][0] + cnt[zz][1]) as f64
            } else {
                f64::NAN
            },
            cal.coverage.rel_std_error[1][zz]
        );
    }
    println!(
        "iterations {} converged {}",
        cal.response.iterations, cal.response.converged
    );
    // One Robertson step from the true curve (green), and the objective there vs at the estimate.
    {
        let c = 1;
        let g = &obs.offsets;
        let tr: Vec<f64> = (0..=255u8).map(|z| truth.inv(c, z) as f64).collect();
        let est: Vec<f64> = (0..=255u8).map(|z| cal.response.inv(c, z) as f64).collect();
        let wz = |z: u8| envlight_capture::response::weight(z) as f64;
        let step = |f: &[f64]| -> (Vec<f64>, f64, Vec<f64>) {
            let (mut s, mut n) = (vec![0.0; 256], vec![0.0; 256]);
            let mut obj = 0.0;
            let mut es = Vec::new();
            for j in 0..obs.groups() {
                let (mut a, mut b) = (0.0, 0.0);
                for k in g[j]..g[j + 1] {
                    let z = obs.rgb[k][c];
                    a += wz(z) * obs.exposure[k] * f[z as usize];
                    b += wz(z) * obs.exposure[k] * obs.exposure[k];
                }
                let e = if b > 0.0 { a / b } else { 0.0 };
                es.push(e);
                for k in g[j]..g[j + 1] {
                    let z = obs.rgb[k][c] as usize;
                    s[z] += obs.exposure[k] * e;
                    n[z] += 1.0;
                    obj += wz(z as u8) * (f[z] - obs.exposure[k] * e).powi(2);
                }
            }
            (
                (0..256)
                    .map(|m| if n[m] > 0.0 { s[m] / n[m] } else { f64::NAN })
                    .collect(),
                obj,
                es,
            )
        };
        let (up, obj_t, _) = step(&tr);
        // Variants of the f-step's radiance: leave-one-out, noise-free group mean, own noise-free.
        let (mut sb, mut sc, mut sd, mut n) = (
            vec![0.0; 256],
            vec![0.0; 256],
            vec![0.0; 256],
            vec![0.0; 256],
        );
        for j in 0..obs.groups() {
            let (mut a, mut b, mut xm) = (0.0, 0.0, 0.0);
            for k in g[j]..g[j + 1] {
                let z = obs.rgb[k][c];
                a += wz(z) * obs.exposure[k] * tr[z as usize];
                b += wz(z) * obs.exposure[k] * obs.exposure[k];
                xm += xtrue[k] / obs.exposure[k];
            }
            xm /= (g[j + 1] - g[j]) as f64;
            for k in g[j]..g[j + 1] {
                let z = obs.rgb[k][c];
                let tk = obs.exposure[k];
                let bb = b - wz(z) * tk * tk;
                if bb <= 1e-9 * b {
                    continue;
                }
                let m = z as usize;
                sb[m] += tk * (a - wz(z) * tk * tr[m]) / bb;
                sc[m] += tk * xm;
                sd[m] += xtrue[k];
                n[m] += 1.0;
            }
        }
        for z in [48usize, 64, 80, 104, 128, 144, 160, 168] {
            println!("  level {z}: full Ê {:.4}, leave-one-out Ê {:.4}, noise-free group mean {:.4}, own noise-free X {:.4} (true {:.4})",
                up[z], sb[z] / n[z], sc[z] / n[z], sd[z] / n[z], tr[z]);
        }
        let (_, obj_e, _) = step(&est);
        println!("objective at the true curve {obj_t:.5e}, at the estimate {obj_e:.5e}");
        for z in [48usize, 64, 80, 104, 128, 144, 160, 168] {
            println!(
                "  one step from truth, level {z}: {:.4} (true {:.4}, est {:.4})",
                up[z] / up[128],
                tr[z],
                est[z]
            );
        }
    }
    let hat = |z: f64| {
        let x = (z - 127.5) / 127.5;
        (-4.0 * x * x).exp().max(1e-4)
    };
    let variants: Vec<(&str, Box<dyn Fn(u8, f64, f64) -> f64>)> = vec![
        (
            "hat(observed z)",
            Box::new(move |z: u8, _p: f64, _g| if z >= SATURATED { 0.0 } else { hat(z as f64) }),
        ),
        (
            "hat/gain",
            Box::new(move |z: u8, _p: f64, g: f64| {
                if z >= SATURATED {
                    0.0
                } else {
                    hat(z as f64) / g
                }
            }),
        ),
        (
            "hat/gain²",
            Box::new(move |z: u8, _p: f64, g: f64| {
                if z >= SATURATED {
                    0.0
                } else {
                    hat(z as f64) / (g * g)
                }
            }),
        ),
        (
            "hat, gain ≤ 2 only",
            Box::new(move |z: u8, _p: f64, g: f64| {
                if z >= SATURATED || g > 2.5 {
                    0.0
                } else {
                    hat(z as f64)
                }
            }),
        ),
    ];
    for (name, wf) in &variants {
        for loo in [false] {
            let curves: Vec<Vec<f64>> = (0..3)
                .map(|c| robertson(&obs, c, wf.as_ref(), &gains, 400, loo))
                .collect();
            let mut errs = Vec::new();
            for c in 0..3 {
                for z in 32..=224u8 {
                    errs.push((curves[c][z as usize] / truth.inv(c, z) as f64 - 1.0).abs());
                }
            }
            errs.sort_by(|a, b| a.total_cmp(b));
            let mut obs_errs = Vec::new();
            for c in 0..3 {
                for z in 32..=176u8 {
                    obs_errs.push((curves[c][z as usize] / truth.inv(c, z) as f64 - 1.0).abs());
                }
            }
            obs_errs.sort_by(|a, b| a.total_cmp(b));
            println!(
            "{name}{}: median {:.4} (levels 32…176: {:.4}); G at 64 {:.4} 104 {:.4} 144 {:.4} 160 {:.4} (true {:.4} {:.4} {:.4} {:.4})",
            if loo { " leave-one-out" } else { "" },
            errs[errs.len() / 2],
            obs_errs[obs_errs.len() / 2],
            curves[1][64], curves[1][104], curves[1][144], curves[1][160],
            truth.inv(1, 64), truth.inv(1, 104), truth.inv(1, 144), truth.inv(1, 160)
        );
        }
    }
}

/// Plain Robertson on one channel (no over-relaxation, isotonic by running max only at the end),
/// with the weight of observation k given by `wf(z_k, predicted level)`; `pred` is the level the
/// current fit predicts for it (f(t·E)), so weights can be taken from the model instead of the
/// noisy observation.
pub fn robertson(
    obs: &Observations,
    c: usize,
    wf: &dyn Fn(u8, f64, f64) -> f64,
    gains: &[f64],
    iters: usize,
    loo: bool,
) -> Vec<f64> {
    let g = &obs.offsets;
    let z: Vec<usize> = obs.rgb.iter().map(|v| v[c] as usize).collect();
    let t = &obs.exposure;
    let mut f: Vec<f64> = (0..256).map(|m| (m as f64 / 128.0).powf(2.2)).collect();
    let mut cnt = [0usize; 256];
    z.iter().for_each(|&m| cnt[m] += 1);
    let mut e = vec![0.0; obs.groups()];
    let mut wk: Vec<f64> = (0..z.len())
        .map(|k| wf(z[k] as u8, z[k] as f64, gains[k]))
        .collect();
    for it in 0..iters {
        for j in 0..obs.groups() {
            let (mut a, mut b) = (0.0, 0.0);
            for k in g[j]..g[j + 1] {
                a += wk[k] * t[k] * f[z[k]];
                b += wk[k] * t[k] * t[k];
            }
            e[j] = if b > 0.0 { a / b } else { 0.0 };
        }
        let (mut s, mut n) = ([0.0f64; 256], [0.0f64; 256]);
        for j in 0..obs.groups() {
            let (mut a, mut b) = (0.0, 0.0);
            for k in g[j]..g[j + 1] {
                a += wk[k] * t[k] * f[z[k]];
                b += wk[k] * t[k] * t[k];
            }
            for k in g[j]..g[j + 1] {
                let ej = if loo {
                    let bb = b - wk[k] * t[k] * t[k];
                    if bb <= 1e-12 * b {
                        continue;
                    }
                    (a - wk[k] * t[k] * f[z[k]]) / bb
                } else {
                    e[j]
                };
                s[z[k]] += wk[k] * t[k] * ej;
                n[z[k]] += wk[k];
            }
        }
        for m in 0..256 {
            if n[m] > 0.0 {
                f[m] = s[m] / n[m];
            }
        }
        // Fill unseen levels linearly, keep monotone.
        let seen: Vec<usize> = (0..256).filter(|&m| cnt[m] > 0).collect();
        for m in 0..256 {
            if cnt[m] > 0 {
                continue;
            }
            let lo = seen.iter().rev().find(|&&s| s < m).copied();
            let hi = seen.iter().find(|&&s| s > m).copied();
            f[m] = match (lo, hi) {
                (Some(a), Some(b)) => f[a] + (f[b] - f[a]) * (m - a) as f64 / (b - a) as f64,
                (Some(a), None) => f[a] * (m as f64 + 0.5) / (a as f64 + 0.5),
                (None, Some(b)) => f[b] * m as f64 / b as f64,
                _ => f[m],
            };
        }
        for m in 1..256 {
            f[m] = f[m].max(f[m - 1]);
        }
        let s128 = f[128];
        f.iter_mut().for_each(|v| *v /= s128);
        e.iter_mut().for_each(|v| *v /= s128);
        if it + 1 < iters {
            // Weights for the next pass: from the observation and the predicted level.
            for j in 0..obs.groups() {
                for k in g[j]..g[j + 1] {
                    let x = t[k] * e[j];
                    let pred = match f.iter().position(|&v| v >= x) {
                        Some(0) => 0.0,
                        Some(p) => (p - 1) as f64 + (x - f[p - 1]) / (f[p] - f[p - 1]).max(1e-300),
                        None => 255.0,
                    };
                    wk[k] = wf(z[k] as u8, pred, gains[k]);
                }
            }
        }
    }
    f
}
