//! A phone-scan simulator (for tests, demos and the evaluation of §3.1).
//!
//! It renders what a phone records while a person turns around for ~50 s: a continuous yaw sweep
//! at several pitches that covers the sphere, a pinhole camera with radial distortion and
//! vignetting, auto-exposure that follows the scene's log-average with a first-order lag, an
//! adaptive exposure sweep (while the view still clips, the next frames of a 5-frame cycle are
//! taken 4, 8 and 12 EV darker and then at the camera's shortest exposure, 16 EV darker or more —
//! what our app does
//! where manual exposure exists; clipping is judged on every pixel, as the app sees its frame's
//! histogram, so a lamp a few pixels wide counts; between rungs the frames cycle through 0, +2, 0,
//! −2 EV around auto-exposure, so every direction is seen at several exposures and the scan
//! calibrates its own response even where the room has one brightness),
//! a non-linear response per channel, shot and read noise, 8-bit quantisation, and an orientation
//! track from a gyro with a random-walk bias (a few degrees of drift over the scan), white noise and
//! a constant camera-to-IMU calibration error. Everything is seeded.
//!
//! Units: the ground truth's radiance; sensor exposure X = L·t·g·V with sensitivity 1 (so the
//! scene's radiance is what a merge with the true response returns); exposure times in
//! (simulated) seconds.

use crate::camera::Camera;
use crate::manifest::{Intrinsics, Manifest, ManifestFrame, Quat, FORMAT};
use crate::response::Response;
use envlight_core::EnvMap;
use glam::{DQuat, DVec3, Vec3};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SimConfig {
    pub width: u32,
    pub height: u32,
    pub hfov_deg: f64,
    pub k1: f64,
    pub k2: f64,
    pub vignetting: [f64; 2],
    pub duration_s: f64,
    pub fps: f64,
    /// Pitch of each yaw sweep, degrees, in scan order.
    pub rows_deg: Vec<f64>,
    /// Injected gyro drift: the bias's magnitude is chosen to give about this much by the end.
    pub drift_deg: f64,
    /// Constant camera-to-IMU misalignment, degrees.
    pub calibration_error_deg: f64,
    /// White orientation noise per frame, degrees.
    pub imu_noise_deg: f64,
    /// Auto-exposure time constant, seconds.
    pub ae_lag_s: f64,
    /// EV steps of the adaptive sweep (empty: plain auto-exposure).
    pub sweep_ev: Vec<f64>,
    /// Electrons per unit of sensor exposure (shot noise) and read noise in exposure units.
    pub electrons_per_unit: f64,
    pub read_noise: f64,
    /// Shortest exposure at base gain. The default 10⁻⁴ is a phone's 1/10000 s at ISO 50 when
    /// `max_exposure_s × max_gain` = 8 is its 1/8 s at ISO 3200 (16.3 EV between them).
    pub min_exposure_s: f64,
    pub max_exposure_s: f64,
    pub max_gain: f64,
    pub seed: u64,
    /// The sweep's last rung is `min_exposure_s` where that is darker than its EV: the phone's
    /// shortest exposure unclips most lamps.
    #[serde(default = "yes")]
    pub sweep_to_min: bool,
    /// Where the static bracket is aimed.
    #[serde(default)]
    pub bracket_view: BracketView,
    /// EV offsets from auto-exposure that frames not on a sweep rung cycle through (only with the
    /// sweep, i.e. where the app sets the exposure): a scene of one brightness seen at one
    /// exposure links no response levels, so self-calibration needs each direction at several
    /// exposures. Empty: auto-exposure between the sweep's rungs.
    #[serde(default = "calibration_cycle")]
    pub cycle_ev: Vec<f64>,
}

fn calibration_cycle() -> Vec<f64> {
    vec![0.0, 2.0, 0.0, -2.0]
}

fn yes() -> bool {
    true
}

/// Where the user points the phone for the static bracket.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BracketView {
    /// The brightest of 36 views (lights, a window: the bracket sees a wide range).
    #[default]
    Brightest,
    /// The flattest of them (lowest spread of log-luminance: a blank wall), a deliberately poor
    /// bracket that sees little of the range.
    Flattest,
}

impl SimConfig {
    /// A scan with small overlaps (for drift-correction tests): 320×240 at 55° hfov (41° vertical),
    /// three rows 36° apart (thin overlap strips between rows) and consecutive frames about 20°
    /// apart in yaw, 54 frames over 45 s, 6° of drift.
    pub fn small_overlap() -> SimConfig {
        SimConfig {
            width: 320,
            height: 240,
            hfov_deg: 55.0,
            duration_s: 45.0,
            fps: 1.2,
            rows_deg: vec![-18.0, 18.0, 54.0],
            drift_deg: 6.0,
            ..SimConfig::default()
        }
    }
}

impl Default for SimConfig {
    fn default() -> SimConfig {
        SimConfig {
            width: 640,
            height: 480,
            hfov_deg: 65.0,
            k1: -0.06,
            k2: 0.01,
            vignetting: [-0.30, 0.05],
            duration_s: 52.0,
            fps: 8.0,
            rows_deg: vec![-15.0, -45.0, -75.0, 15.0, 45.0, 75.0],
            drift_deg: 6.0,
            calibration_error_deg: 0.1,
            imu_noise_deg: 0.02,
            ae_lag_s: 0.25,
            sweep_ev: vec![-4.0, -8.0, -12.0, -16.0],
            electrons_per_unit: 3000.0,
            read_noise: 0.002,
            min_exposure_s: 1e-4,
            max_exposure_s: 1.0,
            max_gain: 8.0,
            seed: 1,
            sweep_to_min: true,
            bracket_view: BracketView::Brightest,
            cycle_ev: calibration_cycle(),
        }
    }
}

/// The simulator's per-channel response z = 255·g(X/X_sat), g(y) = ((1+σ)y/(y+σ))^(1/γ), with X_sat
/// chosen so that f⁻¹(128) = 1 (Robertson's normalisation, so calibrated curves are comparable).
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct TrueResponse {
    pub gamma: [f64; 3],
    pub sigma: [f64; 3],
}

impl Default for TrueResponse {
    fn default() -> TrueResponse {
        TrueResponse {
            gamma: [2.0, 2.2, 2.45],
            sigma: [0.6, 0.9, 1.3],
        }
    }
}

impl TrueResponse {
    fn ginv(&self, c: usize, q: f64) -> f64 {
        let p = q.powf(self.gamma[c]);
        self.sigma[c] * p / (1.0 + self.sigma[c] - p)
    }
    pub fn x_sat(&self, c: usize) -> f64 {
        1.0 / self.ginv(c, 128.0 / 255.0)
    }
    /// Continuous level 255·g(X/X_sat) (not yet quantised).
    pub fn level(&self, c: usize, x: f64) -> f64 {
        let y = (x / self.x_sat(c)).clamp(0.0, 1.0);
        let s = self.sigma[c];
        255.0 * ((1.0 + s) * y / (y + s)).powf(1.0 / self.gamma[c])
    }
    /// The inverse response an 8-bit camera really has: the mean sensor exposure over each level's
    /// quantisation interval (uniform in level), not the value at the level's centre — f⁻¹ is
    /// convex, so at dark levels the two differ by several per cent (Jensen), and Robertson's
    /// estimate is such a bin mean too.
    pub fn inverse(&self) -> Response {
        Response::from_fn("simulator", |c, z| {
            let (lo, hi) = ((z as f64 - 0.5).max(0.0), (z as f64 + 0.5).min(255.0));
            let n = 64;
            (0..n)
                .map(|k| {
                    let q = lo + (hi - lo) * (k as f64 + 0.5) / n as f64;
                    self.x_sat(c) * self.ginv(c, q / 255.0)
                })
                .sum::<f64>()
                / n as f64
        })
    }
}

/// What the simulator knows and the phone does not.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Truth {
    pub config: SimConfig,
    pub response: TrueResponse,
    /// True camera → world orientations per frame.
    pub orientations: Vec<Quat>,
    /// True effective exposures (t·g) per frame.
    pub exposures: Vec<f64>,
    /// Angle between the reported and the true orientation per frame, degrees.
    pub imu_error_deg: Vec<f64>,
}

/// A simulated scan held in memory: the manifest a phone would write, its frames, a static bracket
/// for calibration, and the truth.
pub struct Scan {
    pub manifest: Manifest,
    pub frames: Vec<Vec<u8>>,
    pub bracket: Manifest,
    pub bracket_frames: Vec<Vec<u8>>,
    pub truth: Truth,
}

impl Scan {
    /// Robertson calibration from the scan's own bracket (what `envlight calibrate` does on disk).
    pub fn calibrate(&self) -> crate::Result<crate::response::Calibration> {
        let [w, h] = self.manifest.image_size;
        let bracket: Vec<crate::response::BracketImage> = self
            .bracket_frames
            .iter()
            .zip(&self.bracket.frames)
            .map(|(rgb, f)| crate::response::BracketImage {
                rgb,
                exposure: f.exposure().expect("simulated brackets have exposures"),
            })
            .collect();
        crate::response::calibrate(&bracket, (w * h) as usize, 20_000, 1e-7, 1000)
    }

    pub fn camera(&self) -> Camera {
        let [w, h] = self.manifest.image_size;
        Camera::new(w, h, self.manifest.intrinsics)
    }
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// True camera → world orientation at time `t`: yaw about +z, pitch (positive looks up), a small
/// hand roll and tremor. The camera looks along world +x at yaw = pitch = 0 with image-down = −z.
pub fn true_orientation(cfg: &SimConfig, t: f64) -> DQuat {
    let rows = cfg.rows_deg.len().max(1) as f64;
    let s = (t / cfg.duration_s).clamp(0.0, 1.0) * rows;
    let row = (s.floor() as usize).min(cfg.rows_deg.len() - 1);
    let frac = s - row as f64;
    let next = (row + 1).min(cfg.rows_deg.len() - 1);
    // Tilt to the next row during the last 12 % of each turn.
    let pitch = cfg.rows_deg[row]
        + (cfg.rows_deg[next] - cfg.rows_deg[row]) * smoothstep((frac - 0.88) / 0.12);
    let yaw = 360.0 * s;
    let roll = 2.0 * (0.7 * t).sin() + 0.4 * (3.1 * t).sin();
    let pitch = pitch + 0.5 * (1.3 * t).sin();
    // Base: camera (x right, y down, z forward) → world with forward = +x, right = −y, down = −z.
    let base = DQuat::from_mat3(&glam::DMat3::from_cols(
        DVec3::new(0.0, -1.0, 0.0),
        DVec3::new(0.0, 0.0, -1.0),
        DVec3::new(1.0, 0.0, 0.0),
    ));
    let q_yaw = DQuat::from_rotation_z(yaw.to_radians());
    // Pitch up about the camera's right axis (camera +x) is a rotation of −pitch about it.
    let q_pitch = DQuat::from_rotation_x(-pitch.to_radians());
    let q_roll = DQuat::from_rotation_z(roll.to_radians());
    (q_yaw * base * q_pitch * q_roll).normalize()
}

/// Map view for rendering: bilinear radiance in a world direction.
fn radiance(gt: &EnvMap, d: Vec3) -> [f32; 3] {
    gt.sample(DVec3::new(d.x as f64, d.y as f64, d.z as f64))
}

struct Meter {
    log_avg: f64,
    /// Standard deviation of ln Y over the view (its contrast).
    log_sd: f64,
}

fn meter(
    gt: &EnvMap,
    cam: &Camera,
    rays: &[[f32; 3]],
    vig: &[f32],
    q: DQuat,
    step: usize,
) -> Meter {
    let rot = glam::Mat3::from_quat(q.as_quat());
    let (w, h) = (cam.width as usize, cam.height as usize);
    let (mut sum, mut sum2, mut n) = (0.0, 0.0, 0.0);
    for j in (step / 2..h).step_by(step) {
        for i in (step / 2..w).step_by(step) {
            let p = j * w + i;
            let l = radiance(gt, rot * Vec3::from_array(rays[p]));
            let y = envlight_core::envmap::luminance(l) as f64 * vig[p] as f64;
            sum += (y + 1e-4).ln();
            sum2 += (y + 1e-4).ln().powi(2);
            n += 1.0;
        }
    }
    Meter {
        log_avg: (sum / n).exp(),
        log_sd: (sum2 / n - (sum / n) * (sum / n)).max(0.0).sqrt(),
    }
}

/// The largest sensor exposure per unit time over every pixel of the view, relative to
/// saturation: max over pixels and channels of L·V / X_sat (noise-free). The view clips at
/// exposure t when this × t > 1. Every pixel, not a subsample: a lamp a few pixels wide clips a
/// frame as surely as a window does (a subsampled meter missed interior's lamps entirely).
fn clip_peak(gt: &EnvMap, rays: &[[f32; 3]], vig: &[f32], resp: &TrueResponse, q: DQuat) -> f64 {
    let rot = glam::Mat3::from_quat(q.as_quat());
    let inv_sat: [f64; 3] = std::array::from_fn(|c| 1.0 / resp.x_sat(c));
    let mut peak = 0.0f64;
    for (ray, &v) in rays.iter().zip(vig) {
        let l = radiance(gt, rot * Vec3::from_array(*ray));
        for c in 0..3 {
            peak = peak.max(l[c] as f64 * v as f64 * inv_sat[c]);
        }
    }
    peak
}

/// Render one frame's 8-bit values (true orientation and intrinsics, exposure t·g, noise seeded).
#[allow(clippy::too_many_arguments)]
fn render_frame(
    gt: &EnvMap,
    cam: &Camera,
    rays: &[[f32; 3]],
    vig: &[f32],
    resp: &TrueResponse,
    cfg: &SimConfig,
    q: DQuat,
    exposure: f64,
    gain: f64,
    seed: u64,
) -> Vec<u8> {
    let rot = glam::Mat3::from_quat(q.as_quat());
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let n = (cam.width * cam.height) as usize;
    let mut out = vec![0u8; n * 3];
    let shot = gain / cfg.electrons_per_unit;
    let read = cfg.read_noise * gain;
    for p in 0..n {
        let l = radiance(gt, rot * Vec3::from_array(rays[p]));
        for c in 0..3 {
            let x = l[c] as f64 * exposure * vig[p] as f64;
            let sd = (shot * x + read * read).sqrt();
            let g: f64 = StandardNormal.sample(&mut rng);
            let xn = (x + sd * g).max(0.0);
            // Dithered rounding is what a real ADC + ISP pipeline gives on average.
            let z = resp.level(c, xn).round().clamp(0.0, 255.0);
            out[p * 3 + c] = z as u8;
        }
    }
    out
}

fn gauss3(rng: &mut Pcg64Mcg) -> DVec3 {
    let mut g = || -> f64 { StandardNormal.sample(rng) };
    DVec3::new(g(), g(), g())
}

fn random_unit(rng: &mut Pcg64Mcg) -> DVec3 {
    loop {
        let v = DVec3::new(
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
        );
        if v.length_squared() > 1e-6 {
            return v.normalize();
        }
    }
}

/// Simulate a scan of `gt`. `progress` is called with the number of frames rendered.
pub fn simulate(gt: &EnvMap, cfg: &SimConfig, progress: &(dyn Fn(usize, usize) + Sync)) -> Scan {
    let resp = TrueResponse::default();
    let intr = Intrinsics {
        k1: cfg.k1,
        k2: cfg.k2,
        vignetting: cfg.vignetting,
        ..Camera::from_hfov(cfg.width, cfg.height, cfg.hfov_deg).intr
    };
    let cam = Camera::new(cfg.width, cfg.height, intr);
    let (rays, vig) = cam.ray_table();
    let frames_n = ((cfg.duration_s * cfg.fps).round() as usize).max(2);
    let dt = cfg.duration_s / (frames_n - 1) as f64;
    let mut rng = Pcg64Mcg::seed_from_u64(cfg.seed);

    // Orientation track: true, and the gyro-integrated one with a random-walk bias. A body-frame
    // bias partly averages out while the phone turns, so the bias track is scaled to give
    // `drift_deg` as the largest error over the scan.
    let mut bias = random_unit(&mut rng);
    let mut biases = Vec::with_capacity(frames_n);
    for _ in 0..frames_n {
        biases.push(bias);
        bias += gauss3(&mut rng) * (0.5 * (dt / cfg.duration_s).sqrt());
    }
    let calib = crate::exp_so3(random_unit(&mut rng) * cfg.calibration_error_deg.to_radians());
    let q_true: Vec<DQuat> = (0..frames_n)
        .map(|k| true_orientation(cfg, k as f64 * dt))
        .collect();
    let integrate = |scale: f64| -> Vec<DQuat> {
        let mut q_imu: Vec<DQuat> = vec![q_true[0]];
        for k in 1..frames_n {
            // Body-frame increment from the gyro = true increment + bias·dt.
            let inc = q_true[k - 1].inverse() * q_true[k];
            let (axis, ang) = inc.to_axis_angle();
            let gyro = axis * ang + biases[k - 1] * (scale * dt);
            q_imu.push((q_imu[k - 1] * crate::exp_so3(gyro)).normalize());
        }
        q_imu
    };
    let worst = |q: &[DQuat]| {
        q.iter()
            .zip(&q_true)
            .map(|(a, b)| a.angle_between(*b))
            .fold(0.0, f64::max)
    };
    let unit = worst(&integrate(1e-3)).max(1e-12) / 1e-3;
    let q_imu = integrate(cfg.drift_deg.to_radians() / unit);
    let reported: Vec<DQuat> = q_imu
        .iter()
        .map(|&q| {
            let noise = crate::exp_so3(gauss3(&mut rng) * cfg.imu_noise_deg.to_radians());
            (q * calib * noise).normalize()
        })
        .collect();

    // Auto-exposure with lag, plus the adaptive sweep.
    let alpha = 1.0 - (-dt / cfg.ae_lag_s.max(1e-6)).exp();
    let (t_min, t_max) = (cfg.min_exposure_s, cfg.max_exposure_s * cfg.max_gain);
    let mut log_t = f64::NAN;
    let mut exposures = Vec::with_capacity(frames_n);
    // Whether each frame's view clips, per exposure (full resolution; only needed for the sweep).
    let peak_of = |k: usize| clip_peak(gt, &rays, &vig, &resp, q_true[k]);
    let peaks: Vec<f64> = if cfg.sweep_ev.is_empty() {
        Vec::new()
    } else {
        #[cfg(feature = "parallel")]
        {
            use rayon::prelude::*;
            (0..frames_n).into_par_iter().map(peak_of).collect()
        }
        #[cfg(not(feature = "parallel"))]
        (0..frames_n).map(peak_of).collect()
    };
    // The sweep's rung: 0 is auto-exposure, r ≥ 1 is `sweep_ev[r − 1]` (the last one at the
    // camera's shortest exposure with `sweep_to_min`). While the frame just taken clips, the next
    // goes one rung darker; once one does not, the next is auto-exposure again (no frames are
    // spent on rungs the view does not need: at a low frame rate every direction is seen by few
    // frames).
    let rungs = cfg.sweep_ev.len();
    let cycle: &[f64] = if rungs > 0 { &cfg.cycle_ev } else { &[] };
    let mut rung = 0usize;
    let mut cycled = 0usize;
    for (k, &q) in q_true.iter().enumerate() {
        let m0 = meter(gt, &cam, &rays, &vig, q, 8);
        let target = (0.6 / m0.log_avg).clamp(t_min, t_max).ln();
        log_t = if log_t.is_nan() {
            target
        } else {
            log_t + alpha * (target - log_t)
        };
        let t_ae = log_t.exp();
        let ev = match rung {
            0 if cycle.is_empty() => 0.0,
            0 => {
                cycled += 1;
                cycle[(cycled - 1) % cycle.len()]
            }
            r if cfg.sweep_to_min && r == rungs => cfg.sweep_ev[r - 1].min((t_min / t_ae).log2()),
            r => cfg.sweep_ev[r - 1],
        };
        let t = (t_ae * 2f64.powf(ev)).clamp(t_min, t_max);
        exposures.push(t);
        let clips = rungs > 0 && peaks[k] * t > 1.0;
        rung = if clips && rung < rungs && t > t_min {
            rung + 1
        } else {
            0
        };
    }
    let split = |e: f64| -> (f64, f64) {
        if e <= cfg.max_exposure_s {
            (e, 1.0)
        } else {
            (cfg.max_exposure_s, e / cfg.max_exposure_s)
        }
    };

    let render = |k: usize| -> Vec<u8> {
        let (t, g) = split(exposures[k]);
        let img = render_frame(
            gt,
            &cam,
            &rays,
            &vig,
            &resp,
            cfg,
            q_true[k],
            t * g,
            g,
            cfg.seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(k as u64 + 1)),
        );
        progress(k, frames_n);
        img
    };
    #[cfg(feature = "parallel")]
    let frames: Vec<Vec<u8>> = {
        use rayon::prelude::*;
        (0..frames_n).into_par_iter().map(render).collect()
    };
    #[cfg(not(feature = "parallel"))]
    let frames: Vec<Vec<u8>> = (0..frames_n).map(render).collect();

    let frame_meta = |k: usize, q: DQuat, e: f64, dir: &str, ext: &str| {
        let (t, g) = split(e);
        ManifestFrame {
            file: format!("{dir}/{k:06}.{ext}"),
            timestamp: k as f64 * dt,
            orientation: Quat::from_dquat(q),
            exposure_s: Some(t),
            gain: Some(g),
        }
    };
    let manifest = Manifest {
        format: FORMAT.into(),
        version: 1,
        image_size: [cfg.width, cfg.height],
        intrinsics: intr,
        response: "response.json".into(),
        frames: (0..frames_n)
            .map(|k| frame_meta(k, reported[k], exposures[k], "frames", "png"))
            .collect(),
    };

    // A static bracket (tripod-like: one view, 11 exposures) for Robertson calibration.
    // The user points the phone at the brightest part of the room (lights, a window): among a ring
    // of views, the one with the highest log-average radiance gives the bracket its range.
    let base = true_orientation(cfg, 0.0);
    let (q_b, m) = (0..36)
        .map(|k| {
            let yaw = DQuat::from_rotation_z((30.0 * (k % 12) as f64).to_radians());
            let pitch = DQuat::from_rotation_x((-30.0 * ((k / 12) as f64 - 1.0)).to_radians());
            let q = (yaw * base * pitch).normalize();
            (q, meter(gt, &cam, &rays, &vig, q, 8))
        })
        .max_by(|a, b| match cfg.bracket_view {
            BracketView::Brightest => a.1.log_avg.total_cmp(&b.1.log_avg),
            BracketView::Flattest => b.1.log_sd.total_cmp(&a.1.log_sd),
        })
        .expect("36 views");
    // Eleven exposures, 2⁻⁷…2³ × auto-exposure, at base gain (calibrate at base ISO: gain noise
    // biases Robertson's estimate); the phone is on a support, so long exposures are fine.
    let t0 = 0.6 / m.log_avg;
    let bracket_exp: Vec<f64> = (-7..=3)
        .map(|e| (t0 * 2f64.powi(e)).clamp(t_min, 30.0))
        .collect();
    let bracket_frames: Vec<Vec<u8>> = bracket_exp
        .iter()
        .enumerate()
        .map(|(i, &e)| {
            render_frame(
                gt,
                &cam,
                &rays,
                &vig,
                &resp,
                cfg,
                q_b,
                e,
                1.0,
                cfg.seed.wrapping_add(0xB0_0000 + i as u64),
            )
        })
        .collect();
    let bracket = Manifest {
        frames: bracket_exp
            .iter()
            .enumerate()
            .map(|(i, &e)| ManifestFrame {
                gain: Some(1.0),
                exposure_s: Some(e),
                ..frame_meta(i, q_b, e, "frames", "png")
            })
            .collect(),
        response: "linear".into(),
        ..manifest.clone()
    };
    let imu_error_deg = reported
        .iter()
        .zip(&q_true)
        .map(|(a, b)| a.angle_between(*b).to_degrees())
        .collect();
    Scan {
        manifest,
        frames,
        bracket,
        bracket_frames,
        truth: Truth {
            config: cfg.clone(),
            response: resp,
            orientations: q_true.iter().map(|&q| Quat::from_dquat(q)).collect(),
            exposures,
            imu_error_deg,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use envlight_core::MapShape;

    /// A room of one brightness: auto-exposure settles on one time, so only the app's cycle gives
    /// the scan exposures 4× apart (self-calibration links levels through them); plain auto-exposure
    /// stays within its settling lag.
    #[test]
    fn frames_between_sweep_rungs_cycle_through_the_calibration_offsets() {
        let gt = EnvMap::constant(MapShape::angular(32), [0.3; 3]);
        let cfg = SimConfig {
            width: 48,
            height: 36,
            duration_s: 4.0,
            fps: 4.0,
            ..SimConfig::default()
        };
        let spread = |cfg: &SimConfig| {
            let scan = simulate(&gt, cfg, &|_, _| {});
            let e: Vec<f64> = scan
                .manifest
                .frames
                .iter()
                .skip(4)
                .map(|f| f.exposure().expect("the simulator records exposures"))
                .collect();
            let (lo, hi) = e
                .iter()
                .fold((f64::MAX, 0.0f64), |(a, b), &t| (a.min(t), b.max(t)));
            (hi / lo).log2()
        };
        let with = spread(&cfg);
        assert!((with - 4.0).abs() < 0.2, "cycle spread {with} EV");
        let mut plain = cfg.clone();
        plain.cycle_ev.clear();
        let without = spread(&plain);
        assert!(without < 0.2, "auto-exposure alone spread {without} EV");
    }
}
