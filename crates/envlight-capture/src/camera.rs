//! Pinhole camera with Brown radial distortion and radial vignetting (see [`crate::manifest`]).
//!
//! Pixel (i, j) has its centre at (i + ½, j + ½). Camera frame: +x right, +y down, +z forward.

use crate::manifest::Intrinsics;
use glam::DVec3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub intr: Intrinsics,
}

impl Camera {
    pub fn new(width: u32, height: u32, intr: Intrinsics) -> Camera {
        Camera {
            width,
            height,
            intr,
        }
    }

    /// A centred, undistorted camera with horizontal field of view `hfov_deg`.
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64) -> Camera {
        let f = 0.5 * width as f64 / (0.5 * hfov_deg.to_radians()).tan();
        Camera::new(
            width,
            height,
            Intrinsics {
                fx: f,
                fy: f,
                cx: 0.5 * width as f64,
                cy: 0.5 * height as f64,
                k1: 0.0,
                k2: 0.0,
                vignetting: [0.0, 0.0],
            },
        )
    }

    fn distort_factor(&self, r2: f64) -> f64 {
        1.0 + self.intr.k1 * r2 + self.intr.k2 * r2 * r2
    }

    /// Pixel coordinates of a camera-frame direction; `None` behind the camera, outside the image,
    /// or where the distortion polynomial folds back (it is only a model inside its monotone range).
    pub fn project(&self, d: DVec3) -> Option<(f64, f64)> {
        if d.z <= 1e-9 {
            return None;
        }
        let (xn, yn) = (d.x / d.z, d.y / d.z);
        let r2 = xn * xn + yn * yn;
        // d(r·D(r))/dr = 1 + 3 k1 r² + 5 k2 r⁴ must stay positive.
        if 1.0 + 3.0 * self.intr.k1 * r2 + 5.0 * self.intr.k2 * r2 * r2 <= 0.0 {
            return None;
        }
        let f = self.distort_factor(r2);
        let u = self.intr.fx * xn * f + self.intr.cx;
        let v = self.intr.fy * yn * f + self.intr.cy;
        if u < 0.0 || v < 0.0 || u >= self.width as f64 || v >= self.height as f64 {
            return None;
        }
        Some((u, v))
    }

    /// Undistorted normalised coordinates of pixel position (u, v) (Newton on the radius).
    pub fn undistort(&self, u: f64, v: f64) -> (f64, f64) {
        let xd = (u - self.intr.cx) / self.intr.fx;
        let yd = (v - self.intr.cy) / self.intr.fy;
        let rd = (xd * xd + yd * yd).sqrt();
        if rd < 1e-12 {
            return (xd, yd);
        }
        let mut r = rd;
        for _ in 0..20 {
            let r2 = r * r;
            let g = r * self.distort_factor(r2) - rd;
            let dg = 1.0 + 3.0 * self.intr.k1 * r2 + 5.0 * self.intr.k2 * r2 * r2;
            let step = g / dg.max(1e-6);
            r -= step;
            if step.abs() < 1e-14 {
                break;
            }
        }
        (xd * r / rd, yd * r / rd)
    }

    /// Unit camera-frame ray through pixel position (u, v).
    pub fn unproject(&self, u: f64, v: f64) -> DVec3 {
        let (x, y) = self.undistort(u, v);
        DVec3::new(x, y, 1.0).normalize()
    }

    /// Fraction of light reaching the sensor at undistorted normalised coordinates (x, y).
    pub fn vignette(&self, x: f64, y: f64) -> f64 {
        let r2 = x * x + y * y;
        let [a, b] = self.intr.vignetting;
        (1.0 + a * r2 + b * r2 * r2).clamp(0.05, 1.5)
    }

    /// Per-pixel unit rays (camera frame) and vignetting, row-major; built once per capture.
    pub fn ray_table(&self) -> (Vec<[f32; 3]>, Vec<f32>) {
        let n = (self.width * self.height) as usize;
        let mut rays = Vec::with_capacity(n);
        let mut vig = Vec::with_capacity(n);
        for j in 0..self.height {
            for i in 0..self.width {
                let (x, y) = self.undistort(i as f64 + 0.5, j as f64 + 0.5);
                let d = DVec3::new(x, y, 1.0).normalize();
                rays.push([d.x as f32, d.y as f32, d.z as f32]);
                vig.push(self.vignette(x, y) as f32);
            }
        }
        (rays, vig)
    }

    /// Half-angle (radians) of a cone around +z holding every pixel's ray.
    pub fn half_angle(&self) -> f64 {
        let (w, h) = (self.width as f64, self.height as f64);
        [
            (0.0, 0.0),
            (w, 0.0),
            (0.0, h),
            (w, h),
            (0.5 * w, 0.0),
            (0.0, 0.5 * h),
        ]
        .iter()
        .map(|&(u, v)| self.unproject(u, v).z.clamp(-1.0, 1.0).acos())
        .fold(0.0, f64::max)
    }

    /// Angle subtended by one pixel at the image centre (radians).
    pub fn pixel_angle(&self) -> f64 {
        1.0 / self.intr.fx.max(self.intr.fy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_unproject_round_trip_with_distortion() {
        let mut cam = Camera::from_hfov(640, 360, 65.0);
        cam.intr.k1 = -0.08;
        cam.intr.k2 = 0.02;
        for &(u, v) in &[(0.5, 0.5), (320.0, 180.0), (639.5, 359.5), (100.25, 300.75)] {
            let d = cam.unproject(u, v);
            let (u2, v2) = cam.project(d).unwrap();
            assert!(
                (u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9,
                "{u},{v} → {u2},{v2}"
            );
        }
        assert!(cam.project(DVec3::new(0.0, 0.0, -1.0)).is_none());
    }
}
