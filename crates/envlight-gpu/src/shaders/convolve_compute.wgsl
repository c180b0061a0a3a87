// Compute variant: one invocation per output pixel of the tile, 64 per workgroup; each workgroup
// stages 64 input nodes at a time in workgroup memory (one load per node per workgroup instead of
// per pixel) and every lobe of the pass accumulates in registers. Totals live in a storage buffer,
// [lobe][pixel], that each invocation alone reads and writes.

@group(0) @binding(1) var<storage, read> node_dir: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> node_lw: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> out_dir: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> acc: array<vec4<f32>>;

const GROUP: u32 = 64u;
var<workgroup> sh_dir: array<vec4<f32>, GROUP>;
var<workgroup> sh_lw: array<vec4<f32>, GROUP>;

@compute @workgroup_size(64)
fn cs(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let o = gid.x;
    let inside = o < params.pixels;
    var r = vec4<f32>(0.0);
    if (inside) {
        r = out_dir[o];
    }
    var total: array<vec3<f32>, LOBES>;
    var b = params.start;
    while (b < params.end) {
        // Explicitly zeroed: naga hoists loop-local variables and initialises them only once.
        var part = array<vec3<f32>, LOBES>();
        let e = min(b + BLOCK, params.end);
        for (var base = b; base < e; base += GROUP) {
            let j = base + li;
            workgroupBarrier();
            if (j < e) {
                sh_dir[li] = node_dir[j];
                sh_lw[li] = node_lw[j];
            } else {
                // A zero direction has c = 0: it adds nothing.
                sh_dir[li] = vec4<f32>(0.0);
                sh_lw[li] = vec4<f32>(0.0);
            }
            workgroupBarrier();
            if (r.w != 0.0) {
                for (var q = 0u; q < GROUP; q++) {
                    add_node(&part, r.xyz, sh_dir[q].xyz, sh_lw[q].xyz);
                }
            }
        }
        for (var k = 0u; k < LOBES; k++) {
            total[k] += part[k];
        }
        b = e;
    }
    if (inside && r.w != 0.0) {
        for (var k = 0u; k < LOBES; k++) {
            let i = k * params.pixels + o;
            acc[i] = acc[i] + vec4<f32>(total[k], 0.0);
        }
    }
}
