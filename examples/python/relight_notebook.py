# %% [markdown]
# # Relighting with envlight from Python
# A researcher's first session, cell by cell (runs as a script too: `python relight_notebook.py OUT`):
# read an HDRI, convolve it (paper §3.2), shade a sphere with Eq. 4, check a white furnace, save the
# maps as the CLI's folder. Maps are float32 (H, W, 3) numpy arrays, +z up.

# %%
import sys
from pathlib import Path

import numpy as np

import envlight

root = Path(__file__).resolve().parents[2]
out = Path(sys.argv[1] if len(sys.argv) > 1 else "envlight-notebook-out")

# %% The two lines a researcher types first
env = envlight.read_map(root / "fixtures" / "hdri" / "studio.exr")
maps = envlight.convolve(env, shininess=[1, 20, 160], size=32, backend="cpu")
print(env.layout, env.array.shape, "→", maps.layout, maps.irradiance.shape, "lobes", maps.shininess)
print("quadrature errors:", [round(e["quadrature_error"], 6) for e in maps.report["lobes"]])

# %% Shade a unit sphere seen from +x (camera → surface views), Eq. 4
h = w = 96
ys, zs = np.meshgrid(np.linspace(1, -1, w), np.linspace(1, -1, h))
inside = ys**2 + zs**2 < 1
n = np.stack([np.sqrt(np.clip(1 - ys**2 - zs**2, 0, 1)), ys, zs], axis=-1)[inside]
views = np.tile([-1.0, 0.0, 0.0], (len(n), 1))
lo = envlight.shade(maps, n, views, kd=[0.5, 0.5, 0.5], ks=[0.04] * 3, ao=1.0, shininess=20)
image = np.zeros((h, w, 3), np.float32)
image[inside] = lo
print(f"sphere: mean radiance {image[inside].mean(axis=0)}")

# %% A white furnace: constant L in → Lo = (kd + ks)·L out, within the reported quadrature error
furnace = envlight.convolve(envlight.constant("equirect", 32, [1, 1, 1]), shininess=[20], size=16, backend="cpu")
q = max(e["quadrature_error"] for e in furnace.report["lobes"])
lo_f = envlight.shade(furnace, n, views, kd=[0.5] * 3, ks=[0.04] * 3)
assert np.allclose(lo_f, 0.54, rtol=q + 1e-5), (lo_f.min(), lo_f.max(), q)
print("white furnace ok")

# %% Save: the same folder `envlight convolve` writes (irradiance.exr, specular_s*.exr, maps.json)
print("saved", maps.save(out / "studio_maps", force=True))
envlight.write_map(out / "sphere.exr", image, "angular", force=True)

# %% Render an AR scene as `envlight render` does (a dict: paths relative to base=), then relight it
scene = {
    "environment": {"map": "fixtures/hdri/studio.exr", "size": 16},
    "camera": {"width": 64, "height": 48, "position": [0, -3, 1.2], "look_at": [0, 0, 0.3]},
    "objects": [
        {"name": "ball", "shape": {"kind": "sphere", "radius": 0.4}, "transform": {"translate": [0, 0, 0.4]},
         "material": {"kd": [0.5, 0.3, 0.2], "ks": [0.3, 0.3, 0.3], "shininess": 20}},
        {"name": "table", "shape": {"kind": "box", "size": [2, 1.2, 0.05]}, "real": True,
         "transform": {"translate": [0, 0, -0.025]}},
    ],
    "ao": {"samples": 16, "lightmap_size": 32},
}
img, srgb = envlight.render(scene, base=root, tonemapped=True)
sky = envlight.render(scene, base=root, environment=root / "fixtures" / "hdri" / "sky.exr")
print(f"render {img.shape} {img.dtype}, mean {img.mean():.4f}; relit by sky: mean {sky.mean():.4f}")
ao, ao_info = envlight.bake_ao(scene, base=root)
print("AO:", {k: (o.kind, float(o.ao.mean())) for k, o in ao.items()}, "table shadow min", float(ao["table"].shadow.min()))
envlight.write_image(out / "scene.png", srgb, force=True)
