// A real engine in the tests (issue 17, part 5): in headless Chromium (SwiftShader WebGL2) three.js
// loads what `envlight export-scene` writes — the sphere from scene.glb (GLTFLoader: mesh, normals,
// per-vertex AO in COLOR_0, material factors, the scene camera), the Phong reflection cube from
// specular_phong.ktx2 and the SH probe lightprobe.json (ObjectLoader → LightProbe) — and renders the
// sphere with its own shader chunks (MeshPhongMaterial: indirect diffuse = kd·AO·(probe irradiance)/π
// ·π, envmap_fragment with AddOperation: + ks·envMap(r)), into a float render target. That linear
// image is compared over the sphere's fully covered pixels with `envlight render` of the same scene
// (its linear EXR): relative error of the luminance.
//
// The KTX2 path: three r187's KTX2Loader turns an uncompressed (R16G16B16A16_SFLOAT) 6-face file
// into a 2D DataTexture (createRawTexture: UNCOMPRESSED_FORMATS take the DataTexture branch before
// the faceCount === 6 branch), so a cube cannot come out of KTX2Loader.parse for these formats; the
// test checks that, then builds the cube exactly as createRawTexture's cube branch does (the
// container read by the loader's own ktx-parse `read`, each level split into 6 faces, a
// CompressedCubeTexture in RGBA / HalfFloat). The same sphere from a B10G11R11_UFLOAT_PACK32 export
// (`--ktx2-format b10g11r11`): KTX2Loader's own format tables map vkFormat 122 to RGBFormat /
// UnsignedInt101111Type (WebGL2's R11F_G11F_B10F); three uploads those only as a CubeTexture of six
// DataTextures (its CompressedCubeTexture path calls compressedTexImage2D for non-RGBA formats).
//
// Cases: (a) specular only (kd = 0): three's cube lookup vs envlight's — frame, face order, texel
// orientation, level choice; (b) the full material with the SH probe for the diffuse: the difference
// is the SH truncation error of the diffuse term; (c) three's default cube handling (it mirrors x
// for every CubeTexture that is not a render target: WebGLMaterials premultiplies envMapRotation by
// diag(−1, 1, 1)); (d) negative control: the environment turned 90° about the up axis
// (material.envMapRotation) must fail; (e) a box on a real table proxy: the glb's occlusion texture
// on TEXCOORD_1 (three's aoMap, channel 1) against envlight's kd·AO·Ed, and (f) as negative control
// the same without it.
//
// Run: node web/tests/ktx2_three.mjs (after `cargo build --release -p envlight-cli`).
import { chromium } from 'playwright-core';
import * as THREE from 'three';
import { EXRLoader } from 'three/examples/jsm/loaders/EXRLoader.js';
import { createServer } from 'node:http';
import { execFileSync } from 'node:child_process';
import { mkdtempSync, readFileSync, rmSync, writeFileSync, existsSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve, extname } from 'node:path';

const web = resolve(import.meta.dirname, '..');
const root = resolve(web, '..');
const envlight = join(root, 'target/release/envlight');
const chromiumPath = process.env.CHROMIUM ?? '/usr/bin/chromium';
const tmp = mkdtempSync(join(tmpdir(), 'envlight-ktx2-three-'));
let failures = 0;
const check = (ok, what) => {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures++;
};
const lum = (r, g, b) => 0.2126 * r + 0.7152 * g + 0.0722 * b;

const W = 128, H = 128;
const R = 0.5;
const cam = { position: [0.4, -3.0, 0.6], look_at: [0, 0, 0], vfov_deg: 24 };
function sceneJson(c) {
  const material = { kd: c.kd, ks: c.ks, shininess: c.s };
  return {
    environment: { map: join(root, 'fixtures/hdri/venice.exr'), size: 64 },
    camera: { width: W, height: H, ...(c.camera ?? cam) },
    objects: c.box
      ? [{ name: 'box', shape: { kind: 'box', size: [0.5, 0.5, 0.5] }, transform: { translate: [0, 0, 0.25], rotate_deg: [0, 0, 30] }, material },
        { name: 'table', shape: { kind: 'box', size: [2, 2, 0.04] }, real: true, transform: { translate: [0, 0, -0.02] } }]
      : [{ name: 'ball', shape: { kind: 'sphere', radius: R }, material }],
    ao: c.box ? { samples: 64, lightmap_size: 128, max_distance: 0.5 } : { samples: 16 },
    render: { aa: 2, seed: 1 },
  };
}

// The sphere's fully covered pixels (all four corner rays hit it 2 % inside the silhouette), by
// envlight's camera model (world.rs: right = f × up, down = f × right, fy = ½H / tan(½vfov)).
function sphereMask() {
  const sub = (a, b) => a.map((v, i) => v - b[i]);
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => a.map((v) => v / Math.hypot(...a));
  const f = norm(sub(cam.look_at, cam.position));
  const right = norm(cross(f, [0, 0, 1]));
  const down = cross(f, right);
  const fy = 0.5 * H / Math.tan(0.5 * cam.vfov_deg * Math.PI / 180);
  const c = sub([0, 0, 0], cam.position);
  const hits = (x, y) => {
    const d = norm([0, 1, 2].map((k) => right[k] * (x - W / 2) / fy + down[k] * (y - H / 2) / fy + f[k]));
    const t = dot(c, d);
    return dot(c, c) - t * t < (0.98 * R) ** 2;
  };
  const mask = new Uint8Array(W * H); // bottom-up rows, like readPixels and three's EXRLoader
  for (let j = 0; j < H; j++) for (let i = 0; i < W; i++) {
    if (hits(i, j) && hits(i + 1, j) && hits(i, j + 1) && hits(i + 1, j + 1)) mask[(H - 1 - j) * W + i] = 1;
  }
  return mask;
}

function alphaMask(px) {
  const m = new Uint8Array(W * H);
  for (let j = 2; j < H - 2; j++) for (let i = 2; i < W - 2; i++) {
    let all = true;
    for (let dj = -2; dj <= 2; dj++) for (let di = -2; di <= 2; di++) all &&= px[4 * ((j + dj) * W + i + di) + 3] === 1;
    m[j * W + i] = all ? 1 : 0;
  }
  return m;
}

function compare(ref, img, mask) {
  let n = 0, sum = 0, max = 0, num = 0, den = 0;
  const rel = [];
  for (let p = 0; p < W * H; p++) {
    if (!mask[p]) continue;
    const a = lum(ref[4 * p], ref[4 * p + 1], ref[4 * p + 2]);
    const b = lum(img[4 * p], img[4 * p + 1], img[4 * p + 2]);
    const r = Math.abs(b - a) / a;
    rel.push(r); sum += r; max = Math.max(max, r); n++;
    num += Math.abs(b - a); den += a;
  }
  rel.sort((x, y) => x - y);
  return { pixels: n, mean: sum / n, max, p99: rel[Math.floor(0.99 * (n - 1))], l1: num / den };
}

const types = { '.js': 'text/javascript', '.mjs': 'text/javascript', '.json': 'application/json', '.html': 'text/html' };
const three = join(web, 'node_modules/three');
const server = createServer((req, res) => {
  const p = decodeURIComponent(new URL(req.url, 'http://x').pathname);
  const file = p.startsWith('/three/') ? join(three, p.slice(7)) : p.startsWith('/out/') ? join(tmp, p.slice(5)) : '';
  if (p === '/favicon.ico') {
    res.writeHead(204).end();
    return;
  }
  if (p === '/') {
    res.writeHead(200, { 'content-type': 'text/html' }).end(`<!doctype html><script type="importmap">{"imports":{"three":"/three/build/three.module.js","three/addons/":"/three/examples/jsm/"}}</script><body></body>`);
    return;
  }
  if (!file || !(file.startsWith(three) || file.startsWith(tmp)) || !existsSync(file)) {
    res.writeHead(404).end();
    return;
  }
  res.writeHead(200, { 'content-type': types[extname(file)] ?? 'application/octet-stream' }).end(readFileSync(file));
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const base = `http://127.0.0.1:${server.address().port}`;
const browser = await chromium.launch({ executablePath: chromiumPath, args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'] });

// In the page: load the glb, the KTX2 and the probe; render linear radiance; return RGBA floats.
async function renderInThree(page, dir, opts) {
  return page.evaluate(async ({ dir, opts, W, H }) => {
    const THREE = await import('three');
    const { GLTFLoader } = await import('three/addons/loaders/GLTFLoader.js');
    const { KTX2Loader } = await import('three/addons/loaders/KTX2Loader.js');
    const { read } = await import('three/addons/libs/ktx-parse.module.js');
    const fetchBuf = async (u) => (await fetch(u)).arrayBuffer();
    const canvas = document.createElement('canvas');
    canvas.width = W; canvas.height = H;
    const renderer = new THREE.WebGLRenderer({ canvas, antialias: false });
    renderer.toneMapping = THREE.NoToneMapping;
    const stem = opts.cubeFrameThree ? 'scene_three' : opts.b10 ? 'scene_b10' : 'scene';
    const env = await (await fetch(`${dir}/${stem}.env/maps.json`)).json();
    const ktxBuf = await fetchBuf(`${dir}/${stem}.env/specular_phong.ktx2`);
    // What three's own KTX2Loader makes of it.
    const loader = new KTX2Loader().detectSupport(renderer);
    const viaLoader = await loader._createTexture(ktxBuf.slice(0));
    const loaderInfo = { type: viaLoader.constructor.name, isCube: !!viaLoader.isCubeTexture, width: viaLoader.image.width, height: viaLoader.image.height };
    // createRawTexture's cube branch, for the one level the material's shininess is in.
    const c = read(new Uint8Array(ktxBuf));
    const level = env.materials[0].phong_level;
    const lv = c.levels[level].levelData;
    const size = Math.max(1, c.pixelWidth >> level);
    const isHalf = c.vkFormat === 97; // VK_FORMAT_R16G16B16A16_SFLOAT
    const isB10 = c.vkFormat === 122; // VK_FORMAT_B10G11R11_UFLOAT_PACK32: one u32 per texel
    const data = isHalf ? new Uint16Array(lv.buffer, lv.byteOffset, lv.byteLength / 2) : isB10 ? new Uint32Array(lv.buffer.slice(lv.byteOffset, lv.byteOffset + lv.byteLength)) : new Float32Array(lv.buffer, lv.byteOffset, lv.byteLength / 4);
    const faceLength = data.length / 6;
    let cube;
    if (isB10) {
      const faces = [0, 1, 2, 3, 4, 5].map((f) => new THREE.DataTexture(data.subarray(f * faceLength, (f + 1) * faceLength), size, size, THREE.RGBFormat, THREE.UnsignedInt101111Type));
      cube = new THREE.CubeTexture(faces);
      cube.format = THREE.RGBFormat; cube.type = THREE.UnsignedInt101111Type; cube.flipY = false;
    } else {
      const faces = [0, 1, 2, 3, 4, 5].map((f) => ({ mipmaps: [{ data: data.subarray(f * faceLength, (f + 1) * faceLength), width: size, height: size }], width: size, height: size }));
      cube = new THREE.CompressedCubeTexture(faces, THREE.RGBAFormat, isHalf ? THREE.HalfFloatType : THREE.FloatType);
    }
    cube.minFilter = THREE.LinearFilter; cube.magFilter = THREE.LinearFilter; cube.generateMipmaps = false;
    cube.colorSpace = THREE.LinearSRGBColorSpace;
    cube.needsUpdate = true;
    const probe = new THREE.ObjectLoader().parse(await (await fetch(`${dir}/scene.env/lightprobe.json`)).json());
    const gltf = await new GLTFLoader().loadAsync(`${dir}/scene.glb`);
    const scene = new THREE.Scene();
    scene.add(probe);
    let mesh = null;
    gltf.scene.traverse((o) => { if (o.isMesh) mesh = o; });
    const std = mesh.material; // GLTFLoader's MeshStandardMaterial from the glb's factors
    const ex = std.userData.envlight;
    const phong = new THREE.MeshPhongMaterial({
      color: new THREE.Color().setRGB(...ex.kd, THREE.LinearSRGBColorSpace),
      specular: 0x000000, shininess: 0,
      vertexColors: !!mesh.geometry.attributes.color, // per-vertex AO (COLOR_0) multiplies kd
      envMap: cube, combine: THREE.AddOperation, reflectivity: ex.ks[1],
      // The glTF occlusion texture (TEXCOORD_1 → channel 1): three's Phong applies it to the
      // indirect diffuse only, envlight's kd·AO·Ed.
      aoMap: opts.noAo ? null : std.aoMap, aoMapIntensity: 1,
    });
    if (opts.yaw) phong.envMapRotation.set(0, opts.yaw, 0);
    if (!opts.threeFlip && !opts.cubeFrameThree) {
      // Sample the cube as the Vulkan/GL table says (the KTX2's stated convention): three r187
      // premultiplies envMapRotation by diag(−1, 1, 1) for every CubeTexture that is not a render
      // target (WebGLMaterials.refreshUniformsCommon); this undoes that mirror.
      phong.onBeforeCompile = (sh) => {
        sh.fragmentShader = sh.fragmentShader.replace('#include <envmap_fragment>',
          THREE.ShaderChunk.envmap_fragment.replace('textureCube( envMap, envMapRotation * reflectVec )',
            'textureCube( envMap, vec3( - 1.0, 1.0, 1.0 ) * ( envMapRotation * reflectVec ) )'));
      };
      phong.customProgramCacheKey = () => 'noflip';
    }
    mesh.material = phong;
    scene.add(gltf.scene);
    const camera = gltf.cameras[0];
    camera.aspect = W / H; camera.updateProjectionMatrix();
    gltf.scene.updateMatrixWorld(true);
    const rt = new THREE.WebGLRenderTarget(W, H, { type: THREE.FloatType, depthBuffer: true });
    renderer.setRenderTarget(rt);
    renderer.setClearColor(0x000000, 0);
    renderer.render(scene, camera);
    const px = new Float32Array(W * H * 4);
    renderer.readRenderTargetPixels(rt, 0, 0, W, H, px);
    const gl = renderer.getContext();
    return {
      px: Array.from(px), loaderInfo, vkFormat: c.vkFormat, faceCount: c.faceCount, levels: c.levels.length,
      kd: ex.kd, ex, aoMap: std.aoMap ? { channel: std.aoMap.channel, width: std.aoMap.image.width, colorSpace: std.aoMap.colorSpace, minFilter: std.aoMap.minFilter } : null,
      hasUv1: !!mesh.geometry.attributes.uv1, vertexColors: !!mesh.geometry.attributes.color,
      std: { color: std.color.toArray(), roughness: std.roughness, metalness: std.metalness, specularColor: std.specularColor?.toArray() },
      gl: gl.getParameter(gl.VERSION), err: gl.getError(),
    };
  }, { dir, opts, W, H });
}

const mask = sphereMask();
let maskCount = 0;
for (const m of mask) maskCount += m;
const results = [];
try {
  const page = await browser.newPage();
  page.on('console', (m) => { if (m.type() === 'error') console.log(`page: ${m.text()}`); });
  await page.goto(`${base}/`);
  for (const c of [
    { name: 'specular only', kd: [0, 0, 0], ks: [1, 1, 1], s: 20, runs: [{}, { b10: true }] },
    { name: 'kd + ks, SH diffuse', kd: [0.5, 0.45, 0.4], ks: [0.3, 0.3, 0.3], s: 60, runs: [{}, { threeFlip: true }, { cubeFrameThree: true }, { yaw: Math.PI / 2 }] },
    { name: 'box on a real table, AO lightmap', box: true, kd: [0.6, 0.55, 0.5], ks: [0.1, 0.1, 0.1], s: 20,
      camera: { position: [0.9, -2.0, 1.1], look_at: [0, 0, 0.2], vfov_deg: 30 }, runs: [{}, { noAo: true }] },
  ]) {
    const dir = join(tmp, c.name.replace(/[^a-z]+/g, '_'));
    execFileSync('mkdir', ['-p', dir]);
    writeFileSync(join(dir, 'scene.json'), JSON.stringify(sceneJson(c)));
    execFileSync(envlight, ['render', join(dir, 'scene.json'), '--out', join(dir, 'ref.png'), '-q'], { stdio: 'pipe' });
    execFileSync(envlight, ['export-scene', join(dir, 'scene.json'), '--out', join(dir, 'scene.glb'), '--size', '64', '--ggx', 'gltf:2', '--irradiance-size', '8', '--half', '-q'], { stdio: 'pipe' });
    if (c.runs.some((r) => r.b10)) {
      execFileSync(envlight, ['export-scene', join(dir, 'scene.json'), '--out', join(dir, 'scene_b10.glb'), '--size', '64', '--ggx', 'gltf:2', '--irradiance-size', '8', '--ktx2-format', 'b10g11r11', '-q'], { stdio: 'pipe' });
    }
    if (c.runs.some((r) => r.cubeFrameThree)) {
      execFileSync(envlight, ['export-scene', join(dir, 'scene.json'), '--out', join(dir, 'scene_three.glb'), '--size', '64', '--ggx', 'gltf:2', '--irradiance-size', '8', '--half', '--cube-frame', 'three', '-q'], { stdio: 'pipe' });
    }
    const exr = new EXRLoader().setDataType(THREE.FloatType).parse(readFileSync(join(dir, 'ref.exr')).buffer);
    check(exr.width === W && exr.height === H && exr.format === THREE.RGBAFormat, `${c.name}: envlight's render read (${exr.width}×${exr.height})`);
    for (const run of c.runs) {
      const t0 = Date.now();
      const r = await renderInThree(page, `/out/${dir.slice(tmp.length + 1)}`, run);
      // The box: its pixels by three's alpha (cleared to 0), 2 px inside its outline.
      const m = compare(exr.data, r.px, c.box ? alphaMask(r.px) : mask);
      if (process.env.KEEP) {
        const ppm = (d) => {
          const b = Buffer.alloc(W * H * 3);
          for (let j = 0; j < H; j++) for (let i = 0; i < W; i++) for (let k = 0; k < 3; k++) {
            const v = d[4 * ((H - 1 - j) * W + i) + k];
            b[3 * (j * W + i) + k] = Math.round(255 * Math.pow(v / (1 + v), 1 / 2.2));
          }
          return Buffer.concat([Buffer.from(`P6 ${W} ${H} 255\n`), b]);
        };
        const tag = `${run.threeFlip ? 'flip' : run.cubeFrameThree ? 'three' : run.yaw ? 'yaw' : run.noAo ? 'noao' : run.b10 ? 'b10' : 'ok'}`;
        writeFileSync(join(dir, `three_${tag}.ppm`), ppm(r.px));
        writeFileSync(join(dir, 'envlight.ppm'), ppm(exr.data));
      }
      const label = `${c.name}${run.b10 ? ', B10G11R11_UFLOAT_PACK32 cube' : ''}${run.threeFlip ? ', three default (x mirrored)' : ''}${run.cubeFrameThree ? ', --cube-frame three, three default' : ''}${run.yaw ? ', env turned 90° (negative control)' : ''}${run.noAo ? ', without the occlusion texture (negative control)' : ''}`;
      results.push({ label, ...m, ms: Date.now() - t0 });
      console.log(`${label}: ${m.pixels} px, mean ${(100 * m.mean).toFixed(3)}%, p99 ${(100 * m.p99).toFixed(3)}%, max ${(100 * m.max).toFixed(3)}%, L1 ${(100 * m.l1).toFixed(3)}% (${Date.now() - t0} ms)`);
      if (run.b10) {
        check(r.err === 0 && r.vkFormat === 122 && r.faceCount === 6, `${c.name}: ktx-parse reads a 6-face B10G11R11_UFLOAT_PACK32 KTX2 with ${r.levels} level(s); uploaded (RGBFormat / UnsignedInt101111Type) without GL error`);
      }
      if (!run.threeFlip && !run.yaw && !run.noAo && !run.cubeFrameThree && !run.b10) {
        check(r.gl.startsWith('WebGL 2') && r.err === 0, `${c.name}: ${r.gl}, no GL error`);
        check(r.vkFormat === 97 && r.faceCount === 6, `${c.name}: ktx-parse reads a 6-face R16G16B16A16_SFLOAT KTX2 with ${r.levels} level(s)`);
        check(!r.loaderInfo.isCube, `${c.name}: three r${THREE.REVISION} KTX2Loader makes a ${r.loaderInfo.type} ${r.loaderInfo.width}×${r.loaderInfo.height}, not a cube, of an uncompressed cube KTX2 (known limitation; the test builds the cube as its createRawTexture does)`);
        if (c.box) {
          check(r.hasUv1 && r.aoMap && r.aoMap.channel === 1 && r.aoMap.width === 128 && r.aoMap.minFilter === THREE.LinearFilter && !r.vertexColors,
            `${c.name}: GLTFLoader gives the occlusion texture as aoMap on uv1 (channel ${r.aoMap?.channel}, ${r.aoMap?.width}², linear filter, ${r.aoMap?.colorSpace || 'no'} colour space)`);
        } else {
          check(r.vertexColors, `${c.name}: GLTFLoader gives the per-vertex AO as the color attribute`);
        }
        const f0 = r.std.specularColor.map((v) => 0.04 * v);
        check(Math.abs(r.std.roughness - r.ex.roughness_half_width_matched) < 1e-6 && r.std.metalness === 0 && f0.every((v, k) => Math.abs(v - c.ks[k]) < 1e-6) && r.std.color.every((v, k) => Math.abs(v - c.kd[k]) < 1e-6),
          `${c.name}: GLTFLoader's material as mapped (base colour = kd, metalness 0, roughness ${r.std.roughness.toFixed(3)}, F0 = 0.04·specularColor = ks)`);
        if (!c.box) check(m.pixels === maskCount && m.pixels > 0.3 * W * H * Math.PI / 4 * 0.5, `${c.name}: ${m.pixels} sphere pixels compared`);
        else check(m.pixels > 0.1 * W * H, `${c.name}: ${m.pixels} box pixels compared`);
      }
      c[run.threeFlip ? 'flip' : run.cubeFrameThree ? 'three' : run.yaw ? 'yaw' : run.noAo ? 'noao' : run.b10 ? 'b10' : 'ok'] = m;
    }
    // Thresholds.
    if (c.box) {
      // The box: diffuse from the SH probe (its truncation error, as below, bounds the mean at
      // 3 %) times the AO both read bilinearly from the same lightmap texels (8-bit in the glb:
      // ≤ 0.2 %); a few pixels along the box's edges mix two faces in envlight's 2×2 samples but
      // not in three's one (max 58 % there), so the tail is bounded at p99. Measured: mean 1.5 %,
      // p99 4.7 %. Without the occlusion texture (the negative control) the lower part of the box,
      // where the table occludes it, is too bright: mean 19 %, p99 76 %.
      check(c.ok.mean < 0.03 && c.ok.p99 < 0.1, `${c.name}: three.js (aoMap on uv1) = envlight (mean ${(100 * c.ok.mean).toFixed(2)}% < 3%, p99 ${(100 * c.ok.p99).toFixed(2)}% < 10%)`);
      check(c.noao.mean > 0.05 && c.noao.mean > 5 * c.ok.mean && c.noao.p99 > 0.1, `${c.name}: negative control, occlusion texture left out: mean ${(100 * c.noao.mean).toFixed(2)}%, p99 ${(100 * c.noao.p99).toFixed(2)}% fails the test`);
    } else if (c.kd[0] === 0) {
      // Specular only: both sample the same map (f32 in envlight, f16 in the KTX2: 2⁻¹¹ relative)
      // bilinearly; envlight renders 2×2 jittered samples per pixel, three one at the centre, and
      // the reflection vector turns fast across a pixel towards the rim; SwiftShader's filter
      // weights are fixed point. Measured: mean 0.36 %, p99 2.0 %, max 5.9 %. A frame, face or
      // orientation error is O(10 %) on average (the mirrored and turned runs: 15 %).
      check(c.ok.mean < 0.01 && c.ok.p99 < 0.04, `${c.name}: three.js = envlight (mean ${(100 * c.ok.mean).toFixed(2)}% < 1%, p99 ${(100 * c.ok.p99).toFixed(2)}% < 4%)`);
      // B10G11R11: the same texels rounded to 7 (R, G) / 6 (B) significant bits, ≤ 2⁻⁷ / 2⁻⁶
      // relative (luminance: ≤ 0.93·2⁻⁷ + 0.07·2⁻⁶ = 0.78 %, about a quarter of that on average),
      // on top of the f16 run's sampling error: the mean may grow by at most 0.5 % over it.
      check(c.b10.mean < 0.01 && c.b10.p99 < 0.04 && c.b10.mean < c.ok.mean + 0.005, `${c.name}: three.js with the B10G11R11 cube = envlight (mean ${(100 * c.b10.mean).toFixed(2)}% < 1% and < f16's ${(100 * c.ok.mean).toFixed(2)}% + 0.5%, p99 ${(100 * c.b10.p99).toFixed(2)}% < 4%)`);
    } else {
      // Diffuse from the order-2 SH probe: its error is the SH truncation of Ed (venice: 2.44 %
      // mean, 18.9 % max over all normals, README), at most that share of Lo, plus the specular
      // part's sampling error above. Measured: mean 0.54 %, max 5.0 %.
      check(c.ok.mean < 0.03 && c.ok.max < 0.2, `${c.name}: three.js = envlight within the SH truncation (mean ${(100 * c.ok.mean).toFixed(2)}% < 3%, max ${(100 * c.ok.max).toFixed(2)}% < 20%)`);
      check(c.yaw.mean > 0.05 && c.yaw.mean > 5 * c.ok.mean, `${c.name}: negative control, environment turned 90° about up: mean ${(100 * c.yaw.mean).toFixed(2)}% fails the test`);
      // three.js's own convention: every CubeTexture is sampled mirrored in x (the GL table is
      // left-handed, three's world right-handed: three.js PR #12681, #20490). envlight's KTX2 reads
      // the table literally in the right-handed y-up frame of the SH probe and the glb, so plain
      // three.js shows its reflections mirrored; this documents it (and fails if three changes
      // its convention, so the README's advice must change too).
      check(c.flip.mean > 0.05 && c.flip.mean > 5 * c.ok.mean, `${c.name}: three.js's default CubeTexture handling mirrors x: mean ${(100 * c.flip.mean).toFixed(2)}% (three.js users: --cube-frame three, or undo the mirror)`);
      // `export-scene --cube-frame three` writes the cubes mirrored: plain three.js, no patch,
      // must then agree as closely as the patched Vulkan-frame run (same texels, permuted).
      check(Math.abs(c.three.mean - c.ok.mean) < 1e-3 && c.three.max < 0.2, `${c.name}: --cube-frame three in plain three.js = envlight (mean ${(100 * c.three.mean).toFixed(2)}%, max ${(100 * c.three.max).toFixed(2)}%)`);
    }
  }
} finally {
  await browser.close();
  server.close();
  if (!process.env.KEEP) rmSync(tmp, { recursive: true, force: true });
  else console.log(`kept ${tmp}`);
}
if (failures) {
  console.log(`${failures} KTX2/three.js check(s) failed`);
  process.exit(1);
}
console.log('KTX2 + SH in three.js checks passed');
