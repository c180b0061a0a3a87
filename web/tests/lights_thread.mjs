// The page's main thread while studio's 64² maps arrive and its lights are taken out of them:
// the longest main-thread task and the lights' timings (state().lights). A/B tool, not a test:
//   node tests/lights_thread.mjs      (after a build; serves web/dist with web/serve.sh)
import { chromium } from 'playwright-core';
import { startServe } from './serve.mjs';

const base = await startServe();
const browser = await chromium.launch({ executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium', args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'] });
const p = await browser.newPage({ viewport: { width: 390, height: 844 } });
await p.goto(`${base}/?size=${process.env.SIZE ?? 64}&backend=cpu`);
const idle = () => p.waitForFunction(() => { const s = window.envlight?.state(); return s?.maps && !s.maps.quick && !s.job && !s.lightsPending; }, null, { timeout: 300000 });
await idle();
for (const room of (process.env.ROOMS ?? 'studio,sky').split(',')) {
  await p.evaluate(() => {
    window.__long = [];
    window.__obs?.disconnect();
    window.__obs = new PerformanceObserver((l) => window.__long.push(...l.getEntries().map((e) => e.duration)));
    window.__obs.observe({ type: 'longtask' });
  });
  await p.click('#samples-open');
  await p.click(`#samples button[data-hdri=${room}]`);
  await p.waitForFunction((f) => { const s = window.envlight.state(); return s.maps?.file === f && !s.maps.quick && !s.job && s.lights; }, `${room}.exr`, { timeout: 300000 });
  await p.waitForTimeout(300);
  const r = await p.evaluate(() => ({ lights: window.envlight.state().lights, size: window.envlight.state().maps.size, long: window.__long.slice().sort((a, b) => b - a).slice(0, 3).map(Math.round) }));
  console.log(`${room} ${r.size}²: lights ${r.lights.count}, search ${r.lights.ms.toFixed(0)} ms, subtraction ${r.lights.removeMs.toFixed(0)} ms (${r.lights.maps ?? 'two'} maps); the page's longest tasks ${r.long.join(', ')} ms`);
}
await browser.close();
process.exit(0);
