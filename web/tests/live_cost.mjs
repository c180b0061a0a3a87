// Dev tool (not a test): the CPU worker's convolution cost for a scan's live maps, n² → n²
// (venice resampled to n²; irradiance + 10, 60, 300), in this Node process with the web app's wasm
// package (the same V8 as Chromium, no page): exact and fast at three tolerances, best of 2.
//   node tests/live_cost.mjs [SIZES]     e.g. 32,64,128,256 (after ./build-wasm.sh)
import { readFile } from 'node:fs/promises';
import { join, resolve } from 'node:path';

const web = resolve(import.meta.dirname, '..');
const pkg = join(web, 'src', 'pkg');
const w = await import(join(pkg, 'envlight_wasm.js'));
await w.default({ module_or_path: await readFile(join(pkg, 'envlight_wasm_bg.wasm')) });
const src = w.readMap(await readFile(join(web, '..', 'fixtures/hdri/venice.exr')), 'venice.exr');
for (const n of (process.argv[2] ?? '64,128,256').split(',').map(Number)) {
  const map = src.resample('angular', n);
  for (const [m, tol] of [['exact', undefined], ['fast', 1e-4], ['fast', 1e-3], ['fast', 1e-2]]) {
    if (m === 'exact' && n > 128) continue; // minutes
    let best = Infinity;
    for (let k = 0; k < 2; k++) {
      const t0 = performance.now();
      const r = w.convolveCpu(map, 'angular', n, new Float64Array([10, 60, 300]), null, m, tol);
      best = Math.min(best, (performance.now() - t0) / 1e3);
      r.free();
    }
    console.log(`${n}² → ${n}², ${m}${tol ? ` T = ${tol}` : ''}: ${best.toFixed(3)} s`);
  }
  map.free();
}
