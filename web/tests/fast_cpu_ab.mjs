// Dev tool (not a test): the CPU worker's fast method as CPU time per call (process.cpuUsage, so a
// shared machine's load matters less than for wall time), best of 3, for two builds of the wasm
// package side by side: venice resampled to IN², → OUT² angular, irradiance + s = 1…160, T = 1e-4.
//   node tests/fast_cpu_ab.mjs PKG_DIR [IN:OUT,…]     e.g. src/pkg 128,256,1024:256
// Copy src/pkg aside before rebuilding (./build-wasm.sh) to compare before and after.
import { readFile } from 'node:fs/promises';
import { join, resolve } from 'node:path';

const web = resolve(import.meta.dirname, '..');
const pkgDir = resolve(process.argv[2] ?? join(web, 'src', 'pkg'));
const w = await import(join(pkgDir, 'envlight_wasm.js'));
await w.default({ module_or_path: await readFile(join(pkgDir, 'envlight_wasm_bg.wasm')) });
const src = w.readMap(await readFile(join(web, '..', 'fixtures/hdri/venice.exr')), 'venice.exr');
for (const spec of (process.argv[3] ?? '128,256,1024:256').split(',')) {
  const [a, b] = spec.split(':').map(Number);
  const map = src.resample('angular', a);
  let best = Infinity;
  for (let k = 0; k < 3; k++) {
    const t0 = process.cpuUsage();
    const r = w.convolveCpu(map, 'angular', b ?? a, new Float64Array([1, 5, 10, 20, 40, 60, 100, 160]), null, 'fast', 1e-4);
    const d = process.cpuUsage(t0);
    best = Math.min(best, (d.user + d.system) / 1e6);
    r.free();
  }
  console.log(`${pkgDir}: ${a}² → ${b ?? a}²: ${best.toFixed(3)} s CPU (best of 3)`);
  map.free();
}
