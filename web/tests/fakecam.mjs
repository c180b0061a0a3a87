// A still "room" for Chromium's fake camera (--use-file-for-fake-video-capture): one Y4M frame,
// which Chromium repeats, so the camera image is the same on every run. A wall with a soft light
// gradient over a grey tiled floor whose horizon sits at the image's 45 % line.
import { writeFile } from 'node:fs/promises';

export async function writeRoomY4m(path, w = 640, h = 480) {
  const rgb = (x, y) => {
    const horizon = 0.45 * h;
    if (y < horizon) {
      const t = y / horizon;
      const g = 0.55 + 0.35 * Math.exp(-(((x - 0.7 * w) / (0.25 * w)) ** 2)) - 0.15 * t;
      return [255 * g, 235 * g, 205 * g];
    }
    // Floor: perspective tiles (rows closer together towards the horizon).
    const d = (y - horizon) / (h - horizon);
    const z = 1 / Math.max(d, 1e-3);
    const u = ((x - w / 2) / w) * z * 2;
    const tile = (Math.floor(u) + Math.floor(z * 2)) & 1;
    const v = tile ? 150 : 120;
    return [v, v * 0.97, v * 0.92];
  };
  const Y = Buffer.alloc(w * h);
  const U = Buffer.alloc((w / 2) * (h / 2));
  const V = Buffer.alloc((w / 2) * (h / 2));
  for (let y = 0; y < h; y++) {
    for (let x = 0; x < w; x++) {
      const [r, g, b] = rgb(x, y);
      Y[y * w + x] = Math.round(Math.min(255, Math.max(0, 0.299 * r + 0.587 * g + 0.114 * b)));
    }
  }
  for (let y = 0; y < h / 2; y++) {
    for (let x = 0; x < w / 2; x++) {
      const [r, g, b] = rgb(2 * x + 0.5, 2 * y + 0.5);
      U[y * (w / 2) + x] = Math.round(Math.min(255, Math.max(0, 128 - 0.168736 * r - 0.331264 * g + 0.5 * b)));
      V[y * (w / 2) + x] = Math.round(Math.min(255, Math.max(0, 128 + 0.5 * r - 0.418688 * g - 0.081312 * b)));
    }
  }
  const head = Buffer.from(`YUV4MPEG2 W${w} H${h} F30:1 Ip A1:1 C420jpeg\nFRAME\n`);
  await writeFile(path, Buffer.concat([head, Y, U, V]));
}
