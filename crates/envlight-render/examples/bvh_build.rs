//! BVH build on degenerate inputs (issue 16): envlight's binned-SAH build against obvhs' PLOC build
//! (what `Accel` used before), and closest-hit rays per second through each. Prints a table.
//!
//! `cargo run --release -p envlight-render --example bvh_build`

use envlight_render::accel::build_bvh2;
use envlight_render::mesh::Mesh;
use glam::Vec3A;
use obvhs::bvh2::reinsertion::ReinsertionOptimizer;
use obvhs::cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh;
use obvhs::cwbvh::CwBvh;
use obvhs::ploc::PlocBuilder;
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;
use std::time::Instant;

fn ploc(tris: &[Triangle]) -> CwBvh {
    let p = BvhBuildParams::medium_build();
    let mut b = PlocBuilder::with_capacity(tris.len()).build(
        p.ploc_search_distance,
        tris,
        (0..tris.len() as u32).collect(),
        p.sort_precision,
        p.search_depth_threshold,
    );
    ReinsertionOptimizer::default().run(&mut b, p.reinsertion_batch_ratio, None);
    bvh2_to_cwbvh(&b, 3, true, false)
}

fn sah(tris: &[Triangle]) -> CwBvh {
    bvh2_to_cwbvh(&build_bvh2(tris).0, 3, true, false)
}

fn sah_reinsert(tris: &[Triangle]) -> CwBvh {
    let mut b = build_bvh2(tris).0;
    let p = BvhBuildParams::medium_build();
    ReinsertionOptimizer::default().run(&mut b, p.reinsertion_batch_ratio, None);
    bvh2_to_cwbvh(&b, 3, true, false)
}

fn tris_of(m: &Mesh, copies: usize) -> Vec<Triangle> {
    let one: Vec<Triangle> = m
        .indices
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| Vec3A::from(m.positions[i as usize]));
            Triangle {
                v0: a,
                v1: b,
                v2: c,
            }
        })
        .collect();
    (0..copies).flat_map(|_| one.iter().copied()).collect()
}

/// Closest-hit rays per second: rays from a sphere around the scene towards its centre region.
fn rays_per_s(bvh: &CwBvh, tris: &[Triangle], n: usize) -> f64 {
    let c = (bvh.total_aabb.min + bvh.total_aabb.max) * 0.5;
    let r = (bvh.total_aabb.max - bvh.total_aabb.min)
        .length()
        .max(1e-30);
    let mut s = 12345u32;
    let mut u = || {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        s as f32 / u32::MAX as f32 - 0.5
    };
    let t = Instant::now();
    let mut hits = 0usize;
    for _ in 0..n {
        let d = Vec3A::new(u(), u(), u()).normalize();
        let o = c - d * r;
        let jitter = Vec3A::new(u(), u(), u()) * 0.2 * r;
        let dir = (c + jitter - o).normalize();
        let mut hit = RayHit::none();
        let ray = Ray::new(o, dir, 0.0, f32::INFINITY);
        hits += bvh.ray_traverse(ray, &mut hit, |r, id| tris[id].intersect(r)) as usize;
    }
    std::hint::black_box(hits);
    n as f64 / t.elapsed().as_secs_f64()
}

fn main() {
    let quad = Mesh::plane(1.0, 1.0, 1);
    let grid = Mesh::plane(1.0, 1.0, 350); // 245 000 triangles
    let sphere = Mesh::sphere(1.0, 512);
    let tiny = Mesh::sphere(1e-30, 128);
    let mut tiny_scene = tris_of(&tiny, 1);
    tiny_scene.extend(tris_of(&Mesh::plane(4.0, 4.0, 64), 1));
    // (name, triangles, rays): a ray into the copies tests every copy, so fewer rays there.
    let cases: Vec<(String, Vec<Triangle>, usize)> = vec![
        (
            "2 000 copies of a quad's 2 faces".into(),
            tris_of(&quad, 1000),
            2000,
        ),
        ("8 000 copies".into(), tris_of(&quad, 4000), 500),
        ("30 000 copies".into(), tris_of(&quad, 15_000), 100),
        (
            format!("grid, {} triangles", grid.indices.len()),
            tris_of(&grid, 1),
            200_000,
        ),
        (
            format!("sphere, {} triangles", sphere.indices.len()),
            tris_of(&sphere, 1),
            200_000,
        ),
        (
            format!("1e-30 sphere + floor, {} triangles", tiny_scene.len()),
            tiny_scene,
            200_000,
        ),
    ];
    println!(
        "BVH build (up to {} threads) and closest-hit rays (1 thread); PLOC: obvhs' builder, as Accel used it before",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!("| input | PLOC build | SAH build | SAH+reinsertion build | PLOC rays/s | SAH rays/s | SAH+reinsertion rays/s |");
    println!("|---|---|---|---|---|---|---|");
    for (name, tris, n) in cases {
        let t = Instant::now();
        let p = ploc(&tris);
        let tp = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let s = sah(&tris);
        let ts = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let r = sah_reinsert(&tris);
        let tr = t.elapsed().as_secs_f64();
        println!(
            "| {name} | {tp:.3} s | {ts:.3} s | {tr:.3} s | {:.2e} | {:.2e} | {:.2e} |",
            rays_per_s(&p, &tris, n),
            rays_per_s(&s, &tris, n),
            rays_per_s(&r, &tris, n)
        );
    }
}
