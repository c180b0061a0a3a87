// A scan in progress, kept in IndexedDB frame by frame (issue: "no lost scan"): the capture
// manifest's header and frame list in one record, each frame's PNG in its own, so a reload or a
// crash loses at most the frame being written. Cleared when the user exports or discards the scan.
export interface StoredHeader {
  image_size: [number, number];
  intrinsics: { fx: number; fy: number; cx: number; cy: number; k1?: number; k2?: number; vignetting?: [number, number] };
  response: string;
  /** Text of the response file when `response` names one. */
  responseText?: string;
  /** Map size the scan merges into. */
  mapSize: number;
}

export interface StoredFrame {
  file: string;
  timestamp: number;
  orientation: { w: number; x: number; y: number; z: number };
  exposure_s?: number;
  gain?: number;
}

const DB = 'envlight';
const META = 'scan';
const FRAMES = 'frames';

function open(): Promise<IDBDatabase> {
  return new Promise((resolve, reject) => {
    const r = indexedDB.open(DB, 1);
    r.onupgradeneeded = () => {
      r.result.createObjectStore(META);
      r.result.createObjectStore(FRAMES);
    };
    r.onsuccess = () => resolve(r.result);
    r.onerror = () => reject(new Error(`IndexedDB: ${r.error?.message ?? 'cannot open'} (the scan is not kept across reloads)`));
  });
}

async function tx<T>(stores: string[], mode: IDBTransactionMode, f: (t: IDBTransaction) => IDBRequest<T> | void): Promise<T | undefined> {
  const db = await open();
  return new Promise((resolve, reject) => {
    const t = db.transaction(stores, mode);
    const req = f(t);
    t.oncomplete = () => {
      db.close();
      resolve(req ? req.result : undefined);
    };
    t.onerror = t.onabort = () => {
      db.close();
      const e = t.error;
      reject(new Error(e?.name === 'QuotaExceededError' ? 'the browser storage is full: export the scan now (it cannot be kept across reloads)' : `IndexedDB: ${e?.message}`));
    };
  });
}

export const store = {
  async begin(h: StoredHeader) {
    await tx([META, FRAMES], 'readwrite', (t) => {
      t.objectStore(FRAMES).clear();
      t.objectStore(META).put({ header: h, frames: [] }, 'current');
    });
  },
  /** Appends a frame: its PNG and its manifest entry, in one transaction. */
  async add(i: number, f: StoredFrame, png: Uint8Array) {
    await tx([META, FRAMES], 'readwrite', (t) => {
      t.objectStore(FRAMES).put(png, i);
      const m = t.objectStore(META);
      const g = m.get('current');
      g.onsuccess = () => {
        const rec = g.result ?? { header: null, frames: [] };
        rec.frames[i] = f;
        m.put(rec, 'current');
      };
    });
  },
  async load(): Promise<{ header: StoredHeader; frames: StoredFrame[] } | null> {
    const rec = await tx<{ header: StoredHeader; frames: StoredFrame[] }>([META], 'readonly', (t) => t.objectStore(META).get('current'));
    return rec && rec.header && rec.frames.length ? rec : null;
  },
  async frame(i: number): Promise<Uint8Array> {
    const b = await tx<Uint8Array>([FRAMES], 'readonly', (t) => t.objectStore(FRAMES).get(i));
    if (!b) throw new Error(`IndexedDB: frame ${i} of the kept scan is missing`);
    return b;
  },
  async clear() {
    await tx([META, FRAMES], 'readwrite', (t) => {
      t.objectStore(META).clear();
      t.objectStore(FRAMES).clear();
    });
  },
};
