// The CPU fast method split over several workers (envlight.ts splitConvolve, envlight-wasm
// split.rs), in headless Chromium: the split maps equal one worker's bit for bit and maps.json is
// the same text (the app's lobes, and s = 0, 2 with a narrow lobe, at 2 and 3 workers); Cancel
// stops every worker of the job; then timings, printed (no assertions): 1024² → 256² and
// 512² → 256², irradiance + 8 lobes, one worker against the split (best of REPEAT, default 2, alternated).
//   node tests/split.mjs        (after `npm run build` and a release build of the CLI)
//   ONLY=check node tests/split.mjs    just the assertions
//   DIST=/tmp/before node tests/split.mjs    another build of the app (dist/) served
import { chromium } from 'playwright-core';
import { createServer } from 'node:http';
import { readFile, mkdir } from 'node:fs/promises';
import { existsSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { join, resolve, extname } from 'node:path';
import { splitChecks, app } from './split_checks.mjs';

const web = resolve(import.meta.dirname, '..');
const root = resolve(web, '..');
const out = join(web, 'test-output', 'split');
// The app's build served (DIST: another build, to time two builds alternately).
const dist = resolve(process.env.DIST ?? join(web, 'dist'));
const envlight = join(root, 'target/release/envlight');
await mkdir(out, { recursive: true });
for (const n of [256, 512, 1024]) {
  const f = join(out, `venice${n}.exr`);
  if (!existsSync(f)) execFileSync(envlight, ['convert', join(root, 'fixtures/hdri/venice.exr'), '--layout', 'angular', '--size', String(n), '--out', f, '--force'], { stdio: 'pipe' });
}
let failures = 0;
const check = (ok, what) => {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures++;
};

const types = { '.html': 'text/html', '.js': 'text/javascript', '.wasm': 'application/wasm' };
const server = createServer(async (req, res) => {
  const p = decodeURIComponent(new URL(req.url, 'http://x').pathname);
  const file = p.startsWith('/split/') ? join(out, p.slice(7)) : join(dist, p === '/' ? 'index.html' : p);
  if (!existsSync(file)) return res.writeHead(404).end();
  res.writeHead(200, { 'content-type': types[extname(file)] ?? 'application/octet-stream' });
  res.end(await readFile(file));
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const browser = await chromium.launch({ executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium', args: ['--no-sandbox'] });
try {
  const page = await browser.newPage({ viewport: { width: 640, height: 360 } });
  page.on('pageerror', (e) => console.log('page error:', e.message));
  await page.goto(`http://127.0.0.1:${server.address().port}/?test`);
  await page.evaluate(() => window.envlight.ready);
  console.log(`navigator.hardwareConcurrency = ${await page.evaluate(() => navigator.hardwareConcurrency)}`);
  await splitChecks(page, (n) => `/split/venice${n}.exr`, check);
  if (process.env.ONLY !== 'check') {
    const repeat = Number(process.env.REPEAT ?? 2);
    const n = await page.evaluate(() => Math.min(navigator.hardwareConcurrency, 4));
    console.log(`\nCPU worker, fast method (T = 1e-4), venice, irradiance + 8 lobes (s = ${app.join(', ')}), best of ${repeat}`);
    console.log(`| job | 1 worker (s) | ${n} workers (s) | speed-up |`);
    console.log('|---|---|---|---|');
    for (const inSize of [1024, 512]) {
      // Alternated, so both see the same load (the machine is shared).
      const t = { 1: Infinity, [n]: Infinity };
      for (let k = 0; k < repeat; k++) {
        for (const workers of [1, n]) {
          const r = await page.evaluate((o) => window.envlight.benchConvolve(o), { input: `/split/venice${inSize}.exr`, size: 256, shininess: app, backend: 'cpu', repeat: 1, warm: false, method: 'fast', workers });
          t[workers] = Math.min(t[workers], r.seconds);
        }
      }
      console.log(`| ${inSize}² → 256² | ${t[1].toFixed(2)} | ${t[n].toFixed(2)} | ${(t[1] / t[n]).toFixed(2)}× |`);
    }
  }
} finally {
  await browser.close();
  server.close();
}
if (failures) {
  console.log(`${failures} check(s) FAILED`);
  process.exit(1);
}
console.log('all split checks pass');
