// Dev tool (not a test): the fast method's cost in this Node process with two builds of the wasm
// package side by side (e.g. the tree's split leaf pass on and off), n² → m² (angular), irradiance
// + 10, 60, 300, T = 1e-4, best of `reps`, alternating builds; then the two outputs value by value
// (the worst relative difference, against each map's largest value).
//   node tests/split_cost.mjs PKG_A PKG_B [N→M,…] [reps] [maps]
//   e.g. node tests/split_cost.mjs /tmp/pkg_split /tmp/pkg_nosplit 1024:256,512:256 3 venice.exr
import { readFile } from 'node:fs/promises';
import { join, resolve } from 'node:path';

const web = resolve(import.meta.dirname, '..');
const [pa, pb] = process.argv.slice(2, 4);
const jobs = (process.argv[4] ?? '512:256').split(',').map((s) => s.split(':').map(Number));
const reps = Number(process.argv[5] ?? 2);
const shin = (process.env.SHIN ?? '10,60,300').split(',').filter(Boolean).map(Number);
const files = (process.argv[6] ?? 'venice.exr').split(',');
const load = async (dir) => {
  // A copy of the glue per build: one module instance each.
  const w = await import(join(resolve(dir), 'envlight_wasm.js') + `?${dir}`);
  await w.default({ module_or_path: await readFile(join(dir, 'envlight_wasm_bg.wasm')) });
  return w;
};
const builds = [await load(pa), await load(pb)];
const names = [pa, pb];
for (const f of files) {
  const bytes = await readFile(join(web, '..', 'fixtures/hdri', f));
  const src = builds.map((w) => w.readMap(bytes, f));
  for (const [n, m] of jobs) {
    const maps = src.map((s) => s.resample('angular', n));
    const best = [Infinity, Infinity];
    const out = [null, null];
    for (let k = 0; k < reps; k++) {
      for (const i of [0, 1]) {
        const t0 = performance.now();
        const r = builds[i].convolveCpu(maps[i], 'angular', m, new Float64Array(shin), null, 'fast', 1e-4);
        best[i] = Math.min(best[i], (performance.now() - t0) / 1e3);
        if (out[i] === null) out[i] = Array.from({ length: r.count }, (_, j) => r.map(j).rgb);
        r.free();
      }
    }
    let worst = 0;
    let ident = true;
    for (let j = 0; j < out[0].length; j++) {
      const a = out[0][j];
      const b = out[1][j];
      let top = 0;
      for (const v of b) top = Math.max(top, Math.abs(v));
      for (let q = 0; q < a.length; q++) {
        if (a[q] !== b[q]) ident = false;
        worst = Math.max(worst, Math.abs(a[q] - b[q]) / top);
      }
    }
    console.log(
      `${f} ${n}² → ${m}²: ${names[0]} ${best[0].toFixed(3)} s, ${names[1]} ${best[1].toFixed(3)} s` +
        ` (${(best[1] / best[0]).toFixed(2)}×); ${out[0].length} maps, worst rel diff ${worst.toExponential(2)}${ident ? ' (identical)' : ''}`,
    );
    maps.forEach((x) => x.free());
  }
  src.forEach((x) => x.free());
}
