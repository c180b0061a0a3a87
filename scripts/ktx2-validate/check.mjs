// Checks KTX2 files with npm ktx-parse (an independent reader): cube, DFD colour model and transfer,
// envlight:levels (JSON) and envlight:frame present.
import { read } from 'ktx-parse';
import fs from 'fs';
let bad = 0;
for (const p of process.argv.slice(2)) {
  const c = read(new Uint8Array(fs.readFileSync(p)));
  const dfd = c.dataFormatDescriptor[0];
  const kv = Object.fromEntries(Object.entries(c.keyValue).map(([k, v]) => [k, typeof v === 'string' ? v : new TextDecoder().decode(v)]));
  const ok = c.faceCount === 6 && c.pixelWidth === c.pixelHeight && c.levels.length >= 1 && dfd.colorModel === 1 && dfd.transferFunction === 1 && 'envlight:levels' in kv && 'envlight:frame' in kv;
  JSON.parse(kv['envlight:levels'].replace(/\0$/, ''));
  console.log(`${p}: ktx-parse ok=${ok} vkFormat ${c.vkFormat} ${c.pixelWidth}² faces ${c.faceCount} levels ${c.levels.length} samples ${dfd.samples.length} writer ${kv['KTXwriter']}`);
  if (!ok) bad++;
}
process.exit(bad);
