//! The capture merge of paper §3.1 on the GPU: each frame's projection and Robertson accumulation
//! (Σ w·t·f⁻¹(z), Σ w·t² per channel) as one compute dispatch over the map (see
//! `shaders/merge.wgsl`), with the CPU merge's footprint rule, into three Rgba32Float storage planes
//! laid out as [`envlight_capture::merge`]'s. Frames stream: [`GpuMerge::add`] uploads and
//! submits without waiting, so a phone can merge while it scans; [`GpuMerge::read`] returns an
//! [`Accumulator`] that finishes exactly like the CPU's (radiance, coverage, statistics).
//!
//! Limits: angular maps only (the CPU's fast index path is the one ported), and compute shaders
//! (not WebGL2; the web app's fallback there is the CPU merge in a worker).

use crate::context::GpuContext;
use crate::GpuError;
use envlight_capture::merge::{FrameRef, Projector};
use envlight_capture::Accumulator;
use envlight_core::{Layout, MapShape};
use glam::{DVec3, Mat3};
use std::ops::Deref;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

const SHADER: &str = include_str!("shaders/merge.wgsl");

/// The WGSL source of the merge pass.
pub fn merge_shader() -> &'static str {
    SHADER
}

/// Largest search radius (camera pixels) around a map pixel's projection.
const MAX_RADIUS: f32 = 256.0;

/// A GPU merge in progress, on a context held by `C` (`&GpuContext`, `Rc<GpuContext>`, …).
pub struct GpuMerge<C: Deref<Target = GpuContext>> {
    ctx: C,
    shape: MapShape,
    cam: envlight_capture::Camera,
    top: [f32; 3],
    px_per_rad: f32,
    half_angle: f32,
    frame_words: usize,
    pipeline: wgpu::ComputePipeline,
    bind: wgpu::BindGroup,
    uniform: wgpu::Buffer,
    rgb: wgpu::Buffer,
    planes: [wgpu::Buffer; 3],
    groups: (u32, u32),
    frames: usize,
}

impl<C: Deref<Target = GpuContext>> GpuMerge<C> {
    /// Sets up a merge into `shape` (angular) for the camera and response of `proj`.
    pub fn new(ctx: C, shape: MapShape, proj: &Projector) -> Result<GpuMerge<C>, GpuError> {
        if shape.layout != Layout::Angular {
            return Err(GpuError::Unsupported(format!(
                "the GPU merge writes angular maps; {} needs the CPU merge",
                shape.layout
            )));
        }
        let limits = ctx.device.limits();
        if !ctx.report.compute || limits.max_storage_buffers_per_shader_stage < 7 {
            return Err(GpuError::Unsupported(format!(
                "{} has no compute shaders with 7 storage buffers (WebGL2?): use the CPU merge",
                ctx.report.chosen.name
            )));
        }
        let cam = proj.camera;
        let (rays, vig) = proj.tables();
        let (response, top) = proj.response();
        let (w, h) = (cam.width as usize, cam.height as usize);
        // Largest pixels-per-radian between neighbouring camera pixels (bounds a footprint's extent
        // in the image from its angular radius).
        let ang = |a: [f32; 3], b: [f32; 3]| {
            let (a, b) = (
                DVec3::new(a[0] as f64, a[1] as f64, a[2] as f64),
                DVec3::new(b[0] as f64, b[1] as f64, b[2] as f64),
            );
            a.angle_between(b)
        };
        let mut ppr = 0.0f64;
        for j in 0..h {
            for i in 0..w {
                let p = j * w + i;
                if i + 1 < w {
                    ppr = ppr.max(1.0 / ang(rays[p], rays[p + 1]).max(1e-9));
                }
                if j + 1 < h {
                    ppr = ppr.max(1.0 / ang(rays[p], rays[p + w]).max(1e-9));
                }
            }
        }
        let ray_data: Vec<[f32; 4]> = rays
            .iter()
            .zip(vig)
            .map(|(r, &v)| [r[0], r[1], r[2], 1.0 / v])
            .collect();
        let inv_w = proj.inverse_weights();
        let resp: Vec<[f32; 4]> = (0..=255u8)
            .map(|z| {
                [
                    response.inv(0, z),
                    response.inv(1, z),
                    response.inv(2, z),
                    inv_w[z as usize],
                ]
            })
            .collect();
        // Map pixels: direction and a footprint radius (0.6 × the widest angle to a neighbour's
        // centre: a corner lies about halfway), or −1 outside the angular disc.
        let (mw, mh) = (shape.width, shape.height);
        let mut pix = vec![[0.0f32, 0.0, 0.0, -1.0]; mw * mh];
        for j in 0..mh {
            for i in 0..mw {
                if !shape.is_valid(i, j) {
                    continue;
                }
                let d = shape.pixel_dir(i, j);
                let mut r = 0.0f64;
                for (di, dj) in [
                    (-1i64, -1i64),
                    (0, -1),
                    (1, -1),
                    (-1, 0),
                    (1, 0),
                    (-1, 1),
                    (0, 1),
                    (1, 1),
                ] {
                    let (ni, nj) = (i as i64 + di, j as i64 + dj);
                    if ni < 0 || nj < 0 || ni >= mw as i64 || nj >= mh as i64 {
                        continue;
                    }
                    r = r.max(d.angle_between(shape.pixel_dir(ni as usize, nj as usize)));
                }
                pix[j * mw + i] = [d.x as f32, d.y as f32, d.z as f32, (0.6 * r) as f32];
            }
        }
        let dev = &ctx.device;
        let storage = |label: &str, bytes: &[u8], extra: wgpu::BufferUsages| {
            let b = dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (bytes.len().max(16) as u64).next_multiple_of(16),
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | extra,
                mapped_at_creation: false,
            });
            ctx.queue.write_buffer(&b, 0, bytes);
            b
        };
        let max = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        let n = mw * mh;
        if (n as u64) * 16 > max || (w * h) as u64 * 16 > max {
            return Err(GpuError::Unsupported(format!(
                "a {mw}×{mh} map or a {w}×{h} camera exceeds {}'s storage buffer limit ({max} bytes)",
                ctx.report.chosen.name
            )));
        }
        let rays_b = storage(
            "envlight rays",
            bytemuck::cast_slice(&ray_data),
            wgpu::BufferUsages::empty(),
        );
        let resp_b = storage(
            "envlight response",
            bytemuck::cast_slice(&resp),
            wgpu::BufferUsages::empty(),
        );
        let pix_b = storage(
            "envlight map pixels",
            bytemuck::cast_slice(&pix),
            wgpu::BufferUsages::empty(),
        );
        let frame_words = (w * h * 3).div_ceil(4);
        let rgb = storage(
            "envlight frame",
            &vec![0u8; frame_words * 4],
            wgpu::BufferUsages::empty(),
        );
        let zeros = vec![0u8; n * 16];
        let planes =
            ["num", "den", "sat"].map(|l| storage(l, &zeros, wgpu::BufferUsages::COPY_SRC));
        let uniform = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("envlight frame params"),
            size: 128,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("envlight merge"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let pipeline = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("envlight merge"),
            layout: None,
            module: &module,
            entry_point: Some("merge"),
            compilation_options: Default::default(),
            cache: None,
        });
        let layout = pipeline.get_bind_group_layout(0);
        let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("envlight merge"),
            layout: &layout,
            entries: &[
                crate::convolve::whole(0, &uniform),
                crate::convolve::whole(1, &rays_b),
                crate::convolve::whole(2, &resp_b),
                crate::convolve::whole(3, &pix_b),
                crate::convolve::whole(4, &rgb),
                crate::convolve::whole(5, &planes[0]),
                crate::convolve::whole(6, &planes[1]),
                crate::convolve::whole(7, &planes[2]),
            ],
        });
        let wgs = (n as u32).div_ceil(64);
        let gx = wgs.min(limits.max_compute_workgroups_per_dimension.max(1));
        let groups = (gx, wgs.div_ceil(gx));
        ctx.check()?;
        Ok(GpuMerge {
            ctx,
            shape,
            cam,
            top,
            px_per_rad: ppr as f32,
            half_angle: cam.half_angle() as f32,
            frame_words,
            pipeline,
            bind,
            uniform,
            rgb,
            planes,
            groups,
            frames: 0,
        })
    }

    /// Frames merged so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Uploads and merges one frame (8-bit RGB, row-major, camera size). Does not wait.
    pub fn add(&mut self, frame: &FrameRef) -> Result<(), GpuError> {
        let (w, h) = (self.cam.width as usize, self.cam.height as usize);
        if frame.rgb.len() != w * h * 3 {
            return Err(GpuError::Invalid(format!(
                "frame has {} bytes, the camera needs {}",
                frame.rgb.len(),
                w * h * 3
            )));
        }
        if !(frame.exposure.is_finite() && frame.exposure > 0.0) {
            return Err(GpuError::Invalid(format!(
                "exposure {} is not a positive number",
                frame.exposure
            )));
        }
        let mut bytes = frame.rgb.to_vec();
        bytes.resize(self.frame_words * 4, 0);
        self.ctx.queue.write_buffer(&self.rgb, 0, &bytes);
        // The CPU merge's rotation: f32 matrix of the f32 quaternion.
        let m = Mat3::from_quat(frame.rotation.as_quat());
        let i = self.cam.intr;
        let mut u = [0u8; 128];
        let mut put = |off: usize, v: &[f32]| {
            u[off..off + 4 * v.len()].copy_from_slice(bytemuck::cast_slice(v));
        };
        put(0, &[m.x_axis.x, m.x_axis.y, m.x_axis.z, 0.0]);
        put(16, &[m.y_axis.x, m.y_axis.y, m.y_axis.z, 0.0]);
        put(32, &[m.z_axis.x, m.z_axis.y, m.z_axis.z, 0.0]);
        put(48, &[i.fx as f32, i.fy as f32, i.cx as f32, i.cy as f32]);
        put(
            64,
            &[
                i.k1 as f32,
                i.k2 as f32,
                frame.exposure as f32,
                self.px_per_rad,
            ],
        );
        put(80, &[self.top[0], self.top[1], self.top[2], 0.0]);
        put(112, &[self.half_angle, MAX_RADIUS, 0.0, 0.0]);
        u[96..112].copy_from_slice(bytemuck::cast_slice(&[
            self.cam.width,
            self.cam.height,
            self.shape.width as u32,
            self.groups.0,
        ]));
        self.ctx.queue.write_buffer(&self.uniform, 0, &u);
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("envlight merge"),
            });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("envlight merge"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.bind, &[]);
            pass.dispatch_workgroups(self.groups.0, self.groups.1, 1);
        }
        self.ctx.queue.submit([enc.finish()]);
        self.frames += 1;
        self.ctx.check()
    }

    /// Waits for the merged frames and reads the planes back (blocking; native only).
    #[cfg(feature = "native")]
    pub fn read(&self) -> Result<Accumulator, GpuError> {
        pollster::block_on(self.read_async())
    }

    /// Waits for the merged frames and reads the planes back into an [`Accumulator`], which
    /// finishes the map as the CPU merge does.
    pub async fn read_async(&self) -> Result<Accumulator, GpuError> {
        let n = self.shape.pixel_count();
        let bytes = n as u64 * 16;
        let staging = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("envlight merge read-back"),
            size: bytes * 3,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        for (i, p) in self.planes.iter().enumerate() {
            enc.copy_buffer_to_buffer(p, 0, &staging, i as u64 * bytes, bytes);
        }
        self.ctx.queue.submit([enc.finish()]);
        let slice = staging.slice(..);
        let flag = Arc::new(AtomicBool::new(false));
        let result = Arc::new(std::sync::Mutex::new(None));
        let (f2, r2) = (flag.clone(), result.clone());
        slice.map_async(wgpu::MapMode::Read, move |r| {
            *r2.lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
            f2.store(true, std::sync::atomic::Ordering::Release);
        });
        self.ctx.wait_for(&flag).await?;
        match result.lock().unwrap_or_else(|p| p.into_inner()).take() {
            Some(Ok(())) => {}
            Some(Err(e)) => return Err(GpuError::Device(format!("read-back failed: {e}"))),
            None => return Err(GpuError::Device("read-back never completed".into())),
        }
        let data = slice.get_mapped_range();
        let all: &[[f32; 4]] = bytemuck::cast_slice(&data);
        let (num, rest) = all.split_at(n);
        let (den, sat) = rest.split_at(n);
        let acc = Accumulator::from_planes(
            self.shape,
            num.to_vec(),
            den.to_vec(),
            sat.to_vec(),
            self.frames,
        )
        .expect("plane sizes match the map");
        drop(data);
        staging.unmap();
        Ok(acc)
    }
}
