// The paper's method: a full-screen pass over one output tile, one fragment per output pixel, one
// colour attachment per lobe. The input nodes (direction, L·Ω) are read from two Rgba32Float
// textures (WebGL2 has no storage buffers in fragment shaders). Sums over input chunks accumulate by
// ping-pong: each draw reads the previous totals and writes previous + this chunk (no float blending,
// which Mali and iOS lack for rgba32float).

@group(0) @binding(1) var node_dir: texture_2d<f32>;
@group(0) @binding(2) var node_lw: texture_2d<f32>;
@group(0) @binding(3) var out_dir: texture_2d<f32>;
@group(0) @binding(4) var prev0: texture_2d<f32>; // @PREV

@vertex
fn vs(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    // One triangle that covers the viewport.
    let x = f32(i32(i & 1u) * 4 - 1);
    let y = f32(i32(i >> 1u) * 4 - 1);
    return vec4<f32>(x, y, 0.0, 1.0);
}

fn node_texel(j: u32) -> vec2<i32> {
    return vec2<i32>(i32(j % params.width), i32(j / params.width));
}

fn lobe_sums(pixel: vec2<i32>) -> array<vec3<f32>, LOBES> {
    var total: array<vec3<f32>, LOBES>;
    let r = textureLoad(out_dir, pixel, 0);
    if (r.w == 0.0) {
        return total;
    }
    var b = params.start;
    while (b < params.end) {
        // Explicitly zeroed: naga hoists loop-local variables and initialises them only once.
        var part = array<vec3<f32>, LOBES>();
        let e = min(b + BLOCK, params.end);
        for (var j = b; j < e; j++) {
            let t = node_texel(j);
            add_node(&part, r.xyz, textureLoad(node_dir, t, 0).xyz, textureLoad(node_lw, t, 0).xyz);
        }
        for (var k = 0u; k < LOBES; k++) {
            total[k] += part[k];
        }
        b = e;
    }
    return total;
}

struct Out {
    @location(0) l0: vec4<f32>, // @OUT
}

@fragment
fn fs(@builtin(position) pos: vec4<f32>) -> Out {
    let p = vec2<i32>(pos.xy);
    let s = lobe_sums(p);
    var o: Out;
    o.l0 = textureLoad(prev0, p, 0) + vec4<f32>(s[0], 0.0); // @STORE
    return o;
}
