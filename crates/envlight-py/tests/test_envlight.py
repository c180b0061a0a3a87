"""The bindings against the CLI on the same inputs (bit-identical where the code path is the same),
against closed forms where the CLI has no counterpart, and their refusals of bad arrays."""

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import envlight
from conftest import HDRI, ROOT, rng_map, run_cli

# Timings and paths differ between two runs; everything else in maps.json must agree.
VOLATILE = {"kernel_seconds", "wall_seconds", "lobe_pairs_per_second"}


def strip(report):
    r = dict(report)
    r["report"] = {k: v for k, v in r["report"].items() if k not in VOLATILE}
    if r["report"].get("fast"):
        # The fast method's per-stage timings are as volatile as the wall time.
        r["report"]["fast"] = {k: v for k, v in r["report"]["fast"].items() if k != "seconds"}
    r["input"] = {k: v for k, v in r["input"].items() if k not in ("path", "warnings")}
    r.pop("notes", None)
    r.pop("batch", None)
    return r


def test_read_map_matches_cli_info(cli, small_map):
    info = json.loads(run_cli(cli, "info", small_map, "--json").stdout)
    m = envlight.read_map(small_map)
    assert m.layout == "equirect" and m.array.shape == (32, 64, 3) and m.array.dtype == np.float32
    assert {k: v for k, v in m.info.items() if k != "warnings"} == info["input"]
    st = m.stats()
    st.pop("energy")
    assert st == info["stats"]


def test_read_map_repairs_and_counts_like_cli(cli):
    # studio.exr has negative DWA ringing: set to 0 and counted, as the CLI reports it.
    info = json.loads(run_cli(cli, "info", HDRI / "studio.exr", "--json").stdout)
    m = envlight.read_map(HDRI / "studio.exr")
    assert m.info["invalid_values"] == info["input"]["invalid_values"]
    assert m.info["invalid_values"]["negative"] > 0
    assert (m.array >= 0).all() and np.isfinite(m.array).all()


def test_write_map_round_trip_and_overwrite(tmp_path):
    a = rng_map(16, 32)
    p = tmp_path / "a.exr"
    envlight.write_map(p, a, "equirect")
    b = envlight.read_map(p)
    assert b.layout == "equirect" and b.info["layout_source"] == "attribute"
    np.testing.assert_array_equal(a, b.array)
    with pytest.raises(FileExistsError, match="a.exr"):
        envlight.write_map(p, a)
    envlight.write_map(p, 2 * a, force=True)
    np.testing.assert_array_equal(2 * a, envlight.read_map(p).array)
    envlight.write_map(tmp_path / "h.exr", a, half=True)
    np.testing.assert_allclose(envlight.read_map(tmp_path / "h.exr").array, a, rtol=1e-3)
    # A cube strip keeps its layout through the attribute (6N × N).
    c = rng_map(48, 8, seed=2)
    envlight.write_map(tmp_path / "c.exr", c, "cube")
    assert envlight.read_map(tmp_path / "c.exr").layout == "cube"


def test_convert_matches_cli(cli, tmp_path, small_map):
    out = tmp_path / "conv.exr"
    run_cli(cli, "convert", small_map, "--out", out, "--layout", "angular", "--size", "24", "--out-yaw", "30")
    ours = envlight.convert(small_map, "angular", 24, out_yaw=30)
    theirs = envlight.read_map(out)
    assert ours.layout == theirs.layout == "angular"
    np.testing.assert_array_equal(ours.array, theirs.array)
    # Energy is kept (the CLI prints the change; here the oracle is the input's energy).
    e0 = envlight.read_map(small_map).stats()["energy"]
    e1 = ours.stats()["energy"]
    np.testing.assert_allclose(e1, e0, rtol=2e-2)


@pytest.mark.parametrize("layout,size", [("angular", 24), ("cube", 8), ("equirect", 12)])
def test_convolve_matches_cli_bit_for_bit(cli, tmp_path, small_map, layout, size):
    out = tmp_path / "maps"
    run_cli(cli, "convolve", small_map, "--out", out, "--shininess", "1,20,160", "--size", str(size),
            "--layout", layout, "--backend", "cpu", "--quiet")
    theirs = envlight.load_maps(out)
    ours = envlight.convolve(small_map, shininess=[1, 20, 160], size=size, layout=layout, backend="cpu")
    assert ours.layout == theirs.layout == layout
    assert sorted(ours.specular) == sorted(theirs.specular) == [1.0, 20.0, 160.0]
    np.testing.assert_array_equal(ours.irradiance, theirs.irradiance)
    for s in ours.specular:
        np.testing.assert_array_equal(ours.specular[s], theirs.specular[s])
    assert strip(ours.report) == strip(theirs.report)
    # Maps.save writes the CLI's folder: the same files, readable by the CLI's own reader.
    saved = ours.save(tmp_path / "saved")
    assert sorted(p.name for p in saved.iterdir()) == sorted(p.name for p in out.iterdir())
    for f in out.glob("*.exr"):
        np.testing.assert_array_equal(envlight.read_map(f).array, envlight.read_map(saved / f.name).array)
    run_cli(cli, "info", saved / "specular_s20.exr")
    with pytest.raises(FileExistsError):
        ours.save(tmp_path / "saved")
    ours.save(tmp_path / "saved", force=True)


def test_convolve_array_and_envmap_inputs_agree(small_map):
    m = envlight.read_map(small_map)
    a = envlight.convolve(m, shininess=[5], size=16, backend="cpu")
    b = envlight.convolve(m.array, shininess=[5], size=16, backend="cpu")  # layout from the 2:1 shape
    c = envlight.convolve(np.ascontiguousarray(m.array[:, ::-1])[:, ::-1], shininess=[5], size=16, backend="cpu")
    np.testing.assert_array_equal(a.irradiance, b.irradiance)
    np.testing.assert_array_equal(a.specular[5.0], c.specular[5.0])  # strided view: same pixels
    assert b.report["input"]["layout_source"] == "shape"


def test_white_furnace_and_reference(small_map):
    # A constant L gives Ed = Es = L up to the quadrature error (DESIGN.md). The report's figure is
    # the max over 32 probe directions, so the max over every output pixel may exceed it a little:
    # allowed up to 2× (plus f32 rounding).
    L = np.array([0.5, 1.0, 2.0], np.float32)
    furnace = envlight.constant("equirect", 32, L)
    r = envlight.convolve(furnace, shininess=[1, 20], size=16, backend="cpu")
    for entry, arr in zip(r.report["lobes"], [r.irradiance, r.specular[1.0], r.specular[20.0]]):
        valid = np.linalg.norm(envlight.pixel_directions("angular", 16, 16), axis=-1) > 0
        err = np.abs(arr[valid] / L - 1).max()
        assert err <= 2 * entry["quadrature_error"] + 1e-5, (entry, err)
    # The exact f32 kernel against the f64 oracle: f32 rounding over ~2k nodes, < 1e-4 relative.
    ex = envlight.convolve(small_map, shininess=[20], size=12, method="exact", backend="cpu")
    ref = envlight.convolve(small_map, shininess=[20], size=12, method="reference", backend="cpu")
    assert ref.report["method"] == "reference"
    scale = ref.specular[20.0].max()
    assert np.abs(ex.specular[20.0] - ref.specular[20.0]).max() <= 1e-4 * scale


def test_method_and_tolerance_checks(small_map):
    assert envlight.methods() == ["exact", "reference", "fast"]
    with pytest.raises(ValueError, match="method 'nope'"):
        envlight.convolve(small_map, size=8, method="nope")
    with pytest.raises(ValueError, match="tolerance"):
        envlight.convolve(small_map, size=8, method="exact", tolerance=1e-3)
    with pytest.raises(ValueError, match="outside"):
        envlight.convolve(small_map, size=8, method="fast", tolerance=1e-9)
    with pytest.raises(ValueError, match="GPU"):
        envlight.convolve(small_map, size=8, method="reference", backend="gpu")
    with pytest.raises(ValueError, match="shininess"):
        envlight.convolve(small_map, shininess=[-1], size=8)
    with pytest.raises(ValueError, match="size"):
        envlight.convolve(small_map, size=0)


def test_fast_method_matches_cli_and_its_tolerance(cli, tmp_path, small_map):
    out = tmp_path / "fast"
    run_cli(cli, "convolve", small_map, "--out", out, "--shininess", "1,20", "--size", "16",
            "--method", "fast", "--tolerance", "1e-3", "--backend", "cpu", "--quiet")
    theirs = envlight.load_maps(out)
    ours = envlight.convolve(small_map, shininess=[1, 20], size=16, method="fast", tolerance=1e-3, backend="cpu")
    assert ours.report["tolerance"] == theirs.report["tolerance"] == 1e-3
    np.testing.assert_array_equal(ours.irradiance, theirs.irradiance)
    np.testing.assert_array_equal(ours.specular[20.0], theirs.specular[20.0])
    # The stated metric against the exact method, on every pixel.
    ex = envlight.convolve(small_map, shininess=[1, 20], size=16, method="exact", backend="cpu")
    valid = np.linalg.norm(envlight.pixel_directions("angular", 16, 16), axis=-1) > 0
    for f, e in [(ours.irradiance[valid], ex.irradiance[valid]), (ours.specular[20.0][valid], ex.specular[20.0][valid])]:
        metric = np.abs(f - e) / (np.abs(e) + 0.01 * np.abs(e).mean(axis=0))
        assert metric.max() <= 1e-3, metric.max()


def test_lookup_at_pixel_centres_returns_the_pixels():
    a = rng_map(16, 32, seed=3)
    d = envlight.pixel_directions("equirect", 32, 16)
    got = envlight.lookup(a, d, layout="equirect")
    # Bilinear at a pixel centre is that pixel (interior rows; the poles blend across the seam).
    np.testing.assert_allclose(got[1:-1], a[1:-1], rtol=1e-5, atol=1e-6)
    # Unnormalised and float32 directions are normalised first.
    np.testing.assert_array_equal(envlight.lookup(a, (3 * d[5:6]).astype(np.float32), layout="equirect").shape, (1, 32, 3))


def test_shade_is_eq4(small_map):
    maps = envlight.convolve(small_map, shininess=[20], size=16, layout="cube", backend="cpu")
    rng = np.random.default_rng(1)
    n = rng.normal(size=(500, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    v = rng.normal(size=(500, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    ao = rng.uniform(0, 1, 500)
    kd, ks = [0.6, 0.5, 0.4], [0.04, 0.04, 0.04]
    lo = envlight.shade(maps, n, v, kd, ks, ao)
    wr = v - 2 * np.sum(v * n, axis=1, keepdims=True) * n
    want = (np.array(kd) * ao[:, None] * maps.lookup(n) + np.array(ks) * maps.lookup(wr, 20)).astype(np.float32)
    np.testing.assert_allclose(lo, want, rtol=1e-5, atol=1e-6)
    # White furnace: Lo = (kd·ao + ks)·L within the quadrature error.
    L = 1.5
    f = envlight.convolve(envlight.constant("equirect", 32, [L] * 3), shininess=[20], size=16, backend="cpu")
    q = max(e["quadrature_error"] for e in f.report["lobes"])
    lo = envlight.shade(f, n, v, kd, ks, 0.5)
    np.testing.assert_allclose(lo, np.broadcast_to((np.array(kd) * 0.5 + np.array(ks)) * L, lo.shape), rtol=q + 1e-5)


def test_bad_arrays_raise_clear_exceptions(small_map, tmp_path):
    good = rng_map(16, 32)
    with pytest.raises(TypeError, match="float32.*float64"):
        envlight.convolve(good.astype(np.float64), size=8)
    with pytest.raises(ValueError, match=r"shape \(H, W, 3\)"):
        envlight.write_map(tmp_path / "x.exr", good[..., :2], "equirect")
    with pytest.raises(ValueError, match="cannot tell the layout"):
        envlight.convolve(rng_map(10, 7), size=8)
    with pytest.raises(ValueError, match="cannot be a angular map"):
        envlight.convolve(good, size=8, in_layout="angular")
    bad = good.copy()
    bad[0, 0, 0] = np.nan
    bad[1, 1, 1] = np.inf
    bad[2, 2, 2] = -1
    with pytest.raises(ValueError, match="1 NaN, 1 Inf, 1 negative"):
        envlight.convolve(bad, size=8)
    with pytest.raises(ValueError, match="not a direction"):
        envlight.lookup(good, np.zeros((2, 3)), layout="equirect")
    with pytest.raises(TypeError, match="numpy array"):
        envlight.lookup(good, [[0, 0, 1]], layout="equirect")
    with pytest.raises(ValueError, match="layout 'sphere'"):
        envlight.convolve(good, size=8, layout="sphere")
    with pytest.raises(FileNotFoundError, match="missing.exr"):
        envlight.read_map(tmp_path / "missing.exr")
    corrupt = tmp_path / "corrupt.exr"
    corrupt.write_bytes(b"v/1\x01" + b"\0" * 40)
    with pytest.raises(envlight.EnvlightError, match="corrupt.exr"):
        envlight.convolve(corrupt, size=8)
    maps = envlight.convolve(small_map, shininess=[5, 20], size=8, backend="cpu")
    with pytest.raises(ValueError, match="shininess="):
        envlight.shade(maps, np.array([[0, 0, 1.0]]), np.array([[0, 0, -1.0]]), [1, 1, 1], [0, 0, 0])
    with pytest.raises(ValueError, match=r"ao: values must be in \[0, 1\]"):
        envlight.shade(maps, np.array([[0, 0, 1.0]]), np.array([[0, 0, -1.0]]), [1] * 3, [0] * 3, 2.0, 5)


def test_progress_callback_and_its_exceptions(small_map):
    calls = []
    envlight.convolve(small_map, shininess=[5], size=32, backend="cpu", progress=lambda d, t: calls.append((d, t)))
    assert calls and calls[-1][0] == calls[-1][1]

    class Stop(Exception):
        pass

    def boom(done, total):
        raise Stop("stop")

    with pytest.raises(Stop):
        envlight.convolve(small_map, shininess=[5], size=32, backend="cpu", progress=boom)


def test_gil_is_released_during_convolution():
    # One thread each (threads=1), so two concurrent calls can only overlap if the GIL is free.
    # Wall time needs two idle cores; on a busy machine (other builds) the load-independent check
    # below still runs, and this one says why it did not.
    import os

    if (os.cpu_count() or 1) < 2 or os.getloadavg()[0] > 1.0:
        pytest.skip(f"needs 2 idle cores for timing (load average {os.getloadavg()[0]:.1f}); "
                    "test_python_runs_while_a_convolution_runs checks the GIL release regardless")
    a = envlight.convert(envlight.read_map(HDRI / "venice.exr"), "equirect", 64)

    def job():
        envlight.convolve(a, shininess=[1, 20, 60], size=128, method="exact", backend="cpu", threads=1)

    def timed(n):
        ts = [threading.Thread(target=job) for _ in range(n)]
        t0 = time.perf_counter()
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        return time.perf_counter() - t0

    job()  # warm up
    # Best of three: other processes on a shared machine only ever make a run slower.
    one = min(timed(1) for _ in range(3))
    two = min(timed(2) for _ in range(3))
    print(f"one convolution {one:.3f} s, two concurrent {two:.3f} s ({two / one:.2f}×)")
    assert one > 0.2, "the job is too short to time"
    # A held GIL serialises the two calls (≥ 2×); released, they overlap on the two cores (≈ 1× on
    # an idle machine). 1.9× leaves room for a loaded machine without letting a held GIL pass.
    assert two < 1.9 * one, f"two threads took {two / one:.2f}× one: the GIL is not released"


def test_python_runs_while_a_convolution_runs():
    # Load-independent form of the same check: a pure-Python loop keeps counting while another
    # thread convolves (with the GIL held it could not run at all until the call returned).
    a = envlight.convert(envlight.read_map(HDRI / "venice.exr"), "equirect", 64)
    done = threading.Event()
    t = threading.Thread(target=lambda: (envlight.convolve(a, shininess=[20], size=128, method="exact", backend="cpu", threads=1), done.set()))
    t0 = time.perf_counter()
    t.start()
    ticks, stamps = 0, []
    while not done.is_set():
        ticks += 1
        if ticks % 1000 == 0:
            stamps.append(time.perf_counter() - t0)
    t.join()
    total = time.perf_counter() - t0
    # The exact method (named: the fast default finishes this in ~0.05 s) keeps the call long
    # enough for the loop's stamps to mean something.
    assert total > 0.05, f"the call took {total:.3f} s: too short to tell"
    # Loop iterations were seen throughout the call, not only after it.
    assert stamps and stamps[0] < 0.5 * total, (stamps[:3], total)


def test_notebook_example_runs(tmp_path):
    ex = ROOT / "examples" / "python" / "relight_notebook.py"
    r = subprocess.run([sys.executable, str(ex), str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "white furnace ok" in r.stdout


def test_type_stubs_cover_the_extension_module():
    import ast

    import envlight._envlight as ext

    stub = Path(envlight.__file__).with_name("_envlight.pyi")
    names = {n.name for n in ast.parse(stub.read_text()).body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    public = {n for n in dir(ext) if not n.startswith("_") and callable(getattr(ext, n))}
    assert public == names, (public - names, names - public)
