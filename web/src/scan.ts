// Scan mode (paper §3.1 on a phone): the rear camera's frames, each with the device's orientation
// (camera → world, +z up) and, where the browser allows manual exposure, a known exposure time
// from a sweep, merge into an angular HDR map as they arrive (WebGPU compute, else the CPU). The
// scan is kept in IndexedDB frame by frame and exports as a capture zip the CLI reads.
//
// Conventions: quaternions are [w, x, y, z]. Device frame (W3C): x right, y up the screen, z out
// of the screen; world: x east, y north, z up (the sensors' frame = envlight's +z up). Camera
// frame (capture format, OpenCV): x right, y down, z along the optical axis — the rear camera
// looks along the device's −z, so camera → device is a half turn about x.
import { zipSync } from 'fflate';
import { wasm, gpu, runInWorker } from './envlight';
import { store, type StoredFrame, type StoredHeader } from './store';
import type * as Pkg from './pkg/envlight_wasm.js';

export type Q = [number, number, number, number];

export function qmul(a: Q, b: Q): Q {
  const [aw, ax, ay, az] = a;
  const [bw, bx, by, bz] = b;
  return [
    aw * bw - ax * bx - ay * by - az * bz,
    aw * bx + ax * bw + ay * bz - az * by,
    aw * by - ax * bz + ay * bw + az * bx,
    aw * bz + ax * by - ay * bx + az * bw,
  ];
}
export const qaxis = (axis: [number, number, number], rad: number): Q => {
  const s = Math.sin(rad / 2);
  return [Math.cos(rad / 2), axis[0] * s, axis[1] * s, axis[2] * s];
};
/** v rotated by q. */
export function qrot(q: Q, v: [number, number, number]): [number, number, number] {
  const r = qmul(qmul(q, [0, ...v]), [q[0], -q[1], -q[2], -q[3]]);
  return [r[1], r[2], r[3]];
}
const CAMERA_IN_DEVICE = qaxis([1, 0, 0], Math.PI);
/** Camera → world from device (screen) → world. */
export const cameraFromDevice = (dev: Q): Q => qmul(dev, CAMERA_IN_DEVICE);
/** Device → world from camera → world. */
export const deviceFromCamera = (cam: Q): Q => qmul(cam, CAMERA_IN_DEVICE);

const deg = Math.PI / 180;

/** A source of device (screen) → world orientations. */
export interface Orientation {
  kind: string;
  get(): Q | null;
  stop(): void;
}

/** Orientation set by tests (window.envlight.setOrientation): the sensors' stand-in. */
export const injected: { q: Q | null } = { q: null };

/** Opens the best orientation source: AbsoluteOrientationSensor (Chrome), else
 * DeviceOrientationEvent (iOS asks for permission: call from a user gesture). */
export async function openOrientation(mode: 'auto' | 'inject'): Promise<Orientation> {
  if (mode === 'inject') return { kind: 'injected (test)', get: () => injected.q, stop: () => {} };
  const errors: string[] = [];
  const W = window as unknown as { AbsoluteOrientationSensor?: any; DeviceOrientationEvent?: any };
  if (W.AbsoluteOrientationSensor) {
    try {
      if (navigator.permissions) {
        const names = ['accelerometer', 'gyroscope', 'magnetometer'];
        const st = await Promise.all(names.map((n) => navigator.permissions.query({ name: n as PermissionName }).then((r) => r.state).catch(() => 'prompt')));
        const denied = names.filter((_, i) => st[i] === 'denied');
        if (denied.length) throw new Error(`permission denied for ${denied.join(', ')}`);
      }
      const s = new W.AbsoluteOrientationSensor({ frequency: 60, referenceFrame: 'screen' });
      await new Promise<void>((resolve, reject) => {
        const t = setTimeout(() => reject(new Error('no reading within 1.5 s')), 1500);
        s.addEventListener('reading', () => (clearTimeout(t), resolve()), { once: true });
        s.addEventListener('error', (e: any) => (clearTimeout(t), reject(new Error(e.error?.message ?? 'sensor error'))), { once: true });
        s.start();
      });
      return {
        kind: 'AbsoluteOrientationSensor',
        get: () => (s.quaternion ? [s.quaternion[3], s.quaternion[0], s.quaternion[1], s.quaternion[2]] : null),
        stop: () => s.stop(),
      };
    } catch (e) {
      errors.push(`AbsoluteOrientationSensor: ${(e as Error).message}`);
    }
  }
  if (W.DeviceOrientationEvent) {
    try {
      if (typeof W.DeviceOrientationEvent.requestPermission === 'function') {
        const p = await W.DeviceOrientationEvent.requestPermission();
        if (p !== 'granted') throw new Error('permission denied');
      }
      let last: Q | null = null;
      const ev = 'ondeviceorientationabsolute' in window ? 'deviceorientationabsolute' : 'deviceorientation';
      const on = (e: DeviceOrientationEvent) => {
        if (e.alpha === null || e.beta === null || e.gamma === null) return;
        // Z-X'-Y'' intrinsic Euler angles (W3C), then the screen's rotation about the device's z.
        const screenAngle = (screen.orientation?.angle ?? 0) * deg;
        last = qmul(qmul(qmul(qaxis([0, 0, 1], e.alpha * deg), qaxis([1, 0, 0], e.beta * deg)), qaxis([0, 1, 0], e.gamma * deg)), qaxis([0, 0, 1], -screenAngle));
      };
      addEventListener(ev, on as EventListener);
      await new Promise<void>((resolve, reject) => {
        const t0 = performance.now();
        const poll = () => (last ? resolve() : performance.now() - t0 > 1500 ? reject(new Error('no events within 1.5 s')) : setTimeout(poll, 50));
        poll();
      }).catch((e) => {
        removeEventListener(ev, on as EventListener);
        throw e;
      });
      return { kind: `DeviceOrientationEvent (${ev})`, get: () => last, stop: () => removeEventListener(ev, on as EventListener) };
    } catch (e) {
      errors.push(`DeviceOrientationEvent: ${(e as Error).message}`);
    }
  }
  throw new Error(
    `No orientation sensor: ${errors.length ? errors.join('; ') : 'this browser has no orientation sensor API'}. ` +
      'A scan needs the phone\'s orientation for every frame; on a phone allow motion sensors for this site, on a desktop use replay (load a capture zip or an HDRI).',
  );
}

export interface Camera {
  video: HTMLVideoElement;
  track: MediaStreamTrack;
  width: number;
  height: number;
  stop(): void;
}

/** The rear camera, 1280×720 where offered. */
export async function openCamera(again = 'Scan this room'): Promise<Camera> {
  if (!navigator.mediaDevices?.getUserMedia) {
    throw new Error('This browser gives no camera access here (getUserMedia needs a secure context: https:// or localhost).');
  }
  let stream: MediaStream;
  try {
    stream = await navigator.mediaDevices.getUserMedia({ video: { facingMode: { ideal: 'environment' }, width: { ideal: 1280 }, height: { ideal: 720 } }, audio: false });
  } catch (e) {
    const n = (e as DOMException).name;
    if (n === 'NotAllowedError' || n === 'SecurityError') {
      throw new Error(`Camera permission was denied. Allow the camera for this site in the browser\'s site settings and press ${again} again — or try a sample room.`);
    }
    if (n === 'NotFoundError' || n === 'OverconstrainedError') throw new Error('No camera was found on this device; try a sample room, or import a capture in Settings.');
    if (n === 'NotReadableError') throw new Error('The camera is in use by another app or tab; close it and try again.');
    throw new Error(`The camera could not be opened: ${(e as Error).message}`);
  }
  const video = document.createElement('video');
  video.muted = true;
  video.playsInline = true;
  video.srcObject = stream;
  await video.play();
  const track = stream.getVideoTracks()[0];
  return { video, track, width: video.videoWidth, height: video.videoHeight, stop: () => stream.getTracks().forEach((t) => t.stop()) };
}

/** Manual exposure where the browser offers it (Android Chrome): a sweep of times around the
 * auto exposure's (±`stops`, `steps` of them), in seconds; null where it does not (iOS, most
 * desktops). */
export async function exposureSweep(track: MediaStreamTrack, stops = 2, steps = 3): Promise<{ times: number[]; set(t: number): Promise<number> } | null> {
  const caps = (track.getCapabilities?.() ?? {}) as any;
  if (!caps.exposureMode?.includes?.('manual') || !caps.exposureTime) return null;
  const set0 = (track.getSettings() as any).exposureTime as number | undefined;
  const lo = caps.exposureTime.min as number;
  const hi = caps.exposureTime.max as number;
  const mid = Math.min(Math.max(set0 ?? Math.sqrt(lo * hi), lo), hi);
  // Units of 100 µs (mediacapture-image).
  const times = Array.from({ length: steps }, (_, i) => mid * 2 ** (stops * ((2 * i) / (steps - 1) - 1))).map((t) => Math.min(Math.max(t, lo), hi));
  return {
    times: times.map((t) => t * 1e-4),
    async set(t: number) {
      await track.applyConstraints({ advanced: [{ exposureMode: 'manual', exposureTime: t / 1e-4 } as any] });
      await new Promise((r) => setTimeout(r, 120)); // a few frames for the sensor to apply it
      return ((track.getSettings() as any).exposureTime ?? t / 1e-4) * 1e-4;
    },
  };
}

/** Pinhole intrinsics from a horizontal field of view on the long side (no distortion known). */
export function intrinsicsFromFov(w: number, h: number, fovDeg: number) {
  const f = Math.max(w, h) / 2 / Math.tan((fovDeg * deg) / 2);
  return { fx: f, fy: f, cx: w / 2, cy: h / 2, k1: 0, k2: 0, vignetting: [0, 0] as [number, number] };
}

/** Per-pixel unit direction and solid angle of an N×N angular map (envlight's layout). */
function angularTable(n: number) {
  const dir = new Float32Array(n * n * 3);
  const sa = new Float32Array(n * n);
  for (let j = 0; j < n; j++) {
    for (let i = 0; i < n; i++) {
      const u = (2 * (i + 0.5)) / n - 1;
      const v = 1 - (2 * (j + 0.5)) / n;
      const r = Math.hypot(u, v);
      const k = j * n + i;
      if (r > 1) continue;
      const t = Math.PI * r;
      const s = r > 1e-9 ? Math.sin(t) / r : Math.PI;
      dir.set([u * s, v * s, Math.cos(t)], 3 * k);
      sa[k] = (r > 1e-9 ? Math.sin(t) / r : Math.PI) * Math.PI * (2 / n) ** 2;
    }
  }
  return { dir, sa };
}

export interface Guidance {
  /** Fraction of the sphere covered (solid angle). */
  coverage: number;
  text: string;
  /** Direction (world) of the largest missing region near the view, or null when done. */
  target: [number, number, number] | null;
}

/** Where to turn next: the 8 × 4 azimuth/elevation cell with the most missing solid angle,
 * discounted by how far it is from where the camera looks now. */
export function guidance(coverage: Float32Array, n: number, view: [number, number, number] | null): Guidance {
  const { dir, sa } = tables(n);
  const cells = new Float64Array(32);
  const centre = Array.from({ length: 32 }, () => [0, 0, 0]);
  let covered = 0;
  let total = 0;
  for (let k = 0; k < n * n; k++) {
    if (!sa[k]) continue;
    total += sa[k];
    if (coverage[3 * k + 1] > 0) {
      covered += sa[k];
      continue;
    }
    const [x, y, z] = [dir[3 * k], dir[3 * k + 1], dir[3 * k + 2]];
    const az = Math.floor(((Math.atan2(y, x) / (2 * Math.PI) + 1) % 1) * 8) % 8;
    const el = Math.min(3, Math.floor(((Math.asin(Math.max(-1, Math.min(1, z))) / Math.PI + 0.5) * 4)));
    const c = el * 8 + az;
    cells[c] += sa[k];
    centre[c][0] += x * sa[k];
    centre[c][1] += y * sa[k];
    centre[c][2] += z * sa[k];
  }
  const frac = covered / (total || 1);
  let best = -1;
  let score = 0;
  for (let c = 0; c < 32; c++) {
    if (cells[c] < 0.02) continue; // ignore slivers (< ~0.2 % of the sphere)
    const d = centre[c];
    const l = Math.hypot(d[0], d[1], d[2]) || 1;
    const ang = view ? Math.acos(Math.max(-1, Math.min(1, (d[0] * view[0] + d[1] * view[1] + d[2] * view[2]) / l))) : 0;
    const s = cells[c] / (1 + ang / (Math.PI / 4));
    if (s > score) {
      score = s;
      best = c;
    }
  }
  if (best < 0) return { coverage: frac, text: 'the whole sphere is covered', target: null };
  const d = centre[best];
  const l = Math.hypot(d[0], d[1], d[2]) || 1;
  const t: [number, number, number] = [d[0] / l, d[1] / l, d[2] / l];
  if (!view) return { coverage: frac, text: 'point the camera around you', target: t };
  let dAz = (Math.atan2(t[1], t[0]) - Math.atan2(view[1], view[0])) / deg;
  dAz = ((dAz + 540) % 360) - 180;
  const dEl = (Math.asin(t[2]) - Math.asin(Math.max(-1, Math.min(1, view[2])))) / deg;
  const parts: string[] = [];
  if (Math.abs(dAz) > 15) parts.push(`turn ${dAz > 0 ? 'left' : 'right'} ${Math.round(Math.abs(dAz))}°`);
  if (Math.abs(dEl) > 15) parts.push(`tilt ${dEl > 0 ? 'up' : 'down'} ${Math.round(Math.abs(dEl))}°`);
  return { coverage: frac, text: parts.length ? `${parts.join(' and ')}: that part is still missing` : 'hold here: this part is still missing', target: t };
}
/** What a partial scan lacks, in a phone user's words: the uncovered share of each part of the
 * sphere — overhead (elevation > 30°), below (< −30°) and the four quarters of the band around the
 * horizon, named relative to the view's heading (ahead, left, behind, right; north, east… without
 * one). Each part's `missing` is its uncovered solid angle over its own. */
export interface MissingPart {
  name: string;
  missing: number;
}
export function missingParts(coverage: Float32Array, n: number, view: [number, number, number] | null): { covered: number; parts: MissingPart[]; text: string } {
  const { dir, sa } = tables(n);
  // 0 overhead, 1 below, 2..5 the band: ahead, left, behind, right of the heading.
  const all = new Float64Array(6);
  const gap = new Float64Array(6);
  const heading = view && Math.hypot(view[0], view[1]) > 1e-3 ? Math.atan2(view[1], view[0]) : Math.PI / 2; // no heading: north
  let total = 0;
  let covered = 0;
  for (let k = 0; k < n * n; k++) {
    if (!sa[k]) continue;
    const z = dir[3 * k + 2];
    let part: number;
    if (z > 0.5) part = 0;
    else if (z < -0.5) part = 1;
    else {
      const rel = ((((Math.atan2(dir[3 * k + 1], dir[3 * k]) - heading) / (2 * Math.PI) + 1.125) % 1) + 1) % 1; // 0 = ahead ± 45°, counter-clockwise
      part = 2 + Math.min(3, Math.floor(rel * 4));
    }
    all[part] += sa[k];
    total += sa[k];
    if (coverage[3 * k + 1] > 0) covered += sa[k];
    else gap[part] += sa[k];
  }
  const band = view ? ['in front of you', 'to your left', 'behind you', 'to your right'] : ['to the north', 'to the west', 'to the south', 'to the east'];
  const names = ['the ceiling or sky above you', 'the floor below you', ...band.map((b) => `what is ${b}`)];
  const parts = names.map((name, i) => ({ name, missing: all[i] ? gap[i] / all[i] : 0 }));
  // Nearly nothing scanned: what there is, not six parts all missing.
  const few = parts.filter((p) => p.missing < 0.9);
  if (parts.length - few.length >= 4) {
    const and = (l: string[]) => (l.length > 1 ? `${l.slice(0, -1).join(', ')} and ${l.at(-1)}` : (l[0] ?? ''));
    return { covered: covered / (total || 1), parts, text: few.length ? `Missing: nearly everything; only part of ${and(few.map((p) => p.name))} is scanned.` : 'Missing: nearly everything.' };
  }
  // A part counts as missing from a fifth of it on; the most missing first.
  const list = parts
    .filter((p) => p.missing >= 0.2)
    .sort((a, b) => b.missing - a.missing)
    .map((p, i) => `${p.name} (${Math.round(100 * p.missing)}\u00a0%${i === 0 ? ' of it' : ''})`);
  const text = list.length ? `Missing: ${list.length > 1 ? `${list.slice(0, -1).join(', ')} and ${list.at(-1)}` : list[0]}.` : 'Only small gaps are missing.';
  return { covered: covered / (total || 1), parts, text };
}
const tableCache = new Map<number, ReturnType<typeof angularTable>>();
function tables(n: number) {
  if (!tableCache.has(n)) tableCache.set(n, angularTable(n));
  return tableCache.get(n)!;
}

/** 8-bit RGB → PNG bytes (lossless: a 2D canvas keeps opaque pixels exactly), in the "png"
 * worker (Chrome encodes an OffscreenCanvas's PNG on the calling thread: ~0.15 s of the page's
 * thread a 640×360 frame here, the largest part of a scan's main-thread time); on the page where
 * a worker has no OffscreenCanvas. */
export async function encodePng(rgb: Uint8Array, w: number, h: number): Promise<Uint8Array> {
  if (pngInWorker) {
    try {
      const copy = rgb.slice(); // the caller keeps its frame
      return (await runInWorker<{ png: Uint8Array }>({ op: 'png', rgb: copy, width: w, height: h }, [copy.buffer], undefined, 'png')).png;
    } catch {
      pngInWorker = false;
    }
  }
  return encodePngHere(rgb, w, h);
}
let pngInWorker = typeof Worker !== 'undefined';
async function encodePngHere(rgb: Uint8Array, w: number, h: number): Promise<Uint8Array> {
  const c = new OffscreenCanvas(w, h);
  const g = c.getContext('2d')!;
  const img = g.createImageData(w, h);
  for (let i = 0, j = 0; i < rgb.length; i += 3, j += 4) {
    img.data[j] = rgb[i];
    img.data[j + 1] = rgb[i + 1];
    img.data[j + 2] = rgb[i + 2];
    img.data[j + 3] = 255;
  }
  g.putImageData(img, 0, 0);
  return new Uint8Array(await (await c.convertToBlob({ type: 'image/png' })).arrayBuffer());
}

const ZIP_TIME = new Date('2026-01-01T00:00:00Z');

/** A merge result as the page uses it (from the GPU merger or the CPU worker). */
export interface MergedLike {
  map: Pkg.Map;
  coverage: Pkg.Map;
  stats: string;
}

/** The live merge: on WebGPU in the page (`Merger.gpu`), or on the CPU in the "merge" worker. */
interface LiveMerger {
  add(rgb: Uint8Array, q: Q, exposure: number): Promise<void>;
  preview(fill: boolean): Promise<MergedLike>;
}

function gpuMerger(m: Pkg.Merger): LiveMerger {
  return {
    add: async (rgb, q, e) => m.addFrame(rgb, new Float64Array(q), e),
    preview: async (fill) => (await m.preview(fill)) as Pkg.Merged,
  };
}

async function workerMerger(h: StoredHeader): Promise<LiveMerger> {
  const w = await wasm();
  await runInWorker({ op: 'merge-begin', width: h.image_size[0], height: h.image_size[1], intrinsics: JSON.stringify(h.intrinsics), response: h.responseText ?? h.response, size: h.mapSize }, [], undefined, 'merge');
  return {
    add: async (rgb, q, exposure) => {
      await runInWorker({ op: 'merge-add', rgb, q, exposure }, [], undefined, 'merge');
    },
    preview: async (fill) => {
      const r = await runInWorker<{ width: number; rgb: Float32Array; coverage: Float32Array; stats: string }>({ op: 'merge-preview', fill }, [], undefined, 'merge');
      return { map: new w.Map('angular', r.width, r.width, r.rgb), coverage: new w.Map('angular', r.width, r.width, r.coverage), stats: r.stats };
    },
  };
}

/** A scan: its header, its frames (PNG bytes + manifest entries) and the live merge. */
export class ScanSession {
  frames: StoredFrame[] = [];
  pngs: Uint8Array[] = [];
  /** Frames merged so far, and when each was (performance.now(), ms; NaN for restored frames):
   * what the maps that follow the scan measure their delay from. */
  merged = 0;
  mergedAt: number[] = [];
  /** Called after each frame is merged (the maps that follow the scan listen). */
  onMerged: (n: number) => void = () => {};
  /** Where the live merge runs: WebGPU in the page, or the CPU in a worker. */
  backend: 'webgpu' | 'cpu' = 'cpu';
  private merger!: LiveMerger;
  private scan!: Pkg.Scan;
  /** Merger calls one at a time: a GPU read-back (preview) must not overlap a frame's merge. */
  private queue: Promise<unknown> = Promise.resolve();
  private serial<T>(f: () => Promise<T> | T): Promise<T> {
    const p = this.queue.then(f, f);
    this.queue = p.catch(() => {});
    return p;
  }
  private constructor(readonly header: StoredHeader, private persist: boolean) {}

  /** A new scan; `persist` keeps it in IndexedDB. The merge runs on WebGPU where the browser has
   * it, else on the CPU. */
  static async create(header: StoredHeader, persist: boolean, backend: 'auto' | 'webgpu' | 'cpu' = 'auto'): Promise<ScanSession> {
    const w = await wasm();
    const s = new ScanSession(header, persist);
    s.scan = w.Scan.live(header.image_size[0], header.image_size[1], JSON.stringify(header.intrinsics), header.responseText ?? header.response);
    s.merger = await s.newMerger(backend);
    if (persist) await store.begin(header);
    return s;
  }

  private async newMerger(backend: 'auto' | 'webgpu' | 'cpu'): Promise<LiveMerger> {
    const w = await wasm();
    if (backend !== 'cpu') {
      try {
        const m = w.Merger.gpu(this.scan, this.header.mapSize, await gpu('webgpu'));
        this.backend = 'webgpu';
        return gpuMerger(m);
      } catch (e) {
        if (backend === 'webgpu') throw e;
      }
    }
    this.backend = 'cpu';
    return workerMerger(this.header);
  }

  /** Whether every frame has an exposure time (else the final merge estimates them). */
  get exposuresKnown() {
    return this.frames.length > 0 && this.frames.every((f) => f.exposure_s !== undefined);
  }

  /** Adds a frame: merged now, stored (PNG) for export, the final merge and reloads. */
  async ingest(rgb: Uint8Array, q: Q, exposure: number | null, timestamp: number, png?: Uint8Array) {
    const i = this.frames.length;
    const f: StoredFrame = {
      file: `frames/${String(i).padStart(6, '0')}.png`,
      timestamp,
      orientation: { w: q[0], x: q[1], y: q[2], z: q[3] },
      ...(exposure !== null ? { exposure_s: exposure, gain: 1 } : {}),
    };
    await this.serial(async () => {
      await this.merger.add(rgb, q, exposure ?? 1);
      this.mergedAt.push(performance.now());
      this.merged++;
    });
    this.onMerged(this.merged);
    const bytes = png ?? (await encodePng(rgb, this.header.image_size[0], this.header.image_size[1]));
    this.frames.push(f);
    this.pngs.push(bytes);
    if (this.persist) await store.add(i, f, bytes);
  }

  /** The map so far and its coverage (for the live view and guidance). */
  async preview(fill = false): Promise<MergedLike> {
    return this.serial(() => this.merger.preview(fill));
  }

  /** The map so far, and how many frames it holds (read in the same turn of the queue). */
  async previewCounted(fill = false): Promise<{ m: MergedLike; frames: number; started: number }> {
    return this.serial(async () => {
      const frames = this.merged;
      const started = performance.now();
      return { m: await this.merger.preview(fill), frames, started };
    });
  }

  /** The capture manifest (capture.json) of the frames so far. */
  manifest(): string {
    const h = this.header;
    return JSON.stringify(
      { format: 'envlight-capture', version: 1, image_size: h.image_size, intrinsics: h.intrinsics, response: h.response, frames: this.frames },
      null,
      1,
    );
  }

  /** The capture as a zip (capture.json, the response file, frames/*.png): deterministic bytes. */
  zip(): Uint8Array {
    const files: Record<string, [Uint8Array, { level: 0; mtime: Date }]> = {};
    const add = (n: string, b: Uint8Array) => (files[n] = [b, { level: 0, mtime: ZIP_TIME }]);
    add('capture.json', new TextEncoder().encode(this.manifest()));
    if (this.header.responseText && this.header.response !== 'srgb' && this.header.response !== 'linear') {
      add(this.header.response, new TextEncoder().encode(this.header.responseText));
    }
    this.frames.forEach((f, i) => add(f.file, this.pngs[i]));
    return zipSync(files);
  }

  /** Rebuilds a session from stored frames (a kept scan, or an imported capture zip). */
  static async restore(header: StoredHeader, frames: StoredFrame[], pngs: Uint8Array[], persist: boolean, backend: 'auto' | 'webgpu' | 'cpu' = 'auto', progress: (d: number, t: number) => void = () => {}) {
    const w = await wasm();
    const s = await ScanSession.create(header, false, backend);
    s.persist = persist;
    const scan = new w.Scan(JSON.stringify({ format: 'envlight-capture', version: 1, image_size: header.image_size, intrinsics: header.intrinsics, response: header.response, frames }), header.responseText);
    for (let i = 0; i < frames.length; i++) {
      const o = frames[i].orientation;
      const rgb = scan.decode(i, pngs[i]);
      await s.serial(() => s.merger.add(rgb, [o.w, o.x, o.y, o.z], frames[i].exposure_s !== undefined ? frames[i].exposure_s! * (frames[i].gain ?? 1) : 1));
      s.merged++;
      s.mergedAt.push(NaN);
      s.frames.push(frames[i]);
      s.pngs.push(pngs[i]);
      progress(i + 1, frames.length);
      if (i % 8 === 7) await new Promise((r) => setTimeout(r, 0));
    }
    return s;
  }
}
