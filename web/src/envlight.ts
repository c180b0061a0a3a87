// The wasm package, loaded lazily on first use (its size is reported by build-wasm.sh).
import type * as Pkg from './pkg/envlight_wasm.js';

export type Wasm = typeof Pkg;
let loading: Promise<Wasm> | null = null;

export function wasm(): Promise<Wasm> {
  if (!loading) {
    loading = (async () => {
      const m = await import('./pkg/envlight_wasm.js');
      await m.default();
      return m as unknown as Wasm;
    })();
  }
  return loading;
}

export type Backend = 'auto' | 'webgpu' | 'webgl2' | 'cpu';

export interface Result {
  maps: Pkg.Maps;
  backend: string;
  adapter: string;
  seconds: number;
  /** Why auto skipped the back ends before this one ("" if it did not). */
  skipped: string;
}

const devices = new Map<string, Promise<Pkg.Gpu>>();

/** Opens (once) a GPU device on `b`. */
export async function gpu(b: 'webgpu' | 'webgl2'): Promise<Pkg.Gpu> {
  const w = await wasm();
  if (!devices.has(b)) {
    const p = w.Gpu.open(b);
    devices.set(b, p);
    p.catch(() => devices.delete(b));
  }
  return devices.get(b)!;
}

/** Convolves `map` on `backend` (auto: WebGPU, else WebGL2, else the CPU), with progress. */
export async function convolve(
  map: Pkg.Map,
  size: number,
  shininess: number[],
  backend: Backend,
  progress: (done: number, total: number) => void = () => {},
  variant = 'auto',
): Promise<Result> {
  const w = await wasm();
  const t0 = performance.now();
  const order: Backend[] = backend === 'auto' ? ['webgpu', 'webgl2', 'cpu'] : [backend];
  const errors: string[] = [];
  for (const b of order) {
    try {
      if (b === 'cpu') {
        const maps = w.convolveCpu(map, 'angular', size, new Float64Array(shininess));
        return { maps, backend: 'cpu', adapter: 'CPU (wasm, one thread)', seconds: (performance.now() - t0) / 1e3, skipped: errors.join('; ') };
      }
      const dev = await gpu(b);
      const maps = (await dev.convolve(map, 'angular', size, new Float64Array(shininess), variant, progress)) as Pkg.Maps;
      const rep = JSON.parse(dev.report());
      return {
        maps,
        backend: b,
        adapter: `${rep.chosen.name || 'adapter name not exposed by the browser'} (${rep.chosen.backend})`,
        seconds: (performance.now() - t0) / 1e3,
        skipped: errors.join('; '),
      };
    } catch (e) {
      errors.push(`${b}: ${(e as Error).message ?? e}`);
    }
  }
  throw new Error(`no back end could compute the maps: ${errors.join('; ')}`);
}
