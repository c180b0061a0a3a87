// The replay page: an HDRI (bundled or the user's file) → exact reflection maps computed in the
// browser (WebGPU, WebGL2 or the CPU) → a model shaded with the paper's two lookups.
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { TeapotGeometry } from 'three/examples/jsm/geometries/TeapotGeometry.js';
import { zipSync, unzipSync } from 'fflate';
import { wasm, gpu, convolve, type Backend, type Result } from './envlight';
import { paperMaterial, backgroundMaterial, mapTexture, reinhardParams } from './material';
import type * as Pkg from './pkg/envlight_wasm.js';

const $ = <T extends HTMLElement>(id: string) => document.getElementById(id) as T;
const status = (s: string) => ($('status').textContent = s);
const fail = (s: string) => ($('error').textContent = s);

const HDRIS = ['venice', 'hall', 'sky', 'studio', 'esplanade'];
for (const h of HDRIS) $<HTMLSelectElement>('hdri').add(new Option(h, h));

const canvas = $<HTMLCanvasElement>('view');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(devicePixelRatio, 2));
const gl = renderer.getContext() as WebGL2RenderingContext;
const floatLinear = !!gl.getExtension('OES_texture_float_linear');
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(45, 1, 0.05, 100);
camera.position.set(0, 0.9, 3.2);
const controls = new OrbitControls(camera, canvas);
controls.target.set(0, 0.35, 0);
const material = paperMaterial();
const background = backgroundMaterial();
scene.add(new THREE.Mesh(new THREE.BoxGeometry(50, 50, 50), background));
const models: Record<string, THREE.BufferGeometry> = {
  teapot: new TeapotGeometry(0.5, 12).translate(0, 0.375, 0),
  sphere: new THREE.SphereGeometry(0.6, 96, 48).translate(0, 0.6, 0),
};
const mesh = new THREE.Mesh(models.teapot, material);
scene.add(mesh);

function resize() {
  renderer.setSize(innerWidth, innerHeight, false);
  camera.aspect = innerWidth / innerHeight;
  camera.updateProjectionMatrix();
}
addEventListener('resize', resize);
resize();
renderer.setAnimationLoop(() => {
  controls.update();
  renderer.render(scene, camera);
});

let env: Pkg.Map | null = null;
let envName = '';
let result: Result | null = null;
/** Maps in use as files (name → bytes), in maps.json order: what Export writes. */
let mapFiles: [string, Uint8Array][] = [];
/** Decoded maps in use: irradiance first. */
let current: { maps: Pkg.Map[]; exponents: number[] } | null = null;

async function loadEnv(bytes: Uint8Array, name: string) {
  const w = await wasm();
  const m = w.readMap(bytes, name);
  if (m.note) status(m.note);
  env = m;
  envName = name;
  const ang = m.layout === 'angular' && m.width <= 1024 ? m : m.resample('angular', 512);
  const rgb = ang.rgb;
  const tm = reinhardParams(rgb);
  background.uniforms.env.value = mapTexture(rgb, ang.width, ang.height, floatLinear);
  for (const mat of [material, background]) {
    mat.uniforms.scale.value = tm.scale;
    mat.uniforms.white2.value = tm.white2;
  }
}

/** The bytes at `url`, or an error naming it. */
async function fetchBytes(url: string): Promise<Uint8Array> {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return new Uint8Array(await r.arrayBuffer());
}

async function loadBundled(name: string) {
  await loadEnv(await fetchBytes(`./hdri/${name}.exr`), `${name}.exr`);
}

function useLobe() {
  if (!current) return;
  const i = Math.min(Number($<HTMLSelectElement>('lobe').value || 1), current.maps.length - 1);
  const tex = (m: Pkg.Map) => mapTexture(m.rgb, m.width, m.height, floatLinear);
  material.uniforms.irradiance.value = tex(current.maps[0]);
  material.uniforms.specular.value = tex(current.maps[Math.max(i, 0)]);
}

function setMaps(maps: Pkg.Map[], exponents: number[], files: [string, Uint8Array][]) {
  current = { maps, exponents };
  mapFiles = files;
  const lobe = $<HTMLSelectElement>('lobe');
  lobe.innerHTML = '';
  for (let i = 1; i < maps.length; i++) lobe.add(new Option(`s = ${exponents[i]}`, String(i)));
  useLobe();
}

function parseShininess(): number[] {
  const s = $<HTMLInputElement>('shininess').value.split(',').map((v) => Number(v.trim()));
  if (s.some((v) => !Number.isFinite(v) || v < 0) || s.length === 0 || s.length > 8) {
    throw new Error('shininess: 1 to 8 numbers ≥ 0, comma separated');
  }
  return s;
}

async function compute() {
  fail('');
  if (!env) throw new Error('no environment loaded');
  const size = Number($<HTMLSelectElement>('size').value);
  const shininess = parseShininess();
  status('computing maps…');
  result = await convolve(env, size, shininess, $<HTMLSelectElement>('backend').value as Backend, (d, t) =>
    status(`computing maps… ${d}/${t} tile passes`),
  );
  const r = result.maps;
  const maps: Pkg.Map[] = [];
  const exps: number[] = [];
  const files: [string, Uint8Array][] = [];
  for (let i = 0; i < r.count; i++) {
    const m = r.map(i);
    maps.push(m);
    exps.push(r.exponent(i));
    files.push([r.fileName(i), m.toExr(false)]);
  }
  files.push(['maps.json', new TextEncoder().encode(r.mapsJson())]);
  setMaps(maps, exps, files);
  status(
    `${result.maps.count} maps ${size}² from ${envName} in ${result.seconds.toFixed(2)} s on ${result.backend}: ${result.adapter}` +
      (result.skipped ? `\n(not used: ${result.skipped})` : ''),
  );
}

// Fixed timestamps and no compression: the same maps always give the same zip, byte for byte.
const ZIP_TIME = new Date('2026-01-01T00:00:00Z');

function exportMaps() {
  if (!mapFiles.length) throw new Error('compute or import maps first');
  const files: Record<string, [Uint8Array, { level: 0; mtime: Date }]> = {};
  for (const [name, bytes] of mapFiles) files[name] = [bytes, { level: 0, mtime: ZIP_TIME }];
  const zip = zipSync(files);
  const a = document.createElement('a');
  a.href = URL.createObjectURL(new Blob([zip], { type: 'application/zip' }));
  a.download = 'envlight-maps.zip';
  a.click();
  return zip;
}

/** Loads maps from a zip of maps.json + EXRs (this page's export or `envlight convolve`'s folder zipped). */
async function importMaps(zip: Uint8Array, name: string) {
  const w = await wasm();
  let entries: Record<string, Uint8Array>;
  try {
    entries = unzipSync(zip);
  } catch (e) {
    throw new Error(`${name}: not a readable zip (${(e as Error).message})`);
  }
  const base = (p: string) => p.split('/').pop()!;
  const byName = new Map(Object.entries(entries).map(([k, v]) => [base(k), v]));
  const json = byName.get('maps.json');
  if (!json) throw new Error(`${name}: no maps.json inside (is it an envlight maps zip?)`);
  let meta: { lobes?: { file: string; lobe: { kind?: string; shininess?: number } | string }[] };
  try {
    meta = JSON.parse(new TextDecoder().decode(json));
  } catch (e) {
    throw new Error(`${name}: maps.json is not valid JSON (${(e as Error).message})`);
  }
  if (!Array.isArray(meta.lobes) || meta.lobes.length === 0) throw new Error(`${name}: maps.json lists no lobes`);
  const maps: Pkg.Map[] = [];
  const exps: number[] = [];
  const files: [string, Uint8Array][] = [];
  for (const l of meta.lobes) {
    const bytes = byName.get(l.file);
    if (!bytes) throw new Error(`${name}: maps.json names ${l.file}, which is not in the zip`);
    const m = w.readMap(bytes, l.file);
    if (m.layout !== 'angular') throw new Error(`${name}: ${l.file} is ${m.layout}; the viewer shades from angular maps`);
    maps.push(m);
    const s = typeof l.lobe === 'object' && l.lobe && 'shininess' in l.lobe ? Number(l.lobe.shininess) : 1;
    exps.push(s);
    files.push([l.file, bytes]);
  }
  files.push(['maps.json', json]);
  setMaps(maps, exps, files);
  status(`${maps.length} maps imported from ${name}`);
}

const guard = (f: () => unknown) => async () => {
  try {
    await f();
  } catch (e) {
    fail(String((e as Error).message ?? e));
  }
};
$('go').onclick = guard(compute);
$('export').onclick = guard(exportMaps);
$<HTMLInputElement>('import').onchange = guard(async () => {
  const f = $<HTMLInputElement>('import').files?.[0];
  if (f) await importMaps(new Uint8Array(await f.arrayBuffer()), f.name);
});
$<HTMLSelectElement>('lobe').onchange = useLobe;
$<HTMLSelectElement>('hdri').onchange = guard(async () => {
  await loadBundled($<HTMLSelectElement>('hdri').value);
  await compute();
});
$<HTMLInputElement>('file').onchange = guard(async () => {
  const f = $<HTMLInputElement>('file').files?.[0];
  if (!f) return;
  await loadEnv(new Uint8Array(await f.arrayBuffer()), f.name);
  await compute();
});
$<HTMLSelectElement>('model').onchange = () => (mesh.geometry = models[$<HTMLSelectElement>('model').value]);
for (const k of ['kd', 'ks'] as const) {
  $<HTMLInputElement>(k).oninput = () => (material.uniforms[k].value = Number($<HTMLInputElement>(k).value));
}

// Test hooks (Playwright): the same convolution as the UI, compared in the page with maps the CLI
// wrote, by the GPU tests' metric: |gpu − cli| / max(|cli|, 1e-6 · peak of that map).
async function compareWithCli(o: { input: string; cli: string; size: number; shininess: number[]; backend: Backend }) {
  const w = await wasm();
  const bytes = await fetchBytes(o.input);
  const map = w.readMap(bytes, o.input.split('/').pop()!);
  const r = await convolve(map, o.size, o.shininess, o.backend);
  let maxRel = 0;
  let at = '';
  for (let i = 0; i < r.maps.count; i++) {
    const name = r.maps.fileName(i);
    const ref = w.readMap(await fetchBytes(`${o.cli}/${name}`), name).rgb;
    const got = r.maps.map(i).rgb;
    if (ref.length !== got.length) throw new Error(`${name}: ${got.length} values, the CLI's has ${ref.length}`);
    let peak = 0;
    for (const v of ref) peak = Math.max(peak, Math.abs(v));
    for (let k = 0; k < ref.length; k++) {
      const e = Math.abs(got[k] - ref[k]) / Math.max(Math.abs(ref[k]), 1e-6 * peak, 1e-30);
      if (e > maxRel || Number.isNaN(e)) {
        maxRel = e;
        at = `${name} value ${k}: browser ${got[k]} cli ${ref[k]}`;
      }
    }
  }
  return { maxRel, at, backend: r.backend, adapter: r.adapter, seconds: r.seconds, maps: r.maps.count };
}

// A capture folder (capture.json, its response file and frames) merged in the page — on WebGPU or
// the CPU — and compared with what `envlight capture` wrote: per covered pixel, relative error where
// both merges saw the same camera pixels (same observation count), and how many pixels differ
// because a camera pixel within rounding of a map-pixel edge went the other way on the GPU.
async function compareCaptureWithCli(o: { scan: string; cliMap: string; cliCoverage: string; size: number; backend: 'webgpu' | 'cpu' }) {
  const w = await wasm();
  const manifest = new TextDecoder().decode(await fetchBytes(`${o.scan}/capture.json`));
  const respName = JSON.parse(manifest).response as string;
  const resp = respName === 'srgb' || respName === 'linear' ? undefined : new TextDecoder().decode(await fetchBytes(`${o.scan}/${respName}`));
  const scan = new w.Scan(manifest, resp);
  const merger = o.backend === 'cpu' ? w.Merger.cpu(scan, o.size) : w.Merger.gpu(scan, o.size, await gpu('webgpu'));
  const files: Uint8Array[] = [];
  for (let i = 0; i < scan.frames; i++) files.push(await fetchBytes(`${o.scan}/${scan.frameFile(i)}`));
  const t0 = performance.now();
  for (let i = 0; i < files.length; i++) merger.add(i, files[i]);
  const merged = (await merger.finish()) as Pkg.Merged;
  const seconds = (performance.now() - t0) / 1e3;
  const ref = w.readMap(await fetchBytes(o.cliMap), 'cli.exr').rgb;
  const refCov = w.readMap(await fetchBytes(o.cliCoverage), 'cli_coverage.exr').rgb;
  const got = merged.map.rgb;
  const cov = merged.coverage.rgb;
  let covered = 0, flipped = 0, maxSame = 0, maxFlipped = 0, sq = 0, at = '';
  for (let k = 0; k < ref.length / 3; k++) {
    if (refCov[3 * k + 1] === 0) continue;
    covered++;
    const same = cov[3 * k + 1] === refCov[3 * k + 1];
    if (!same) flipped++;
    for (let c = 0; c < 3; c++) {
      const e = Math.abs(got[3 * k + c] - ref[3 * k + c]) / Math.max(Math.abs(ref[3 * k + c]), 1e-12);
      sq += (e * e) / 3;
      if (!same) maxFlipped = Math.max(maxFlipped, e);
      else if (e > maxSame || Number.isNaN(e)) {
        maxSame = e;
        at = `pixel ${k} ch ${c}: browser ${got[3 * k + c]} cli ${ref[3 * k + c]}`;
      }
    }
  }
  return { frames: files.length, seconds, covered, flipped, maxSame, maxFlipped, rms: Math.sqrt(sq / Math.max(covered, 1)), at, stats: JSON.parse(merged.stats) };
}

// Benchmarks (web/tests/bench.mjs): timings only, no assertions.
async function benchConvolve(o: { input: string; size: number; shininess: number[]; backend: Backend; repeat: number }) {
  const w = await wasm();
  const map = w.readMap(await fetchBytes(o.input), o.input.split('/').pop()!);
  await convolve(map, 8, o.shininess, o.backend); // warm-up: device, shader compile, auto's calibration
  let best = Infinity;
  let r: Result | null = null;
  for (let i = 0; i < o.repeat; i++) {
    r = await convolve(map, o.size, o.shininess, o.backend);
    best = Math.min(best, r.seconds);
  }
  return { seconds: best, backend: r!.backend, adapter: r!.adapter, inputPixels: map.width * map.height };
}

async function benchMerge(o: { scan: string; size: number; backend: 'webgpu' | 'cpu' }) {
  const w = await wasm();
  const manifest = new TextDecoder().decode(await fetchBytes(`${o.scan}/capture.json`));
  const resp = new TextDecoder().decode(await fetchBytes(`${o.scan}/response.json`));
  const scan = new w.Scan(manifest, resp);
  const files: Uint8Array[] = [];
  for (let i = 0; i < scan.frames; i++) files.push(await fetchBytes(`${o.scan}/${scan.frameFile(i)}`));
  let t = performance.now();
  const rgb = files.map((f, i) => scan.decode(i, f));
  const decode = (performance.now() - t) / 1e3;
  const merger = o.backend === 'cpu' ? w.Merger.cpu(scan, o.size) : w.Merger.gpu(scan, o.size, await gpu('webgpu'));
  t = performance.now();
  for (let i = 0; i < rgb.length; i++) merger.addRgb(i, rgb[i]);
  await merger.finish();
  const merge = (performance.now() - t) / 1e3;
  return { frames: rgb.length, decode, merge };
}

/** Frame time of the paper's material against MeshStandardMaterial (PMREM of the same map) on the same model. */
async function benchShading(o: { frames: number }) {
  if (!current) throw new Error('compute maps first');
  const standard = new THREE.MeshStandardMaterial({ color: 0xffffff, roughness: 0.35, metalness: 0.0 });
  const pmrem = new THREE.PMREMGenerator(renderer);
  const eq = env!.layout === 'equirect' ? env! : env!.resample('equirect', 256);
  const t = mapTexture(eq.rgb, eq.width, eq.height, floatLinear);
  t.mapping = THREE.EquirectangularReflectionMapping;
  scene.environment = pmrem.fromEquirectangular(t).texture;
  renderer.setAnimationLoop(null);
  const timeFor = (mat: THREE.Material) => {
    mesh.material = mat;
    const px = new Uint8Array(4);
    for (let i = 0; i < 5; i++) renderer.render(scene, camera);
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const t0 = performance.now();
    for (let i = 0; i < o.frames; i++) {
      renderer.render(scene, camera);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px); // wait for the frame
    }
    return (performance.now() - t0) / o.frames;
  };
  const ours = timeFor(material);
  const theirs = timeFor(standard);
  const ours2 = timeFor(material);
  mesh.material = material;
  scene.environment = null;
  renderer.setAnimationLoop(() => {
    controls.update();
    renderer.render(scene, camera);
  });
  return { oursMs: Math.min(ours, ours2), standardMs: theirs, width: canvas.width, height: canvas.height, triangles: mesh.geometry.index ? mesh.geometry.index.count / 3 : 0 };
}

// Installable and offline: the service worker caches the app (secure contexts only).
const offline = 'serviceWorker' in navigator && isSecureContext
  ? navigator.serviceWorker.register('./sw.js').then(() => navigator.serviceWorker.ready).then(() => true).catch(() => false)
  : Promise.resolve(false);

const params = new URLSearchParams(location.search);
if (params.has('size')) {
  const sel = $<HTMLSelectElement>('size');
  const v = String(Math.round(Number(params.get('size'))));
  if (![...sel.options].some((o) => o.value === v) && Number(v) >= 1 && Number(v) <= 2048) sel.add(new Option(v, v));
  sel.value = v;
}
if (params.has('backend')) $<HTMLSelectElement>('backend').value = params.get('backend')!;

const ready = (async () => {
  status('loading the wasm package…');
  await wasm();
  await loadBundled('venice');
  if (!params.has('test')) await compute();
  else status('ready (test mode)');
})().catch((e) => fail(String(e?.message ?? e)));

(window as unknown as { envlight: unknown }).envlight = { ready, offline, compareWithCli, compareCaptureWithCli, benchConvolve, benchMerge, benchShading, compute, state: () => ({ result: !!current, status: $('status').textContent, error: $('error').textContent }) };
