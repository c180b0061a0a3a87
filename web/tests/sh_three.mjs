// three.js reads envlight's SH probe (issue 17, part 3), in node — three's math needs no browser:
// `envlight export HDRI --sh three` → lightprobe.json, loaded by three's own ObjectLoader into a
// LightProbe; three's SphericalHarmonics3.getIrradianceAt(n) (π·Ed, its basis and constants) at the
// manifest's check normals (engine y-up frame) must equal envlight's SH irradiance to three's
// 6-digit constants (no convention error: basis, order, normalisation, frame), and its difference
// from envlight's exact irradiance must be the SH truncation error the CLI measured in Rust.
// Run: node web/tests/sh_three.mjs (after `cargo build --release -p envlight-cli`).
import * as THREE from 'three';
import { execFileSync } from 'node:child_process';
import { mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';

const web = resolve(import.meta.dirname, '..');
const root = resolve(web, '..');
const envlight = join(root, 'target/release/envlight');
const tmp = mkdtempSync(join(tmpdir(), 'envlight-sh-'));
let failures = 0;
const check = (ok, what) => {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures++;
};
const lum = (c) => 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];

console.log('| HDRI | three vs envlight SH (max, rel. to Ed mean) | three vs exact: max rel. | mean rel. | Rust-measured max / mean |');
console.log('|---|---|---|---|---|');
try {
  for (const name of ['venice', 'sky', 'esplanade']) {
    const dir = join(tmp, name);
    execFileSync(envlight, ['export', join(root, `fixtures/hdri/${name}.exr`), '--sh', 'three', '--out', dir], { stdio: 'pipe' });
    const json = JSON.parse(readFileSync(join(dir, 'lightprobe.json'), 'utf8'));
    const manifest = JSON.parse(readFileSync(join(dir, 'maps.json'), 'utf8'));
    const probe = new THREE.ObjectLoader().parse(json);
    check(probe.isLightProbe === true && probe.sh.coefficients.length === 9, `${name}: ObjectLoader gives a LightProbe with 9 coefficients`);
    const normals = manifest.sh.check.normals;
    // Scale for the agreement test: the mean of Ed over the sphere (band 0 of the irradiance).
    const dc = lum(probe.sh.coefficients[0].toArray()) * 0.886227 / Math.PI;
    let conv = 0, maxRel = 0, sumRel = 0;
    for (const c of normals) {
      const n = new THREE.Vector3(...c.normal);
      const e = probe.sh.getIrradianceAt(n, new THREE.Vector3()).multiplyScalar(probe.intensity / Math.PI).toArray();
      for (let k = 0; k < 3; k++) conv = Math.max(conv, Math.abs(e[k] - c.sh[k]) / dc);
      const r = Math.abs(lum(e) - lum(c.exact)) / lum(c.exact);
      maxRel = Math.max(maxRel, r);
      sumRel += r;
    }
    const meanRel = sumRel / normals.length;
    const want = manifest.sh.check;
    console.log(`| ${name} | ${conv.toExponential(1)} | ${(100 * maxRel).toFixed(2)}% | ${(100 * meanRel).toFixed(2)}% | ${(100 * want.max_rel_error).toFixed(2)}% / ${(100 * want.mean_rel_error).toFixed(2)}% |`);
    check(conv < 1e-5, `${name}: three.js irradiance = envlight's SH irradiance (${conv.toExponential(2)} of mean Ed)`);
    check(Math.abs(maxRel - want.max_rel_error) < 1e-4 && Math.abs(meanRel - want.mean_rel_error) < 1e-4,
      `${name}: three.js vs exact = the SH truncation error envlight reports`);
    // A frame or convention error would be an O(1) error on every map, far above truncation (the
    // Rust tests bound the latter; venice, sun-less, is the classic few-percent case).
    const [limMax, limMean] = name === 'venice' ? [0.25, 0.03] : [0.8, 0.25];
    check(maxRel < limMax && meanRel < limMean, `${name}: three.js vs exact within the truncation error of order 2`);
  }
} finally {
  rmSync(tmp, { recursive: true, force: true });
}
if (failures) {
  console.log(`${failures} SH check(s) failed`);
  process.exit(1);
}
console.log('SH probe checks passed');
