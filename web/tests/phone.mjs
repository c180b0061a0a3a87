// A new phone user's frictions (320–390 px wide, devicePixelRatio 2–3), as checks that fail on the
// layout they were reported on:
//  * every visible interactive element's own box ≥ 44×44 CSS px (a checkbox by itself, not by its
//    label; Cancel by its box, not an invisible ::after);
//  * no visible text cut: an element that clips (overflow hidden/clip, an ellipsis, a line clamp)
//    holds all its text, no text box reaches past the screen's sides, a select shows its whole
//    chosen option (its text measured in its own font, plus its padding and arrow);
//  * plain words on the screens a person reads (Material, Settings, Export): none of the reported
//    jargon outside the `.tech` lines and the collapsed technical details;
//  * the same export has the same name in the toolbar's sheet and in Settings; Done is not one of
//    the material presets and does not look like one;
//  * what the scan's "missing" words say, against a coverage map made here (closed form: the upper
//    hemisphere; everything but the west quarter of the horizon band, facing north → "to your left");
//  * a scan stopped at a few % of the sphere says how much is covered and what is missing, and
//    offers Keep scanning / Use it anyway before anything is processed.
// Run by tests/browser.mjs (its ui part); alone: `node tests/phone.mjs` after a build (serves web/dist).
import { join, resolve } from 'node:path';
import { mkdir } from 'node:fs/promises';

/** The reported jargon (and its kin): not in the text a phone user reads. */
export const JARGON = /lobes? as mips|\bmips?\b|\blobes?\b|SH probe|TEXCOORD|pixel products|\(s = \d|\bs = \d|\bAO\b|feature matching|\bworker\b|Phong/i;

/** Facts of the screen as it is (CSS px): small targets, cut text, jargon. */
export function screenFacts(p) {
  return p.evaluate((jargonSrc) => {
    const W = innerWidth;
    const shown = (e) => e.getClientRects().length > 0 && getComputedStyle(e).visibility !== 'hidden' && (!e.closest('dialog') || e.closest('dialog').open);
    const name = (e) => e.id || e.dataset.preset || e.dataset.hdri || (e.getAttribute('aria-label') ?? e.textContent).trim().slice(0, 30) || e.tagName;
    // Interactive: what takes a tap (a file input is covered by its .file box, which is checked).
    const interactive = [...document.querySelectorAll('button, select, input, textarea, a[href], summary, .file, [role=button], [tabindex]:not([tabindex="-1"])')].filter((e) => shown(e) && !(e.tagName === 'INPUT' && e.closest('.file')) && e.tagName !== 'DIALOG' && e.tagName !== 'CANVAS');
    const small = interactive
      .map((e) => [name(e), e.getBoundingClientRect()])
      .filter(([, b]) => b.width < 43.5 || b.height < 43.5)
      .map(([n, b]) => `${n} ${Math.round(b.width)}×${Math.round(b.height)}`);
    const cut = [];
    const g = document.createElement('canvas').getContext('2d');
    for (const e of document.querySelectorAll('body *')) {
      if (!shown(e) || ['SCRIPT', 'STYLE', 'CANVAS', 'VIDEO', 'PROGRESS', 'OPTION', 'INPUT'].includes(e.tagName)) continue;
      const cs = getComputedStyle(e);
      const hasText = [...e.childNodes].some((c) => c.nodeType === 3 && c.textContent.trim());
      if (e.tagName === 'SELECT') {
        const o = e.selectedOptions[0];
        if (!o) continue;
        g.font = `${cs.fontWeight} ${cs.fontSize} ${cs.fontFamily}`;
        // Chrome's menu-list arrow and its gap: ~20 px beside the padding.
        const need = g.measureText(o.text).width + parseFloat(cs.paddingLeft) + parseFloat(cs.paddingRight) + 20;
        if (need > e.clientWidth + 0.5) cut.push(`${name(e)} "${o.text}" needs ${Math.round(need)} px of ${e.clientWidth}`);
        continue;
      }
      if (!hasText) continue;
      const clips = ['hidden', 'clip'].includes(cs.overflowX) || ['hidden', 'clip'].includes(cs.overflowY) || cs.textOverflow === 'ellipsis' || (cs.webkitLineClamp && cs.webkitLineClamp !== 'none');
      if (clips && (e.scrollWidth > e.clientWidth + 1 || e.scrollHeight > e.clientHeight + 1)) cut.push(`${name(e)}: ${e.scrollWidth}×${e.scrollHeight} of ${e.clientWidth}×${e.clientHeight}`);
      else if (e.tagName === 'BUTTON' && e.scrollWidth > e.clientWidth + 1) cut.push(`${name(e)} spills: ${e.scrollWidth} of ${e.clientWidth}`);
      // Text past the screen's sides (not inside a sideways-scrolling box).
      const r = document.createRange();
      r.selectNodeContents(e);
      const b = r.getBoundingClientRect();
      if (b.width && (b.left < -0.5 || b.right > W + 0.5)) cut.push(`${name(e)} off screen: ${Math.round(b.left)}..${Math.round(b.right)} of ${W}`);
    }
    // Words a person reads (not the .tech lines, the technical details or a collapsed <details>).
    const jargon = new RegExp(jargonSrc, 'i');
    const words = [];
    const walk = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
    for (let t; (t = walk.nextNode()); ) {
      const e = t.parentElement;
      if (!e || !t.textContent.trim() || e.closest('.tech, #details, script, style') || !shown(e)) continue;
      const d = e.closest('details');
      if (d && !d.open && e.tagName !== 'SUMMARY') continue;
      const m = t.textContent.match(jargon);
      if (m) words.push(`"${m[0]}" in ${name(e)}`);
    }
    for (const o of document.getElementById('lobe').options) if (jargon.test(o.text)) words.push(`"${o.text}" in the highlight menu`);
    return { small, cut: [...new Set(cut)], words };
  }, JARGON.source);
}

/** The whole check: `browser` (playwright), `base` (the served app), `check(ok, what)`. */
export async function phoneTests({ browser, base, check, out }) {
  const shots = join(out, 'phone');
  await mkdir(shots, { recursive: true });
  const viewports = [
    [320, 640, 2],
    [390, 844, 2],
    [390, 844, 3],
    [320, 640, 3], // last: its scan leaves a job running
  ];
  // One page, loaded once (the engine's load is most of a page's time); each viewport and pixel
  // ratio set on it through the DevTools protocol, as a phone of that size would lay it out.
  const t0 = performance.now();
  const lap = (what) => process.env.PHONE_TIMES && console.log(`  ${what}: ${((performance.now() - t0) / 1e3).toFixed(1)} s`);
  const ctx = await browser.newContext({ viewport: { width: 320, height: 640 }, deviceScaleFactor: 2, isMobile: true, hasTouch: true, permissions: ['camera'] });
  const p = await ctx.newPage();
  const errors = [];
  p.on('pageerror', (e) => errors.push(e.message));
  p.on('dialog', (d) => d.accept());
  const cdp = await ctx.newCDPSession(p);
  try {
    await p.goto(`${base}/?sensors=inject&size=16&backend=cpu`);
    await p.waitForFunction(() => window.envlight?.state().maps || window.envlight?.state().error, null, { timeout: 120000 });
  } catch (e) {
    check(false, `phone: the app did not load: ${e.message.split('\n')[0]}`);
  }
  lap('loaded');
  for (const [width, height, dpr] of viewports) {
    const tag = `${width}x${height}@${dpr}`;
    try {
      await p.setViewportSize({ width, height });
      await cdp.send('Emulation.setDeviceMetricsOverride', { width, height, deviceScaleFactor: dpr, mobile: true });
      const metrics = await p.evaluate(() => [innerWidth, innerHeight, devicePixelRatio]);
      if (metrics.join() !== [width, height, dpr].join()) throw new Error(`the page is ${metrics.join(', ')}, not ${width}×${height} @${dpr}`);
      const screens = [['start screen', await screenFacts(p)]];
      await p.click('#samples-open');
      screens.push(['sample rooms', await screenFacts(p)]);
      await p.click('#samples-open');
      await p.click('#material-open');
      screens.push(['material', await screenFacts(p)]);
      // Done: the sheet's action, not a fourth preset (outside the presets' group, styled apart).
      const done = await p.evaluate(() => {
        const d = document.getElementById('material-close');
        const preset = document.querySelector('#material button[data-preset]');
        const group = preset.closest('[role=group]');
        const look = (e) => getComputedStyle(e).backgroundColor + getComputedStyle(e).color;
        return { inGroup: group.contains(d), same: look(d) === look(preset), groupName: group.getAttribute('aria-label') };
      });
      await p.click('#material-close');
      await p.click('#settings-open');
      await p.waitForSelector('#settings[open]');
      screens.push(['settings', await screenFacts(p)]);
      if (width === 390 && dpr === 3) await p.screenshot({ path: join(shots, `settings_${tag}.png`), fullPage: false });
      // The same export, the same name: the sheet's title of each is the start of Settings' button.
      const names = await p.evaluate(() => {
        const first = (id) => document.getElementById(id).firstChild.textContent.trim();
        return [['x-engines', 'export-engines'], ['x-room', 'export-exr'], ['x-room', 'export-hdr'], ['x-capture', 'scan-export'], ['x-maps', 'export']].map(([a, b]) => [first(a), document.getElementById(b).textContent.trim()]);
      });
      await p.click('#settings-close');
      await p.click('#ar-export');
      await p.waitForSelector('#exports[open]');
      screens.push(['export sheet', await screenFacts(p)]);
      await p.click('#exports-close');
      if (width === 320 && dpr === 2) {
        // Negative control: the reported layout's rules (the toolbar's equal shares, the 22 px
        // checkbox, the status line's two-line clamp) put back: the same checks must catch them.
        const old = await p.addStyleTag({ content: '#toolbar { display: flex !important; flex-wrap: nowrap !important; } #toolbar > * { flex: 1 !important; padding: 0 6px !important; } #toolbar select { min-width: 0 !important; } #settings input[type=checkbox] { appearance: auto !important; width: 22px !important; height: 22px !important; margin: 0 !important; } #status { -webkit-line-clamp: 2 !important; font-size: 14px !important; }' });
        const line = await p.evaluate(() => document.getElementById('status').textContent);
        await p.evaluate(() => (document.getElementById('status').textContent = 'Kept scan restored: 24 frames. Scan this room goes on scanning; Stop lights the model with it and this line is longer than two lines'));
        const home = await screenFacts(p);
        await p.click('#settings-open');
        await p.waitForSelector('#settings[open]');
        const sheet = await screenFacts(p);
        await p.click('#settings-close');
        await p.evaluate(([el, line]) => (el.remove(), (document.getElementById('status').textContent = line)), [old, line]);
        const caught = home.cut.some((c) => /^model /.test(c)) && home.cut.some((c) => /^status/.test(c)) && sheet.small.some((c) => /^drift /.test(c));
        check(caught, `negative control at ${tag}: the reported layout's rules put back are caught: cut ${JSON.stringify(home.cut)}, under 44 ${JSON.stringify(sheet.small.filter((c) => /drift/.test(c)))}`);
      }
      lap('screens');
      const bad = screens.filter(([, f]) => f.small.length || f.cut.length || f.words.length);
      check(!bad.length && !errors.length,
        `phone ${tag}: ${bad.length ? bad.map(([w, f]) => `${w}: under 44×44 ${JSON.stringify(f.small)}, cut ${JSON.stringify(f.cut)}, jargon ${JSON.stringify(f.words)}`).join('; ') : 'every control ≥ 44×44 CSS px, no text cut, plain words'} on ${screens.map(([w]) => w).join(', ')}${errors.length ? ` — page errors: ${errors.join('; ')}` : ''}`);
      const mismatched = names.filter(([a, b]) => !b.startsWith(a));
      check(!mismatched.length && !done.inGroup && !done.same,
        `phone ${tag}: each export has one name in the Export sheet and in Settings (${mismatched.length ? `differ: ${JSON.stringify(mismatched)}` : names.map(([a]) => `"${a}"`).filter((v, i, x) => x.indexOf(v) === i).join(', ')}); Done is ${done.inGroup ? 'inside' : 'outside'} the "${done.groupName}" group and ${done.same ? 'looks like' : 'looks unlike'} a preset`);
      if (width === 390 && dpr === 3) {
        // The "missing" words against a closed-form coverage map (angular layout: u, v → r, θ = πr).
        const parts = await p.evaluate(() => {
          const n = 64;
          const mk = (keep) => {
            const cov = new Array(3 * n * n).fill(0);
            for (let j = 0; j < n; j++)
              for (let i = 0; i < n; i++) {
                const u = (2 * (i + 0.5)) / n - 1;
                const v = 1 - (2 * (j + 0.5)) / n;
                const r = Math.hypot(u, v);
                if (r > 1) continue;
                const s = r > 1e-9 ? Math.sin(Math.PI * r) / r : 0;
                if (keep(u * s, v * s, Math.cos(Math.PI * r))) cov[3 * (j * n + i) + 1] = 1;
              }
            return cov;
          };
          const upper = window.envlight.missingParts(mk((x, y, z) => z > 0), n, [0, 0.9, -0.43]);
          // Everything but the horizon band's west quarter (azimuth 135°..225° from east), facing north.
          const west = (x, y, z) => Math.abs(z) <= 0.5 && Math.abs((((Math.atan2(y, x) * 180) / Math.PI + 360) % 360) - 180) < 45;
          const noWest = window.envlight.missingParts(mk((x, y, z) => !west(x, y, z)), n, [0, 1, 0]);
          return { upper, noWest };
        });
        const u = parts.upper.parts.map((q) => q.missing);
        const w = parts.noWest.parts.map((q) => q.missing);
        // Oracles: the upper hemisphere is half the sphere; overhead all covered, below none, each
        // band quarter half; the west quarter is 1/8 of the sphere, "to your left" when facing north.
        check(Math.abs(parts.upper.covered - 0.5) < 0.02 && u[0] < 0.02 && u[1] > 0.98 && u.slice(2).every((m) => Math.abs(m - 0.5) < 0.04) && /floor below you \(100\s%/.test(parts.upper.text) &&
          Math.abs(parts.noWest.covered - 0.875) < 0.02 && w[3] > 0.95 && w.filter((m, i) => i !== 3).every((m) => m < 0.03) && /^Missing: what is to your left \(\d+\s% of it\)\.$/.test(parts.noWest.text),
          `what a scan is missing, closed form: the upper hemisphere covered ${parts.upper.covered.toFixed(3)} (0.5), missing by part ${u.map((m) => m.toFixed(2)).join('/')} (overhead 0, below 1, the band's quarters 0.5): "${parts.upper.text}"; all but the west quarter of the band, facing north: covered ${parts.noWest.covered.toFixed(3)} (0.875): "${parts.noWest.text}"`);
      }
      if (width === 320 && dpr === 3) {
        // A scan stopped early (one still view: a few % of the sphere): it says how much and what
        // is missing, and asks before anything is processed.
        await p.evaluate(() => window.envlight.setOrientation([Math.cos(Math.PI / 6), Math.sin(Math.PI / 6), 0, 0])); // 30° below the horizon, facing north
        await p.click('#scan-start');
        await p.waitForFunction(() => (window.envlight.state().scanning && window.envlight.state().coverage > 0) || window.envlight.state().error, null, { timeout: 60000 });
        await p.click('#scan-stop');
        await p.waitForSelector('#covercheck:not([hidden])', { timeout: 10000 });
        const asked = await p.evaluate(() => ({ s: window.envlight.state(), title: document.getElementById('covercheck-title').textContent, text: document.getElementById('covercheck-text').textContent, stop: !document.getElementById('scanbar').hidden }));
        const facts = await screenFacts(p);
        await p.screenshot({ path: join(shots, `covercheck_${tag}.png`) });
        const pct = Math.floor(100 * asked.s.coverage);
        await p.click('#cover-more');
        const more = await p.evaluate(() => ({ scanning: window.envlight.state().scanning, hidden: document.getElementById('covercheck').hidden, stop: !document.getElementById('scanbar').hidden }));
        await p.click('#scan-stop');
        await p.waitForSelector('#covercheck:not([hidden])', { timeout: 10000 });
        await p.click('#cover-go');
        await p.waitForFunction(() => !window.envlight.state().scanning || window.envlight.state().error, null, { timeout: 30000 });
        const gone = await p.evaluate(() => ({ s: window.envlight.state(), hidden: document.getElementById('covercheck').hidden }));
        check(asked.s.scanning && !asked.s.error && asked.title.replace(/\u00a0/g, ' ').includes(`${pct} % of the room`) && /^Missing: nearly everything; only part of .*in front of you.* is scanned\./.test(asked.text) && !asked.stop &&
          !facts.small.length && !facts.cut.length && more.scanning && more.hidden && more.stop && !gone.s.scanning && gone.hidden && !gone.s.error,
          `phone ${tag}: Stop at ${(100 * asked.s.coverage).toFixed(1)} % asks first, still scanning: "${asked.title}" — "${asked.text}" (controls under 44: ${JSON.stringify(facts.small)}, cut: ${JSON.stringify(facts.cut)}); Keep scanning goes on (scanning ${more.scanning}, Stop shown ${more.stop}); Use it anyway stops it (scanning ${gone.s.scanning}: "${gone.s.line}")${gone.s.error ? ' — error: ' + gone.s.error : ''}`);
      }
    } catch (e) {
      check(false, `phone ${tag}: ${e.message.split('\n')[0]}`);
    }
    lap(tag);
  }
  await ctx.close();
}

// Alone: serves web/dist, launches Chromium with the fake camera, runs the checks.
if (import.meta.url === `file://${process.argv[1]}`) {
  const { chromium } = await import('playwright-core');
  const { startServe } = await import('./serve.mjs');
  const { writeRoomY4m } = await import('./fakecam.mjs');
  const web = resolve(import.meta.dirname, '..');
  const out = join(web, 'test-output');
  await mkdir(out, { recursive: true });
  const room = join(out, 'phone_room.y4m');
  await writeRoomY4m(room);
  const base = await startServe();
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu', '--ignore-gpu-blocklist', '--use-fake-device-for-media-stream', `--use-file-for-fake-video-capture=${room}`],
  });
  let failed = 0;
  const t0 = performance.now();
  await phoneTests({ browser, base, out, check: (ok, what) => (console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`), ok || failed++) });
  console.log(`phone checks: ${((performance.now() - t0) / 1e3).toFixed(1)} s`);
  await browser.close();
  process.exit(failed ? 1 : 0);
}
