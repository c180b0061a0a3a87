// The app: scan a room with the phone (scan.ts) or replay an HDRI / a capture zip / maps from
// files → exact reflection maps computed in the browser (WebGPU, WebGL2 or the CPU worker) → a
// model shaded with the paper's two lookups, in a 3-D viewer or in AR (ar.ts).
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { TeapotGeometry } from 'three/examples/jsm/geometries/TeapotGeometry.js';
import { PLYLoader } from 'three/examples/jsm/loaders/PLYLoader.js';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { mergeGeometries } from 'three/examples/jsm/utils/BufferGeometryUtils.js';
import { zipSync, unzipSync, gunzipSync } from 'fflate';
import { wasm, gpu, convolve, chooseAuto, gpuExactLobes, speeds, gpuWorkerState, gpuCancelStats, gpuFastRuns, runInWorker, cancelWorker, warmWorker, dropDevices, Cancelled, memoryNeeded, memoryBudget, validPixels, cpuWorkerNames, cpuWorkers, splitConvolve, type Backend, type Result, type MapsLike } from './envlight';
import { paperMaterial, backgroundMaterial, mapTexture, lighting } from './material';
import { ScanSession, type MergedLike, openCamera, openOrientation, exposureSweep, intrinsicsFromFov, guidance, missingParts, cameraFromDevice, qrot, injected, type Camera, type Orientation, type Q } from './scan';
import { store, type StoredFrame, type StoredHeader } from './store';
import { bake, Passthrough, track, floorHit, xrSupported, startXr, LightRig, type FoundLight } from './ar';
import type * as Pkg from './pkg/envlight_wasm.js';
import type { MapData } from './worker';

const $ = <T extends HTMLElement>(id: string) => document.getElementById(id) as T;
/** Frames the 3-D view still has to draw. The viewer draws on demand — after an input, a resize,
 * a status change (maps, models, AO and errors all arrive with one), or the orbit controls moving —
 * and at least once a second; the AR view draws every frame (the camera image moves). An idle
 * page on a phone then costs nothing: drawing the still teapot at 60 Hz took a whole core here
 * (SwiftShader), the core the CPU worker's maps needed. */
let redraw = 2;
/** Asks for the next two frames (the second after any texture upload the first one started). */
function invalidate() {
  redraw = 2;
}
for (const ev of ['input', 'change', 'click', 'pointerdown', 'pointerup', 'keydown', 'wheel', 'resize', 'orientationchange', 'visibilitychange']) addEventListener(ev, invalidate, { capture: true, passive: true });
let rest = { line: '', detail: '' };
/** The status line (always on screen; two lines shown, the rest in Settings → Details). */
function status(s: string, detail = s) {
  invalidate();
  // The last settled status (not a job's progress line): what a finished background job (AO) goes back to.
  if (!/…/.test(s.split('\n')[0])) rest = { line: s, detail };
  $('status').textContent = s;
  $('status').title = detail;
  if (detail) $('details').textContent = detail;
}
/** An error toast (dismissible); a busy status ("…") under it is cleared, it no longer holds. */
function fail(s: string) {
  invalidate();
  if (s) splashDone(); // the message, not a load that no longer goes on
  $('error').textContent = s;
  $('toast').hidden = !s;
  if (s && /…$/.test($('status').textContent ?? '')) status(current ? `Lit by ${roomName(current.source.file)}` : 'Ready');
}
/** The first screen's load steps (index.html's #splash, painted before this script ran): step
 * `step` is running, `frac` of it done (the bar weighs the steps by their usual share of the
 * wait), `note` its line's text. Hidden for good once the model is lit (or on an error). */
const SPLASH = { app: [0, 0.05], engine: [0.05, 0.55], room: [0.6, 0.15], lit: [0.75, 0.25] } as const;
function splash(step: keyof typeof SPLASH, frac = 0, note?: string) {
  const box = $('splash');
  if (box.hidden) return;
  let seen = false;
  for (const li of $('splash-steps').querySelectorAll<HTMLLIElement>('li')) {
    const here = li.dataset.step === step;
    li.classList.toggle('now', here);
    li.classList.toggle('done', !seen && !here);
    seen ||= here;
    if (here && note) li.textContent = note;
  }
  const [at, share] = SPLASH[step];
  $<HTMLProgressElement>('splash-progress').value = at + share * Math.min(Math.max(frac, 0), 1);
}
function splashDone() {
  if ($('splash').hidden) return;
  $('splash').hidden = true;
  frameModel();
}
const params = new URLSearchParams(location.search);
const plural = (n: number, one: string, many = `${one}s`) => `${n} ${n === 1 ? one : many}`;

const HDRIS = ['venice', 'hall', 'sky', 'studio', 'esplanade'];
const LABELS: Record<string, string> = { venice: 'Venice', hall: 'Hall', sky: 'Sky', studio: 'Studio', esplanade: 'Esplanade' };
/** A room's name for the status line: a bundled HDRI's label, else its file name. */
function roomName(file: string) {
  return LABELS[file.replace(/\.exr$/, '')] ?? file;
}
for (const h of HDRIS) {
  $<HTMLSelectElement>('hdri').add(new Option(LABELS[h], h));
  const b = document.createElement('button');
  b.textContent = LABELS[h];
  b.dataset.hdri = h;
  b.setAttribute('aria-pressed', 'false');
  $('samples').appendChild(b);
}
/** The menu's entry for an environment that is not a bundled HDRI (a file, a scan). */
const otherEnv = new Option('', '', false, false);
otherEnv.hidden = true;
$<HTMLSelectElement>('hdri').add(otherEnv);

// ---------------------------------------------------------------------------------------------
// The 3-D view: one scene for the viewer (orbit camera, the environment as background) and the
// AR fallback (camera image behind, 3-DoF camera, the floor proxy's contact shadow).
const canvas = $<HTMLCanvasElement>('view');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
/** Drawing-buffer pixels per CSS pixel at most: 2 keeps a 3× phone at 4/9 of the fragments with no
 * visible loss at arm's length (?pixelcap= overrides). */
const PIXEL_CAP = Math.min(Math.max(Number(params.get('pixelcap') ?? 2) || 2, 0.5), 4);
let gl = renderer.getContext() as WebGL2RenderingContext;
const floatLinear = !!gl.getExtension('OES_texture_float_linear');
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(45, 1, 0.02, 100);
camera.position.set(0, 0.9, 3.2);
const controls = new OrbitControls(camera, canvas);
controls.target.set(0, 0.35, 0);
const material = paperMaterial();
const background = backgroundMaterial();
const bgBox = new THREE.Mesh(new THREE.BoxGeometry(50, 50, 50), background);
scene.add(bgBox);

/** A geometry standing on y = 0, centred on the y axis, `size` wide, with a unit `aoVertex`. */
function standing(g: THREE.BufferGeometry, size: number): THREE.BufferGeometry {
  g.computeBoundingBox();
  const b = g.boundingBox!;
  const s = size / Math.max(b.max.x - b.min.x, b.max.z - b.min.z, 1e-6);
  g.translate(-(b.min.x + b.max.x) / 2, -b.min.y, -(b.min.z + b.max.z) / 2).scale(s, s, s);
  if (!g.getAttribute('normal')) g.computeVertexNormals();
  g.setAttribute('aoVertex', new THREE.BufferAttribute(new Float32Array(g.getAttribute('position').count).fill(1), 1));
  return g;
}
const models: Record<string, () => Promise<THREE.BufferGeometry>> = {
  teapot: async () => standing(new TeapotGeometry(0.5, 12), 1.2),
  sphere: async () => standing(new THREE.SphereGeometry(0.6, 96, 48), 1.2),
  dragon: async () => {
    // npm's Stanford dragon at its coarsest resolution (res4), the same file the CLI bundles. A
    // server may send it with Content-Encoding: gzip (vite preview does), and the browser then
    // hands over the PLY itself: unpack only what still starts with gzip's magic bytes.
    const bytes = await fetchBytes('./models/dragon_vrip_res4.ply.gz');
    const plain = bytes[0] === 0x1f && bytes[1] === 0x8b ? gunzipSync(bytes) : bytes;
    const ply = new PLYLoader().parse(plain.slice().buffer as ArrayBuffer);
    ply.deleteAttribute('color');
    return standing(ply, 1.2);
  },
};
const group = new THREE.Group();
const mesh = new THREE.Mesh<THREE.BufferGeometry, THREE.Material>(new THREE.BufferGeometry(), material);
group.add(mesh);
scene.add(group);
/** The lights found in the environment (issue 18): their direct light and shadows, the arrow. */
const rig = new LightRig();
group.add(rig.arrow);
let floor: THREE.Mesh | null = null;
let modelName = '';
/** The screens: home (the lit model, the three actions), scan (camera, coverage, Stop), ar (camera
 * + model, the toolbar). The settings sheet opens over any of them. */
let shown: 'home' | 'scan' | 'ar' = 'home';
/** The model on screen (modelName is set once its AO is baked). */
let modelInUse = '';

/** Uses model `name` (or a given geometry), baking its AO and its floor's contact shadow
 * (`bakeNow` false: shown without AO; bakeModel() adds it — the first lit frame need not wait). */
async function useModel(name: string, g?: THREE.BufferGeometry, bakeNow = true) {
  const geo = g ?? (await models[name]());
  modelInUse = name;
  mesh.geometry.dispose();
  mesh.geometry = geo;
  material.uniforms.useAoMap.value = 0;
  if (floor) group.remove(floor);
  floor = null;
  frameModel();
  if (bakeNow) await bakeModel(name);
}

/** AO directions per point (Settings → Model: more is smoother and slower). */
const aoSamples = () => Math.max(1, Math.min(4096, Math.round(Number($<HTMLSelectElement>('ao-samples').value) || 64)));
/** The geometry the AO in use was baked (or loaded) for. */
let aoFor: THREE.BufferGeometry | null = null;

/** Bakes AO for the model in use as an "ao" job in its own worker (progress on the status line,
 * Cancel stops it at once): the result is applied only to the geometry it was baked for, so a
 * cancelled bake, or one overtaken by a new model, leaves the AO in use as it was. */
async function bakeModel(name: string) {
  const geo = mesh.geometry;
  const n = geo.getAttribute('position').count;
  if (n > 60000) {
    modelName = name;
    aoNote = '';
    status(`${name}: ${n} vertices; AO is baked in the browser up to 60 000 (bake larger meshes with \`envlight bake-ao\` and load its .ao.json)`);
    return;
  }
  const samples = aoSamples();
  const j = beginJob(`Baking AO for ${name} (${samples} directions)`, () => {}, 'ao', `Adding soft shadows to the ${name}`);
  let b;
  try {
    b = await bake(geo, samples, 96, (d, t) => jobProgress(j, d, t), j.abort.signal);
  } catch (e) {
    if (e instanceof Cancelled || j.abort.signal.aborted) return;
    throw e;
  } finally {
    endJob(j);
  }
  if (mesh.geometry !== geo) return; // another model since: not for it
  geo.setAttribute('aoVertex', new THREE.BufferAttribute(b.vertex, 1));
  aoFor = geo;
  if (floor) group.remove(floor);
  floor = b.floor;
  floor.visible = mode === 'ar';
  group.add(floor);
  aoNote = `AO baked for ${name}: ${b.vertices} vertices + a 96² floor map, ${samples} directions each, in ${b.seconds.toFixed(2)} s`;
  // The status the bake's progress replaced (the maps' line, why a back end was not used), with the AO line.
  if (!job) status(rest.line || ($('status').textContent ?? ''), `${rest.detail.split('\n').filter((l) => !/^AO baked for/.test(l)).join('\n')}\n${aoNote}`);
  frameModel();
  modelName = name; // last: tests wait for it
}
let aoNote = '';

/** The canvas fills the viewport in CSS pixels (setSize writes its style) and draws at
 * min(devicePixelRatio, PIXEL_CAP) buffer pixels per CSS pixel. */
function resize() {
  renderer.setPixelRatio(Math.min(devicePixelRatio, PIXEL_CAP));
  // On the scan screen the canvas is the small preview of the lit model (#view.preview: a
  // corner above the Stop button, clear of the camera's centre); elsewhere the whole viewport.
  const preview = shown === 'scan';
  canvas.classList.toggle('preview', preview);
  const [w, h] = preview ? [previewSize(), previewSize()] : [innerWidth, innerHeight];
  renderer.setSize(w, h, true);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  if (passthrough && arCamera) camera.fov = passthrough.fit(arCamera.width, arCamera.height, canvas.width, canvas.height, arCamera.fov);
  frameModel();
}
addEventListener('resize', resize);
/** The scan screen's model preview: a square of at most 128 CSS px and 30 % of either side. */
const previewSize = () => Math.round(Math.min(128, 0.3 * innerWidth, 0.3 * innerHeight));

/** The band of the screen (CSS px, [top, bottom]) between the status line at its tallest (two
 * lines and a bar, 58 px) and the dock: where the model and its overlays go, never over text. */
function freeBand(W = innerWidth, H = innerHeight, docked = [...$('dock').children].filter((e) => (e as HTMLElement).offsetParent !== null)): [number, number] {
  const sl = $('statusline').getBoundingClientRect();
  const top = Math.min(Math.max(sl.bottom, sl.top + 58) + 8, H / 3);
  const bottom = Math.max(Math.min(H, ...docked.map((e) => e.getBoundingClientRect().top)) - 8, top + H / 4);
  return [top, bottom];
}

/** The sun arrow's points on screen (CSS px): its start, its tip and the rim of its head. */
function arrowPoints(start: THREE.Vector3, dir: THREE.Vector3, len: number, head: number, width: number): [number, number][] {
  const r = canvas.getBoundingClientRect();
  const side = new THREE.Vector3().crossVectors(dir, camera.getWorldDirection(new THREE.Vector3())).normalize().multiplyScalar(width / 2);
  const tip = start.clone().addScaledVector(dir, len);
  const base = start.clone().addScaledVector(dir, Math.max(len - head, 0));
  return [start, tip, base.clone().add(side), base.clone().sub(side)].map((v) => {
    const p = v.clone().project(camera);
    return [r.left + ((p.x + 1) / 2) * r.width, r.top + ((1 - p.y) / 2) * r.height];
  });
}

/** Keeps the sun arrow (placed by the rig just outside the model, towards the light) inside the
 * free band, clear of the status line and the dock: its start slides back towards the model's
 * centre (the arrow then comes out of the model) and it shortens, until every point of it is in
 * the band; if none fits it is hidden. */
function fitArrow() {
  const a = rig.arrow;
  if (!a.visible || shown === 'scan' || mode === 'xr') return;
  const [top, bottom] = freeBand();
  const W = innerWidth;
  const ok = (pts: [number, number][]) => pts.every(([x, y]) => x >= 4 && x <= W - 4 && y >= top && y <= bottom);
  const { center, radius } = rig.arrowAt;
  const dir = rig.dir(0);
  const scale = group.getWorldScale(new THREE.Vector3()).x;
  const fit = (s: number, k: number) => ok(arrowPoints(center.clone().addScaledVector(dir, s * radius), dir, 0.8 * k * radius, 0.25 * k * radius, 0.12 * k * radius));
  if (fit(1.05, 1)) return;
  // Largest start distance (1.05 → 0 radii) and length (1 → 0.4) that fit, coarse to fine.
  let best: [number, number] | null = null;
  for (const k of [1, 0.8, 0.6, 0.4]) {
    for (let s = 1.05; s >= 0 && !best; s -= 0.15) if (fit(s, k)) best = [s, k];
    if (best) break;
  }
  if (!best) {
    a.visible = false;
    return;
  }
  const [s, k] = best;
  const start = center.clone().addScaledVector(dir, s * radius);
  a.position.copy(group.worldToLocal(start));
  a.setLength((0.8 * k * radius) / scale, (0.25 * k * radius) / scale, (0.12 * k * radius) / scale);
}

/** In the viewer, the model is framed in the part of the screen the status line (at its tallest)
 * and the dock leave free: the projection is shifted (setViewOffset) to that band's centre and the camera
 * backs off until the model's bounding sphere fits it. */
function frameModel() {
  invalidate();
  camera.clearViewOffset();
  if (mode !== 'viewer') {
    camera.updateProjectionMatrix();
    return;
  }
  const preview = shown === 'scan';
  const W = preview ? previewSize() : innerWidth;
  const H = preview ? previewSize() : innerHeight;
  const docked = [...$('dock').children].filter((e) => (e as HTMLElement).offsetParent !== null);
  // The status line's tallest (two lines and a progress bar, 58 px) is kept free, so the model
  // does not move as jobs come and go or the text wraps.
  const [top, bottom] = preview ? [0, H] : freeBand(W, H, docked);
  const free = bottom - top;
  camera.setViewOffset(W, H, 0, H / 2 - (top + bottom) / 2, W, H);
  const box = new THREE.Box3().setFromObject(mesh);
  if (box.isEmpty()) return camera.updateProjectionMatrix();
  const sphere = box.getBoundingSphere(new THREE.Sphere());
  const t = Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2);
  const half = Math.atan(Math.min((t * free) / H, (t * W) / H));
  const dist = (sphere.radius / Math.sin(half)) * 1.04;
  const dir = camera.position.clone().sub(controls.target).normalize();
  controls.target.copy(sphere.center);
  camera.position.copy(sphere.center).addScaledVector(dir, dist);
  camera.updateProjectionMatrix();
}

// ---------------------------------------------------------------------------------------------
// Lost GPU context: say so, keep everything, re-upload when the browser gives it back.
let contextLost = false;
canvas.addEventListener('webglcontextlost', (e) => {
  e.preventDefault(); // asks the browser to restore it
  contextLost = true;
  dropDevices();
  fail('The GPU context was lost (the browser or the system reset the GPU). Your maps and scan are kept; the view comes back when the GPU does — reload the page if it does not.');
});
canvas.addEventListener('webglcontextrestored', () => {
  contextLost = false;
  gl = renderer.getContext() as WebGL2RenderingContext;
  for (const m of [material, background]) for (const u of Object.values(m.uniforms)) if (u.value instanceof THREE.Texture) u.value.needsUpdate = true;
  if (floor) ((floor.material as THREE.ShaderMaterial).uniforms.shadow.value as THREE.Texture).needsUpdate = true;
  fail('');
  status('The GPU context was restored; the view is back.');
});

// ---------------------------------------------------------------------------------------------
// Environment and maps.
let env: Pkg.Map | null = null;
let envName = '';
/** The environment in use: a new id for every environment set, its file name and SHA-256 (of the
 * file's bytes; for a scan, of its f32 EXR export). */
let envSource = { id: 0, file: '', sha256: '' };
let result: Result | null = null;
/** Maps in use as files (name → bytes), in maps.json order: what Export writes. */
let mapFiles: [string, Uint8Array][] = [];
/** Decoded maps in use (irradiance first), the size and the environment they came from. */
let current: { maps: Pkg.Map[]; exponents: number[]; size: number; source: typeof envSource; quick: boolean } | null = null;

/** Sets the environment (background and tone-mapping statistics); `bytes` are what its hash
 * names (the file as read). Picks it in the Environment menu: a bundled HDRI by name, anything
 * else under its own entry, so choosing an HDRI again always loads it. */
async function setEnv(m: Pkg.Map, name: string, bytes?: Uint8Array, hash = true) {
  const w = await wasm();
  env = m;
  envName = name;
  envSource = { id: envSource.id + 1, file: name, sha256: hash ? w.sha256(bytes ?? m.toExr(false)) : '' };
  const bundled = HDRIS.find((h) => `${h}.exr` === name);
  const menu = $<HTMLSelectElement>('hdri');
  otherEnv.hidden = !!bundled;
  if (!bundled) otherEnv.text = otherEnv.value = name;
  menu.value = bundled ?? name;
  for (const b of $('samples').querySelectorAll('button')) b.setAttribute('aria-pressed', String(b.dataset.hdri === bundled));
  await viewOf(m, envSource.id);
  if (!current) showView();
}

/** The lights of the maps in use (envlight_core::lights with its defaults) and those maps with
 * the lights' part taken out, both computed in a worker ("lights") when a set of full maps
 * arrives with its environment (not for quick maps, nor for a scan's live refreshes); until they
 * come the model is lit by the full maps, without the lights' shadows. `maps` is the set they
 * belong to: a result for another set (a newer room, size or lobe list) is dropped. */
let found: { id: number; maps: Pkg.Map[] | null; list: FoundLight[]; stop: string; ms: number; removeMs: number; rem: Float32Array[] } = { id: -1, maps: null, list: [], stop: '', ms: 0, removeMs: 0, rem: [] };
/** The set of maps whose lights the worker is searching (null: none). */
let lightsFor: Pkg.Map[] | null = null;
function searchLights() {
  if (!current || current.quick || !env || envSource.id !== current.source.id) return;
  const { maps, exponents, source } = current;
  if (found.maps === maps || lightsFor === maps) return; // done, or running
  if (lightsFor) cancelWorker('lights'); // a search for maps no longer in use
  lightsFor = maps;
  const data = (m: Pkg.Map): MapData => ({ layout: m.layout, width: m.width, height: m.height, rgb: m.rgb }); // rgb: a fresh copy, transferred
  const job = { op: 'lights' as const, env: data(env), maps: maps.map((m, i) => ({ ...data(m), shininess: i === 0 ? -1 : exponents[i] })) };
  runInWorker<{ json: string; rem: Float32Array[]; ms: number; removeMs: number }>(job, [job.env.rgb.buffer, ...job.maps.map((m) => m.rgb.buffer)], undefined, 'lights')
    .then((r) => {
      const j = JSON.parse(r.json) as { lights: FoundLight[]; report: { stop: string } };
      return { id: source.id, maps, list: j.lights, stop: j.report.stop, ms: r.ms, removeMs: r.removeMs, rem: r.rem };
    })
    .catch((e) => (e instanceof Cancelled ? null : { id: source.id, maps, list: [], stop: `not searched: ${(e as Error).message ?? e}`, ms: 0, removeMs: 0, rem: [] }))
    .then((f) => {
      if (lightsFor === maps) lightsFor = null;
      if (!f || current?.maps !== maps) return; // cancelled, or other maps since
      found = f;
      useLobe();
    });
}

/** The background and tone mapping of environment `id`; shown with its maps (showView), so the
 * model is never seen lit by one room in front of another. */
let pendingView: { id: number; tex: THREE.Texture; scale: number; white2: number } | null = null;
async function viewOf(m: Pkg.Map, id: number) {
  if (m.layout === 'angular' && m.width <= 1024) {
    const [scale, white2] = m.reinhard(0.18); // the core's Reinhard 2002 statistics
    pendingView = { id, tex: mapTexture(m.rgb, m.width, m.height, floatLinear), scale, white2 };
    return;
  }
  // Any other room is resampled to a 512² angular copy in a worker ("view"; 0.23 s of the page's
  // thread for a 512×256 room on this VM when it ran here). setEnv waits for it, so its maps,
  // computed after, are never shown in front of another room.
  const rgb = m.rgb; // a fresh copy, transferred
  const r = await runInWorker<{ rgb: Float32Array; width: number; scale: number; white2: number }>({ op: 'view', size: 512, layout: m.layout, width: m.width, height: m.height, rgb }, [rgb.buffer], undefined, 'view');
  if (envSource.id !== id) return; // another room since
  pendingView = { id, tex: mapTexture(r.rgb, r.width, r.width, floatLinear), scale: r.scale, white2: r.white2 };
}
function showView(id = pendingView?.id) {
  if (!pendingView || pendingView.id !== id) return;
  invalidate();
  background.uniforms.env.value = pendingView.tex;
  for (const mat of [material, background]) {
    mat.uniforms.scale.value = pendingView.scale;
    mat.uniforms.white2.value = pendingView.white2;
  }
}

async function loadEnv(bytes: Uint8Array, name: string) {
  const w = await wasm();
  const m = w.readMap(bytes, name);
  // The reader's note (non-finite or negative values cleared) is for Settings → Details, not the status line.
  if (m.note) $('details').textContent = m.note;
  await setEnv(m, name, bytes);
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

/** The remainder's irradiance at the floor's normal (+z: the angular map's centre, as the floor
 * shader's bilinear lookup reads it) and its maps' source id. */
let floorEd: { id: number; rgb: [number, number, number] } = { id: -1, rgb: [0, 0, 0] };
function useLobe() {
  if (!current) return;
  invalidate();
  const i = Math.min(Number($<HTMLSelectElement>('lobe').value || 1), current.maps.length - 1);
  searchLights();
  // With lights: the remainder's maps (the lights' excess taken out in the worker, engine.rs without_sources).
  const R = found.maps === current.maps && found.rem.length === current.maps.length ? found.rem : null;
  const m0 = current.maps[0];
  const irr = R ? R[0] : m0.rgb;
  const ms = current.maps[Math.max(i, 0)];
  const spec = i > 0 ? (R ? R[i] : ms.rgb) : irr;
  const irrTex = mapTexture(irr, m0.width, m0.height, floatLinear);
  material.uniforms.irradiance.value = irrTex;
  material.uniforms.specular.value = i > 0 ? mapTexture(spec, ms.width, ms.height, floatLinear) : irrTex;
  material.uniforms.shininess.value = current.exponents[i] ?? 1;
  lighting.irradianceRem.value = irrTex;
  rig.set(R ? found.list : []);
  const c = [0, 0, 0] as [number, number, number];
  const w = m0.width;
  for (const [x, y] of [[w / 2 - 1, w / 2 - 1], [w / 2, w / 2 - 1], [w / 2 - 1, w / 2], [w / 2, w / 2]]) for (let ch = 0; ch < 3; ch++) c[ch] += irr[3 * (Math.floor(y) * w + Math.floor(x)) + ch] / 4;
  floorEd = { id: current.source.id, rgb: c };
}

/** Milliseconds from navigation to the first maps on the model, and to maps of the chosen size. */
const timing = { wasm: 0, model: 0, room: 0, firstLit: 0, fullMaps: 0 };
let litOnce = () => {};
const firstMaps = new Promise<void>((r) => (litOnce = r));
function setMaps(maps: Pkg.Map[], exponents: number[], files: [string, Uint8Array][], source: typeof envSource, quick = false) {
  current = { maps, exponents, size: maps[0]?.width ?? 0, source, quick };
  invalidate();
  timing.firstLit ||= performance.now();
  litOnce();
  splashDone();
  if (!quick) timing.fullMaps ||= performance.now();
  mapFiles = files;
  const lobe = $<HTMLSelectElement>('lobe');
  const keep = lobe.value;
  lobe.innerHTML = '';
  // Words first (what a highlight looks like), the exponent after them for those who know it.
  const shine = (e: number) => (e < 30 ? 'Soft' : e < 150 ? 'Medium' : e < 1000 ? 'Sharp' : 'Mirror');
  const words = exponents.slice(1).map(shine);
  for (let i = 1; i < maps.length; i++) {
    // A word said twice gets a number (two "Soft" highlights); the exponent is the option's title.
    const w = words[i - 1];
    const o = new Option(words.filter((x) => x === w).length > 1 ? `${w} ${words.slice(0, i).filter((x) => x === w).length}` : w, String(i));
    o.title = `Phong exponent ${exponents[i]}`;
    lobe.add(o);
  }
  if ([...lobe.options].some((o) => o.value === keep)) lobe.value = keep;
  useLobe();
  showView(source.id);
  $<HTMLButtonElement>('ar').disabled = false;
}

/** The CPU worker's method (Settings): the fast one to a 1e-4 tolerance, or the paper's exact sums. */
const method = () => ($<HTMLSelectElement>('method').value === 'exact' ? 'exact' : 'fast');

function parseShininess(): number[] {
  const s = $<HTMLInputElement>('shininess').value.split(',').map((v) => Number(v.trim()));
  if (s.some((v) => !Number.isFinite(v) || v < 0) || s.length === 0 || s.length > 8) {
    throw new Error('shininess: 1 to 8 numbers ≥ 0, comma separated');
  }
  return s;
}

/** The maps as files, maps.json naming the environment they came from. */
async function mapsFrom(r: MapsLike, source: typeof envSource, withFiles = true) {
  const w = await wasm();
  const maps: Pkg.Map[] = [];
  const exps: number[] = [];
  const files: [string, Uint8Array][] = [];
  for (let i = 0; i < r.count; i++) {
    const m = r.map(i);
    maps.push(m);
    exps.push(r.exponent(i));
    if (withFiles) files.push([r.fileName(i), m.toExr(false)]);
  }
  // Untagged when the room has no digest (a scan's live maps: never written as files).
  const json = source.sha256 ? w.tagMapsJson(r.mapsJson(), source.file, source.sha256) : r.mapsJson();
  if (withFiles) files.push(['maps.json', new TextEncoder().encode(json)]);
  // The lobes the quadrature check flags (a lobe narrower than the map's pixels aliases).
  const aliased = (JSON.parse(json).lobes as { lobe: { shininess?: number }; warning?: string | null }[]).filter((l) => l.warning).map((l) => l.lobe?.shininess);
  return { maps, exps, files, aliased };
}

// ---------------------------------------------------------------------------------------------
// One job at a time: computing maps or processing a scan ("maps" jobs), and baking AO ("ao"
// jobs: they touch only the model, so they run beside a maps job). A new job cancels the running
// one of its kind (the status says so); Cancel stops the job the status line shows (the latest
// started) and keeps what is in use. Results carry what they were computed from and are only
// applied while it is still the one in use.
type JobKind = 'maps' | 'ao';
interface Job {
  id: number;
  kind: JobKind;
  what: string;
  /** What the status line says of it: plain words (`what`, with sizes and files, is in Details). */
  say: string;
  abort: AbortController;
  t0: number;
  /** The last progress shown (fraction, null = not yet) and its line, to show again when the
   * job it was hidden behind ends. */
  frac: number | null;
  /** What the bar measures now (its estimate starts again when that changes: the probes, the quick maps, the full maps). */
  stage: string;
  line: string;
  /** The line with the technical names (Settings → Details). */
  detail: string;
  /** What this job cancelled when it began ("" if nothing). */
  cancelled: string;
}
/** The running maps job and AO job (at most one of each). */
let job: Job | null = null;
let aoJob: Job | null = null;
let jobs = 0;
/** What the last new job cancelled ("" if nothing). */
let lastCancelled = '';
const slot = (k: JobKind) => (k === 'maps' ? job : aoJob);
function setSlot(k: JobKind, j: Job | null) {
  if (k === 'maps') job = j;
  else aoJob = j;
}
/** The job the status line shows: the latest started of those running. */
function shownJob(): Job | null {
  return [job, aoJob].filter((j): j is Job => !!j).sort((x, y) => y.id - x.id)[0] ?? null;
}
/** The status line's bar and Cancel for the shown job (hidden when none runs). */
function showJobBar() {
  const j = shownJob();
  $('cancel').hidden = !j;
  $('cancel').setAttribute('aria-label', j ? `Cancel: ${j.what}` : 'Cancel the running job');
  const bar = $<HTMLProgressElement>('progress');
  bar.hidden = !j;
  if (!j) return;
  if (j.frac === null) bar.removeAttribute('value'); // indeterminate until the first progress report
  else bar.value = j.frac;
  if (j.line) status(j.line, j.detail || j.line);
}

function beginJob(what: string, onCancel: () => void = () => {}, kind: JobKind = 'maps', say = what): Job {
  const old = slot(kind);
  old?.abort.abort();
  const cancelled = old?.what ?? '';
  if (kind === 'maps') lastCancelled = cancelled; // what the maps' status lines name
  const j: Job = { id: ++jobs, kind, what, say, abort: new AbortController(), t0: performance.now(), frac: null, stage: say, line: '', detail: '', cancelled };
  j.abort.signal.addEventListener('abort', onCancel, { once: true });
  setSlot(kind, j);
  j.line = `${say}…`;
  j.detail = `${what}…${cancelled ? `\n(cancelled: ${cancelled})` : ''}`;
  showJobBar();
  return j;
}

/** Progress of `j`: the bar, and an estimate from the rate so far (on the status line if `j` is the job it shows). */
function jobProgress(j: Job, done: number, total: number, label = j.what, say = j.say) {
  if (slot(j.kind) !== j || total <= 0) return;
  if (say !== j.stage) {
    j.stage = say;
    j.t0 = performance.now(); // the estimate is of this stage, from its own start
  }
  const f = Math.min(done / total, 1);
  const el = (performance.now() - j.t0) / 1e3;
  const left = f > 0 && el > 0.5 ? (el * (1 - f)) / f : NaN;
  const eta = Number.isFinite(left) ? (left < 1 ? ' · almost done' : ` · about ${left < 90 ? `${Math.ceil(left)} s` : `${Math.ceil(left / 60)} min`} left`) : '';
  j.frac = f;
  j.line = `${say}… ${Math.round(100 * f)} %${eta}`;
  j.detail = `${label}… ${Math.round(100 * f)} %${eta}${j.cancelled ? `\n(cancelled: ${j.cancelled})` : ''}`;
  if (shownJob() === j) showJobBar();
}

function endJob(j: Job) {
  if (slot(j.kind) !== j) return;
  setSlot(j.kind, null);
  const next = shownJob();
  $('cancel').hidden = !next;
  $('progress').hidden = !next;
  if (next) {
    // The other job goes on: its bar again (its line only if the ended job's status was a busy one).
    const busy = /…/.test($('status').textContent ?? '');
    const line = next.line;
    if (!busy) next.line = '';
    showJobBar();
    next.line = line;
  }
}

/** Stops the job the status line shows (the Cancel button); what is in use stays. */
function cancelJob(j = shownJob()) {
  if (!j) return;
  j.abort.abort();
  endJob(j);
  const room = current ? roomName(current.source.file) : '';
  status(
    j.kind === 'ao' ? `Cancelled. The model keeps ${aoFor === mesh.geometry ? 'the shadows it had' : 'no soft shadows'}.` : `Cancelled. ${current ? `The model stays lit by ${room}.` : ''}`,
    j.kind === 'ao'
      ? `Cancelled: ${j.what}. The model keeps ${aoFor === mesh.geometry ? 'the AO it had' : 'no AO'}.`
      : `Cancelled: ${j.what}. ${current ? `The model keeps the maps of ${current.source.file}.` : ''}`,
  );
}

/** The CPU worker's cheaper method for the page's own small sets (the quick and the live maps):
 * the exact sums cost input × output pixels × maps — about 2e9 a second on one core here
 * natively, half that in wasm — while the fast method has fixed costs that dominate small maps
 * (one core, 3 lobes + irradiance, from a map of the same size: 64² exact 0.02 s, fast 0.19 s;
 * 128² exact 0.31 s, fast 2.6 s; 256² exact ≈ 5 s, fast 1.2 s). Below 1e9 products the exact
 * method is both exact and cheaper. */
function cheaperMethod(inputPixels: number, n: number, maps: number): 'exact' | 'fast' {
  return inputPixels * validPixels('angular', n, n) * maps <= 1e9 ? 'exact' : 'fast';
}

/** Maps ladder: a quick 32² set from a 128² copy of the room on the CPU worker (lit in about a
 * second), then the chosen size from the full map on the chosen back end; each step replaces the
 * last if the room is unchanged. */
async function compute(size = Number($<HTMLSelectElement>('size').value), quiet = false) {
  if (!env) throw new Error('no environment: choose a room or open a file first');
  const shininess = parseShininess();
  const source = envSource;
  const input = env;
  const backend = $<HTMLSelectElement>('backend').value as Backend;
  if (quiet) {
    // The live scan's small maps: never in place of a job a person started.
    if (job) return;
    const r = await convolve(input, size, shininess, backend, () => {}, 'auto', undefined, method());
    if (envSource.id !== source.id) return;
    const { maps, exps, files } = await mapsFrom(r.maps, source);
    setMaps(maps, exps, files, source);
    return;
  }
  fail('');
  // Refused before the quick maps too: a set that cannot finish is not started.
  const need = memoryNeeded(input.width * input.height, size, shininess.length + 1);
  if (need > memoryBudget()) await convolve(input, size, shininess, backend); // throws its message
  const room = roomName(source.file);
  const j = beginJob(`Lighting the model with ${source.file} (${size}² maps)`, () => {}, 'maps', `Lighting the model with ${room}`);
  const steps: [Pkg.Map, number, boolean][] = [];
  // Quick maps first whenever the room is larger than the quick copy (the cost is input × output pixels).
  if (input.width * input.height > 2 * 128 * 128) steps.push([input.resample('angular', 128), Math.min(size, 32), true]);
  steps.push([input, size, false]);
  try {
    for (const [map, n, quick] of steps) {
      const label = quick ? `Quick maps from ${source.file}` : `${n}² maps from ${source.file}`;
      const say = quick ? `Lighting the model with ${room}: a first look` : `Lighting the model with ${room}`;
      jobProgress(j, 0, 1, label, say);
      // The quick set always on the CPU worker (the cheaper method): a GPU's start-up (device,
      // shaders) costs more than these few thousand pixels.
      // auto first measures this device (once a session): said as such, not as "0 %" of the maps.
      const onProgress = (d: number, t: number, stage?: 'probe') =>
        stage === 'probe' ? jobProgress(j, d, t, `${label}: measuring this device's back ends first (auto, once)`, `${say}: testing this device's speed first`) : (quick && splash('lit', d / t), jobProgress(j, d, t, label, say));
      const r = await convolve(map, n, shininess, quick ? 'cpu' : backend, onProgress, 'auto', j.abort.signal, quick ? cheaperMethod(validPixels(map.layout, map.width, map.height), n, shininess.length + 1) : method());
      if (j.abort.signal.aborted || envSource.id !== source.id) return; // a newer job or room: drop it
      result = r;
      const { maps, exps, files, aliased } = await mapsFrom(r.maps, source);
      setMaps(maps, exps, files, source, quick);
      const note = aliased.length ? `\nNote: s = ${aliased.join(', ')} is sharper than ${n}² maps can show without aliasing; a larger map size (Settings) shows it properly.` : '';
      // The line in plain words; sizes, back ends and the aliasing note in Details.
      status(
        quick ? `Lit by ${room} (a first look); sharpening…` : `Lit by ${room}`,
        `${quick ? `Quick maps; refining to ${size}²` : `${r.maps.count} maps ${n}² from ${source.file}`} in ${r.seconds.toFixed(2)} s on ${r.backend}: ${r.adapter}` +
          (r.choice && !quick ? `\n${r.choice}` : '') +
          (r.skipped ? `\n(not used: ${r.skipped})` : '') +
          (lastCancelled ? `\n(cancelled: ${lastCancelled})` : '') +
          note +
          (aoNote ? `\n${aoNote}` : ''),
      );
    }
  } catch (e) {
    if (e instanceof Cancelled || j.abort.signal.aborted) return;
    throw e;
  } finally {
    endJob(j);
  }
}

// Fixed timestamps and no compression: the same content always gives the same zip, byte for byte.
const ZIP_TIME = new Date('2026-01-01T00:00:00Z');

function download(bytes: Uint8Array, name: string, type = 'application/zip') {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(new Blob([bytes as BlobPart], { type }));
  a.download = name;
  a.click();
}

/** The environment in use (the scan's map, an HDRI) as .exr (f32) or Radiance .hdr, for other tools. */
function exportEnv(kind: 'exr' | 'hdr') {
  if (!env) throw new Error(current ? 'the imported maps came without their environment: there is no room to export' : 'no environment loaded');
  const bytes = kind === 'exr' ? env.toExr(false) : env.toHdr();
  download(bytes, `envlight-environment.${kind}`, kind === 'exr' ? 'image/x-exr' : 'image/vnd.radiance');
}

function exportMaps() {
  if (!mapFiles.length) throw new Error('compute or import maps first');
  const files: Record<string, [Uint8Array, { level: 0; mtime: Date }]> = {};
  for (const [name, bytes] of mapFiles) files[name] = [bytes, { level: 0, mtime: ZIP_TIME }];
  const zip = zipSync(files);
  download(zip, 'envlight-maps.zip');
  return zip;
}

/** "Export for engines" (issue 17 §4): one zip with the maps in use as KTX2 cube maps (the CLI's
 * `envlight export MAPS --format ktx2` files, R32G32B32A32_SFLOAT, y-up, shininess levels as mips;
 * engine.rs), the environment's SH irradiance probe as three.js LightProbe JSON (`envlight export
 * ENV --sh three`), and the model as a .glb with its AO (three's GLTFExporter: a lightmap as the
 * occlusion texture on TEXCOORD_1, per-vertex AO as COLOR_0, which glTF multiplies into the base
 * colour, as the CLI's export-scene does). */
async function exportEngines(): Promise<Uint8Array> {
  if (!current) throw new Error('compute or import maps first');
  const w = await wasm();
  const m0 = current.maps[0];
  const all = new Float32Array(m0.width * m0.height * 3 * current.maps.length);
  current.maps.forEach((m, i) => all.set(m.rgb, i * m0.width * m0.height * 3));
  const k = w.engineKtx2(m0.layout, m0.width, m0.height, all, Float64Array.from(current.exponents.slice(1)), false);
  const nSpec = Number(new DataView(k.buffer, k.byteOffset, 8).getBigUint64(0, true));
  const files: Record<string, [Uint8Array, { level: 0; mtime: Date }]> = {};
  const put = (n: string, b: Uint8Array) => (files[n] = [b, { level: 0, mtime: ZIP_TIME }]);
  if (nSpec) put('specular_phong.ktx2', k.slice(8, 8 + nSpec));
  put('irradiance.ktx2', k.slice(8 + nSpec));
  const listed = Object.keys(files);
  if (env && envSource.id === current.source.id) {
    put('lightprobe.json', new TextEncoder().encode(w.threeProbeJson(env.layout, env.width, env.height, env.rgb, current.source.file)));
    listed.push('lightprobe.json');
  }
  put('model.glb', await modelGlb());
  listed.push('model.glb');
  const about = {
    generator: 'envlight web app: Export for engines',
    environment: current.source,
    files: listed,
    ktx2: 'as envlight export MAPS --format ktx2: R32G32B32A32_SFLOAT cube maps, y-up (engine (x, y, z) = envlight (x, z, -y)), specular_phong.ktx2 mip k = the k-th sharpest Phong lobe (envlight:levels)',
    sh: 'as envlight export ENV --sh three: order 2, no window; three.js LightProbe (ObjectLoader JSON)',
    glb: `the model in use; AO ${aoMapFor === mesh.geometry ? 'lightmap as occlusionTexture (TEXCOORD_1)' : 'per vertex as COLOR_0'}; baseColorFactor = kd, metallic 0, roughness = sqrt(2/(s+2)) of the specular map's Phong exponent s (the Blinn-Phong relation; envlight export-scene maps by lobe half-width instead, and adds ks through KHR_materials_specular: not done here)`,
  };
  put('engines.json', new TextEncoder().encode(JSON.stringify(about, null, 2)));
  const zip = zipSync(files);
  download(zip, 'envlight-engines.zip');
  return zip;
}

/** The model in use as a binary glTF with its AO, y-up metres as shown in the viewer. */
async function modelGlb(): Promise<Uint8Array> {
  const { GLTFExporter } = await import('three/examples/jsm/exporters/GLTFExporter.js');
  const g = new THREE.BufferGeometry();
  const src = mesh.geometry;
  g.setAttribute('position', src.getAttribute('position').clone());
  if (src.getAttribute('normal')) g.setAttribute('normal', src.getAttribute('normal').clone());
  if (src.index) g.setIndex(src.index.clone());
  const kd = material.uniforms.kd.value as number;
  const s = material.uniforms.shininess.value as number;
  const mat = new THREE.MeshStandardMaterial({ color: new THREE.Color(kd, kd, kd), metalness: 0, roughness: Math.min(1, Math.sqrt(2 / (s + 2))) });
  if (aoMapFor === mesh.geometry && aoMap && src.getAttribute('uv1')) {
    g.setAttribute('uv1', src.getAttribute('uv1').clone());
    g.setAttribute('uv', src.getAttribute('uv1').clone()); // glTF numbers UV sets from 0
    mat.aoMap = aoMap.png;
    mat.aoMap.channel = 1;
  } else {
    const ao = src.getAttribute('aoVertex');
    const c = new Float32Array(3 * ao.count);
    for (let i = 0; i < ao.count; i++) c.fill(ao.getX(i), 3 * i, 3 * i + 3);
    g.setAttribute('color', new THREE.BufferAttribute(c, 3));
    mat.vertexColors = true;
  }
  const out = new THREE.Mesh(g, mat);
  out.name = modelName || modelInUse;
  const r = await new GLTFExporter().parseAsync(out, { binary: true });
  return new Uint8Array(r as ArrayBuffer);
}

/** An AO lightmap from `envlight bake-ao` (NAME.ao.exr, AO in every channel, row 0 at v = 0 of the
 * mesh's TEXCOORD_1) as the texture the material samples, and an 8-bit copy for the glb. */
let aoMap: { tex: THREE.DataTexture; png: THREE.Texture; size: number } | null = null;
let aoMapFor: THREE.BufferGeometry | null = null;

function unzip(zip: Uint8Array, name: string): Map<string, Uint8Array> {
  let entries: Record<string, Uint8Array>;
  try {
    entries = unzipSync(zip);
  } catch (e) {
    throw new Error(`${name}: not a readable zip (${(e as Error).message})`);
  }
  return new Map(Object.entries(entries));
}

/** Loads maps from a zip of maps.json + EXRs (this page's export or `envlight convolve`'s folder zipped). */
async function importMaps(entries: Map<string, Uint8Array>, name: string) {
  const w = await wasm();
  const base = (p: string) => p.split('/').pop()!;
  const byName = new Map([...entries].map(([k, v]) => [base(k), v]));
  const json = byName.get('maps.json')!;
  let meta: { lobes?: { file: string; lobe: { kind?: string; shininess?: number } | string }[]; environment?: { file?: string; sha256?: string } };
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
  // These maps replace whatever is running or shown; the room they came from is what their
  // maps.json names (it is not in the zip: the background is their sharpest map, nothing is recomputed).
  const j = beginJob(`Importing maps from ${name}`);
  endJob(j);
  const sharpest = exps.length > 1 ? 1 + exps.slice(1).indexOf(Math.max(...exps.slice(1))) : 0;
  env = null;
  envName = meta.environment?.file ?? name;
  envSource = { id: envSource.id + 1, file: envName, sha256: meta.environment?.sha256 ?? '' };
  otherEnv.hidden = false;
  otherEnv.text = otherEnv.value = `maps: ${name}`;
  $<HTMLSelectElement>('hdri').value = otherEnv.value;
  await viewOf(maps[sharpest], envSource.id);
  setMaps(maps, exps, files, envSource);
  status(`${plural(maps.length, 'map')} imported from ${name}${meta.environment?.file ? ` (made from ${meta.environment.file})` : ''}${lastCancelled ? `\n(cancelled: ${lastCancelled})` : ''}`);
}

/** A zip from the app or the CLI: maps (maps.json) or a capture (capture.json). */
async function importZip(zip: Uint8Array, name: string) {
  const entries = unzip(zip, name);
  const names = [...entries.keys()].map((k) => k.split('/').pop());
  if (names.includes('maps.json')) return importMaps(entries, name);
  if (entries.has('capture.json')) return importCapture(entries, name);
  throw new Error(`${name}: holds neither maps.json (maps) nor capture.json (a capture) at its top level`);
}

// ---------------------------------------------------------------------------------------------
// Scans: live from the camera, kept in IndexedDB, exported and imported as capture zips.
let session: ScanSession | null = null;
let scanning = false;
/** The running scan loop (stopScan waits for it to put its last frame in). */
let scanLoopDone: Promise<void> = Promise.resolve();
/** Why the scan loop should stop by itself ("" = go on). */
let autoStop = '';
let scanCamera: Camera | null = null;
let scanOrientation: Orientation | null = null;
let coverage = 0;
const scanSize = () => Number($<HTMLSelectElement>('scan-size').value);
const fov = () => {
  const v = Number($<HTMLInputElement>('fov').value);
  if (!(v >= 20 && v <= 150)) throw new Error('field of view: 20° to 150°');
  return v;
};

/** Draws the map so far (tone mapped; missing parts dark red) with the view direction marked. */
function drawLive(m: MergedLike, view: [number, number, number] | null, target: [number, number, number] | null) {
  const map = m.map;
  const n = map.width;
  const px = map.toneMapped(0.18, m.coverage); // the core's Reinhard 2002 on the covered part
  const c = $<HTMLCanvasElement>('live');
  c.width = c.height = n;
  const g = c.getContext('2d')!;
  const img = g.createImageData(n, n);
  img.data.set(px);
  for (let k = 0; k < n * n; k++) {
    if (px[4 * k + 3]) continue;
    const u = (2 * ((k % n) + 0.5)) / n - 1;
    const v = 1 - (2 * (Math.floor(k / n) + 0.5)) / n;
    img.data.set(u * u + v * v <= 1 ? [70, 10, 10, 255] : [0, 0, 0, 255], 4 * k); // missing: dark red
  }
  g.putImageData(img, 0, 0);
  const mark = (d: [number, number, number] | null, colour: string) => {
    if (!d) return;
    const r = Math.acos(Math.max(-1, Math.min(1, d[2]))) / Math.PI;
    const l = Math.hypot(d[0], d[1]) || 1;
    const x = ((d[0] / l) * r + 1) * 0.5 * n;
    const y = (1 - (d[1] / l) * r) * 0.5 * n;
    g.strokeStyle = colour;
    g.lineWidth = Math.max(1, n / 64);
    g.beginPath();
    g.arc(x, y, n / 24, 0, 2 * Math.PI);
    g.stroke();
  };
  mark(view, '#0f0');
  mark(target, '#ff0');
}

function viewDirection(): [number, number, number] | null {
  const q = scanOrientation?.get();
  return q ? qrot(cameraFromDevice(q), [0, 0, 1]) : null;
}

async function updateLive() {
  if (!session || !session.frames.length) return;
  // While scanning, the live maps' latest snapshot (holes filled; its coverage is the merge's, so
  // the missing parts still show) saves a read-back of its own when it is recent: one fewer turn
  // of the merge queue for the next refresh to wait for.
  const snap = live.snap;
  const m = scanning && snap && snap.gen === live.gen && performance.now() - snap.at < 1200 ? snap.m : await session.preview(false);
  const stats = JSON.parse(m.stats);
  coverage = stats.coverage_solid_angle;
  const view = viewDirection();
  const gd = guidance(m.coverage.rgb, m.map.width, view);
  drawLive(m, view, gd.target);
  $('coverage').textContent = `${(100 * coverage).toFixed(0)} % of the room · ${plural(session.frames.length, 'frame')}${scanning && gd.text ? `\n${gd.text}` : ''}${scanning && live.note ? `\n${live.note}` : ''}`;
  $('coverage').title = `merging on ${session.backend}${session.exposuresKnown ? '' : ' (exposures unknown: relative radiance)'}`;
  lastMissing = missingParts(m.coverage.rgb, m.map.width, view);
  if (scanning && coverage >= 0.98) autoStop = 'the whole sphere is covered';
}
/** What the scan so far lacks (the Stop check's words). */
let lastMissing: ReturnType<typeof missingParts> | null = null;
/** Below this share of the sphere, Stop first says what is missing and offers to scan on. */
const COVER_OK = 0.9;
/** Stop pressed: a scan that covers less than COVER_OK asks first (the camera keeps scanning
 * meanwhile); else, or on "Use it anyway", it is stopped and processed. */
async function askStop() {
  await updateLive().catch(() => {});
  if (coverage >= COVER_OK || !lastMissing) return stopScan('stopped by you');
  const pct = Math.floor(100 * coverage);
  $('covercheck-title').textContent = `Only ${pct}\u00a0% of the room is scanned`;
  $('covercheck-text').textContent = `${lastMissing.text} The light from what is missing is guessed, so the model may look flat or washed out. To fill it in, keep scanning and turn towards the yellow circle on the map.`;
  $('covercheck').hidden = false;
  $('scanbar').hidden = true;
  $('cover-more').focus();
}
function closeCoverCheck() {
  $('covercheck').hidden = true;
  $('scanbar').hidden = shown !== 'scan';
}

// ---------------------------------------------------------------------------------------------
// Maps that follow the scan: while scanning, the model (the small preview on the scan screen) is
// lit by maps of the scan so far, computed with the cheaper method (exact up to 128², fast above) in their own CPU worker ("live",
// so neither a person's maps job nor the scan's merge waits for it). Coalesced: a frame merged
// while a refresh runs marks one pending refresh (never more), started when the running one is
// done, so new frames supersede a refresh, they do not cancel it. Every refresh carries the
// scan's generation (a new one at each start, resume and stop): a stale result is dropped.
const live = {
  gen: 0,
  running: false,
  pending: false,
  /** Frames in the maps on the model. */
  applied: 0,
  refreshes: 0,
  dropped: 0,
  /** Per frame merged while scanning: ms from its merge to the maps that hold it on the model. */
  delays: [] as number[],
  /** Seconds of the last refresh's convolution in the worker, and its map size. */
  seconds: 0,
  size: 0,
  note: '',
  /** The last refresh by stage (ms): the merge's snapshot (waiting for the merge queue + read-back), the convolution (worker round trip), applying the maps. */
  stages: { queued: 0, preview: 0, convolve: 0, apply: 0 },
  /** The last snapshot of the merge (the live view draws it when it is recent). */
  snap: null as { m: MergedLike; at: number; gen: number } | null,
  /** auto's measurements this scan: a refresh's wall time (s) by size, smoothed, and the last one. */
  cost: new Map<number, number>(),
  last: null as { n: number; seconds: number; convolve: number } | null,
  /** The size of every refresh applied this generation (the tests print them). */
  sizes: [] as number[],
};
/** The live maps' refresh budget (s, a refresh's whole wall time: snapshot, convolution, applying):
 * a frame merged just after a refresh took its snapshot waits for that one and the next, so every
 * frame's maps are on the model within about twice this — the issue's 2 s, less a margin for
 * refreshes slower than the last (at 0.9 s a 64² scan reached a 2.00 s delay here, load 6–8). */
const LIVE_BUDGET = 0.75;
/** The live maps' tolerance (the fast method's): 1e-2 of the metric (|Δ| / (|exact| + 1 % of the
 * mean)), for a preview replaced within seconds by the next, and the final maps at 1e-4 after Stop
 * (a 256² → 256² set, 3 lobes + irradiance, in node here: 0.78 s at 1e-2, 1.07 s at 1e-4). */
const LIVE_TOLERANCE = 1e-2;
/** The sizes auto tries, largest first (the scan's own map size is added on top). */
const LIVE_LADDER = [192, 160, 128, 96, 64, 48, 32];
/** The cheaper CPU method's relative cost of an n² set from an n² map with `maps` maps (only
 * ratios are used: the worker's measured times scale by it): the exact sums at ~5e8 pixel products
 * a second, the fast method ~0.1 s + 2e-5 s per valid input pixel (wasm in node on this VM,
 * 160²–256²; its cost is not monotone below 160², where the exact sums are cheaper anyway). */
function liveModel(n: number, maps: number): number {
  const px = (Math.PI / 4) * n * n;
  return px * px * maps <= 1e9 ? (px * px * maps) / 5e8 : 0.1 + 2e-5 * px * (maps / 4);
}
/** The live maps' size (Settings → Scan, ?livesize=): "full" is the scan's map size (input and
 * output); a smaller size resamples the scan so far to it first (the cost is input × output);
 * "auto" (the default) the largest size whose predicted refresh fits LIVE_BUDGET: measured
 * refreshes at that size (smoothed), else the last refresh with its convolution scaled by
 * liveModel; nothing measured yet: 32². */
function liveSize(s: ScanSession): number {
  const v = $<HTMLSelectElement>('live-size').value;
  const N = s.header.mapSize;
  if (v === 'full') return N;
  if (v !== 'auto') return Math.min(Number(v) || 32, N);
  const last = live.last;
  if (!last) return Math.min(32, N);
  const maps = parseShininess().length + 1;
  const ladder = [N, ...LIVE_LADDER.filter((n) => n < N)];
  // The rest of a refresh (the merge's snapshot, the worker's round trip, filling holes,
  // applying) is taken as fixed; only the convolution scales.
  const predict = (n: number) => live.cost.get(n) ?? last.seconds - last.convolve + (last.convolve * liveModel(n, maps)) / liveModel(last.n, maps);
  // A size not measured yet must fit with a margin (×1.5; ×2.5 across a change of method, where
  // liveModel is roughest): a refresh slower than predicted delays its frames past 2 s.
  const method = (n: number) => cheaperMethod(validPixels('angular', n, n), n, maps);
  const margin = (n: number) => (live.cost.has(n) ? 1 : method(n) === method(last.n) ? 1.5 : 2.5);
  // Up one predicted-to-fit size at a time above the largest measured to fit (a misprediction
  // costs one slow refresh, not a run of them).
  const fits = ladder.filter((n) => predict(n) * margin(n) <= LIVE_BUDGET);
  const proven = Math.max(0, ...[...live.cost].filter(([, t]) => t <= LIVE_BUDGET).map(([n]) => n));
  return fits.filter((n) => n > proven).at(-1) ?? fits.find((n) => n <= proven) ?? ladder.at(-1)!;
}

/** Starts the "live" worker and runs a tiny convolution there (its wasm compiled and the fast
 * method's code warm), so the first maps of a scan cost what the later ones do. */
async function liveWarm() {
  try {
    const w = await wasm();
    const tiny = new w.Map('angular', 16, 16, new Float32Array(16 * 16 * 3).fill(1));
    await convolve(tiny, 8, parseShininess(), 'cpu', () => {}, 'auto', undefined, 'fast', 'live');
  } catch {
    // Best effort: the first refresh starts the worker itself.
  }
}

/** A new generation of live maps for the scan in `session` (a start or a resume). */
function liveBegin() {
  liveEnd();
  live.applied = session?.merged ?? 0;
  live.delays = [];
  live.sizes = [];
  live.cost = new Map();
  live.last = null;
  live.refreshes = live.dropped = 0;
  live.note = '';
  if (!session) return;
  session.onMerged = liveFrame;
  if (session.merged > 0) liveFrame(); // a resumed scan: its frames so far light the model at once
}

/** Ends the live maps of this generation (a refresh in flight is stopped and would be dropped). */
function liveEnd() {
  live.gen++;
  if (live.running) cancelWorker('live'); // else it stays, warm, for the next scan
  live.running = live.pending = false;
  if (session) session.onMerged = () => {};
}

/** A frame was merged: refresh now, or mark the one pending refresh. */
function liveFrame() {
  if (!scanning) return;
  if (live.running) live.pending = true;
  else void liveRefresh();
}

async function liveRefresh() {
  const gen = live.gen;
  const s = session;
  if (!s || !scanning) return;
  live.running = true;
  live.pending = false;
  try {
    const t0 = performance.now();
    const n = liveSize(s);
    // The snapshot without its holes filled (the merge's fill is a dilation over every pixel of
    // the full map on the page's thread, the dearest part of a snapshot): the worker fills them.
    const { m, frames, started } = await s.previewCounted(false);
    const t1 = performance.now();
    if (gen !== live.gen) return;
    live.snap = { m, at: t1, gen };
    const w = await wasm();
    const shininess = parseShininess();
    const N = s.header.mapSize;
    // The holes filled, the resampling and the convolution all in the "live" worker: the page's
    // thread only uploads the results (it also draws the camera, the preview and takes frames).
    const [rgb, cov] = [m.map.rgb, m.coverage.rgb]; // fresh copies, transferred
    const liveJob = { op: 'live' as const, width: N, rgb, coverage: cov, size: n, shininess, method: cheaperMethod(validPixels('angular', n, n), n, shininess.length + 1), tolerance: LIVE_TOLERANCE };
    type LiveMaps = { maps: import('./worker').ConvolvedMap[]; mapsJson: string; full: Float32Array; seconds: number; convolveSeconds: number };
    let r: LiveMaps;
    const split = liveJob.method === 'fast' ? cpuWorkers(n * n, validPixels('angular', n, n), n, shininess.length + 1) : 1;
    if (split > 1) {
      // The fast method split over the live worker and its helpers (the fill in the live worker).
      const f = await runInWorker<{ input: Float32Array; full: Float32Array; seconds: number }>({ ...liveJob, fillOnly: true }, [rgb.buffer, cov.buffer], undefined, 'live');
      const input = new w.Map('angular', n, n, f.input);
      const tc = performance.now();
      try {
        const c = await splitConvolve(input, n, shininess, LIVE_TOLERANCE, split, 'live', () => {});
        const convolveSeconds = (performance.now() - tc) / 1e3;
        r = { ...c, full: f.full, seconds: f.seconds + convolveSeconds, convolveSeconds };
      } finally {
        input.free();
      }
    } else {
      r = await runInWorker<LiveMaps>(liveJob, [rgb.buffer, cov.buffer], undefined, 'live');
    }
    const full = new w.Map('angular', N, N, r.full);
    const out = r.maps;
    const result: MapsLike = { count: out.length, map: (i) => new w.Map(out[i].layout, out[i].width, out[i].height, out[i].rgb), exponent: (i) => out[i].exponent, fileName: (i) => out[i].file, mapsJson: () => r.mapsJson };
    const t2 = performance.now();
    // Stale (the scan stopped or started again), or a job a person started: dropped.
    if (gen !== live.gen || !scanning || job) {
      live.dropped++;
      return;
    }
    // No digest of the room nor EXR files for these (Export is not on the scan screen; the final
    // maps after Stop have both): an EXR encode and a SHA-256 less on the page's thread a refresh.
    await setEnv(full, 'the scan so far', undefined, false);
    const source = envSource;
    const { maps, exps, files } = await mapsFrom(result, source, false);
    if (gen !== live.gen || envSource.id !== source.id) {
      live.dropped++;
      return;
    }
    setMaps(maps, exps, files, source, true);
    const now = performance.now();
    live.stages = { queued: started - t0, preview: t1 - started, convolve: t2 - t1, apply: now - t2 };
    for (let k = live.applied; k < frames; k++) if (Number.isFinite(s.mergedAt[k])) live.delays.push(now - s.mergedAt[k]);
    live.applied = Math.max(live.applied, frames);
    live.refreshes++;
    live.seconds = r.seconds;
    live.size = n;
    live.sizes.push(n);
    const wall = (now - t0) / 1e3;
    const had = live.cost.get(n);
    // Smoothed, but one refresh over the budget rules its size out at once.
    live.cost.set(n, had === undefined || wall > LIVE_BUDGET ? wall : 0.5 * (had + wall));
    live.last = { n, seconds: wall, convolve: r.convolveSeconds };
    live.note = `Model lit by ${plural(frames, 'frame')}`;
  } catch (e) {
    if (!(e instanceof Cancelled) && gen === live.gen) live.note = `Live maps failed: ${(e as Error).message ?? e}`;
  } finally {
    if (gen === live.gen) {
      live.running = false;
      if (live.pending && scanning) void liveRefresh();
    }
  }
}

/** Frame size for merging: at most 640 pixels on the long side (plenty for a 512² map, light on a phone). */
function mergeSize(cam: Camera): [number, number] {
  const s = Math.min(1, 640 / Math.max(cam.width, cam.height));
  return [Math.round(cam.width * s), Math.round(cam.height * s)];
}

/** The video's current frame drawn at w×h into `g`, as 8-bit RGB. */
function grabFrame(g: OffscreenCanvasRenderingContext2D, video: HTMLVideoElement, w: number, h: number): Uint8Array {
  g.drawImage(video, 0, 0, w, h);
  const px = g.getImageData(0, 0, w, h).data;
  const rgb = new Uint8Array(w * h * 3);
  for (let i = 0, j = 0; j < px.length; i += 3, j += 4) {
    rgb[i] = px[j];
    rgb[i + 1] = px[j + 1];
    rgb[i + 2] = px[j + 2];
  }
  return rgb;
}

/** The camera and an orientation source (injected with ?sensors=inject), or an error with the camera released. */
async function openCameraAndSensors(again = 'Scan this room'): Promise<[Camera, Orientation]> {
  const cam = await openCamera(again);
  try {
    return [cam, await openOrientation(params.get('sensors') === 'inject' ? 'inject' : 'auto')];
  } catch (e) {
    cam.stop();
    throw e;
  }
}

async function startScan() {
  fail('');
  if (scanning) return;
  const kept = await store.load().catch(() => null);
  if (kept && !confirm(`An unfinished scan with ${kept.frames.length} frames is kept. Start a new one and discard it?`)) return;
  status('Opening the camera…');
  const warm = liveWarm(); // while the camera opens: the first live maps need not wait for start-up
  const [cam, o] = await openCameraAndSensors();
  const sweep = await exposureSweep(cam.track).catch(() => null);
  const [w, h] = mergeSize(cam);
  const header: StoredHeader = {
    image_size: [w, h],
    intrinsics: intrinsicsFromFov(w, h, fov()),
    ...(calibrated && calibrated.size[0] === w && calibrated.size[1] === h ? { response: 'response.json', responseText: calibrated.json } : { response: 'srgb' }),
    mapSize: scanSize(),
  };
  session = await ScanSession.create(header, true);
  void warm;
  void session.preview(true).catch(() => {}); // compiles the merge's read-back (GPU) before the first frame's
  scanCamera = cam;
  scanOrientation = o;
  if (job) cancelJob(job); // the scan lights the model from now on
  scanning = true;
  liveBegin();
  showCamera(cam.video);
  $('details').textContent = (`scanning: ${w}×${h} frames, response ${header.response === 'srgb' ? 'sRGB (bundled default)' : 'calibrated here'}, orientation from ${o.kind}, ${sweep ? `exposure sweep ${sweep.times.map((t) => (t * 1e3).toFixed(2)).join('/')} ms` : 'exposure unknown (this browser has no manual exposure): estimated when the scan stops'}, ${header.intrinsics.fx.toFixed(0)} px focal length from ${fov()}°`);
  status('Scanning: turn slowly all around you, up and down');
  $<HTMLButtonElement>('scan-stop').disabled = false;
  scanLoopDone = scanLoop(cam, o, sweep, w, h);
}

/** A response calibrated on this device (Robertson, from a bracket) for scans of this frame size. */
let calibrated: { json: string; size: [number, number] } | null = null;

/** Robertson calibration where manual exposure exists: 7 exposures, ±3 stops, of one still view. */
async function calibrateResponse() {
  fail('');
  const cam = await openCamera();
  try {
    const sweep = await exposureSweep(cam.track, 3, 7);
    if (!sweep) {
      throw new Error("This browser offers no manual exposure, so the response cannot be calibrated here: scans use the bundled sRGB curve (or calibrate a bracket with `envlight calibrate` and merge the exported capture with the CLI).");
    }
    const [w, h] = mergeSize(cam);
    const c = new OffscreenCanvas(w, h);
    const g = c.getContext('2d', { willReadFrequently: true })!;
    const images: Uint8Array[] = [];
    const exposures: number[] = [];
    for (const t of sweep.times) {
      status(`calibrating: hold the phone still (exposure ${(t * 1e3).toFixed(2)} ms)…`);
      exposures.push(await sweep.set(t));
      images.push(grabFrame(g, cam.video, w, h));
    }
    const r = await runInWorker<{ response: string; summary: string }>({ op: 'calibrate', images, exposures, pixels: w * h });
    calibrated = { json: r.response, size: [w, h] };
    status(`${r.summary}; the next scan uses it`);
  } finally {
    cam.stop();
  }
}

async function scanLoop(cam: Camera, o: Orientation, sweep: Awaited<ReturnType<typeof exposureSweep>>, w: number, h: number) {
  const c = new OffscreenCanvas(w, h);
  const g = c.getContext('2d', { willReadFrequently: true })!;
  let last: Q | null = null;
  let lastLive = 0;
  const t0 = performance.now();
  // Timestamps go on from a resumed scan's last frame (the manifest wants them non-decreasing).
  const tBase = session ? (session.frames.at(-1)?.timestamp ?? -0.1) + 0.1 : 0;
  while (scanning && session && !autoStop) {
    await new Promise((r) => setTimeout(r, 100));
    const q = o.get();
    if (!q || contextLost) continue;
    const qc = cameraFromDevice(q);
    // A new pose every 6° of turning: overlap without hundreds of near-duplicate frames.
    const moved = !last || 2 * Math.acos(Math.min(1, Math.abs(qc[0] * last[0] + qc[1] * last[1] + qc[2] * last[2] + qc[3] * last[3]))) > (6 * Math.PI) / 180;
    if (moved) {
      try {
        for (const t of sweep ? sweep.times : [null]) {
          const exposure = t === null ? null : await sweep!.set(t);
          const rgb = grabFrame(g, cam.video, w, h);
          await session.ingest(rgb, cameraFromDevice(o.get() ?? q), exposure, tBase + (performance.now() - t0) / 1e3);
        }
        last = qc;
      } catch (e) {
        const m = String((e as Error).message ?? e);
        if (/lost|device/i.test(m)) dropDevices(); // a new device next time
        fail(`scan: ${m}. The ${session.frames.length} frames so far are kept: Resume goes on from them.`);
        autoStop = 'an error stopped it';
        break;
      }
    }
    if (performance.now() - lastLive > 1000) {
      lastLive = performance.now();
      await updateLive().catch((e) => fail(`live view: ${(e as Error).message}`));
    }
  }
  if (autoStop) {
    const why = autoStop;
    autoStop = '';
    void stopScan(why).catch((e) => fail(String((e as Error).message ?? e)));
  }
}

function showCamera(v: HTMLVideoElement | null) {
  const box = $('camera');
  box.innerHTML = '';
  if (v) {
    v.style.cssText = 'width:100%;height:100%;object-fit:cover';
    box.appendChild(v);
  }
  box.style.display = v ? 'block' : 'none';
  setScreen(v ? 'scan' : mode === 'ar' ? 'ar' : 'home');
}

function setScreen(s: 'home' | 'scan' | 'ar') {
  shown = s;
  if (s !== 'home') splashDone();
  $('actions').hidden = s !== 'home';
  if (s !== 'home') $('kept').hidden = true;
  $('scanbar').hidden = s !== 'scan';
  $('scanui').hidden = s !== 'scan';
  if (s !== 'scan') $('covercheck').hidden = true;
  else $('sunhelp').hidden = true;
  $('toolbar').hidden = s === 'scan';
  // ✕ leaves the AR view, or the scan without processing it (its frames stay kept: Resume later).
  $('ar-exit').hidden = s === 'home';
  $('ar-exit').setAttribute('aria-label', s === 'scan' ? 'Leave the scan (its frames are kept)' : 'Leave the AR view');
  $('ar-exit').title = $('ar-exit').getAttribute('aria-label')!;
  if (s !== 'home') showSamples(false);
  if (s === 'scan') showMaterial(false);
  resize();
}
function showSamples(on: boolean) {
  $('samples').hidden = !on;
  $('samples-open').setAttribute('aria-expanded', String(on));
  frameModel();
}
function showMaterial(on: boolean) {
  if (on) $('sunhelp').hidden = true;
  $('material').hidden = !on;
  $('toolbar').hidden = on || !$('scanbar').hidden;
  $('material-open').setAttribute('aria-expanded', String(on));
  frameModel();
}

/** Stops the scan: processed into the model's maps (`process`), or only put aside (✕: its frames
 * stay in IndexedDB and the start screen offers Resume / Export / Discard). */
async function stopScan(why: string, process = true) {
  if (!scanning) return;
  scanning = false;
  $('covercheck').hidden = true;
  liveEnd();
  status('Stopping the scan…');
  $<HTMLButtonElement>('scan-stop').disabled = true;
  await scanLoopDone;
  scanCamera?.stop();
  scanOrientation?.stop();
  scanCamera = null;
  showCamera(null);
  await updateLive().catch(() => {});
  if (!process) {
    status(`Scan put aside: ${plural(session?.frames.length ?? 0, 'frame')} kept (${(100 * coverage).toFixed(0)} % of the room)`);
    await showKept();
    return;
  }
  status(`Scan stopped (${why}): ${plural(session?.frames.length ?? 0, 'frame')}, ${(100 * coverage).toFixed(1)} % covered; processing…`);
  await processScan();
}

/** The scan → its HDR map → the maps. Known exposures without drift correction: the live GPU/CPU
 * merge as it is; otherwise the CLI's pipeline in the worker (drift correction, exposure estimation). */
async function processScan() {
  if (!session) throw new Error('no scan to process');
  const w = await wasm();
  const n = session.header.mapSize;
  const drift = $<HTMLInputElement>('drift').checked;
  let rgb: Float32Array;
  let how: string;
  if (session.exposuresKnown && !drift) {
    const m = await session.preview(true); // a preview, not the end: the scan can go on after this
    rgb = m.map.rgb;
    how = `merged live on ${session.backend}`;
  } else {
    // A job of its own: Cancel (or a new job) stops the worker; the scan itself is kept.
    const j = beginJob(`Processing the scan (${plural(session.frames.length, 'frame')})`, () => cancelWorker('main'), 'maps', 'Processing the scan');
    let r;
    try {
      r = await runInWorker<{ rgb: Float32Array; report: string; seconds: number }>(
        { op: 'capture', manifest: session.manifest(), response: session.header.responseText, frames: session.pngs, size: n, drift, fill: true },
        [],
        ([stage, d, t]: [string, number, number]) => jobProgress(j, d, t, `Processing the scan: ${stage}`),
      );
    } catch (e) {
      if (e instanceof Cancelled || j.abort.signal.aborted) return;
      throw e;
    } finally {
      endJob(j);
    }
    rgb = r.rgb;
    const rep = JSON.parse(r.report);
    how = `envlight's capture pipeline in the worker (${drift ? `drift correction: max ${rep.drift?.max_correction_deg?.toFixed?.(2) ?? '?'}°` : 'no drift correction'}${rep.exposure ? ', exposures estimated' : ''}) in ${r.seconds.toFixed(1)} s`;
  }
  await setEnv(new w.Map('angular', n, n, rgb), 'the scan');
  await compute();
  const partial = coverage < 0.98 ? `Lit by your scan: ${Math.floor(100 * coverage)} % of the room, the rest guessed` : '';
  if (current?.source.id === envSource.id) status(partial || ($('status').textContent ?? ''), `${$('status').title}\nthe scan's map: ${n}², ${how}`);
}

function exportCapture() {
  if (!session || !session.frames.length) throw new Error('scan or import a capture first');
  const zip = session.zip();
  download(zip, 'envlight-capture.zip');
  void store.clear().then(showKept);
  return zip;
}

/** A capture zip (this app's export or a CLI capture folder zipped) → a session → the map. */
async function importCapture(entries: Map<string, Uint8Array>, name: string) {
  const w = await wasm();
  const text = new TextDecoder().decode(entries.get('capture.json')!);
  let manifest: { image_size: [number, number]; intrinsics: StoredHeader['intrinsics']; response: string; frames: StoredFrame[] };
  try {
    manifest = JSON.parse(text);
  } catch (e) {
    throw new Error(`${name}: capture.json is not valid JSON (${(e as Error).message})`);
  }
  const response = manifest.response;
  let responseText: string | undefined;
  if (response !== 'srgb' && response !== 'linear') {
    const r = entries.get(response);
    if (!r) throw new Error(`${name}: capture.json names the response file ${response}, which is not in the zip`);
    responseText = new TextDecoder().decode(r);
  }
  try {
    new w.Scan(text, responseText).free(); // the CLI's validation, with its messages
  } catch (e) {
    throw new Error(`${name}: ${(e as Error).message}`);
  }
  const pngs = manifest.frames.map((f) => {
    const b = entries.get(f.file);
    if (!b) throw new Error(`${name}: capture.json lists ${f.file}, which is not in the zip`);
    return b;
  });
  const header: StoredHeader = { image_size: manifest.image_size, intrinsics: manifest.intrinsics, response, responseText, mapSize: scanSize() };
  status(`${name}: merging ${plural(pngs.length, 'frame')}…`);
  session = await ScanSession.restore(header, manifest.frames, pngs, false, 'auto', (d, t) => status(`${name}: merging frame ${d}/${t}`));
  await updateLive();
  await processScan();
}

async function showKept() {
  const k = await store.load().catch(() => null);
  $('kept').hidden = !(k && !scanning && shown === 'home');
  frameModel();
  if (k) $('kept-text').textContent = `An unfinished scan is kept on this device: ${plural(k.frames.length, 'frame')}.`;
  return k;
}

async function keptScan(): Promise<ScanSession> {
  const k = await store.load();
  if (!k) throw new Error('no kept scan');
  const pngs: Uint8Array[] = [];
  for (let i = 0; i < k.frames.length; i++) pngs.push(await store.frame(i));
  return ScanSession.restore(k.header, k.frames, pngs, true, 'auto', (d, t) => status(`restoring the kept scan: frame ${d}/${t}`));
}

async function resumeScan() {
  fail('');
  session = await keptScan();
  await updateLive();
  status(`Kept scan restored (${plural(session.frames.length, 'frame')}): Scan this room goes on with it; Stop uses it`);
  setScreen(mode === 'ar' ? 'ar' : 'home');
  $<HTMLButtonElement>('scan-stop').disabled = false;
  $('scanbar').hidden = false;
  $('kept').hidden = true;
  resumeNext = true;
}
let resumeNext = false;

// ---------------------------------------------------------------------------------------------
// The AR view.
let mode: 'viewer' | 'ar' | 'xr' = 'viewer';
let passthrough: Passthrough | null = null;
let arCamera: (Camera & { fov: number }) | null = null;
let arOrientation: Orientation | null = null;
/** Camera frames the AR view has received (the tests wait for the first ones, not for a fixed time). */
let cameraFrames = 0;
const EYE = 1.4; // metres above the floor: a phone held at chest height

async function enterAr() {
  fail('');
  if (!current) throw new Error('compute or import maps first');
  if (await xrSupported()) {
    mode = 'xr';
    bgBox.visible = false;
    group.visible = false;
    group.scale.setScalar(0.25);
    if (floor) floor.visible = true;
    status('Point at the floor; tap to place the model there');
    setScreen('ar');
    await startXr(renderer, scene, group, document.body, () => status('placed on the hit surface (the floor proxy)'));
    exitAr();
    return;
  }
  status('Opening the camera…');
  const [cam, o] = await openCameraAndSensors('Place in AR');
  arCamera = Object.assign(cam, { fov: fov() });
  arOrientation = o;
  passthrough = new Passthrough(cam.video);
  cameraFrames = 0;
  const counted = cam.video;
  const tick = () => {
    if (arCamera?.video !== counted) return;
    cameraFrames++;
    counted.requestVideoFrameCallback(tick);
  };
  counted.requestVideoFrameCallback(tick);
  scene.add(passthrough.mesh);
  bgBox.visible = false;
  controls.enabled = false;
  mode = 'ar';
  if (floor) floor.visible = true;
  group.scale.setScalar(0.25);
  resize();
  track(camera, o, EYE);
  placeAt(0, -0.35);
  status('Tap the floor to move the model');
  $('details').textContent = `AR without WebXR here: the camera image + 3-DoF orientation from ${o.kind}, a virtual floor ${EYE} m below`;
  setScreen('ar');
}

/** Places the model where the ray through NDC (x, y) meets the floor (ahead of the camera if above the horizon). */
function placeAt(x: number, y: number) {
  const p = floorHit(camera, x, y);
  if (p) group.position.copy(p);
  else {
    const d = new THREE.Vector3(0, 0, -1).applyQuaternion(camera.quaternion).setY(0).normalize();
    group.position.set(d.x * 1.5, 0, d.z * 1.5);
  }
  group.visible = true;
}

function exitAr() {
  if (passthrough) {
    scene.remove(passthrough.mesh);
    passthrough.dispose();
  }
  passthrough = null;
  arCamera?.stop();
  arCamera = null;
  arOrientation?.stop();
  arOrientation = null;
  mode = 'viewer';
  bgBox.visible = true;
  group.visible = true;
  group.position.set(0, 0, 0);
  group.scale.setScalar(1);
  if (floor) floor.visible = false;
  controls.enabled = true;
  camera.position.set(0, 0.9, 3.2);
  camera.fov = 45;
  setScreen('home');
  resize();
  status(current ? `Lit by ${roomName(current.source.file)}` : '');
}

canvas.addEventListener('pointerdown', (e) => {
  if (mode !== 'ar') return;
  const r = canvas.getBoundingClientRect();
  placeAt(((e.clientX - r.left) / r.width) * 2 - 1, -(((e.clientY - r.top) / r.height) * 2 - 1));
});

let drawnAt = 0;
const loop = (t: number, frame?: XRFrame) => {
  if (contextLost) return;
  if (mode === 'ar' && arOrientation) track(camera, arOrientation, EYE);
  else if (mode === 'viewer' && controls.update()) invalidate();
  const xrHook = (renderer as unknown as { __envlightXrFrame?: (t: number, f: unknown) => void }).__envlightXrFrame;
  if (mode === 'xr' && xrHook) xrHook(t, frame);
  const now = performance.now();
  if (mode === 'viewer' && redraw === 0 && now - drawnAt < 1000) return;
  redraw = Math.max(0, redraw - 1);
  drawnAt = now;
  rig.update(renderer, mesh, true);
  fitArrow();
  syncSunKey();
  renderer.render(scene, camera);
};
renderer.setAnimationLoop(loop);

/** The sun arrow's legend: shown with the lights that draw the arrow (not the arrow's own fitted
 * visibility, which depends on the band the legend takes: no feedback), off the scan screen and
 * while the material sheet or the explanation is open. */
function syncSunKey() {
  const on = rig.lights.length > 0 && mesh.visible !== false && shown !== 'scan' && mode !== 'xr' && $('material').hidden && $('sunhelp').hidden;
  if ($('sunkey').hidden === !on) return;
  $('sunkey').hidden = !on;
  frameModel();
}
$('sunkey').onclick = () => {
  $('sunhelp').hidden = false;
  $('sunkey').hidden = true;
  $('sunkey').setAttribute('aria-expanded', 'true');
  frameModel();
};
$('sunhelp-close').onclick = () => {
  $('sunhelp').hidden = true;
  $('sunkey').setAttribute('aria-expanded', 'false');
  syncSunKey();
  frameModel();
};

// ---------------------------------------------------------------------------------------------
// Wiring.
const guard = (f: () => unknown) => async () => {
  try {
    await f();
  } catch (e) {
    fail(String((e as Error).message ?? e));
  }
};
$('go').onclick = guard(() => {
  closeSettings();
  return compute();
});
$('cancel').onclick = () => cancelJob();
$('error-close').onclick = () => fail('');
const settings = $<HTMLDialogElement>('settings');
function closeSettings() {
  if (settings.open) settings.close();
}
$('settings-open').onclick = () => settings.showModal();
$('settings-close').onclick = closeSettings;
// A tap on the backdrop (outside the sheet) closes it.
settings.addEventListener('click', (e) => {
  const r = settings.getBoundingClientRect();
  if (e.target === settings && (e.clientX < r.left || e.clientX > r.right || e.clientY < r.top || e.clientY > r.bottom)) closeSettings();
});
$('samples-open').onclick = () => showSamples($('samples').hidden === true);
for (const b of $('samples').querySelectorAll('button')) {
  b.addEventListener('click', guard(async () => {
    showSamples(false);
    await loadBundled(b.dataset.hdri!);
    await compute();
  }));
}
$('material-open').onclick = () => showMaterial(true);
$('material-close').onclick = () => showMaterial(false);
/** Presets: kd, ks and the shininess map (the lowest, middle or highest of the list). */
const PRESETS: Record<string, [number, number, 'low' | 'mid' | 'high']> = { matte: [0.8, 0.05, 'low'], satin: [0.6, 0.3, 'mid'], glossy: [0.35, 0.65, 'high'] };
for (const b of $('material').querySelectorAll<HTMLButtonElement>('button[data-preset]')) {
  b.onclick = () => {
    const [kd, ks, which] = PRESETS[b.dataset.preset!];
    setSlider('kd', kd);
    setSlider('ks', ks);
    const lobe = $<HTMLSelectElement>('lobe');
    const n = lobe.options.length;
    if (n) lobe.selectedIndex = which === 'low' ? 0 : which === 'mid' ? Math.floor((n - 1) / 2) : n - 1;
    useLobe();
    pressPreset(b.dataset.preset!);
  };
}
/** Marks the preset in use (none once a slider or the highlight is changed by hand). */
function pressPreset(name: string) {
  for (const b of $('material').querySelectorAll<HTMLButtonElement>('button[data-preset]')) b.setAttribute('aria-pressed', String(b.dataset.preset === name));
}
for (const id of ['kd', 'ks', 'lobe']) $(id).addEventListener('change', () => pressPreset(''));
function setSlider(k: 'kd' | 'ks', v: number) {
  const el = $<HTMLInputElement>(k);
  el.value = String(v);
  el.dispatchEvent(new Event('input'));
}
$('photo').onclick = guard(async () => {
  // The composited view (camera image + model + contact shadow): share where the browser can, else download.
  invalidate();
  await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
  const blob = await new Promise<Blob | null>((r) => canvas.toBlob(r, 'image/png'));
  if (!blob) throw new Error('the view could not be captured');
  const file = new File([blob], 'envlight-photo.png', { type: 'image/png' });
  const nav = navigator as Navigator & { canShare?: (d: { files: File[] }) => boolean };
  if (nav.canShare?.({ files: [file] }) && !params.has('test')) await nav.share({ files: [file], title: 'envlight' }).catch(() => {});
  else download(new Uint8Array(await blob.arrayBuffer()), 'envlight-photo.png', 'image/png');
});
// The toolbar's Export: a sheet that says what each export is for (the developer's maps zip last).
const exportsSheet = $<HTMLDialogElement>('exports');
$('ar-export').onclick = () => {
  $('x-capture').hidden = !session?.frames.length;
  $<HTMLButtonElement>('x-room').disabled = !env;
  exportsSheet.showModal();
};
$('exports-close').onclick = () => exportsSheet.close();
exportsSheet.addEventListener('click', (e) => {
  const r = exportsSheet.getBoundingClientRect();
  if (e.target === exportsSheet && (e.clientX < r.left || e.clientX > r.right || e.clientY < r.top || e.clientY > r.bottom)) exportsSheet.close();
});
const fromSheet = (f: () => unknown) => guard(() => (exportsSheet.close(), f()));
$('x-engines').onclick = fromSheet(exportEngines);
$('x-room').onclick = fromSheet(() => exportEnv('exr'));
$('x-capture').onclick = fromSheet(exportCapture);
$('x-maps').onclick = fromSheet(exportMaps);
$('export').onclick = guard(exportMaps);
$('export-engines').onclick = guard(exportEngines);
$('export-exr').onclick = guard(() => exportEnv('exr'));
$('export-hdr').onclick = guard(() => exportEnv('hdr'));
$<HTMLInputElement>('import').onchange = guard(async () => {
  closeSettings();
  const f = $<HTMLInputElement>('import').files?.[0];
  if (f) await importZip(new Uint8Array(await f.arrayBuffer()), f.name);
});
$<HTMLSelectElement>('lobe').onchange = useLobe;
$<HTMLSelectElement>('hdri').onchange = guard(async () => {
  const v = $<HTMLSelectElement>('hdri').value;
  if (!HDRIS.includes(v)) return; // the entry of the file or scan in use
  await loadBundled(v);
  await compute();
});
$<HTMLInputElement>('file').onchange = guard(async () => {
  closeSettings();
  const f = $<HTMLInputElement>('file').files?.[0];
  if (!f) return;
  await loadEnv(new Uint8Array(await f.arrayBuffer()), f.name);
  await compute();
});
$<HTMLSelectElement>('model').onchange = guard(() => useModel($<HTMLSelectElement>('model').value));
// More AO directions: baked again (a job: Cancel keeps the AO in use).
$<HTMLSelectElement>('ao-samples').onchange = guard(() => bakeModel(modelInUse));
/** The last .glb opened (the Model menu's "your model" entry). */
let glbGeometry: THREE.BufferGeometry | null = null;
models.glb = async () => glbGeometry!.clone();
$<HTMLInputElement>('glb').onchange = guard(async () => {
  const f = $<HTMLInputElement>('glb').files?.[0];
  if (!f) return;
  let gltf;
  try {
    gltf = await new GLTFLoader().parseAsync(await f.arrayBuffer(), '');
  } catch (e) {
    throw new Error(`${f.name}: not a readable glTF binary (${(e as Error).message})`);
  }
  const parts: THREE.BufferGeometry[] = [];
  gltf.scene.updateMatrixWorld(true);
  gltf.scene.traverse((o) => {
    const m = o as THREE.Mesh;
    if (!m.isMesh) return;
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', m.geometry.getAttribute('position').clone());
    // TEXCOORD_1 (three's uv1): the lightmap UVs of `envlight bake-ao`'s .ao.exr.
    if (m.geometry.getAttribute('uv1')) g.setAttribute('uv1', m.geometry.getAttribute('uv1').clone());
    if (m.geometry.index) g.setIndex(m.geometry.index.clone());
    g.applyMatrix4(m.matrixWorld);
    parts.push(g);
  });
  if (!parts.length) throw new Error(`${f.name}: has no triangle meshes`);
  if (parts.some((g) => !g.getAttribute('uv1'))) for (const g of parts) g.deleteAttribute('uv1'); // merged only if every part has it
  const merged = mergeGeometries(parts.map((g) => (g.index ? g : g.toNonIndexed())).map((g) => (g.index ? g : (g.setIndex([...Array(g.getAttribute('position').count).keys()]), g))));
  if (!merged) throw new Error(`${f.name}: its meshes could not be merged`);
  merged.computeVertexNormals();
  glbGeometry = standing(merged, 1.2);
  const opt = $<HTMLSelectElement>('model').querySelector<HTMLOptionElement>('option[value=glb]')!;
  opt.hidden = false;
  opt.text = f.name;
  $<HTMLSelectElement>('model').value = 'glb';
  await useModel(f.name, glbGeometry.clone());
  status(`${f.name}: ${merged.getAttribute('position').count} vertices${aoNote ? `; ${aoNote}` : ''}`);
});
$<HTMLInputElement>('aojson').onchange = guard(async () => {
  // `envlight bake-ao`'s per-vertex AO (NAME.ao.json) for the model in use, same vertex order,
  // or its lightmap (NAME.ao.exr) on the mesh's TEXCOORD_1.
  const f = $<HTMLInputElement>('aojson').files?.[0];
  if (!f) return;
  if (/\.exr$/i.test(f.name)) return useAoLightmap(new Uint8Array(await f.arrayBuffer()), f.name);
  let j: { vertices?: number; ao?: number[] };
  try {
    j = JSON.parse(await f.text());
  } catch (e) {
    throw new Error(`${f.name}: not valid JSON (${(e as Error).message})`);
  }
  const n = mesh.geometry.getAttribute('position').count;
  if (!Array.isArray(j.ao) || j.ao.length !== n || j.ao.some((v) => !(v >= 0 && v <= 1))) {
    throw new Error(`${f.name}: expected ${n} AO values in [0, 1] (one per vertex of ${modelName}), found ${Array.isArray(j.ao) ? j.ao.length : 'none'}`);
  }
  if (aoJob) cancelJob(aoJob); // a bake running for this mesh would replace the AO just loaded
  mesh.geometry.setAttribute('aoVertex', new THREE.BufferAttribute(Float32Array.from(j.ao), 1));
  aoFor = mesh.geometry;
  status(`AO of ${modelName} from ${f.name}`);
});
/** Applies an `envlight bake-ao` lightmap (.ao.exr) to the model in use (it needs TEXCOORD_1). */
async function useAoLightmap(bytes: Uint8Array, name: string) {
  const geo = mesh.geometry;
  if (!geo.getAttribute('uv1')) throw new Error(`${name}: ${modelName || modelInUse} has no second UV set (TEXCOORD_1) for a lightmap; load the .glb that envlight bake-ao baked, or its per-vertex .ao.json`);
  const { EXRLoader } = await import('three/examples/jsm/loaders/EXRLoader.js');
  let d;
  try {
    d = new EXRLoader().setDataType(THREE.FloatType).parse(bytes.slice().buffer as ArrayBuffer);
  } catch (e) {
    throw new Error(`${name}: not a readable EXR (${(e as Error).message ?? e})`);
  }
  const width = d.width ?? 0;
  const height = d.height ?? 0;
  const px = d.data as Float32Array;
  const ch = px.length / (width * height);
  if (width !== height || !(ch >= 1)) throw new Error(`${name}: expected a square AO lightmap, found ${width}×${height}`);
  const rgba = new Float32Array(width * height * 4);
  const bytes8 = new Uint8Array(width * height * 4);
  for (let k = 0; k < width * height; k++) {
    const v = px[k * ch];
    if (!(v >= 0 && v <= 1)) throw new Error(`${name}: AO value ${v} at texel ${k} is outside [0, 1]`);
    rgba.set([v, v, v, 1], 4 * k);
    const b = Math.round(255 * v);
    bytes8.set([b, b, b, 255], 4 * k);
  }
  // EXRLoader's rows run bottom-up (flipY false, GL order); glTF's v = 0 is the image's top row,
  // the first row of the file: flip back so texel row 0 is sampled at v = 0 (three's glTF convention).
  const flip = (a: Float32Array | Uint8Array) => {
    const row = 4 * width;
    const o = a.slice();
    for (let y = 0; y < height; y++) o.set(a.subarray((height - 1 - y) * row, (height - y) * row), y * row);
    return o;
  };
  const tex = new THREE.DataTexture(flip(rgba) as Float32Array, width, height, THREE.RGBAFormat, THREE.FloatType);
  tex.magFilter = tex.minFilter = floatLinear ? THREE.LinearFilter : THREE.NearestFilter;
  tex.needsUpdate = true;
  const cv = document.createElement('canvas');
  cv.width = width;
  cv.height = height;
  cv.getContext('2d')!.putImageData(new ImageData(new Uint8ClampedArray(flip(bytes8).buffer as ArrayBuffer), width, height), 0, 0);
  const png = new THREE.CanvasTexture(cv);
  png.flipY = false;
  if (aoJob) cancelJob(aoJob); // a bake running for this mesh would replace the AO just loaded
  aoMap = { tex, png, size: width };
  aoMapFor = geo;
  // The lightmap replaces the per-vertex AO (1 everywhere) in the material.
  geo.setAttribute('aoVertex', new THREE.BufferAttribute(new Float32Array(geo.getAttribute('position').count).fill(1), 1));
  material.uniforms.aoMap.value = tex;
  material.uniforms.useAoMap.value = 1;
  aoFor = geo;
  invalidate();
  status(`AO lightmap of ${modelName || modelInUse} from ${name} (${width}², TEXCOORD_1)`);
}
for (const k of ['kd', 'ks'] as const) {
  $<HTMLInputElement>(k).oninput = () => {
    const v = Number($<HTMLInputElement>(k).value);
    material.uniforms[k].value = v;
    $(`${k}-value`).textContent = v.toFixed(2);
  };
}
$('scan-start').onclick = guard(async () => {
  if (resumeNext && session) {
    resumeNext = false;
    const kept = session;
    status('Opening the camera…');
    const warm = liveWarm();
    const [cam, o] = await openCameraAndSensors();
    const sweep = kept.exposuresKnown ? await exposureSweep(cam.track).catch(() => null) : null;
    const [w, h] = kept.header.image_size;
    void warm;
    scanCamera = cam;
    scanOrientation = o;
    if (job) cancelJob(job); // the scan lights the model from now on
    scanning = true;
    liveBegin();
    showCamera(cam.video);
    $<HTMLButtonElement>('scan-stop').disabled = false;
    scanLoopDone = scanLoop(cam, o, sweep, w, h);
    return;
  }
  await startScan();
});
$('calibrate').onclick = guard(calibrateResponse);
$('scan-stop').onclick = guard(async () => {
  if (scanning) await askStop();
  else if (session) await processScan();
});
$('scan-export').onclick = guard(async () => {
  if (!session) session = await keptScan();
  exportCapture();
});
$('cover-more').onclick = closeCoverCheck;
$('cover-go').onclick = guard(async () => {
  closeCoverCheck();
  await stopScan(`used at ${Math.floor(100 * coverage)} % by you`);
});
$('kept-resume').onclick = guard(resumeScan);
$('kept-export').onclick = guard(async () => {
  session = await keptScan();
  exportCapture();
});
$('kept-discard').onclick = guard(async () => {
  await store.clear();
  await showKept();
  status('The kept scan was discarded');
});
$('ar').onclick = guard(enterAr);
$('ar-exit').onclick = guard(async () => (shown === 'scan' ? stopScan('left', false) : exitAr()));

// ---------------------------------------------------------------------------------------------
// Test hooks (Playwright).

/** Injects the device → world orientation the sensors would give (?sensors=inject). */
function setOrientation(q: Q) {
  injected.q = q;
}

// The same convolution as the UI, compared in the page with maps the CLI wrote, by the GPU tests'
// metric: |gpu − cli| / max(|cli|, 1e-6 · peak of that map).
async function compareWithCli(o: { input: string; cli: string; size: number; shininess: number[]; backend: Backend; method?: 'fast' | 'exact' }) {
  const w = await wasm();
  const bytes = await fetchBytes(o.input);
  const map = w.readMap(bytes, o.input.split('/').pop()!);
  const r = await convolve(map, o.size, o.shininess, o.backend, () => {}, 'auto', undefined, o.method ?? 'fast');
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

/** A capture folder's frames fed one by one through the scan pipeline (ScanSession.ingest: the
 * camera loop's path, orientation injected per frame from the manifest) or the worker's full
 * pipeline, compared with what `envlight capture` wrote: per covered pixel, relative error where
 * both merges saw the same camera pixels (same observation count), and how many pixels differ
 * because a camera pixel within rounding of a map-pixel edge went the other way on the GPU. */
async function compareCaptureWithCli(o: { scan: string; cliMap: string; cliCoverage: string; size: number; backend: 'webgpu' | 'cpu' | 'worker'; drift?: boolean }) {
  const w = await wasm();
  const text = new TextDecoder().decode(await fetchBytes(`${o.scan}/capture.json`));
  const manifest = JSON.parse(text);
  const respName = manifest.response as string;
  const responseText = respName === 'srgb' || respName === 'linear' ? undefined : new TextDecoder().decode(await fetchBytes(`${o.scan}/${respName}`));
  const scan = new w.Scan(text, responseText);
  const files: Uint8Array[] = [];
  for (let i = 0; i < scan.frames; i++) files.push(await fetchBytes(`${o.scan}/${scan.frameFile(i)}`));
  const header: StoredHeader = { image_size: manifest.image_size, intrinsics: manifest.intrinsics, response: respName, responseText, mapSize: o.size };
  const t0 = performance.now();
  let got: Float32Array;
  let cov: Float32Array;
  let stats: { coverage: number };
  let backend: string = o.backend;
  if (o.backend === 'worker') {
    const r = await runInWorker<{ rgb: Float32Array; coverage: Float32Array; stats: string }>({ op: 'capture', manifest: text, response: responseText, frames: files, size: o.size, drift: !!o.drift, fill: false });
    [got, cov, stats] = [r.rgb, r.coverage, JSON.parse(r.stats)];
  } else {
    const s = await ScanSession.create(header, false, o.backend);
    backend = s.backend;
    for (let i = 0; i < files.length; i++) {
      const f = manifest.frames[i];
      const q = f.orientation;
      await s.ingest(scan.decode(i, files[i]), [q.w, q.x, q.y, q.z], f.exposure_s * (f.gain ?? 1), f.timestamp, files[i]);
    }
    const m = await s.preview(false);
    [got, cov, stats] = [m.map.rgb, m.coverage.rgb, JSON.parse(m.stats)];
  }
  const seconds = (performance.now() - t0) / 1e3;
  const ref = w.readMap(await fetchBytes(o.cliMap), 'cli.exr').rgb;
  const refCov = w.readMap(await fetchBytes(o.cliCoverage), 'cli_coverage.exr').rgb;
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
  return { frames: files.length, backend, seconds, covered, flipped, maxSame, maxFlipped, rms: Math.sqrt(sq / Math.max(covered, 1)), at, stats };
}

/** The Robertson calibration in the worker on a bracket folder, against `envlight calibrate`'s file. */
async function calibrateWithCli(o: { bracket: string; cli: string }) {
  const w = await wasm();
  const text = new TextDecoder().decode(await fetchBytes(`${o.bracket}/capture.json`));
  const m = JSON.parse(text);
  const scan = new w.Scan(text, undefined);
  const images: Uint8Array[] = [];
  for (let i = 0; i < scan.frames; i++) images.push(scan.decode(i, await fetchBytes(`${o.bracket}/${scan.frameFile(i)}`)));
  const exposures = m.frames.map((f: StoredFrame) => f.exposure_s! * (f.gain ?? 1));
  const t0 = performance.now();
  const r = await runInWorker<{ response: string; summary: string }>({ op: 'calibrate', images, exposures, pixels: m.image_size[0] * m.image_size[1] });
  // Not byte-equal: wasm's libm (exp, ln) is not the native one, so the last bits differ.
  const cli = JSON.parse(new TextDecoder().decode(await fetchBytes(o.cli)));
  const got = JSON.parse(r.response);
  let maxRel = 0;
  for (let c = 0; c < 3; c++) {
    for (let z = 0; z < 256; z++) {
      const a = got.inverse[c][z];
      const b = cli.inverse[c][z];
      maxRel = Math.max(maxRel, Math.abs(a - b) / Math.max(Math.abs(b), 1e-12));
    }
  }
  return { maxRel, iterations: [got.iterations, cli.iterations], summary: r.summary, seconds: (performance.now() - t0) / 1e3 };
}

/** `input` (resampled to `inputSize`² angular if given) by the CPU fast method in one worker and
 * split over `workers` (tests/split.mjs): the values that differ bit for bit, whether maps.json is
 * the same text, and both times. */
async function compareSplit(o: { input: string; inputSize?: number; size: number; shininess: number[]; workers: number }) {
  const w = await wasm();
  const src = w.readMap(await fetchBytes(o.input), o.input.split('/').pop()!);
  const map = o.inputSize ? src.resample('angular', o.inputSize) : src;
  const run = (n: number) => convolve(map, o.size, o.shininess, 'cpu', () => {}, 'auto', undefined, 'fast', 'convolve', 1e-4, n);
  const one = await run(1);
  const many = await run(o.workers);
  let differ = 0;
  let values = 0;
  for (let i = 0; i < Math.max(one.maps.count, many.maps.count); i++) {
    if (i >= one.maps.count || i >= many.maps.count) {
      differ++;
      continue;
    }
    const [a, b] = [one.maps.map(i), many.maps.map(i)];
    const [x, y] = [new Uint32Array(a.rgb.buffer), new Uint32Array(b.rgb.buffer)];
    a.free();
    b.free();
    values += x.length;
    if (x.length !== y.length) differ += Math.max(x.length, y.length);
    else for (let k = 0; k < x.length; k++) if (x[k] !== y[k]) differ++;
  }
  if (map !== src) map.free();
  src.free();
  return { differ, values, maps: one.maps.count, sameJson: one.maps.mapsJson() === many.maps.mapsJson(), adapter: many.adapter, seconds: [one.seconds, many.seconds] };
}

/** Starts a split CPU convolution and cancels it after `afterMs` (tests/split.mjs): the CPU
 * workers running just before and just after, and whether the job ended as cancelled. */
async function cancelSplit(o: { input: string; size: number; shininess: number[]; workers: number; afterMs: number }) {
  const w = await wasm();
  const map = w.readMap(await fetchBytes(o.input), o.input.split('/').pop()!);
  const ac = new AbortController();
  const job = convolve(map, o.size, o.shininess, 'cpu', () => {}, 'auto', ac.signal, 'fast', 'convolve', 1e-4, o.workers);
  await new Promise((r) => setTimeout(r, o.afterMs));
  const before = cpuWorkerNames();
  ac.abort();
  let ended = '';
  try {
    await job;
    ended = 'finished';
  } catch (e) {
    ended = e instanceof Cancelled ? 'cancelled' : `error: ${(e as Error).message}`;
  }
  map.free();
  return { before, after: cpuWorkerNames(), ended };
}

/** `input` (resampled to `inputSize`² angular if given) by the fast method on GPU `backend` (the
 * GPU worker) and in the CPU worker (one worker), compared by the tolerance's metric per map:
 * max |gpu − cpu| / (|cpu| + 0.01·mean|cpu| of that map); what the GPU's maps.json says (method,
 * each lobe's strategy, the spot check) and whether the GPU worker ran the job (tests/browser.mjs
 * ONLY=gpufast, bench.mjs). */
async function compareGpuFast(o: { input: string; inputSize?: number; size: number; shininess: number[]; backend: 'webgpu' | 'webgl2'; tolerance: number }) {
  const w = await wasm();
  const src = w.readMap(await fetchBytes(o.input), o.input.split('/').pop()!);
  const map = o.inputSize ? src.resample('angular', o.inputSize) : src;
  const runs = gpuFastRuns();
  const g = await convolve(map, o.size, o.shininess, o.backend, () => {}, 'auto', undefined, 'fast', 'convolve', o.tolerance);
  const ranInWorker = gpuFastRuns() - runs;
  const worker = gpuWorkerState();
  const c = await convolve(map, o.size, o.shininess, 'cpu', () => {}, 'auto', undefined, 'fast', 'convolve', o.tolerance, 1);
  let maxErr = 0;
  let at = '';
  const perMap: number[] = [];
  for (let i = 0; i < Math.min(g.maps.count, c.maps.count); i++) {
    const [a, b] = [g.maps.map(i), c.maps.map(i)];
    const [x, y] = [a.rgb, b.rgb];
    a.free();
    b.free();
    if (x.length !== y.length) throw new Error(`${g.maps.fileName(i)}: ${x.length} values on the GPU, ${y.length} on the CPU`);
    let mean = 0;
    for (const v of y) mean += Math.abs(v);
    mean /= y.length;
    let e = 0;
    for (let k = 0; k < y.length; k++) {
      const d = Math.abs(x[k] - y[k]) / (Math.abs(y[k]) + 0.01 * mean);
      if (d > e || Number.isNaN(d)) e = Number.isNaN(d) ? Infinity : d;
      if (e > maxErr) {
        maxErr = e;
        at = `${g.maps.fileName(i)} value ${k}: GPU ${x[k]} CPU ${y[k]}`;
      }
    }
    perMap.push(e);
  }
  const j = JSON.parse(g.maps.mapsJson());
  const lobes = (j.report?.fast?.lobes ?? []).map((l: { lobe: { shininess?: number } | string; strategy: string }) => `${typeof l.lobe === 'object' && 'shininess' in l.lobe ? l.lobe.shininess : 'E'} ${l.strategy}`);
  if (map !== src) map.free();
  src.free();
  return {
    maxErr,
    perMap,
    at,
    maps: [g.maps.count, c.maps.count],
    method: j.method,
    backendJson: j.backend,
    lobes,
    spot: j.report?.fast?.spot_check ?? null,
    // wasm has no CPU clock: the fast report's direct time is the GPU's exact lobes alone.
    gpuSeconds: Number(j.report?.fast?.seconds?.[2]) || 0,
    adapter: g.adapter,
    backend: g.backend,
    reused: g.deviceReused,
    ranInWorker,
    worker,
    seconds: [g.seconds, c.seconds],
    cpuJson: JSON.parse(c.maps.mapsJson()).method,
  };
}

/** Starts the fast method on GPU `backend` and cancels it — `at` 'plan': after `afterMs` (its
 * worker in its CPU stages), 'gpu': at its first GPU progress (tile passes running) — then runs a
 * small job, at once (`next` 'now': a fresh worker, never killed by the cancelled one's stop) or
 * once the cancelled worker settled ('after'). Returns how the job ended, the GPU worker's state
 * just before the Cancel, right after it and once settled ('idle': the cancelled worker stopped by
 * itself and is back in service; 'none': it was stopped), and the next job's outcome. */
async function cancelGpuFast(o: { input: string; size: number; shininess: number[]; backend: 'webgpu' | 'webgl2'; at: 'plan' | 'gpu'; afterMs?: number; next: 'now' | 'after' }) {
  const w = await wasm();
  const map = w.readMap(await fetchBytes(o.input), o.input.split('/').pop()!);
  const ac = new AbortController();
  let gpuStarted = () => {};
  const started = new Promise<void>((r) => (gpuStarted = r));
  // The GPU passes are the last 60 % of the progress (FAST_PLAN_END / FAST_STEPS = 0.4 in envlight-gpu).
  const job = convolve(map, o.size, o.shininess, o.backend, (d, t) => d > 0.4 * t && gpuStarted(), 'auto', ac.signal, 'fast');
  job.catch(() => {});
  if (o.at === 'gpu') await Promise.race([started, job.then(() => {}, () => {})]);
  else await new Promise((r) => setTimeout(r, o.afterMs ?? 300));
  const before = gpuWorkerState();
  const stats0 = gpuCancelStats();
  const t0 = performance.now();
  ac.abort();
  let ended = '';
  try {
    await job;
    ended = 'finished';
  } catch (e) {
    ended = e instanceof Cancelled ? 'cancelled' : `error: ${(e as Error).message}`;
  }
  const rejectedMs = performance.now() - t0;
  const right = gpuWorkerState();
  const settle = async () => {
    for (let i = 0; i < 200 && ['busy', 'stopping'].includes(gpuWorkerState()); i++) await new Promise((r) => setTimeout(r, 50));
  };
  const small = map.resample('angular', 32);
  let next = '';
  let reused: boolean | undefined;
  let after = '';
  try {
    if (o.next === 'after') {
      await settle();
      after = gpuWorkerState();
    }
    const r = await convolve(small, 8, o.shininess, o.backend, () => {}, 'auto', undefined, 'fast');
    next = `${r.maps.count} maps on ${r.backend}`;
    reused = r.deviceReused;
  } catch (e) {
    next = `error: ${(e as Error).message}`;
  }
  if (o.next === 'now') {
    await settle();
    after = gpuWorkerState();
  }
  small.free();
  map.free();
  const stats = gpuCancelStats();
  const how = stats.stoppedItself > stats0.stoppedItself ? 'itself' : stats.stoppedByPage > stats0.stoppedByPage ? 'page' : '';
  return { before, right, after, ended, rejectedMs, next, reused, how };
}

// Benchmarks (web/tests/bench.mjs): timings only, no assertions.
async function benchConvolve(o: { input: string; size: number; shininess: number[]; backend: Backend; repeat: number; warm?: boolean; method?: 'fast' | 'exact'; workers?: number }) {
  const w = await wasm();
  const map = w.readMap(await fetchBytes(o.input), o.input.split('/').pop()!);
  // Warm-up: device, shader compile, auto's calibration; the CPU worker's wasm (a tiny map).
  const m = o.method ?? 'fast';
  if (o.warm !== false) await convolve(map, 8, o.shininess, o.backend, () => {}, 'auto', undefined, m);
  else await convolve(map.resample('angular', 16), 8, o.shininess, o.backend, () => {}, 'auto', undefined, m);
  let best = Infinity;
  let r: Result | null = null;
  for (let i = 0; i < o.repeat; i++) {
    r = await convolve(map, o.size, o.shininess, o.backend, () => {}, 'auto', undefined, o.method ?? 'fast', 'convolve', 1e-4, o.workers);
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
  await merger.finish(false);
  const merge = (performance.now() - t) / 1e3;
  return { frames: rgb.length, decode, merge };
}

/** Scan mode's per-frame cost: ScanSession.ingest (merge, PNG encoding, IndexedDB when `persist`)
 * on a capture's decoded frames, then one live preview (read-back). */
async function benchScan(o: { scan: string; size: number; backend: 'webgpu' | 'cpu'; persist: boolean }) {
  const w = await wasm();
  const text = new TextDecoder().decode(await fetchBytes(`${o.scan}/capture.json`));
  const m = JSON.parse(text);
  const responseText = new TextDecoder().decode(await fetchBytes(`${o.scan}/response.json`));
  const scan = new w.Scan(text, responseText);
  const rgb: Uint8Array[] = [];
  for (let i = 0; i < scan.frames; i++) rgb.push(scan.decode(i, await fetchBytes(`${o.scan}/${scan.frameFile(i)}`)));
  const s = await ScanSession.create({ image_size: m.image_size, intrinsics: m.intrinsics, response: 'response.json', responseText, mapSize: o.size }, o.persist, o.backend);
  const t0 = performance.now();
  for (let i = 0; i < rgb.length; i++) {
    const f = m.frames[i];
    await s.ingest(rgb[i], [f.orientation.w, f.orientation.x, f.orientation.y, f.orientation.z], f.exposure_s * (f.gain ?? 1), f.timestamp);
  }
  await s.preview(false);
  const seconds = (performance.now() - t0) / 1e3;
  if (o.persist) await store.clear();
  return { frames: rgb.length, seconds, backend: s.backend, width: m.image_size[0], height: m.image_size[1] };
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
  renderer.setAnimationLoop(loop);
  return { oursMs: Math.min(ours, ours2), standardMs: theirs, width: canvas.width, height: canvas.height, triangles: mesh.geometry.index ? mesh.geometry.index.count / 3 : 0 };
}

/** The sun arrow as drawn (after two frames), in CSS px: its points' box [x0, y0, x1, y1] (start,
 * tip, the rim of its head), and the free band it must stay in; null when it is not shown. */
async function arrowBox() {
  invalidate();
  await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
  const a = rig.arrow;
  if (!a.visible || !group.visible) return null;
  a.updateWorldMatrix(true, true);
  const start = a.getWorldPosition(new THREE.Vector3());
  const tip = a.cone.getWorldPosition(new THREE.Vector3());
  const s = a.getWorldScale(new THREE.Vector3()).x;
  const pts = arrowPoints(start, tip.clone().sub(start).normalize(), tip.distanceTo(start), a.cone.scale.y * s, a.cone.scale.x * s);
  const xs = pts.map((p) => p[0]);
  const ys = pts.map((p) => p[1]);
  const sl = $('statusline').getBoundingClientRect();
  const dock = Math.min(innerHeight, ...[...$('dock').children].filter((e) => (e as HTMLElement).offsetParent !== null).map((e) => e.getBoundingClientRect().top));
  return { box: [Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys)], status: [sl.left, sl.top, sl.right, sl.bottom], dock, length: tip.distanceTo(start) / s };
}

/** Loses the WebGL context (WEBGL_lose_context) and, after `ms`, restores it. */
function loseContext(ms: number) {
  const ext = gl.getExtension('WEBGL_lose_context');
  if (!ext) throw new Error('WEBGL_lose_context is not available');
  ext.loseContext();
  setTimeout(() => ext.restoreContext(), ms);
}

/** The model's bounding box on the canvas in pixels [x0, y0, x1, y1], padded by 15 %. */
function modelRect(): number[] {
  const b = new THREE.Box3().setFromObject(mesh);
  const xs: number[] = [];
  const ys: number[] = [];
  for (let i = 0; i < 8; i++) {
    const p = new THREE.Vector3(i & 1 ? b.max.x : b.min.x, i & 2 ? b.max.y : b.min.y, i & 4 ? b.max.z : b.min.z).project(camera);
    xs.push(((p.x + 1) / 2) * canvas.width);
    ys.push(((1 - p.y) / 2) * canvas.height);
  }
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const px = 0.15 * (x1 - x0);
  const py = 0.15 * (y1 - y0);
  const clamp = (v: number, hi: number) => Math.round(Math.min(Math.max(v, 0), hi));
  return [clamp(x0 - px, canvas.width), clamp(y0 - py, canvas.height), clamp(x1 + px, canvas.width), clamp(y1 + py, canvas.height)];
}

/** The model's projected bounding box in CSS pixels [x0, y0, x1, y1], not clamped to the screen. */
function modelBox(): number[] {
  const b = new THREE.Box3().setFromObject(mesh);
  const r = canvas.getBoundingClientRect();
  const xs: number[] = [];
  const ys: number[] = [];
  for (let i = 0; i < 8; i++) {
    const p = new THREE.Vector3(i & 1 ? b.max.x : b.min.x, i & 2 ? b.max.y : b.min.y, i & 4 ? b.max.z : b.min.z).project(camera);
    xs.push(r.left + ((p.x + 1) / 2) * r.width);
    ys.push(r.top + ((1 - p.y) / 2) * r.height);
  }
  return [Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys)];
}

/** An exported maps zip (base64) against maps `envlight convolve` (exact) wrote to `cli`: the max
 * over every map of |got − cli| / (|cli| + 0.01 · mean|cli| of that map), the fast method's metric. */
async function compareZipWithCli(o: { zip: string; cli: string }) {
  const w = await wasm();
  const entries = unzip(Uint8Array.from(atob(o.zip), (c) => c.charCodeAt(0)), 'export.zip');
  const meta = JSON.parse(new TextDecoder().decode(entries.get('maps.json')!));
  let maxRel = 0;
  for (const l of meta.lobes as { file: string }[]) {
    const got = w.readMap(entries.get(l.file)!, l.file).rgb;
    const ref = w.readMap(await fetchBytes(`${o.cli}/${l.file}`), l.file).rgb;
    if (got.length !== ref.length) return { maxRel: Infinity, environment: meta.environment };
    let mean = 0;
    for (const v of ref) mean += Math.abs(v) / ref.length;
    for (let k = 0; k < ref.length; k++) maxRel = Math.max(maxRel, Math.abs(got[k] - ref[k]) / (Math.abs(ref[k]) + 0.01 * mean + 1e-30));
  }
  return { maxRel, environment: meta.environment, maps: meta.lobes.length, method: meta.method };
}

/** The AR view's floor ratio (issue 18's test): the view drawn with the model hidden (its shadow
 * caster kept) over the view with nothing of ours (the camera image), per pixel, green channel;
 * the shadow region (ratio below halfway to the expected umbra), its median ratio and centroid,
 * and the umbra the lights predict, Ed_rem(up) / (Ed_rem(up) + Σ P·cos/π) (contact shadow off). */
async function shadowProbe(o: { contact?: boolean; turn?: number; away?: [number, number, number] } = {}) {
  lighting.contact.value = o.contact === false ? 0 : 1;
  rig.turn = o.turn ?? 0;
  const grab = async () => {
    invalidate();
    await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
    const c = document.createElement('canvas');
    c.width = canvas.width;
    c.height = canvas.height;
    const g = c.getContext('2d')!;
    g.drawImage(canvas, 0, 0);
    return g.getImageData(0, 0, c.width, c.height).data;
  };
  try {
    mesh.visible = false;
    const withShadow = await grab();
    group.visible = false;
    const bare = await grab();
    const W = canvas.width;
    const eWith = floorEd.rgb[1];
    let eAll = floorEd.rgb[1];
    for (let k = 0; k < rig.lights.length; k++) {
      const c = rig.dir(k).y;
      if (c > 0) eAll += (rig.lights[k].power[1] * c) / Math.PI;
    }
    const expected = eWith / eAll;
    const cut = 1 - 0.5 * (1 - Math.min(expected, 0.8));
    const region: number[] = [];
    let sx = 0;
    let sy = 0;
    for (let p = 0; p < withShadow.length / 4; p++) {
      const b = bare[4 * p + 1];
      if (b < 40) continue;
      const r = withShadow[4 * p + 1] / b;
      if (r < cut) {
        region.push(r);
        sx += p % W;
        sy += Math.floor(p / W);
      }
    }
    region.sort((a, b) => a - b);
    const proj = (v: THREE.Vector3) => {
      const q = v.clone().project(camera);
      return [((q.x + 1) / 2) * W, ((1 - q.y) / 2) * canvas.height];
    };
    const l = rig.lights.length ? rig.dir(0) : new THREE.Vector3(0, 1, 0);
    // The direction away from the light on the floor: the test's own (from the lights' envlight
    // directions), else the page's.
    const away = (o.away ? new THREE.Vector3(...o.away) : new THREE.Vector3(-l.x, 0, -l.z)).normalize().multiplyScalar(0.3);
    return {
      lights: rig.lights.length,
      expected,
      cut,
      count: region.length,
      median: region.length ? region[Math.floor(region.length / 2)] : 1,
      p10: region.length ? region[Math.floor(region.length / 10)] : 1,
      centroid: region.length ? [sx / region.length, sy / region.length] : null,
      base: proj(group.position),
      away: proj(group.position.clone().add(away)),
      canvas: [W, canvas.height],
    };
  } finally {
    mesh.visible = true;
    group.visible = true;
    lighting.contact.value = 1;
    rig.turn = 0;
    invalidate();
  }
}

/** The engines zip (base64) read back by three.js (KTX2Loader on the KTX2 files, ObjectLoader on
 * lightprobe.json, GLTFLoader on model.glb) against the CLI's `envlight export` files at `cli`
 * (URLs of specular_phong.ktx2, irradiance.ktx2 and lightprobe.json). */
async function checkEngineFiles(o: { zip: string; cli: string }) {
  const entries = unzip(Uint8Array.from(atob(o.zip), (c) => c.charCodeAt(0)), 'engines.zip');
  const { KTX2Loader } = await import('three/examples/jsm/loaders/KTX2Loader.js');
  const loader = new KTX2Loader().detectSupport(renderer);
  const out: Record<string, unknown> = {};
  for (const f of ['specular_phong.ktx2', 'irradiance.ktx2']) {
    const mine = entries.get(f);
    const cli = await fetchBytes(`${o.cli}/${f}`);
    if (!mine) {
      out[f] = { missing: true };
      continue;
    }
    let same = mine.length === cli.length;
    for (let i = 0; same && i < mine.length; i++) same = mine[i] === cli[i];
    // What three's loader reads: the texel data of every level, compared value by value.
    const a = (await (loader as unknown as { _createTexture(b: ArrayBuffer): Promise<THREE.Texture> })._createTexture(mine.slice().buffer as ArrayBuffer)) as THREE.DataTexture;
    const b = (await (loader as unknown as { _createTexture(b: ArrayBuffer): Promise<THREE.Texture> })._createTexture(cli.slice().buffer as ArrayBuffer)) as THREE.DataTexture;
    const lv = (t: THREE.DataTexture) => (t.mipmaps?.length ? t.mipmaps : [t.image]).map((m) => (m as { data: Float32Array }).data);
    const la = lv(a);
    const lb = lv(b);
    let maxAbs = 0;
    let values = 0;
    for (let k = 0; k < Math.min(la.length, lb.length); k++) {
      for (let i = 0; i < la[k].length; i++) maxAbs = Math.max(maxAbs, Math.abs(la[k][i] - lb[k][i]));
      values += la[k].length;
    }
    out[f] = { bytesEqual: same, bytes: mine.length, loader: a.isDataTexture ? 'DataTexture' : 'texture', type: a.type === THREE.FloatType ? 'float' : String(a.type), levels: [la.length, lb.length], values, maxAbs, width: a.image.width, height: a.image.height };
  }
  const pj = entries.get('lightprobe.json');
  if (pj) {
    const mine = new THREE.ObjectLoader().parse(JSON.parse(new TextDecoder().decode(pj))) as THREE.LightProbe;
    const cli = new THREE.ObjectLoader().parse(await (await fetch(`${o.cli}/lightprobe.json`)).json()) as THREE.LightProbe;
    let maxRel = 0;
    let scale = 0;
    for (const c of cli.sh.coefficients) scale = Math.max(scale, Math.abs(c.x), Math.abs(c.y), Math.abs(c.z));
    mine.sh.coefficients.forEach((c, i) => {
      const r = cli.sh.coefficients[i];
      maxRel = Math.max(maxRel, Math.abs(c.x - r.x) / scale, Math.abs(c.y - r.y) / scale, Math.abs(c.z - r.z) / scale);
    });
    out.probe = { type: mine.type, isLightProbe: !!mine.isLightProbe, maxRel, l00: mine.sh.coefficients[0].toArray() };
  }
  const glb = entries.get('model.glb');
  if (glb) {
    const g = await new GLTFLoader().parseAsync(glb.slice().buffer as ArrayBuffer, '');
    let vertices = 0;
    let color = false;
    let occlusion = false;
    let sumAo = 0;
    g.scene.traverse((x) => {
      const m = x as THREE.Mesh;
      if (!m.isMesh) return;
      vertices += m.geometry.getAttribute('position').count;
      const c = m.geometry.getAttribute('color');
      if (c) {
        color = true;
        for (let i = 0; i < c.count; i++) sumAo += c.getX(i);
      }
      occlusion ||= !!(m.material as THREE.MeshStandardMaterial).aoMap;
    });
    out.glb = { vertices, color, occlusion, sumAo };
  }
  out.about = JSON.parse(new TextDecoder().decode(entries.get('engines.json')!));
  return out;
}

/** The canvas as PNG bytes (base64) after two rendered frames. */
async function snapshot(): Promise<string> {
  invalidate();
  await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
  return canvas.toDataURL('image/png').split(',')[1];
}

// Installable and offline: the service worker caches the app (secure contexts only).
const offline = 'serviceWorker' in navigator && isSecureContext
  ? navigator.serviceWorker.register('./sw.js').then(() => navigator.serviceWorker.ready).then(() => true).catch(() => false)
  : Promise.resolve(false);

if (params.has('size')) {
  const sel = $<HTMLSelectElement>('size');
  const v = String(Math.round(Number(params.get('size'))));
  if (![...sel.options].some((o) => o.value === v) && Number(v) >= 1 && Number(v) <= 4096) sel.add(new Option(v, v));
  sel.value = v;
}
if (params.has('backend')) $<HTMLSelectElement>('backend').value = params.get('backend')!;
if (params.has('method')) $<HTMLSelectElement>('method').value = params.get('method')!;
if (params.has('livesize')) {
  const sel = $<HTMLSelectElement>('live-size');
  const v = params.get('livesize')!;
  if (![...sel.options].some((o) => o.value === v) && Number(v) >= 8 && Number(v) <= 1024) sel.add(new Option(`${v}²`, v));
  sel.value = v;
}
if (params.has('aosamples')) {
  const sel = $<HTMLSelectElement>('ao-samples');
  const v = String(Math.round(Number(params.get('aosamples'))));
  if (![...sel.options].some((o) => o.value === v) && Number(v) >= 1 && Number(v) <= 4096) sel.add(new Option(v, v));
  sel.value = v;
}
if (params.has('shininess')) $<HTMLInputElement>('shininess').value = params.get('shininess')!;
if (params.has('model')) $<HTMLSelectElement>('model').value = params.get('model')!;

resize();
const ready = (async () => {
  status('Opening envlight…');
  // The CPU worker compiles its wasm while the page does its own.
  warmWorker('convolve'); // the quick maps run there
  const mb = (b: number) => (b / 1e6).toFixed(1);
  splash('engine', 0, 'Loading the lighting engine (once)');
  await wasm((d, t) => splash('engine', t ? d / t : 0, `Loading the lighting engine (once): ${mb(d)}${t ? ` of ${mb(t)}` : ''} MB`));
  splash('engine', 1, 'Starting the lighting engine');
  timing.wasm = performance.now();
  splash('room');
  const name = $<HTMLSelectElement>('model').value;
  await useModel(name, undefined, false);
  timing.model = performance.now();
  splash('room', 0.4);
  await loadBundled('venice');
  timing.room = performance.now();
  await showKept();
  splash('lit');
  if (!params.has('test')) {
    const maps = compute().catch((e) => fail(String(e?.message ?? e)));
    // AO once the first maps are on the model: the bake holds the main thread for about a second.
    await Promise.race([firstMaps, maps]);
    await bakeModel(name);
    await maps;
  } else {
    splashDone();
    await bakeModel(name);
    status('Ready (test mode)');
  }
})().catch((e) => fail(String(e?.message ?? e)));

(window as unknown as { envlight: unknown }).envlight = {
  ready,
  offline,
  compareWithCli,
  compareCaptureWithCli,
  calibrateWithCli,
  benchConvolve,
  compareSplit,
  cancelSplit,
  compareGpuFast,
  cancelGpuFast,
  gpuWorkerState,
  benchMerge,
  benchScan,
  benchShading,
  compute,
  setOrientation,
  loseContext,
  snapshot,
  modelRect,
  modelBox,
  compareZipWithCli,
  shadowProbe,
  arrowBox,
  missingParts: (cov: number[], n: number, view: [number, number, number] | null) => missingParts(Float32Array.from(cov), n, view),
  chooseAuto,
  gpuExactLobes,
  // Tests: as if GPU `b` could not be opened in a worker (its fast method falls back to the exact sums here).
  failWorkerGpu: (b: 'webgpu' | 'webgl2', why: string) => ((speeds.workerFailed ??= {})[b] = why),
  speeds: () => JSON.parse(JSON.stringify(speeds)),
  exportEngines: async () => btoa(Array.from(await exportEngines(), (c) => String.fromCharCode(c)).join('')),
  checkEngineFiles,
  loadAoLightmap: async (b64: string, name: string) => useAoLightmap(Uint8Array.from(atob(b64), (c) => c.charCodeAt(0)), name),
  state: () => ({
    result: !!current,
    status: $('status').title, // the whole text (Settings → Details)
    line: $('status').textContent, // what the status line shows
    error: $('error').textContent,
    coverage,
    frames: session?.frames.length ?? 0,
    scanning,
    mode,
    cameraFrames,
    kept: $('kept').hidden ? '' : $('kept-text').textContent,
    placed: group.visible ? group.position.toArray() : null,
    model: modelName,
    maps: current ? { size: current.size, quick: current.quick, file: current.source.file, sha256: current.source.sha256, id: current.source.id } : null,
    environment: { ...envSource },
    job: (job ?? aoJob)?.what ?? '',
    aoJob: aoJob?.what ?? '',
    live: { gen: live.gen, refreshes: live.refreshes, dropped: live.dropped, applied: live.applied, delays: live.delays, seconds: live.seconds, size: live.size, sizes: live.sizes, cost: Object.fromEntries(live.cost), running: live.running, pending: live.pending, stages: live.stages },
    ao: aoFor === mesh.geometry ? { note: aoNote, sum: (mesh.geometry.getAttribute('aoVertex').array as Float32Array).reduce((a, v) => a + v, 0), floor: floor?.uuid ?? '' } : null,
    timing,
    lights: found.maps && found.maps === current?.maps ? { count: found.list.length, stop: found.stop, directions: found.list.map((l) => l.direction), ms: found.ms, removeMs: found.removeMs, maps: found.rem.length } : null,
    lightsPending: !!lightsFor,
  }),
};
