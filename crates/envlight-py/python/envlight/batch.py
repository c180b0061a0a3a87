"""envlight.batch: whole HDRI datasets convolved on a Ray cluster (one Ray task per map).

Each input map becomes one Ray task that runs :func:`envlight.convolve` and writes the CLI's
output folder ``OUT/<stem>/`` (irradiance.exr, specular_s<S>.exr, maps.json) atomically: written
beside it and renamed, so a folder is either whole or absent, whatever kills the worker. A map
whose folder already exists with the same parameters and the same input bytes (sha256 recorded in
its maps.json) is skipped, so a stopped run resumes where it stopped. A map that fails (corrupt
file, bad layout) is collected with its error, in the result and in the manifest, without
stopping the others; a worker that dies is retried by Ray (``max_retries``). ``OUT/manifest.json``
(or ``.parquet``) lists every input with its status, output, timing and worker, plus the
parameters and the run's throughput.

A local Ray instance is started by default (``num_cpus`` caps it); ``address="auto"`` or
``"ray://host:10001"`` joins a cluster whose nodes all see ``inputs`` and ``out_dir`` (a shared
file system). Command line: ``envlight-batch convolve IN... --out OUT``.

:func:`render_dataset` does the same for a relighting dataset: one scene rendered under every map
(``envlight-batch render IN... --scene scene.json --out OUT``), each task convolving its map (or
reusing a convolve folder) and rendering as ``envlight render`` does.
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import json
import os
import shutil
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np

import envlight

PathLike = Union[str, "os.PathLike[str]"]
MAP_SUFFIXES = (".exr", ".hdr", ".pic", ".png", ".jpg", ".jpeg")


@dataclass
class Failure:
    """An input that could not be processed, with envlight's message."""

    path: str
    error: str


@dataclass
class BatchResult:
    """What a dataset run did: output folders written (``done``), inputs whose outputs were
    already there with the same parameters (``skipped``), and ``failed`` (path, error) pairs."""

    done: List[str] = field(default_factory=list)
    skipped: List[str] = field(default_factory=list)
    failed: List[Failure] = field(default_factory=list)
    manifest: Optional[str] = None
    wall_seconds: float = 0.0
    entries: List[Dict[str, Any]] = field(default_factory=list)

    @property
    def maps_per_second(self) -> float:
        n = len(self.done)
        return n / self.wall_seconds if self.wall_seconds > 0 else 0.0


def expand_inputs(inputs: Union[PathLike, Iterable[PathLike]]) -> List[Path]:
    """Files, folders (their maps, sorted) and glob patterns → a sorted list of map files."""
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    out: List[Path] = []
    for item in inputs:
        s = os.fspath(item)
        p = Path(s)
        if p.is_dir():
            out += sorted(q for q in p.iterdir() if q.suffix.lower() in MAP_SUFFIXES and q.is_file())
        elif any(c in s for c in "*?["):
            out += sorted(Path(q) for q in glob.glob(s, recursive=True))
        else:
            out.append(p)  # missing files are reported as failures, with the reader's message
    seen, uniq = set(), []
    for p in out:
        k = os.path.abspath(p)
        if k not in seen:
            seen.add(k)
            uniq.append(p)
    return uniq


def output_names(inputs: Sequence[Path]) -> List[str]:
    """One output folder name per input: its stem, refusing two inputs with the same stem (their
    outputs would overwrite each other)."""
    names: Dict[str, Path] = {}
    for p in inputs:
        stem = p.stem
        if stem in names:
            raise ValueError(
                f"{p} and {names[stem]} would both write '{stem}/'; rename one or run them separately"
            )
        names[stem] = p
    return [p.stem for p in inputs]


def sha256_of(path: PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _is_complete(target: Path, params: Dict[str, Any], digest: Optional[str]) -> bool:
    """True when ``target`` holds a finished output of the same job for the same input bytes."""
    try:
        report = json.loads((target / "maps.json").read_text())
    except (OSError, ValueError):
        return False
    b = report.get("batch", {})
    if b.get("params") != params or digest is None or b.get("input_sha256") != digest:
        return False
    return all((target / e["file"]).is_file() for e in report.get("lobes", []))


def convolve_one(path: str, target: str, params: Dict[str, Any], threads: int) -> Dict[str, Any]:
    """One map: convolve and write ``target`` atomically. Library errors come back as a failed
    entry (they are deterministic: retrying cannot help); a lost worker is Ray's to retry."""
    t0 = time.perf_counter()
    entry: Dict[str, Any] = {
        "input": path,
        "output": target,
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }
    try:
        digest = sha256_of(path)
        if _is_complete(Path(target), params, digest):
            entry.update(status="skipped", seconds=time.perf_counter() - t0)
            return entry
        maps = envlight.convolve(
            path,
            shininess=params["shininess"],
            size=params["size"],
            layout=params["layout"],
            in_layout=params["in_layout"],
            method=params["method"],
            tolerance=params["tolerance"],
            backend=params["backend"],
            supersample=params["supersample"],
            threads=threads,
        )
        maps.report["batch"] = {"params": params, "input_sha256": digest}
        # A partial folder from an earlier, killed attempt is replaced; a finished one of other
        # parameters too (the job owns OUT/<stem>/).
        maps.save(target, force=True, half=params["half"])
        r = maps.report["report"]
        entry.update(
            status="done",
            seconds=time.perf_counter() - t0,
            convolve_seconds=r["wall_seconds"],
            lobe_pairs_per_second=r["lobe_pairs_per_second"],
            files=[e["file"] for e in maps.report["lobes"]] + ["maps.json"],
            input_sha256=digest,
        )
    except (envlight.EnvlightError, OSError, ValueError, KeyError) as e:
        entry.update(status="failed", error=f"{type(e).__name__}: {e}", seconds=time.perf_counter() - t0)
    return entry


def _progress(total: int, enabled: bool, desc: str = "convolving"):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # progress on stderr, one line per map
        return None
    return tqdm(total=total, unit="map", desc=desc, file=sys.stderr)


def _write_manifest(path: Path, manifest: Dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    if path.suffix == ".parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise RuntimeError(f"{path}: a Parquet manifest needs pyarrow (pip install pyarrow)") from None
        rows = [
            {k: (json.dumps(v) if isinstance(v, (list, dict)) else v) for k, v in e.items()}
            for e in manifest["entries"]
        ]
        table = pa.Table.from_pylist(rows)
        meta = {k: json.dumps(v) for k, v in manifest.items() if k != "entries"}
        table = table.replace_schema_metadata(meta)
        pq.write_table(table, tmp)
    else:
        with open(tmp, "w") as f:
            json.dump(manifest, f, indent=2)
            f.flush()
            os.fsync(f.fileno())
    os.replace(tmp, path)


def _remove_stale_tmp(out_dir: Path, names: Sequence[str]) -> None:
    """Temporary folders of killed attempts (``.<stem>.tmp-<pid>``): never a finished output."""
    for n in names:
        for t in out_dir.glob(f".{glob.escape(n)}.tmp-*"):
            shutil.rmtree(t, ignore_errors=True)
        for t in out_dir.glob(f".{glob.escape(n)}.old-*"):
            shutil.rmtree(t, ignore_errors=True)


def convolve_dataset(
    inputs: Union[PathLike, Iterable[PathLike]],
    out_dir: PathLike,
    shininess: Sequence[float] = envlight.DEFAULT_SHININESS,
    size: int = 256,
    layout: str = "angular",
    *,
    in_layout: Optional[str] = None,
    method: str = "fast",
    tolerance: Optional[float] = None,
    supersample: Union[int, str] = 1,
    half: bool = False,
    address: Optional[str] = None,
    num_cpus: Optional[int] = None,
    cpus_per_task: int = 1,
    max_retries: int = 3,
    manifest: str = "manifest.json",
    progress: bool = True,
) -> BatchResult:
    """Convolves every map of ``inputs`` into ``out_dir/<stem>/`` on Ray; see the module doc.

    ``cpus_per_task`` is both Ray's CPU reservation and the convolution's thread count, so
    ``num_cpus / cpus_per_task`` maps run at once without oversubscribing the cores.
    """
    files = expand_inputs(inputs)
    names = output_names(files)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = {
        "shininess": [float(s) for s in shininess],
        "size": int(size),
        "layout": envlight._layout_name(layout),
        "in_layout": in_layout,
        "method": method,
        "tolerance": tolerance,
        "supersample": supersample,
        "half": bool(half),
        # Batch tasks run on the CPU: workers share their node's cores, not one GPU.
        "backend": "cpu",
        "envlight_version": envlight.__version__,
    }
    if method not in envlight.methods():
        raise ValueError(f"method '{method}' is not one of {envlight.methods()}")

    return _run_dataset(
        "envlight convolve dataset",
        files,
        names,
        out,
        params,
        convolve_one,
        lambda p, t: (p, t, params, cpus_per_task),
        _is_complete,
        address=address,
        num_cpus=num_cpus,
        cpus_per_task=cpus_per_task,
        max_retries=max_retries,
        manifest=manifest,
        progress=progress,
        desc="convolving",
    )


def _run_dataset(
    kind: str,
    files: Sequence[Path],
    names: Sequence[str],
    out: Path,
    params: Dict[str, Any],
    fn,
    task_args,
    is_complete,
    *,
    address: Optional[str],
    num_cpus: Optional[int],
    cpus_per_task: int,
    max_retries: int,
    manifest: str,
    progress: bool,
    desc: str,
) -> BatchResult:
    """The Ray driver both dataset jobs share: skip finished outputs, one task per remaining
    input (``fn(*task_args(abs input, abs target))``), collect entries as tasks finish, write the
    manifest."""
    import ray

    _remove_stale_tmp(out, names)
    started_here = not ray.is_initialized()
    if started_here:
        local = {"_node_ip_address": "127.0.0.1"} if address is None else {}
        ray.init(
            address=address,
            num_cpus=num_cpus if address is None else None,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
            **local,  # a local instance listens on loopback only
        )
    t0 = time.perf_counter()
    result = BatchResult()
    try:
        task = ray.remote(num_cpus=cpus_per_task, max_retries=max_retries, retry_exceptions=False)(fn)
        bar = _progress(len(files), progress, desc)
        pending = {}
        for p, n in zip(files, names):
            target = out / n
            # Resuming: a finished folder of the same job and input bytes is not resubmitted.
            digest = sha256_of(p) if p.is_file() and target.is_dir() else None
            if digest is not None and is_complete(target, params, digest):
                result.skipped.append(os.path.abspath(target))
                result.entries.append(
                    {"input": os.path.abspath(p), "output": os.path.abspath(target), "status": "skipped"}
                )
                if bar is not None:
                    bar.update(1)
                continue
            ref = task.remote(*task_args(os.path.abspath(p), os.path.abspath(target)))
            pending[ref] = p
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ref = ready[0]
            src = pending.pop(ref)
            try:
                entry = ray.get(ref)
            except Exception as e:  # retries exhausted (worker lost each time) or similar
                entry = {"input": os.path.abspath(src), "status": "failed", "error": f"{type(e).__name__}: {e}"}
            result.entries.append(entry)
            status = entry["status"]
            if status == "done":
                result.done.append(entry["output"])
            elif status == "skipped":
                result.skipped.append(entry["output"])
            else:
                result.failed.append(Failure(entry["input"], entry["error"]))
            if bar is not None:
                bar.set_postfix(done=len(result.done), skipped=len(result.skipped), failed=len(result.failed))
                bar.update(1)
            elif progress:
                print(f"envlight-batch: {status}: {entry['input']}", file=sys.stderr)
        if bar is not None:
            bar.close()
        result.wall_seconds = time.perf_counter() - t0
        cluster_cpus = ray.cluster_resources().get("CPU", 0)
    finally:
        if started_here:
            ray.shutdown()
    result.entries.sort(key=lambda e: e["input"])
    mpath = out / manifest
    _write_manifest(
        mpath,
        {
            "kind": kind,
            "params": params,
            "inputs": len(files),
            "done": len(result.done),
            "skipped": len(result.skipped),
            "failed": len(result.failed),
            "cluster_cpus": cluster_cpus,
            "cpus_per_task": cpus_per_task,
            "wall_seconds": result.wall_seconds,
            "maps_per_second": result.maps_per_second,
            "entries": result.entries,
        },
    )
    result.manifest = str(mpath)
    return result


RENDER_FILES = ("render.exr", "render.png", "coverage.exr", "render.json")


def _render_complete(target: Path, params: Dict[str, Any], digest: Optional[str]) -> bool:
    """True when ``target`` holds a finished render of the same job for the same input bytes."""
    try:
        info = json.loads((target / "render.json").read_text())
    except (OSError, ValueError):
        return False
    b = info.get("batch", {})
    if b.get("params") != params or digest is None or b.get("input_sha256") != digest:
        return False
    if not all((target / f).is_file() for f in RENDER_FILES):
        return False
    return not b.get("maps_saved") or (target / "maps" / "maps.json").is_file()


def render_one(path: str, target: str, scene: Dict[str, Any], params: Dict[str, Any], threads: int) -> Dict[str, Any]:
    """One map: the scene lit by it, written to ``target`` atomically (render.exr linear, render.png
    tone-mapped as the CLI writes them, coverage.exr, render.json, and maps/ when the task
    convolved them). Library errors come back as a failed entry; a lost worker is Ray's to retry."""
    t0 = time.perf_counter()
    entry: Dict[str, Any] = {"input": path, "output": target, "host": socket.gethostname(), "pid": os.getpid()}
    try:
        digest = sha256_of(path)
        if _render_complete(Path(target), params, digest):
            entry.update(status="skipped", seconds=time.perf_counter() - t0)
            return entry
        maps, reused = None, None
        if params["maps_dir"] is not None:
            cand = Path(params["maps_dir"]) / Path(path).stem
            if (cand / "maps.json").is_file():
                maps, reused = envlight.load_maps(cand), str(cand)
        convolve_seconds = 0.0
        if maps is None and params["save_maps"]:
            # What `envlight render` does with environment.map (the exact method into cube faces of
            # environment.size), done here so the maps can be kept beside the render.
            t1 = time.perf_counter()
            maps = envlight.convolve(
                path, shininess=scene["shininess"], size=scene["environment_size"], layout="cube",
                in_layout=params["in_layout"], method="exact", backend="cpu", threads=threads,
            )
            convolve_seconds = time.perf_counter() - t1
        r = envlight.render(
            json.loads(scene["text"]), params["method"], environment=path, in_layout=params["in_layout"],
            maps=maps, base=scene["base"], width=params["width"], height=params["height"], aa=params["aa"],
            ao_samples=params["ao_samples"], lights=params["lights"], light_samples=params["light_samples"],
            noise=params["noise"], max_spp=params["max_spp"], threads=threads, full=True,
        )
        saved = maps is not None and reused is None
        info = dict(r.info)
        info["batch"] = {"params": params, "input_sha256": digest, "maps_from": reused, "maps_saved": saved}
        cov = np.repeat(r.coverage[..., None], 3, axis=2).astype(np.float32)
        with envlight.atomic_dir(target, force=True) as tmp:
            envlight.write_image(os.path.join(tmp, "render.exr"), r.image)
            envlight.write_image(os.path.join(tmp, "render.png"), r.tonemapped())
            envlight.write_image(os.path.join(tmp, "coverage.exr"), cov)
            if saved:
                maps.save(os.path.join(tmp, "maps"))
            envlight._write_json(os.path.join(tmp, "render.json"), info)
        entry.update(
            status="done",
            seconds=time.perf_counter() - t0,
            convolve_seconds=convolve_seconds,
            render_seconds=info.get("render_seconds"),
            ao_seconds=info.get("ao_seconds"),
            maps_from=reused,
            files=list(RENDER_FILES) + (["maps/"] if saved else []),
            input_sha256=digest,
        )
    except (envlight.EnvlightError, OSError, ValueError, KeyError, TypeError) as e:
        entry.update(status="failed", error=f"{type(e).__name__}: {e}", seconds=time.perf_counter() - t0)
    return entry


def render_dataset(
    maps_inputs: Union[PathLike, Iterable[PathLike]],
    scene: Union[PathLike, Dict[str, Any]],
    out_dir: PathLike,
    method: str = "ours",
    *,
    width: Optional[int] = None,
    height: Optional[int] = None,
    aa: Optional[int] = None,
    ao_samples: Optional[int] = None,
    lights: bool = False,
    light_samples: int = 64,
    noise: float = 0.01,
    max_spp: int = 4096,
    in_layout: Optional[str] = None,
    save_maps: bool = True,
    maps_dir: Optional[PathLike] = None,
    base: Optional[PathLike] = None,
    address: Optional[str] = None,
    num_cpus: Optional[int] = None,
    cpus_per_task: int = 1,
    max_retries: int = 3,
    manifest: str = "manifest.json",
    progress: bool = True,
) -> BatchResult:
    """A relighting dataset: ``scene`` rendered under every map of ``maps_inputs``, one Ray task
    per map, into ``out_dir/<stem>/`` (render.exr: linear, the pixels ``envlight render`` writes
    for the scene with ``environment.map`` set to that map; render.png tone-mapped; coverage.exr
    the virtual objects' alpha; render.json its info and the job's parameters; maps/ the
    convolved maps when ``save_maps``).

    ``scene`` is a scene file or dict (see :func:`envlight.render`); its environment is replaced
    by each map. ``maps_dir`` reuses existing maps: ``maps_dir/<stem>/`` (e.g. a
    :func:`convolve_dataset` output holding the scene's shininess values) instead of convolving.
    ``method``, ``width``, ``height``, ``aa``, ``ao_samples``, ``lights``, ``noise``, ``max_spp``
    are :func:`envlight.render`'s. Resuming, failures, retries, the manifest and ``address`` /
    ``num_cpus`` / ``cpus_per_task`` work as in :func:`convolve_dataset`; all nodes must see the
    inputs, the scene's files and ``out_dir``.
    """
    if method not in ("ours", "mip", "path"):
        raise ValueError(f"method '{method}' is not one of 'ours', 'mip', 'path'")
    files = expand_inputs(maps_inputs)
    names = output_names(files)
    out = Path(out_dir)
    # The scene travels as text with an absolute base folder; bad scenes fail here, not per map.
    if isinstance(scene, (str, os.PathLike)):
        sp = Path(scene)
        try:
            text = sp.read_text()
        except FileNotFoundError:
            raise FileNotFoundError(f"{sp}: no such scene file") from None
        b = Path(base) if base is not None else sp.parent
        sd = json.loads(text)
    else:
        sd = dict(scene)
        b = Path(base) if base is not None else Path.cwd()
    b = b.resolve()
    # Validated with the environment every task gives it (a map file in place of the scene's own).
    info = envlight.scene_info(envlight._with_environment(sd, "each-input.exr", in_layout), base=b)
    text = json.dumps(sd, sort_keys=True)
    out.mkdir(parents=True, exist_ok=True)
    params = {
        "scene_sha256": hashlib.sha256(text.encode()).hexdigest(),
        "method": method,
        "width": width,
        "height": height,
        "aa": aa,
        "ao_samples": ao_samples,
        "lights": bool(lights),
        "light_samples": int(light_samples),
        "noise": float(noise),
        "max_spp": int(max_spp),
        "in_layout": in_layout,
        "save_maps": bool(save_maps) and method != "path",
        "maps_dir": os.path.abspath(maps_dir) if maps_dir is not None else None,
        "envlight_version": envlight.__version__,
    }
    payload = {"text": text, "base": str(b), "shininess": info["shininess"],
               "environment_size": info["environment_size"]}
    return _run_dataset(
        "envlight render dataset",
        files,
        names,
        out,
        params,
        render_one,
        lambda p, t: (p, t, payload, params, cpus_per_task),
        _render_complete,
        address=address,
        num_cpus=num_cpus,
        cpus_per_task=cpus_per_task,
        max_retries=max_retries,
        manifest=manifest,
        progress=progress,
        desc="rendering",
    )


def _ray_options(c: argparse.ArgumentParser) -> None:
    c.add_argument("--address", help="Ray cluster address ('auto', 'ray://head:10001'); default: a local Ray")
    c.add_argument("--num-cpus", type=int, help="CPUs of the local Ray instance")
    c.add_argument("--cpus-per-task", type=int, default=1)
    c.add_argument("--max-retries", type=int, default=3)
    c.add_argument("--manifest", default="manifest.json", help="manifest.json or manifest.parquet")
    c.add_argument("--quiet", "-q", action="store_true")


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``envlight-batch convolve IN... --out OUT`` or ``envlight-batch render IN... --scene S --out
    OUT`` ``[--address ADDR] [--num-cpus N] …``"""
    ap = argparse.ArgumentParser(prog="envlight-batch", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("convolve", help="convolve every map into OUT/<stem>/ (the CLI's folders)")
    c.add_argument("inputs", nargs="+", help="map files, folders or glob patterns")
    c.add_argument("--out", required=True)
    c.add_argument("--shininess", default="1,5,20,60,160")
    c.add_argument("--size", type=int, default=256)
    c.add_argument("--layout", default="angular", choices=["angular", "equirect", "cube"])
    c.add_argument("--in-layout", choices=["angular", "equirect", "cube"])
    c.add_argument("--method", default="fast")
    c.add_argument("--tolerance", type=float)
    c.add_argument("--supersample", default="1")
    c.add_argument("--half", action="store_true")
    _ray_options(c)
    r = sub.add_parser("render", help="render a scene lit by every map into OUT/<stem>/ (a relighting dataset)")
    r.add_argument("inputs", nargs="+", help="map files, folders or glob patterns")
    r.add_argument("--scene", required=True, help="scene file (JSON) whose environment each map replaces")
    r.add_argument("--out", required=True)
    r.add_argument("--method", default="ours", choices=["ours", "mip", "path"])
    r.add_argument("--width", type=int)
    r.add_argument("--height", type=int)
    r.add_argument("--aa", type=int)
    r.add_argument("--ao-samples", type=int)
    r.add_argument("--lights", action="store_true")
    r.add_argument("--light-samples", type=int, default=64)
    r.add_argument("--noise", type=float, default=0.01)
    r.add_argument("--max-spp", type=int, default=4096)
    r.add_argument("--in-layout", choices=["angular", "equirect", "cube"])
    r.add_argument("--no-maps", action="store_true", help="do not keep the convolved maps (OUT/<stem>/maps/)")
    r.add_argument("--maps-dir", help="reuse MAPS_DIR/<stem>/ (a convolve output) instead of convolving")
    _ray_options(r)
    a = ap.parse_args(argv)
    common = dict(
        address=a.address,
        num_cpus=a.num_cpus,
        cpus_per_task=a.cpus_per_task,
        max_retries=a.max_retries,
        manifest=a.manifest,
        progress=not a.quiet,
    )
    try:
        if a.cmd == "convolve":
            try:
                shininess = [float(s) for s in a.shininess.split(",") if s.strip()]
            except ValueError:
                print(f"envlight-batch: error: --shininess {a.shininess!r} is not a comma-separated list of numbers", file=sys.stderr)
                return 2
            ss: Union[int, str] = a.supersample if a.supersample == "auto" else int(a.supersample)
            res = convolve_dataset(
                a.inputs, a.out, shininess, a.size, a.layout, in_layout=a.in_layout, method=a.method,
                tolerance=a.tolerance, supersample=ss, half=a.half, **common,
            )
        else:
            res = render_dataset(
                a.inputs, a.scene, a.out, a.method, width=a.width, height=a.height, aa=a.aa,
                ao_samples=a.ao_samples, lights=a.lights, light_samples=a.light_samples, noise=a.noise,
                max_spp=a.max_spp, in_layout=a.in_layout, save_maps=not a.no_maps, maps_dir=a.maps_dir,
                **common,
            )
    except (ValueError, RuntimeError, OSError, envlight.EnvlightError) as e:
        print(f"envlight-batch: error: {e}", file=sys.stderr)
        return 1
    print(
        f"{a.out}: {len(res.done)} done, {len(res.skipped)} skipped, {len(res.failed)} failed in "
        f"{res.wall_seconds:.2f} s ({res.maps_per_second:.2f} maps/s); manifest {res.manifest}"
    )
    for f in res.failed:
        print(f"envlight-batch: failed: {f.path}: {f.error}", file=sys.stderr)
    return 1 if res.failed else 0


if __name__ == "__main__":
    sys.exit(main())
