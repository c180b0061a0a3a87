// The user's server (web/serve.sh, serving web/dist) on a free local port, for the dev tools
// (review.mjs, lights_thread.mjs); killed when the process exits. Returns its base URL.
import { createServer } from 'node:http';
import { spawn } from 'node:child_process';
import { join, resolve } from 'node:path';

export async function startServe() {
  const web = resolve(import.meta.dirname, '..');
  const port = await new Promise((r) => {
    const s = createServer().listen(0, '127.0.0.1', () => {
      const p = s.address().port;
      s.close(() => r(p));
    });
  });
  const preview = spawn('bash', [join(web, 'serve.sh'), String(port), '127.0.0.1'], { stdio: 'ignore', detached: true });
  process.on('exit', () => {
    try {
      process.kill(-preview.pid);
    } catch {}
  });
  const base = `http://127.0.0.1:${port}`;
  for (let i = 0; ; i++) {
    try {
      if ((await fetch(`${base}/`)).ok) break;
    } catch {}
    if (i > 300) throw new Error('serve.sh did not start');
    await new Promise((r) => setTimeout(r, 100));
  }
  return base;
}
