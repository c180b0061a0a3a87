//! Image comparison for `envlight compare` (Fig. 4 as numbers): RMSE of linear radiance relative to
//! the reference's mean, RMSE of the tone-mapped sRGB images, and SSIM (Wang et al. 2004: 11×11
//! Gaussian window, σ = 1.5, C1 = (0.01)², C2 = (0.03)² on [0, 1] luminance) on the tone-mapped
//! luma. All are taken over a mask (the pixels that see the object), so the identical background
//! does not dilute the differences.

/// Linear RMSE over `mask` divided by the reference's mean luminance over the mask.
pub fn relative_rmse(a: &[[f32; 3]], reference: &[[f32; 3]], mask: &[bool]) -> f64 {
    let (mut se, mut mean, mut n) = (0.0f64, 0.0f64, 0usize);
    for k in 0..a.len() {
        if !mask[k] {
            continue;
        }
        for c in 0..3 {
            let d = (a[k][c] - reference[k][c]) as f64;
            se += d * d / 3.0;
        }
        mean += envlight_core::envmap::luminance(reference[k]) as f64;
        n += 1;
    }
    if n == 0 || mean <= 0.0 {
        return 0.0;
    }
    (se / n as f64).sqrt() / (mean / n as f64)
}

/// RMSE of display values in [0, 1] (tone-mapped, sRGB-encoded) over `mask`.
pub fn rmse(a: &[[f32; 3]], b: &[[f32; 3]], mask: &[bool]) -> f64 {
    let (mut se, mut n) = (0.0f64, 0usize);
    for k in 0..a.len() {
        if mask[k] {
            for c in 0..3 {
                let d = (a[k][c] - b[k][c]) as f64;
                se += d * d;
            }
            n += 3;
        }
    }
    if n == 0 {
        0.0
    } else {
        (se / n as f64).sqrt()
    }
}

fn luma(p: [f32; 3]) -> f64 {
    (0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]) as f64
}

/// Mean SSIM over the masked pixels of two display images (values in [0, 1]).
pub fn ssim(a: &[[f32; 3]], b: &[[f32; 3]], w: usize, h: usize, mask: &[bool]) -> f64 {
    let r = 5i64;
    let sigma = 1.5f64;
    let g: Vec<f64> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let gs: f64 = g.iter().sum();
    let g: Vec<f64> = g.iter().map(|v| v / gs).collect();
    let la: Vec<f64> = a.iter().map(|p| luma(*p)).collect();
    let lb: Vec<f64> = b.iter().map(|p| luma(*p)).collect();
    // Separable Gaussian blur of x, y, x², y², xy (clamped borders).
    let blur = |f: &dyn Fn(usize) -> f64| -> Vec<f64> {
        let mut tmp = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (k, gk) in g.iter().enumerate() {
                    let xx = (x as i64 + k as i64 - r).clamp(0, w as i64 - 1) as usize;
                    s += gk * f(y * w + xx);
                }
                tmp[y * w + x] = s;
            }
        }
        let mut out = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (k, gk) in g.iter().enumerate() {
                    let yy = (y as i64 + k as i64 - r).clamp(0, h as i64 - 1) as usize;
                    s += gk * tmp[yy * w + x];
                }
                out[y * w + x] = s;
            }
        }
        out
    };
    let ma = blur(&|k| la[k]);
    let mb = blur(&|k| lb[k]);
    let saa = blur(&|k| la[k] * la[k]);
    let sbb = blur(&|k| lb[k] * lb[k]);
    let sab = blur(&|k| la[k] * lb[k]);
    let (c1, c2) = (0.01f64 * 0.01, 0.03f64 * 0.03);
    let (mut s, mut n) = (0.0, 0usize);
    for k in 0..w * h {
        if !mask[k] {
            continue;
        }
        let (va, vb, cov) = (
            saa[k] - ma[k] * ma[k],
            sbb[k] - mb[k] * mb[k],
            sab[k] - ma[k] * mb[k],
        );
        s += ((2.0 * ma[k] * mb[k] + c1) * (2.0 * cov + c2))
            / ((ma[k] * ma[k] + mb[k] * mb[k] + c1) * (va + vb + c2));
        n += 1;
    }
    if n == 0 {
        1.0
    } else {
        s / n as f64
    }
}

/// |a − b| of display images scaled by `gain` as a heat map (black → red → yellow → white).
pub fn difference_image(a: &[[f32; 3]], b: &[[f32; 3]], gain: f32) -> Vec<[f32; 3]> {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            let d = ((luma(*p) - luma(*q)).abs() as f32 * gain).clamp(0.0, 1.0);
            [
                (3.0 * d).min(1.0),
                (3.0 * d - 1.0).clamp(0.0, 1.0),
                (3.0 * d - 2.0).clamp(0.0, 1.0),
            ]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_behave() {
        let (w, h) = (32, 24);
        let a: Vec<[f32; 3]> = (0..w * h)
            .map(|k| [((k * 37) % 101) as f32 / 100.0; 3])
            .collect();
        let mask = vec![true; w * h];
        assert!((ssim(&a, &a, w, h, &mask) - 1.0).abs() < 1e-12);
        assert_eq!(rmse(&a, &a, &mask), 0.0);
        let b: Vec<[f32; 3]> = a.iter().map(|p| p.map(|v| v + 0.1)).collect();
        assert!((rmse(&a, &b, &mask) - 0.1).abs() < 1e-6);
        let noisy: Vec<[f32; 3]> = a
            .iter()
            .enumerate()
            .map(|(k, p)| p.map(|v| (v + if k % 2 == 0 { 0.2 } else { -0.2 }).clamp(0.0, 1.0)))
            .collect();
        assert!(ssim(&a, &noisy, w, h, &mask) < ssim(&a, &b, w, h, &mask));
    }
}
