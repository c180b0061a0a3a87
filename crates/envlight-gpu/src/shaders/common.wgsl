// Shared by both convolution variants (paper §3.2, Eq. 1–4). The lobes' exponents are written into
// the source per pipeline (the `// @LOBES` line), so each lobe is straight-line code with its
// exponent a constant and irradiance (exponent 1) costs no exp2. Sums are unnormalised:
//   irradiance (exponent exactly 1): Σ_j L_j Ω_j max(0, r·ω_j)
//   Phong lobe s:                     Σ_j L_j Ω_j max(0, r·ω_j)^s
// the lobe normalisation (1/π, (s+1)/2π) is applied in f64 after read-back. f32 sums run over at most
// 256 nodes before they are added to the running total, so rounding grows with the number of
// 256-node blocks, not the number of nodes.

const LOBES: u32 = 1u; // replaced per pipeline
const BLOCK: u32 = 256u;

struct Params {
    // Node range [start, end) of this draw or dispatch.
    start: u32,
    end: u32,
    // Node texture width (render) or output pixels in the tile (compute).
    width: u32,
    pixels: u32,
}

@group(0) @binding(0) var<uniform> params: Params;

// Adds one node to the partial sums: c = r·ω once, log₂ c once, 2^(s·log₂ c) per lobe.
fn add_node(part: ptr<function, array<vec3<f32>, LOBES>>, r: vec3<f32>, d: vec3<f32>, lw: vec3<f32>) {
    let c = dot(r, d);
    if (c > 0.0) {
        let lc = log2(c);
        // Exponents clamped to the normal range: no driver's exp2 meets denormals or -inf.
        (*part)[0] += c * lw; // @LOBES

    }
}
