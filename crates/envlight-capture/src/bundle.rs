//! Rotation-only bundle adjustment over matched bearings (the joint refinement of [`crate::drift`]).
//!
//! Unknowns: the key frames' camera → world rotations R_k, perturbed on the right
//! (R_k ← R_k exp(δ_k)). Data:
//!
//! * **matches**: a bearing x_a of key frame a and x_b of key frame b that see the same point; a pure
//!   rotation predicts y = R_bᵀ R_a x_a = x_b, so the residual is r = y − x_b (≈ the angle between
//!   them, in radians), with Jacobians ∂r/∂δ_a = −R_bᵀ R_a [x_a]×, ∂r/∂δ_b = [y]×. Every match
//!   counts with a Cauchy loss ρ(s) = c² ln(1 + s/c²), s = |r|²/σ²: a match many σ off (a false
//!   match, parallax on a near object) pulls with a force that falls off as 1/|r|. The information
//!   a set of matches gives is therefore as anisotropic as their spread: bearings bunched in a
//!   small overlap pin the two rotations about the axis through the overlap only weakly;
//! * **priors**: the gyro's relative rotation M between two key frames (R_b⁻¹ R_a ≈ M) with an
//!   isotropic σ that grows with the time between them (the bias prior), residual log(M⁻¹ R_b⁻¹ R_a);
//! * **anchor**: one key frame held at its gyro orientation (the gauge no image observes).
//!
//! Gauss–Newton with iteratively reweighted Cauchy weights and step halving when the cost rises.
//! The inverse of the final normal matrix is the marginal covariance of each key frame's rotation
//! (relative to the anchor), the per-frame confidence.

use glam::{DMat3, DQuat, DVec3};

/// The matches between two key frames: `xa[i]` (frame a) and `xb[i]` (frame b) see one point.
#[derive(Clone, Debug)]
pub(crate) struct Pairs {
    pub a: usize,
    pub b: usize,
    pub xa: Vec<DVec3>,
    pub xb: Vec<DVec3>,
    /// Scale of every match's weight (≤ 1: matches of one pair share errors, see [`crate::drift`]).
    pub weight: f64,
}

/// A relative-rotation prior R_b⁻¹ R_a ≈ m with isotropic standard deviation `sigma` (radians).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Prior {
    pub a: usize,
    pub b: usize,
    pub m: DQuat,
    pub sigma: f64,
}

#[derive(Clone, Copy)]
pub(crate) struct Problem<'a> {
    pub n: usize,
    pub vision: &'a [Pairs],
    pub priors: &'a [Prior],
    pub anchor: usize,
    pub anchor_q: DQuat,
    /// Per-match angular noise, radians.
    pub sigma: f64,
    /// Cauchy scale in units of `sigma`.
    pub cauchy: f64,
}

pub(crate) struct Solution {
    pub rots: Vec<DQuat>,
    /// Marginal covariance of each rotation's perturbation (radians²), when asked for.
    pub cov: Vec<DMat3>,
}

pub(crate) fn log_q(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let (axis, ang) = q.to_axis_angle();
    axis * ang
}

pub(crate) fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, v.z, -v.y),
        DVec3::new(-v.z, 0.0, v.x),
        DVec3::new(v.y, -v.x, 0.0),
    )
}

const ANCHOR_SIGMA: f64 = 1e-6;

impl Problem<'_> {
    fn rho(&self, r2: f64) -> (f64, f64) {
        let c2 = self.cauchy * self.cauchy;
        let s = r2 / (self.sigma * self.sigma);
        (c2 * (s / c2).ln_1p(), 1.0 / (1.0 + s / c2))
    }

    /// Robust cost Σ ρ(|r|²/σ²) of one set of matches under `rots`.
    pub fn pairs_cost(&self, p: &Pairs, rots: &[DQuat]) -> f64 {
        let m = DMat3::from_quat(rots[p.b].inverse() * rots[p.a]);
        p.xa.iter()
            .zip(&p.xb)
            .map(|(xa, xb)| self.rho((m * *xa - *xb).length_squared()).0)
            .sum::<f64>()
            * p.weight
    }

    fn cost(&self, rots: &[DQuat], skip: Option<&[bool]>) -> f64 {
        let mut f = 0.0;
        for (k, p) in self.vision.iter().enumerate() {
            if !skip.is_some_and(|s| s[k]) {
                f += self.pairs_cost(p, rots);
            }
        }
        for p in self.priors {
            let r = log_q(p.m.inverse() * rots[p.b].inverse() * rots[p.a]);
            f += r.length_squared() / (p.sigma * p.sigma);
        }
        let r = log_q(self.anchor_q.inverse() * rots[self.anchor]);
        f + r.length_squared() / (ANCHOR_SIGMA * ANCHOR_SIGMA)
    }

    /// [`Problem::solve`] with graduated robustness: the Cauchy scale starts 16× wider and halves
    /// down to `cauchy`, so that residuals of several degrees at the start (drift) still pull,
    /// while the final solution is as robust as asked.
    pub fn solve_graduated(&self, init: &[DQuat], iters: usize, want_cov: bool) -> Solution {
        let mut rots = init.to_vec();
        for f in [16.0, 8.0, 4.0, 2.0] {
            let p = Problem {
                cauchy: self.cauchy * f,
                ..*self
            };
            rots = p.solve(&rots, None, 6, false).rots;
        }
        self.solve(&rots, None, iters, want_cov)
    }

    /// Minimise from `init`, leaving out the vision edges `k` with `skip[k]` (held-out checks).
    pub fn solve(
        &self,
        init: &[DQuat],
        skip: Option<&[bool]>,
        iters: usize,
        want_cov: bool,
    ) -> Solution {
        let n = self.n;
        let mut rots = init.to_vec();
        let mut cost = self.cost(&rots, skip);
        let mut last_h = None;
        let mut converged = false;
        for it in 0..=iters {
            let mut h = nalgebra::DMatrix::<f64>::zeros(3 * n, 3 * n);
            let mut g = nalgebra::DVector::<f64>::zeros(3 * n);
            let mut add = |blocks: &[(usize, DMat3)], r: DVec3, w: f64| {
                for &(p, jp) in blocks {
                    for &(q, jq) in blocks {
                        let m = jp.transpose() * jq * w;
                        for c in 0..3 {
                            for rr in 0..3 {
                                h[(3 * p + rr, 3 * q + c)] += m.col(c)[rr];
                            }
                        }
                    }
                    let v = jp.transpose() * r * w;
                    for rr in 0..3 {
                        g[3 * p + rr] += v[rr];
                    }
                }
            };
            for (k, p) in self.vision.iter().enumerate() {
                if skip.is_some_and(|s| s[k]) {
                    continue;
                }
                let rba = DMat3::from_quat(rots[p.b].inverse() * rots[p.a]);
                for (xa, xb) in p.xa.iter().zip(&p.xb) {
                    let y = rba * *xa;
                    let r = y - *xb;
                    let (_, wt) = self.rho(r.length_squared());
                    let w = p.weight * wt / (self.sigma * self.sigma);
                    add(&[(p.a, -(rba * skew(*xa))), (p.b, skew(y))], r, w);
                }
            }
            for p in self.priors {
                let q = rots[p.b].inverse() * rots[p.a];
                let r = log_q(p.m.inverse() * q);
                let qt = DMat3::from_quat(q).transpose();
                add(
                    &[(p.a, DMat3::IDENTITY), (p.b, -qt)],
                    r,
                    1.0 / (p.sigma * p.sigma),
                );
            }
            let r = log_q(self.anchor_q.inverse() * rots[self.anchor]);
            add(
                &[(self.anchor, DMat3::IDENTITY)],
                r,
                1.0 / (ANCHOR_SIGMA * ANCHOR_SIGMA),
            );
            let Some(ch) = h.clone().cholesky() else {
                break;
            };
            last_h = Some(ch);
            if it == iters || converged {
                break;
            }
            let dx = last_h.as_ref().expect("set").solve(&(-g));
            let mut t = 1.0;
            let mut accepted = false;
            let mut step = 0.0f64;
            for _ in 0..8 {
                let trial: Vec<DQuat> = rots
                    .iter()
                    .enumerate()
                    .map(|(i, r)| {
                        let d = DVec3::new(dx[3 * i], dx[3 * i + 1], dx[3 * i + 2]) * t;
                        (*r * crate::exp_so3(d)).normalize()
                    })
                    .collect();
                let c = self.cost(&trial, skip);
                if c <= cost {
                    step = (0..n)
                        .map(|i| DVec3::new(dx[3 * i], dx[3 * i + 1], dx[3 * i + 2]).length() * t)
                        .fold(0.0, f64::max);
                    rots = trial;
                    cost = c;
                    accepted = true;
                    break;
                }
                t *= 0.5;
            }
            if !accepted || step < 1e-9 {
                // Converged: one more pass builds the normal matrix at the solution.
                converged = true;
                if !want_cov {
                    break;
                }
            }
        }
        let cov = match (want_cov, last_h) {
            (true, Some(ch)) => {
                let inv = ch.inverse();
                (0..n)
                    .map(|k| {
                        let mut a = [0.0; 9];
                        for c in 0..3 {
                            for r in 0..3 {
                                a[3 * c + r] = inv[(3 * k + r, 3 * k + c)];
                            }
                        }
                        DMat3::from_cols_array(&a)
                    })
                    .collect()
            }
            _ => Vec::new(),
        };
        Solution { rots, cov }
    }
}
