"""Maps per second of envlight.batch.convolve_dataset (or, with --job render, of
render_dataset: a relighting dataset) with 1 and 2 Ray workers, and the CLI's per-map time on the
same maps as the baseline. Prints a Markdown table.

    python examples/python/bench_batch.py [--maps 20] [--input-size 64] [--size 64]
    python examples/python/bench_batch.py --job render [--maps 8] [--width 160]

--job render: a sphere and a teapot on a real table (`SCENE` below), --width×(3/4) pixels, 2×2
samples per pixel, 64 AO directions, cube maps of --size/4 per face (the scene's environment.size);
the CLI baseline runs `envlight render` once per map on a scene file naming that map.

The maps are the five fixture HDRIs resampled to equirect (2N×N, N = --input-size) at four yaws
each; the job is the default shininess list at --size (angular). Ray's start-up is not timed
(ray.init before the clock), each run writes a fresh output folder.
"""

import argparse
import json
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

SCENE = {
    "environment": {"map": "set-per-map.exr", "size": 16},
    "camera": {"width": 160, "height": 120, "vfov_deg": 40, "position": [0, -3, 1.2], "look_at": [0, 0, 0.3]},
    "objects": [
        {"name": "ball", "shape": {"kind": "sphere", "radius": 0.35}, "transform": {"translate": [-0.4, 0, 0.35]},
         "material": {"kd": [0.5, 0.3, 0.2], "ks": [0.3, 0.3, 0.3], "shininess": 20}},
        {"name": "pot", "shape": {"kind": "teapot"}, "fit": 0.6, "transform": {"translate": [0.45, 0, 0]},
         "material": {"kd": [0.2, 0.3, 0.5], "ks": [0.4, 0.4, 0.4], "shininess": 60}},
        {"name": "table", "shape": {"kind": "box", "size": [2, 1.2, 0.05]}, "real": True,
         "transform": {"translate": [0, 0, -0.025]}},
    ],
    "ao": {"samples": 64, "lightmap_size": 64},
    "render": {"aa": 2},
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", type=int, default=20)
    ap.add_argument("--input-size", type=int, default=64)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--cli", default=str(ROOT / "target" / "release" / "envlight"))
    ap.add_argument("--job", choices=["convolve", "render"], default="convolve")
    ap.add_argument("--width", type=int, default=160)
    a = ap.parse_args()
    if a.job == "render":
        SCENE["camera"]["width"], SCENE["camera"]["height"] = a.width, a.width * 3 // 4
        SCENE["environment"]["size"] = max(1, a.size // 4)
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
        scene = tmp / "scene.json"
        scene.write_text(json.dumps(SCENE))
        t0 = time.perf_counter()
        for p in inputs:
            if a.job == "render":
                sp = tmp / f"{p.stem}.scene.json"
                sp.write_text(json.dumps(dict(SCENE, environment=dict(SCENE["environment"], map=str(p)))))
                (tmp / "cli").mkdir(exist_ok=True)
                cmd = [a.cli, "render", str(sp), "--out", str(tmp / "cli" / f"{p.stem}.png"), "--quiet"]
            else:
                cmd = [a.cli, "convolve", str(p), "--out", str(tmp / "cli" / p.stem), "--size",
                       str(a.size), "--backend", "cpu", "--quiet"]
            subprocess.run(cmd, check=True, capture_output=True)
        cli_per_map = (time.perf_counter() - t0) / len(inputs)
        rows = []
        for workers in (1, 2):
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
            try:
                if a.job == "render":
                    r = batch.render_dataset(inputs, scene, tmp / f"ray{workers}", progress=False)
                else:
                    r = batch.convolve_dataset(inputs, tmp / f"ray{workers}", size=a.size, progress=False)
                assert len(r.done) == len(inputs), r.failed
                rows.append((workers, r.wall_seconds, r.maps_per_second))
            finally:
                ray.shutdown()
        if a.job == "render":
            c = SCENE["camera"]
            print(f"{a.maps} maps {2 * a.input_size}×{a.input_size} equirect, each convolved (exact, "
                  f"{SCENE['environment']['size']}² cube faces, s = 20, 60) and the scene rendered at "
                  f"{c['width']}×{c['height']}, 2×2 spp, 64 AO directions; {os.cpu_count()} cores")
        else:
            print(f"{a.maps} maps {2 * a.input_size}×{a.input_size} equirect → {a.size}² angular, "
                  f"shininess 1,5,20,60,160, {os.cpu_count()} cores")
        print()
        print("| run | wall (s) | maps/s | s per map |")
        print("|---|---:|---:|---:|")
        print(f"| CLI, one `envlight {a.job}` per map (all cores) | {cli_per_map * a.maps:.2f} | "
              f"{1 / cli_per_map:.2f} | {cli_per_map:.3f} |")
        for w, wall, mps in rows:
            print(f"| envlight.batch, {w} Ray worker{'s' if w > 1 else ''} (1 thread each) | {wall:.2f} | "
                  f"{mps:.2f} | {wall / a.maps:.3f} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
