"""envlight.render / bake_ao against `envlight render` / `envlight bake-ao` on the same scene:
the same EXR pixels and PNG bytes (the binding calls the same envlight-render functions with the
same settings), the same AO lightmaps and vertex AO, and envlight's messages as exceptions."""

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import envlight
from conftest import ROOT, run_cli


def scene_dict(env="studio64.exr"):
    """A small AR scene: a glossy sphere and a teapot (two shininess values) on a real table."""
    return {
        "environment": {"map": env, "size": 16},
        "camera": {"width": 48, "height": 36, "vfov_deg": 40, "position": [0, -3, 1.2], "look_at": [0, 0, 0.3]},
        "objects": [
            {"name": "ball", "shape": {"kind": "sphere", "radius": 0.35}, "transform": {"translate": [-0.4, 0, 0.35]},
             "material": {"kd": [0.5, 0.3, 0.2], "ks": [0.3, 0.3, 0.3], "shininess": 20}},
            {"name": "pot", "shape": {"kind": "teapot"}, "fit": 0.6, "transform": {"translate": [0.45, 0, 0]},
             "material": {"kd": [0.2, 0.3, 0.5], "ks": [0.4, 0.4, 0.4], "shininess": 60}},
            {"name": "table", "shape": {"kind": "box", "size": [2, 1.2, 0.05]}, "real": True,
             "transform": {"translate": [0, 0, -0.025]}},
        ],
        "ao": {"samples": 16, "lightmap_size": 32},
        "render": {"aa": 1},
    }


@pytest.fixture(scope="module")
def scene(tmp_path_factory, small_map):
    d = tmp_path_factory.mktemp("scene")
    (d / "studio64.exr").write_bytes(Path(small_map).read_bytes())
    p = d / "scene.json"
    p.write_text(json.dumps(scene_dict()))
    return p


def cli_render(cli, scene, out: Path, *args):
    run_cli(cli, "render", scene, "--out", out, "-q", *args)
    return envlight.read_image(out.with_suffix(".exr"))


@pytest.mark.parametrize(
    "method,args,kw",
    [
        ("ours", [], {}),
        ("mip", [], {}),
        ("path", ["--noise", "0.2", "--max-spp", "16"], dict(noise=0.2, max_spp=16)),
        ("ours", ["--lights", "--light-samples", "8", "--aa", "2"], dict(lights=True, light_samples=8, aa=2)),
    ],
    ids=["ours", "mip", "path", "ours-lights"],
)
def test_render_matches_cli(cli, scene, tmp_path, method, args, kw):
    want = cli_render(cli, scene, tmp_path / "cli.png", "--method", method, *args)
    r = envlight.render(scene, method, full=True, **kw)
    assert r.image.dtype == np.float32 and r.image.shape == (36, 48, 3)
    np.testing.assert_array_equal(r.image, want)
    assert r.coverage.shape == (36, 48) and 0 < r.coverage.mean() < 1
    assert r.info["method"] == method and r.info["shininess"] == [20.0, 60.0]
    # The files too: the same PNG (tone mapping + encoder) and EXR bytes.
    r.save(tmp_path / "py.png")
    assert (tmp_path / "py.png").read_bytes() == (tmp_path / "cli.png").read_bytes()
    assert (tmp_path / "py.exr").read_bytes() == (tmp_path / "cli.exr").read_bytes()


def test_render_dict_size_and_tonemapped(cli, scene, tmp_path):
    want = cli_render(cli, scene, tmp_path / "cli.png", "--width", "32", "--ao-samples", "4")
    # The same scene as a dict, relative paths against base=.
    img, srgb = envlight.render(scene_dict(), width=32, ao_samples=4, base=scene.parent, tonemapped=True)
    assert img.shape == (24, 32, 3) and srgb.dtype == np.uint8 and srgb.shape == (24, 32, 3)
    np.testing.assert_array_equal(img, want)
    envlight.write_image(tmp_path / "py.png", srgb)
    assert (tmp_path / "py.png").read_bytes() == (tmp_path / "cli.png").read_bytes()


def test_render_with_given_maps_and_environment(cli, scene, tmp_path):
    want = cli_render(cli, scene, tmp_path / "cli.png")
    info = envlight.scene_info(scene)
    assert info["shininess"] == [20.0, 60.0] and info["environment_size"] == 16
    # The CLI convolves the scene's map with the exact method into cube faces of environment.size:
    # the same maps from envlight.convolve give the same image.
    maps = envlight.convolve(scene.parent / "studio64.exr", shininess=info["shininess"], size=16,
                             layout="cube", method="exact", backend="cpu")
    np.testing.assert_array_equal(envlight.render(scene, maps=maps), want)
    maps.save(tmp_path / "maps")
    np.testing.assert_array_equal(envlight.render(scene, maps=tmp_path / "maps"), want)
    # environment= replaces the scene's light: a scene lit by another map, relit by this one.
    other = dict(scene_dict(env=str(ROOT / "fixtures" / "hdri" / "sky.exr")))
    np.testing.assert_array_equal(envlight.render(other, environment=scene.parent / "studio64.exr"), want)


def test_bake_ao_matches_cli(cli, scene, tmp_path):
    run_cli(cli, "bake-ao", scene, "--out", tmp_path / "ao", "-q", "--samples", "9")
    objs, info = envlight.bake_ao(scene, samples=9)
    cli_json = json.loads((tmp_path / "ao" / "ao.json").read_text())
    assert info["samples"] == cli_json["samples"] == 9 and info["max_distance"] == cli_json["max_distance"]
    assert set(objs) == {"ball", "pot", "table"}
    kinds = set()
    for entry in cli_json["objects"]:
        o = objs[entry["name"]]
        assert (o.kind, o.real) == (entry["kind"], entry["real"])
        assert (entry["std_error_mean"], entry["std_error_max"]) == next(
            (e["std_error_mean"], e["std_error_max"]) for e in info["objects"] if e["name"] == o.name)
        kinds.add(o.kind)
        f = tmp_path / "ao" / entry["file"]
        if o.kind == "lightmap":
            np.testing.assert_array_equal(o.ao, envlight.read_image(f)[..., 0])
            if o.real:
                np.testing.assert_array_equal(o.ao_real, envlight.read_image(tmp_path / "ao" / entry["ao_real_file"])[..., 0])
                np.testing.assert_array_equal(o.shadow, envlight.read_image(tmp_path / "ao" / entry["shadow_file"])[..., 0])
        else:
            v = json.loads(f.read_text())["ao"]
            np.testing.assert_array_equal(o.ao, np.array(v, np.float32))
    assert objs["table"].shadow is not None and objs["table"].shadow.min() < 1.0  # contact shadow
    assert "lightmap" in kinds


def test_render_bad_inputs(scene, tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.json"):
        envlight.render(tmp_path / "nope.json")
    with pytest.raises(ValueError, match="method 'fancy'"):
        envlight.render(scene, "fancy")
    with pytest.raises(ValueError, match="image size"):
        envlight.render(scene, width=0)
    with pytest.raises(ValueError, match="lights=True works with method='ours'"):
        envlight.render(scene, "mip", lights=True)
    with pytest.raises(TypeError, match="scene"):
        envlight.render(42)
    d = scene_dict()
    d["objects"][0]["material"]["kd"] = [2, 0, 0]
    with pytest.raises(envlight.EnvlightError, match=r"object 'ball': material.kd must be in \[0, 1\]"):
        envlight.render(d, base=scene.parent)
    d = scene_dict()
    d["camera"]["fov"] = 40  # a typo is an error, not ignored
    with pytest.raises(envlight.EnvlightError, match="unknown field `fov`"):
        envlight.render(d, base=scene.parent)
    with pytest.raises(FileNotFoundError, match="studio64.exr"):
        envlight.render(scene_dict(), base=tmp_path)  # the map is not in that folder
    maps = envlight.convolve(scene.parent / "studio64.exr", shininess=[20], size=8, layout="cube", backend="cpu")
    with pytest.raises(envlight.EnvlightError, match=r"need shininess \[20.0, 60.0\]"):
        envlight.render(scene, maps=maps)
    maps.irradiance[0, 0, 0] = np.nan
    maps.specular[60.0] = maps.specular[20.0]
    with pytest.raises(ValueError, match="maps.irradiance: 1 NaN"):
        envlight.render(scene, maps=maps)
    d = scene_dict()
    d["environment"] = {"maps": str(tmp_path / "nomaps")}
    with pytest.raises(envlight.EnvlightError, match="maps.json"):
        envlight.render(d)
    with pytest.raises(TypeError, match="environment"):
        envlight.render(scene, environment=np.zeros((8, 16, 3), np.float32))
    with pytest.raises(envlight.EnvlightError, match="AO samples"):
        envlight.bake_ao(scene, samples=0)
    with pytest.raises(TypeError, match="float32"):
        envlight.tonemap(np.zeros((4, 4, 3)))


def test_render_releases_the_gil(scene):
    """The main thread's loop runs while a render works in another thread. The work is fixed in
    size and single-threaded (path tracer, 256 spp at 64×48, threads=1: ~0.5 s here, and no
    machine's core count shortens it), and the check is load-independent: with the GIL held the
    loop could take no step in the middle half of the call (only in the switch interval, 5 ms,
    around its start or end), however long it lasts."""
    times = {}

    def work():
        times["start"] = time.perf_counter()
        envlight.render(scene, "path", width=64, noise=1e-6, max_spp=256, threads=1)
        times["end"] = time.perf_counter()

    t = threading.Thread(target=work)
    stamps = []
    t.start()
    while t.is_alive():
        stamps.append(time.perf_counter())
        time.sleep(0.001)
    t.join()
    total = times["end"] - times["start"]
    assert total > 0.05, f"the call took {total:.3f} s: too short to tell"
    lo, hi = times["start"] + 0.25 * total, times["start"] + 0.75 * total
    inside = [s for s in stamps if lo < s < hi]
    assert len(inside) >= 3, (len(inside), total)
