// Browser tests in headless Chromium (Debian's, driven by playwright-core): maps computed in the
// page — forced once to WebGL2 and once to WebGPU, both on SwiftShader here — must match what
// `envlight convolve` writes for the same input within 1e-3 (max relative error, the GPU tests'
// metric). Serves web/dist, the fixtures and the CLI's output from one local server.
//
//   node tests/browser.mjs            (after `npm run build` and a release build of the CLI)
import { chromium } from 'playwright-core';
import { createServer } from 'node:http';
import { readFile, mkdir, rm, writeFile } from 'node:fs/promises';
import { existsSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { join, resolve, extname } from 'node:path';

const web = resolve(import.meta.dirname, '..');
const root = resolve(web, '..');
const out = join(web, 'test-output');
const envlight = join(root, 'target/release/envlight');
const chromiumPath = process.env.CHROMIUM ?? '/usr/bin/chromium';
let failures = 0;

function check(ok, what) {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures++;
}

await rm(out, { recursive: true, force: true });
await mkdir(out, { recursive: true });
// The reference: the CLI on a 64² angular version of a bundled HDRI.
const input = join(out, 'hall64.exr');
const shininess = [4, 32, 256];
execFileSync(envlight, ['convert', join(root, 'fixtures/hdri/hall.exr'), '--layout', 'angular', '--size', '64', '--out', input], { stdio: 'pipe' });
execFileSync(envlight, ['convolve', input, '--size', '32', '--shininess', shininess.join(','), '--backend', 'cpu', '--out', join(out, 'cli'), '-q'], { stdio: 'pipe' });

// A simulated scan (lossless frames), calibrated, merged by the CLI without drift correction.
const scanDir = join(out, 'scan');
execFileSync(envlight, ['simulate-scan', join(root, 'fixtures/hdri/hall.exr'), '--out', scanDir, '--width', '320', '--height', '240', '--duration', '13', '--fps', '4', '--frames', 'png', '--drift-deg', '0'], { stdio: 'pipe' });
execFileSync(envlight, ['calibrate', join(scanDir, 'bracket'), '--out', join(scanDir, 'response.json')], { stdio: 'pipe' });
execFileSync(envlight, ['capture', scanDir, '--out', join(out, 'cli_env.exr'), '--coverage', join(out, 'cli_cov.exr'), '--no-drift', '--size', '128', '-q'], { stdio: 'pipe' });

const types = { '.webmanifest': 'application/manifest+json', '.svg': 'image/svg+xml', '.html': 'text/html', '.js': 'text/javascript', '.wasm': 'application/wasm', '.exr': 'image/x-exr', '.json': 'application/json', '.css': 'text/css' };
const server = createServer(async (req, res) => {
  const url = new URL(req.url, 'http://x');
  let p = decodeURIComponent(url.pathname);
  const file = p.startsWith('/test-output/') ? join(out, p.slice('/test-output/'.length)) : join(web, 'dist', p === '/' ? 'index.html' : p);
  if (!file.startsWith(web) || !existsSync(file)) {
    res.writeHead(404).end();
    return;
  }
  res.writeHead(200, { 'content-type': types[extname(file)] ?? 'application/octet-stream' });
  res.end(await readFile(file));
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const base = `http://127.0.0.1:${server.address().port}`;

const browser = await chromium.launch({
  executablePath: chromiumPath,
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu', '--ignore-gpu-blocklist'],
});
try {
  const page = await browser.newPage({ viewport: { width: 960, height: 540 } });
  const logs = [];
  page.on('console', (m) => logs.push(m.text()));
  page.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
  await page.goto(`${base}/?test`);
  await page.evaluate(() => window.envlight.ready);
  const state = await page.evaluate(() => window.envlight.state());
  check(!state.error, `page loads the wasm package and the bundled HDRI (${state.status}${state.error ? ', error: ' + state.error : ''})`);
  for (const backend of ['webgl2', 'webgpu']) {
    try {
      const r = await page.evaluate(
        (o) => window.envlight.compareWithCli(o),
        { input: '/test-output/hall64.exr', cli: '/test-output/cli', size: 32, shininess, backend },
      );
      check(r.backend === backend && r.maxRel <= 1e-3, `${backend}: ${r.maps} maps on ${r.adapter} in ${r.seconds.toFixed(2)} s, max relative error vs envlight convolve ${r.maxRel.toExponential(2)} (${r.at})`);
    } catch (e) {
      check(false, `${backend}: ${e.message.split('\n')[0]}`);
    }
  }
  for (const backend of ['webgpu', 'cpu']) {
    try {
      const r = await page.evaluate((o) => window.envlight.compareCaptureWithCli(o), {
        scan: '/test-output/scan', cliMap: '/test-output/cli_env.exr', cliCoverage: '/test-output/cli_cov.exr', size: 128, backend,
      });
      const ok = r.covered > 1000 && r.maxSame <= 1e-3 && r.flipped <= 0.005 * r.covered && r.rms <= 1e-3;
      check(ok, `capture replay on ${backend}: ${r.frames} frames merged in ${r.seconds.toFixed(2)} s; ${r.covered} covered pixels, ${r.covered - r.flipped} with the CLI's footprints (max rel err ${r.maxSame.toExponential(2)}${r.at ? ' at ' + r.at : ''}), ${r.flipped} differing by an edge camera pixel (max ${r.maxFlipped.toExponential(2)}); RMS rel err ${r.rms.toExponential(2)}; coverage ${(100 * r.stats.coverage).toFixed(2)}%`);
    } catch (e) {
      check(false, `capture replay on ${backend}: ${e.message.split('\n')[0]}`);
    }
  }
  await page.screenshot({ path: join(out, 'replay_test_mode.png') });

  // The flow a person uses on the desktop: open → maps computed (auto back end) → the model is lit
  // by them → change the material → export the maps.
  const app = await browser.newPage({ viewport: { width: 960, height: 540 } });
  app.on('console', (m) => logs.push(m.text()));
  app.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
  await app.goto(`${base}/?size=32`);
  await app.waitForFunction(() => window.envlight?.state().result || window.envlight?.state().error, null, { timeout: 180000 });
  const st = await app.evaluate(() => window.envlight.state());
  check(st.result && !st.error, `opening the app computes maps: ${st.status}${st.error ? ' — error: ' + st.error : ''}`);
  const pixel = () =>
    app.evaluate(async () => {
      await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
      const c = document.getElementById('view');
      const img = new Image();
      img.src = c.toDataURL();
      await img.decode();
      const o = new OffscreenCanvas(img.width, img.height);
      const g = o.getContext('2d');
      g.drawImage(img, 0, 0);
      // The teapot's body, right of its centre (the default camera frames it there).
      const d = g.getImageData(Math.round(img.width * 0.56), Math.round(img.height * 0.55), 1, 1).data;
      return [d[0], d[1], d[2]];
    });
  const lit = await pixel();
  check(lit.some((v) => v > 20), `the teapot is lit by the maps (pixel ${lit})`);
  await app.evaluate(() => {
    const kd = document.getElementById('kd');
    kd.value = '0';
    kd.dispatchEvent(new Event('input'));
  });
  const dark = await pixel();
  check(dark[0] + dark[1] + dark[2] < lit[0] + lit[1] + lit[2], `kd = 0 darkens the diffuse teapot (pixel ${lit} → ${dark})`);
  await app.screenshot({ path: join(out, 'replay.png') });
  const [download] = await Promise.all([app.waitForEvent('download'), app.click('#export')]);
  const zip = await readFile(await download.path());
  await writeFile(join(out, 'envlight-maps.zip'), zip);
  const names = ['maps.json', 'irradiance.exr', 'specular_s10.exr', 'specular_s60.exr', 'specular_s300.exr'];
  check(
    download.suggestedFilename() === 'envlight-maps.zip' && names.every((n) => zip.includes(Buffer.from(n))),
    `export downloads ${download.suggestedFilename()} (${zip.length} bytes) holding ${names.join(', ')}`,
  );
  // Import the exported zip back, export again: byte-equal round trip.
  await app.setInputFiles('#import', { name: 'envlight-maps.zip', mimeType: 'application/zip', buffer: zip });
  await app.waitForFunction(() => /imported/.test(window.envlight.state().status) || window.envlight.state().error, null, { timeout: 60000 });
  const imp = await app.evaluate(() => window.envlight.state());
  const [again] = await Promise.all([app.waitForEvent('download'), app.click('#export')]);
  const zip2 = await readFile(await again.path());
  check(!imp.error && Buffer.compare(zip, zip2) === 0, `import → export round trip is byte-equal (${imp.status}${imp.error ? ', error: ' + imp.error : ''})`);

  // Failures a person meets: each shows its message and the page goes on.
  const failures_ = [
    ['#import', { name: 'broken.zip', mimeType: 'application/zip', buffer: Buffer.from('PK not really a zip') }, /broken\.zip: not a readable zip/],
    ['#file', { name: 'corrupt.exr', mimeType: 'image/x-exr', buffer: zip.subarray(0, 300) }, /corrupt\.exr/],
  ];
  for (const [sel, file, want] of failures_) {
    await app.evaluate(() => (document.getElementById('error').textContent = ''));
    await app.setInputFiles(sel, file);
    await app.waitForFunction(() => window.envlight.state().error, null, { timeout: 30000 });
    const e = (await app.evaluate(() => window.envlight.state())).error;
    check(want.test(e), `${file.name}: the page says "${e.split('\n')[0]}"`);
  }
  const still = await pixel();
  check(still.some((v) => v > 20), 'after the errors the last good maps still light the teapot');

  // Offline: once the service worker has cached the app, it loads and computes with the network cut.
  const sw = await app.evaluate(() => window.envlight.offline);
  await app.reload();
  await app.waitForFunction(() => window.envlight?.state().result || window.envlight?.state().error, null, { timeout: 180000 });
  await app.context().setOffline(true);
  await app.reload();
  await app.waitForFunction(() => window.envlight?.state().result || window.envlight?.state().error, null, { timeout: 180000 });
  const off = await app.evaluate(() => window.envlight.state());
  await app.context().setOffline(false);
  check(sw && off.result && !off.error, `service worker installed (${sw}); offline reload computes maps: ${off.status}${off.error ? ' — error: ' + off.error : ''}`);
  await writeFile(join(out, 'console.log'), logs.join('\n'));
} finally {
  await browser.close();
}

// A browser without WebGPU (no --enable-unsafe-webgpu): auto says why and uses WebGL2; forcing
// WebGPU shows a message; a file whose header claims 10⁹×10⁹ pixels is refused before allocation.
const plain = await chromium.launch({ executablePath: chromiumPath, args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--disable-features=WebGPU'] });
try {
  const p = await plain.newPage({ viewport: { width: 640, height: 360 } });
  const settle = () => p.waitForFunction(() => window.envlight?.state().result || window.envlight?.state().error, null, { timeout: 180000 });
  await p.goto(`${base}/?size=16`);
  await settle();
  const a = await p.evaluate(() => window.envlight.state());
  check(!a.error && /on webgl2/.test(a.status) && /not used: webgpu/i.test(a.status), `no WebGPU, auto: ${a.status.replace(/\n/g, ' ')}${a.error ? ' — error: ' + a.error : ''}`);
  await p.goto(`${base}/?size=16&backend=webgpu`);
  await settle();
  const b = await p.evaluate(() => window.envlight.state());
  check(/webgpu/i.test(b.error) && !b.result, `no WebGPU, forced: the page says "${(b.error || '').split('\n')[0]}"`);
  const good = await readFile(join(root, 'fixtures/hdri/studio.exr'));
  const key = Buffer.from('dataWindow\0box2i\0');
  const at = good.indexOf(key) + key.length + 4;
  const huge = Buffer.from(good);
  huge.writeInt32LE(1_000_000_000, at + 8);
  huge.writeInt32LE(1_000_000_000, at + 12);
  await p.evaluate(() => (document.getElementById('error').textContent = ''));
  await p.setInputFiles('#file', { name: 'huge.exr', mimeType: 'image/x-exr', buffer: huge });
  await p.waitForFunction(() => window.envlight.state().error, null, { timeout: 30000 });
  const c = (await p.evaluate(() => window.envlight.state())).error;
  check(/huge\.exr/.test(c) && /limit/i.test(c), `a file claiming 10⁹×10⁹ pixels: the page says "${c.split('\n')[0]}"`);
} finally {
  await plain.close();
  server.close();
}
console.log(failures ? `${failures} browser test(s) failed (console in web/test-output/console.log)` : 'browser tests passed');
process.exit(failures ? 1 : 0);
