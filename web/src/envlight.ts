// The wasm package, loaded lazily on first use (its size is reported by build-wasm.sh).
import type * as Pkg from './pkg/envlight_wasm.js';

export type Wasm = typeof Pkg;
let loading: Promise<Wasm> | null = null;
// The compiled package, sent to each new worker with its first job.
let compiled: WebAssembly.Module | null = null;

/** The package's bytes, with `progress(bytes so far, total or 0 if unknown)` as they arrive; still
 * compiled as it streams (a counting stream in a Response served as application/wasm). */
async function fetchWasm(progress: (done: number, total: number) => void): Promise<Response> {
  const r = await fetch(new URL('./pkg/envlight_wasm_bg.wasm', import.meta.url));
  if (!r.ok || !r.body) return r;
  // With a Content-Encoding the length is the compressed one: the total is unknown then.
  const total = r.headers.get('Content-Encoding') ? 0 : Number(r.headers.get('Content-Length')) || 0;
  let done = 0;
  const reader = r.body.getReader();
  const body = new ReadableStream<Uint8Array>({
    async pull(c) {
      const { done: end, value } = await reader.read();
      if (end) return c.close();
      done += value.byteLength;
      progress(done, total);
      c.enqueue(value);
    },
  });
  return new Response(body, { status: r.status, headers: { 'Content-Type': 'application/wasm' } });
}

/** The wasm package (fetched, compiled and started once); `progress` sees its download. */
export function wasm(progress?: (done: number, total: number) => void): Promise<Wasm> {
  if (!loading) {
    loading = (async () => {
      const m = await import('./pkg/envlight_wasm.js');
      const url = new URL('./pkg/envlight_wasm_bg.wasm', import.meta.url);
      try {
        compiled = await WebAssembly.compileStreaming(progress ? fetchWasm(progress) : fetch(url));
      } catch {
        // Served without the application/wasm type: compiled from the bytes.
        compiled = await WebAssembly.compile(await (await fetch(url)).arrayBuffer());
      }
      await m.default({ module_or_path: compiled });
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
  /** What auto predicted and chose, in words ("" when a back end was forced). */
  choice: string;
  /** A GPU's fast method: whether the GPU worker's device was already open (kept from a job before). */
  deviceReused?: boolean;
}

type GpuBackend = 'webgpu' | 'webgl2';
/** What auto has measured on this device: the exact sums' throughput (pixel products a second)
 * per back end, from its last run of ≥ 1e7 products (the CPU worker's from the quick maps, which
 * run the exact sums; a GPU's from a probe or a real run, exact or the fast method's exact lobes),
 * the CPU worker's fast method per valid input pixel (seconds; its cost follows the input, nearly
 * flat in the output size: venice 512² → 16²…128², 4 maps, 4.1–6.4 s in node here), and per GPU
 * the CPU part of its fast method per valid input pixel (seconds: plan, harmonics, spot check in
 * the GPU worker; the GPU's exact lobes not counted). `failed`: GPUs whose probe failed, and why;
 * `workerFailed`: GPUs that could not be opened in a worker (they run the exact sums on the
 * page's thread instead), and why. */
export interface Speeds {
  exact: Partial<Record<GpuBackend | 'cpu', number>>;
  fastPerPixel?: number;
  gpuFastPerPixel?: Partial<Record<GpuBackend, number>>;
  failed: Partial<Record<GpuBackend, string>>;
  workerFailed?: Partial<Record<GpuBackend, string>>;
}
export const speeds: Speeds = { exact: {}, gpuFastPerPixel: {}, failed: {}, workerFailed: {} };

/** Pixels of a map that carry light (an angular map's disc). */
export const validPixels = (layout: string, w: number, h: number) => (layout === 'angular' ? (Math.PI / 4) * w * h : w * h);

/** The lobes the fast method leaves to a GPU's exact kernel (envlight-convolve fast/mod.rs, staged
 * with `defer`): irradiance and every s < 3 (the tree's lobes s = 0, 1, 2, and those harmonics do
 * not serve below 3). A lobe ≥ 3 that its cost model sends to a direct sum (≤ 100) goes there too
 * (s = 5 at 64², s = 60 at 32² here): not predicted; convolve() uses the count a GPU's last run of
 * the same job saw where there is one. */
export const gpuExactLobes = (shininess: number[]) => 1 + shininess.filter((v) => v < 3).length;

/** The exact lobes a GPU's fast method chose per job (its plan; s < 3 and small outputs send more). */
const exactLobesSeen = new Map<string, number>();

const NAMES: Record<Backend, string> = { auto: 'auto', webgpu: 'WebGPU', webgl2: 'WebGL2', cpu: 'the CPU worker' };
const sec = (t: number) => (t < 10 ? t.toFixed(1) : t.toFixed(0));

/** auto's order of back ends (pure: the tests drive it with made-up speeds). The exact sums cost
 * `products` = valid input × output pixels × maps at the measured throughput; the CPU worker's
 * method costs (fast) `inputPixels` × its measured time per pixel, or (exact) `products` at its
 * throughput. A GPU's fast method (method 'fast', unless it could not be opened in a worker: then its exact sums)
 * costs its CPU part, `inputPixels` × the time per pixel measured in its worker (or, not measured
 * yet, the CPU worker's whole fast method per pixel: its CPU part does less), plus
 * `gpuProducts` (valid input × output pixels × the lobes left to the GPU, gpuExactLobes; default
 * `products`) at the GPU's exact throughput. The predicted fastest goes first; with nothing
 * measured for the CPU or for any GPU, the fixed order WebGPU, WebGL2, CPU. GPUs whose probe
 * failed are left out; unmeasured ones come last. */
export function chooseAuto(
  products: number,
  inputPixels: number,
  method: 'fast' | 'exact',
  s: Speeds,
  gpuProducts = products,
): { order: Backend[]; why: string; predicted: Partial<Record<Backend, number>> } {
  const gpus: GpuBackend[] = ['webgpu', 'webgl2'];
  const predicted: Partial<Record<Backend, number>> = {};
  const gpuWhat: Partial<Record<GpuBackend, string>> = {};
  for (const g of gpus) {
    const rate = s.exact[g];
    if (!rate || s.failed[g]) continue;
    if (method === 'fast' && !s.workerFailed?.[g]) {
      const own = s.gpuFastPerPixel?.[g];
      const per = own ?? s.fastPerPixel;
      if (per === undefined) continue;
      const cpuPart = per * inputPixels;
      const gpuPart = gpuProducts / rate;
      predicted[g] = cpuPart + gpuPart;
      gpuWhat[g] =
        `${NAMES[g]} (fast method) ${sec(predicted[g]!)} s (CPU part ${sec(cpuPart)} s: ${inputPixels.toExponential(1)} input pixels at ${per.toExponential(1)} s each` +
        `${own === undefined ? ", the CPU worker's whole fast method (not yet measured on this GPU's worker)" : ''}; exact lobes on the GPU ${sec(gpuPart)} s: ${gpuProducts.toExponential(1)} pixel products at ${rate.toExponential(1)}/s)`;
    } else {
      predicted[g] = products / rate;
      gpuWhat[g] = `${NAMES[g]} (exact sums${method === 'fast' ? `: no device in a worker for its fast method` : ''}) ${sec(predicted[g]!)} s (${products.toExponential(1)} pixel products at ${rate.toExponential(1)}/s)`;
    }
  }
  const cpu = method === 'fast' ? (s.fastPerPixel ? s.fastPerPixel * inputPixels : undefined) : s.exact.cpu ? products / s.exact.cpu : undefined;
  if (cpu !== undefined) predicted.cpu = cpu;
  const ok = gpus.filter((g) => !s.failed[g]);
  const measured = ok.filter((g) => predicted[g] !== undefined);
  if (!ok.length) return { order: ['cpu'], why: 'auto: the CPU worker (no GPU back end works in this browser)', predicted };
  if (cpu === undefined || !measured.length) {
    return { order: [...ok, 'cpu'], why: 'auto: WebGPU, WebGL2, then the CPU worker (nothing measured on this device yet)', predicted };
  }
  const ranked = [...measured, 'cpu' as const].sort((a, b) => predicted[a]! - predicted[b]!);
  const order: Backend[] = [...ranked, ...ok.filter((g) => !measured.includes(g))];
  const first = order[0];
  const cpuWhat = `${NAMES.cpu} (${method} method) ${sec(cpu)} s (${method === 'fast' ? `${inputPixels.toExponential(1)} input pixels at ${s.fastPerPixel!.toExponential(1)} s each` : `${products.toExponential(1)} pixel products at ${s.exact.cpu!.toExponential(1)}/s`})`;
  const what = (b: Backend) => (b === 'cpu' ? cpuWhat : gpuWhat[b as GpuBackend]!);
  const rest = ranked.filter((b) => b !== first).map(what).join(', ');
  return { order, why: `auto chose ${NAMES[first]}: predicted ${what(first)} against ${rest}, from speeds measured on this device`, predicted };
}

/** Measures what chooseAuto needs and is missing, on a 128² copy of `map`: the CPU worker's fast
 * method (→ 16²) and the first GPU that opens (a warm-up at 8², then → 32² with `maps` lobes, so
 * device and shader start-up are not counted). Each probe is a fraction of a second on a phone,
 * ≈ 1 s on SwiftShader; a failed GPU is remembered with its error. */
async function probe(map: Pkg.Map, shininess: number[], method: 'fast' | 'exact', signal?: AbortSignal, progress: (done: number, total: number) => void = () => {}) {
  const needCpu = method === 'fast' ? speeds.fastPerPixel === undefined : speeds.exact.cpu === undefined;
  // A GPU is measured for the fast method once its worker has run it (its CPU part and its exact
  // lobes' rate), or it could not be opened in a worker (then the exact rate is what counts).
  const known = (g: GpuBackend) => !!speeds.exact[g] && !speeds.failed[g] && (method === 'exact' || !!speeds.gpuFastPerPixel?.[g] || !!speeds.workerFailed?.[g]);
  const needGpu = !(['webgpu', 'webgl2'] as const).some(known) && !(speeds.failed.webgpu && speeds.failed.webgl2);
  if (!needCpu && !needGpu) return;
  const small = map.resample('angular', 128);
  // Progress: the mean of the two probes' fractions (one not needed counts as done).
  const frac = { cpu: needCpu ? 0 : 1, gpu: needGpu ? 0 : 1 };
  const report = () => progress(Math.round(500 * (frac.cpu + frac.gpu)), 1000);
  report();
  // Both at once: the CPU worker and the GPU are separate (on SwiftShader they share the cores,
  // which slows both alike, so their ratio, what the choice uses, holds).
  const cpu = async () => {
    if (needCpu) await convolve(small, method === 'fast' ? 16 : 32, shininess, 'cpu', (d, t) => ((frac.cpu = d / t), report()), 'auto', signal, method, 'convolve');
    frac.cpu = 1;
    report();
  };
  const gpu = async () => {
    for (const g of ['webgpu', 'webgl2'] as const) {
      if (!needGpu || speeds.failed[g]) continue;
      try {
        // The warm-up (device, shaders; the fast method's worker) as the first fifth: it is most
        // of a first probe's time. The same method as the job: the fast method runs in the GPU
        // worker, the exact one on the page's thread, each with its own device.
        await convolve(small.resample('angular', 16), 8, shininess.slice(0, 1), g, () => {}, 'auto', signal, method);
        frac.gpu = 0.2;
        report();
        await convolve(small, 32, shininess, g, (d, t) => ((frac.gpu = 0.2 + (0.8 * d) / t), report()), 'auto', signal, method);
        break;
      } catch (e) {
        if (e instanceof Cancelled || signal?.aborted) throw e;
        speeds.failed[g] = String((e as Error).message ?? e).replace(/^no back end could compute the maps: \w+: /, '');
      }
    }
  };
  // Both settled before `small` is freed (one may still be reading it when the other fails).
  const done = await Promise.allSettled([cpu(), gpu()]);
  small.free();
  frac.cpu = frac.gpu = 1;
  report();
  for (const d of done) if (d.status === 'rejected') throw d.reason;
}

/** Records a finished run's speed for chooseAuto; `gpuFast`: a GPU's fast method in its worker
 * (its CPU part's seconds, and its exact lobes' pixel products and GPU seconds). */
function measured(b: Backend, method: 'fast' | 'exact', products: number, inputPixels: number, seconds: number, gpuFast?: { cpuSeconds: number; products: number; gpuSeconds: number }) {
  if (seconds <= 0) return;
  if (b === 'cpu' && method === 'fast') speeds.fastPerPixel = seconds / inputPixels;
  else if (gpuFast && b !== 'cpu' && b !== 'auto') {
    if (gpuFast.cpuSeconds > 0) (speeds.gpuFastPerPixel ??= {})[b] = gpuFast.cpuSeconds / inputPixels;
    if (gpuFast.products >= 1e7 && gpuFast.gpuSeconds > 0) speeds.exact[b] = gpuFast.products / gpuFast.gpuSeconds;
    delete speeds.failed[b];
  } else if (b !== 'auto' && products >= 1e7) {
    speeds.exact[b] = products / seconds;
    if (b !== 'cpu') delete speeds.failed[b];
  }
}

/** The GPU worker's state (tests: Cancel stops its job): 'stopping' (a cancelled job's worker,
 * out of service, still winding down), else 'none' (not started), 'idle', 'busy'. */
const gpuBusy = new Set<number>();
let gpuRuns = 0;
/** gpu-fast jobs the GPU worker has finished (tests: the worker, not the page, ran a job). */
export const gpuFastRuns = () => gpuRuns;
export function gpuWorkerState(): 'none' | 'idle' | 'busy' | 'stopping' {
  if ([...workers.keys()].some((n) => n.startsWith(`${GPU_WORKER}~`))) return 'stopping';
  return !workers.has(GPU_WORKER) ? 'none' : gpuBusy.size ? 'busy' : 'idle';
}
const GPU_WORKER = 'gpu';
/** Cancelled GPU jobs whose worker stopped by itself in the grace period, and those stopped by the page. */
const cancelStats = { stoppedItself: 0, stoppedByPage: 0 };
export const gpuCancelStats = () => ({ ...cancelStats });
/** How long a cancelled GPU job may take to stop by itself (its worker finishing a CPU stage, or a
 * GPU pass) before its worker is stopped (the device then opens again on the next job). */
const GPU_CANCEL_GRACE_MS = 1500;

interface GpuFastResult {
  maps: import('./worker').ConvolvedMap[];
  mapsJson: string;
  report: string;
  seconds: number;
  opened: number;
  reused: boolean;
}

/** The fast method on GPU `b` in the GPU worker (worker.ts 'gpu-fast': the CPU stages off the
 * page's thread, the exact lobes on the worker's device, kept open between jobs). Cancel
 * (`signal`) rejects at once with Cancelled and asks the worker to stop; a worker still busy
 * after GPU_CANCEL_GRACE_MS is stopped. */
async function gpuFast(b: GpuBackend, map: Pkg.Map, size: number, shininess: number[], variant: string, tolerance: number, progress: (done: number, total: number) => void, signal?: AbortSignal): Promise<GpuFastResult> {
  if (signal?.aborted) throw new Cancelled();
  const rgb = map.rgb; // a fresh copy: transferred
  const id = jobs + 1; // runInWorker's id for this job
  const job = runInWorker<GpuFastResult>(
    { op: 'gpu-fast', backend: b, layout: map.layout, width: map.width, height: map.height, rgb, size, shininess, variant, tolerance },
    [rgb.buffer],
    ([d, t]: [number, number]) => progress(d, t),
    GPU_WORKER,
  );
  gpuBusy.add(id);
  const settled = job.then(
    () => void gpuRuns++,
    () => {},
  ).finally(() => gpuBusy.delete(id));
  settled.catch(() => {});
  let onAbort = () => {};
  const aborted = new Promise<never>((_, reject) => {
    onAbort = () => {
      reject(new Cancelled());
      if (!gpuBusy.has(id) || !pending.has(id)) return;
      // Out of service at once (a job started now gets a fresh worker, never this one's end):
      // asked to stop; back in service if it stops in time and no other has started, else stopped.
      const aside = `${GPU_WORKER}~${id}`;
      renameWorker(GPU_WORKER, aside);
      runInWorker({ op: 'gpu-cancel', job: id }, [], undefined, aside).catch(() => {});
      const t = setTimeout(() => {
        if (workers.has(aside)) cancelStats.stoppedByPage++;
        stopWorker(aside);
      }, GPU_CANCEL_GRACE_MS);
      settled.then(() => {
        clearTimeout(t);
        if (!workers.has(aside)) return;
        cancelStats.stoppedItself++;
        if (workers.has(GPU_WORKER)) stopWorker(aside);
        else renameWorker(aside, GPU_WORKER);
      });
    };
    signal?.addEventListener('abort', onAbort, { once: true });
  });
  aborted.catch(() => {});
  try {
    return await Promise.race([job, aborted]);
  } finally {
    signal?.removeEventListener('abort', onAbort);
  }
}

/** What Details says of a fast run on a GPU: which lobes ran where, from its maps.json. */
function fastWhere(mapsJson: string): string {
  try {
    const lobes = (JSON.parse(mapsJson).report?.fast?.lobes ?? []) as { lobe: { kind?: string; shininess?: number } | string; strategy: string }[];
    const by = new Map<string, string[]>();
    for (const l of lobes) {
      const name = typeof l.lobe === 'object' && l.lobe && 'shininess' in l.lobe ? `s = ${l.lobe.shininess}` : 'irradiance';
      by.set(l.strategy, [...(by.get(l.strategy) ?? []), name]);
    }
    const say: Record<string, string> = { 'exact-gpu': 'exact on the GPU', harmonics: 'harmonics on the CPU', direct: 'direct f64 sums on the CPU', cap: 'cap sums on the CPU', tree: 'tree on the CPU', zero: 'zero (black map)' };
    return [...by].map(([k, v]) => `${v.join(', ')}: ${say[k] ?? k}`).join('; ');
  } catch {
    return '';
  }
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

/** Stops worker `name` at once, with the helpers a split convolution gave it (`name+1`, …): their
 * jobs reject with Cancelled; the next job starts new ones. */
export function cancelWorker(name: string) {
  for (const nm of [...workers.keys()]) if (nm === name || nm.startsWith(`${name}+`)) stopWorker(nm);
}

/** Gives worker `from` the name `to` (its pending jobs too). */
function renameWorker(from: string, to: string) {
  const wk = workers.get(from);
  if (!wk) return;
  workers.delete(from);
  workers.set(to, wk);
  for (const p of pending.values()) if (p.worker === from) p.worker = to;
}

function stopWorker(name: string) {
  workers.get(name)?.terminate();
  workers.delete(name);
  for (const [id, p] of pending) {
    if (p.worker !== name) continue;
    pending.delete(id);
    p.reject(new Cancelled());
  }
}

/** Starts worker `name` now (it compiles its wasm package at once) so its first job need not wait. */
export function warmWorker(name: string) {
  runInWorker({ op: 'warm' }, [], undefined, name).catch(() => {});
}

export function runInWorker<T>(job: import('./worker').Job, transfer: Transferable[] = [], progress?: (p: any) => void, name = 'main'): Promise<T> {
  const fresh = !workers.has(name);
  const worker = startWorker(name);
  const id = ++jobs;
  return new Promise<T>((resolve, reject) => {
    pending.set(id, { worker: name, resolve, reject, progress });
    worker.postMessage(fresh && compiled ? { id, job, module: compiled } : { id, job }, transfer);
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
      // Its name now (a cancelled GPU worker is renamed while it winds down).
      const now = [...workers].find(([, v]) => v === wk)?.[0] ?? name;
      for (const [id, p] of pending) {
        if (p.worker !== now) continue;
        pending.delete(id);
        p.reject(new Error(`the ${now === GPU_WORKER ? 'GPU' : 'CPU'} worker failed: ${e.message}`));
      }
      if (workers.get(now) === wk) workers.delete(now);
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

/** Workers one CPU fast convolution of `inputPixels` → `size`² (`lobes` maps) is split over:
 * min(the device's cores, 4, what the memory budget allows beside the whole job's
 * memoryNeeded: each further worker holds a copy of the input, its tree and its slots' sums), and
 * 1 where the job is too small for the split to pay for its messages. */
export function cpuWorkers(inputPixels: number, validInput: number, size: number, lobes: number): number {
  if (validInput * validPixels('angular', size, size) < 1e9) return 1;
  const extra = helperMemory(inputPixels, size);
  let n = Math.min(navigator.hardwareConcurrency || 1, 4);
  while (n > 1 && memoryNeeded(inputPixels, size, lobes) + (n - 1) * extra > memoryBudget()) n--;
  return n;
}

/** A split helper's memory (bytes): its copy of the input, the input's tree (150 B a pixel in wasm
 * memory, measured at 1024²), the quadrature or spot check's nodes while one runs (60), the sums. */
const helperMemory = (inputPixels: number, size: number) => inputPixels * 240 + size * size * 72;

/** The names of the CPU workers running now (tests: Cancel leaves none of a job's). */
export function cpuWorkerNames(): string[] {
  return [...workers.keys()];
}

let splitKeys = 0;

/** One CPU fast convolution over `n` workers, the same maps and maps.json bit for bit as one
 * worker's (envlight-wasm split.rs): worker `worker` plans it and sums the lobes other than the
 * tree's (irradiance, s = 0, 1, 2); the others take tasks from a queue — the quadrature check,
 * then the tree lobes' sums over ranges of output slots, and once the plan is made (it fixes the
 * spot check's pixels) the spot check's exact sums over ranges of its groups, first — and the
 * planning worker joins when its plan is done; then it fills them in and compares the spot sums. A job the split cannot reproduce is
 * convolved whole by the planning worker. Cancel (`signal`) and any error stop every worker of
 * the job. */
export async function splitConvolve(
  map: Pkg.Map,
  size: number,
  shininess: number[],
  tolerance: number,
  n: number,
  worker: string,
  progress: (done: number, total: number) => void,
  signal?: AbortSignal,
): Promise<{ maps: import('./worker').ConvolvedMap[]; mapsJson: string; workers: number }> {
  const names = [worker, ...Array.from({ length: n - 1 }, (_, i) => `${worker}+${i + 1}`)];
  const key = ++splitKeys;
  const stopAll = () => cancelWorker(worker); // and its helpers
  signal?.addEventListener('abort', stopAll, { once: true });
  const input = { layout: map.layout, width: map.width, height: map.height, rgb: map.rgb };
  type Part = { sums: Float64Array; direct: number };
  try {
    // The helpers' trees first (their copies of the input cloned), then the plan (transferred).
    const units = names.slice(1).map((nm) => runInWorker<{ units: number }>({ op: 'tree-part', key, map: input, size, shininess, from: 0, to: 0 }, [], undefined, nm));
    const rgb = input.rgb.slice();
    const planned = runInWorker<{ split: boolean; maps?: import('./worker').ConvolvedMap[]; mapsJson?: string; spot?: string; groups?: number }>(
      { op: 'split-plan', key, layout: map.layout, width: map.width, height: map.height, rgb, size, shininess, tolerance },
      [rgb.buffer],
      ([d, t]: [number, number]) => progress(d, t),
      names[0],
    );
    // Rejections seen below or after a failure (stopAll rejects every pending job).
    for (const p of [...units, planned]) p.catch(() => {});
    const total = (await Promise.race(units)).units;
    const chunks = Math.min(total, 4 * n);
    const range = (c: number): [number, number] => [Math.floor((c * total) / chunks), Math.floor(((c + 1) * total) / chunks)];
    const parts: Part[] = [];
    const spotParts: Float64Array[] = [];
    let whole: { maps: import('./worker').ConvolvedMap[]; mapsJson: string; workers: number } | null = null;
    let quadrature = '';
    // Tasks: the quadrature check (first: a helper takes it while the planning worker plans), the
    // tree chunks; the spot check's ranges go first once the plan is made (one per worker: each
    // call rebuilds the input's nodes, 0.13 s at 1024²). A worker with nothing to take waits for the plan.
    type Task = (nm: string) => Promise<void>;
    const queue: Task[] = [
      async (nm) => {
        quadrature = (await runInWorker<{ quadrature: string }>({ op: 'split-quadrature', key, size, shininess }, [], undefined, nm)).quadrature;
      },
      ...Array.from({ length: chunks }, (_, c): Task => async (nm) => {
        const [from, to] = range(c);
        parts[c] = await runInWorker<Part>({ op: 'tree-part', key, size, shininess, from, to }, [], undefined, nm);
      }),
    ];
    let spotTasks = n;
    let planSettled = false;
    let planReady = () => {};
    const planP = new Promise<void>((r) => (planReady = r));
    // Steps: the plan, the quadrature check, each chunk, each spot range, the finish.
    let done = 0;
    const step = () => progress(++done, chunks + spotTasks + 3);
    const take = async (nm: string) => {
      while (!whole) {
        const t = queue.shift();
        if (t) {
          await t(nm);
          step();
        } else if (planSettled) {
          return;
        } else {
          await planP;
        }
      }
    };
    // A job planned as not splittable ends at once (the helpers' current tasks are dropped).
    let wholeDone = () => {};
    const wholeP = new Promise<void>((r) => (wholeDone = r));
    const all = Promise.all([
      ...units.map((u, i) => u.then(() => take(names[i + 1]))),
      planned.then((r) => {
        planSettled = true;
        if (!r.split) {
          whole = { maps: r.maps!, mapsJson: r.mapsJson!, workers: 1 };
          planReady();
          wholeDone();
          return;
        }
        const groups = r.groups ?? 0;
        spotTasks = Math.min(groups, n);
        const spot = r.spot!;
        queue.unshift(
          ...Array.from({ length: spotTasks }, (_, c): Task => async (nm) => {
            const [from, to] = [Math.floor((c * groups) / spotTasks), Math.floor(((c + 1) * groups) / spotTasks)];
            spotParts[c] = (await runInWorker<{ sums: Float64Array }>({ op: 'split-spot', key, size, shininess, plan: spot, from, to }, [], undefined, nm)).sums;
          }),
        );
        planReady();
        step();
        return take(names[0]);
      }),
    ]);
    await Promise.race([all, wholeP]);
    if (whole) return whole;
    const sums = new Float64Array(parts.reduce((a, p) => a + p.sums.length, 0));
    let at = 0;
    let direct = 0;
    for (const p of parts) {
      sums.set(p.sums, at);
      at += p.sums.length;
      direct += p.direct;
    }
    // Every spot range's sums in group order (none: the planner runs the spot check itself).
    let spot: Float64Array | undefined;
    if (spotParts.length) {
      spot = new Float64Array(spotParts.reduce((a, p) => a + p.length, 0));
      let k = 0;
      for (const p of spotParts) {
        spot.set(p, k);
        k += p.length;
      }
    }
    const r = await runInWorker<{ maps: import('./worker').ConvolvedMap[]; mapsJson: string }>(
      { op: 'split-finish', sums, direct, quadrature, spot },
      spot ? [sums.buffer, spot.buffer] : [sums.buffer],
      undefined,
      names[0],
    );
    step();
    return { ...r, workers: n };
  } catch (e) {
    // A failed part leaves the others running: stop them (the next job starts fresh workers).
    if (!(e instanceof Cancelled)) stopAll();
    throw e;
  } finally {
    signal?.removeEventListener('abort', stopAll);
    // wasm memory never shrinks: helpers holding more than a quarter of the page's memory budget
    // between them are stopped (a phone keeps the tab), others stay warm for the next job (a
    // scan's live maps, every second or so).
    const big = (n - 1) * helperMemory(map.width * map.height, size) > memoryBudget() / 4;
    for (const nm of names.slice(1)) {
      if (big) stopWorker(nm);
      else if (workers.has(nm)) runInWorker({ op: 'split-done', key }, [], undefined, nm).catch(() => {});
    }
  }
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

/** Convolves `map` on `backend` (auto: the back end predicted fastest on this device, chooseAuto;
 * the next ones if it fails), with progress;
 * `method` 'fast' (a GPU: in the GPU worker, gpuFast; the CPU: its worker, split where it pays) or
 * 'exact' (a GPU: on the page's thread), `worker` which CPU worker, `tolerance` the fast method's
 * (a looser one for maps replaced soon, e.g. a scan's live maps); `signal` cancels it (the CPU worker is stopped, the GPU stops between tile passes) with Cancelled. */
export async function convolve(
  map: Pkg.Map,
  size: number,
  shininess: number[],
  backend: Backend,
  progress: (done: number, total: number, stage?: 'probe') => void = () => {},
  variant = 'auto',
  signal?: AbortSignal,
  method: 'fast' | 'exact' = 'fast',
  worker = 'convolve',
  tolerance = 1e-4,
  cpuSplit?: number,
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
  const inputPixels = validPixels(map.layout, map.width, map.height);
  const products = inputPixels * validPixels('angular', size, size) * (shininess.length + 1);
  // The lobes a GPU's fast method sums exactly: as its last run of this job decided, else the rule.
  const jobKey = `${map.layout} ${map.width}×${map.height} → ${size}, s = ${shininess.join(',')}, T = ${tolerance}`;
  const gpuProducts = inputPixels * validPixels('angular', size, size) * (exactLobesSeen.get(jobKey) ?? gpuExactLobes(shininess));
  let order: Backend[] = [backend];
  let choice = '';
  if (backend === 'auto') {
    // auto's probes report as stage 'probe' (the page says what it is doing, not "0 %").
    await probe(map, shininess, method, signal, (d, t) => progress(d, t, 'probe'));
    const c = chooseAuto(products, inputPixels, method, speeds, gpuProducts);
    order = c.order;
    choice = c.why;
  }
  const t0 = performance.now();
  // GPUs whose probe failed are not tried again by auto (forcing one still tries it): their errors say why.
  const errors: string[] = [];
  if (backend === 'auto') {
    for (const g of ['webgpu', 'webgl2'] as const) if (speeds.failed[g]) errors.push(`${g}: ${speeds.failed[g]}`);
    order = order.filter((b) => b === 'cpu' || b === 'auto' || !speeds.failed[b]);
  }
  for (const b of order) {
    const tb = performance.now(); // this back end's own time (not a failed one's before it)
    try {
      if (b === 'cpu') {
        // Its own worker ("convolve"; the scan's live maps use "live"), so cancelling it never
        // stops a scan's processing.
        // The fast method over several workers where it pays (`cpuSplit` forces a count).
        const n = method === 'fast' ? (cpuSplit ?? cpuWorkers(map.width * map.height, inputPixels, size, shininess.length + 1)) : 1;
        const stop = () => cancelWorker(worker);
        signal?.addEventListener('abort', stop, { once: true });
        let r;
        let used = 1;
        try {
          if (n > 1) {
            r = await splitConvolve(map, size, shininess, tolerance, n, worker, progress, signal);
            used = r.workers;
          } else {
            // A fresh copy of the pixels: transferred to the worker, not cloned.
            const rgb = map.rgb;
            r = await runInWorker<{ maps: import('./worker').ConvolvedMap[]; mapsJson: string }>(
              { op: 'convolve', layout: map.layout, width: map.width, height: map.height, rgb, size, shininess, method, tolerance },
              [rgb.buffer],
              ([d, t]: [number, number]) => progress(d, t),
              worker,
            );
          }
        } finally {
          signal?.removeEventListener('abort', stop);
        }
        const out = r.maps;
        measured('cpu', method, products, inputPixels, (performance.now() - tb) / 1e3);
        const maps: MapsLike = {
          count: out.length,
          map: (i) => new w.Map(out[i].layout, out[i].width, out[i].height, out[i].rgb),
          exponent: (i) => out[i].exponent,
          fileName: (i) => out[i].file,
          mapsJson: () => r.mapsJson,
        };
        return { maps, backend: 'cpu', adapter: `CPU (wasm, ${used > 1 ? `${used} workers` : 'in a worker'}; ${method === 'fast' ? `fast method, tolerance ${tolerance.toExponential(0)}` : 'exact method'})`, seconds: (performance.now() - t0) / 1e3, skipped: errors.join('; '), choice };
      }
      if (b === 'webgl2' && !webglFloatTargets()) throw new Error('no float render targets (EXT_color_buffer_float) in this browser');
      // A page without WebGPU is taken as a browser without it (its workers are not asked).
      if (b === 'webgpu' && !(navigator as unknown as { gpu?: unknown }).gpu) throw new Error('WebGPU: the browser offers no adapter (WebGPU is off or unsupported here)');
      // The fast method in the GPU worker; where it failed there, the exact sums here (said in Details).
      let workerNote = '';
      if (method === 'fast' && !speeds.workerFailed?.[b as GpuBackend]) {
        try {
          const r = await gpuFast(b as GpuBackend, map, size, shininess, variant, tolerance, progress, signal);
          const rep = JSON.parse(r.report);
          const fast = JSON.parse(r.mapsJson).report?.fast;
          const gpuSeconds = Number(fast?.seconds?.[2]) || 0;
          const exactLobes = ((fast?.lobes ?? []) as { strategy: string }[]).filter((l) => l.strategy === 'exact-gpu').length;
          exactLobesSeen.set(jobKey, exactLobes);
          const gpuProducts = inputPixels * validPixels('angular', size, size) * exactLobes;
          const wall = (performance.now() - tb) / 1e3;
          measured(b, 'fast', products, inputPixels, wall, { cpuSeconds: r.seconds - r.opened - gpuSeconds, products: gpuProducts, gpuSeconds });
          const out = r.maps;
          const maps: MapsLike = {
            count: out.length,
            map: (i) => new w.Map(out[i].layout, out[i].width, out[i].height, out[i].rgb),
            exponent: (i) => out[i].exponent,
            fileName: (i) => out[i].file,
            mapsJson: () => r.mapsJson,
          };
          const name = rep.chosen.name || (b === 'webgpu' ? await webgpuAdapterInfo() : '') || `${rep.chosen.device_type} (the browser does not name it)`;
          return {
            maps,
            backend: b,
            adapter: `${name} (${rep.chosen.backend}); fast method, tolerance ${tolerance.toExponential(0)}, in a worker: ${fastWhere(r.mapsJson)}`,
            seconds: (performance.now() - t0) / 1e3,
            skipped: errors.join('; '),
            choice,
            deviceReused: r.reused,
          };
        } catch (e) {
          if (e instanceof Cancelled || signal?.aborted) throw new Cancelled();
          // No device in a worker: this back end runs the exact sums on the page's thread from now
          // on. Other errors (a lost device, memory) are this back end's error, as below.
          const m = String((e as Error).message ?? e);
          if (!/^could not open \w+ in a worker/.test(m)) throw e;
          (speeds.workerFailed ??= {})[b as GpuBackend] = m;
          workerNote = ` on the page's thread (no device in a worker for the fast method: ${m})`;
        }
      } else if (method === 'fast') workerNote = ` on the page's thread (no device in a worker for the fast method: ${speeds.workerFailed![b as GpuBackend]})`;
      const dev = await gpu(b as 'webgpu' | 'webgl2');
      const token = new w.Cancel();
      const stop = () => token.cancel();
      signal?.addEventListener('abort', stop, { once: true });
      let maps: Pkg.Maps;
      try {
        maps = (await dev.convolve(map, 'angular', size, new Float64Array(shininess), variant, (d: number, t: number) => progress(d, t), token.handle())) as Pkg.Maps;
      } finally {
        signal?.removeEventListener('abort', stop);
        token.free();
      }
      if (signal?.aborted) throw new Cancelled();
      measured(b, 'exact', products, inputPixels, (performance.now() - tb) / 1e3);
      const rep = JSON.parse(dev.report());
      const name = rep.chosen.name || (b === 'webgpu' ? await webgpuAdapterInfo() : '') || `${rep.chosen.device_type} (the browser does not name it)`;
      return {
        maps,
        backend: b,
        adapter: `${name} (${rep.chosen.backend}); exact sums${workerNote}`,
        seconds: (performance.now() - t0) / 1e3,
        skipped: errors.join('; '),
        choice,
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
