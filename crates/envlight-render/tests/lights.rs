//! Extracted lights in the renderer (issue 18): the sample sets carry the lights' power exactly, and
//! a box's shadow on a real floor under a sun matches the path tracer within its noise (the
//! environment is a constant sky + a sun disc, so the remainder is constant, AO·Ed is exact and
//! the only differences left are the two estimators' noise).

use envlight_convolve::{convolve, ConvolveOptions};
use envlight_core::lights::{extract, LightOptions};
use envlight_core::{EnvMap, MapShape, ReflectionMaps};
use envlight_render::ao::{bake, AoSettings};
use envlight_render::lights::DirectLights;
use envlight_render::pathtrace::{path_trace, PtSettings};
use envlight_render::render::{render_lit, Background, RenderSettings};
use envlight_render::{Camera, Instance, Material, Mesh, World};
use glam::{DVec3, Vec3};
use std::sync::atomic::AtomicBool;

fn maps_for(env: &EnvMap, shininess: &[f64], size: usize) -> ReflectionMaps {
    let opts = ConvolveOptions::new(MapShape::cube(size), shininess.to_vec());
    convolve(env, &opts, &|_, _| {}, &AtomicBool::new(false))
        .unwrap()
        .maps
}

/// Constant `sky` plus a uniform disc (centre, angular radius, radiance), 16×16 points per pixel
/// near the disc.
fn sun_map(s: MapShape, sky: f32, c: DVec3, r: f64, l: f32) -> EnvMap {
    let near = r + 3.0 * (4.0 * std::f64::consts::PI / s.pixel_count() as f64).sqrt();
    let mut data = Vec::with_capacity(s.pixel_count());
    for j in 0..s.height {
        for i in 0..s.width {
            if s.pixel_dir(i, j).dot(c).clamp(-1.0, 1.0).acos() > near {
                data.push([sky; 3]);
                continue;
            }
            let (mut a, mut w) = (0.0f64, 0.0f64);
            s.footprint_samples(i, j, 16, |d, wt| {
                a += wt * if d.dot(c) >= r.cos() { l as f64 } else { 0.0 };
                w += wt;
            });
            data.push([sky + (a / w.max(1e-300)) as f32; 3]);
        }
    }
    EnvMap::from_data(s, data).unwrap()
}

fn dir(elev_deg: f64, az_deg: f64) -> DVec3 {
    let (e, a) = (elev_deg.to_radians(), az_deg.to_radians());
    DVec3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin())
}

#[test]
fn light_samples_carry_the_lights_power() {
    let s = MapShape::equirect(64);
    let map = sun_map(s, 0.5, dir(50.0, 20.0), 0.08, 300.0);
    let ex = extract(&map, None, &LightOptions::default()).unwrap();
    assert_eq!(ex.lights.len(), 1);
    let want = ex.lights[0].power;
    // Footprint points (few pixels) and power-stratified pixels (more pixels than samples).
    for max in [256, 4] {
        let dl = DirectLights::from_lights(s, &ex.lights, &ex.excess, max);
        assert!(dl.samples.len() <= 4 * max);
        let p = dl.power();
        for c in 0..3 {
            assert!(
                (p[c] - want[c]).abs() < 1e-5 * want[c],
                "max {max}: {p:?} vs {want:?}"
            );
        }
        let centroid: Vec3 = dl.samples.iter().map(|s| s.dir * s.power[1]).sum();
        let ang = centroid
            .normalize()
            .as_dvec3()
            .dot(ex.lights[0].dir())
            .clamp(-1.0, 1.0)
            .acos();
        // Exact for footprint points; four stratified pixels of a 4.6° disc: within half its radius.
        let tol = if max >= 256 {
            0.05
        } else {
            0.5 * 0.08f64.to_degrees()
        };
        assert!(ang.to_degrees() < tol, "{max}: {}", ang.to_degrees());
    }
}

#[test]
fn box_shadow_on_a_real_floor_matches_the_path_tracer() {
    let sun = dir(50.0, 0.0);
    let env = sun_map(MapShape::equirect(64), 0.5, sun, 4f64.to_radians(), 300.0);
    let ex = extract(&env, None, &LightOptions::default()).unwrap();
    assert_eq!(ex.lights.len(), 1, "{}", ex.report.stop);
    let floor = Material {
        kd: [0.8, 0.8, 0.8],
        ks: [0.0; 3],
        shininess: 1.0,
    };
    // A black box: no interreflection, which the map renderer leaves out by design.
    let black = Material {
        kd: [0.0; 3],
        ks: [0.0; 3],
        shininess: 1.0,
    };
    let cube = Mesh::cuboid(Vec3::new(0.6, 0.6, 1.0), false, 1)
        .transformed(&glam::Affine3A::from_translation(Vec3::new(0.0, 0.0, 0.5)));
    let world = World::new(vec![
        Instance {
            name: "floor".into(),
            mesh: Mesh::plane(6.0, 6.0, 8),
            material: floor,
            real: true,
            lobe: 0,
        },
        Instance {
            name: "box".into(),
            mesh: cube,
            material: black,
            real: false,
            lobe: 0,
        },
    ]);
    let maps = maps_for(&ex.remainder, &world.shininess, 16);
    let dl = DirectLights::from_lights(env.shape(), &ex.lights, &ex.excess, 64);
    let ao = bake(
        &world,
        &AoSettings {
            samples: 256,
            lightmap_size: 128,
            ..Default::default()
        },
        &|_, _| {},
        &AtomicBool::new(false),
    )
    .unwrap();
    let (w, h) = (80, 60);
    let cam = Camera::look_at(
        w,
        h,
        40.0,
        Vec3::new(0.0, -2.5, 2.5),
        Vec3::new(-0.6, 0.0, 0.2),
        Vec3::Z,
    );
    let no = AtomicBool::new(false);
    let ours = render_lit(
        &world,
        &cam,
        &maps,
        Some(&dl),
        &ao,
        &Background::Environment(&env),
        &RenderSettings { aa: 4, seed: 1 },
        &|_, _| {},
        &no,
    )
    .unwrap();
    let pt = path_trace(
        &world,
        &cam,
        &env,
        &PtSettings {
            batch: 64,
            max_spp: 512,
            target_noise: 0.0,
            max_depth: 3,
            seed: 5,
        },
        &|_, _, _| {},
        &no,
    )
    .unwrap();
    // Floor pixels whose whole footprint is in the umbra (every sun sample blocked) or fully lit.
    let (mut umbra, mut lit) = (Vec::new(), Vec::new());
    for j in 0..h {
        'px: for i in 0..w {
            let mut state = None;
            for (a, b) in [(0.1, 0.1), (0.9, 0.1), (0.1, 0.9), (0.9, 0.9)] {
                let d = cam.ray(i as f32 + a, j as f32 + b);
                let Some(hit) = world.accel.intersect(cam.position, d, 0.0, f32::INFINITY) else {
                    continue 'px;
                };
                if hit.instance != 0 {
                    continue 'px;
                }
                let p = cam.position + d * hit.t + Vec3::Z * world.epsilon();
                let blocked = dl
                    .samples
                    .iter()
                    .filter(|s| world.accel.occluded(p, s.dir, 0.0, f32::INFINITY))
                    .count();
                let st = match blocked {
                    0 => 1,
                    n if n == dl.samples.len() => 0,
                    _ => continue 'px,
                };
                if state.is_some_and(|s| s != st) {
                    continue 'px;
                }
                state = Some(st);
            }
            match state {
                Some(0) => umbra.push(j * w + i),
                Some(_) => lit.push(j * w + i),
                None => {}
            }
        }
    }
    assert!(
        umbra.len() > 20 && lit.len() > 200,
        "{} umbra, {} lit",
        umbra.len(),
        lit.len()
    );
    let y = |p: [f32; 3]| envlight_core::envmap::luminance(p) as f64;
    let mean = |px: &[usize], img: &[[f32; 3]]| {
        px.iter().map(|&k| y(img[k])).sum::<f64>() / px.len() as f64
    };
    // Standard error of a region mean: per-pixel errors are independent in the path tracer.
    let se = |px: &[usize]| {
        (px.iter()
            .map(|&k| (pt.std_error[k] as f64).powi(2))
            .sum::<f64>())
        .sqrt()
            / px.len() as f64
    };
    let (ou, ol) = (mean(&umbra, &ours.data), mean(&lit, &ours.data));
    let (ru, rl) = (mean(&umbra, &pt.image.data), mean(&lit, &pt.image.data));
    let (su, sl) = (se(&umbra), se(&lit));
    // Our umbra is kd·A·0.5 with A from 256 stratified directions per texel: its binomial error
    // bound √(A(1−A)/N), shared by neighbouring pixels (bilinear texels), taken in full.
    let a_se = (ao.noise[0].1 as f64) * 0.8 * 0.5;
    let (ratio_o, ratio_r) = (ou / ol, ru / rl);
    let s_ratio = ratio_r * ((su / ru).powi(2) + (sl / rl).powi(2)).sqrt();
    let s_ours = ratio_o * (a_se / ou);
    eprintln!(
        "shadow: {} umbra / {} lit pixels; umbra ours {ou:.4} ref {ru:.4} (se {su:.4}), lit ours {ol:.4} ref {rl:.4} (se {sl:.4}); ratio ours {ratio_o:.4} ref {ratio_r:.4} (se {s_ratio:.4}, ours {s_ours:.4}); {} spp",
        umbra.len(),
        lit.len(),
        pt.spp
    );
    assert!(ratio_o < 0.5, "the box casts a shadow: ratio {ratio_o}");
    let tol = 4.0 * (s_ratio.powi(2) + s_ours.powi(2)).sqrt();
    assert!(
        (ratio_o - ratio_r).abs() < tol,
        "shadow ratio ours {ratio_o:.4} vs reference {ratio_r:.4} (tolerance {tol:.4})"
    );
    assert!(
        (ol - rl).abs() < 4.0 * sl + 1e-3 * rl,
        "lit {ol} vs {rl} (se {sl})"
    );
    // Without the lights the same render has no sun shadow at all (a negative control).
    let sky_only = maps_for(&env, &world.shininess, 16);
    let plain = render_lit(
        &world,
        &cam,
        &sky_only,
        None,
        &ao,
        &Background::Environment(&env),
        &RenderSettings { aa: 2, seed: 1 },
        &|_, _| {},
        &no,
    )
    .unwrap();
    let ratio_plain = mean(&umbra, &plain.data) / mean(&lit, &plain.data);
    assert!(
        (ratio_plain - ratio_r).abs() > 10.0 * tol,
        "AO alone: {ratio_plain} vs {ratio_r}"
    );
}

/// The mirror-ray rule of `render_lit` (a shadowed light's lobe must see the occluder, not black):
/// a glossy floor (kd = 0, ks = 1, s = 60) under a constant sky of L = 1 mirrors a black virtual
/// box. Closed form without the rule: ks·Es = 1 everywhere (the paper's unoccluded lobe). The path
/// tracer sees ≈ 0 where the mirror ray hits the box; the rule gives exactly 0 there (the box's
/// kd·AO·Ed + ks·Es = 0) and exactly 1 where it escapes, so it is far closer to the reference.
#[test]
fn a_glossy_floor_mirrors_a_black_box_as_the_path_tracer_does() {
    let env = EnvMap::constant(MapShape::equirect(32), [1.0; 3]);
    let mirror = Material {
        kd: [0.0; 3],
        ks: [1.0; 3],
        shininess: 60.0,
    };
    let black = Material {
        kd: [0.0; 3],
        ks: [0.0; 3],
        shininess: 60.0,
    };
    let cube = Mesh::cuboid(Vec3::new(1.0, 1.0, 1.0), false, 1)
        .transformed(&glam::Affine3A::from_translation(Vec3::new(0.0, 1.5, 1.5)));
    let world = World::new(vec![
        Instance {
            name: "floor".into(),
            mesh: Mesh::plane(8.0, 8.0, 4),
            material: mirror,
            real: false,
            lobe: 0,
        },
        Instance {
            name: "box".into(),
            mesh: cube,
            material: black,
            real: false,
            lobe: 0,
        },
    ]);
    let maps = maps_for(&env, &world.shininess, 8);
    let no = AtomicBool::new(false);
    let ao = bake(
        &world,
        &AoSettings {
            samples: 16,
            lightmap_size: 16,
            ..Default::default()
        },
        &|_, _| {},
        &no,
    )
    .unwrap();
    let (w, h) = (24, 18);
    // Looking down at 45°: the centre's mirror ray goes up at 45° through the box's centre; the box
    // itself is outside the 30° field of view.
    let cam = Camera::look_at(w, h, 30.0, Vec3::new(0.0, -2.0, 2.0), Vec3::ZERO, Vec3::Z);
    let rs = RenderSettings { aa: 2, seed: 1 };
    let render = |lights: Option<&DirectLights>| {
        render_lit(
            &world,
            &cam,
            &maps,
            lights,
            &ao,
            &Background::Environment(&env),
            &rs,
            &|_, _| {},
            &no,
        )
        .unwrap()
    };
    let plain = render(None);
    let rule = render(Some(&DirectLights::none()));
    let pt = path_trace(
        &world,
        &cam,
        &env,
        &PtSettings {
            batch: 64,
            max_spp: 256,
            target_noise: 0.0,
            max_depth: 2,
            seed: 3,
        },
        &|_, _, _| {},
        &no,
    )
    .unwrap();
    let c = (h / 2) * w + w / 2;
    assert!(
        plain.data[c].iter().all(|&v| (v - 1.0).abs() < 0.02),
        "{:?}",
        plain.data[c]
    );
    assert!(
        rule.data[c].iter().all(|&v| v.abs() < 1e-6),
        "{:?}",
        rule.data[c]
    );
    assert!(
        pt.image.data[c][1] < 0.1,
        "reference {:?}",
        pt.image.data[c]
    );
    let err = |img: &[[f32; 3]]| {
        let (mut s, mut n) = (0.0f64, 0usize);
        for ((p, r), cov) in img.iter().zip(&pt.image.data).zip(&plain.coverage) {
            if *cov >= 1.0 {
                s += ((p[1] - r[1]) as f64).powi(2);
                n += 1;
            }
        }
        (s / n as f64).sqrt()
    };
    let (e_plain, e_rule) = (err(&plain.data), err(&rule.data));
    eprintln!(
        "RMSE against the path tracer: unoccluded lobe {e_plain:.4}, mirror rule {e_rule:.4}"
    );
    // Some pixels see the box (the rule changes them) and the rule is well closer overall.
    assert!(rule.data.iter().filter(|p| p[1] < 0.5).count() >= 4);
    assert!(e_rule < 0.5 * e_plain, "{e_rule} vs {e_plain}");
}

/// The real proxy's one-pass shadow sums (`direct_light_real`: each sample traced against every
/// occluder, again against the real ones only where blocked) equal the two-pass sums
/// (`direct_light` with the real occluders, then with all) bit for bit, on a box's floor under a
/// 4° sun (lit, penumbra and umbra points); prints both times (A/B in the same run).
#[test]
fn one_pass_real_proxy_shadows_equal_the_two_pass_sums() {
    use envlight_render::render::{direct_light, direct_light_real, LightGroup};
    let sun = dir(50.0, 0.0);
    let env = sun_map(MapShape::equirect(64), 0.5, sun, 4f64.to_radians(), 300.0);
    let ex = extract(&env, None, &LightOptions::default()).unwrap();
    let dl = DirectLights::from_lights(env.shape(), &ex.lights, &ex.excess, 64);
    let m = Material {
        kd: [0.8, 0.7, 0.6],
        ks: [0.2; 3],
        shininess: 20.0,
    };
    let cube = Mesh::cuboid(Vec3::new(0.6, 0.6, 1.0), false, 1)
        .transformed(&glam::Affine3A::from_translation(Vec3::new(0.0, 0.0, 0.5)));
    // A real wall beside the box, so that the real-only pass has something to find too.
    let wall = Mesh::cuboid(Vec3::new(0.1, 2.0, 0.8), false, 1)
        .transformed(&glam::Affine3A::from_translation(Vec3::new(-1.2, 0.0, 0.4)));
    let inst = |name: &str, mesh, real| Instance {
        name: name.into(),
        mesh,
        material: m,
        real,
        lobe: 0,
    };
    let world = World::new(vec![
        inst("floor", Mesh::plane(6.0, 6.0, 8), true),
        inst("box", cube, false),
        inst("wall", wall, true),
    ]);
    let (world, dl) = (&world, &dl);
    let real = move |k: u32| world.instances[k as usize].real;
    let real = &real;
    let (ng, n) = (Vec3::Z, Vec3::Z);
    let r = Vec3::new(0.3, 0.0, 0.95).normalize();
    let pts: Vec<Vec3> = (0..40)
        .flat_map(|j| {
            (0..40).map(move |i| Vec3::new(-2.0 + 0.1 * i as f32, -2.0 + 0.1 * j as f32, 0.0))
        })
        .collect();
    let (mut differ, mut shadowed, mut real_shadowed) = (0, 0, 0);
    let t = std::time::Instant::now();
    let two: Vec<_> = pts
        .iter()
        .flat_map(|&p| {
            (0..4).map(move |gi| {
                let g = LightGroup {
                    group: gi,
                    groups: 4,
                };
                let (dr, fr) = direct_light(world, dl, g, m, p, ng, n, r, real);
                let (da, _) = direct_light(world, dl, g, m, p, ng, n, r, &|_| true);
                (dr, fr, da)
            })
        })
        .collect();
    let t_two = t.elapsed();
    let t = std::time::Instant::now();
    let one: Vec<_> = pts
        .iter()
        .flat_map(|&p| {
            (0..4).map(move |gi| {
                let g = LightGroup {
                    group: gi,
                    groups: 4,
                };
                direct_light_real(world, dl, g, m, p, ng, n, r)
            })
        })
        .collect();
    let t_one = t.elapsed();
    for (a, b) in two.iter().zip(&one) {
        differ += (a != b) as usize;
        shadowed += (a.2[1] < a.0[1]) as usize;
        real_shadowed += (a.0[1] == 0.0) as usize;
    }
    eprintln!(
        "{} points × 4 groups: two passes {:.1} ms, one pass {:.1} ms; {shadowed} shadowed by the box, {real_shadowed} dark by a real occluder",
        pts.len(),
        t_two.as_secs_f64() * 1e3,
        t_one.as_secs_f64() * 1e3
    );
    // Both kinds of occlusion occur, so both branches are exercised.
    assert!(
        shadowed > 50 && real_shadowed > 20,
        "{shadowed} {real_shadowed}"
    );
    assert_eq!(differ, 0);
}
