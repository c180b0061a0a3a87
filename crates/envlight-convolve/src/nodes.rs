//! Quadrature nodes: the input map as a list of (direction ω_j, solid angle Ω_j, radiance L_j), and the
//! output pixels as directions, both grouped into spatially coherent chunks so that whole chunk pairs
//! whose cosines are all ≤ 0 can be skipped (an exact cull: every lobe is zero there).
//!
//! A map is taken as piecewise constant per pixel (a pixel's value is the mean radiance over its
//! footprint). With `supersample = 1` each valid pixel is one node at its centre (angular rim
//! pixels: the centroid of the part inside the disc) weighted by its exact solid angle — the paper's
//! sum over every input pixel. With `supersample = k` each pixel becomes k×k nodes over its footprint
//! whose weights sum to its exact solid angle: the lobe is integrated over the footprint, which
//! removes the aliasing of narrow lobes on coarse inputs.

use envlight_core::{EnvMap, Layout, MapShape};
use glam::DVec3;

/// Input nodes in f64 (for the reference kernel and the quadrature check) and their chunks.
#[derive(Clone, Debug)]
pub struct InputNodes {
    /// Unit directions ω_j.
    pub dirs: Vec<DVec3>,
    /// Solid-angle weights Ω_j in steradians (Σ = 4π for a complete map).
    pub weights: Vec<f64>,
    /// Radiance L_j.
    pub radiance: Vec<[f32; 3]>,
    /// Node ranges of spatially coherent chunks, with their bounding cones.
    pub chunks: Vec<Cone>,
    /// Number of valid input pixels (nodes / supersample²).
    pub valid_pixels: usize,
}

/// A range of nodes (or output pixels) and a cone containing all their directions.
#[derive(Clone, Copy, Debug)]
pub struct Cone {
    /// First index.
    pub start: usize,
    /// One past the last index.
    pub end: usize,
    /// Unit axis.
    pub axis: DVec3,
    /// Half-angle in radians (≥ the angle from the axis to every member).
    pub half_angle: f64,
}

impl Cone {
    /// The cone of `dirs[start..end]` (axis: normalised mean; half-angle with a 1e-5 rad margin).
    pub fn of(dirs: &[DVec3], start: usize, end: usize) -> Cone {
        let sum: DVec3 = dirs[start..end].iter().copied().sum();
        let axis = if sum.length_squared() > 1e-24 {
            sum.normalize()
        } else {
            DVec3::Z
        };
        let min_cos = dirs[start..end]
            .iter()
            .map(|d| d.dot(axis))
            .fold(1.0f64, f64::min);
        // A small margin covers f32 rounding of the directions in the production kernel.
        let half_angle = (min_cos.clamp(-1.0, 1.0).acos() + 1e-5).min(std::f64::consts::PI);
        Cone {
            start,
            end,
            axis,
            half_angle,
        }
    }

    /// True if every pair of directions from the two cones has cosine ≤ 0 (angle ≥ 90°).
    pub fn all_negative(&self, other: &Cone) -> bool {
        let spread = self.half_angle + other.half_angle;
        if spread >= std::f64::consts::FRAC_PI_2 {
            return false;
        }
        self.axis.dot(other.axis) <= -spread.sin() - 1e-9
    }
}

/// Pixel order in `tile`×`tile` tiles (per cube face), so consecutive indices are close on the sphere.
pub fn tiled_order(shape: MapShape, tile: usize) -> Vec<Vec<(usize, usize)>> {
    let mut tiles = Vec::new();
    let faces = if shape.layout == Layout::Cube { 6 } else { 1 };
    let fh = shape.height / faces;
    for f in 0..faces {
        for ty in (0..fh).step_by(tile) {
            for tx in (0..shape.width).step_by(tile) {
                let mut t = Vec::with_capacity(tile * tile);
                for y in ty..(ty + tile).min(fh) {
                    for x in tx..(tx + tile).min(shape.width) {
                        t.push((x, f * fh + y));
                    }
                }
                tiles.push(t);
            }
        }
    }
    tiles
}

/// Appends pixel (i, j)'s nodes (one at its quadrature point, or k×k over its footprint with
/// weights summing to its solid angle `omega`); false for a pixel without solid angle.
pub fn pixel_nodes(
    map: &EnvMap,
    i: usize,
    j: usize,
    k: usize,
    omega: f64,
    n: &mut InputNodes,
) -> bool {
    let shape = map.shape();
    if omega <= 0.0 {
        return false;
    }
    let l = map.data()[j * shape.width + i];
    if k == 1 {
        n.dirs.push(shape.sample_dir(i, j));
        n.weights.push(omega);
        n.radiance.push(l);
    } else {
        let s0 = n.dirs.len();
        shape.footprint_samples(i, j, k, |d, w| {
            n.dirs.push(d);
            n.weights.push(w);
            n.radiance.push(l);
        });
        let wsum: f64 = n.weights[s0..].iter().sum();
        if wsum > 0.0 {
            for w in &mut n.weights[s0..] {
                *w *= omega / wsum;
            }
        }
    }
    true
}

impl InputNodes {
    /// No nodes.
    pub fn empty() -> InputNodes {
        InputNodes {
            dirs: vec![],
            weights: vec![],
            radiance: vec![],
            chunks: vec![],
            valid_pixels: 0,
        }
    }

    /// Nodes of `map` with k×k supersampling (k ≥ 1) and chunks of about `chunk` nodes; `omega` holds
    /// the map's per-pixel solid angles ([`MapShape::solid_angles`]).
    pub fn new(map: &EnvMap, supersample: usize, chunk: usize, omega: &[f64]) -> InputNodes {
        let shape = map.shape();
        let k = supersample.max(1);
        let tile = ((chunk as f64).sqrt() / k as f64).floor().max(1.0) as usize;
        let mut n = InputNodes::empty();
        for t in tiled_order(shape, tile) {
            let start = n.dirs.len();
            for (i, j) in t {
                if pixel_nodes(map, i, j, k, omega[j * shape.width + i], &mut n) {
                    n.valid_pixels += 1;
                }
            }
            if n.dirs.len() > start {
                n.chunks.push(Cone::of(&n.dirs, start, n.dirs.len()));
            }
        }
        n
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.dirs.len()
    }

    /// True if there are no nodes.
    pub fn is_empty(&self) -> bool {
        self.dirs.is_empty()
    }
}

/// Output pixels with nonzero solid angle, in tiled order, grouped into blocks of `lanes`.
#[derive(Clone, Debug)]
pub struct OutputBlocks {
    /// Pixel index (j·width + i) of each output slot; the last block is padded by repeating.
    pub pixels: Vec<usize>,
    /// Direction of each slot.
    pub dirs: Vec<DVec3>,
    /// One cone per block of `lanes` slots.
    pub blocks: Vec<Cone>,
    /// Slots per block.
    pub lanes: usize,
    /// Number of real (unpadded) slots.
    pub valid: usize,
}

impl OutputBlocks {
    /// Blocks of the valid pixels of `shape`.
    pub fn new(shape: MapShape, lanes: usize) -> OutputBlocks {
        let mut pixels = Vec::new();
        for t in tiled_order(shape, 4) {
            for (i, j) in t {
                if shape.is_valid(i, j) {
                    pixels.push(j * shape.width + i);
                }
            }
        }
        let dirs = pixels
            .iter()
            .map(|&p| shape.pixel_dir(p % shape.width, p / shape.width))
            .collect();
        OutputBlocks::from_dirs(pixels, dirs, lanes)
    }

    /// Blocks of arbitrary directions (`pixels` are the caller's labels for them).
    pub fn from_dirs(mut pixels: Vec<usize>, mut dirs: Vec<DVec3>, lanes: usize) -> OutputBlocks {
        let valid = pixels.len();
        while !pixels.len().is_multiple_of(lanes) {
            pixels.push(*pixels.last().expect("at least one output direction"));
            dirs.push(*dirs.last().expect("at least one output direction"));
        }
        let blocks = (0..pixels.len() / lanes)
            .map(|b| Cone::of(&dirs, b * lanes, (b + 1) * lanes))
            .collect();
        OutputBlocks {
            pixels,
            dirs,
            blocks,
            lanes,
            valid,
        }
    }
}
