#!/usr/bin/env python3
"""Writes fixtures/dwa/: small DWAA/DWAB EXRs encoded by OpenEXR, each with OpenEXR's own decode.

    python3 -m venv target/dwa-venv && target/dwa-venv/bin/pip install OpenEXR numpy
    target/dwa-venv/bin/python scripts/make_dwa_fixtures.py

Sources are crops of fixtures/hdri/*.exr (real HDRIs, values well above 1 so both branches of
DWA's nonlinear transfer are hit). For every case NAME the script writes

    fixtures/dwa/NAME.exr       the DWA-compressed file (OpenEXR's encoder)
    fixtures/dwa/NAME.ref.exr   OpenEXR's decode of it, re-encoded losslessly (ZIP), same channels
                                and pixel types

and fixtures/dwa/manifest.txt (one line per case: name compression level channels type size).
crates/envlight-core/tests/dwa.rs decodes each NAME.exr with envlight's DWA decoder and compares
every channel bit for bit with NAME.ref.exr. The OpenEXR version and the CPU's AVX support are
recorded in the manifest: OpenEXR's inverse DCT differs in the last bit between its AVX, SSE2 and
scalar code paths, so the references are those of the machine that made them.
"""
import os
import sys

import numpy as np
import OpenEXR

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(ROOT, "fixtures", "hdri")
OUT = os.path.join(ROOT, "fixtures", "dwa")

COMP = {"dwaa": OpenEXR.DWAA_COMPRESSION, "dwab": OpenEXR.DWAB_COMPRESSION}


def load(name):
    with OpenEXR.File(os.path.join(SRC, name), separate_channels=True) as f:
        ch = f.channels()
        return {k: np.array(v.pixels, dtype=np.float32) for k, v in ch.items()}


def crop(img, x, y, w, h):
    return {k: v[y : y + h, x : x + w].copy() for k, v in img.items()}


def write(path, channels, compression, level=None):
    header = {"compression": compression, "type": OpenEXR.scanlineimage}
    if level is not None:
        header["dwaCompressionLevel"] = float(level)
    with OpenEXR.File(header, dict(channels)) as f:
        f.write(path)


def read(path):
    with OpenEXR.File(path, separate_channels=True) as f:
        return {k: np.array(v.pixels) for k, v in f.channels().items()}


def cases():
    hall = load("hall.exr")
    sky = load("sky.exr")
    studio = load("studio.exr")
    venice = load("venice.exr")
    # (source, x, y, w, h): odd sizes so partial 8x8 blocks and partial DWAA chunks are hit.
    srcs = {
        "hall": crop(hall, 200, 60, 45, 41),
        "sky": crop(sky, 100, 10, 37, 70),
        "studio": crop(studio, 250, 90, 64, 40),
        "venice": crop(venice, 300, 100, 51, 36),
    }
    out = []
    for comp in ("dwaa", "dwab"):
        for level, src in ((45, "hall"), (100, "sky"), (500, "venice")):
            img = srcs[src]
            rgb = {"R": img["R"], "G": img["G"], "B": img["B"]}
            y = 0.2126 * img["R"] + 0.7152 * img["G"] + 0.0722 * img["B"]
            a = np.clip(img["G"] / (1.0 + img["G"]), 0.0, 1.0).astype(np.float32)
            for ty, np_ty in (("half", np.float16), ("float", np.float32)):
                conv = lambda d: {k: v.astype(np_ty) for k, v in d.items()}
                out.append((f"{comp}_{level}_{src}_rgb_{ty}", comp, level, conv(rgb)))
                out.append((f"{comp}_{level}_{src}_y_{ty}", comp, level, conv({"Y": y})))
            rgba = dict(rgb, A=a)
            out.append((f"{comp}_{level}_{src}_rgba_half", comp, level,
                        {k: v.astype(np.float16) for k, v in rgba.items()}))
        # default level (45), an extra untouched-by-rules channel (zlib "UNKNOWN" class) and a
        # layer prefix with its own R,G,B set.
        img = srcs["studio"]
        extra = {
            "R": img["R"].astype(np.float16),
            "G": img["G"].astype(np.float16),
            "B": img["B"].astype(np.float16),
            "Z": (img["R"] * 3.0 + 1.0).astype(np.float32),
            "diffuse.R": img["B"].astype(np.float16),
            "diffuse.G": img["R"].astype(np.float16),
            "diffuse.B": img["G"].astype(np.float16),
        }
        out.append((f"{comp}_default_studio_mixed", comp, None, extra))
    return out


def main():
    os.makedirs(OUT, exist_ok=True)
    lines = []
    for name, comp, level, chans in cases():
        p = os.path.join(OUT, name + ".exr")
        write(p, chans, COMP[comp], level)
        dec = read(p)
        write(os.path.join(OUT, name + ".ref.exr"), dec, OpenEXR.ZIP_COMPRESSION)
        any_ch = next(iter(dec.values()))
        lines.append(
            f"{name} {comp} {level if level is not None else 'default'} "
            f"{','.join(sorted(dec))} {'/'.join(str(v.dtype) for _, v in sorted(dec.items()))} "
            f"{any_ch.shape[1]}x{any_ch.shape[0]}"
        )
    flags = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
    avx = " avx " in flags or " avx\n" in flags
    with open(os.path.join(OUT, "manifest.txt"), "w") as f:
        f.write(f"# OpenEXR (Python) {getattr(OpenEXR, '__version__', '?')}, cpu avx={avx}\n")
        f.write("\n".join(lines) + "\n")
    total = sum(os.path.getsize(os.path.join(OUT, n)) for n in os.listdir(OUT))
    print(f"{len(lines)} cases, {total} bytes in {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
