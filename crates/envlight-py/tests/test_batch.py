"""envlight.batch on a local Ray cluster (num_cpus=2): 20 small maps + 1 corrupt input, outputs
checked against envlight.convolve on the same file, a second run that skips everything, a worker
killed mid-task that Ray retries without leaving a torn folder, and the envlight-batch command."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import envlight
from conftest import HDRI

import ray  # noqa: E402  (a missing Ray is a failure here, not a skip)
from envlight import batch  # noqa: E402

PARAMS = dict(shininess=[1, 20], size=16, layout="angular")


@pytest.fixture(scope="module")
def cluster():
    # Loopback only: the test cluster must not listen on or talk to the machine's other interfaces.
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False,
             _node_ip_address="127.0.0.1")
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """20 distinct 64×32 maps (5 HDRIs × 4 yaws and exposures) and one corrupt file."""
    d = tmp_path_factory.mktemp("dataset")
    for src in sorted(HDRI.glob("*.exr")):
        m = envlight.read_map(src)
        for k in range(4):
            small = envlight.convert(m, "equirect", 32, out_yaw=90.0 * k)
            envlight.write_map(d / f"{src.stem}_{k}.exr", small.array * (1 + 0.5 * k))
    (d / "corrupt.exr").write_bytes(b"v/1\x01" + os.urandom(64))
    files = sorted(d.glob("*.exr"))
    assert len(files) == 21
    return d


def check_outputs(out: Path, inputs):
    for p in inputs:
        got = envlight.load_maps(out / p.stem)
        want = envlight.convolve(p, backend="cpu", **PARAMS)
        np.testing.assert_array_equal(got.irradiance, want.irradiance)
        for s in want.specular:
            np.testing.assert_array_equal(got.specular[s], want.specular[s])
        assert got.report["batch"]["input_sha256"] == batch.sha256_of(p)


def test_dataset_resume_and_command(cluster, dataset, tmp_path):
    out = tmp_path / "out"
    r = batch.convolve_dataset(dataset, out, progress=False, **PARAMS)
    good = [p for p in sorted(dataset.glob("*.exr")) if p.stem != "corrupt"]
    assert len(r.done) == 20 and not r.skipped
    assert [Path(f.path).name for f in r.failed] == ["corrupt.exr"]
    assert "corrupt.exr" in r.failed[0].error and "EnvlightError" in r.failed[0].error
    check_outputs(out, good)
    m = json.loads((out / "manifest.json").read_text())
    assert (m["done"], m["skipped"], m["failed"], m["inputs"]) == (20, 0, 1, 21)
    assert m["params"]["shininess"] == [1.0, 20.0] and m["cluster_cpus"] == 2
    bad = [e for e in m["entries"] if e["status"] == "failed"]
    assert len(bad) == 1 and bad[0]["input"].endswith("corrupt.exr") and bad[0]["error"]
    assert all(e["seconds"] > 0 for e in m["entries"] if e["status"] == "done")
    assert not list(out.glob(".*"))  # no temporary folders left

    # Second run: everything done is skipped (the corrupt file fails again, as it should).
    before = {p: (p / "maps.json").stat().st_mtime_ns for p in out.iterdir() if p.is_dir()}
    r2 = batch.convolve_dataset(dataset, out, progress=False, **PARAMS)
    assert not r2.done and len(r2.skipped) == 20 and len(r2.failed) == 1
    assert before == {p: (p / "maps.json").stat().st_mtime_ns for p in out.iterdir() if p.is_dir()}

    # Other parameters are another job: not skipped.
    r3 = batch.convolve_dataset(sorted(dataset.glob("sky_*.exr")), out, progress=False, shininess=[1, 60], size=16)
    assert len(r3.done) == 4 and not r3.skipped

    # The console entry point, joined to the running cluster: all skipped, exit 1 for the failure.
    exe = Path(sys.executable).with_name("envlight-batch")
    cmd = [str(exe), "convolve", str(dataset), "--out", str(tmp_path / "out2"), "--shininess", "1,20",
           "--size", "16", "--address", cluster, "--manifest", "manifest.json", "-q"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 1, p.stderr
    assert "20 done, 0 skipped, 1 failed" in p.stdout, p.stdout
    assert "corrupt.exr" in p.stderr
    check_outputs(tmp_path / "out2", good[:3])


def running_task_pids(name: str):
    """Ray titles a worker process `ray::<task>` while it runs one."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
            except OSError:
                continue
            if cmd.startswith(f"ray::{name}"):
                pids.append(int(d.name))
    return pids


def test_killed_worker_is_retried_and_nothing_is_torn(cluster, tmp_path):
    # Four maps slow enough (f64 reference, ~1 s each) to be caught mid-task.
    src = envlight.read_map(HDRI / "hall.exr")
    inputs = []
    for k in range(4):
        p = tmp_path / f"hall_{k}.exr"
        envlight.write_map(p, envlight.convert(src, "equirect", 48, out_yaw=45.0 * k))
        inputs.append(p)
    out = tmp_path / "out"
    params = dict(shininess=[20], size=40, method="reference")
    res = {}
    t = threading.Thread(target=lambda: res.update(r=batch.convolve_dataset(inputs, out, progress=False, **params)))
    t.start()
    killed = None
    deadline = time.time() + 120
    while killed is None and time.time() < deadline and t.is_alive():
        pids = running_task_pids("convolve_one")
        if pids:
            time.sleep(0.2)  # well into the convolution
            try:
                os.kill(pids[0], signal.SIGKILL)
                killed = pids[0]
            except ProcessLookupError:
                pass
        time.sleep(0.05)
    t.join(timeout=300)
    assert killed is not None, "no running task was seen to kill"
    r = res["r"]
    # The kill hit a running task; all four done and none failed means Ray re-ran it. (The killed
    # worker may still appear in the entries: it can have finished an earlier map before.)
    assert len(r.done) == 4 and not r.failed, r.failed
    assert not list(out.glob(".*"))
    for p in inputs:
        got = envlight.load_maps(out / p.stem)
        want = envlight.convolve(p, backend="cpu", **params)
        np.testing.assert_array_equal(got.specular[20.0], want.specular[20.0])


# --- render_dataset: a relighting dataset ---------------------------------------------------------

RSCENE = {
    "environment": {"map": "unused.exr", "size": 8},
    "camera": {"width": 32, "height": 24, "vfov_deg": 40, "position": [0, -3, 1.2], "look_at": [0, 0, 0.3]},
    "objects": [
        {"name": "ball", "shape": {"kind": "sphere", "radius": 0.4}, "transform": {"translate": [0, 0, 0.4]},
         "material": {"kd": [0.5, 0.3, 0.2], "ks": [0.3, 0.3, 0.3], "shininess": 20}},
        {"name": "table", "shape": {"kind": "box", "size": [2, 1.2, 0.05]}, "real": True,
         "transform": {"translate": [0, 0, -0.025]}},
    ],
    "ao": {"samples": 4, "lightmap_size": 16},
    "render": {"aa": 1},
}


@pytest.fixture(scope="module")
def relight_maps(tmp_path_factory):
    """4 small maps (32×16 equirect) and one corrupt file."""
    d = tmp_path_factory.mktemp("relight")
    for src in ("sky", "studio", "hall", "venice"):
        m = envlight.convert(envlight.read_map(HDRI / f"{src}.exr"), "equirect", 16)
        envlight.write_map(d / f"{src}.exr", m)
    (d / "corrupt.exr").write_bytes(b"v/1\x01" + os.urandom(64))
    return d


def test_render_dataset_resume_reuse_and_command(cluster, relight_maps, tmp_path, cli):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(RSCENE))
    out = tmp_path / "out"
    good = [p for p in sorted(relight_maps.glob("*.exr")) if p.stem != "corrupt"]
    r = batch.render_dataset(relight_maps, scene, out, progress=False)
    assert sorted(Path(p).name for p in r.done) == sorted(p.stem for p in good) and not r.skipped
    assert [Path(f.path).name for f in r.failed] == ["corrupt.exr"]
    assert "corrupt.exr" in r.failed[0].error and "EnvlightError" in r.failed[0].error
    for p in good:
        want = envlight.render(scene, environment=p)
        np.testing.assert_array_equal(envlight.read_image(out / p.stem / "render.exr"), want)
        info = json.loads((out / p.stem / "render.json").read_text())
        assert info["batch"]["input_sha256"] == batch.sha256_of(p) and info["width"] == 32
        maps = envlight.load_maps(out / p.stem / "maps")
        assert maps.layout == "cube" and maps.shininess == [20.0, 60.0] and maps.irradiance.shape == (48, 8, 3)
        cov = envlight.read_image(out / p.stem / "coverage.exr")
        assert 0 < cov.mean() < 1
    # The same pixels and PNG bytes as the CLI rendering the scene with that map.
    s1 = dict(RSCENE, environment={"map": str(good[0]), "size": 8})
    (tmp_path / "s1.json").write_text(json.dumps(s1))
    subprocess.run([cli, "render", str(tmp_path / "s1.json"), "--out", str(tmp_path / "cli.png"), "-q"], check=True)
    assert (tmp_path / "cli.exr").read_bytes() == (out / good[0].stem / "render.exr").read_bytes()
    assert (tmp_path / "cli.png").read_bytes() == (out / good[0].stem / "render.png").read_bytes()
    m = json.loads((out / "manifest.json").read_text())
    assert m["kind"] == "envlight render dataset" and (m["done"], m["skipped"], m["failed"]) == (4, 0, 1)
    assert all(e["seconds"] > 0 for e in m["entries"] if e["status"] == "done")
    assert not list(out.glob(".*"))

    # Second run: everything done is skipped, nothing rewritten.
    before = {p: (p / "render.json").stat().st_mtime_ns for p in out.iterdir() if p.is_dir()}
    r2 = batch.render_dataset(relight_maps, scene, out, progress=False)
    assert not r2.done and len(r2.skipped) == 4 and len(r2.failed) == 1
    assert before == {p: (p / "render.json").stat().st_mtime_ns for p in out.iterdir() if p.is_dir()}

    # Reusing convolve_dataset's maps (exact, cube, the scene's shininess — the table's default
    # material is s = 60 — and size): the same images.
    cm = tmp_path / "convolved"
    batch.convolve_dataset(good, cm, shininess=[20, 60], size=8, layout="cube", method="exact", progress=False)
    r3 = batch.render_dataset(good, scene, tmp_path / "out3", maps_dir=cm, progress=False)
    assert len(r3.done) == 4 and not r3.failed
    for p in good:
        info = json.loads((tmp_path / "out3" / p.stem / "render.json").read_text())
        assert info["batch"]["maps_from"] == str(cm / p.stem) and not (tmp_path / "out3" / p.stem / "maps").exists()
        np.testing.assert_array_equal(envlight.read_image(tmp_path / "out3" / p.stem / "render.exr"),
                                      envlight.read_image(out / p.stem / "render.exr"))

    # The console entry point on the running cluster: the MIP baseline, exit 1 for the corrupt map.
    exe = Path(sys.executable).with_name("envlight-batch")
    cmd = [str(exe), "render", str(relight_maps), "--scene", str(scene), "--out", str(tmp_path / "out4"),
           "--method", "mip", "--address", cluster, "-q"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 1, p.stderr
    assert "4 done, 0 skipped, 1 failed" in p.stdout, p.stdout
    np.testing.assert_array_equal(envlight.read_image(tmp_path / "out4" / "sky" / "render.exr"),
                                  envlight.render(scene, "mip", environment=relight_maps / "sky.exr"))


def test_render_dataset_bad_scene(relight_maps, tmp_path):
    bad = dict(RSCENE, camera={"width": 0, "height": 24, "position": [0, -3, 1], "look_at": [0, 0, 0]})
    with pytest.raises(envlight.EnvlightError, match="not a usable image size"):
        batch.render_dataset(relight_maps, bad, tmp_path / "o", progress=False)
    with pytest.raises(FileNotFoundError, match="nope.json"):
        batch.render_dataset(relight_maps, tmp_path / "nope.json", tmp_path / "o", progress=False)


def test_render_dataset_killed_worker_is_retried(cluster, relight_maps, tmp_path):
    # Path-traced (fixed 384 spp, one thread per task: ~1 s each) so a task is caught mid-render.
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(RSCENE))
    good = [p for p in sorted(relight_maps.glob("*.exr")) if p.stem != "corrupt"][:3]
    out = tmp_path / "out"
    params = dict(method="path", width=48, noise=1e-6, max_spp=384)
    res = {}
    t = threading.Thread(target=lambda: res.update(r=batch.render_dataset(good, scene, out, progress=False, **params)))
    t.start()
    killed = None
    deadline = time.time() + 120
    while killed is None and time.time() < deadline and t.is_alive():
        pids = running_task_pids("render_one")
        if pids:
            time.sleep(0.2)
            try:
                os.kill(pids[0], signal.SIGKILL)
                killed = pids[0]
            except ProcessLookupError:
                pass
        time.sleep(0.05)
    t.join(timeout=300)
    assert killed is not None, "no running task was seen to kill"
    r = res["r"]
    assert len(r.done) == 3 and not r.failed, r.failed
    assert not list(out.glob(".*"))
    for p in good:
        want = envlight.render(scene, "path", environment=p, width=48, noise=1e-6, max_spp=384)
        np.testing.assert_array_equal(envlight.read_image(out / p.stem / "render.exr"), want)
