//! Oracles for the renderer, the AO baker and the path tracer (issue 4): the white furnace, AO of an
//! open plane (= 1) and near the inside corner of a box (closed form), and the path tracer against
//! the map renderer on a convex object (z-test within its own noise).

use envlight_convolve::{convolve, ConvolveOptions};
use envlight_core::{EnvMap, MapShape, ReflectionMaps};
use envlight_render::ao::{ao_point, bake, AoData, AoSettings};
use envlight_render::pathtrace::{path_trace, PtSettings};
use envlight_render::render::{render, Background, RenderSettings};
use envlight_render::sampling::Rng;
use envlight_render::{Camera, Instance, Material, Mesh, World};
use glam::Vec3;
use std::sync::atomic::AtomicBool;

fn maps_for(env: &EnvMap, shininess: &[f64], size: usize) -> ReflectionMaps {
    maps_and_quadrature(env, shininess, size).0
}

/// The maps and the largest white-furnace quadrature error the convolution measured.
fn maps_and_quadrature(env: &EnvMap, shininess: &[f64], size: usize) -> (ReflectionMaps, f64) {
    let opts = ConvolveOptions::new(MapShape::cube(size), shininess.to_vec());
    let out = convolve(env, &opts, &|_, _| {}, &AtomicBool::new(false)).unwrap();
    let q = out
        .report
        .quadrature
        .iter()
        .map(|q| q.max_error.abs())
        .fold(0.0, f64::max);
    (out.maps, q)
}

fn inst(name: &str, mesh: Mesh, material: Material, real: bool) -> Instance {
    Instance {
        name: name.into(),
        mesh,
        material,
        real,
        lobe: 0,
    }
}

#[test]
fn white_furnace_renders_the_environment_radiance() {
    // Constant L, kd + ks = 1, no occluders (a convex sphere): Lo = L at every object pixel.
    let l = [0.7f32, 1.3, 2.1];
    let env = EnvMap::constant(MapShape::equirect(128), l);
    let m = Material {
        kd: [0.25, 0.5, 0.9],
        ks: [0.75, 0.5, 0.1],
        shininess: 37.0,
    };
    let world = World::new(vec![inst("ball", Mesh::sphere(1.0, 64), m, false)]);
    let (maps, quadrature) = maps_and_quadrature(&env, &world.shininess, 16);
    let ao = bake(
        &world,
        &AoSettings::default(),
        &|_, _| {},
        &AtomicBool::new(false),
    )
    .unwrap();
    let AoData::Vertex(v) = &ao.data[0] else {
        panic!("sphere has no lightmap UVs")
    };
    assert!(
        v.iter().all(|&a| a == 1.0),
        "a convex sphere occludes itself"
    );
    let cam = Camera::look_at(64, 48, 40.0, Vec3::new(0.0, -4.0, 0.5), Vec3::ZERO, Vec3::Z);
    let img = render(
        &world,
        &cam,
        &maps,
        &ao,
        &Background::Environment(&env),
        &RenderSettings { aa: 2, seed: 1 },
        &|_, _| {},
        &AtomicBool::new(false),
    )
    .unwrap();
    let mut worst = 0.0f32;
    for p in &img.data {
        for c in 0..3 {
            worst = worst.max((p[c] / l[c] - 1.0).abs());
        }
    }
    // Exact up to the point quadrature's error, which the convolution measures itself (its own
    // white-furnace sum), plus f32 rounding of the sums and bilinear weights (1e-5).
    assert!(
        worst as f64 <= quadrature + 1e-5,
        "white furnace off by {worst} (quadrature {quadrature:.2e})"
    );
    assert!(quadrature < 1e-3, "{quadrature}");
    assert!(img.coverage.iter().filter(|&&c| c > 0.0).count() > 400);
}

#[test]
fn unoccluded_plane_has_ao_one_everywhere() {
    let world = World::new(vec![
        inst("floor", Mesh::plane(2.0, 1.0, 4), Material::default(), true),
        inst(
            "x",
            Mesh::sphere(0.1, 8)
                .transformed(&glam::Affine3A::from_translation(Vec3::new(50.0, 0.0, 0.0))),
            Material::default(),
            false,
        ),
    ]);
    let s = AoSettings {
        samples: 64,
        lightmap_size: 32,
        max_distance: Some(1.0),
        seed: 3,
    };
    let ao = bake(&world, &s, &|_, _| {}, &AtomicBool::new(false)).unwrap();
    let AoData::Lightmap { ao, ao_real, .. } = &ao.data[0] else {
        panic!("proxies always get a lightmap")
    };
    assert!(ao.iter().all(|&a| a == 1.0));
    assert!(ao_real.as_ref().unwrap().iter().all(|&a| a == 1.0));
}

/// Cosine-weighted visible fraction of the unit disk (Malley) with half-planes x < −c1 and
/// y < −c2 blocked: a wall at distance d blocks directions with |ω_x| ≥ d/R within max distance R.
fn corner_closed_form(c1: f64, c2: f64) -> f64 {
    // ∫ over x ∈ [−c1, 1] of the chord length of {y ≥ −c2} ∩ disk, / π; 200 000-point midpoint rule.
    let n = 200_000;
    let mut s = 0.0;
    for k in 0..n {
        let x = -c1 + (1.0 + c1) * (k as f64 + 0.5) / n as f64;
        let r = (1.0 - x * x).max(0.0).sqrt();
        let lo = (-r).max(-c2);
        s += (r - lo).max(0.0);
    }
    s * (1.0 + c1) / n as f64 / std::f64::consts::PI
}

#[test]
fn ao_near_the_inside_corner_of_a_box_matches_the_closed_form() {
    // A 6 m room (inward box); a floor point 0.2 m and 0.35 m from two walls, R = 1 m: the other
    // walls and the ceiling are beyond R. 65 536 stratified directions; binomial σ ≈ 0.0019 (an
    // upper bound for stratified sampling) — the tolerance is 4σ (z-test at α < 1e-4).
    let room = Mesh::cuboid(Vec3::splat(6.0), true, 1);
    let world = World::new(vec![inst("room", room, Material::default(), true)]);
    let (d1, d2, r) = (0.2f32, 0.35f32, 1.0f32);
    let p = Vec3::new(-3.0 + d1, -3.0 + d2, -3.0);
    let mut rng = Rng::new(11, 0, 0);
    let (a, _) = ao_point(&world, p, Vec3::Z, 256, r, &mut rng, false);
    let exact = corner_closed_form((d1 / r) as f64, (d2 / r) as f64);
    let sigma = (exact * (1.0 - exact) / 65_536.0).sqrt();
    assert!(
        (a as f64 - exact).abs() < 4.0 * sigma,
        "AO {a} vs closed form {exact} (σ {sigma})"
    );
    // At the corner itself a quarter of the cosine-weighted hemisphere stays open.
    let q = Vec3::new(-3.0 + 1e-3, -3.0 + 1e-3, -3.0);
    let (a, _) = ao_point(&world, q, Vec3::Z, 256, 2.0, &mut rng, false);
    assert!((a - 0.25).abs() < 0.01, "corner AO {a}");
    // Against one wall at distance d with R: 1 − segment(d/R)/π.
    let (a, _) = ao_point(
        &world,
        Vec3::new(-3.0 + 0.5, 0.0, -3.0),
        Vec3::Z,
        256,
        1.0,
        &mut rng,
        false,
    );
    let c = 0.5f64;
    let seg = (c.acos() - c * (1.0 - c * c).sqrt()) / std::f64::consts::PI;
    assert!(
        (a as f64 - (1.0 - seg)).abs() < 0.01,
        "wall AO {a} vs {}",
        1.0 - seg
    );
}

#[test]
fn ao_bake_is_deterministic_and_reports_noise() {
    let world = World::new(vec![
        inst(
            "ball",
            Mesh::sphere(0.5, 32)
                .transformed(&glam::Affine3A::from_translation(Vec3::new(0.0, 0.0, 0.5))),
            Material::default(),
            false,
        ),
        inst("floor", Mesh::plane(4.0, 4.0, 2), Material::default(), true),
    ]);
    let s = AoSettings {
        samples: 64,
        lightmap_size: 64,
        max_distance: Some(2.0),
        seed: 5,
    };
    let a = bake(&world, &s, &|_, _| {}, &AtomicBool::new(false)).unwrap();
    let b = bake(&world, &s, &|_, _| {}, &AtomicBool::new(false)).unwrap();
    let (AoData::Lightmap { ao: la, .. }, AoData::Lightmap { ao: lb, .. }) =
        (&a.data[1], &b.data[1])
    else {
        panic!()
    };
    assert_eq!(la, lb);
    // The ball darkens the floor under it (contact shadow), not far away.
    assert!(a.shadow(1, Some(glam::Vec2::new(0.5, 0.5))) < 0.3);
    assert!(a.shadow(1, Some(glam::Vec2::new(0.02, 0.02))) > 0.97);
    let (pts, mean_se, max_se) = a.noise[1];
    assert_eq!(pts, 64 * 64);
    assert!(mean_se > 0.0 && max_se <= 0.5 / 8.0 + 1e-6);
}

#[test]
fn path_tracer_matches_the_map_renderer_on_a_convex_object() {
    // A sphere (no self-occlusion, no self-reflection) under a real HDRI: the path tracer's pixel
    // means agree with Lo = kd·Ed + ks·Es within their standard errors. Pixels whose mirror
    // direction is within 30° of the horizon are left out: there the Phong lobe (s = 20) reaches
    // below the surface, which the maps include and the path tracer (correctly) does not.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/hdri/hall.exr");
    let env = envlight_core::io::read_map(std::path::Path::new(path), &Default::default())
        .unwrap()
        .map;
    let m = Material {
        kd: [0.5, 0.4, 0.3],
        ks: [0.4, 0.4, 0.4],
        shininess: 20.0,
    };
    let world = World::new(vec![inst("ball", Mesh::sphere(1.0, 128), m, false)]);
    let maps = maps_for(&env, &world.shininess, 64);
    let ao = bake(
        &world,
        &AoSettings {
            samples: 16,
            ..Default::default()
        },
        &|_, _| {},
        &AtomicBool::new(false),
    )
    .unwrap();
    let cam = Camera::look_at(48, 48, 30.0, Vec3::new(0.0, -4.5, 0.0), Vec3::ZERO, Vec3::Z);
    let ours = render(
        &world,
        &cam,
        &maps,
        &ao,
        &Background::Environment(&env),
        &RenderSettings { aa: 4, seed: 2 },
        &|_, _| {},
        &AtomicBool::new(false),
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
            max_depth: 4,
            seed: 3,
        },
        &|_, _, _| {},
        &AtomicBool::new(false),
    )
    .unwrap();
    let (mut z2, mut n, mut sum_o, mut sum_p, mut var_p) = (0.0f64, 0usize, 0.0f64, 0.0f64, 0.0f64);
    for j in 0..48 {
        for i in 0..48 {
            let k = j * 48 + i;
            let d = cam.ray(i as f32 + 0.5, j as f32 + 0.5);
            let Some(h) = world.accel.intersect(cam.position, d, 0.0, f32::INFINITY) else {
                continue;
            };
            let sp = world.surface(&h, d);
            if ours.coverage[k] < 1.0 || pt.image.coverage[k] < 1.0 || (-d).dot(sp.ns) < 0.5 {
                continue;
            }
            let (yo, yp) = (
                envlight_core::envmap::luminance(ours.data[k]) as f64,
                envlight_core::envmap::luminance(pt.image.data[k]) as f64,
            );
            let se = pt.std_error[k] as f64;
            // Map-side error allowance: quadrature + bilinear interpolation, 0.5 % (measured < 0.2 %).
            let tol = (se * se + (0.005 * yo).powi(2)).sqrt();
            z2 += ((yo - yp) / tol).powi(2);
            sum_o += yo;
            sum_p += yp;
            var_p += se * se;
            n += 1;
        }
    }
    assert!(n > 300, "{n} pixels");
    // Per pixel: mean of z² ≈ 1 if the two agree within their errors; 1.5 allows the map-side slack.
    let mz2 = z2 / n as f64;
    eprintln!("PT vs maps: {n} pixels, mean z² {mz2:.3}, region {sum_o:.4} vs {sum_p:.4} (se {:.4}), spp {}", var_p.sqrt(), pt.spp);
    assert!(mz2 < 1.5, "mean z² = {mz2:.2} over {n} pixels");
    // Over the region: the means agree within 3 standard errors + 0.3 %.
    let diff = (sum_o - sum_p).abs();
    assert!(
        diff < 3.0 * var_p.sqrt() + 0.003 * sum_p,
        "region sums {sum_o:.4} vs {sum_p:.4} (se {:.4})",
        var_p.sqrt()
    );
}
