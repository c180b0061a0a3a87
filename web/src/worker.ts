// The CPU work off the page's thread: the convolution (envlight-convolve: the fast method by
// default, the exact one on request), the CLI's whole
// capture pipeline (drift correction, exposure estimation), the Robertson calibration, the AO
// bake, the lights' search and subtraction (issue 18) and a room's background copy run here so the page stays responsive (and a job is cancelled by terminating its worker). Messages carry plain arrays and bytes; maps come back as EXR files + maps.json (what
// Export writes) and as RGB.
import init, * as w from './pkg/envlight_wasm.js';

export type Job =
  | { op: 'convolve'; layout: string; width: number; height: number; rgb: Float32Array; size: number; shininess: number[]; method: 'fast' | 'exact'; tolerance?: number }
  | { op: 'capture'; manifest: string; response?: string; frames: Uint8Array[]; size: number; drift: boolean; fill: boolean }
  | { op: 'calibrate'; images: Uint8Array[]; exposures: number[]; pixels: number }
  // The AO bake (envlight-render's baker) for a model on its floor proxy, with progress.
  | { op: 'bake-ao'; positions: Float32Array; indices: Uint32Array; floorZ: number; floorHalf: number; samples: number; lightmap: number }
  // The live merge's CPU fallback: one merger per worker, frames streamed in.
  | { op: 'merge-begin'; width: number; height: number; intrinsics: string; response: string; size: number }
  | { op: 'merge-add'; rgb: Uint8Array; q: number[]; exposure: number }
  | { op: 'merge-preview'; fill: boolean }
  // The lights of an environment (envlight_core::lights, as `envlight lights`) and, if any, every
  // map of a set with their part taken out (engine.rs without_sources; shininess < 0: irradiance).
  | { op: 'lights'; env: MapData; maps: (MapData & { shininess: number })[] }
  // A scan's live maps: the merge so far (N², its coverage, holes not filled) with its holes
  // filled at `size`², convolved; and the N² map with its holes filled (the background): all of
  // it off the page's thread (the merge's own fill ran on it: a 2.2 s task at 256² here).
  // With `fillOnly`, only the filled maps come back (`input`, `full`): the page convolves
  // `input` split over several workers.
  | { op: 'live'; width: number; rgb: Float32Array; coverage: Float32Array; size: number; shininess: number[]; method: 'fast' | 'exact'; tolerance: number; fillOnly?: boolean }
  // One fast convolution over several workers (envlight.ts splitConvolve, envlight-wasm's
  // split.rs): this worker plans it and sums the non-tree lobes ('split-plan'; a job that cannot
  // be split bit-identically is convolved whole here and answered as 'convolve' is), every
  // worker sums the tree lobes over ranges of units ('tree-part'; from = to: only its tree, the
  // answer is the unit count), one runs the quadrature check ('split-quadrature'), every worker
  // sums ranges of the spot check's groups ('split-spot', the plan's `spot` JSON), 'split-finish'
  // makes the maps from them all, 'split-done' frees it all.
  | { op: 'split-plan'; key: number; layout: string; width: number; height: number; rgb: Float32Array; size: number; shininess: number[]; tolerance?: number }
  | { op: 'tree-part'; key: number; map?: MapData; size: number; shininess: number[]; from: number; to: number }
  | { op: 'split-quadrature'; key: number; size: number; shininess: number[] }
  | { op: 'split-spot'; key: number; size: number; shininess: number[]; plan: string; from: number; to: number }
  | { op: 'split-finish'; sums: Float64Array; direct: number; quadrature: string; spot?: Float64Array }
  | { op: 'split-done'; key: number }
  // The fast method on a GPU (envlight-wasm gpu_fast.rs): its CPU stages (plan, harmonics, spot
  // check; seconds on a phone) here, off the page's thread, the lobes it leaves to an exact kernel
  // on this worker's device (opened once per back end, kept between jobs). 'gpu-cancel' stops job
  // `job` between GPU passes (its CPU stages run to their end: the page stops the worker if that
  // takes long).
  | { op: 'gpu-fast'; backend: 'webgpu' | 'webgl2'; layout: string; width: number; height: number; rgb: Float32Array; size: number; shininess: number[]; variant: string; tolerance: number }
  | { op: 'gpu-cancel'; job: number }
  // Nothing: the worker's wasm package compiled (warmWorker).
  | { op: 'warm' }
  // 8-bit RGB → PNG bytes (a scan's frames, stored and exported): no wasm needed.
  | { op: 'png'; rgb: Uint8Array; width: number; height: number }
  // The background of a room that is not an angular map: a `size`² angular copy and the core's
  // Reinhard 2002 statistics of it (scale, white²).
  | ({ op: 'view'; size: number } & MapData);

/** A map as plain data: interleaved linear RGB, `layout` ("angular", …), width × height. */
export interface MapData {
  layout: string;
  width: number;
  height: number;
  rgb: Float32Array;
}

/** One map of a convolution as the worker returns it (its `rgb` buffer is transferred). */
export interface ConvolvedMap {
  file: string;
  exponent: number;
  layout: string;
  width: number;
  height: number;
  rgb: Float32Array;
}

/** A progress callback posting at most every 100 ms (and the last step, and the first of each
 * `stage` where the callee names them: the GPU fast method's 'cpu', 'gpu', 'finish'): each post is
 * a message the page handles on its thread. */
function progressEvery(post: (m: object) => void) {
  let last = -Infinity;
  let lastStage: string | undefined;
  return (d: number, t: number, stage?: string) => {
    const now = performance.now();
    if (d < t && now - last < 100 && stage === lastStage) return;
    last = now;
    lastStage = stage;
    post(stage === undefined ? { progress: [d, t] } : { progress: [d, t], stage });
  };
}

/** Fills the unknown pixels inside the disc pass by pass: each pass gives every unknown pixel
 * next to a known one the mean of its known 8-neighbours (those known before the pass). Over the
 * frontier only (the pixels filled by the last pass' unknown neighbours): a scan of every pixel
 * per pass cost ~n³ at 256² early in a scan, where the holes are wide. */
function dilate(rgb: Float32Array, known: Uint8Array, n: number, inside: (i: number, j: number) => boolean) {
  const around = (k: number, f: (q: number) => void) => {
    const i = k % n;
    const j = (k - i) / n;
    for (let dj = -1; dj <= 1; dj++) {
      for (let di = -1; di <= 1; di++) {
        const ii = i + di;
        const jj = j + dj;
        if ((di || dj) && ii >= 0 && jj >= 0 && ii < n && jj < n) f(jj * n + ii);
      }
    }
  };
  const queued = new Uint8Array(n * n);
  const open = (q: number) => !known[q] && !queued[q] && inside(q % n, (q - (q % n)) / n);
  let front: number[] = [];
  for (let k = 0; k < n * n; k++) {
    if (!known[k]) continue;
    around(k, (q) => {
      if (open(q)) {
        queued[q] = 1;
        front.push(q);
      }
    });
  }
  front.sort((x, y) => x - y);
  for (let pass = 0; pass < 2 * n && front.length; pass++) {
    const vals = new Float32Array(3 * front.length);
    front.forEach((k, t) => {
      let r = 0, g = 0, b = 0, c = 0;
      around(k, (q) => {
        if (!known[q]) return;
        r += rgb[3 * q];
        g += rgb[3 * q + 1];
        b += rgb[3 * q + 2];
        c++;
      });
      vals[3 * t] = r / c;
      vals[3 * t + 1] = g / c;
      vals[3 * t + 2] = b / c;
    });
    front.forEach((k, t) => {
      rgb.set(vals.subarray(3 * t, 3 * t + 3), 3 * k);
      known[k] = 1;
    });
    const next: number[] = [];
    for (const k of front) {
      around(k, (q) => {
        if (open(q)) {
          queued[q] = 1;
          next.push(q);
        }
      });
    }
    front = next;
  }
}

/** The merge `map` (coverage `cov`) at n² with its holes filled: the map and its coverage mask resampled to n² (their
 * ratio averages the covered part), then uncovered pixels filled by 8-neighbour dilation, pass by
 * pass, as the merge's own fill does. With `small` (the filled map at a smaller size) given, the
 * full-size map keeps its covered pixels and takes the small one's values in its holes (the
 * background shown behind the model). */
function filledAt(map: w.Map, cov: Float32Array, n: number, small?: w.Map): w.Map {
  const N = map.width;
  if (small) {
    const rgb = map.rgb;
    const big = small.resample('angular', N);
    const up = big.rgb;
    big.free();
    for (let k = 0; k < N * N; k++) if (!(cov[3 * k + 1] > 0)) for (let c = 0; c < 3; c++) rgb[3 * k + c] = up[3 * k + c];
    return new w.Map('angular', N, N, rgb);
  }
  const mask = new Float32Array(N * N * 3);
  for (let k = 0; k < N * N; k++) if (cov[3 * k + 1] > 0) mask[3 * k] = mask[3 * k + 1] = mask[3 * k + 2] = 1;
  // The intermediate maps freed at once (wasm memory, not left to the GC over a long scan).
  const at = (m: w.Map) => {
    const r = m.resample('angular', n);
    const v = r.rgb;
    r.free();
    return v;
  };
  const a = n === N ? map.rgb : at(map);
  let f: Float32Array = mask;
  if (n !== N) {
    const mm = new w.Map('angular', N, N, mask);
    f = at(mm);
    mm.free();
  }
  const rgb = new Float32Array(n * n * 3);
  const known = new Uint8Array(n * n);
  const inside = (i: number, j: number) => {
    const u = (2 * (i + 0.5)) / n - 1;
    const v = (2 * (j + 0.5)) / n - 1;
    return u * u + v * v <= 1;
  };
  for (let k = 0; k < n * n; k++) {
    if (f[3 * k + 1] > 1e-3) {
      for (let c = 0; c < 3; c++) rgb[3 * k + c] = a[3 * k + c] / f[3 * k + 1];
      known[k] = 1;
    }
  }
  dilate(rgb, known, n, inside);
  return new w.Map('angular', n, n, rgb);
}


let merger: w.Merger | null = null;
// A split convolution's part in this worker (its input, its plan where it plans, its tree).
let split: { key: number; map: w.Map; plan?: w.SplitFast; tree?: w.TreePart } | null = null;
function dropSplit() {
  split?.plan?.free();
  split?.tree?.free();
  split?.map.free();
  split = null;
}

/** A convolution's maps as the page takes them (`r` freed): raw f32 RGB, transferred (no copy):
 * the page builds its Maps from them; an EXR per map here and a decode there cost more than the
 * copy (0.3–0.5 s for 9 maps of 256²); and maps.json. */
function mapsOf(r: w.Maps): { maps: ConvolvedMap[]; mapsJson: string } {
  const maps: ConvolvedMap[] = [];
  for (let i = 0; i < r.count; i++) {
    const m = r.map(i);
    maps.push({ file: r.fileName(i), exponent: r.exponent(i), layout: m.layout, width: m.width, height: m.height, rgb: m.rgb });
    m.free();
  }
  const mapsJson = r.mapsJson();
  r.free();
  return { maps, mapsJson };
}
let mergeScan: w.Scan | null = null;

// This worker's GPU devices (gpu-fast), opened on first use; a lost one is opened again.
const gpuDevices = new Map<string, Promise<w.Gpu>>();
function gpuDevice(b: 'webgpu' | 'webgl2'): Promise<w.Gpu> {
  let d = gpuDevices.get(b);
  if (!d) {
    d = w.Gpu.open(b);
    gpuDevices.set(b, d);
    d.catch(() => gpuDevices.delete(b));
  }
  return d;
}
// The running gpu-fast jobs' cancel tokens, by message id.
const gpuJobs = new Map<number, w.Cancel>();

// The wasm package is compiled on a worker's first job (warmWorker sends 'warm' at once); the
// PNG worker never needs it and never loads it.
let ready: Promise<unknown> | null = null;

self.onmessage = async (e: MessageEvent<{ id: number; job: Job; module?: WebAssembly.Module }>) => {
  const { id, job, module } = e.data;
  const post = (m: object, transfer: Transferable[] = []) => (self as unknown as Worker).postMessage({ id, ...m }, transfer);
  try {
    // The page's compiled module where it sent one (a new worker then neither fetches nor
    // compiles the package: a split's helpers start in a fraction of the time).
    if (job.op !== 'png') await (ready ??= init(module ? { module_or_path: module } : undefined));
    if (job.op === 'warm') {
      post({ ok: true });
    } else if (job.op === 'gpu-cancel') {
      gpuJobs.get(job.job)?.cancel();
      post({ ok: true });
    } else if (job.op === 'gpu-fast') {
      const t0 = performance.now();
      const reused = gpuDevices.has(job.backend);
      // Said as such: the page then runs this back end's exact sums on its own thread instead.
      const dev = await gpuDevice(job.backend).catch((e) => {
        throw new Error(`could not open ${job.backend} in a worker: ${String((e as Error).message ?? e)}`);
      });
      const opened = (performance.now() - t0) / 1e3;
      const map = new w.Map(job.layout, job.width, job.height, job.rgb);
      const token = new w.Cancel();
      gpuJobs.set(id, token);
      let r: w.Maps;
      try {
        r = (await dev.convolveFast(map, 'angular', job.size, new Float64Array(job.shininess), job.variant, job.tolerance, undefined, progressEvery(post), token.handle())) as w.Maps;
      } catch (e) {
        if (/lost/i.test(String((e as Error).message ?? e))) gpuDevices.delete(job.backend);
        throw e;
      } finally {
        gpuJobs.delete(id);
        token.free();
        map.free();
      }
      const seconds = (performance.now() - t0) / 1e3;
      const { maps, mapsJson } = mapsOf(r);
      post({ ok: true, maps, mapsJson, report: dev.report(), seconds, opened, reused }, maps.map((m) => m.rgb.buffer));
    } else if (job.op === 'png') {
      const c = new OffscreenCanvas(job.width, job.height);
      const g = c.getContext('2d')!;
      const img = g.createImageData(job.width, job.height);
      for (let i = 0, j = 0; i < job.rgb.length; i += 3, j += 4) {
        img.data[j] = job.rgb[i];
        img.data[j + 1] = job.rgb[i + 1];
        img.data[j + 2] = job.rgb[i + 2];
        img.data[j + 3] = 255;
      }
      g.putImageData(img, 0, 0);
      const png = new Uint8Array(await (await c.convertToBlob({ type: 'image/png' })).arrayBuffer());
      post({ ok: true, png }, [png.buffer]);
    } else if (job.op === 'live') {
      const N = job.width;
      const map = new w.Map('angular', N, N, job.rgb);
      const t0 = performance.now();
      let input: w.Map | null = null;
      let full: w.Map | null = null;
      let r: w.Maps | null = null;
      let convolveSeconds = 0;
      try {
        input = filledAt(map, job.coverage, job.size);
        full = job.size === N ? input : filledAt(map, job.coverage, N, input);
        const fullRgb = full.rgb;
        if (job.fillOnly) {
          const inputRgb = input.rgb;
          post({ ok: true, input: inputRgb, full: fullRgb, seconds: (performance.now() - t0) / 1e3 }, [inputRgb.buffer, fullRgb.buffer]);
          return;
        }
        const t1 = performance.now();
        r = w.convolveCpu(input, 'angular', job.size, new Float64Array(job.shininess), null, job.method, job.tolerance);
        convolveSeconds = (performance.now() - t1) / 1e3;
        const { maps, mapsJson } = mapsOf(r);
        r = null; // freed by mapsOf
        post({ ok: true, maps, mapsJson, full: fullRgb, seconds: (performance.now() - t0) / 1e3, convolveSeconds }, [...maps.map((m) => m.rgb.buffer), fullRgb.buffer]);
      } finally {
        r?.free();
        if (full && full !== input) full.free();
        if (input && input !== map) input.free();
        map.free();
      }
    } else if (job.op === 'convolve') {
      const map = new w.Map(job.layout, job.width, job.height, job.rgb);
      const t0 = performance.now();
      let r: w.Maps;
      try {
        r = w.convolveCpu(map, 'angular', job.size, new Float64Array(job.shininess), progressEvery(post), job.method, job.tolerance);
      } finally {
        map.free(); // the input's copy in wasm memory (12 MB at 1024²), not left to the GC
      }
      const seconds = (performance.now() - t0) / 1e3;
      const { maps, mapsJson } = mapsOf(r);
      post({ ok: true, maps, mapsJson, seconds }, maps.map((m) => m.rgb.buffer));
    } else if (job.op === 'split-plan') {
      dropSplit();
      const map = new w.Map(job.layout, job.width, job.height, job.rgb);
      const t0 = performance.now();
      let plan: w.SplitFast | undefined;
      try {
        plan = w.SplitFast.plan(map, 'angular', job.size, new Float64Array(job.shininess), job.tolerance);
      } catch (e) {
        map.free();
        throw e;
      }
      if (plan) {
        split = { key: job.key, map, plan };
        // The spot check's pixels, fixed now: its exact sums run beside the tree sums.
        post({ ok: true, split: true, spot: plan.spotPlan(), groups: plan.spotGroups });
      } else {
        let r: w.Maps;
        try {
          r = w.convolveCpu(map, 'angular', job.size, new Float64Array(job.shininess), progressEvery(post), 'fast', job.tolerance);
        } finally {
          map.free();
        }
        const { maps, mapsJson } = mapsOf(r);
        post({ ok: true, split: false, maps, mapsJson, seconds: (performance.now() - t0) / 1e3 }, maps.map((m) => m.rgb.buffer));
      }
    } else if (job.op === 'tree-part') {
      if (split?.key !== job.key) {
        dropSplit();
        if (!job.map) throw new Error('tree-part: this worker has no input for the job');
        split = { key: job.key, map: new w.Map(job.map.layout, job.map.width, job.map.height, job.map.rgb) };
      }
      split.tree ??= new w.TreePart(split.map, 'angular', job.size, new Float64Array(job.shininess));
      if (job.to <= job.from) {
        post({ ok: true, units: split.tree.units });
      } else {
        const sums = split.tree.sums(job.from, job.to);
        post({ ok: true, sums, direct: split.tree.direct }, [sums.buffer]);
      }
    } else if (job.op === 'split-quadrature') {
      if (split?.key !== job.key) throw new Error('split-quadrature: this worker has no input for the job');
      post({ ok: true, quadrature: w.splitQuadrature(split.map, 'angular', job.size, new Float64Array(job.shininess)) });
    } else if (job.op === 'split-spot') {
      if (split?.key !== job.key) throw new Error('split-spot: this worker has no input for the job');
      const sums = w.splitSpot(split.map, 'angular', job.size, new Float64Array(job.shininess), job.plan, job.from, job.to);
      post({ ok: true, sums }, [sums.buffer]);
    } else if (job.op === 'split-finish') {
      if (!split?.plan) throw new Error('split-finish: no split convolution planned in this worker');
      const r = split.plan.finish(job.sums, job.direct, job.quadrature, job.spot);
      dropSplit();
      const { maps, mapsJson } = mapsOf(r);
      post({ ok: true, maps, mapsJson }, maps.map((m) => m.rgb.buffer));
    } else if (job.op === 'split-done') {
      if (split?.key === job.key) dropSplit();
      post({ ok: true });
    } else if (job.op === 'lights') {
      // ≈ texels × light pixels per map (638 ms for studio's two 64² maps on the page's thread
      // before it moved here): the page keeps drawing meanwhile.
      const t0 = performance.now();
      const l = w.findLights(job.env.layout, job.env.width, job.env.height, job.env.rgb);
      try {
        const json = l.json;
        const ms = performance.now() - t0;
        const t1 = performance.now();
        const found = (JSON.parse(json) as { lights: unknown[] }).lights.length > 0;
        // Fresh JS arrays (wasm-bindgen copies a Vec<f32> out): transferred, not cloned.
        const rem = found ? job.maps.map((m) => l.withoutLights(m.layout, m.width, m.height, m.rgb, m.shininess)) : [];
        post({ ok: true, json, rem, ms, removeMs: performance.now() - t1 }, rem.map((r) => r.buffer));
      } finally {
        l.free();
      }
    } else if (job.op === 'view') {
      const m = new w.Map(job.layout, job.width, job.height, job.rgb);
      let a: w.Map | null = null;
      try {
        a = m.resample('angular', job.size);
        const [scale, white2] = a.reinhard(0.18);
        const rgb = a.rgb;
        post({ ok: true, rgb, width: a.width, scale, white2 }, [rgb.buffer]);
      } finally {
        a?.free();
        m.free();
      }
    } else if (job.op === 'merge-begin') {
      merger?.free();
      mergeScan?.free();
      mergeScan = w.Scan.live(job.width, job.height, job.intrinsics, job.response);
      merger = w.Merger.cpu(mergeScan, job.size);
      post({ ok: true });
    } else if (job.op === 'merge-add') {
      if (!merger) throw new Error('no merge in progress');
      merger.addFrame(job.rgb, new Float64Array(job.q), job.exposure);
      post({ ok: true });
    } else if (job.op === 'merge-preview') {
      if (!merger) throw new Error('no merge in progress');
      const m = (await merger.preview(job.fill)) as w.Merged;
      const map = m.map;
      const cov = m.coverage;
      const [width, rgb, coverage, stats] = [map.width, map.rgb, cov.rgb, m.stats];
      map.free();
      cov.free();
      m.free();
      post({ ok: true, width, rgb, coverage, stats }, [rgb.buffer, coverage.buffer]);
    } else if (job.op === 'bake-ao') {
      const t0 = performance.now();
      const r = w.bakeAo(job.positions, job.indices, job.floorZ, job.floorHalf, job.samples, job.lightmap, (d: number, t: number) => post({ progress: [d, t] }));
      const vertex = r.vertex;
      const shadow = r.shadow;
      const size = r.size;
      r.free();
      post({ ok: true, vertex, shadow, size, seconds: (performance.now() - t0) / 1e3 }, [vertex.buffer, shadow.buffer]);
    } else if (job.op === 'calibrate') {
      const t0 = performance.now();
      const [response, summary] = w.calibrateResponse(job.images, new Float64Array(job.exposures), job.pixels);
      post({ ok: true, response, summary, seconds: (performance.now() - t0) / 1e3 });
    } else {
      const scan = new w.Scan(job.manifest, job.response);
      const t0 = performance.now();
      const m = scan.capture(job.frames, job.size, job.drift, job.fill, (stage: string, d: number, t: number) => post({ progress: [stage, d, t] }));
      const seconds = (performance.now() - t0) / 1e3;
      const map = m.map;
      const cov = m.coverage;
      const [width, rgb, coverage, stats, report] = [map.width, map.rgb, cov.rgb, m.stats, m.report];
      // Freed now: each holds a copy of the map in wasm memory (12 MB at 1024²).
      for (const o of [map, cov, m, scan]) o.free();
      post({ ok: true, width, rgb, coverage, stats, report, seconds }, [rgb.buffer, coverage.buffer]);
    }
  } catch (err) {
    post({ ok: false, error: String((err as Error).message ?? err) });
  }
};
