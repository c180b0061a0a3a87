// Capture merge of one frame (paper §3.1; Robertson et al. 2003) as a gather: one invocation per
// map pixel k. It finds the camera pixels whose rays land in k (a box around k's projection, sized
// from k's footprint radius and the camera's pixels-per-radian there, each candidate tested with
// the CPU merge's own f32 index function), sums them in raster order like the CPU's scatter does,
// and folds the footprint into the planes as one observation with the CPU's rules: a footprint
// cut by the frame's border is left out; a channel saturated anywhere in it only raises the lower
// bound. Each invocation alone owns its pixel, so there are no atomics and no blending.
//   num = (Σ W·t·x̄ per channel, observations)   den = (Σ W·t² per channel, Σ W)
//   sat = (lower bound x̄/t per channel, saturated observations)
// with W = n² / Σ 1/w(z) over the footprint's n pixels (the inverse variance of its mean).

struct Frame {
    rot: mat3x3<f32>, // camera → world
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    k1: f32,
    k2: f32,
    t: f32, // effective exposure t·g, seconds
    px_per_rad: f32,
    top: vec4<f32>, // f⁻¹(255) per channel (unused since the lower bound is the footprint mean; kept for the layout)
    cam_w: u32,
    cam_h: u32,
    map_w: u32,
    groups_x: u32,
    half_angle: f32,
    max_radius: f32,
    pad0: f32,
    pad1: f32,
}

@group(0) @binding(0) var<uniform> fr: Frame;
@group(0) @binding(1) var<storage, read> rays: array<vec4<f32>>; // camera ray, w = 1/vignetting
@group(0) @binding(2) var<storage, read> resp: array<vec4<f32>>; // [z] = (f⁻¹ r, g, b, the CPU merge's 1/w(z))
@group(0) @binding(3) var<storage, read> pix: array<vec4<f32>>; // map pixel direction, w = footprint radius (< 0: invalid)
@group(0) @binding(4) var<storage, read> rgb: array<u32>; // the frame's bytes, packed
@group(0) @binding(5) var<storage, read_write> num: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> den: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> sat: array<vec4<f32>>;

const PI: f32 = 3.14159265358979;
const FRAC_PI_2: f32 = 1.57079632679490;
const SATURATED: u32 = 253u;
const BORDER: u32 = 8u;

// The CPU merge's atan2 for y ≥ 0 (same polynomial, same operation order).
fn atan2_pos(y: f32, x: f32) -> f32 {
    let ax = abs(x);
    let ay = y;
    var num_ = ay;
    var den_ = ax;
    if (ay > ax) {
        num_ = ax;
        den_ = ay;
    }
    if (den_ == 0.0) {
        return 0.0;
    }
    let t = num_ / den_;
    let t2 = t * t;
    var a = t * (0.999866 + t2 * (-0.3302995 + t2 * (0.180141 + t2 * (-0.085133 + t2 * 0.0208351))));
    if (ay > ax) {
        a = FRAC_PI_2 - a;
    }
    if (x < 0.0) {
        a = PI - a;
    }
    return a;
}

// The CPU merge's angular-map index of a world direction.
fn map_index(d: vec3<f32>) -> u32 {
    let w = fr.map_w;
    let rho = sqrt(d.x * d.x + d.y * d.y);
    let r = atan2_pos(rho, d.z) / PI;
    var s = 0.0;
    if (rho > 0.0) {
        s = r / rho;
    }
    let u = d.x * s;
    let v = d.y * s;
    let fw = f32(w);
    let i = min(u32(max((u + 1.0) * 0.5 * fw, 0.0)), w - 1u);
    let j = min(u32(max((1.0 - v) * 0.5 * fw, 0.0)), w - 1u);
    return j * w + i;
}

fn byte_at(q: u32) -> u32 {
    return (rgb[q >> 2u] >> ((q & 3u) * 8u)) & 0xffu;
}

@compute @workgroup_size(64)
fn merge(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.y * fr.groups_x * 64u + gid.x;
    if (k >= arrayLength(&pix)) {
        return;
    }
    let pk = pix[k];
    if (pk.w < 0.0) {
        return;
    }
    // Outside the camera's cone by more than the footprint: nothing can land here.
    let cz = dot(pk.xyz, fr.rot[2]);
    if (acos(clamp(cz, -1.0, 1.0)) > fr.half_angle + pk.w) {
        return;
    }
    let c = transpose(fr.rot) * pk.xyz;
    if (c.z <= 1e-6) {
        return;
    }
    let xn = c.x / c.z;
    let yn = c.y / c.z;
    let r2 = xn * xn + yn * yn;
    let f = 1.0 + fr.k1 * r2 + fr.k2 * r2 * r2;
    let u = fr.fx * xn * f + fr.cx;
    let v = fr.fy * yn * f + fr.cy;
    // Pixels per radian near this pixel: a pinhole's image moves by f·sec²θ per radian at angle θ
    // from the axis (radially; less tangentially), evaluated at the footprint's far edge, times the
    // distortion's stretch there; never more than the camera-wide maximum.
    let th = min(acos(clamp(cz, -1.0, 1.0)) + pk.w, 1.5);
    let sec2 = 1.0 / (cos(th) * cos(th));
    let rr = sec2 - 1.0;
    let stretch = max(max(1.0 + fr.k1 * rr + fr.k2 * rr * rr, 1.0 + 3.0 * fr.k1 * rr + 5.0 * fr.k2 * rr * rr), 1.0);
    let ppr = min(max(fr.fx, fr.fy) * sec2 * stretch * 1.1, fr.px_per_rad);
    let rad = min(pk.w * ppr + 2.0, fr.max_radius);
    let wmax = i32(fr.cam_w) - 1;
    let hmax = i32(fr.cam_h) - 1;
    let i0 = max(i32(floor(u - rad)), 0);
    let i1 = min(i32(ceil(u + rad)), wmax);
    let j0 = max(i32(floor(v - rad)), 0);
    let j1 = min(i32(ceil(v + rad)), hmax);
    var x = vec4<f32>(0.0);
    var ww = vec3<f32>(0.0);
    var bits = 0u;
    for (var pj = j0; pj <= j1; pj++) {
        for (var pi = i0; pi <= i1; pi++) {
            let p = u32(pj) * fr.cam_w + u32(pi);
            let ray = rays[p];
            if (map_index(fr.rot * ray.xyz) != k) {
                continue;
            }
            if (pi == 0 || pj == 0 || pi == wmax || pj == hmax) {
                bits |= BORDER;
            }
            let q = p * 3u;
            let zr = byte_at(q);
            let zg = byte_at(q + 1u);
            let zb = byte_at(q + 2u);
            let er = resp[zr];
            let eg = resp[zg];
            let eb = resp[zb];
            x += vec4<f32>(er.x * ray.w, eg.y * ray.w, eb.z * ray.w, 1.0);
            ww += vec3<f32>(er.w, eg.w, eb.w);
            bits |= select(0u, 1u, zr >= SATURATED) | select(0u, 2u, zg >= SATURATED) | select(0u, 4u, zb >= SATURATED);
        }
    }
    if (x.w == 0.0 || (bits & BORDER) != 0u) {
        return;
    }
    let t = fr.t;
    var n = num[k];
    var dd = den[k];
    var s = sat[k];
    let inv_n = 1.0 / x.w;
    let m = vec3<bool>((bits & 1u) != 0u, (bits & 2u) != 0u, (bits & 4u) != 0u);
    s = vec4<f32>(select(s.xyz, max(s.xyz, x.xyz * inv_n / t), m), s.w + select(0.0, 1.0, bits != 0u));
    let wc = x.w * x.w / ww;
    let used = select(wc, vec3<f32>(0.0), m);
    let wsum = (used.x + used.y) + used.z;
    n = vec4<f32>(select(n.xyz + wc * t * x.xyz * inv_n, n.xyz, m), n.w + x.w);
    dd = vec4<f32>(select(dd.xyz + wc * t * t, dd.xyz, m), dd.w + wsum);
    num[k] = n;
    den[k] = dd;
    sat[k] = s;
}
