// A phone user's walk through the app (not a test: screenshots for a person to look at):
//   node tests/review.mjs [TAG]     → test-output/review/TAG_*.png (after a build; serves web/dist)
// 390×844 @3 with touch, the real server (web/serve.sh), the fake camera, injected sensors.
import { chromium } from 'playwright-core';
import { mkdir } from 'node:fs/promises';
import { startServe } from './serve.mjs';
import { join, resolve } from 'node:path';
import { writeRoomY4m } from './fakecam.mjs';

const web = resolve(import.meta.dirname, '..');
const tag = process.argv[2] ?? 'before';
const out = join(web, 'test-output/review');
await mkdir(out, { recursive: true });
const room = join(out, 'room.y4m');
await writeRoomY4m(room);
const base = await startServe();
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu', '--ignore-gpu-blocklist', '--use-fake-device-for-media-stream', `--use-file-for-fake-video-capture=${room}`],
});
const [W, H, dpr] = (process.env.VIEW ?? '390x844@3').split(/[x@]/).map(Number);
const ctx = await browser.newContext({ viewport: { width: W, height: H }, deviceScaleFactor: dpr, isMobile: true, hasTouch: true, permissions: ['camera'], acceptDownloads: true });
const p = await ctx.newPage();
p.on('pageerror', (e) => console.log(`pageerror: ${e.message}`));
let n = 0;
const shot = async (what) => {
  const f = join(out, `${tag}_${String(++n).padStart(2, '0')}_${what}.png`);
  await p.screenshot({ path: f, scale: 'css' });
  console.log(f, JSON.stringify(await p.evaluate(() => document.getElementById('status').textContent)));
};
// Every visible control smaller than 44×44 CSS px.
const small = () =>
  p.evaluate(() =>
    [...document.querySelectorAll('button, select, input, .file, a')]
      .filter((e) => e.getClientRects().length && getComputedStyle(e).visibility !== 'hidden' && !(e.closest('.file') && e.tagName === 'INPUT'))
      .map((e) => [e.id || e.dataset.preset || e.dataset.hdri || e.textContent.slice(0, 20), Math.round(e.getBoundingClientRect().width), Math.round(e.getBoundingClientRect().height)])
      .filter(([, w, h]) => w < 44 || h < 44),
  );
const t0 = Date.now();
await p.goto(`${base}/?sensors=inject`, { waitUntil: 'commit' });
await p.waitForTimeout(700);
await shot('first_paint');
await p.waitForLoadState('load');
await p.waitForTimeout(300);
await shot('first_open');
await p.waitForFunction(() => window.envlight?.state().maps, null, { timeout: 120000 });
await shot('quick_maps');
await p.waitForFunction(() => window.envlight.state().maps && !window.envlight.state().maps.quick && !window.envlight.state().job, null, { timeout: 300000 });
console.log(`full maps after ${(Date.now() - t0) / 1e3} s`);
await p.waitForTimeout(500);
await shot('home');
console.log('small controls on home:', JSON.stringify(await small()));
await p.tap('#samples-open');
await shot('samples_open');
console.log('small controls, samples:', JSON.stringify(await small()));
await p.tap('#samples button[data-hdri=sky]');
await p.waitForTimeout(400);
await shot('sky_computing');
await p.waitForFunction(() => window.envlight.state().maps?.file === 'sky.exr' && !window.envlight.state().maps.quick && !window.envlight.state().job, null, { timeout: 300000 });
await shot('sky_done');
if (await p.isVisible('#sunkey')) {
  await p.tap('#sunkey');
  await shot('sun_explained');
  await p.tap('#sunhelp-close');
}
await p.tap('#ar-export');
await p.waitForTimeout(300);
await shot('export_sheet');
console.log('small controls, export sheet:', JSON.stringify(await small()));
await p.tap('#exports-close');
await p.tap('#material-open');
await shot('material');
console.log('small controls, material:', JSON.stringify(await small()));
await p.tap('#material-close');
await p.tap('#settings-open');
await p.waitForTimeout(300);
await shot('settings_top');
console.log('small controls, settings:', JSON.stringify(await small()));
await p.evaluate(() => document.querySelector('#settings').scrollTo(0, 1e6));
await p.waitForTimeout(200);
await shot('settings_bottom');
await p.evaluate(() => document.querySelector('#h-export').scrollIntoView());
await shot('settings_export');
await p.tap('#settings-close');
// An error: a corrupt file.
await p.tap('#settings-open');
await p.setInputFiles('#file', { name: 'broken.exr', mimeType: 'image/x-exr', buffer: Buffer.from('not an exr at all') });
await p.waitForTimeout(800);
await shot('error_in_settings');
if (await p.evaluate(() => document.getElementById('settings').open)) await p.tap('#settings-close');
await shot('error');
if (await p.isVisible('#toast')) await p.tap('#error-close');
// The AR view.
await p.evaluate(() => window.envlight.setOrientation([Math.cos(0.35), Math.sin(0.35), 0, 0]));
await p.tap('#ar');
await p.waitForFunction(() => window.envlight.state().mode === 'ar' || window.envlight.state().error, null, { timeout: 30000 });
await p.waitForTimeout(1500);
await shot('ar');
console.log('small controls, AR:', JSON.stringify(await small()));
await p.tap('#ar-exit');
// Scan.
await p.tap('#scan-start');
await p.waitForTimeout(1500);
await shot('scan_start');
const m = (a, b) => [a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3], a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2], a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1], a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]];
for (let k = 0; k < 40; k++) {
  const yaw = 0.15 * k;
  const pitch = Math.PI / 2 + 0.5 * Math.sin(0.3 * k);
  await p.evaluate((q) => window.envlight.setOrientation(q), m([Math.cos(yaw / 2), 0, 0, Math.sin(yaw / 2)], [Math.cos(pitch / 2), Math.sin(pitch / 2), 0, 0]));
  await p.waitForTimeout(150);
}
await shot('scanning');
console.log('small controls, scan:', JSON.stringify(await small()));
await p.tap('#scan-stop').catch((e) => console.log('stop:', e.message.split('\n')[0]));
await p.waitForTimeout(1000);
if (await p.isVisible('#covercheck')) {
  await shot('scan_covercheck');
  await p.tap('#cover-go');
  await p.waitForTimeout(500);
}
await shot('scan_processing');
await p.waitForFunction(() => !window.envlight.state().job, null, { timeout: 300000 }).catch(() => {});
await shot('scan_done');
await browser.close();
process.exit(0);
