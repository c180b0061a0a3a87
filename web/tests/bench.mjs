// The web app's benchmark (timings, no assertions), in headless Chromium. Here both WebGPU and
// WebGL2 run on SwiftShader — a CPU — so the numbers are a CPU's; on a phone run the same page.
//   node tests/bench.mjs     (after `npm run build` and a release build of the CLI)
//   ONLY=open node tests/bench.mjs    just the time to the first lit model and to full-size maps
//   ONLY=fast node tests/bench.mjs    just the 1024² → 256² row (CPU, fast method: split over the
//     workers the page chooses, and in one worker)
//   ONLY=gpufast node tests/bench.mjs  the fast method on WebGPU and WebGL2 (the GPU worker) vs the
//     CPU worker's, venice 256² → 64², irradiance + 8 lobes, with the maps' max error
//   ONLY=stages node tests/bench.mjs  where the wasm's time goes: the same package in Node (V8, as
//     in Chromium) under V8's sampling profiler, time per stage of the fast method (wasm32 has no
//     clock, so maps.json's `seconds` are 0 there); compare with `envlight convolve --method fast`
//     under RAYON_NUM_THREADS=1; and the parts of the same job as the page splits it over workers
import { chromium } from 'playwright-core';
import { createServer } from 'node:http';
import { readFile, mkdir } from 'node:fs/promises';
import { existsSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { join, resolve, extname } from 'node:path';

const web = resolve(import.meta.dirname, '..');
const root = resolve(web, '..');
const out = join(web, 'test-output', 'bench');
const envlight = join(root, 'target/release/envlight');
await mkdir(out, { recursive: true });
const input = join(out, 'venice128.exr');
execFileSync(envlight, ['convert', join(root, 'fixtures/hdri/venice.exr'), '--layout', 'angular', '--size', '128', '--out', input, '--force'], { stdio: 'pipe' });
const input1024 = join(out, 'venice1024.exr');
execFileSync(envlight, ['convert', join(root, 'fixtures/hdri/venice.exr'), '--layout', 'angular', '--size', '1024', '--out', input1024, '--force'], { stdio: 'pipe' });
const scan = join(out, 'scan720');
// The simulated scans only for the full run (ONLY=open / ONLY=fast need none).
if (!process.env.ONLY && !existsSync(join(scan, 'response.json'))) {
  console.log('simulating 30 frames of 1280×720 (PNG) for the merge rate…');
  execFileSync(envlight, ['simulate-scan', join(root, 'fixtures/hdri/venice.exr'), '--out', scan, '--width', '1280', '--height', '720', '--duration', '2', '--fps', '15', '--frames', 'png'], { stdio: 'pipe' });
  execFileSync(envlight, ['calibrate', join(scan, 'bracket'), '--out', join(scan, 'response.json')], { stdio: 'pipe' });
}
const scan480 = join(out, 'scan480');
if (!process.env.ONLY && !existsSync(join(scan480, 'response.json'))) {
  console.log('simulating 20 frames of 640×480 (PNG) for scan mode…');
  execFileSync(envlight, ['simulate-scan', join(root, 'fixtures/hdri/venice.exr'), '--out', scan480, '--width', '640', '--height', '480', '--duration', '2', '--fps', '10', '--frames', 'png'], { stdio: 'pipe' });
  execFileSync(envlight, ['calibrate', join(scan480, 'bracket'), '--out', join(scan480, 'response.json')], { stdio: 'pipe' });
}
if (process.env.ONLY === 'stages') {
  await stages();
  process.exit(0);
}

/** The fast method's stages in the web app's wasm package, run in this Node process (the same V8
 * engine as Chromium; no worker, no page) under the inspector's CPU profiler: inclusive time of
 * each stage's function, from the profile's samples (the profiler adds about 10 %). */
async function stages() {
  const { Session } = await import('node:inspector/promises');
  const pkg = resolve(process.env.PKG ?? join(web, 'src', 'pkg')); // PKG: another build of the package
  const w = await import(join(pkg, 'envlight_wasm.js'));
  await w.default({ module_or_path: await readFile(join(pkg, 'envlight_wasm_bg.wasm')) });
  const jobs = [
    ['1024² → 256², irradiance + 8 lobes (the browser row)', input1024, 256, [1, 5, 10, 20, 40, 60, 100, 160]],
    ['256² → 256², irradiance + 10, 60, 300 (a 256² scan\'s live maps)', null, 256, [10, 60, 300]],
  ];
  const session = new Session();
  session.connect();
  await session.post('Profiler.enable');
  await session.post('Profiler.setSamplingInterval', { interval: 200 });
  for (const [label, file, size, shininess] of jobs) {
    const src = w.readMap(await readFile(input1024), 'venice1024.exr');
    const map = file ? src : src.resample('angular', 256);
    await session.post('Profiler.start');
    const t0 = performance.now();
    const r = w.convolveCpu(map, 'angular', size, new Float64Array(shininess), null, 'fast');
    const wall = (performance.now() - t0) / 1e3;
    const { profile } = await session.post('Profiler.stop');
    const rep = JSON.parse(r.mapsJson()).report;
    const by = inclusive(profile);
    // Stages as natively timed (fast/mod.rs `seconds`), from the functions each runs (the
    // sampled names survive inlining differently per build: a stage is the sum of its parts).
    const t = (re) => [...by].filter(([f]) => re.test(f)).reduce((a, [, v]) => a + v, 0);
    const tree = t(/fast::tree::Tree::new|fast::tree::sums::/);
    const harm = t(/fast::sh::(spread|analyse|synthesise|interpolate_at|Legendre::new|funk_hecke)::/);
    const spot = t(/fast::spot::spot_check::/);
    const quad = t(/envlight_convolve::quadrature_check::/);
    console.log(`\n${label}: ${wall.toFixed(2)} s in wasm (Node ${process.version}), ${rep.fast.lobes.map((l) => `${l.lobe.shininess ?? 'E'} ${l.strategy}`).join(', ')}`);
    console.log('| tree (s) | harmonics (s) | spot check (s) | quadrature check (s) | rest (s) |');
    console.log('|---|---|---|---|---|');
    console.log(`| ${tree.toFixed(2)} | ${harm.toFixed(2)} | ${spot.toFixed(2)} | ${quad.toFixed(2)} | ${(wall - tree - harm - spot - quad).toFixed(2)} |`);
    const self = selfTimes(profile);
    console.log('  hottest functions (self s): ' + self.slice(0, 6).map(([f, v]) => `${f.replace(/::h[0-9a-f]{16}$/, '').slice(-60)} ${v.toFixed(2)}`).join('; '));
    r.free();
    // The same job as the page splits it over workers (envlight-wasm split.rs), its parts one
    // after another here: the planning worker's plan and finish (the spot check) are serial, the
    // tree sums and the quadrature check are shared out.
    const sh = new Float64Array(shininess);
    const tt = () => performance.now() / 1e3;
    let t0s = tt();
    const plan = w.SplitFast.plan(map, 'angular', size, sh, undefined);
    const tPlan = tt() - t0s;
    if (plan) {
      t0s = tt();
      const quad = w.splitQuadrature(map, 'angular', size, sh);
      const tQuad = tt() - t0s;
      t0s = tt();
      const part = new w.TreePart(map, 'angular', size, sh);
      const tBuild = tt() - t0s;
      t0s = tt();
      const sums = part.sums(0, part.units);
      const tSums = tt() - t0s;
      t0s = tt();
      plan.finish(sums, part.direct, quad).free();
      const tFinish = tt() - t0s;
      part.free();
      // n workers: each builds its tree; the planner plans, then all share the rest; then the finish.
      const path = (n) => Math.max(tPlan + tBuild, (tPlan + n * tBuild + tQuad + tSums) / n) + tFinish;
      console.log(`split: plan ${tPlan.toFixed(2)} s, quadrature check ${tQuad.toFixed(2)}, tree build ${tBuild.toFixed(2)} (per worker), tree sums ${tSums.toFixed(2)}, finish (spot check) ${tFinish.toFixed(2)}; ideal wall on n free cores: ${[1, 2, 4, 8].map((n) => `${n}: ${path(n).toFixed(2)} s`).join(', ')}`);
    } else console.log('split: this job is not split (run whole)');
    map.free();
  }
  session.disconnect();
}

/** Seconds per function name, inclusive (a function counted once per sample however deep). */
function inclusive(p) {
  const parent = new Map();
  const node = new Map(p.nodes.map((n) => [n.id, n]));
  for (const n of p.nodes) for (const c of n.children ?? []) parent.set(c, n.id);
  const out = new Map();
  p.samples.forEach((id, k) => {
    const dt = p.timeDeltas[k] / 1e6;
    const seen = new Set();
    for (let x = id; x !== undefined; x = parent.get(x)) {
      const f = node.get(x).callFrame.functionName;
      if (seen.has(f)) continue;
      seen.add(f);
      out.set(f, (out.get(f) ?? 0) + dt);
    }
  });
  return out;
}

function selfTimes(p) {
  const node = new Map(p.nodes.map((n) => [n.id, n]));
  const out = new Map();
  p.samples.forEach((id, k) => {
    const f = node.get(id).callFrame.functionName || '(program)';
    out.set(f, (out.get(f) ?? 0) + p.timeDeltas[k] / 1e6);
  });
  return [...out].sort((a, b) => b[1] - a[1]);
}

const types = { '.html': 'text/html', '.js': 'text/javascript', '.wasm': 'application/wasm' };
const server = createServer(async (req, res) => {
  const p = decodeURIComponent(new URL(req.url, 'http://x').pathname);
  const file = p.startsWith('/bench/') ? join(out, p.slice(7)) : join(web, 'dist', p === '/' ? 'index.html' : p);
  if (!existsSync(file)) return res.writeHead(404).end();
  res.writeHead(200, { 'content-type': types[extname(file)] ?? 'application/octet-stream' });
  res.end(await readFile(file));
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu', '--ignore-gpu-blocklist'],
});
try {
  if (!process.env.ONLY || process.env.ONLY === 'fast') {
    // The issue's browser row: 256² maps (irradiance + 8 lobes) from a 1024² angular map in the CPU
    // worker with the fast method (tolerance 1e-4); the GPUs run the exact sums, which at this size
    // take hours on SwiftShader: they are timed at 16² from the same input and scaled by the output
    // pixel count (the exact cost is input × output pixels × lobes).
    const page = await browser.newPage({ viewport: { width: 640, height: 360 } });
    await page.goto(`http://127.0.0.1:${server.address().port}/?test`);
    await page.evaluate(() => window.envlight.ready);
    const shininess = [1, 5, 10, 20, 40, 60, 100, 160];
    // The worker started and its wasm compiled by a tiny job first; then the row's job, its maps
    // compared with the CLI's fast maps of the same job (compareWithCli: max |browser − CLI| /
    // max(|CLI|, 1e-6·peak) over every value of every map).
    execFileSync(envlight, ['convolve', input1024, '--size', '256', '--shininess', shininess.join(','), '--method', 'fast', '--out', join(out, 'cli256'), '--force', '-q'], { stdio: 'pipe' });
    await page.evaluate((o) => window.envlight.benchConvolve(o), { input: '/bench/venice128.exr', size: 8, shininess, backend: 'cpu', repeat: 1, warm: false, method: 'fast' });
    const cpu = await page.evaluate((o) => window.envlight.compareWithCli(o), { input: '/bench/venice1024.exr', cli: '/bench/cli256', size: 256, shininess, backend: 'cpu' });
    // The same job in one worker (the split's baseline, same run; the maps are the same bit for bit).
    const one = await page.evaluate((o) => window.envlight.benchConvolve(o), { input: '/bench/venice1024.exr', size: 256, shininess, backend: 'cpu', repeat: 1, warm: false, method: 'fast', workers: 1 });
    const split = cpu.adapter.match(/(\d+) workers/)?.[1] ?? '1';
    const gpu = {};
    for (const backend of ['webgpu', 'webgl2']) {
      gpu[backend] = await page.evaluate((o) => window.envlight.benchConvolve(o), { input: '/bench/venice1024.exr', size: 16, shininess, backend, repeat: 1, warm: false, method: 'exact' });
    }
    // Valid output pixels of an N² angular map grow as N²: 256² has 256 times 16²'s.
    const scale = (256 * 256) / (16 * 16);
    console.log(`\nvenice → 1024² angular → 256² angular, irradiance + 8 Phong lobes (s = ${shininess.join(', ')}), one run`);
    console.log(`| CPU, wasm, fast, ${split} worker${split === '1' ? '' : 's'} (s) | CPU, wasm, fast, 1 worker (s) | WebGPU, exact (s) | WebGL2, exact (s) |`);
    console.log('|---|---|---|---|');
    console.log(`CPU worker's maps vs envlight convolve --method fast (native): max relative difference ${cpu.maxRel.toExponential(2)} (${cpu.at})`);
    console.log(`| ${cpu.seconds.toFixed(2)} | ${one.seconds.toFixed(2)} | ≈ ${(gpu.webgpu.seconds * scale).toFixed(0)} (16²: ${gpu.webgpu.seconds.toFixed(2)} s × ${scale}) | ≈ ${(gpu.webgl2.seconds * scale).toFixed(0)} (16²: ${gpu.webgl2.seconds.toFixed(2)} s × ${scale}) |`);
    await page.close();
  }
  if (process.env.ONLY === 'gpufast') {
    // The fast method on the GPUs (the GPU worker: the CPU's plan, harmonics and spot check there,
    // irradiance and s = 1 exact on the GPU) against the CPU worker's fast method (one worker), the
    // same job, one run each after a warm-up (device, shaders, wasm); the maps' max error vs the
    // CPU worker's by the tolerance's metric, and the exact method on each GPU for scale.
    const page = await browser.newPage({ viewport: { width: 640, height: 360 } });
    await page.goto(`http://127.0.0.1:${server.address().port}/?test`);
    await page.evaluate(() => window.envlight.ready);
    const shininess = [1, 5, 10, 20, 40, 60, 100, 160];
    const input256 = join(out, 'venice256.exr');
    execFileSync(envlight, ['convert', join(root, 'fixtures/hdri/venice.exr'), '--layout', 'angular', '--size', '256', '--out', input256, '--force'], { stdio: 'pipe' });
    console.log(`\nvenice → 256² angular → 64² angular, irradiance + 8 Phong lobes (s = ${shininess.join(', ')}), T = 1e-4, one run each (SwiftShader: the GPUs are this machine's CPU)`);
    console.log('| back end | fast (s) | of which GPU exact lobes (s) | CPU worker fast, same run (s) | max error vs CPU fast | exact method (s) | longest task on the page\'s thread: fast / exact (ms) |');
    console.log('|---|---|---|---|---|---|---|');
    // The page's longest task (PerformanceObserver 'longtask') over one run: the fast method's CPU
    // stages run in the GPU worker, the exact method's tile loop on the page's thread.
    const longest = async (f) => {
      await page.evaluate(() => {
        window.__obs?.disconnect();
        window.__long = [];
        window.__obs = new PerformanceObserver((l) => window.__long.push(...l.getEntries().map((e) => e.duration)));
        window.__obs.observe({ type: 'longtask' });
      });
      const r = await f();
      return [r, await page.evaluate(() => Math.max(0, ...window.__long))];
    };
    for (const backend of ['webgpu', 'webgl2']) {
      try {
        await page.evaluate((o) => window.envlight.compareGpuFast(o), { input: '/bench/venice128.exr', inputSize: 32, size: 8, shininess, backend, tolerance: 1e-4 });
        const r = await page.evaluate((o) => window.envlight.compareGpuFast(o), { input: '/bench/venice256.exr', size: 64, shininess, backend, tolerance: 1e-4 });
        const [, fastLong] = await longest(() => page.evaluate((o) => window.envlight.benchConvolve(o), { input: '/bench/venice256.exr', size: 64, shininess, backend, repeat: 1, warm: false, method: 'fast' }));
        const [ex, exLong] = await longest(() => page.evaluate((o) => window.envlight.benchConvolve(o), { input: '/bench/venice256.exr', size: 64, shininess, backend, repeat: 1, warm: false, method: 'exact' }));
        console.log(`| ${backend} | ${r.seconds[0].toFixed(2)} | ${r.gpuSeconds.toFixed(2)} | ${r.seconds[1].toFixed(2)} | ${r.maxErr.toExponential(2)} | ${ex.seconds.toFixed(2)} | ${fastLong.toFixed(0)} / ${exLong.toFixed(0)} |`);
        console.log(`  ${r.adapter}`);
      } catch (e) {
        console.log(`| ${backend} | failed: ${e.message.split('\n')[0]} | | | | | |`);
      }
    }
    console.log(`  load while measuring: ${(await import('node:os')).loadavg().map((v) => v.toFixed(2)).join(' ')} (1/5/15 min) on ${(await import('node:os')).cpus().length} cores`);
    await page.close();
  }
  // Opening the app as a person does (no test mode): the first lit model (quick 32² maps from a
  // 128² copy of the room) and the maps of the chosen size, from navigation.
  if (!process.env.ONLY || process.env.ONLY === 'open') {
  console.log('\nOpening the app (venice, shininess 10, 60, 300; a 390×844 phone viewport at scale 3, drawn at 2×)');
  console.log('| map size | back end | first paint (s) | first lit model (s) | full-size maps (s) |');
  console.log('|---|---|---|---|---|');
  for (const [size, backend] of [[64, 'auto'], [64, 'cpu'], [128, 'auto']]) {
    const ctx = await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 3, isMobile: true, hasTouch: true });
    const p = await ctx.newPage();
    await p.goto(`http://127.0.0.1:${server.address().port}/?size=${size}&backend=${backend}`);
    await p.waitForFunction(() => (window.envlight?.state().maps && !window.envlight.state().maps.quick && !window.envlight.state().job) || window.envlight?.state().error, null, { timeout: 900000 });
    const st = await p.evaluate(() => window.envlight.state());
    // The first paint: the first screen (what the app does, the load's steps), from index.html's own markup.
    const fcp = await p.evaluate(() => performance.getEntriesByName('first-contentful-paint')[0]?.startTime ?? NaN);
    console.log(`| ${size}² | ${st.error ? `error: ${st.error}` : st.status.match(/on (\w+)/)?.[1] ?? backend} | ${(fcp / 1e3).toFixed(2)} | ${(st.timing.firstLit / 1e3).toFixed(2)} | ${(st.timing.fullMaps / 1e3).toFixed(2)} |`);
    await ctx.close();
  }
  }
  if (!process.env.ONLY) {
  const page = await browser.newPage({ viewport: { width: 1280, height: 720 } });
  await page.goto(`http://127.0.0.1:${server.address().port}/?test`);
  await page.evaluate(() => window.envlight.ready);
  const shininess = [1, 5, 10, 20, 40, 60, 100, 160];
  console.log('\nConvolution in the browser: venice → 128² angular input (13 104 valid px), irradiance + 8 Phong lobes, best of 2');
  console.log('| output | WebGPU (s) | WebGL2 (s) | CPU worker, wasm, 1 thread (s) | CPU time ÷ WebGPU time |');
  console.log('|---|---|---|---|---|');
  for (const size of [16, 32, 64]) {
    const t = {};
    for (const backend of ['webgpu', 'webgl2', 'cpu']) {
      t[backend] = await page.evaluate((o) => window.envlight.benchConvolve(o), { input: '/bench/venice128.exr', size, shininess, backend, repeat: 2 });
    }
    console.log(`| ${size}² | ${t.webgpu.seconds.toFixed(3)} | ${t.webgl2.seconds.toFixed(3)} | ${t.cpu.seconds.toFixed(3)} | ${(t.cpu.seconds / t.webgpu.seconds).toFixed(2)} |`);
  }
  console.log('\nMerge in the browser: 1280×720 PNG frames → 1024² angular map');
  console.log('| back end | frames | PNG decode (wasm) frames/s | merge frames/s |');
  console.log('|---|---|---|---|');
  for (const backend of ['webgpu', 'cpu']) {
    const r = await page.evaluate((o) => window.envlight.benchMerge(o), { scan: '/bench/scan720', size: 1024, backend });
    console.log(`| ${backend} | ${r.frames} | ${(r.frames / r.decode).toFixed(1)} | ${(r.frames / r.merge).toFixed(2)} |`);
  }
  const scan480 = '/bench/scan480';
  console.log('\nScan mode per frame (ScanSession.ingest: merge + PNG encoding [+ IndexedDB]), 640×480 frames → 256² map, then one live preview');
  console.log('| merge on | IndexedDB | frames | frames/s |');
  console.log('|---|---|---|---|');
  for (const [backend, persist] of [['webgpu', false], ['webgpu', true], ['cpu', true]]) {
    const r = await page.evaluate((o) => window.envlight.benchScan(o), { scan: scan480, size: 256, backend, persist });
    console.log(`| ${r.backend} | ${persist ? 'yes' : 'no'} | ${r.frames} | ${(r.frames / r.seconds).toFixed(2)} |`);
  }
  await page.evaluate(() => window.envlight.compute());
  const s = await page.evaluate(() => window.envlight.benchShading({ frames: 30 }));
  console.log(`\nAR frame time, teapot (${s.triangles} triangles), ${s.width}×${s.height}, WebGL2 on SwiftShader:`);
  console.log(`| material | ms/frame |\n|---|---|\n| paper (two lookups + Reinhard) | ${s.oursMs.toFixed(2)} |\n| three.js MeshStandardMaterial (PMREM) | ${s.standardMs.toFixed(2)} |`);
  console.log(`ratio paper / standard: ${(s.oursMs / s.standardMs).toFixed(2)} (target ≤ 1.2)`);
  }
} finally {
  await browser.close();
  server.close();
}
