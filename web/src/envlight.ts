// The wasm package, loaded lazily on first use (its size is reported by build-wasm.sh).
import type * as Pkg from './pkg/envlight_wasm.js';

export type Wasm = typeof Pkg;
let loading: Promise<Wasm> | null = null;

export function wasm(): Promise<Wasm> {
  if (!loading) {
    loading = (async () => {
      const m = await import('./pkg/envlight_wasm.js');
      await m.default();
      return m as unknown as Wasm;
    })();
  }
  return loading;
}

export type Backend = 'auto' | 'webgpu' | 'webgl2' | 'cpu';

/** What the page needs of a set of maps (wasm `Maps`, or the CPU worker's files). */
export interface MapsLike {
  readonly count: number;
  map(i: number): Pkg.Map;
  exponent(i: number): number;
  fileName(i: number): string;
  mapsJson(): string;
}

export interface Result {
  maps: MapsLike;
  backend: string;
  adapter: string;
  seconds: number;
  /** Why auto skipped the back ends before this one ("" if it did not). */
  skipped: string;
}

const devices = new Map<string, Promise<Pkg.Gpu>>();

/** Opens (once) a GPU device on `b`. */
export async function gpu(b: 'webgpu' | 'webgl2'): Promise<Pkg.Gpu> {
  const w = await wasm();
  if (!devices.has(b)) {
    const p = w.Gpu.open(b);
    devices.set(b, p);
    p.catch(() => devices.delete(b));
  }
  return devices.get(b)!;
}

/** Forgets the GPU devices (after a lost device: the next use opens a new one). */
export function dropDevices() {
  devices.clear();
}

// CPU workers, started on first use: "main" for the convolution, the capture pipeline and the
// calibration, "merge" for the live scan's CPU merge (so a long convolution never stalls a scan).
const workers = new Map<string, Worker>();
let jobs = 0;
const pending = new Map<number, { worker: string; resolve: (v: any) => void; reject: (e: Error) => void; progress?: (p: any) => void }>();

/** A job stopped by the page (a newer job or Cancel): not an error to show. */
export class Cancelled extends Error {
  constructor(what = 'cancelled') {
    super(what);
    this.name = 'Cancelled';
  }
}

/** Stops worker `name` at once (its jobs reject with Cancelled); the next job starts a new one. */
export function cancelWorker(name: string) {
  const wk = workers.get(name);
  if (!wk) return;
  wk.terminate();
  workers.delete(name);
  for (const [id, p] of pending) {
    if (p.worker !== name) continue;
    pending.delete(id);
    p.reject(new Cancelled());
  }
}

/** Starts worker `name` now (it compiles its wasm package at once) so its first job need not wait. */
export function warmWorker(name: string) {
  startWorker(name);
}

export function runInWorker<T>(job: import('./worker').Job, transfer: Transferable[] = [], progress?: (p: any) => void, name = 'main'): Promise<T> {
  const worker = startWorker(name);
  const id = ++jobs;
  return new Promise<T>((resolve, reject) => {
    pending.set(id, { worker: name, resolve, reject, progress });
    worker.postMessage({ id, job }, transfer);
  });
}

function startWorker(name: string): Worker {
  let worker = workers.get(name);
  if (!worker) {
    const wk = new Worker(new URL('./worker.ts', import.meta.url), { type: 'module' });
    wk.onmessage = (e) => {
      const p = pending.get(e.data.id);
      if (!p) return;
      if (e.data.progress) return p.progress?.(e.data.progress);
      pending.delete(e.data.id);
      if (e.data.ok) p.resolve(e.data);
      else p.reject(new Error(e.data.error));
    };
    wk.onerror = (e) => {
      for (const [id, p] of pending) {
        if (p.worker !== name) continue;
        pending.delete(id);
        p.reject(new Error(`the CPU worker failed: ${e.message}`));
      }
      workers.delete(name);
    };
    workers.set(name, wk);
    worker = wk;
  }
  return worker;
}

/** Rough peak memory of a convolution (bytes): per output pixel and lobe, the GPU's two ping-pong
 * Rgba32Float targets and read-back, the Rust map and the page's texture copy; plus the input. */
export function memoryNeeded(inputPixels: number, size: number, lobes: number): number {
  return inputPixels * 48 + size * size * lobes * 96;
}

/** What this page lets a convolution use: an eighth of the device's memory as the browser
 * reports it (navigator.deviceMemory, GiB, capped at 8 by Chrome; 4 where it is not reported),
 * at most 1 GiB (phones kill tabs well before wasm32's 4 GiB). */
export function memoryBudget(): number {
  const gib = (navigator as unknown as { deviceMemory?: number }).deviceMemory ?? 4;
  return Math.min(gib / 8, 1) * 2 ** 30;
}

/** Whether this browser can render to float textures (WebGL2 + EXT_color_buffer_float). */
export function webglFloatTargets(): boolean {
  try {
    const c = new OffscreenCanvas(1, 1).getContext('webgl2');
    return !!c && !!c.getExtension('EXT_color_buffer_float');
  } catch {
    return false;
  }
}

/** The adapter's name where wgpu gets none from the browser (WebGPU hides it): the browser's
 * GPUAdapterInfo vendor / architecture / description. */
let webgpuInfo: Promise<string> | null = null;
function webgpuAdapterInfo(): Promise<string> {
  if (!webgpuInfo) {
    const g = (navigator as unknown as { gpu?: { requestAdapter(): Promise<{ info?: Record<string, string> } | null> } }).gpu;
    webgpuInfo = (g ? g.requestAdapter() : Promise.resolve(null))
      .then((a) => {
        const i = a?.info;
        return i ? [i.vendor, i.architecture, i.description].filter((v) => v).join(' ') : '';
      })
      .catch(() => '');
  }
  return webgpuInfo;
}

/** Convolves `map` on `backend` (auto: WebGPU, else WebGL2, else the CPU worker), with progress;
 * `method` is the CPU worker's (the GPUs run the exact kernel), `worker` which CPU worker, `tolerance` the fast method's
 * (a looser one for maps replaced soon, e.g. a scan's live maps); `signal` cancels it (the CPU worker is stopped, the GPU stops between tile passes) with Cancelled. */
export async function convolve(
  map: Pkg.Map,
  size: number,
  shininess: number[],
  backend: Backend,
  progress: (done: number, total: number) => void = () => {},
  variant = 'auto',
  signal?: AbortSignal,
  method: 'fast' | 'exact' = 'fast',
  worker = 'convolve',
  tolerance = 1e-4,
): Promise<Result> {
  const w = await wasm();
  if (signal?.aborted) throw new Cancelled();
  const need = memoryNeeded(map.width * map.height, size, shininess.length + 1);
  if (need > memoryBudget()) {
    throw new Error(
      `not enough memory for ${shininess.length + 1} maps of ${size}²: they need about ${Math.round(need / 2 ** 20)} MB, ` +
        `this device lets the page use about ${Math.round(memoryBudget() / 2 ** 20)} MB; choose a smaller map size or fewer shininess values`,
    );
  }
  const t0 = performance.now();
  const order: Backend[] = backend === 'auto' ? ['webgpu', 'webgl2', 'cpu'] : [backend];
  const errors: string[] = [];
  for (const b of order) {
    try {
      if (b === 'cpu') {
        // Its own worker ("convolve"; the scan's live maps use "live"), so cancelling it never
        // stops a scan's processing.
        const stop = () => cancelWorker(worker);
        signal?.addEventListener('abort', stop, { once: true });
        let r;
        // A fresh copy of the pixels: transferred to the worker, not cloned.
        const rgb = map.rgb;
        try {
          r = await runInWorker<{ maps: import('./worker').ConvolvedMap[]; mapsJson: string }>(
            { op: 'convolve', layout: map.layout, width: map.width, height: map.height, rgb, size, shininess, method, tolerance },
            [rgb.buffer],
            ([d, t]: [number, number]) => progress(d, t),
            worker,
          );
        } finally {
          signal?.removeEventListener('abort', stop);
        }
        const out = r.maps;
        const maps: MapsLike = {
          count: out.length,
          map: (i) => new w.Map(out[i].layout, out[i].width, out[i].height, out[i].rgb),
          exponent: (i) => out[i].exponent,
          fileName: (i) => out[i].file,
          mapsJson: () => r.mapsJson,
        };
        return { maps, backend: 'cpu', adapter: `CPU (wasm, in a worker; ${method === 'fast' ? `fast method, tolerance ${tolerance.toExponential(0)}` : 'exact method'})`, seconds: (performance.now() - t0) / 1e3, skipped: errors.join('; ') };
      }
      if (b === 'webgl2' && !webglFloatTargets()) throw new Error('no float render targets (EXT_color_buffer_float) in this browser');
      const dev = await gpu(b as 'webgpu' | 'webgl2');
      const token = new w.Cancel();
      const stop = () => token.cancel();
      signal?.addEventListener('abort', stop, { once: true });
      let maps: Pkg.Maps;
      try {
        maps = (await dev.convolve(map, 'angular', size, new Float64Array(shininess), variant, progress, token.handle())) as Pkg.Maps;
      } finally {
        signal?.removeEventListener('abort', stop);
        token.free();
      }
      if (signal?.aborted) throw new Cancelled();
      const rep = JSON.parse(dev.report());
      const name = rep.chosen.name || (b === 'webgpu' ? await webgpuAdapterInfo() : '') || `${rep.chosen.device_type} (the browser does not name it)`;
      return {
        maps,
        backend: b,
        adapter: `${name} (${rep.chosen.backend})`,
        seconds: (performance.now() - t0) / 1e3,
        skipped: errors.join('; '),
      };
    } catch (e) {
      if (e instanceof Cancelled || signal?.aborted) throw new Cancelled();
      const m = String((e as Error).message ?? e);
      if (/lost/i.test(m)) dropDevices();
      errors.push(`${b}: ${/memory|allocation|RangeError/i.test(m) ? `ran out of memory (${m})` : m}`);
    }
  }
  throw new Error(`no back end could compute the maps: ${errors.join('; ')}`);
}
