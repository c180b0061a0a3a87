// Checks KTX2 files with npm ktx-parse (an independent reader): cube, DFD colour model and transfer,
// the DFD's samples for the vkFormat (97/109: R, G, B, A signed floats of 16/32 bits; 122
// B10G11R11_UFLOAT_PACK32: R [0, 11), G [11, 22), B [22, 32) unsigned floats, 4 bytes per texel),
// envlight:levels (JSON) and envlight:frame present.
import { read } from 'ktx-parse';
import fs from 'fs';
let bad = 0;
for (const p of process.argv.slice(2)) {
  const c = read(new Uint8Array(fs.readFileSync(p)));
  const dfd = c.dataFormatDescriptor[0];
  const kv = Object.fromEntries(Object.entries(c.keyValue).map(([k, v]) => [k, typeof v === 'string' ? v : new TextDecoder().decode(v)]));
  const want = { 97: [[0, 16, 0], [16, 16, 1], [32, 16, 2], [48, 16, 15]], 109: [[0, 32, 0], [32, 32, 1], [64, 32, 2], [96, 32, 15]], 122: [[0, 11, 0], [11, 11, 1], [22, 10, 2]] }[c.vkFormat];
  const signed = c.vkFormat !== 122;
  const samplesOk = !!want && dfd.samples.length === want.length && dfd.bytesPlane[0] === (c.vkFormat === 122 ? 4 : want.length * want[0][1] / 8) && dfd.samples.every((s, i) =>
    s.bitOffset === want[i][0] && s.bitLength === want[i][1] - 1 && (s.channelType & 0xf) === want[i][2] && (s.channelType & 0x80) !== 0 && ((s.channelType & 0x40) !== 0) === signed);
  const ok = samplesOk && c.faceCount === 6 && c.pixelWidth === c.pixelHeight && c.levels.length >= 1 && dfd.colorModel === 1 && dfd.transferFunction === 1 && 'envlight:levels' in kv && 'envlight:frame' in kv;
  JSON.parse(kv['envlight:levels'].replace(/\0$/, ''));
  console.log(`${p}: ktx-parse ok=${ok} vkFormat ${c.vkFormat} ${c.pixelWidth}² faces ${c.faceCount} levels ${c.levels.length} samples ${dfd.samples.length} writer ${kv['KTXwriter']}`);
  if (!ok) bad++;
}
process.exit(bad);
