// Dev tool (not a test): where the page's main thread and the live worker spend a scan's time.
//   node tests/prof_scan.mjs [LIVESIZE]   (after a build; serves web/dist, fake camera, 390×844 @2)
// CDP's sampling profiler on the page for 8 s of scanning: self time by function, top 25.
import { chromium } from 'playwright-core';
import { mkdir } from 'node:fs/promises';
import { join, resolve } from 'node:path';
import { startServe } from './serve.mjs';
import { writeRoomY4m } from './fakecam.mjs';

const web = resolve(import.meta.dirname, '..');
const out = join(web, 'test-output/prof');
await mkdir(out, { recursive: true });
const room = join(out, 'room.y4m');
await writeRoomY4m(room);
const base = await startServe();
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu', '--ignore-gpu-blocklist', '--use-fake-device-for-media-stream', `--use-file-for-fake-video-capture=${room}`],
});
const ctx = await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 2, isMobile: true, hasTouch: true, permissions: ['camera'] });
const p = await ctx.newPage();
p.on('dialog', (d) => d.accept());
await p.goto(`${base}/?test&sensors=inject&livesize=${process.argv[2] ?? 'auto'}`);
await p.evaluate(() => window.envlight.ready);
const cdp = await ctx.newCDPSession(p);
await cdp.send('Profiler.enable');
await cdp.send('Profiler.setSamplingInterval', { interval: 500 });
// Turn slowly (a new pose every 6°), as the browser tests do.
void p.evaluate(async () => {
  const m = (a, b) => [a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3], a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2], a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1], a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]];
  for (let k = 0; k < 400; k++) {
    const yaw = 0.12 * k;
    const pitch = Math.PI / 2 + 0.5 * Math.sin(0.3 * k);
    window.envlight.setOrientation(m([Math.cos(yaw / 2), 0, 0, Math.sin(yaw / 2)], [Math.cos(pitch / 2), Math.sin(pitch / 2), 0, 0]));
    await new Promise((r) => setTimeout(r, 150));
  }
});
await p.click('#scan-start');
await p.waitForFunction(() => window.envlight.state().scanning);
await p.waitForTimeout(3000);
await cdp.send('Profiler.start');
await p.waitForTimeout(8000);
const { profile } = await cdp.send('Profiler.stop');
const self = new Map();
const dt = profile.timeDeltas;
const byId = new Map(profile.nodes.map((n) => [n.id, n]));
profile.samples.forEach((id, i) => {
  const n = byId.get(id);
  const k = `${n.callFrame.functionName || '(anon)'} ${n.callFrame.url.split('/').pop()}:${n.callFrame.lineNumber}`;
  self.set(k, (self.get(k) ?? 0) + (dt[i] ?? 0) / 1e3);
});
const total = [...self.values()].reduce((a, b) => a + b, 0);
console.log(`main thread, 8 s sampled: ${total.toFixed(0)} ms`);
for (const [k, v] of [...self].sort((a, b) => b[1] - a[1]).slice(0, 25)) console.log(`${v.toFixed(0).padStart(7)} ms  ${k}`);
const st = await p.evaluate(() => window.envlight.state().live);
console.log(JSON.stringify({ sizes: st.sizes, cost: st.cost, stages: st.stages }));
await browser.close();
process.exit(0);
