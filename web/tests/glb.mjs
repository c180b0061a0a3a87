// A minimal binary glTF (one mesh: a 4-sided pyramid on a square base, indexed, y up) for the
// "load your own .glb" test: written by hand so the test needs no exporter.
// `lightmap`: with a second UV set (TEXCOORD_1, the vertices' x/z mapped to [0, 1]) for an AO
// lightmap (.ao.exr), TEXCOORD_0 holding the same (glTF numbers the sets from 0).
export function pyramidGlb(lightmap = false) {
  const pos = new Float32Array([-0.5, 0, -0.5, 0.5, 0, -0.5, 0.5, 0, 0.5, -0.5, 0, 0.5, 0, 1, 0]);
  const idx = new Uint16Array([0, 1, 2, 0, 2, 3, 0, 4, 1, 1, 4, 2, 2, 4, 3, 3, 4, 0]);
  const uv = new Float32Array([0.05, 0.05, 0.95, 0.05, 0.95, 0.95, 0.05, 0.95, 0.5, 0.5]);
  const idxPad = idx.byteLength + ((4 - (idx.byteLength % 4)) % 4);
  const bin = Buffer.alloc(pos.byteLength + idxPad + (lightmap ? uv.byteLength : 0));
  Buffer.from(pos.buffer).copy(bin, 0);
  Buffer.from(idx.buffer).copy(bin, pos.byteLength);
  if (lightmap) Buffer.from(uv.buffer).copy(bin, pos.byteLength + idxPad);
  const json = {
    asset: { version: '2.0', generator: 'envlight test' },
    scene: 0,
    scenes: [{ nodes: [0] }],
    nodes: [{ mesh: 0, scale: [0.3, 0.3, 0.3] }],
    meshes: [{ primitives: [{ attributes: lightmap ? { POSITION: 0, TEXCOORD_0: 2, TEXCOORD_1: 2 } : { POSITION: 0 }, indices: 1 }] }],
    buffers: [{ byteLength: bin.length }],
    bufferViews: [
      { buffer: 0, byteOffset: 0, byteLength: pos.byteLength, target: 34962 },
      { buffer: 0, byteOffset: pos.byteLength, byteLength: idx.byteLength, target: 34963 },
      ...(lightmap ? [{ buffer: 0, byteOffset: pos.byteLength + idxPad, byteLength: uv.byteLength, target: 34962 }] : []),
    ],
    accessors: [
      { bufferView: 0, componentType: 5126, count: 5, type: 'VEC3', min: [-0.5, 0, -0.5], max: [0.5, 1, 0.5] },
      { bufferView: 1, componentType: 5123, count: idx.length, type: 'SCALAR' },
      ...(lightmap ? [{ bufferView: 2, componentType: 5126, count: 5, type: 'VEC2' }] : []),
    ],
  };
  let j = Buffer.from(JSON.stringify(json));
  j = Buffer.concat([j, Buffer.alloc((4 - (j.length % 4)) % 4, 0x20)]);
  const header = Buffer.alloc(12);
  header.writeUInt32LE(0x46546c67, 0);
  header.writeUInt32LE(2, 4);
  header.writeUInt32LE(12 + 8 + j.length + 8 + bin.length, 8);
  const chunk = (type, data) => {
    const h = Buffer.alloc(8);
    h.writeUInt32LE(data.length, 0);
    h.writeUInt32LE(type, 4);
    return Buffer.concat([h, data]);
  };
  return Buffer.concat([header, chunk(0x4e4f534a, j), chunk(0x004e4942, bin)]);
}
