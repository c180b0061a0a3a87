#!/usr/bin/env python3
"""Regenerate envlight's HDR fixtures from npm `@pmndrs/assets` (CC0).

The npm package ships 512x256 equirect maps as base64 EXR inside `hdri/<name>.exr.js`, DWAB-compressed,
which the Rust `exr` crate cannot decode. This script decodes them with the Python `openexr` package and
re-encodes them losslessly (ZIP, half float, values untouched — the DWAB ringing leaves negative values
around bright suns, which envlight must count and clamp, so they are kept on purpose). It also keeps one
original DWAB file as a bad-input fixture.

    npm install @pmndrs/assets     (in some folder; pass it with --npm-dir)
    pip install openexr numpy
    python3 scripts/make_fixtures.py --npm-dir /path/with/node_modules
"""
import argparse
import base64
import pathlib
import re

import numpy as np
import OpenEXR

NAMES = ["studio", "venice", "sky", "hall", "esplanade"]


def load_js(path: pathlib.Path) -> bytes:
    text = path.read_text()
    m = re.search(r"base64,([A-Za-z0-9+/=]+)", text)
    if not m:
        raise SystemExit(f"{path}: no base64 EXR payload found")
    return base64.b64decode(m.group(1))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--npm-dir", default=".", help="folder holding node_modules/@pmndrs/assets")
    ap.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parent.parent / "fixtures"))
    args = ap.parse_args()
    hdri = pathlib.Path(args.npm_dir) / "node_modules" / "@pmndrs" / "assets" / "hdri"
    out = pathlib.Path(args.out)
    (out / "hdri").mkdir(parents=True, exist_ok=True)
    (out / "bad").mkdir(parents=True, exist_ok=True)
    tmp = out / "bad" / "_tmp_dwab.exr"
    for name in NAMES:
        raw = load_js(hdri / f"{name}.exr.js")
        if name == "studio":
            (out / "bad" / "studio_dwab.exr").write_bytes(raw)
        tmp.write_bytes(raw)
        with OpenEXR.File(str(tmp)) as f:
            ch = f.channels()
            rgb = ch["RGB"].pixels.astype(np.float16)  # openexr groups R,G,B into one array
        header = {
            "compression": OpenEXR.ZIP_COMPRESSION,
            "type": OpenEXR.scanlineimage,
            "envlight:layout": "equirect",
            "envlight:source": f"npm @pmndrs/assets hdri/{name}.exr.js (CC0), DWAB decoded, ZIP re-encoded",
        }
        dst = out / "hdri" / f"{name}.exr"
        with OpenEXR.File(header, {"RGB": rgb}) as f:
            f.write(str(dst))
        neg = int((rgb < 0).sum())
        print(f"{dst}: {rgb.shape[1]}x{rgb.shape[0]} max {float(rgb.max()):.1f} min {float(rgb.min()):.1f} negative {neg}")
    tmp.unlink()


if __name__ == "__main__":
    main()
