// The CPU fast method split over several workers (envlight.ts splitConvolve, envlight-wasm
// split.rs), in headless Chromium: the split maps equal one worker's bit for bit and maps.json is
// the same text (the app's lobes, and s = 0, 2 with a narrow lobe, at 2 and 3 workers); Cancel
// stops every worker of the job; then timings, printed (no assertions): 1024² → 256² and
// 512² → 256², irradiance + 8 lobes, one worker against the split (best of REPEAT, default 2).
//   node tests/split.mjs        (after `npm run build` and a release build of the CLI)
//   ONLY=check node tests/split.mjs    just the assertions
import { chromium } from 'playwright-core';
import { createServer } from 'node:http';
import { readFile, mkdir } from 'node:fs/promises';
import { existsSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { join, resolve, extname } from 'node:path';

const web = resolve(import.meta.dirname, '..');
const root = resolve(web, '..');
const out = join(web, 'test-output', 'split');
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
  const file = p.startsWith('/split/') ? join(out, p.slice(7)) : join(web, 'dist', p === '/' ? 'index.html' : p);
  if (!existsSync(file)) return res.writeHead(404).end();
  res.writeHead(200, { 'content-type': types[extname(file)] ?? 'application/octet-stream' });
  res.end(await readFile(file));
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const browser = await chromium.launch({ executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium', args: ['--no-sandbox'] });
const app = [1, 5, 10, 20, 40, 60, 100, 160];
try {
  const page = await browser.newPage({ viewport: { width: 640, height: 360 } });
  page.on('pageerror', (e) => console.log('page error:', e.message));
  await page.goto(`http://127.0.0.1:${server.address().port}/?test`);
  await page.evaluate(() => window.envlight.ready);
  console.log(`navigator.hardwareConcurrency = ${await page.evaluate(() => navigator.hardwareConcurrency)}`);
  // Cancel mid-job: every worker of the job stopped (none left running), the job ends as cancelled.
  const c = await page.evaluate((o) => window.envlight.cancelSplit(o), { input: '/split/venice1024.exr', size: 256, shininess: app, workers: 3, afterMs: 1500 });
  const job = (names) => names.filter((n) => /^convolve(\+\d+)?$/.test(n));
  check(job(c.before).length === 3 && job(c.after).length === 0 && c.ended === 'cancelled', `Cancel stops every worker of a split job: running before ${job(c.before).join(', ')}; after: ${job(c.after).join(', ') || 'none'}; the job ${c.ended}`);
  // 256² in keeps the checks short; 128² out has 51 units of work (4 lanes × 64 blocks each).
  // (After the Cancel: a new job starts fresh workers.) s = 0.5 is summed by the exact kernel,
  // which the split does not reproduce: that job runs whole in one worker, the same maps.
  for (const [shininess, workers] of [[app, 2], [app, 3], [[0, 2, 10, 300], 2], [[0.5, 10], 2]]) {
    const r = await page.evaluate((o) => window.envlight.compareSplit(o), { input: '/split/venice256.exr', size: 128, shininess, workers });
    const used = shininess.includes(0.5) ? 'in a worker' : `${workers} workers`;
    check(r.differ === 0 && r.values > 0 && r.maps === shininess.length + 1 && r.adapter.includes(used), `split over ${workers} workers = one worker bit for bit, s = ${shininess.join(', ')}: ${r.differ} of ${r.values} values differ (${r.adapter})`);
    check(r.sameJson, `  and maps.json is the same text`);
  }
  if (process.env.ONLY !== 'check') {
    const repeat = Number(process.env.REPEAT ?? 2);
    const n = await page.evaluate(() => Math.min(navigator.hardwareConcurrency, 4));
    console.log(`\nCPU worker, fast method (T = 1e-4), venice, irradiance + 8 lobes (s = ${app.join(', ')}), best of ${repeat}`);
    console.log(`| job | 1 worker (s) | ${n} workers (s) | speed-up |`);
    console.log('|---|---|---|---|');
    for (const inSize of [1024, 512]) {
      const t = {};
      for (const workers of [1, n]) {
        t[workers] = await page.evaluate((o) => window.envlight.benchConvolve(o), { input: `/split/venice${inSize}.exr`, size: 256, shininess: app, backend: 'cpu', repeat, warm: false, method: 'fast', workers });
      }
      console.log(`| ${inSize}² → 256² | ${t[1].seconds.toFixed(2)} | ${t[n].seconds.toFixed(2)} | ${(t[1].seconds / t[n].seconds).toFixed(2)}× |`);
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
