// The split CPU fast method's checks (envlight.ts splitConvolve, envlight-wasm split.rs), on a
// page of the app in test mode: run by tests/split.mjs and tests/browser.mjs. `input(n)` is the URL
// of venice as an n² angular map (256 and 1024).
export const app = [1, 5, 10, 20, 40, 60, 100, 160];

export async function splitChecks(page, input, check) {
  // Cancel mid-job: every worker of the job stopped (none left running), the job ends as cancelled.
  const c = await page.evaluate((o) => window.envlight.cancelSplit(o), { input: input(1024), size: 256, shininess: app, workers: 3, afterMs: 1500 });
  const job = (names) => names.filter((n) => /^convolve(\+\d+)?$/.test(n));
  check(job(c.before).length === 3 && job(c.after).length === 0 && c.ended === 'cancelled', `Cancel stops every worker of a split job: running before ${job(c.before).join(', ')}; after: ${job(c.after).join(', ') || 'none'}; the job ${c.ended}`);
  // 256² in keeps the checks short; 128² out has 51 units of work (4 lanes × 64 blocks each).
  // (After the Cancel: a new job starts fresh workers.) s = 0.5 is summed by the exact kernel,
  // which the split does not reproduce: that job runs whole in one worker, the same maps.
  for (const [shininess, workers] of [[app, 2], [app, 3], [[0, 2, 10, 300], 2], [[0.5, 10], 2]]) {
    const r = await page.evaluate((o) => window.envlight.compareSplit(o), { input: input(256), size: 128, shininess, workers });
    const used = shininess.includes(0.5) ? 'in a worker' : `${workers} workers`;
    check(r.differ === 0 && r.values > 0 && r.maps === shininess.length + 1 && r.adapter.includes(used), `split over ${workers} workers = one worker bit for bit, s = ${shininess.join(', ')}: ${r.differ} of ${r.values} values differ (${r.adapter})`);
    check(r.sameJson, `  and maps.json is the same text`);
  }
}
