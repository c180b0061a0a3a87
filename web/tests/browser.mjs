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
//  * the phone-first interface at phone and desktop viewports (390×844 @3, 412×915 @2.625, 844×390
//    landscape, 1280×800 @1 and @2): the canvas fills the viewport at every devicePixelRatio, the
//    model lies in the free part of the screen, no control covers the AR view's central half, the
//    status line is on screen; screenshots against stored references (FLIP), with negative controls;
//  * one job at a time: a long compute, then another map imported: the maps shown and exported are
//    the new map's; Cancel keeps the maps in use;
//  * the CPU fast method split over several workers equals one worker's bit for bit (maps and
//    maps.json), and Cancel stops every worker of the job (tests/split_checks.mjs);
//  * the fast method on WebGPU and WebGL2 in the GPU worker agrees with the CPU worker's within 2T,
//    maps.json says which lobes the GPU summed, its progress moves during the CPU stages, Cancel
//    stops it (ONLY=gpufast).
// The app is served by web/serve.sh (`vite preview`, what `./run.sh web` runs); the fixtures and the
// CLI's output by a local server of this script (CORS).
//
//   node tests/browser.mjs            (after `npm run build` and a release build of the CLI)
//   UPDATE_REFERENCE=1 node tests/browser.mjs    rewrites the images in tests/reference/
//   ONLY=ui|live|ao|split|gpufast node tests/browser.mjs       just that part
//   ENVLIGHT_WEB_FULL=1 node tests/browser.mjs   also the printed-only live map sizes (64², the scan's full size; ~50 s)
// Each phase's wall time is printed as it ends and as a table at the exit.
import { chromium } from 'playwright-core';
import { createServer } from 'node:http';
import { readFile, mkdir, rm, writeFile, copyFile } from 'node:fs/promises';
import { existsSync } from 'node:fs';
import { execFileSync, spawn } from 'node:child_process';
import { createHash } from 'node:crypto';
import { join, resolve, extname } from 'node:path';
import { writeRoomY4m } from './fakecam.mjs';
import { pyramidGlb } from './glb.mjs';
import { phoneTests, screenFacts } from './phone.mjs';
import { splitChecks } from './split_checks.mjs';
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
// Wall time per phase, printed as each ends and as a table at the exit (where the suite's time goes).
const phases = [];
let phaseStart = performance.now();
function phase(name) {
  const now = performance.now();
  phases.push([name, (now - phaseStart) / 1e3]);
  console.log(`time ${name}: ${((now - phaseStart) / 1e3).toFixed(1)} s`);
  phaseStart = now;
}
process.on('exit', () => {
  if (!phases.length) return;
  const total = phases.reduce((a, [, t]) => a + t, 0);
  console.log(`== browser tests, time per phase\n${phases.map(([n, t]) => `${t.toFixed(1).padStart(7)} s  ${n}`).join('\n')}\n${total.toFixed(1).padStart(7)} s  total`);
});

await rm(out, { recursive: true, force: true });
await mkdir(out, { recursive: true });
// The reference: the CLI on a 64² angular version of a bundled HDRI.
const input = join(out, 'hall64.exr');
const shininess = [4, 32, 256];
execFileSync(envlight, ['convert', join(root, 'fixtures/hdri/hall.exr'), '--layout', 'angular', '--size', '64', '--out', input], { stdio: 'pipe' });
execFileSync(envlight, ['convolve', input, '--size', '32', '--shininess', shininess.join(','), '--backend', 'cpu', '--out', join(out, 'cli'), '-q'], { stdio: 'pipe' });

// A simulated scan (lossless frames), calibrated, merged by the CLI without drift correction (not
// needed by ONLY=ui, live or ao).
const scanDir = join(out, 'scan');
if (!['ui', 'live', 'ao'].includes(process.env.ONLY ?? '')) {
  execFileSync(envlight, ['simulate-scan', join(root, 'fixtures/hdri/hall.exr'), '--out', scanDir, '--width', '320', '--height', '240', '--duration', '13', '--fps', '4', '--frames', 'png', '--drift-deg', '0'], { stdio: 'pipe' });
  execFileSync(envlight, ['calibrate', join(scanDir, 'bracket'), '--out', join(scanDir, 'response.json')], { stdio: 'pipe' });
  execFileSync(envlight, ['capture', scanDir, '--out', join(out, 'cli_env.exr'), '--coverage', join(out, 'cli_cov.exr'), '--no-drift', '--size', '128', '-q'], { stdio: 'pipe' });
  execFileSync(envlight, ['capture', scanDir, '--out', join(out, 'cli_env_drift.exr'), '--coverage', join(out, 'cli_cov_drift.exr'), '--size', '128', '-q'], { stdio: 'pipe' });
}

phase('fixtures by the CLI (convert, convolve, simulate-scan, calibrate, capture)');
const room = join(out, 'room.y4m');
await writeRoomY4m(room);
const python = process.env.FLIP_PYTHON ?? join(root, 'target/flip-venv/bin/python');

// The fixtures and the CLI's output (another origin than the app: CORS).
const types = { '.exr': 'image/x-exr', '.json': 'application/json', '.png': 'image/png' };
const server = createServer(async (req, res) => {
  const url = new URL(req.url, 'http://x');
  const p = decodeURIComponent(url.pathname);
  const file = p.startsWith('/test-output/') ? join(out, p.slice('/test-output/'.length)) : '';
  if (!file.startsWith(out) || !existsSync(file)) {
    res.writeHead(404, { 'access-control-allow-origin': '*' }).end();
    return;
  }
  res.writeHead(200, { 'content-type': types[extname(file)] ?? 'application/octet-stream', 'access-control-allow-origin': '*' });
  res.end(await readFile(file));
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const fx = `http://127.0.0.1:${server.address().port}`;
// The app: web/serve.sh on a free port (vite preview, as `./run.sh web`).
const port = await new Promise((r) => {
  const s = createServer().listen(0, '127.0.0.1', () => {
    const p = s.address().port;
    s.close(() => r(p));
  });
});
const preview = spawn('bash', [join(web, 'serve.sh'), String(port), '127.0.0.1'], { stdio: ['ignore', 'pipe', 'pipe'], detached: true });
let previewLog = '';
preview.stdout.on('data', (d) => (previewLog += d));
preview.stderr.on('data', (d) => (previewLog += d));
const base = `http://127.0.0.1:${port}`;
for (let i = 0; ; i++) {
  try {
    if ((await fetch(`${base}/`)).ok) break;
  } catch {}
  if (i > 300 || preview.exitCode !== null) throw new Error(`web/serve.sh did not start: ${previewLog}`);
  await new Promise((r) => setTimeout(r, 100));
}
const stopPreview = () => {
  try {
    process.kill(-preview.pid);
  } catch {}
};
process.on('exit', stopPreview);
for (const sig of ['SIGINT', 'SIGTERM']) process.on(sig, () => process.exit(130));

const browser = await chromium.launch({
  executablePath: chromiumPath,
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu', '--ignore-gpu-blocklist', '--use-fake-device-for-media-stream', `--use-file-for-fake-video-capture=${room}`],
});
phase('servers + browser launch');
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
/** The AR view has drawn the fake camera's image (its first frames received, two frames drawn
 * since; the camera repeats one still image): what a fixed 1.5 s wait stood for. */
const cameraShown = async (p) => {
  await until(p, () => window.envlight.state().cameraFrames >= 3, null, 30000);
  await p.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
};
/** Opens Settings, runs `f`, closes Settings if it is still open: how a person reaches the expert controls. */
async function inSettings(p, f) {
  await p.click('#settings-open');
  await p.waitForSelector('#settings[open]');
  await f();
  if (await p.evaluate(() => document.getElementById('settings').open)) await p.click('#settings-close');
}
/** Sets slider `id` (kd, ks) from the material controls, opening them if needed. */
async function slide(p, id, v) {
  if (!(await p.isVisible('#material'))) await p.click('#material-open');
  await p.fill(`#${id}`, String(v));
  await p.click('#material-close');
}
/** Dismisses the error toast if one shows. */
async function dismiss(p) {
  if (await p.isVisible('#toast')) await p.click('#error-close');
}
/** Maps of the chosen size (not the quick first set) or an error. */
const fullMaps = (p, ms = 180000) => until(p, () => (window.envlight?.state().maps && !window.envlight.state().maps.quick && !window.envlight.state().job && !window.envlight.state().lightsPending) || window.envlight?.state().error, null, ms);
/** An init script: records the first screen's splash (its running step, bar and visibility) from
 * the parsed page on, every 20 ms until it is hidden, into window.__splash. */
function splashRecorder() {
  const seen = (window.__splash = []);
  const poll = () => {
    const s = document.getElementById('splash');
    if (s) {
      const now = s.querySelector('li.now')?.textContent ?? '';
      const v = document.getElementById('splash-progress')?.value ?? -1;
      const vis = !s.hidden && s.getClientRects().length > 0;
      const last = seen.at(-1);
      if (!last || last.now !== now || last.v !== v || last.vis !== vis) seen.push({ t: performance.now(), now, v, vis });
    }
    if (s && !s.hidden) setTimeout(poll, 20);
  };
  document.addEventListener('readystatechange', poll, { once: true });
}
/** The maps zip through the toolbar's Export sheet (its developer entry; the sheet closes). */
async function exportMapsZip(p) {
  await p.click('#ar-export');
  await p.waitForSelector('#exports[open]');
  const [dl] = await Promise.all([p.waitForEvent('download'), p.click('#x-maps')]);
  return dl;
}
/** The phone-first interface and the one-job rule (ONLY=ui runs just these). */
async function uiTests() {
  // ---- The phone-first interface at phone and desktop viewports.
  // Screenshots (the page as a person sees it, rendered at the device's pixel ratio, saved at CSS
  // pixels to keep FLIP at a second a screen) against stored references: mean FLIP ≤ 0.05 over the model's box and over the whole screen. The page is
  // deterministic here (same maps, fake camera still, no timings on screen): repeated runs give
  // 0.000; the negative controls (the canvas laid out at twice the viewport, the old defect; a
  // black diffuse term) give ≥ 0.1, so 0.05 separates noise from a real change with margin both ways.
  const FLIP_MAX = 0.05;
  const flipCompare = (name, shot, box, negative = false) => {
    const reference = join(web, 'tests/reference', `${name}.png`);
    if (process.env.UPDATE_REFERENCE && !negative) {
      execFileSync('cp', [shot, reference]);
      console.log(`note reference rewritten: ${reference}`);
    }
    if (!existsSync(reference)) return { error: `no reference image at ${reference} (UPDATE_REFERENCE=1 writes one)` };
    const diff = negative ? '-' : shot.replace(/\.png$/, '_flip.png'); // a negative control's difference image is not needed
    const f = JSON.parse(execFileSync(python, [join(web, 'tests/flip.py'), reference, shot, diff, box.map(Math.round).join(','), String(FLIP_MAX)], { encoding: 'utf8' }));
    return { ...f, diff };
  };
  /** Layout facts in CSS pixels: the canvas box and buffer, the model's box, the free band between
   * the status line and the dock, and the visible controls that reach into the central half. */
  const layout = (p) =>
    p.evaluate(() => {
      const W = innerWidth;
      const H = innerHeight;
      const c = document.getElementById('view');
      const r = c.getBoundingClientRect();
      const rect = (e) => e.getBoundingClientRect();
      const shown = (e) => e.getClientRects().length > 0 && getComputedStyle(e).visibility !== 'hidden';
      const status = rect(document.getElementById('statusline'));
      const dock = [...document.getElementById('dock').children].filter(shown).map((e) => rect(e).top);
      const centre = [W / 4, H / 4, (3 * W) / 4, (3 * H) / 4];
      const covering = [...document.querySelectorAll('button, select, input, output, .panel, [role=toolbar]')]
        .filter((e) => shown(e) && !e.closest('dialog'))
        .filter((e) => {
          const b = rect(e);
          return b.right > centre[0] && b.left < centre[2] && b.bottom > centre[1] && b.top < centre[3];
        })
        .map((e) => e.id || e.className || e.tagName);
      return { W, H, dpr: devicePixelRatio, canvas: [r.left, r.top, r.width, r.height], buffer: [c.width, c.height], model: window.envlight.modelBox(), status: [status.left, status.top, status.right, status.bottom], free: [status.bottom, Math.min(H, ...dock)], covering };
    });
  /** What a phone user meets on a screen (CSS px): visible controls under 44×44 (a checkbox counts
   * by its label's box, which takes the tap), controls or panels outside the safe area (insets
   * `safe` = [top, right, bottom, left] set through the page's --safe-* properties, as a notched
   * phone's env(safe-area-inset-*) would give them), and buttons over the picture whose text is
   * below 4.5:1 against their own backing over either a white or a black picture (WCAG AA). */
  const phoneFacts = (p, safe = [0, 0, 0, 0]) =>
    p.evaluate((safe) => {
      const root = document.documentElement.style;
      ['t', 'r', 'b', 'l'].forEach((k, i) => root.setProperty(`--safe-${k}`, `${safe[i]}px`));
      dispatchEvent(new Event('resize'));
      const W = innerWidth;
      const H = innerHeight;
      const shown = (e) => e.getClientRects().length > 0 && getComputedStyle(e).visibility !== 'hidden';
      const name = (e) => e.id || e.dataset.preset || e.dataset.hdri || e.textContent.trim().slice(0, 24) || e.tagName;
      const dialog = document.getElementById('settings');
      const controls = [...document.querySelectorAll('button, select, input, .file')].filter((e) => shown(e) && !(e.tagName === 'INPUT' && e.closest('.file')) && (!e.closest('dialog') || e.closest('dialog').open));
      const small = controls
        .map((e) => [e, (e.type === 'checkbox' || e.type === 'radio') && e.closest('label') ? e.closest('label') : e])
        .map(([e, t]) => [name(e), Math.round(t.getBoundingClientRect().width), Math.round(t.getBoundingClientRect().height)])
        .filter(([, w, h]) => w < 44 || h < 44);
      const outside = [...controls.filter((e) => !e.closest('dialog')), ...[...document.querySelectorAll('.panel')].filter(shown)]
        .filter((e) => {
          const b = e.getBoundingClientRect();
          return b.top < safe[0] - 0.5 || b.right > W - safe[1] + 0.5 || b.bottom > H - safe[2] + 0.5 || b.left < safe[3] - 0.5;
        })
        .map(name);
      const rgba = (c) => (c.match(/[\d.]+/g) ?? ['0', '0', '0', '0']).map(Number).concat([1]).slice(0, 4);
      const lum = ([r, g, b]) => [r, g, b].map((v) => (v /= 255) <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4).reduce((a, v, i) => a + v * [0.2126, 0.7152, 0.0722][i], 0);
      const ratio = (a, b) => (Math.max(lum(a), lum(b)) + 0.05) / (Math.min(lum(a), lum(b)) + 0.05);
      const over = (c, under) => c.slice(0, 3).map((v, i) => c[3] * v + (1 - c[3]) * under[i]);
      const lowContrast = controls
        .filter((e) => e.tagName === 'BUTTON' && !e.closest('.panel, dialog'))
        .map((e) => {
          const cs = getComputedStyle(e);
          const bg = rgba(cs.backgroundColor);
          const fg = rgba(cs.color);
          const op = Number(cs.opacity);
          return [name(e), Math.min(...[[255, 255, 255], [0, 0, 0]].map((u) => { const b = over(bg, u); return ratio(over([...fg.slice(0, 3), fg[3] * op], b), b); }))];
        })
        .filter(([, r]) => r < 4.5)
        .map(([n, r]) => `${n} ${r.toFixed(1)}:1`);
      // Controls that lie over one another (one hides part of the other from a finger).
      const boxes = controls.filter((e) => !e.closest('dialog')).map((e) => [name(e), e.getBoundingClientRect()]);
      const overlapping = [];
      for (let i = 0; i < boxes.length; i++)
        for (let j = i + 1; j < boxes.length; j++) {
          const [a, b] = [boxes[i][1], boxes[j][1]];
          if (Math.min(a.right, b.right) - Math.max(a.left, b.left) > 0.5 && Math.min(a.bottom, b.bottom) - Math.max(a.top, b.top) > 0.5) overlapping.push(`${boxes[i][0]}/${boxes[j][0]}`);
        }
      ['t', 'r', 'b', 'l'].forEach((k) => root.removeProperty(`--safe-${k}`));
      dispatchEvent(new Event('resize'));
      return { small, outside, lowContrast, overlapping, line: document.getElementById('status').textContent };
    }, safe);
  /** A notched phone's insets, [top, right, bottom, left] CSS px: portrait (iPhone 14: 47 at the top, the home bar 34) and landscape (the notch at the side). */
  const notch = (v) => (v.width > v.height ? [0, 47, 21, 47] : [47, 0, 34, 0]);
  const near = (a, b, tol = 0.51) => Math.abs(a - b) <= tol;
  const canvasOk = (g) => near(g.canvas[0], 0) && near(g.canvas[1], 0) && near(g.canvas[2], g.W) && near(g.canvas[3], g.H) && Math.abs(g.buffer[0] - g.W * Math.min(g.dpr, 2)) <= 1 && Math.abs(g.buffer[1] - g.H * Math.min(g.dpr, 2)) <= 1;
  const inFree = (g) => g.model[0] >= -0.5 && g.model[2] <= g.W + 0.5 && g.model[1] >= g.free[0] - 0.5 && g.model[3] <= g.free[1] + 0.5;
  const statusOk = (g) => g.status[0] >= 0 && g.status[1] >= 0 && g.status[2] <= g.W && g.status[3] <= g.H;
  const fmt = (v) => v.map((x) => Math.round(x)).join(',');
  const viewports = [
    ['phone_390x844_dpr3', { width: 390, height: 844 }, 3, true],
    ['phone_412x915_dpr2.625', { width: 412, height: 915 }, 2.625, true],
    ['phone_844x390_landscape', { width: 844, height: 390 }, 3, true],
    ['desktop_1280x800_dpr1', { width: 1280, height: 800 }, 1, false],
    ['desktop_1280x800_dpr2', { width: 1280, height: 800 }, 2, false],
  ];
  const firstLit = [];
  for (const [name, viewport, dpr, mobile] of viewports) {
    const ctx = await browser.newContext({ viewport, deviceScaleFactor: dpr, isMobile: mobile, hasTouch: mobile, permissions: ['camera'] });
    // The first screen (first viewport only): the splash's steps as they change, from the parsed page on.
    if (name === viewports[0][0]) await ctx.addInitScript(splashRecorder);
    const p = await ctx.newPage();
    p.on('pageerror', (e) => logs.push(`${name} pageerror: ${e.message}`));
    try {
      await p.goto(`${base}/?sensors=inject&size=16&backend=cpu`);
      await fullMaps(p);
      const s0 = await p.evaluate(() => window.envlight.state());
      if (name === viewports[0][0]) {
        // The paint bound: a cold browser's first frame here came 1.7–1.8 s after navigation at load 7–8
        // whatever the page (its markup parsed by 0.17 s), a warm one's 0.26–0.53 s; 2.5 s leaves margin.
        const sp = await p.evaluate(() => ({ seen: window.__splash, fcp: performance.getEntriesByName('first-contentful-paint')[0]?.startTime ?? NaN, dcl: performance.getEntriesByType('navigation')[0]?.domContentLoadedEventEnd ?? NaN, title: document.getElementById('splash-title')?.textContent, hidden: document.getElementById('splash')?.hidden }));
        const seen = sp.seen ?? [];
        const steps = [...new Set(seen.filter((x) => x.vis).map((x) => x.now.replace(/: [\d.]+( of [\d.]+)? MB$/, '')))];
        const rising = seen.every((x, i) => i === 0 || x.v >= seen[i - 1].v - 1e-9);
        check(seen[0]?.vis && /Starting the app/.test(seen[0].now) && sp.title === 'envlight' && steps.length >= 4 && rising && sp.hidden && sp.fcp <= 2500,
          `${name} first screen: first contentful paint ${sp.fcp.toFixed(0)} ms after navigation (≤ 2500 asserted; the page parsed at ${sp.dcl.toFixed(0)} ms) with the app's title "${sp.title}", what it does and the load's steps: ${steps.map((t) => `"${t}"`).join(' → ')} (bar ${seen.map((x) => x.v.toFixed(2)).filter((v, i, a) => v !== a[i - 1]).join(' → ')}, never going back: ${rising}); hidden once the model is lit (${(s0.timing.firstLit / 1e3).toFixed(1)} s): ${sp.hidden}`);
      }
      firstLit.push(`${name} ${(s0.timing.firstLit / 1e3).toFixed(1)} s`);
      await p.waitForTimeout(200);
      const home = await layout(p);
      const homeShot = join(out, `ui_${name}_home.png`);
      await p.screenshot({ path: homeShot, scale: 'css' });
      const fh = flipCompare(`ui_${name}_home`, homeShot, home.model);
      check(!s0.error && canvasOk(home) && inFree(home) && statusOk(home) && !fh.error && fh.mean <= FLIP_MAX && fh.box_mean <= FLIP_MAX,
        `${name} start screen: canvas ${fmt(home.canvas)} CSS px for a ${home.W}×${home.H} viewport, buffer ${home.buffer.join('×')}; model box ${fmt(home.model)} inside the free band y ${fmt(home.free)}; status line ${fmt(home.status)}; FLIP vs reference ${fh.mean?.toFixed(4)} (screen), ${fh.box_mean?.toFixed(4)} (model)${fh.error ? ' — ' + fh.error : ''}; "${s0.line}"${s0.error ? ' — error: ' + s0.error : ''}`);
      if (mobile) {
        // What a phone user meets on the start screen, its sample rooms, the material sheet and
        // the settings sheet: tap targets, the notch and home bar, readable buttons, plain words
        // on the status line (sizes, exponents, file names and back ends are in Details).
        const facts = [['start screen', await phoneFacts(p, notch(viewport))]];
        await p.click('#samples-open');
        facts.push(['sample rooms', await phoneFacts(p, notch(viewport))]);
        await p.click('#samples-open');
        await p.click('#material-open');
        facts.push(['material', await phoneFacts(p, notch(viewport))]);
        await p.click('#material-close');
        await p.click('#settings-open');
        await p.waitForSelector('#settings[open]');
        facts.push(['settings', await phoneFacts(p, notch(viewport))]);
        await p.click('#settings-close');
        // The toolbar's Export: a sheet of choices in plain words (what each file is for).
        await p.click('#ar-export');
        await p.waitForSelector('#exports[open]');
        facts.push(['export sheet', await phoneFacts(p, notch(viewport))]);
        const sheet = await p.evaluate(() => [...document.querySelectorAll('#exports .choices button')].filter((b) => !b.hidden).map((b) => b.textContent));
        await p.click('#exports-close');
        check(sheet.some((t) => /game engine/.test(t) && /KTX2/.test(t)) && sheet.some((t) => /HDR image/.test(t)) && sheet.some((t) => /^For developers/.test(t) && /maps\.json/.test(t)) && !(await p.evaluate(() => document.getElementById('exports').open)),
          `${name}: the toolbar's Export opens a sheet that says what each export is for: ${sheet.map((t) => `"${t.slice(0, 40)}…"`).join(', ')}; ✕ closes it`);
        const jargon = /²|\bs = \d|\.exr|\bAO\b|cpu|webgl|webgpu|maps/i;
        const bad = facts.filter(([, f]) => f.small.length || f.outside.length || f.lowContrast.length || f.overlapping.length);
        check(!bad.length && !jargon.test(facts[0][1].line),
          `${name} for a phone user (notch insets ${notch(viewport).join('/')} px): ${bad.length ? bad.map(([w, f]) => `${w}: under 44×44 ${JSON.stringify(f.small)}, outside the safe area ${JSON.stringify(f.outside)}, buttons below 4.5:1 ${JSON.stringify(f.lowContrast)}, overlapping ${JSON.stringify(f.overlapping)}`).join('; ') : 'every control ≥ 44×44 CSS px, inside the safe area, none over another, buttons over the picture ≥ 4.5:1'} on ${facts.map(([w]) => w).join(', ')}; status line "${facts[0][1].line.replace(/\n/g, ' / ')}"${jargon.test(facts[0][1].line) ? ' has jargon' : ' in plain words'}`);
      }
      if (name === viewports[0][0]) {
        // Negative control: the canvas laid out at twice the viewport (the old defect at dpr ≥ 2).
        await p.evaluate(() => {
          const c = document.getElementById('view');
          c.style.width = `${2 * innerWidth}px`;
          c.style.height = `${2 * innerHeight}px`;
        });
        await p.waitForTimeout(200);
        const bad = await layout(p);
        const badShot = join(out, `ui_${name}_home_doubled.png`);
        await p.screenshot({ path: badShot, scale: 'css' });
        const fb = flipCompare(`ui_${name}_home`, badShot, home.model, true);
        check(!canvasOk(bad) && fb.mean > FLIP_MAX, `negative control: a canvas laid out at twice the viewport fails the box check (${fmt(bad.canvas)}) and gives FLIP ${fb.mean?.toFixed(4)} (> ${FLIP_MAX})`);
        await p.evaluate(() => dispatchEvent(new Event('resize')));
      }
      // The AR view (fallback: fake camera, injected orientation), entered from the start screen.
      await lookDown(p, 50);
      await p.click('#ar');
      await until(p, () => window.envlight.state().mode === 'ar' || window.envlight.state().error, null, 30000);
      await cameraShown(p);
      const ar = await layout(p);
      await p.click('#material-open');
      const arMat = await layout(p);
      await p.click('#material-close');
      const arShot = join(out, `ui_${name}_ar.png`);
      await p.screenshot({ path: arShot, scale: 'css' });
      const fa = flipCompare(`ui_${name}_ar`, arShot, ar.model);
      const arInside = ar.model[0] >= 0 && ar.model[2] <= ar.W && ar.model[1] >= ar.free[0] && ar.model[3] <= ar.free[1];
      check(canvasOk(ar) && arInside && statusOk(ar) && ar.covering.length === 0 && arMat.covering.length === 0 && !fa.error && fa.mean <= FLIP_MAX && fa.box_mean <= FLIP_MAX,
        `${name} AR view: canvas ${fmt(ar.canvas)}, model box ${fmt(ar.model)} inside y ${fmt(ar.free)}; controls over the central half: ${ar.covering.length ? ar.covering.join(' ') : 'none'} (material open: ${arMat.covering.length ? arMat.covering.join(' ') : 'none'}); FLIP ${fa.mean?.toFixed(4)} (screen), ${fa.box_mean?.toFixed(4)} (model)${fa.error ? ' — ' + fa.error : ''}`);
      if (mobile && viewport.width > viewport.height) {
        // The scan screen on a landscape phone: the coverage circle and its text stay out of the
        // camera's central half (where the person aims), the status line on screen.
        await p.click('#ar-exit');
        await p.click('#scan-start');
        await until(p, () => /Model lit/.test(document.getElementById('coverage').textContent) || window.envlight.state().error, null, 60000);
        const sc = await p.evaluate(() => {
          const W = innerWidth;
          const H = innerHeight;
          const hit = (e) => {
            const b = e.getBoundingClientRect();
            return b.right > W / 4 && b.left < (3 * W) / 4 && b.bottom > H / 4 && b.top < (3 * H) / 4;
          };
          const s = document.getElementById('statusline').getBoundingClientRect();
          const cov = document.getElementById('coverage').getBoundingClientRect();
          return { covering: [...document.querySelectorAll('#scanui > *, #statusline, #dock > *')].filter((e) => e.getClientRects().length && hit(e)).map((e) => e.id), status: [s.left, s.top, s.right, s.bottom], coverage: [cov.left, cov.top, cov.right, cov.bottom], error: window.envlight.state().error };
        });
        check(!sc.error && sc.covering.length === 0 && sc.status[0] >= 0 && sc.status[1] >= 0 && sc.status[2] <= viewport.width && sc.status[3] <= viewport.height,
          `${name} scan screen: over the camera's central half: ${sc.covering.length ? sc.covering.join(' ') : 'nothing'} (coverage text ${fmt(sc.coverage)}); status line ${fmt(sc.status)}${sc.error ? ' — error: ' + sc.error : ''}`);
        // ✕ on the scan screen puts the scan aside without processing it: the start screen again,
        // the camera off, the frames kept (Resume / Export / Discard).
        await p.click('#ar-exit');
        await until(p, () => (!window.envlight.state().scanning && window.envlight.state().kept) || window.envlight.state().error, null, 30000);
        const left = await p.evaluate(() => ({ s: window.envlight.state(), actions: !document.getElementById('actions').hidden, camera: getComputedStyle(document.getElementById('camera')).display, exit: !document.getElementById('ar-exit').hidden }));
        check(!left.s.error && /kept/.test(left.s.kept) && left.actions && left.camera === 'none' && !left.exit && /put aside/.test(left.s.line) && !left.s.job,
          `${name}: ✕ on the scan screen leaves it without processing: "${left.s.line}"; the start screen offers "${left.s.kept}"; camera ${left.camera}`);
      }
      if (name === viewports[0][0]) {
        await slide(p, 'kd', 0);
        const kdShot = join(out, `ui_${name}_ar_kd0.png`);
        await p.screenshot({ path: kdShot, scale: 'css' });
        const fk = flipCompare(`ui_${name}_ar`, kdShot, ar.model, true);
        check(fk.box_mean > FLIP_MAX, `negative control: kd = 0 in the AR view gives FLIP ${fk.box_mean?.toFixed(4)} over the model (> ${FLIP_MAX})`);
      }
    } catch (e) {
      check(false, `${name}: ${e.message.split('\n')[0]}`);
    }
    await ctx.close();
    phase(`ui: ${name}`);
  }
  console.log(`note first lit model (16² maps on the CPU worker, from navigation): ${firstLit.join('; ')}`);
  // ---- A new phone user's frictions at 320 and 390 px, dpr 2 and 3 (tests/phone.mjs).
  await phoneTests({ browser, base, check, out });
  phase('ui: phone 320/390 px at dpr 2 and 3 (targets, cut text, words, coverage check)');

  // ---- One job at a time: a long compute, then another map: the new map's maps are shown and
  // exported; Cancel keeps the maps in use.
  const hallBytes = await readFile(join(root, 'fixtures/hdri/hall.exr'));
  const hallSha = createHash('sha256').update(hallBytes).digest('hex');
  execFileSync(envlight, ['convolve', join(root, 'fixtures/hdri/hall.exr'), '--size', '32', '--shininess', '10,60,300', '--backend', 'cpu', '--out', join(out, 'cli_hall32'), '-q'], { stdio: 'pipe' });
  const race = await browser.newPage({ viewport: { width: 412, height: 915 } });
  race.on('pageerror', (e) => logs.push(`race pageerror: ${e.message}`));
  try {
    await race.goto(`${base}/?size=128&backend=cpu&method=exact`); // exact: the 128² job must outlast the import
    await until(race, () => (window.envlight?.state().maps && window.envlight.state().job) || window.envlight?.state().error, null, 60000);
    const r0 = await race.evaluate(() => window.envlight.state());
    await inSettings(race, async () => {
      await race.selectOption('#size', '32');
      await race.setInputFiles('#file', { name: 'room.exr', mimeType: 'image/x-exr', buffer: hallBytes });
    });
    await fullMaps(race);
    const landed = performance.now();
    const dl = await exportMapsZip(race);
    const exported = await readFile(await dl.path());
    const cmp = await race.evaluate((o) => window.envlight.compareZipWithCli(o), { zip: exported.toString('base64'), cli: `${fx}/test-output/cli_hall32` });
    await race.waitForTimeout(Math.max(0, 5000 - (performance.now() - landed))); // the cancelled 128² job must not land afterwards
    const r1 = await race.evaluate(() => ({ s: window.envlight.state(), menu: document.getElementById('hdri').selectedOptions[0]?.text }));
    check(r0.maps?.quick && /venice/.test(r0.job) && r1.s.maps?.file === 'room.exr' && r1.s.maps?.sha256 === hallSha && r1.s.maps?.size === 32 && !r1.s.job && /cancelled: Lighting the model with venice\.exr \(128² maps\)/.test(r1.s.status) && r1.menu === 'room.exr' &&
      cmp.environment?.file === 'room.exr' && cmp.environment?.sha256 === hallSha && cmp.maxRel <= 1e-3,
      `a 128² compute of venice.exr running ("${r0.job}"), then room.exr imported: the model shows room.exr's 32² maps (sha256 ${r1.s.maps?.sha256?.slice(0, 12)}…, the file's ${hallSha.slice(0, 12)}…) 5 s later too; the exported maps.json names ${cmp.environment?.file} (${cmp.environment?.sha256?.slice(0, 12)}…) and its ${cmp.maps} maps (method ${JSON.stringify(cmp.method)}) match envlight convolve (exact) of the file to ${cmp.maxRel?.toExponential(2)} (|Δ| / (|exact| + 1 % of the mean)); the status says "${r1.s.status.split('\n').find((l) => /cancelled/.test(l))}"`);
    // Cancel: a 128² compute stopped; the maps in use stay.
    await inSettings(race, async () => {
      await race.selectOption('#size', '128');
      await race.click('#go');
    });
    await until(race, () => /128²/.test(window.envlight.state().job), null, 10000);
    await race.click('#cancel');
    const c0 = await race.evaluate(() => window.envlight.state());
    await race.waitForTimeout(4000);
    const c1 = await race.evaluate(() => window.envlight.state());
    check(!c0.job && /Cancelled/.test(c0.line) && c1.maps?.file === 'room.exr' && c1.maps?.sha256 === hallSha && c1.maps?.size === 32 && !c1.job && !c1.error, `Cancel stops the 128² compute: "${c0.line}"; 4 s later the model still has room.exr's ${c1.maps?.size}² maps`);
  } catch (e) {
    check(false, `one job at a time: ${e.message.split('\n')[0]}`);
  }
  await race.close();
  phase('ui: one job at a time (race, cancel)');
}

/** ms delays → "n frames, median …, max …". */
const delaySummary = (d) => {
  const s = [...d].sort((a, b) => a - b);
  const q = (f) => (s.length ? s[Math.min(s.length - 1, Math.floor(f * s.length))] : NaN);
  return { n: s.length, median: q(0.5), p90: q(0.9), max: s.length ? s[s.length - 1] : NaN, text: `${s.length} frames: median ${(q(0.5) / 1e3).toFixed(2)} s, 90 % ${(q(0.9) / 1e3).toFixed(2)} s, max ${(s.length ? s[s.length - 1] / 1e3 : NaN).toFixed(2)} s` };
};
/** The bound asserted on the live maps' refresh delay (the issue's 2 s) at the app's default live
 * size, 32² maps from a 32² copy of the scan so far: the largest that meets it on this shared
 * 2-core VM (measured with the machine at load 4–6: 32² max 1.3–1.5 s, 48² 2.0 s, 64² 2.7–3.0 s,
 * the scan's full 256² 10.4 s; a refresh is a snapshot of the merge, the convolution and applying the
 * maps, and a frame merged just after a snapshot waits for that refresh and the next: ≈ 2×). */
const LIVE_MAX_MS = 2000;
/** The layout of the scan screen's model preview (CSS px): its box, whether it is what shows at its
 * centre (above the camera), whether it reaches into the camera's central half. */
const previewLayout = (p) =>
  p.evaluate(() => {
    const W = innerWidth;
    const H = innerHeight;
    const c = document.getElementById('view');
    const r = c.getBoundingClientRect();
    const top = document.elementFromPoint((r.left + r.right) / 2, (r.top + r.bottom) / 2);
    const central = r.right > W / 4 && r.left < (3 * W) / 4 && r.bottom > H / 4 && r.top < (3 * H) / 4;
    const inside = r.left >= 0 && r.top >= 0 && r.right <= W && r.bottom <= H && r.width >= 60;
    return { W, H, box: [r.left, r.top, r.right, r.bottom].map(Math.round), onTop: top === c, central, inside, camera: getComputedStyle(document.getElementById('camera')).display };
  });

/** Maps that follow the scan (ONLY=live; LIVE_SIZE=64 just that size): a scan with the fake camera
 * on a 390×844 phone, at the default live size, 32² (asserted: every frame's maps on the model
 * within LIVE_MAX_MS of its merge), then with ENVLIGHT_WEB_FULL=1 64² and the scan's full map size
 * (256² from 256²), which do not meet 2 s on this VM: measured and printed. */
async function liveTests() {
  // The printed-only sizes (~50 s) run with ENVLIGHT_WEB_FULL=1 (or LIVE_SIZE=64 / full).
  const sizes = process.env.LIVE_SIZE ? [[process.env.LIVE_SIZE, 14, ['32', 'auto'].includes(process.env.LIVE_SIZE)]] : [['auto', 14, true], ...(process.env.ENVLIGHT_WEB_FULL ? [['32', 14, true], ['64', 14, false], ['full', 24, false]] : [])];
  for (const [livesize, seconds, assert] of sizes) {
    const ctx = await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 2, isMobile: true, hasTouch: true, permissions: ['camera'] });
    const p = await ctx.newPage();
    p.on('pageerror', (e) => logs.push(`live pageerror: ${e.message}`));
    p.on('dialog', (d) => d.accept());
    try {
      await p.goto(`${base}/?test&sensors=inject&livesize=${livesize}${process.env.LIVE_QS ?? ''}`);
      await p.evaluate(() => window.envlight.ready);
      // The page's longest task while scanning (the live maps must never block it).
      await p.evaluate(() => {
        window.__long = [];
        new PerformanceObserver((l) => window.__long.push(...l.getEntries().map((e) => e.duration))).observe({ type: 'longtask' });
      });
      await turn(p);
      await p.click('#scan-start');
      await until(p, () => window.envlight.state().scanning || window.envlight.state().error, null, 30000);
      await p.waitForTimeout(seconds * 1000);
      const st = await p.evaluate(() => window.envlight.state());
      const longest = await p.evaluate(() => Math.max(0, ...window.__long));
      const lay = await previewLayout(p);
      await p.screenshot({ path: join(out, `live_${livesize}.png`) }); // the scan screen, for a look
      const d = delaySummary(st.live.delays);
      const sizesSeen = st.live.sizes.reduce((a, n) => (a.at(-1)?.[0] === n ? (a.at(-1)[1]++, a) : [...a, [n, 1]]), []).map(([n, k]) => `${n}²×${k}`).join(' → ');
      const full = st.live.sizes.filter((n) => n === 256).length;
      const what = `live maps (${livesize === 'auto' ? `auto: sizes by refresh ${sizesSeen} (${full} of ${st.live.sizes.length} at the scan's full 256²; measured refresh walls ${Object.entries(st.live.cost).map(([n, t]) => `${n}² ${t.toFixed(2)} s`).join(', ')})` : livesize === 'full' ? `the scan's full map size: ${st.live.size}² maps from the 256² scan map` : `${st.live.size}² maps from the 256² scan map resampled to ${st.live.size}²`}), ${seconds} s of scanning, ${st.frames} frames merged: ${st.live.refreshes} refreshes (${st.live.seconds.toFixed(2)} s in the worker the last), ${st.live.dropped} dropped, the page's longest task ${longest.toFixed(0)} ms (the last by stage: waiting for the merge queue ${st.live.stages.queued.toFixed(0)} ms, snapshot ${st.live.stages.preview.toFixed(0)} ms, convolution ${st.live.stages.convolve.toFixed(0)} ms, applying ${st.live.stages.apply.toFixed(0)} ms); delay from a frame's merge to the maps holding it on the model: ${d.text}`;
      if (process.env.LIVE_DEBUG) console.log(st.live.delays.map((v) => Math.round(v)).join(' '));
      if (assert) {
        check(!st.error && st.live.refreshes >= 3 && d.n >= 5 && d.max <= LIVE_MAX_MS && st.maps?.file === 'the scan so far' && lay.onTop && lay.inside && !lay.central && lay.camera === 'block',
          `${what} (≤ ${LIVE_MAX_MS / 1e3} s asserted); the model preview ${lay.box.join(',')} on a ${lay.W}×${lay.H} screen shows above the camera, outside its central half${st.error ? ' — error: ' + st.error : ''}`);
      } else {
        console.log(`note ${what}`);
        if (process.env.LIVE_DEBUG) console.log(st.live.delays.map((v) => Math.round(v)).join(' '));
        check(!st.error && st.live.refreshes >= 1, `live maps at ${livesize === 'full' ? 'the full scan map size' : `${livesize}²`} refresh (${st.live.refreshes} refreshes)${st.error ? ' — error: ' + st.error : ''}`);
      }
    } catch (e) {
      check(false, `live maps (${livesize}): ${e.message.split('\n')[0]}`);
    }
    await ctx.close();
    phase(`live maps ${livesize}`);
  }
}

/** The AO bake is a job (ONLY=ao): progress on the status line, Cancel stops it and the AO in use
 * stays; a bake that finishes changes it (the check can fail). */
async function aoTests() {
  const p = await browser.newPage({ viewport: { width: 412, height: 915 } });
  p.on('pageerror', (e) => logs.push(`ao pageerror: ${e.message}`));
  try {
    await p.goto(`${base}/?test`);
    await p.evaluate(() => window.envlight.ready);
    const a0 = await p.evaluate(() => window.envlight.state());
    await inSettings(p, () => p.selectOption('#ao-samples', '1024'));
    await until(p, () => /Baking AO/.test(window.envlight.state().aoJob) && document.getElementById('progress').value > 0, null, 60000);
    const shown = await p.evaluate(() => ({ line: document.getElementById('status').textContent, detail: document.getElementById('status').title, bar: document.getElementById('progress').value, barShown: !document.getElementById('progress').hidden, cancel: !document.getElementById('cancel').hidden }));
    await p.click('#cancel');
    const a1 = await p.evaluate(() => window.envlight.state());
    await p.waitForTimeout(3000); // a cancelled bake must not land afterwards
    const a2 = await p.evaluate(() => window.envlight.state());
    check(a0.ao && !a0.error && shown.barShown && shown.cancel && shown.bar > 0 && /Adding soft shadows to the teapot… \d+ %/.test(shown.line) && /Baking AO for teapot \(1024 directions\)… \d+ %/.test(shown.detail) && !a1.aoJob && /Cancelled\. The model keeps the shadows it had/.test(a1.line) && /Cancelled: Baking AO/.test(a1.status) &&
      a2.ao?.sum === a0.ao.sum && a2.ao?.floor === a0.ao.floor && a2.ao?.note === a0.ao.note && !a2.error,
      `AO bake at 1024 directions: the status line shows "${shown.line.replace(/\n/g, ' ')}" (Details: "${shown.detail.replace(/\n/g, ' ')}") with its bar (${(100 * shown.bar).toFixed(0)} %) and Cancel; Cancel → "${a1.line}"; 3 s later the model keeps the AO it had (sum of its ${a0.ao?.note?.match(/(\d+) vertices/)?.[1]} vertex values ${a2.ao?.sum?.toFixed(3)} = ${a0.ao?.sum?.toFixed(3)}, same floor shadow)`);
    // Positive control: a bake left to finish (16 directions) replaces the AO.
    await inSettings(p, () => p.selectOption('#ao-samples', '16'));
    await until(p, () => /16 directions/.test(window.envlight.state().ao?.note ?? '') || window.envlight.state().error, null, 60000);
    const a3 = await p.evaluate(() => window.envlight.state());
    check(a3.ao && a3.ao.sum !== a0.ao.sum && a3.ao.floor !== a0.ao.floor && !a3.error, `a bake left to finish replaces the AO (${a3.ao?.note}; sum ${a3.ao?.sum?.toFixed(3)})`);
  } catch (e) {
    check(false, `AO bake job: ${e.message.split('\n')[0]}`);
  }
  await p.close();
  phase('AO bake job');
}

/** Issue 18 §3: the real light's shadow in the AR view. On sky.exr (a bundled sunny HDRI: one
 * light, the sun, 73 % of a facing surface's irradiance) the floor proxy's ratio with the model
 * hidden (its shadow caster kept) over the bare camera image is read per pixel (green channel):
 * the shadow region's median must be the umbra the lights predict, Ed_rem(up) / (Ed_rem(up) +
 * P·cos/π), within 0.03 (8-bit camera values 120–150: ±0.004 per pixel; the sun's 0.5° penumbra
 * and PCF's 1.5-texel minimum blur the rim only; the median sits in the umbra as long as the
 * region is wider than its rim); the shadow lies on the side away from the sun and moves when the
 * light turns 90° about the up axis; venice.exr (no light found: overcast) gives no shadow region. */
async function shadowTests() {
  // A phone's viewport at 1 pixel per CSS pixel (the layout at dpr 3 is the UI tests' part; this
  // keeps SwiftShader's work, and the suite's time, down). The engine export runs on the same page.
  const ctx = await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 1, isMobile: true, hasTouch: true, permissions: ['camera'], acceptDownloads: true });
  const p = await ctx.newPage();
  p.on('pageerror', (e) => logs.push(`shadow pageerror: ${e.message}`));
  const shaderErrors = [];
  p.on('console', (m) => /Shader Error|program not valid/.test(m.text()) && shaderErrors.push(m.text().split('\n').find((l) => /ERROR/.test(l)) ?? m.text().slice(0, 120)));
  try {
    await p.goto(`${base}/?sensors=inject&size=16&backend=cpu`);
    await fullMaps(p);
    await engineTests(p);
    await lookDown(p, 50);
    await p.click('#ar');
    await until(p, () => window.envlight.state().mode === 'ar' || window.envlight.state().error, null, 30000);
    await cameraShown(p);
    const ov = await p.evaluate(() => window.envlight.shadowProbe({ contact: false }));
    const ovState = await p.evaluate(() => window.envlight.state());
    const ovKey = await p.evaluate(() => document.getElementById('sunkey').hidden);
    check(ov.lights === 0 && ovState.lights?.count === 0 && ov.count === 0 && ovKey,
      `overcast (venice.exr): ${ovState.lights?.count} lights found ("${ovState.lights?.stop}"); floor pixels darkened below ${ov.cut.toFixed(2)} by a light's shadow: ${ov.count}; no arrow legend: ${ovKey}`);
    await p.click('#ar-exit');
    await p.click('#samples-open');
    // The page's main thread while sky's maps come and its lights are searched and taken out of
    // them (in the worker): its longest task, printed (SwiftShader's drawing is on this thread too).
    await p.evaluate(() => {
      window.__long = [];
      new PerformanceObserver((l) => window.__long.push(...l.getEntries().map((e) => e.duration))).observe({ type: 'longtask' });
    });
    await p.click('#samples button[data-hdri=sky]');
    await until(p, () => (window.envlight.state().maps?.file === 'sky.exr' && !window.envlight.state().maps.quick && !window.envlight.state().job && window.envlight.state().lights) || window.envlight.state().error, null, 120000);
    const longest = await p.evaluate(() => Math.max(0, ...window.__long));
    // The sun arrow stays out of the status line and the dock (the text areas), on the start screen and in AR.
    const arrowOk = (a) => a && a.box[1] >= a.status[3] && a.box[3] <= a.dock && a.box[0] >= 0 && a.box[2] <= 390;
    const arrowHome = await p.evaluate(() => window.envlight.arrowBox());
    await p.click('#ar');
    await until(p, () => window.envlight.state().mode === 'ar' || window.envlight.state().error, null, 30000);
    await cameraShown(p);
    const st = await p.evaluate(() => window.envlight.state());
    const arrowAr = await p.evaluate(() => window.envlight.arrowBox());
    const fa = (a) => (a ? `box ${a.box.map(Math.round).join(',')} (length ${a.length.toFixed(2)}) vs the status line's bottom ${Math.round(a.status[3])} and the dock's top ${Math.round(a.dock)}` : 'not shown');
    check(arrowOk(arrowHome) && arrowOk(arrowAr), `the sun arrow clear of the text areas: start screen ${fa(arrowHome)}; AR ${fa(arrowAr)}`);
    // The arrow is explained: a legend beside it while a light is found, a tap says more.
    const key = await p.evaluate(() => ({ shown: !document.getElementById('sunkey').hidden, text: document.getElementById('sunkey').textContent }));
    await p.click('#sunkey');
    const help = await p.evaluate(() => (document.getElementById('sunhelp').hidden ? '' : document.getElementById('sunhelp').textContent.trim()));
    const helpFacts = await screenFacts(p);
    await p.click('#sunhelp-close');
    const back = await p.evaluate(() => !document.getElementById('sunkey').hidden && document.getElementById('sunhelp').hidden);
    check(key.shown && /arrow/i.test(key.text) && /light/i.test(key.text) && /yellow arrow points to the strongest light/i.test(help) && /shadow/.test(help) && back && !helpFacts.small.length && !helpFacts.cut.length,
      `sky.exr in AR: the arrow's legend "${key.text}" (shown ${key.shown}); a tap explains: "${help}" (under 44: ${JSON.stringify(helpFacts.small)}, cut: ${JSON.stringify(helpFacts.cut)}); Got it brings the legend back: ${back}`);
    // Away from the sun on the floor, from envlight's direction (z up) by the test itself: three.js
    // (x, y, z) = envlight (x, z, −y), so the horizontal away vector is (−d_x, 0, d_y); turned 90°
    // about +y: (x, y, z) → (z, y, −x).
    const d = st.lights?.directions?.[0] ?? [0, 0, 1];
    const away0 = [-d[0], 0, d[1]];
    const a = await p.evaluate((away) => window.envlight.shadowProbe({ contact: false, away }), away0);
    const b = await p.evaluate((away) => window.envlight.shadowProbe({ contact: false, turn: 90, away }), [away0[2], 0, -away0[0]]);
    const away = (r) => {
      if (!r.centroid) return -1;
      const v = [r.away[0] - r.base[0], r.away[1] - r.base[1]];
      const c = [r.centroid[0] - r.base[0], r.centroid[1] - r.base[1]];
      return (v[0] * c[0] + v[1] * c[1]) / (Math.hypot(...v) * Math.hypot(...c) + 1e-9);
    };
    const moved = a.centroid && b.centroid ? Math.hypot(a.centroid[0] - b.centroid[0], a.centroid[1] - b.centroid[1]) : 0;
    const minArea = 0.0005 * a.canvas[0] * a.canvas[1];
    check(!st.error && st.lights?.count === 1 && a.lights === 1 && a.count > minArea && Math.abs(a.median - a.expected) <= 0.03 && away(a) > 0.5,
      `sky.exr in AR: ${st.lights?.count} light found at ${JSON.stringify(st.lights?.directions?.[0]?.map((v) => +v.toFixed(3)))} (in the worker: search ${st.lights?.ms?.toFixed(0)} ms, lights taken out of the ${st.lights?.maps} ${st.maps?.size}² maps ${st.lights?.removeMs?.toFixed(0)} ms; the page's longest task meanwhile ${longest.toFixed(0)} ms); its shadow on the floor: ${a.count} px (> ${Math.round(minArea)}), median ratio ${a.median.toFixed(3)} (10th percentile ${a.p10.toFixed(3)}) vs the predicted umbra ${a.expected.toFixed(3)} (±0.03); cosine between the shadow's offset from the model and the direction away from the sun ${away(a).toFixed(2)} (> 0.5)${st.error ? ' — error: ' + st.error : ''}`);
    check(b.count > minArea && moved > 0.02 * a.canvas[0] && away(b) > 0.5 && Math.abs(b.median - b.expected) <= 0.03,
      `the light turned 90° about the up axis: the shadow's centroid moved ${moved.toFixed(0)} px (> ${(0.02 * a.canvas[0]).toFixed(0)}), still away from the light (cosine ${away(b).toFixed(2)}), median ${b.median.toFixed(3)} vs ${b.expected.toFixed(3)}`);
    // The photo: camera image, the model, its contact shadow and the sun's shadow, the sun arrow.
    const shot = join(out, 'ar_sun_shadow.png');
    await p.screenshot({ path: shot, scale: 'css' });
    console.log(`note the AR view under sky.exr's sun: ${shot}`);
    check(shaderErrors.length === 0, `the model's and the floor's shaders compile (${shaderErrors.length ? shaderErrors.slice(0, 2).join('; ') : 'no WebGL errors'})`);
  } finally {
    await ctx.close();
  }
  phase('AR: the real sun\'s shadow; Export for engines vs the CLI');
}

/** Issue 17 §4: Settings → "Export for engines" gives one zip; its KTX2 files must be the bytes
 * `envlight export MAPS --format ktx2` writes from the page's own maps export (f32 EXR, lossless:
 * so bit-equal, not merely within rounding), three's KTX2Loader must read the same texels from
 * both, its lightprobe.json (ObjectLoader → LightProbe) must equal `envlight export ENV --sh three`
 * within 1e-12 of the largest coefficient (the same f64 sums; wasm's libm may differ from the
 * native one in the last bit of a pixel direction), and its model.glb must hold the model with
 * its per-vertex AO (COLOR_0) as the page has it. */
async function engineTests(shared) {
  const ctx = shared ? null : await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 1, isMobile: true, hasTouch: true, acceptDownloads: true });
  const p = shared ?? (await ctx.newPage());
  p.on('pageerror', (e) => logs.push(`engines pageerror: ${e.message}`));
  try {
    if (!shared) {
      await p.goto(`${base}/?sensors=inject&size=16&backend=cpu`);
      await fullMaps(p);
    }
    await until(p, () => window.envlight.state().ao || window.envlight.state().error, null, 60000);
    let dl;
    await inSettings(p, async () => {
      [dl] = await Promise.all([p.waitForEvent('download'), p.click('#export-engines')]);
    });
    const zipPath = join(out, 'engines.zip');
    await dl.saveAs(zipPath);
    const mdl = await exportMapsZip(p);
    const maps = unzipSync(new Uint8Array(await readFile(await mdl.path())));
    const mapsDir = join(out, 'engine_maps');
    await rm(mapsDir, { recursive: true, force: true });
    await mkdir(mapsDir, { recursive: true });
    for (const [n, b] of Object.entries(maps)) await writeFile(join(mapsDir, n), b);
    const cliDir = join(out, 'engine_cli');
    execFileSync(envlight, ['export', mapsDir, '--format', 'ktx2', '--out', cliDir, '--force'], { stdio: 'pipe' });
    execFileSync(envlight, ['export', join(root, 'fixtures/hdri/venice.exr'), '--sh', 'three', '--out', join(out, 'engine_sh'), '--force'], { stdio: 'pipe' });
    await copyFile(join(out, 'engine_sh', 'lightprobe.json'), join(cliDir, 'lightprobe.json'));
    const zip = (await readFile(zipPath)).toString('base64');
    const r = await p.evaluate((o) => window.envlight.checkEngineFiles(o), { zip, cli: `${fx}/test-output/engine_cli` });
    const st = await p.evaluate(() => window.envlight.state());
    const names = Object.keys(unzipSync(new Uint8Array(await readFile(zipPath)))).sort().join(', ');
    for (const f of ['specular_phong.ktx2', 'irradiance.ktx2']) {
      const k = r[f];
      check(k && k.bytesEqual && k.maxAbs === 0 && k.values > 0 && k.levels[0] === k.levels[1] && k.levels[0] === (f === 'irradiance.ktx2' ? 1 : 3),
        `Export for engines, ${f}: ${k?.bytes} bytes, bit-equal to envlight export --format ktx2 of the page's maps: ${k?.bytesEqual}; three's KTX2Loader reads a ${k?.loader} (${k?.type}, ${k?.width}×${k?.height}, ${k?.levels?.[0]} levels) with the same ${k?.values} values as from the CLI's file (max |Δ| ${k?.maxAbs})`);
    }
    check(r.probe?.isLightProbe && r.probe.maxRel <= 1e-12,
      `Export for engines, lightprobe.json: three's ObjectLoader makes a ${r.probe?.type}; its 27 coefficients vs envlight export --sh three of venice.exr: max |Δ| ${r.probe?.maxRel?.toExponential(2)} of the largest`);
    const n = await p.evaluate(() => window.envlight.modelBox && document.querySelector('#model').value);
    check(r.glb && r.glb.color && r.glb.vertices > 0 && st.ao && Math.abs(r.glb.sumAo - st.ao.sum) <= 1e-3 * r.glb.vertices,
      `Export for engines, model.glb (${n}): GLTFLoader reads ${r.glb?.vertices} vertices with AO in COLOR_0 (sum ${r.glb?.sumAo?.toFixed(3)} vs the page's ${st.ao?.sum?.toFixed(3)}); the zip holds ${names}`);
  } finally {
    await ctx?.close();
  }
  if (!shared) phase('Export for engines (KTX2, SH, glb) vs the CLI');
}

/** The split CPU convolution (ONLY=split): venice at 256² and 1024² angular by the CLI, served as
 * fixtures; the checks of tests/split_checks.mjs. */
async function splitTests() {
  for (const n of [256, 1024]) {
    const f = join(out, `venice${n}.exr`);
    if (!existsSync(f)) execFileSync(envlight, ['convert', join(root, 'fixtures/hdri/venice.exr'), '--layout', 'angular', '--size', String(n), '--out', f, '--force'], { stdio: 'pipe' });
  }
  const p = await browser.newPage({ viewport: { width: 640, height: 360 } });
  p.on('pageerror', (e) => logs.push(`split pageerror: ${e.message}`));
  try {
    await p.goto(`${base}/?test`);
    await p.evaluate(() => window.envlight.ready);
    await splitChecks(p, (n) => `${fx}/test-output/venice${n}.exr`, check);
  } catch (e) {
    check(false, `split CPU convolution: ${e.message.split('\n')[0]}`);
  }
  await p.close();
  phase('split CPU convolution (bit-identical, Cancel)');
}

/** The fast method on the GPUs, in the GPU worker (ONLY=gpufast): venice 128² → 32² at T = 1e-3
 * on WebGPU and WebGL2 (SwiftShader) against the CPU worker's fast maps of the same job, by the
 * tolerance's metric (each within T of the exact maps, so within 2T of each other); maps.json
 * says method fast with the lobes the GPU summed ("exact-gpu") and a passed spot check; the GPU
 * worker ran it (not the page's thread); the progress the page receives moves before the GPU
 * passes and ends at 100 %; Cancel stops it and the worker takes the next job. */
async function gpuFastTests() {
  const f = join(out, 'venice128.exr');
  if (!existsSync(f)) execFileSync(envlight, ['convert', join(root, 'fixtures/hdri/venice.exr'), '--layout', 'angular', '--size', '128', '--out', f, '--force'], { stdio: 'pipe' });
  const p = await browser.newPage({ viewport: { width: 640, height: 360 } });
  p.on('pageerror', (e) => logs.push(`gpufast pageerror: ${e.message}`));
  // The progress the page receives from its workers, as it arrives: the GPU fast method's messages
  // name their stage ('cpu', 'gpu', 'finish'); the CPU worker's do not.
  await p.addInitScript(() => {
    const W = window.Worker;
    window.__gpuProgress = [];
    window.Worker = class extends W {
      constructor(...a) {
        super(...a);
        this.addEventListener('message', (e) => {
          if (e.data?.progress && e.data.stage) window.__gpuProgress.push([...e.data.progress, e.data.stage]);
        });
      }
    };
  });
  try {
    await p.goto(`${base}/?test`);
    await p.evaluate(() => window.envlight.ready);
    const T = 1e-3;
    // s = 1 is a tree lobe (exact on the GPU), 10 and 60 harmonics, 300 f64 on the CPU (> 100).
    const sh = [1, 10, 60, 300];
    for (const backend of ['webgpu', 'webgl2']) {
      try {
        await p.evaluate(() => (window.__gpuProgress = []));
        const r = await p.evaluate((o) => window.envlight.compareGpuFast(o), { input: `${fx}/test-output/venice128.exr`, size: 32, shininess: sh, backend, tolerance: T });
        // Progress moves during the CPU stages: a value in (0, the first GPU pass's) before it,
        // one increasing sequence of one total, ending at (total, total).
        const seq = await p.evaluate(() => window.__gpuProgress);
        const firstGpu = seq.findIndex((s) => s[2] === 'gpu');
        const total = seq[0]?.[1];
        const progressOk =
          firstGpu > 0 &&
          seq.slice(0, firstGpu).some((s) => s[2] === 'cpu' && s[0] > 0 && s[0] < seq[firstGpu][0]) &&
          seq.every((s, i) => s[1] === total && (i === 0 || s[0] > seq[i - 1][0])) &&
          seq.at(-1)[0] === total;
        check(progressOk, `${backend} fast method: the page's progress moves during the CPU stages, then the GPU passes, to 100 % (${seq.map((s) => `${s[2]} ${((100 * s[0]) / s[1]).toFixed(1)}%`).join(', ')})`);
        // Irradiance and s = 1 (tree lobes) always go to the GPU; s = 300 (> 100, f64) never; s = 60 at
        // this small size too (its direct sum is cheaper than harmonics: the cost model's choice).
        const gpuLobes = r.lobes.filter((l) => l.endsWith('exact-gpu')).map((l) => l.split(' ')[0]);
        const lobesOk = gpuLobes.includes('E') && gpuLobes.includes('1') && !gpuLobes.includes('300') && r.lobes.some((l) => !l.endsWith('exact-gpu'));
        const spotOk = r.spot && r.spot.pixels > 0 && r.spot.max_error_all <= T;
        check(
          r.backend === backend && r.maps[0] === sh.length + 1 && r.maps[0] === r.maps[1] && r.maxErr <= 2 * T && r.method === 'fast' && lobesOk && spotOk && r.ranInWorker === 1 && r.worker === 'idle' && /in a worker/.test(r.adapter),
          `${backend} fast method in the GPU worker vs the CPU worker's fast maps (venice 128² → 32², T = ${T}): max error ${r.maxErr.toExponential(2)} ≤ 2T (per map ${r.perMap.map((e) => e.toExponential(1)).join(', ')}; ${r.at}); maps.json method ${r.method}, lobes ${r.lobes.join(', ')}, spot check ${r.spot ? `${r.spot.pixels} px, max ${Number(r.spot.max_error_all).toExponential(2)}` : 'none'}; jobs run by the GPU worker: ${r.ranInWorker}, worker ${r.worker}; ${r.seconds.map((t) => t.toFixed(2)).join(' s vs ')} s; ${r.adapter}`,
        );
      } catch (e) {
        check(false, `${backend} fast method in the GPU worker: ${e.message.split('\n')[0]}`);
      }
    }
    // The worker keeps its device between jobs: a second WebGPU job finds it open.
    try {
      const r = await p.evaluate((o) => window.envlight.compareGpuFast(o), { input: `${fx}/test-output/venice128.exr`, inputSize: 64, size: 16, shininess: sh, backend: 'webgpu', tolerance: T });
      check(r.reused === true && r.ranInWorker === 1 && r.maxErr <= 2 * T, `the GPU worker keeps its WebGPU device between jobs (second job: device ${r.reused ? 'reused' : 'opened again'}; max error ${r.maxErr.toExponential(2)})`);
    } catch (e) {
      check(false, `second WebGPU fast job: ${e.message.split('\n')[0]}`);
    }
    // Cancel: the job rejects as cancelled at once and its worker leaves service at once; a job
    // started right then runs on a fresh worker and finishes (the cancelled worker's stop never
    // takes it along); the cancelled worker stops by itself between GPU passes (or after its CPU
    // stage) and comes back into service, or is stopped after the grace period (1.5 s). Which of the
    // two happened is timing (a SwiftShader pass is ~1 s): printed, not asserted.
    const big = { input: `${fx}/test-output/venice128.exr`, size: 64, shininess: [0.5, 1, 10, 60, 300], backend: 'webgpu' };
    for (const [at, next] of [['plan', 'now'], ['gpu', 'now'], ['gpu', 'after']]) {
      try {
        const r = await p.evaluate((o) => window.envlight.cancelGpuFast(o), { ...big, at, next, afterMs: 300 });
        // Settled after the next job: a worker that stopped by itself is back in service only when
        // no new one started meanwhile, and then the next job reuses its device.
        const consistent = next === 'now' ? r.reused === false : r.reused === (r.how === 'itself');
        check(r.before === 'busy' && r.ended === 'cancelled' && r.right === 'stopping' && ['idle', 'none'].includes(r.after) && r.how !== '' && consistent && /^6 maps on webgpu/.test(r.next),
          `Cancel of the WebGPU fast method (${at === 'plan' ? 'during its CPU stages' : 'during its GPU passes'}), next job ${next === 'now' ? 'started at once' : 'after the worker settled'}: the job ${r.ended} after ${r.rejectedMs.toFixed(0)} ms; GPU worker ${r.before} → ${r.right} → ${r.after}; the cancelled worker ${r.how === 'itself' ? 'stopped by itself' : 'was stopped by the page after the grace period'}; next: ${r.next} (device ${r.reused ? 'reused' : 'opened'})`);
      } catch (e) {
        check(false, `Cancel of the WebGPU fast method (${at}, next ${next}): ${e.message.split('\n')[0]}`);
      }
    }
    // A GPU that cannot be opened in a worker (marked so): its exact sums on the page's thread, said in Details.
    try {
      await p.evaluate(() => window.envlight.failWorkerGpu('webgl2', 'could not open webgl2 in a worker: (test)'));
      const r = await p.evaluate((o) => window.envlight.compareGpuFast(o), { input: `${fx}/test-output/venice128.exr`, inputSize: 64, size: 16, shininess: sh, backend: 'webgl2', tolerance: T });
      check(r.ranInWorker === 0 && r.method === 'exact' && r.maxErr <= T && /exact sums on the page's thread \(no device in a worker/.test(r.adapter), `WebGL2 without a device in a worker: the exact sums on the page's thread (maps.json method ${r.method}, max error vs the CPU worker's fast maps ${r.maxErr.toExponential(2)} ≤ T; ${r.adapter})`);
    } catch (e) {
      check(false, `WebGL2 fallback to the exact sums: ${e.message.split('\n')[0]}`);
    }
  } catch (e) {
    check(false, `GPU fast method: ${e.message.split('\n')[0]}`);
  }
  await p.close();
  phase('GPU fast method in the GPU worker (vs the CPU worker, Cancel)');
}

const only = { ui: uiTests, live: liveTests, ao: aoTests, shadow: shadowTests, engines: engineTests, split: splitTests, gpufast: gpuFastTests }[process.env.ONLY ?? ''];
if (only) {
  try {
    await only();
  } finally {
    await browser.close();
    server.close();
    stopPreview();
  }
  console.log(failures ? `${failures} browser test(s) failed` : 'browser tests passed');
  process.exit(failures ? 1 : 0);
}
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
        // The exact sums on the page's thread (the fast method in the GPU worker: ONLY=gpufast).
        { input: `${fx}/test-output/hall64.exr`, cli: `${fx}/test-output/cli`, size: 32, shininess, backend, method: 'exact' },
      );
      check(r.backend === backend && r.maxRel <= 1e-3, `${backend}: ${r.maps} maps on ${r.adapter} in ${r.seconds.toFixed(2)} s, max relative error vs envlight convolve ${r.maxRel.toExponential(2)} (${r.at})`);
    } catch (e) {
      check(false, `${backend}: ${e.message.split('\n')[0]}`);
    }
  }
  for (const backend of ['webgpu', 'cpu', 'worker']) {
    try {
      const r = await page.evaluate((o) => window.envlight.compareCaptureWithCli(o), {
        scan: `${fx}/test-output/scan`, cliMap: `${fx}/test-output/cli_env.exr`, cliCoverage: `${fx}/test-output/cli_cov.exr`, size: 128, backend,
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
      scan: `${fx}/test-output/scan`, cliMap: `${fx}/test-output/cli_env_drift.exr`, cliCoverage: `${fx}/test-output/cli_cov_drift.exr`, size: 128, backend: 'worker', drift: true,
    });
    const ok = r.covered > 1000 && r.maxSame <= 1e-3 && r.flipped <= 0.005 * r.covered && r.rms <= 1e-3;
    check(ok, `scan replay with drift correction in the worker vs envlight capture (drift on): ${r.frames} frames in ${r.seconds.toFixed(2)} s; ${r.covered - r.flipped} of ${r.covered} covered pixels with the CLI's footprints (max rel err ${r.maxSame.toExponential(2)}), ${r.flipped} differing (max ${r.maxFlipped.toExponential(2)}); RMS ${r.rms.toExponential(2)}`);
  } catch (e) {
    check(false, `drift replay: ${e.message.split('\n')[0]}`);
  }
  try {
    const r = await page.evaluate((o) => window.envlight.calibrateWithCli(o), { bracket: `${fx}/test-output/scan/bracket`, cli: `${fx}/test-output/scan/response.json` });
    check(r.maxRel <= 1e-5, `Robertson calibration in the worker on the scan's bracket: ${r.summary} in ${r.seconds.toFixed(2)} s; inverse response vs envlight calibrate's: max relative difference ${r.maxRel.toExponential(2)} (iterations ${r.iterations.join(' vs ')})`);
  } catch (e) {
    check(false, `calibration: ${e.message.split('\n')[0]}`);
  }
  await page.screenshot({ path: join(out, 'replay_test_mode.png') });
  await page.close(); // pages left open keep computing and slow the ones after them
  phase('replay: maps vs CLI, scan replays, calibration');

  // The flow a person uses on the desktop: open → maps computed (auto back end) → the model is lit
  // by them → change the material → export the maps.
  const app = await browser.newPage({ viewport: { width: 960, height: 540 } });
  app.on('console', (m) => logs.push(m.text()));
  app.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
  await app.goto(`${base}/?size=32`);
  await fullMaps(app);
  const st = await app.evaluate(() => window.envlight.state());
  check(st.result && !st.error && /auto chose|nothing measured/.test(st.status), `opening the app computes maps: ${st.status}${st.error ? ' — error: ' + st.error : ''}`);
  // auto's choice by predicted time (chooseAuto, pure) with made-up speeds: venice (131 072 input
  // pixels) → 64², 4 maps = 1.7e9 pixel products, of which the GPUs' fast method sums 1 map
  // exactly (irradiance; s = 10, 60, 300 on the CPU) = 4.2e8. SwiftShader-like (WebGPU 2e8
  // products/s; the CPU worker's fast method 4e-5 s a pixel: 5.2 s) with the GPU worker's CPU part
  // not measured yet (taken as the CPU worker's whole fast method: 5.2 + 2.1 s) → the CPU worker; a
  // phone GPU (2e10/s, its worker's CPU part 1e-5 s a pixel: 1.3 + 0.02 s) → WebGPU; nothing
  // measured → the fixed order; a failed WebGPU is left out; the CPU's exact method at its own
  // measured rate (1e9/s: 1.7 s) beats WebGL2's exact sums at 2e8/s (8.4 s); no GPU works → the CPU
  // alone; SwiftShader with the GPU worker measured (1.3 + 2.1 s) → WebGPU; no WebGPU device in a
  // worker → its exact sums (8.4 s) → the CPU worker; with 3 of the 4 maps exact (s = 0, 1, 2:
  // 1.3 + 6.3 s) → the CPU worker again.
  const cases = await app.evaluate(() => {
    const c = window.envlight.chooseAuto;
    const P = 131072 * (Math.PI / 4) * 64 * 64 * 4;
    return [
      c(P, 131072, 'fast', { exact: { webgpu: 2e8 }, fastPerPixel: 4e-5, failed: {} }, P / 4),
      c(P, 131072, 'fast', { exact: { webgpu: 2e10 }, fastPerPixel: 4e-5, gpuFastPerPixel: { webgpu: 1e-5 }, failed: {} }, P / 4),
      c(P, 131072, 'fast', { exact: {}, failed: {} }, P / 4),
      c(P, 131072, 'fast', { exact: { webgl2: 2e10 }, fastPerPixel: 4e-5, gpuFastPerPixel: { webgl2: 1e-5 }, failed: { webgpu: 'no WebGPU' } }, P / 4),
      c(P, 131072, 'exact', { exact: { webgl2: 2e8, cpu: 1e9 }, fastPerPixel: 4e-5, failed: {} }, P / 4),
      c(P, 131072, 'fast', { exact: {}, fastPerPixel: 4e-5, failed: { webgpu: 'no WebGPU', webgl2: 'no float render targets' } }, P / 4),
      c(P, 131072, 'fast', { exact: { webgpu: 2e8 }, fastPerPixel: 4e-5, gpuFastPerPixel: { webgpu: 1e-5 }, failed: {} }, P / 4),
      c(P, 131072, 'fast', { exact: { webgpu: 2e8 }, fastPerPixel: 4e-5, gpuFastPerPixel: { webgpu: 1e-5 }, failed: {}, workerFailed: { webgpu: 'no adapter in a worker' } }, P / 4),
      c(P, 131072, 'fast', { exact: { webgpu: 2e8 }, fastPerPixel: 4e-5, gpuFastPerPixel: { webgpu: 1e-5 }, failed: {} }, (3 * P) / 4),
    ];
  });
  const orders = cases.map((c) => c.order.join(' '));
  const want = ['cpu webgpu webgl2', 'webgpu cpu webgl2', 'webgpu webgl2 cpu', 'webgl2 cpu', 'cpu webgl2 webgpu', 'cpu', 'webgpu cpu webgl2', 'cpu webgpu webgl2', 'cpu webgpu webgl2'];
  const near = (a, b) => Math.abs(a - b) < 0.01;
  const P = 131072 * (Math.PI / 4) * 64 * 64 * 4;
  const predOk =
    near(cases[0].predicted.webgpu, 131072 * 4e-5 + P / 4 / 2e8) && near(cases[0].predicted.cpu, 5.24) && /not yet measured on this GPU's worker/.test(cases[0].why) &&
    near(cases[1].predicted.webgpu, 131072 * 1e-5 + P / 4 / 2e10) &&
    near(cases[4].predicted.webgl2, P / 2e8) &&
    near(cases[6].predicted.webgpu, 131072 * 1e-5 + P / 4 / 2e8) && /^auto chose WebGPU: predicted WebGPU \(fast method\)/.test(cases[6].why) && /CPU part/.test(cases[6].why) && /exact lobes on the GPU/.test(cases[6].why) &&
    near(cases[7].predicted.webgpu, P / 2e8) && /no device in a worker/.test(cases[7].why) &&
    near(cases[8].predicted.webgpu, 131072 * 1e-5 + (3 * P) / 4 / 2e8);
  check(orders.every((o, i) => o === want[i]) && /CPU worker/.test(cases[0].why.split(':')[0]) && predOk,
    `auto by predicted time (made-up speeds): ${orders.map((o, i) => `[${o}]${o === want[i] ? '' : ` (want [${want[i]}])`}`).join(', ')}; predictions ${cases.map((c) => JSON.stringify(c.predicted)).join(' ')}; "${cases[6].why}"`);
  // The lobes the fast method leaves to a GPU (fast/mod.rs with defer): irradiance and s < 3.
  const lobes = await app.evaluate(() => [[10, 60, 300], [0, 1, 2, 10], [0.5, 2.5, 3, 100]].map((s) => window.envlight.gpuExactLobes(s)));
  check(lobes.join(',') === '1,4,3', `the GPU's exact lobes predicted for s = 10,60,300 / 0,1,2,10 / 0.5,2.5,3,100: ${lobes.join(', ')} (want 1, 4, 3)`);
  const sp = await app.evaluate(() => window.envlight.speeds());
  console.log(`note speeds auto measured in this browser (SwiftShader): ${JSON.stringify(sp)}`);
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
      // The teapot's body, right of its centre: the model's box is in CSS pixels, the image in buffer pixels.
      const [x0, y0, x1, y1] = window.envlight.modelBox();
      const k = img.width / c.getBoundingClientRect().width;
      const d = g.getImageData(Math.round(k * (x0 + 0.62 * (x1 - x0))), Math.round(k * (y0 + 0.6 * (y1 - y0))), 1, 1).data;
      return [d[0], d[1], d[2]];
    });
  const lit = await pixel();
  check(lit.some((v) => v > 20), `the teapot is lit by the maps (pixel ${lit})`);
  await slide(app, 'kd', 0);
  const dark = await pixel();
  check(dark[0] + dark[1] + dark[2] < lit[0] + lit[1] + lit[2], `kd = 0 darkens the diffuse teapot (pixel ${lit} → ${dark})`);
  await app.screenshot({ path: join(out, 'replay.png') });
  // Export from the toolbar (its sheet's developer entry).
  const download = await exportMapsZip(app);
  const zip = await readFile(await download.path());
  await writeFile(join(out, 'envlight-maps.zip'), zip);
  const names = ['maps.json', 'irradiance.exr', 'specular_s10.exr', 'specular_s60.exr', 'specular_s300.exr'];
  check(
    download.suggestedFilename() === 'envlight-maps.zip' && names.every((n) => zip.includes(Buffer.from(n))),
    `export downloads ${download.suggestedFilename()} (${zip.length} bytes) holding ${names.join(', ')}`,
  );
  // The environment itself as .exr and .hdr: what `envlight info` reads.
  for (const kind of ['exr', 'hdr']) {
    let d;
    await inSettings(app, async () => ([d] = await Promise.all([app.waitForEvent('download'), app.click(`#export-${kind}`)])));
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
  await inSettings(app, () => app.setInputFiles('#import', { name: 'envlight-maps.zip', mimeType: 'application/zip', buffer: zip }));
  await app.waitForFunction(() => /imported/.test(window.envlight.state().status) || window.envlight.state().error, null, { timeout: 60000 });
  const imp = await app.evaluate(() => window.envlight.state());
  let again;
  await inSettings(app, async () => ([again] = await Promise.all([app.waitForEvent('download'), app.click('#export')])));
  const zip2 = await readFile(await again.path());
  check(!imp.error && Buffer.compare(zip, zip2) === 0, `import → export round trip is byte-equal (${imp.status}${imp.error ? ', error: ' + imp.error : ''})`);

  // Failures a person meets: each shows its message and the page goes on.
  const failures_ = [
    ['#import', { name: 'broken.zip', mimeType: 'application/zip', buffer: Buffer.from('PK not really a zip') }, /broken\.zip: not a readable zip/],
    ['#file', { name: 'corrupt.exr', mimeType: 'image/x-exr', buffer: zip.subarray(0, 300) }, /corrupt\.exr/],
  ];
  for (const [sel, file, want] of failures_) {
    await dismiss(app);
    await inSettings(app, () => app.setInputFiles(sel, file));
    await app.waitForFunction(() => window.envlight.state().error, null, { timeout: 30000 });
    const e = (await app.evaluate(() => window.envlight.state())).error;
    check(want.test(e), `${file.name}: the page says "${e.split('\n')[0]}"`);
  }
  const still = await pixel();
  check(still.some((v) => v > 20), 'after the errors the last good maps still light the teapot');
  // The Environment menu names what is in use (here the imported maps); picking a room loads it.
  const menu0 = await app.evaluate(() => document.getElementById('hdri').selectedOptions[0]?.text);
  await dismiss(app);
  await inSettings(app, () => app.selectOption('#hdri', 'venice'));
  await fullMaps(app);
  const venice = await app.evaluate(() => ({ s: window.envlight.state(), menu: document.getElementById('hdri').value }));
  check(/envlight-maps\.zip/.test(menu0) && venice.menu === 'venice' && venice.s.maps?.file === 'venice.exr' && !venice.s.error, `the Environment menu shows "${menu0}" after the import; choosing Venice there lights the model with it again (${venice.s.line})`);

  // Models: the bundled dragon, the user's .glb (AO baked for each), a broken .glb.
  await app.selectOption('#model', 'dragon');
  await until(app, () => window.envlight.state().model === 'dragon' || window.envlight.state().error, null, 60000);
  await inSettings(app, () => app.click('#go'));
  await until(app, () => /AO baked for dragon/.test(window.envlight.state().status) || window.envlight.state().error, null, 120000);
  const dragon = await app.evaluate(() => window.envlight.state());
  check(/AO baked for dragon: 5205 vertices/.test(dragon.status) && !dragon.error, `bundled dragon: ${dragon.status.split('\n').pop()}${dragon.error ? ' — error: ' + dragon.error : ''}`);
  await inSettings(app, () => app.setInputFiles('#glb', { name: 'pyramid.glb', mimeType: 'model/gltf-binary', buffer: pyramidGlb() }));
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
  await inSettings(app, () => app.setInputFiles('#aojson', { name: 'pyramid.ao.json', mimeType: 'application/json', buffer: aoJson }));
  await until(app, () => /AO of pyramid\.glb from pyramid\.ao\.json/.test(window.envlight.state().status) || window.envlight.state().error, null, 30000);
  const cliAo = await app.evaluate(() => window.envlight.state());
  check(!cliAo.error, `envlight bake-ao's pyramid.ao.json (${JSON.parse(aoJson).vertices} vertices) loads onto the same .glb: ${cliAo.status}${cliAo.error ? ' — error: ' + cliAo.error : ''}`);
  await inSettings(app, () => app.setInputFiles('#aojson', { name: 'teapot.ao.json', mimeType: 'application/json', buffer: Buffer.from(JSON.stringify({ vertices: 3, ao: [1, 1, 1] })) }));
  await until(app, () => window.envlight.state().error, null, 30000);
  const wrongAo = (await app.evaluate(() => window.envlight.state())).error;
  check(/teapot\.ao\.json: expected 5 AO values/.test(wrongAo), `an .ao.json for another mesh: the page says "${wrongAo}"`);
  await dismiss(app);
  // AO lightmaps (issue 17 §4): a lightmap on a mesh without TEXCOORD_1 is refused; the pyramid
  // with lightmap UVs (TEXCOORD_1), baked by `envlight bake-ao` into pyramid_lm.ao.exr, takes it.
  await writeFile(join(out, 'pyramid_lm.glb'), pyramidGlb(true));
  const lmScene = JSON.parse(await readFile(join(out, 'pyramid_scene.json'), 'utf8'));
  lmScene.objects[0] = { name: 'pyramid_lm', mesh: join(out, 'pyramid_lm.glb'), y_up: true };
  await writeFile(join(out, 'pyramid_lm_scene.json'), JSON.stringify(lmScene));
  execFileSync(envlight, ['bake-ao', join(out, 'pyramid_lm_scene.json'), '--out', join(out, 'pyramid_lm_ao'), '--force', '-q'], { stdio: 'pipe' });
  const lmExr = await readFile(join(out, 'pyramid_lm_ao/pyramid_lm.ao.exr'));
  await inSettings(app, () => app.setInputFiles('#aojson', { name: 'pyramid_lm.ao.exr', mimeType: 'image/x-exr', buffer: lmExr }));
  await until(app, () => window.envlight.state().error, null, 30000);
  const noUv = (await app.evaluate(() => window.envlight.state())).error;
  check(/pyramid_lm\.ao\.exr: .* has no second UV set \(TEXCOORD_1\)/.test(noUv), `a lightmap for a mesh without TEXCOORD_1: the page says "${noUv}"`);
  await dismiss(app);
  await inSettings(app, () => app.setInputFiles('#glb', { name: 'pyramid_lm.glb', mimeType: 'model/gltf-binary', buffer: pyramidGlb(true) }));
  await until(app, () => /pyramid_lm\.glb: 5 vertices/.test(window.envlight.state().status) || window.envlight.state().error, null, 60000);
  await inSettings(app, () => app.setInputFiles('#aojson', { name: 'pyramid_lm.ao.exr', mimeType: 'image/x-exr', buffer: lmExr }));
  await until(app, () => /AO lightmap of pyramid_lm\.glb/.test(window.envlight.state().status) || window.envlight.state().error, null, 30000);
  const lmState = await app.evaluate(() => window.envlight.state());
  check(/AO lightmap of pyramid_lm\.glb from pyramid_lm\.ao\.exr \(32², TEXCOORD_1\)/.test(lmState.status) && !lmState.error, `envlight bake-ao's lightmap pyramid_lm.ao.exr (32²) on the .glb's TEXCOORD_1: ${lmState.status.split('\n').pop()}${lmState.error ? ' — error: ' + lmState.error : ''}`);
  await inSettings(app, () => app.setInputFiles('#glb', { name: 'broken.glb', mimeType: 'model/gltf-binary', buffer: Buffer.from('glTF but not really') }));
  await until(app, () => window.envlight.state().error, null, 30000);
  const bg = (await app.evaluate(() => window.envlight.state())).error;
  check(/broken\.glb: not a readable glTF binary/.test(bg), `broken.glb: the page says "${bg}"`);
  await dismiss(app);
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
  await app.close();
  phase('app flow: maps, export/import, models, offline');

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
  const keptFrames = Number((kept.match(/(\d+) frames?/) ?? [])[1]);
  check(keptFrames >= before, `after a reload mid-scan the page offers the kept scan: "${kept}" (${before} frames before the reload)`);
  await flow.click('#kept-resume');
  await until(flow, () => /kept scan restored/i.test(window.envlight.state().status) || window.envlight.state().error, null, 60000);
  const resumed = await flow.evaluate(() => window.envlight.state());
  await turn(flow);
  await flow.click('#scan-start');
  await flow.waitForTimeout(4000);
  const st2 = await flow.evaluate(() => window.envlight.state());
  check(!resumed.error && resumed.frames === keptFrames && st2.frames > resumed.frames && st2.coverage >= resumed.coverage, `resume: ${resumed.frames} frames restored (${(100 * resumed.coverage).toFixed(1)} %), scanning on: ${st2.frames} frames, ${(100 * st2.coverage).toFixed(1)} %${resumed.error ? ' — error: ' + resumed.error : ''}`);
  // The maps that follow the scan: the model (the scan screen's preview) was lit by maps of the
  // scan so far, refreshed as frames merged, before the reload and after the resume.
  const dAll = delaySummary([...st1.live.delays, ...st2.live.delays]);
  check(st1.live.refreshes + st2.live.refreshes >= 2 && dAll.n >= 3 && dAll.max <= LIVE_MAX_MS && st2.maps?.file === 'the scan so far',
    `scan flow: the model is lit by ${st2.live.size}² maps of the scan so far (${st1.live.refreshes} + ${st2.live.refreshes} refreshes, ${st1.live.dropped + st2.live.dropped} dropped); refresh delay from a frame's merge to the maps holding it on the model: ${dAll.text} (≤ ${LIVE_MAX_MS / 1e3} s asserted)`);
  await flow.click('#scan-stop');
  // Short of 90 % of the sphere Stop asks first (what is missing): go on with it anyway.
  const asked = await flow.waitForSelector('#covercheck:not([hidden])', { timeout: 5000 }).then(() => true, () => false);
  const coverText = asked ? await flow.textContent('#covercheck-text') : '';
  if (asked) await flow.click('#cover-go');
  console.log(`note Stop at ${(100 * (await flow.evaluate(() => window.envlight.state().coverage))).toFixed(1)} %: ${asked ? `asked first ("${coverText}")` : 'no question (≥ 90 %)'}`);
  await until(flow, () => /the scan's map/.test(window.envlight.state().status) || window.envlight.state().error);
  const processed = await flow.evaluate(() => window.envlight.state());
  check(processed.result && !processed.error && !processed.scanning && processed.maps?.file === 'the scan' && !processed.live.running, `stop → process (the live maps stop; the final maps are the scan's): ${processed.status.replace(/\n/g, ' — ')}${processed.error ? ' — error: ' + processed.error : ''}`);
  await lookDown(flow);
  await flow.click('#ar');
  await until(flow, () => window.envlight.state().mode === 'ar' || window.envlight.state().error, null, 30000);
  const placed0 = (await flow.evaluate(() => window.envlight.state())).placed;
  await flow.mouse.click(700, 420);
  await flow.waitForTimeout(300);
  const arState = await flow.evaluate(() => window.envlight.state());
  check(arState.mode === 'ar' && !arState.error && placed0 && arState.placed && Math.hypot(arState.placed[0] - placed0[0], arState.placed[2] - placed0[2]) > 0.05 && Math.abs(arState.placed[1]) < 1e-6, `AR view (fallback): placed at ${placed0?.map((v) => v.toFixed(2))}, a tap moves it on the floor to ${arState.placed?.map((v) => v.toFixed(2))}${arState.error ? ' — error: ' + arState.error : ''}`);
  const shotA = await flow.evaluate(() => window.envlight.snapshot());
  await slide(flow, 'ks', 1);
  const shotB = await flow.evaluate(() => window.envlight.snapshot());
  await writeFile(join(out, 'flow_ar.png'), Buffer.from(shotB, 'base64'));
  check(shotA !== shotB, 'changing ks changes the AR view');
  // Photo: the composited view (camera image + model + shadow) as a PNG of the drawing buffer.
  const [ph] = await Promise.all([flow.waitForEvent('download'), flow.click('#photo')]);
  const photo = await readFile(await ph.path());
  const buf = await flow.evaluate(() => [document.getElementById('view').width, document.getElementById('view').height]);
  check(ph.suggestedFilename() === 'envlight-photo.png' && photo.readUInt32BE(16) === buf[0] && photo.readUInt32BE(20) === buf[1], `Photo downloads ${ph.suggestedFilename()}: a ${photo.readUInt32BE(16)}×${photo.readUInt32BE(20)} PNG (the canvas is ${buf.join('×')})`);
  let dl1;
  await inSettings(flow, async () => ([dl1] = await Promise.all([flow.waitForEvent('download'), flow.click('#scan-export')])));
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
  await flow.evaluate(() => (document.getElementById('status').textContent = document.getElementById('status').title = ''));
  await inSettings(flow, () => flow.setInputFiles('#import', { name: 'envlight-capture.zip', mimeType: 'application/zip', buffer: cap1 }));
  await until(flow, () => /the scan's map/.test(window.envlight.state().status) || window.envlight.state().error);
  const imported = await flow.evaluate(() => window.envlight.state());
  let dl2;
  await inSettings(flow, async () => ([dl2] = await Promise.all([flow.waitForEvent('download'), flow.click('#scan-export')])));
  const cap2 = await readFile(await dl2.path());
  check(!imported.error && Buffer.compare(cap1, cap2) === 0, `import capture → export capture round trip is byte-equal (${cap2.length} bytes)${imported.error ? ' — error: ' + imported.error : ''}`);
  await flow.close();
  phase('scan flow: scan, reload, resume, process, AR, photo, capture export/import');

  // ---- The AR fallback view against a stored reference (FLIP).
  const arPage = await camCtx.newPage();
  arPage.on('console', (m) => logs.push(m.text()));
  await arPage.goto(`${base}/?test&sensors=inject&size=32&backend=cpu`);
  await arPage.evaluate(() => window.envlight.ready);
  await inSettings(arPage, () => arPage.click('#go'));
  await fullMaps(arPage);
  await lookDown(arPage, 50); // the model ~1 m ahead fills a good part of the frame
  await arPage.click('#ar');
  await until(arPage, () => window.envlight.state().mode === 'ar' || window.envlight.state().error, null, 30000);
  await cameraShown(arPage);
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
    const f = JSON.parse(execFileSync(python, [join(web, 'tests/flip.py'), reference, shot, diff, rect.join(','), '0.05'], { encoding: 'utf8' }));
    const good = !f.error && f.mean <= 0.05 && f.box_mean <= 0.05 && (rect[2] - rect[0]) * (rect[3] - rect[1]) > 2000;
    check(good, `AR fallback view vs the stored reference: mean FLIP ${f.box_mean?.toFixed(4)} over the model's ${rect[2] - rect[0]}×${rect[3] - rect[1]} box, ${f.mean?.toFixed(4)} over the frame (both ≤ 0.05), max ${f.max?.toFixed(3)}${f.error ? ' — ' + f.error : ''}${good ? '' : ` — difference image: ${diff}`}`);
    if (good) await rm(diff, { force: true });
    // The metric's power: the same view with kd = 0 (a black diffuse term) must be told apart.
    await slide(arPage, 'kd', 0);
    const wrong = join(out, 'ar_fallback_kd0.png');
    await writeFile(wrong, Buffer.from(await arPage.evaluate(() => window.envlight.snapshot()), 'base64'));
    const g = JSON.parse(execFileSync(python, [join(web, 'tests/flip.py'), reference, wrong, '-', rect.join(',')], { encoding: 'utf8' }));
    check(g.box_mean > 0.05, `negative control: kd = 0 gives mean FLIP ${g.box_mean?.toFixed(4)} over the model's box (> 0.05: the check can fail)`);
  }
  await arPage.close();
  phase('AR fallback view vs reference (FLIP)');

  await uiTests();
  await liveTests();
  await aoTests();
  await splitTests();
  await gpuFastTests();
  await shadowTests(); // runs engineTests on its page

  // ---- Failures a person meets.
  // Camera permission denied (no grant in this context): a message, and the page goes on.
  const denied = await browser.newPage({ viewport: { width: 640, height: 360 } });
  await denied.goto(`${base}/?sensors=inject&size=16&backend=cpu`);
  await fullMaps(denied);
  await denied.click('#scan-start');
  await until(denied, () => window.envlight.state().error, null, 30000);
  const de = await denied.evaluate(() => window.envlight.state());
  check(/Camera permission was denied/.test(de.error) && /Scan this room again/.test(de.error) && !/camera…/.test(de.line), `camera permission denied: "${de.error}" (status line: "${de.line}")`);
  // The same from the AR view names the AR button.
  await dismiss(denied);
  await denied.click('#ar');
  await until(denied, () => window.envlight.state().error, null, 30000);
  const da = await denied.evaluate(() => window.envlight.state());
  check(/Camera permission was denied/.test(da.error) && /Place in AR again/.test(da.error) && !/camera…/.test(da.line) && da.mode === 'viewer', `camera denied from the AR view: "${da.error.slice(0, 120)}…" (status line: "${da.line}")`);
  await denied.close();
  phase('failures: camera denied');
  // No orientation sensor (headless Chromium has none): a message, the camera is released.
  const nosensor = await camCtx.newPage();
  await nosensor.goto(`${base}/?test`);
  await nosensor.evaluate(() => window.envlight.ready);
  await nosensor.click('#scan-start');
  await until(nosensor, () => window.envlight.state().error, null, 30000);
  const ne = await nosensor.evaluate(() => window.envlight.state());
  check(/No orientation sensor/.test(ne.error) && !ne.scanning, `no orientation sensor: "${ne.error.slice(0, 160)}…"`);
  await nosensor.close();
  phase('failures: no orientation sensor');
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
  await fullMaps(nofloat);
  const nf = await nofloat.evaluate(() => window.envlight.state());
  check(nf.result && /on cpu/.test(nf.status) && /no float render targets/.test(nf.status), `no float render targets: ${nf.status.replace(/\n/g, ' — ')}${nf.error ? ' — error: ' + nf.error : ''}`);
  await nofloat.close();
  phase('failures: no float render targets');
  // A lost GPU context: a message, then the view comes back with the same maps.
  const lost = await browser.newPage({ viewport: { width: 960, height: 540 } });
  await lost.goto(`${base}/?size=16&backend=cpu`); // the view's context is lost, whatever computed the maps
  await fullMaps(lost);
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
  phase('failures: lost GPU context');
  // Low memory: 9 maps of 2048² are refused before allocating; a smaller size works after.
  const lowmem = await browser.newPage({ viewport: { width: 640, height: 360 } });
  await lowmem.goto(`${base}/?size=2048&shininess=1,2,4,8,16,32,64,128&backend=cpu`); // refused before any back end runs
  await settled(lowmem);
  const lm = await lowmem.evaluate(() => window.envlight.state());
  await dismiss(lowmem);
  await inSettings(lowmem, async () => {
    await lowmem.selectOption('#size', '32');
    await lowmem.fill('#shininess', '10,60');
    await lowmem.click('#go');
  });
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
    await dismiss(lowmem);
    await lowmem.setInputFiles('#import', { name, mimeType: 'application/zip', buffer: zip });
    await until(lowmem, () => window.envlight.state().error, null, 30000);
    const e = (await lowmem.evaluate(() => window.envlight.state())).error;
    check(want.test(e), `${name}: the page says "${e.split('\n')[0]}"`);
  }
  await lowmem.close();
  phase('failures: low memory, corrupt capture zips');
  await camCtx.close();
} finally {
  await writeFile(join(out, 'console.log'), logs.join('\n'));
  await browser.close();
}

// A browser without WebGPU (no --enable-unsafe-webgpu): auto says why WebGPU is not used and which back end it chose; forcing
// WebGPU shows a message; a file whose header claims 10⁹×10⁹ pixels is refused before allocation.
const plain = await chromium.launch({ executablePath: chromiumPath, args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--disable-features=WebGPU'] });
try {
  const p = await plain.newPage({ viewport: { width: 640, height: 360 } });
  const settle = () => fullMaps(p);
  await p.goto(`${base}/?size=16`);
  await settle();
  const a = await p.evaluate(() => window.envlight.state());
  // auto picks WebGL2 or the CPU worker by their predicted times (close here at 16²): it must use the one it names.
  const chose = a.status.match(/auto chose (WebGL2|the CPU worker)/)?.[1];
  check(!a.error && ((chose === 'WebGL2' && /on webgl2/.test(a.status)) || (chose === 'the CPU worker' && /on cpu/.test(a.status))) && /not used: webgpu/i.test(a.status), `no WebGPU, auto: ${a.status.replace(/\n/g, ' ')}${a.error ? ' — error: ' + a.error : ''}`);
  await p.goto(`${base}/?size=16&backend=webgpu`);
  await settle();
  const b = await p.evaluate(() => window.envlight.state());
  // Only the quick first maps (always the CPU worker's) may light the model; the forced WebGPU set fails.
  check(/webgpu/i.test(b.error) && (!b.result || b.maps?.quick), `no WebGPU, forced: the page says "${(b.error || '').split('\n')[0]}"`);
  const good = await readFile(join(root, 'fixtures/hdri/studio.exr'));
  const key = Buffer.from('dataWindow\0box2i\0');
  const at = good.indexOf(key) + key.length + 4;
  const huge = Buffer.from(good);
  huge.writeInt32LE(1_000_000_000, at + 8);
  huge.writeInt32LE(1_000_000_000, at + 12);
  await dismiss(p);
  await p.setInputFiles('#file', { name: 'huge.exr', mimeType: 'image/x-exr', buffer: huge });
  await p.waitForFunction(() => window.envlight.state().error, null, { timeout: 30000 });
  const c = (await p.evaluate(() => window.envlight.state())).error;
  check(/huge\.exr/.test(c) && /limit/i.test(c), `a file claiming 10⁹×10⁹ pixels: the page says "${c.split('\n')[0]}"`);
} finally {
  await plain.close();
  server.close();
}
phase('a browser without WebGPU (launch + 3 checks)');
console.log(failures ? `${failures} browser test(s) failed (console in web/test-output/console.log)` : 'browser tests passed');
process.exit(failures ? 1 : 0);
