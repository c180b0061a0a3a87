//! Layout math: solid angles against 4π and an independent brute-force integral, round trips,
//! seam-free lookups, energy-preserving resampling, file frames.

use envlight_core::layout::angular_region_solid_angle;
use envlight_core::{EnvMap, Frame, Layout, MapShape};
use glam::DVec3;
use std::f64::consts::PI;

fn shapes() -> Vec<MapShape> {
    let mut v = vec![];
    for n in [1, 2, 3, 7, 16, 64, 255, 256] {
        v.push(MapShape::angular(n));
    }
    for n in [1, 2, 8, 64, 256] {
        v.push(MapShape::equirect(n));
    }
    for n in [1, 4, 33, 128] {
        v.push(MapShape::cube(n));
    }
    v
}

#[test]
fn solid_angles_sum_to_four_pi() {
    for s in shapes() {
        let sum: f64 = s.solid_angles().iter().sum();
        assert!((sum / (4.0 * PI) - 1.0).abs() < 1e-12, "{s:?}: {sum}");
        assert!(s.solid_angles().iter().all(|&o| o >= 0.0));
    }
}

/// Independent method: midpoint sum of the density π·sin(πr)/r on a fine sub-grid inside the disc.
fn brute_force_angular(u0: f64, u1: f64, v0: f64, v1: f64, n: usize) -> f64 {
    let (du, dv) = ((u1 - u0) / n as f64, (v1 - v0) / n as f64);
    let mut s = 0.0;
    for a in 0..n {
        for b in 0..n {
            let u = u0 + (a as f64 + 0.5) * du;
            let v = v0 + (b as f64 + 0.5) * dv;
            let r = (u * u + v * v).sqrt();
            if r < 1.0 {
                s += if r < 1e-12 {
                    PI * PI
                } else {
                    PI * (PI * r).sin() / r
                } * du
                    * dv;
            }
        }
    }
    s
}

#[test]
fn angular_pixel_solid_angle_matches_brute_force() {
    let w = 16usize;
    let shape = MapShape::angular(w);
    for j in 0..w {
        for i in 0..w {
            let u0 = 2.0 * i as f64 / w as f64 - 1.0;
            let v1 = 1.0 - 2.0 * j as f64 / w as f64;
            let (u1, v0) = (u0 + 2.0 / w as f64, v1 - 2.0 / w as f64);
            let exact = shape.solid_angle(i, j);
            let bf = brute_force_angular(u0, u1, v0, v1, 800);
            // The midpoint sum converges like 1/n on rim pixels (the clipped boundary): 1e-4 of a pixel.
            let scale = 4.0 * PI / (w * w) as f64;
            assert!(
                (exact - bf).abs() < 2e-4 * scale,
                "({i},{j}): exact {exact} vs brute force {bf}"
            );
        }
    }
    // A region with the centre inside and one containing the whole disc.
    assert!(
        (angular_region_solid_angle(-0.5, 0.5, -0.5, 0.5)
            - brute_force_angular(-0.5, 0.5, -0.5, 0.5, 2000))
        .abs()
            < 1e-5
    );
    assert!((angular_region_solid_angle(-1.0, 1.0, -1.0, 1.0) - 4.0 * PI).abs() < 1e-12);
    // The hemisphere r ≤ ½ is 2π: the quarter square [0, 1]² covers a quarter of the sphere.
    assert!((angular_region_solid_angle(0.0, 1.0, 0.0, 1.0) - PI).abs() < 1e-12);
}

#[test]
fn cube_and_equirect_solid_angles_match_brute_force() {
    for s in [MapShape::cube(5), MapShape::equirect(6)] {
        for j in 0..s.height {
            for i in 0..s.width {
                let mut acc = 0.0;
                s.footprint_samples(i, j, 200, |_, w| acc += w);
                let exact = s.solid_angle(i, j);
                assert!(
                    (acc / exact - 1.0).abs() < 1e-4,
                    "{s:?} ({i},{j}): {acc} vs {exact}"
                );
            }
        }
    }
}

#[test]
fn pixel_direction_round_trips() {
    for s in shapes().into_iter().filter(|s| s.width >= 2) {
        for j in 0..s.height {
            for i in 0..s.width {
                let d = s.pixel_dir(i, j);
                assert!((d.length() - 1.0).abs() < 1e-12);
                if s.layout == Layout::Angular {
                    let (u, v) = (
                        2.0 * (i as f64 + 0.5) / s.width as f64 - 1.0,
                        1.0 - 2.0 * (j as f64 + 0.5) / s.width as f64,
                    );
                    if u * u + v * v >= 1.0 {
                        continue; // centre outside the disc: its continued direction maps elsewhere
                    }
                }
                assert_eq!(s.nearest_pixel(d), (i, j), "{s:?}");
            }
        }
    }
}

#[test]
fn conventions_of_the_angular_map() {
    let s = MapShape::angular(5);
    // Centre is +z, the rim is −z, +u is +x, +v (up in the image) is +y.
    let c = envlight_core::layout::angular_dir(0.0, 0.0);
    assert!((c - DVec3::Z).length() < 1e-12);
    assert!((envlight_core::layout::angular_dir(1.0, 0.0) + DVec3::Z).length() < 1e-12);
    assert!((envlight_core::layout::angular_dir(0.5, 0.0) - DVec3::X).length() < 1e-12);
    assert!((envlight_core::layout::angular_dir(0.0, 0.5) - DVec3::Y).length() < 1e-12);
    assert_eq!(s.nearest_pixel(DVec3::Y), (2, 1));
    // Equirect row 0 is up; column 0 starts at φ = 0 (+x).
    let e = MapShape::equirect(8);
    assert!(e.pixel_dir(0, 0).z > 0.95);
    assert_eq!(
        e.nearest_pixel(DVec3::new(1.0, 1e-3, 0.0).normalize()),
        (0, 4)
    );
    // Cube: GL order, +Z face is index 4.
    let c = MapShape::cube(4);
    assert_eq!(c.nearest_pixel(DVec3::Z).1 / 4, 4);
    assert_eq!(c.nearest_pixel(-DVec3::X).1 / 4, 1);
}

fn smooth(d: DVec3) -> f64 {
    1.0 + 0.5 * d.x + 0.3 * d.y - 0.2 * d.z + 0.1 * d.x * d.y
}

#[test]
fn bilinear_lookups_are_seam_free() {
    // A smooth function stored at pixel centres must be recovered everywhere, especially on seams,
    // poles, cube edges and corners and the angular rim, within the interpolation error O(h²).
    let probes: Vec<DVec3> = {
        let mut v = vec![
            DVec3::Z,
            -DVec3::Z,
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
        ];
        v.push(DVec3::new(1.0, 1.0, 1.0).normalize()); // cube corner
        v.push(DVec3::new(1.0, -1.0, 0.3).normalize()); // cube edge
        v.push(DVec3::new(1.0, -1e-9, 0.2).normalize()); // equirect seam
        v.push(DVec3::new(0.01, 0.02, -1.0).normalize()); // angular rim
        v.push(DVec3::new(0.001, 0.0, 1.0).normalize()); // pole
        let mut state = 12345u64;
        for _ in 0..2000 {
            let mut r = || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
            };
            let d = DVec3::new(r(), r(), r());
            if d.length() > 0.1 && d.length() < 1.0 {
                v.push(d.normalize());
            }
        }
        v
    };
    for s in [
        MapShape::angular(128),
        MapShape::equirect(64),
        MapShape::cube(48),
    ] {
        let map = EnvMap::from_fn(s, |d| [smooth(d) as f32; 3]);
        let mut worst = 0.0f64;
        for &d in &probes {
            let got = map.sample(d)[0] as f64;
            worst = worst.max((got - smooth(d)).abs());
        }
        assert!(worst < 3e-3, "{s:?}: worst lookup error {worst}");
    }
}

#[test]
fn resampling_keeps_energy_and_constants() {
    let c = EnvMap::constant(MapShape::equirect(32), [2.0, 3.0, 4.0]);
    for to in [
        MapShape::angular(40),
        MapShape::cube(16),
        MapShape::equirect(20),
    ] {
        let r = c.resample(to, None, Frame::Z_UP, Frame::Z_UP);
        for (p, v) in r.data().iter().enumerate() {
            if to.is_valid(p % to.width, p / to.width) {
                assert!(
                    (v[0] - 2.0).abs() < 1e-5 && (v[2] - 4.0).abs() < 1e-5,
                    "{to:?}: {v:?}"
                );
            }
        }
    }
    let m = EnvMap::from_fn(MapShape::equirect(64), |d| {
        let s = (d.dot(DVec3::new(0.3, 0.4, 0.866)) - 0.9).max(0.0) * 50.0;
        [(0.5 + s) as f32, 0.7, (0.2 + d.z.abs()) as f32]
    });
    let e0 = m.energy();
    for to in [
        MapShape::angular(96),
        MapShape::cube(48),
        MapShape::equirect(48),
    ] {
        let e1 = m.resample(to, None, Frame::Z_UP, Frame::Z_UP).energy();
        for c in 0..3 {
            assert!(
                (e1[c] / e0[c] - 1.0).abs() < 2e-3,
                "{to:?} ch{c}: {} vs {}",
                e1[c],
                e0[c]
            );
        }
    }
}

#[test]
fn frames_rotate_as_documented() {
    // A y-up file's +y is envlight's +z; its +z is envlight's −y.
    let m = Frame::Y_UP.to_world();
    assert!((m * DVec3::Y - DVec3::Z).length() < 1e-12);
    assert!((m * DVec3::Z + DVec3::Y).length() < 1e-12);
    // Yaw 90°: the file's +x is the world's +y.
    let y = Frame {
        y_up: false,
        yaw_deg: 90.0,
    }
    .to_world();
    assert!((y * DVec3::X - DVec3::Y).length() < 1e-12);
    // A bright spot at the y-up file's "up" lands at the world's +z after conversion.
    let file = EnvMap::from_fn(MapShape::equirect(32), |d| {
        [if d.y > 0.95 { 100.0 } else { 0.0 }; 3]
    });
    let world = file.resample(MapShape::angular(32), None, Frame::Z_UP, Frame::Z_UP);
    let st = world.stats();
    assert!(
        st.brightest_dir[1] > 0.9,
        "without conversion the spot stays at +y: {:?}",
        st.brightest_dir
    );
    let world = file.resample(MapShape::angular(32), None, Frame::Y_UP, Frame::Z_UP);
    assert!(
        world.stats().brightest_dir[2] > 0.9,
        "{:?}",
        world.stats().brightest_dir
    );
}
