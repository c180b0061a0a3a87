"""Maps per second of envlight.batch.convolve_dataset with 1 and 2 Ray workers, and the CLI's
per-map time on the same maps as the baseline. Prints a Markdown table.

    python examples/python/bench_batch.py [--maps 20] [--input-size 64] [--size 64]

The maps are the five fixture HDRIs resampled to equirect (2N×N, N = --input-size) at four yaws
each; the job is the default shininess list at --size (angular). Ray's start-up is not timed
(ray.init before the clock), each run writes a fresh output folder.
"""

import argparse
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import ray

import envlight
from envlight import batch

ROOT = Path(__file__).resolve().parents[2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", type=int, default=20)
    ap.add_argument("--input-size", type=int, default=64)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--cli", default=str(ROOT / "target" / "release" / "envlight"))
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="envlight-bench-"))
    try:
        srcs = sorted((ROOT / "fixtures" / "hdri").glob("*.exr"))
        inputs = []
        for i in range(a.maps):
            m = envlight.read_map(srcs[i % len(srcs)])
            p = tmp / f"map{i:03d}.exr"
            envlight.write_map(p, envlight.convert(m, "equirect", a.input_size, out_yaw=37.0 * i))
            inputs.append(p)
        # CLI baseline: one process per map, all cores each (what a shell loop would do).
        t0 = time.perf_counter()
        for p in inputs:
            subprocess.run([a.cli, "convolve", str(p), "--out", str(tmp / "cli" / p.stem), "--size",
                            str(a.size), "--backend", "cpu", "--quiet"], check=True, capture_output=True)
        cli_per_map = (time.perf_counter() - t0) / len(inputs)
        rows = []
        for workers in (1, 2):
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
            try:
                r = batch.convolve_dataset(inputs, tmp / f"ray{workers}", size=a.size, progress=False)
                assert len(r.done) == len(inputs), r.failed
                rows.append((workers, r.wall_seconds, r.maps_per_second))
            finally:
                ray.shutdown()
        print(f"{a.maps} maps {2 * a.input_size}×{a.input_size} equirect → {a.size}² angular, "
              f"shininess 1,5,20,60,160, {os.cpu_count()} cores")
        print()
        print("| run | wall (s) | maps/s | s per map |")
        print("|---|---:|---:|---:|")
        print(f"| CLI, one `envlight convolve` per map (all cores) | {cli_per_map * a.maps:.2f} | "
              f"{1 / cli_per_map:.2f} | {cli_per_map:.3f} |")
        for w, wall, mps in rows:
            print(f"| envlight.batch, {w} Ray worker{'s' if w > 1 else ''} (1 thread each) | {wall:.2f} | "
                  f"{mps:.2f} | {wall / a.maps:.3f} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
