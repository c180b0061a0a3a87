// Browser tests in headless Chromium (Debian's, driven by playwright-core, SwiftShader for WebGL2
// and WebGPU, Chromium's fake camera playing a still room):
//  * maps computed in the page — forced once to WebGL2 and once to WebGPU — match what `envlight
//    convolve` writes within 1e-3 (max relative error, the GPU tests' metric);
//  * a simulated scan fed frame by frame through the scan pipeline (orientations injected per
//    frame) gives `envlight capture`'s map (WebGPU, CPU, and the worker's full pipeline);
//  * the flow a person uses: scan with the (fake) camera → coverage grows → the page reloads mid-
//    scan and the kept scan resumes → stop → process → AR view → place → change the material →
//    export the capture → import it → export again, byte-equal; maps export/import likewise;
//  * the AR fallback view against a stored reference image (mean FLIP ≤ 0.05, difference image
//    kept on failure);
//  * the failures a person meets, each with its message.
// Serves web/dist, the fixtures and the CLI's output from one local server.
//
//   node tests/browser.mjs            (after `npm run build` and a release build of the CLI)
//   UPDATE_REFERENCE=1 node tests/browser.mjs    rewrites tests/reference/ar_fallback.png
import { chromium } from 'playwright-core';
import { createServer } from 'node:http';
import { readFile, mkdir, rm, writeFile, copyFile } from 'node:fs/promises';
import { existsSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { join, resolve, extname } from 'node:path';
import { writeRoomY4m } from './fakecam.mjs';
import { pyramidGlb } from './glb.mjs';
import { zipSync, unzipSync } from 'fflate';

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
execFileSync(envlight, ['capture', scanDir, '--out', join(out, 'cli_env_drift.exr'), '--coverage', join(out, 'cli_cov_drift.exr'), '--size', '128', '-q'], { stdio: 'pipe' });

const room = join(out, 'room.y4m');
await writeRoomY4m(room);
const python = process.env.FLIP_PYTHON ?? join(root, 'target/flip-venv/bin/python');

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
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu', '--ignore-gpu-blocklist', '--use-fake-device-for-media-stream', `--use-file-for-fake-video-capture=${room}`],
});
const logs = [];
const settled = (p) => p.waitForFunction(() => window.envlight?.state().result || window.envlight?.state().error, null, { timeout: 180000 });
/** Turns the injected orientation around the world's z axis (0.6 rad/s) with the camera's
 * elevation swinging ±30° about the horizon: device → world = Rz(yaw) · Rx(90° + pitch). */
const turn = (p) =>
  p.evaluate(() => {
    const m = (a, b) => [a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3], a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2], a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1], a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]];
    const t0 = performance.now();
    clearInterval(window.__turn);
    window.__turn = setInterval(() => {
      const t = (performance.now() - t0) / 1e3;
      const yaw = 0.6 * t;
      const pitch = Math.PI / 2 + 0.5 * Math.sin(0.7 * t);
      window.envlight.setOrientation(m([Math.cos(yaw / 2), 0, 0, Math.sin(yaw / 2)], [Math.cos(pitch / 2), Math.sin(pitch / 2), 0, 0]));
    }, 50);
  });
/** A fixed orientation: facing north, the camera `deg`° below the horizon (device → world = Rx(90° − deg)). */
const lookDown = (p, deg = 30) =>
  p.evaluate((deg) => {
    clearInterval(window.__turn);
    const a = ((90 - deg) * Math.PI) / 180;
    window.envlight.setOrientation([Math.cos(a / 2), Math.sin(a / 2), 0, 0]);
  }, deg);
const until = (p, f, arg, ms = 180000) => p.waitForFunction(f, arg, { timeout: ms });
try {
  const page = await browser.newPage({ viewport: { width: 960, height: 540 } });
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
  for (const backend of ['webgpu', 'cpu', 'worker']) {
    try {
      const r = await page.evaluate((o) => window.envlight.compareCaptureWithCli(o), {
        scan: '/test-output/scan', cliMap: '/test-output/cli_env.exr', cliCoverage: '/test-output/cli_cov.exr', size: 128, backend,
      });
      // The GPU may put a camera pixel within rounding of a map-pixel edge on the other side
      // (≤ 0.5 % of pixels); everywhere else ≤ 1e-3. The CPU paths run the CLI's code: no flips.
      const ok = r.backend === backend && r.covered > 1000 && r.maxSame <= 1e-3 && r.flipped <= (backend === 'webgpu' ? 0.005 : 0) * r.covered && r.rms <= 1e-3;
      check(ok, `scan replay through ${backend === 'worker' ? "the worker's full capture pipeline" : `the scan pipeline, merged on ${r.backend}`}: ${r.frames} frames in ${r.seconds.toFixed(2)} s; ${r.covered} covered pixels, ${r.covered - r.flipped} with the CLI's footprints (max rel err ${r.maxSame.toExponential(2)}${r.at ? ' at ' + r.at : ''}), ${r.flipped} differing by an edge camera pixel (max ${r.maxFlipped.toExponential(2)}); RMS rel err ${r.rms.toExponential(2)}; coverage ${(100 * r.stats.coverage).toFixed(2)}%`);
    } catch (e) {
      check(false, `capture replay on ${backend}: ${e.message.split('\n')[0]}`);
    }
  }
  // With drift correction (feature matching) in the worker vs `envlight capture` with it: the same
  // code, but wasm's libm differs in the last bits, so the solved rotations may move a camera pixel
  // across a map-pixel edge as on the GPU.
  try {
    const r = await page.evaluate((o) => window.envlight.compareCaptureWithCli(o), {
      scan: '/test-output/scan', cliMap: '/test-output/cli_env_drift.exr', cliCoverage: '/test-output/cli_cov_drift.exr', size: 128, backend: 'worker', drift: true,
    });
    const ok = r.covered > 1000 && r.maxSame <= 1e-3 && r.flipped <= 0.005 * r.covered && r.rms <= 1e-3;
    check(ok, `scan replay with drift correction in the worker vs envlight capture (drift on): ${r.frames} frames in ${r.seconds.toFixed(2)} s; ${r.covered - r.flipped} of ${r.covered} covered pixels with the CLI's footprints (max rel err ${r.maxSame.toExponential(2)}), ${r.flipped} differing (max ${r.maxFlipped.toExponential(2)}); RMS ${r.rms.toExponential(2)}`);
  } catch (e) {
    check(false, `drift replay: ${e.message.split('\n')[0]}`);
  }
  try {
    const r = await page.evaluate((o) => window.envlight.calibrateWithCli(o), { bracket: '/test-output/scan/bracket', cli: '/test-output/scan/response.json' });
    check(r.maxRel <= 1e-5, `Robertson calibration in the worker on the scan's bracket: ${r.summary} in ${r.seconds.toFixed(2)} s; inverse response vs envlight calibrate's: max relative difference ${r.maxRel.toExponential(2)} (iterations ${r.iterations.join(' vs ')})`);
  } catch (e) {
    check(false, `calibration: ${e.message.split('\n')[0]}`);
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
  // The environment itself as .exr and .hdr: what `envlight info` reads.
  for (const kind of ['exr', 'hdr']) {
    const [d] = await Promise.all([app.waitForEvent('download'), app.click(`#export-${kind}`)]);
    const f = join(out, d.suggestedFilename());
    await writeFile(f, await readFile(await d.path()));
    let info = '';
    try {
      info = execFileSync(envlight, ['info', f], { encoding: 'utf8', stdio: 'pipe' });
    } catch (e) {
      info = `FAILED: ${e.stderr}`;
    }
    check(!info.startsWith('FAILED') && /1024|512|256/.test(info), `export environment .${kind}: envlight info reads it (${info.trim().split('\n')[0]})`);
  }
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

  // Models: the bundled dragon, the user's .glb (AO baked for each), a broken .glb.
  await app.selectOption('#model', 'dragon');
  await until(app, () => window.envlight.state().model === 'dragon' || window.envlight.state().error, null, 60000);
  await app.click('#go');
  await until(app, () => /AO baked for dragon/.test(window.envlight.state().status) || window.envlight.state().error, null, 120000);
  const dragon = await app.evaluate(() => window.envlight.state());
  check(/AO baked for dragon: 5205 vertices/.test(dragon.status) && !dragon.error, `bundled dragon: ${dragon.status.split('\n').pop()}${dragon.error ? ' — error: ' + dragon.error : ''}`);
  await app.setInputFiles('#glb', { name: 'pyramid.glb', mimeType: 'model/gltf-binary', buffer: pyramidGlb() });
  await until(app, () => /pyramid\.glb: 5 vertices/.test(window.envlight.state().status) || window.envlight.state().error, null, 60000);
  const glb = await app.evaluate(() => window.envlight.state());
  check(/AO baked for pyramid\.glb/.test(glb.status) && !glb.error, `your .glb: ${glb.status}${glb.error ? ' — error: ' + glb.error : ''}`);
  // The same .glb baked by the CLI (`envlight bake-ao`, per-vertex AO: no TEXCOORD_1) loads onto it.
  await writeFile(join(out, 'pyramid.glb'), pyramidGlb());
  await writeFile(join(out, 'pyramid_scene.json'), JSON.stringify({
    environment: { map: join(root, 'fixtures/hdri/hall.exr'), size: 16 },
    camera: { width: 32, height: 24, vfov_deg: 40, position: [0, -2, 1], look_at: [0, 0, 0.2] },
    objects: [
      { name: 'pyramid', mesh: join(out, 'pyramid.glb'), y_up: true },
      { name: 'floor', shape: { kind: 'plane', size: [2, 2] }, real: true },
    ],
    ao: { samples: 64, lightmap_size: 32 },
  }));
  execFileSync(envlight, ['bake-ao', join(out, 'pyramid_scene.json'), '--out', join(out, 'pyramid_ao'), '--force', '-q'], { stdio: 'pipe' });
  const aoJson = await readFile(join(out, 'pyramid_ao/pyramid.ao.json'));
  await app.setInputFiles('#aojson', { name: 'pyramid.ao.json', mimeType: 'application/json', buffer: aoJson });
  await until(app, () => /AO of pyramid\.glb from pyramid\.ao\.json/.test(window.envlight.state().status) || window.envlight.state().error, null, 30000);
  const cliAo = await app.evaluate(() => window.envlight.state());
  check(!cliAo.error, `envlight bake-ao's pyramid.ao.json (${JSON.parse(aoJson).vertices} vertices) loads onto the same .glb: ${cliAo.status}${cliAo.error ? ' — error: ' + cliAo.error : ''}`);
  await app.setInputFiles('#aojson', { name: 'teapot.ao.json', mimeType: 'application/json', buffer: Buffer.from(JSON.stringify({ vertices: 3, ao: [1, 1, 1] })) });
  await until(app, () => window.envlight.state().error, null, 30000);
  const wrongAo = (await app.evaluate(() => window.envlight.state())).error;
  check(/teapot\.ao\.json: expected 5 AO values/.test(wrongAo), `an .ao.json for another mesh: the page says "${wrongAo}"`);
  await app.evaluate(() => (document.getElementById('error').textContent = ''));
  await app.setInputFiles('#glb', { name: 'broken.glb', mimeType: 'model/gltf-binary', buffer: Buffer.from('glTF but not really') });
  await until(app, () => window.envlight.state().error, null, 30000);
  const bg = (await app.evaluate(() => window.envlight.state())).error;
  check(/broken\.glb: not a readable glTF binary/.test(bg), `broken.glb: the page says "${bg}"`);
  await app.evaluate(() => (document.getElementById('error').textContent = ''));
  await app.selectOption('#model', 'teapot');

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

  // ---- The scan flow with Chromium's fake camera (a still room) and injected orientations.
  const camCtx = await browser.newContext({ viewport: { width: 960, height: 540 }, permissions: ['camera'] });
  const flow = await camCtx.newPage();
  flow.on('console', (m) => logs.push(m.text()));
  flow.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
  flow.on('dialog', (d) => d.accept());
  await flow.goto(`${base}/?test&sensors=inject&size=16&backend=webgl2`);
  await flow.evaluate(() => window.envlight.ready);
  await turn(flow);
  await flow.click('#scan-start');
  const cov = [];
  for (let i = 0; i < 3; i++) {
    await flow.waitForTimeout(3500);
    const st = await flow.evaluate(() => window.envlight.state());
    cov.push([st.frames, st.coverage]);
    if (st.error) break;
  }
  const st1 = await flow.evaluate(() => window.envlight.state());
  check(!st1.error && cov.every((c, i) => i === 0 || c[1] > cov[i - 1][1]) && cov[0][0] > 0, `scan with the fake camera: coverage grows ${cov.map(([f, c]) => `${(100 * c).toFixed(1)} % (${f} frames)`).join(' → ')}; ${(await flow.textContent('#coverage')).replace(/\n/g, ' — ')}${st1.error ? ' — error: ' + st1.error : ''}`);
  // A reload mid-scan (a crash, a closed tab): the frames so far are kept in IndexedDB.
  const before = st1.frames;
  await flow.reload();
  await flow.evaluate(() => window.envlight.ready);
  const kept = (await flow.evaluate(() => window.envlight.state())).kept;
  const keptFrames = Number((kept.match(/(\d+) frames/) ?? [])[1]);
  check(keptFrames >= before, `after a reload mid-scan the page offers the kept scan: "${kept}" (${before} frames before the reload)`);
  await flow.click('#kept-resume');
  await until(flow, () => /kept scan restored/.test(window.envlight.state().status) || window.envlight.state().error, null, 60000);
  const resumed = await flow.evaluate(() => window.envlight.state());
  await turn(flow);
  await flow.click('#scan-start');
  await flow.waitForTimeout(4000);
  const st2 = await flow.evaluate(() => window.envlight.state());
  check(!resumed.error && resumed.frames === keptFrames && st2.frames > resumed.frames && st2.coverage >= resumed.coverage, `resume: ${resumed.frames} frames restored (${(100 * resumed.coverage).toFixed(1)} %), scanning on: ${st2.frames} frames, ${(100 * st2.coverage).toFixed(1)} %${resumed.error ? ' — error: ' + resumed.error : ''}`);
  await flow.click('#scan-stop');
  await until(flow, () => /the scan's map/.test(window.envlight.state().status) || window.envlight.state().error);
  const processed = await flow.evaluate(() => window.envlight.state());
  check(processed.result && !processed.error && !processed.scanning, `stop → process: ${processed.status.replace(/\n/g, ' — ')}${processed.error ? ' — error: ' + processed.error : ''}`);
  await lookDown(flow);
  await flow.click('#ar');
  await until(flow, () => window.envlight.state().mode === 'ar' || window.envlight.state().error, null, 30000);
  const placed0 = (await flow.evaluate(() => window.envlight.state())).placed;
  await flow.mouse.click(700, 420);
  await flow.waitForTimeout(300);
  const arState = await flow.evaluate(() => window.envlight.state());
  check(arState.mode === 'ar' && !arState.error && placed0 && arState.placed && Math.hypot(arState.placed[0] - placed0[0], arState.placed[2] - placed0[2]) > 0.05 && Math.abs(arState.placed[1]) < 1e-6, `AR view (fallback): placed at ${placed0?.map((v) => v.toFixed(2))}, a tap moves it on the floor to ${arState.placed?.map((v) => v.toFixed(2))}${arState.error ? ' — error: ' + arState.error : ''}`);
  const shotA = await flow.evaluate(() => window.envlight.snapshot());
  await flow.evaluate(() => {
    const ks = document.getElementById('ks');
    ks.value = '1';
    ks.dispatchEvent(new Event('input'));
  });
  const shotB = await flow.evaluate(() => window.envlight.snapshot());
  await writeFile(join(out, 'flow_ar.png'), Buffer.from(shotB, 'base64'));
  check(shotA !== shotB, 'changing ks changes the AR view');
  const [dl1] = await Promise.all([flow.waitForEvent('download'), flow.click('#scan-export')]);
  const cap1 = await readFile(await dl1.path());
  await writeFile(join(out, 'envlight-capture.zip'), cap1);
  await flow.waitForTimeout(300);
  const afterExport = await flow.evaluate(() => window.envlight.state());
  check(dl1.suggestedFilename() === 'envlight-capture.zip' && cap1.includes(Buffer.from('capture.json')) && cap1.includes(Buffer.from('frames/000000.png')) && !afterExport.kept, `export capture: ${cap1.length} bytes (capture.json + ${st2.frames} PNG frames); the kept copy is cleared after export`);
  // The exported capture is what `envlight capture` reads.
  const capDir = join(out, 'exported-capture');
  await rm(capDir, { recursive: true, force: true });
  await mkdir(capDir, { recursive: true });
  for (const [name, bytes] of Object.entries(unzipSync(cap1))) {
    await mkdir(join(capDir, name, '..'), { recursive: true });
    await writeFile(join(capDir, name), bytes);
  }
  let cliOk = '';
  try {
    cliOk = execFileSync(envlight, ['capture', capDir, '--out', join(out, 'exported-capture.exr'), '--size', '64', '--no-drift', '--force'], { encoding: 'utf8', stdio: 'pipe' });
  } catch (e) {
    cliOk = `FAILED: ${e.stderr}`;
  }
  check(!cliOk.startsWith('FAILED'), `envlight capture reads the exported zip: ${cliOk.trim().split('\n').slice(-1)[0]}`);
  await flow.click('#ar-exit');
  await flow.evaluate(() => (document.getElementById('status').textContent = ''));
  await flow.setInputFiles('#import', { name: 'envlight-capture.zip', mimeType: 'application/zip', buffer: cap1 });
  await until(flow, () => /the scan's map/.test(window.envlight.state().status) || window.envlight.state().error);
  const imported = await flow.evaluate(() => window.envlight.state());
  const [dl2] = await Promise.all([flow.waitForEvent('download'), flow.click('#scan-export')]);
  const cap2 = await readFile(await dl2.path());
  check(!imported.error && Buffer.compare(cap1, cap2) === 0, `import capture → export capture round trip is byte-equal (${cap2.length} bytes)${imported.error ? ' — error: ' + imported.error : ''}`);

  // ---- The AR fallback view against a stored reference (FLIP).
  const arPage = await camCtx.newPage();
  arPage.on('console', (m) => logs.push(m.text()));
  await arPage.goto(`${base}/?test&sensors=inject&size=32&backend=cpu`);
  await arPage.evaluate(() => window.envlight.ready);
  await arPage.evaluate(() => window.envlight.compute(32));
  await lookDown(arPage, 50); // the model ~1 m ahead fills a good part of the frame
  await arPage.click('#ar');
  await until(arPage, () => window.envlight.state().mode === 'ar' || window.envlight.state().error, null, 30000);
  await arPage.waitForTimeout(1500); // the fake camera's first frames
  const shot = join(out, 'ar_fallback.png');
  await writeFile(shot, Buffer.from(await arPage.evaluate(() => window.envlight.snapshot()), 'base64'));
  const reference = join(web, 'tests/reference/ar_fallback.png');
  if (process.env.UPDATE_REFERENCE) {
    await mkdir(join(web, 'tests/reference'), { recursive: true });
    await copyFile(shot, reference);
    console.log(`note reference rewritten: ${reference}`);
  }
  if (!existsSync(reference)) check(false, `no reference image at ${reference} (UPDATE_REFERENCE=1 writes one)`);
  else {
    const diff = join(out, 'ar_fallback_flip.png');
    // Mean FLIP over the model's box (the model covers a few % of the frame: a whole-frame mean
    // would hide a missing model) and over the whole frame; both ≤ 0.05.
    const rect = await arPage.evaluate(() => window.envlight.modelRect());
    const f = JSON.parse(execFileSync(python, [join(web, 'tests/flip.py'), reference, shot, diff, rect.join(',')], { encoding: 'utf8' }));
    const good = !f.error && f.mean <= 0.05 && f.box_mean <= 0.05 && (rect[2] - rect[0]) * (rect[3] - rect[1]) > 2000;
    check(good, `AR fallback view vs the stored reference: mean FLIP ${f.box_mean?.toFixed(4)} over the model's ${rect[2] - rect[0]}×${rect[3] - rect[1]} box, ${f.mean?.toFixed(4)} over the frame (both ≤ 0.05), max ${f.max?.toFixed(3)}${f.error ? ' — ' + f.error : ''}${good ? '' : ` — difference image: ${diff}`}`);
    if (good) await rm(diff, { force: true });
    // The metric's power: the same view with kd = 0 (a black diffuse term) must be told apart.
    await arPage.evaluate(() => {
      const kd = document.getElementById('kd');
      kd.value = '0';
      kd.dispatchEvent(new Event('input'));
    });
    const wrong = join(out, 'ar_fallback_kd0.png');
    await writeFile(wrong, Buffer.from(await arPage.evaluate(() => window.envlight.snapshot()), 'base64'));
    const g = JSON.parse(execFileSync(python, [join(web, 'tests/flip.py'), reference, wrong, join(out, 'ar_fallback_kd0_flip.png'), rect.join(',')], { encoding: 'utf8' }));
    check(g.box_mean > 0.05, `negative control: kd = 0 gives mean FLIP ${g.box_mean?.toFixed(4)} over the model's box (> 0.05: the check can fail)`);
  }
  await arPage.close();

  // ---- Failures a person meets.
  // Camera permission denied (no grant in this context): a message, and the page goes on.
  const denied = await browser.newPage({ viewport: { width: 640, height: 360 } });
  await denied.goto(`${base}/?test&sensors=inject`);
  await denied.evaluate(() => window.envlight.ready);
  await denied.click('#scan-start');
  await until(denied, () => window.envlight.state().error, null, 30000);
  const de = (await denied.evaluate(() => window.envlight.state())).error;
  check(/Camera permission was denied/.test(de), `camera permission denied: "${de}"`);
  await denied.close();
  // No orientation sensor (headless Chromium has none): a message, the camera is released.
  const nosensor = await camCtx.newPage();
  await nosensor.goto(`${base}/?test`);
  await nosensor.evaluate(() => window.envlight.ready);
  await nosensor.click('#scan-start');
  await until(nosensor, () => window.envlight.state().error, null, 30000);
  const ne = await nosensor.evaluate(() => window.envlight.state());
  check(/No orientation sensor/.test(ne.error) && !ne.scanning, `no orientation sensor: "${ne.error.slice(0, 160)}…"`);
  await nosensor.close();
  // No float render targets and no WebGPU (an iOS-like browser): auto says why and computes on the CPU worker.
  const nofloat = await browser.newPage({ viewport: { width: 640, height: 360 } });
  await nofloat.addInitScript(() => {
    const get = WebGL2RenderingContext.prototype.getExtension;
    WebGL2RenderingContext.prototype.getExtension = function (name) {
      return name === 'EXT_color_buffer_float' || name === 'EXT_float_blend' ? null : get.call(this, name);
    };
    Object.defineProperty(Navigator.prototype, 'gpu', { get: () => undefined });
  });
  await nofloat.goto(`${base}/?size=16`);
  await settled(nofloat);
  const nf = await nofloat.evaluate(() => window.envlight.state());
  check(nf.result && /on cpu/.test(nf.status) && /no float render targets/.test(nf.status), `no float render targets: ${nf.status.replace(/\n/g, ' — ')}${nf.error ? ' — error: ' + nf.error : ''}`);
  await nofloat.close();
  // A lost GPU context: a message, then the view comes back with the same maps.
  const lost = await browser.newPage({ viewport: { width: 960, height: 540 } });
  await lost.goto(`${base}/?size=16`);
  await settled(lost);
  await lost.evaluate(() => window.envlight.loseContext(1500));
  await until(lost, () => /GPU context was lost/.test(window.envlight.state().error), null, 10000);
  const le = (await lost.evaluate(() => window.envlight.state())).error;
  await until(lost, () => /restored/.test(window.envlight.state().status), null, 20000);
  const litAgain = await lost.evaluate(async () => {
    await new Promise((r) => setTimeout(r, 300));
    const d = atob(await window.envlight.snapshot());
    return d.length;
  });
  check(/GPU context was lost/.test(le) && litAgain > 10000, `lost GPU context: "${le.slice(0, 110)}…", then "${(await lost.evaluate(() => window.envlight.state())).status}"`);
  await lost.close();
  // Low memory: 9 maps of 2048² are refused before allocating; a smaller size works after.
  const lowmem = await browser.newPage({ viewport: { width: 640, height: 360 } });
  await lowmem.goto(`${base}/?size=2048&shininess=1,2,4,8,16,32,64,128`);
  await settled(lowmem);
  const lm = await lowmem.evaluate(() => window.envlight.state());
  await lowmem.selectOption('#size', '32');
  await lowmem.fill('#shininess', '10,60');
  await lowmem.click('#go');
  await until(lowmem, () => /maps 32²/.test(window.envlight.state().status), null, 120000);
  check(/not enough memory/.test(lm.error) && !lm.result, `low memory: "${lm.error}"; then 32² maps compute`);
  // Corrupt capture zips.
  const capZip = (files) => {
    const entries = Object.fromEntries(Object.entries(files).map(([k, v]) => [k, Buffer.from(v)]));
    return Buffer.from(zipSync(entries));
  };
  for (const [name, zip, want] of [
    ['badjson.zip', capZip({ 'capture.json': '{ not json' }), /badjson\.zip: capture\.json is not valid JSON/],
    ['noframes.zip', capZip({ 'capture.json': (await readFile(join(scanDir, 'capture.json'), 'utf8')), 'response.json': await readFile(join(scanDir, 'response.json'), 'utf8') }), /noframes\.zip: capture\.json lists frames\/000000\.png, which is not in the zip/],
  ]) {
    await lowmem.evaluate(() => (document.getElementById('error').textContent = ''));
    await lowmem.setInputFiles('#import', { name, mimeType: 'application/zip', buffer: zip });
    await until(lowmem, () => window.envlight.state().error, null, 30000);
    const e = (await lowmem.evaluate(() => window.envlight.state())).error;
    check(want.test(e), `${name}: the page says "${e.split('\n')[0]}"`);
  }
  await lowmem.close();
  await camCtx.close();
} finally {
  await writeFile(join(out, 'console.log'), logs.join('\n'));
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
