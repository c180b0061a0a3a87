#!/usr/bin/env python3
"""Write the held-out capture maps (issue 15): the 13 CC0 HDRIs of npm `@pmndrs/assets` that are NOT
envlight's fixtures, as ZIP-compressed half-float EXRs, for `envlight eval-capture`.

The fixtures (studio, venice, sky, hall, esplanade; scripts/make_fixtures.py) were used to tune and
diagnose the capture pipeline, so they are no evidence of how it does on scenes it has not seen.
The EXRs are not committed (same source, same decoding as make_fixtures.py: DWAB decoded with the
Python `openexr` package, values untouched, ZIP re-encoded); regenerate them with

    npm install @pmndrs/assets     (in some folder; pass it with --npm-dir)
    python3 -m venv VENV && VENV/bin/pip install openexr numpy
    VENV/bin/python scripts/make_heldout.py --npm-dir FOLDER --out /tmp/heldout
"""
import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from make_fixtures import NAMES as FIXTURES, load_js  # noqa: E402

import numpy as np  # noqa: E402
import OpenEXR  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--npm-dir", default=".", help="folder holding node_modules/@pmndrs/assets")
    ap.add_argument("--out", default="/tmp/heldout")
    args = ap.parse_args()
    hdri = pathlib.Path(args.npm_dir) / "node_modules" / "@pmndrs" / "assets" / "hdri"
    names = sorted(p.name[: -len(".exr.js")] for p in hdri.glob("*.exr.js"))
    held = [n for n in names if n not in FIXTURES]
    missing = [n for n in FIXTURES if n not in names]
    if missing or not held:
        raise SystemExit(f"{hdri}: unexpected contents (fixtures missing: {missing}, others: {held})")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "_tmp_dwab.exr"
    for name in held:
        tmp.write_bytes(load_js(hdri / f"{name}.exr.js"))
        with OpenEXR.File(str(tmp)) as f:
            rgb = f.channels()["RGB"].pixels.astype(np.float16)
        header = {
            "compression": OpenEXR.ZIP_COMPRESSION,
            "type": OpenEXR.scanlineimage,
            "envlight:layout": "equirect",
            "envlight:source": f"npm @pmndrs/assets hdri/{name}.exr.js (CC0), DWAB decoded, ZIP re-encoded",
        }
        dst = out / f"{name}.exr"
        with OpenEXR.File(header, {"RGB": rgb}) as f:
            f.write(str(dst))
        neg = int((rgb < 0).sum())
        print(f"{dst}: {rgb.shape[1]}x{rgb.shape[0]} max {float(rgb.max()):.1f} min {float(rgb.min()):.1f} negative {neg}")
    tmp.unlink()
    print(f"{len(held)} held-out maps: {' '.join(held)}")


if __name__ == "__main__":
    main()
