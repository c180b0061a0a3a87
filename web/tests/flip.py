"""Mean FLIP (NVIDIA's ꟻLIP, the flip-evaluator package) between a reference and a test PNG.

    python flip.py REFERENCE.png TEST.png DIFF.png [X0,Y0,X1,Y1 [THRESHOLD]]
prints {"mean": …, "max": …, "above_0.5": …} as JSON for the whole image and, given a box, for
that box ("box_mean", "box_max"), and writes the magma-coloured error map to DIFF.png (the browser
test keeps it on failure) — given a THRESHOLD, only when a mean exceeds it (the colouring is a
second FLIP evaluation: seconds on a phone-sized screenshot; DIFF "-" writes none). Identical
images have FLIP 0 everywhere by definition: they skip the evaluation (the browser tests' usual
case; it took 1–4 s a screenshot on the 2-core VM).
LDR, sRGB inputs, the default 67 pixels per degree. Needs flip-evaluator, numpy and pillow
(web/test.sh installs them into target/flip-venv).
"""
import json
import sys

import flip_evaluator as flip
import numpy as np
from PIL import Image


def load(p):
    return np.asarray(Image.open(p).convert("RGB"), dtype=np.float32) / 255.0


ref, test, diff = sys.argv[1:4]
box = [int(v) for v in sys.argv[4].split(",")] if len(sys.argv) > 4 else None
threshold = float(sys.argv[5]) if len(sys.argv) > 5 else None
a, b = load(ref), load(test)
if a.shape != b.shape:
    print(json.dumps({"error": f"{test} is {b.shape[1]}×{b.shape[0]}, the reference {a.shape[1]}×{a.shape[0]}"}))
    sys.exit(2)
if np.array_equal(a, b):
    err, mean = np.zeros(a.shape[:2], dtype=np.float32), 0.0
else:
    err, mean, _ = flip.evaluate(a, b, "LDR", applyMagma=False)
out = {"mean": float(mean), "max": float(np.max(err)), "above_0.5": float(np.mean(err > 0.5))}
if box:
    x0, y0, x1, y1 = box
    e = np.asarray(err)
    e = e.reshape(e.shape[0], e.shape[1], -1)[y0:y1, x0:x1, 0]
    out.update(box=box, box_mean=float(e.mean()) if e.size else None, box_max=float(e.max()) if e.size else None)
if diff != "-" and (threshold is None or out["mean"] > threshold or (out.get("box_mean") or 0) > threshold):
    coloured, _, _ = flip.evaluate(a, b, "LDR", applyMagma=True, computeMeanError=False)
    Image.fromarray((np.clip(coloured, 0, 1) * 255).astype(np.uint8)).save(diff)
print(json.dumps(out))
