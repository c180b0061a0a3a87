//! Small bright lights in the merge and the simulator (issue 15: the irradiance max of interior,
//! night and Blender studio). Each test names the defect it catches. By their numbers the first
//! two fail on the previous merge (a bound 25× too high; Σw weights the core's frame 1.24×, 11 %
//! over the 3 % bound); the reverts were not run.

use envlight_capture::merge::{FrameRef, Indexer, Projector};
use envlight_capture::simulate::{simulate, SimConfig};
use envlight_capture::{Accumulator, Camera, Response};
use envlight_core::{EnvMap, MapShape};
use glam::{DQuat, DVec3, Vec3};

/// A 96×72 camera at 30° hfov looking along world +x (a map pixel of an angular 48² map holds a
/// few hundred camera pixels), and the map pixel inside the frame that holds most of them, with
/// its camera pixels.
fn setup() -> (Projector, DQuat, MapShape, usize, Vec<usize>) {
    let cam = Camera::from_hfov(96, 72, 30.0);
    let proj = Projector::new(cam, &Response::linear());
    let rot = DQuat::from_rotation_y(std::f64::consts::FRAC_PI_2);
    let shape = MapShape::angular(48);
    let ix = Indexer::new(shape);
    let m = glam::Mat3::from_quat(rot.as_quat());
    let (rays, _) = proj.tables();
    let keys: Vec<usize> = rays
        .iter()
        .map(|r| ix.index(m * Vec3::from_array(*r)))
        .collect();
    let mut count = vec![0usize; shape.pixel_count()];
    keys.iter().for_each(|&k| count[k] += 1);
    // Map pixels cut by the frame's border are left out of the merge.
    for (p, &k) in keys.iter().enumerate() {
        let (i, j) = (p % 96, p / 96);
        if i == 0 || j == 0 || i == 95 || j == 71 {
            count[k] = 0;
        }
    }
    let k = (0..count.len()).max_by_key(|&k| count[k]).expect("pixels");
    let own: Vec<usize> = (0..keys.len()).filter(|&p| keys[p] == k).collect();
    assert!(own.len() > 200, "footprint of {} pixels", own.len());
    (proj, rot, shape, k, own)
}

fn frame(n: usize, bg: u8, spots: &[(usize, u8)]) -> Vec<u8> {
    let mut rgb = vec![bg; n * 3];
    for &(p, z) in spots {
        rgb[3 * p..3 * p + 3].fill(z);
    }
    rgb
}

/// A lamp smaller than the map pixel, clipped in every frame: the value is a lower bound of the
/// footprint's mean (its clipped pixel counted at its clipped value), not f⁻¹(255)/t, which
/// bounds only that one pixel (it made interior's lamps 16× too bright, irradiance max 1344 %).
#[test]
fn a_clipped_lamp_smaller_than_the_footprint_gives_a_lower_bound_of_its_mean() {
    let (proj, rot, shape, k, own) = setup();
    let n = 96 * 72;
    let rgb = frame(n, 10, &[(own[own.len() / 2], 255)]);
    let mut acc = Accumulator::new(shape, 1);
    acc.add(
        &proj,
        FrameRef {
            rgb: &rgb,
            rotation: rot,
            exposure: 1.0,
        },
    );
    let (map, cov, st) = acc.finish(false);
    assert_eq!(cov.data()[k][2], 1.0, "saturated in every frame");
    assert!(st.saturated_only >= 1);
    let r = Response::linear();
    let m = own.len() as f64;
    // The footprint's mean with the clipped pixel at f⁻¹(255): the tightest bound the frame gives.
    let bound = ((m - 1.0) * r.inv(1, 10) as f64 + r.inv(1, 255) as f64) / m;
    let got = map.data()[k][1] as f64;
    assert!(
        (got / bound - 1.0).abs() < 1e-4,
        "lower bound {got}, footprint mean with the clip at 255: {bound} (f⁻¹(255) = {})",
        r.inv(1, 255)
    );
}

/// Registration jitter moves a small lamp's core in and out of a footprint between frames. The
/// footprint's weight must not grow with the core's presence (Σw did: the core's pixels are well
/// exposed, the dark rest is not), or frames that hold the core outweigh those that do not and
/// the lamp's map pixel comes out too bright (interior: a lamp's neighbour 6× its truth).
#[test]
fn a_footprint_holding_a_lamp_core_does_not_outweigh_one_without() {
    let (proj, rot, shape, k, own) = setup();
    let n = 96 * 72;
    let core: Vec<(usize, u8)> = own
        .iter()
        .step_by(own.len() / 10)
        .map(|&p| (p, 200))
        .collect();
    let with = frame(n, 3, &core);
    let without = frame(n, 3, &[]);
    let mut acc = Accumulator::new(shape, 1);
    for rgb in [&with, &without] {
        acc.add(
            &proj,
            FrameRef {
                rgb,
                rotation: rot,
                exposure: 1.0,
            },
        );
    }
    let (map, _, _) = acc.finish(false);
    // The two frames are equally good observations of the footprint: the mean of their means.
    let r = Response::linear();
    let (_, vig) = proj.tables();
    let mean = |rgb: &[u8]| -> f64 {
        own.iter()
            .map(|&p| r.inv(1, rgb[3 * p + 1]) as f64 / vig[p] as f64)
            .sum::<f64>()
            / own.len() as f64
    };
    let want = 0.5 * (mean(&with) + mean(&without));
    let got = map.data()[k][1] as f64;
    assert!(
        (got / want - 1.0).abs() < 0.03,
        "merged {got}, mean of the two footprint means {want} (ratio {:.3})",
        got / want
    );
}

/// A dim room with a lamp 0.6° across (a few camera pixels) at 3·10⁴: the sweep must notice it
/// clips (a meter on every third pixel did not) and go down to the camera's shortest exposure,
/// where it is unclipped, so that no map pixel is a lower bound and the lamp keeps its energy.
#[test]
fn the_sweep_finds_a_lamp_a_few_pixels_wide_and_unclips_it() {
    let lamp = DVec3::new(0.6, -0.5, 0.62).normalize();
    let gt = EnvMap::from_fn(MapShape::equirect(1024), |d| {
        if d.dot(lamp) > 0.3f64.to_radians().cos() {
            [3e4; 3]
        } else {
            [0.02 + 0.01 * d.z as f32; 3]
        }
    });
    let cfg = SimConfig {
        width: 256,
        height: 192,
        fps: 4.0,
        drift_deg: 0.0,
        calibration_error_deg: 0.0,
        imu_noise_deg: 0.0,
        ..SimConfig::default()
    };
    let scan = simulate(&gt, &cfg, &|_, _| {});
    let t_min = scan
        .truth
        .exposures
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert_eq!(
        t_min, cfg.min_exposure_s,
        "the sweep reaches the shortest exposure"
    );
    // At 10⁻⁴ the lamp is 3 (exposure units), below saturation (≈ 8.5).
    let shape = MapShape::angular(64);
    let mut o = envlight_capture::pipeline::CaptureOptions::new(shape);
    o.drift = false;
    let out = envlight_capture::pipeline::capture(
        &scan.manifest,
        &scan.truth.response.inverse(),
        &|i| Ok(scan.frames[i].clone()),
        &o,
        &|| false,
        &|_, _, _| {},
    )
    .unwrap();
    assert_eq!(out.stats.saturated_only, 0, "{:?}", out.stats);
    let truth = gt.resample(
        shape,
        None,
        envlight_core::Frame::Z_UP,
        envlight_core::Frame::Z_UP,
    );
    let (_, e0) = envlight_capture::eval::light_near(&truth, lamp, 5.0);
    let (_, e1) = envlight_capture::eval::light_near(&out.map, lamp, 5.0);
    assert!(
        (e1 / e0 - 1.0).abs() < 0.05,
        "lamp energy ratio {}",
        e1 / e0
    );
}
