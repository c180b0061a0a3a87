"""envlight in Python: exact radiance convolution of HDR environment maps (Kán et al., §3.2).

Maps are float32 numpy arrays of shape ``(H, W, 3)`` holding linear radiance in the file's units,
with envlight's conventions: +z up, rows top to bottom, layouts ``"angular"`` (N×N, the paper's
angular map), ``"equirect"`` (N×2N) and ``"cube"`` (a 6N×N vertical strip, GL face order). All the
work is done by the Rust crates behind the ``envlight`` CLI, with the GIL released.

The two lines a researcher types first::

    import envlight
    maps = envlight.convolve("studio.exr", shininess=[1, 20, 160], size=128)

then ``maps.irradiance``, ``maps.specular[20]`` (arrays), ``maps.report`` (maps.json's fields),
``maps.save("out/")`` (the CLI's folder), ``envlight.shade(maps, normals, views, kd, ks, ao)``,
and a scene rendered as ``envlight render`` renders it: ``envlight.render("scene.json")``.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _envlight
from ._envlight import EnvlightError

__version__: str = _envlight.__version__

__all__ = [
    "EnvlightError",
    "EnvMap",
    "Maps",
    "read_map",
    "write_map",
    "load_maps",
    "convert",
    "convolve",
    "lookup",
    "shade",
    "constant",
    "pixel_directions",
    "methods",
    "simulate_scan",
    "calibrate",
    "capture",
    "render",
    "Rendering",
    "bake_ao",
    "AoObject",
    "scene_info",
    "tonemap",
    "read_image",
    "write_image",
]

PathLike = Union[str, "os.PathLike[str]"]
DEFAULT_SHININESS = (1.0, 5.0, 20.0, 60.0, 160.0)


@dataclass
class EnvMap:
    """An environment map: a float32 ``(H, W, 3)`` array and its layout.

    ``info`` holds what reading the file found (the ``input`` fields of the CLI's maps.json:
    format, layout source, invalid values replaced by 0, warnings); ``None`` for a map made in
    memory.
    """

    array: np.ndarray
    layout: str
    info: Optional[Dict[str, Any]] = None

    def __post_init__(self) -> None:
        # Validates dtype, shape and layout now rather than at first use.
        _envlight.map_stats(self.array, self.layout)

    @property
    def size(self) -> int:
        """The CLI's ``--size``: angular width, equirect height, cube face side."""
        h, w = self.array.shape[:2]
        return h if self.layout == "equirect" else w

    def stats(self) -> Dict[str, Any]:
        """``envlight info``'s statistics: valid pixels, min/max, solid-angle weighted mean,
        brightest direction, and the energy ∫L dω per channel (W·m⁻² for radiance in W·sr⁻¹·m⁻²)."""
        return json.loads(_envlight.map_stats(self.array, self.layout))

    def lookup(self, directions: np.ndarray) -> np.ndarray:
        """Bilinear radiance in unit directions ``(..., 3)`` → ``(..., 3)`` float32."""
        return _envlight.lookup(self.array, directions, self.layout)

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        return self.array if dtype is None else self.array.astype(dtype)


MapLike = Union[EnvMap, np.ndarray, PathLike]


def read_map(path: PathLike, in_layout: Optional[str] = None) -> EnvMap:
    """Reads an .exr, .hdr, .png or .jpg map as the CLI does.

    The layout comes from ``in_layout``, else the file's ``envlight:layout`` attribute, else its
    proportions. NaN, Inf and negative values are set to 0 and counted in ``.info["invalid_values"]``.
    Raises ``FileNotFoundError``, or ``EnvlightError`` with a message naming the file.
    """
    arr, layout, info = _envlight.read_map(os.fspath(path), in_layout)
    return EnvMap(arr, layout, json.loads(info))


def write_map(
    path: PathLike,
    map: Union[EnvMap, np.ndarray],
    layout: Optional[str] = None,
    *,
    half: bool = False,
    force: bool = False,
) -> None:
    """Writes a map atomically (.exr with envlight's layout attribute, or Radiance .hdr).

    An existing file is kept unless ``force`` (``FileExistsError``). ``half`` writes half floats.
    A plain array's layout is ``layout`` or its proportions.
    """
    arr, layout = _array_and_layout(map, layout)
    _envlight.write_map(os.fspath(path), arr, layout, half, force)


def convert(
    map: MapLike,
    layout: str,
    size: int,
    *,
    in_layout: Optional[str] = None,
    supersample: Optional[int] = None,
    in_y_up: bool = False,
    in_yaw: float = 0.0,
    out_y_up: bool = False,
    out_yaw: float = 0.0,
) -> EnvMap:
    """Resamples a map into ``layout`` at ``size`` keeping its energy (``envlight convert``).

    ``in_y_up``/``out_y_up`` and the yaws (degrees about the up axis) convert between envlight's
    +z-up frame and y-up engines.
    """
    src = _as_envmap(map, in_layout)
    out = _envlight.convert(
        src.array, layout, size, src.layout, supersample, in_y_up, in_yaw, out_y_up, out_yaw
    )
    return EnvMap(out, _layout_name(layout))


@dataclass
class Maps:
    """What :func:`convolve` produced (or :func:`load_maps` read).

    ``irradiance`` is Ed (addressed by the normal), ``specular[s]`` is Es_s for Phong shininess
    ``s`` (addressed by the mirrored view direction), all float32 ``(H, W, 3)`` in ``layout``.
    ``report`` holds the fields of the CLI's maps.json (lobes with their quadrature errors,
    method, back end, timings, input).
    """

    irradiance: np.ndarray
    specular: Dict[float, np.ndarray]
    layout: str
    report: Dict[str, Any] = field(default_factory=dict)

    @property
    def shininess(self) -> list:
        return list(self.specular.keys())

    def save(self, out_dir: PathLike, *, force: bool = False, half: bool = False) -> Path:
        """Writes the CLI's output folder (irradiance.exr, specular_s<S>.exr, maps.json).

        The folder appears whole or not at all (written beside it, then renamed); an existing one
        is replaced only with ``force`` and only if envlight wrote it.
        """
        report = dict(self.report)
        out = dict(report.get("output", {}))
        out["precision"] = "f16" if half else "f32"
        report["output"] = out
        files = {e["file"]: e for e in report.get("lobes", [])}
        with atomic_dir(out_dir, force=force) as tmp:
            for name, entry in files.items():
                lobe = entry["lobe"]
                arr = (
                    self.irradiance
                    if lobe.get("kind", lobe.get("type")) == "irradiance" or name == "irradiance.exr"
                    else self.specular[float(lobe["shininess"])]
                )
                _envlight.write_map(os.path.join(tmp, name), arr, self.layout, half, False)
            _write_json(os.path.join(tmp, "maps.json"), report)
        return Path(out_dir)

    def lookup(self, directions: np.ndarray, shininess: Optional[float] = None) -> np.ndarray:
        """Ed in ``directions`` (or Es_s with ``shininess``); see :func:`lookup`."""
        return lookup(self, directions, shininess)


def load_maps(folder: PathLike) -> Maps:
    """Reads a folder written by ``envlight convolve`` (or :meth:`Maps.save`)."""
    folder = Path(folder)
    mj = folder / "maps.json"
    try:
        report = json.loads(mj.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{mj}: no maps.json (not an envlight convolve folder)") from None
    except json.JSONDecodeError as e:
        raise EnvlightError(f"{mj}: not valid JSON ({e})") from None
    irr = None
    spec: Dict[float, np.ndarray] = {}
    layout = None
    for e in report.get("lobes", []):
        name = e.get("file", "")
        if not name or "/" in name or "\\" in name or ".." in name:
            raise EnvlightError(f"{mj}: lobe file {name!r} must be a plain name in the folder")
        m = read_map(folder / name)
        layout = m.layout
        if "shininess" in e["lobe"]:
            spec[float(e["lobe"]["shininess"])] = m.array
        else:
            irr = m.array
    if irr is None or layout is None:
        raise EnvlightError(f"{mj}: no irradiance map listed")
    return Maps(irr, spec, layout, report)


def methods() -> list:
    """The convolution methods this build offers (``method=`` values)."""
    return list(_envlight.methods())


def convolve(
    map: MapLike,
    shininess: Iterable[float] = DEFAULT_SHININESS,
    size: int = 256,
    layout: str = "angular",
    in_layout: Optional[str] = None,
    method: Optional[str] = None,
    tolerance: Optional[float] = None,
    backend: str = "auto",
    *,
    supersample: Union[int, str] = 1,
    isa: str = "auto",
    threads: Optional[int] = None,
    progress: Optional[Callable[[int, int], None]] = None,
    spot_check: Optional[int] = None,
    seed: Optional[int] = None,
) -> Maps:
    """Convolves an environment map into Ed and Es_s maps (paper §3.2, Eq. 1–3), every input pixel
    weighted by its exact solid angle, as ``envlight convolve`` does.

    ``map`` is a file path (read like the CLI: invalid values repaired and counted), an
    :class:`EnvMap`, or a float32 ``(H, W, 3)`` array whose layout is ``in_layout`` or its
    proportions (non-finite or negative values raise ``ValueError``). ``method`` is one of
    :func:`methods` (``"fast"``, the default as in the CLI: the exact sums to ``tolerance``,
    default 1e-4, in |fast − exact| / (|exact| + 0.01·mean|exact|), proven per lobe and
    spot-checked on ``spot_check`` pixels, default 256, chosen with ``seed``; ``"exact"``: the
    paper's f32 SIMD sum, the default with ``backend="gpu"``, which has only it; ``"reference"``:
    the f64 oracle). ``backend`` is ``"auto"`` (a hardware GPU if one is
    found, else the CPU), ``"gpu"`` or ``"cpu"``. ``threads`` caps the CPU threads (default: all
    cores). ``progress(done, total)`` is called from worker threads as tiles finish; an exception
    it raises stops the work and is re-raised here.
    """
    shininess = [float(s) for s in shininess]
    if method is None:
        method = "exact" if backend == "gpu" else "fast"
    if isinstance(map, (str, os.PathLike)):
        src = read_map(map, in_layout)
        input_info = src.info
    else:
        src = _as_envmap(map, in_layout)
        h, w = src.array.shape[:2]
        input_info = {
            "path": None,
            "format": "array",
            "layout": src.layout,
            "layout_source": "explicit" if in_layout or isinstance(map, EnvMap) else "shape",
            "width": w,
            "height": h,
        }
    arrays, report = _envlight.convolve(
        src.array,
        shininess,
        size,
        layout,
        src.layout,
        method,
        tolerance,
        backend,
        supersample,
        isa,
        threads,
        False,
        progress,
        spot_check,
        seed,
    )
    report = json.loads(report)
    report = {"envlight_version": report.pop("envlight_version"), "input": input_info, **report}
    irr = arrays[0]
    spec: Dict[float, np.ndarray] = {}
    for entry, arr in zip(report["lobes"][1:], arrays[1:]):
        spec[float(entry["lobe"]["shininess"])] = arr
    return Maps(irr, spec, _layout_name(layout), report)


def lookup(
    maps: Union[Maps, EnvMap, np.ndarray],
    directions: np.ndarray,
    shininess: Optional[float] = None,
    *,
    layout: Optional[str] = None,
) -> np.ndarray:
    """Bilinear lookup in unit directions ``(..., 3)`` (float32/float64, normalised here) →
    ``(..., 3)`` float32: Ed(n) of a :class:`Maps` (or Es_s with ``shininess``), or the radiance
    of an :class:`EnvMap`/array."""
    arr, layout = _pick(maps, shininess, layout)
    return _envlight.lookup(arr, directions, layout)


def shade(
    maps: Maps,
    normals: np.ndarray,
    views: np.ndarray,
    kd: Sequence[float],
    ks: Sequence[float],
    ao: Union[float, np.ndarray, None] = None,
    shininess: Optional[float] = None,
) -> np.ndarray:
    """The paper's Eq. 4 on arrays: Lo = kd·ao·Ed(n) + ks·Es_s(ωr), ωr = v − 2(v·n)n.

    ``normals`` and ``views`` are ``(..., 3)`` (``views``: camera → surface, as the renderer
    traces them), ``ao`` a float or an ``(...)`` array in [0, 1] (default 1), ``kd``/``ks`` RGB
    reflectances. ``shininess`` picks the specular map (default: the only one, else required).
    """
    if shininess is None:
        if len(maps.specular) != 1:
            raise ValueError(
                f"shade: the maps have shininess {maps.shininess}; pass shininess= to pick one"
            )
        shininess = next(iter(maps.specular))
    spec, _ = _pick(maps, shininess, None)
    return _envlight.shade(
        maps.irradiance,
        spec,
        normals,
        views,
        [float(x) for x in _rgb(kd, "kd")],
        [float(x) for x in _rgb(ks, "ks")],
        ao,
        maps.layout,
        maps.layout,
    )


def constant(layout: str, size: int, value: Sequence[float]) -> EnvMap:
    """A constant map (a white furnace: every lobe's output equals ``value``)."""
    return EnvMap(_envlight.constant(layout, size, list(_rgb(value, "value"))), _layout_name(layout))


def pixel_directions(layout: str, width: int, height: int) -> np.ndarray:
    """The unit direction of every pixel centre, ``(H, W, 3)`` float64 (0 where the layout has no
    pixel, outside the angular disc)."""
    return _envlight.pixel_directions(layout, width, height)


def simulate_scan(
    map: MapLike,
    out: PathLike,
    *,
    in_layout: Optional[str] = None,
    width: int = 640,
    height: int = 480,
    hfov: float = 65.0,
    duration: float = 52.0,
    fps: float = 8.0,
    drift_deg: float = 6.0,
    sweep: bool = True,
    seed: int = 1,
    frames: str = "jpeg",
    quality: int = 95,
    force: bool = False,
) -> Dict[str, Any]:
    """Simulates a phone's rotational scan of an HDR map (paper §3.1) and writes the capture
    folder ``envlight simulate-scan`` writes (capture.json, frames/, bracket/, truth.json),
    atomically. Returns a summary (frames, bracket frames, largest IMU error in degrees)."""
    src = _as_envmap(map, in_layout)
    with atomic_dir(out, force=force) as tmp:
        summary = _envlight.simulate_scan(
            src.array, tmp, src.layout, width, height, hfov, duration, fps, drift_deg, sweep, seed,
            frames, quality,
        )
    return json.loads(summary)


def calibrate(
    bracket: PathLike, out: Optional[PathLike] = None, *, samples: int = 20000, force: bool = False
) -> Dict[str, Any]:
    """Robertson (2003) inverse camera response from a static bracket folder (``envlight
    calibrate``). Returns ``{"response": <the response file's JSON>, **summary}``; with ``out``
    the response file is written atomically, byte for byte what the CLI writes."""
    resp, summary = _envlight.calibrate(os.fspath(bracket), samples)
    if out is not None:
        out = Path(out)
        if out.exists() and not force:
            raise FileExistsError(f"{out}: already exists (pass force=True to replace it)")
        tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
        tmp.write_text(resp)
        os.replace(tmp, out)
    return {"response": json.loads(resp), **json.loads(summary)}


def capture(
    folder: PathLike,
    layout: str = "angular",
    size: int = 256,
    *,
    drift: bool = True,
    fill: bool = False,
    ignore_exposures: bool = False,
):
    """Merges a capture folder (capture.json + frames) into an HDR map (``envlight capture``):
    returns ``(map, coverage, stats)``; coverage R = Σ weights, G = observations, B = 1 where the
    value is only a lower bound."""
    m, cov, stats = _envlight.capture(os.fspath(folder), layout, size, drift, fill, ignore_exposures)
    name = _layout_name(layout)
    return EnvMap(m, name), EnvMap(cov, name), json.loads(stats)


SceneLike = Union[PathLike, Mapping[str, Any]]


def _scene_args(
    scene: SceneLike, base: Optional[PathLike], environment: Optional[PathLike] = None,
    in_layout: Optional[str] = None,
):
    """(path for messages, JSON text or None, base folder or None) for the extension module.

    A path is read by the Rust side itself (size limit, messages naming it) unless an
    ``environment`` replaces its map; a dict is serialised with relative paths resolved against
    ``base`` (default: the current folder).
    """
    if isinstance(scene, (str, os.PathLike)):
        path = os.fspath(scene)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"{path}: no such scene file")
        if environment is None:
            return path, None, None
        try:
            with open(path, "rb") as f:
                text = f.read((16 << 20) + 1)
        except FileNotFoundError:
            raise FileNotFoundError(f"{path}: no such scene file") from None
        if len(text) > 16 << 20:
            raise EnvlightError(f"{path}: scene file of more than 16 MiB is too large")
        try:
            d = json.loads(text)
        except ValueError as e:
            raise EnvlightError(f"{path}: invalid scene: {e}") from None
        if not isinstance(d, dict):
            raise EnvlightError(f"{path}: invalid scene: not a JSON object")
        b = os.fspath(base) if base is not None else (os.path.dirname(path) or ".")
        return path, json.dumps(_with_environment(d, environment, in_layout)), b
    if isinstance(scene, Mapping):
        d = dict(scene)
        if environment is not None:
            d = _with_environment(d, environment, in_layout)
        try:
            text = json.dumps(d)
        except (TypeError, ValueError) as e:
            raise TypeError(f"scene: not JSON-serialisable ({e})") from None
        b = os.fspath(base) if base is not None else os.getcwd()
        return os.path.join(b, "<scene dict>"), text, b
    raise TypeError(f"scene: expected a scene file path or a dict, got {type(scene).__name__}")


def _with_environment(d: Dict[str, Any], environment: PathLike, in_layout: Optional[str]) -> Dict[str, Any]:
    if not isinstance(environment, (str, os.PathLike)):
        raise TypeError(
            "environment: expected the path of an HDR map (it replaces the scene's environment.map); "
            "pass convolved maps as maps="
        )
    env = dict(d.get("environment") or {})
    env.pop("maps", None)
    env.pop("layout", None)
    env["map"] = os.path.abspath(os.fspath(environment))
    if in_layout is not None:
        env["layout"] = in_layout
    d = dict(d)
    d["environment"] = env
    return d


def _maps_arg(maps: Union["Maps", PathLike, None]):
    if maps is None:
        return None
    if isinstance(maps, (str, os.PathLike)):
        maps = load_maps(maps)
    if not isinstance(maps, Maps):
        raise TypeError(f"maps: expected a Maps object or a convolve folder, got {type(maps).__name__}")
    return (maps.irradiance, [(float(s), a) for s, a in maps.specular.items()], maps.layout)


def scene_info(scene: SceneLike, *, base: Optional[PathLike] = None) -> Dict[str, Any]:
    """What a scene needs from its maps: the distinct ``shininess`` values of its materials (in
    the order the renderer uses them), the ``environment_size`` its maps are convolved at (cube
    faces, default 64), the camera's ``width``/``height``, object names and tone mapping."""
    path, text, b = _scene_args(scene, base)
    return json.loads(_envlight.scene_info(path, text, b))


@dataclass
class Rendering:
    """A rendered image: ``image`` linear RGB float32 ``(H, W, 3)`` (the CLI's EXR), ``coverage``
    float32 ``(H, W)`` (fraction of each pixel covered by virtual objects, an alpha), and
    ``info`` (method, size, spp, timings, tone mapping, warnings the CLI would print)."""

    image: np.ndarray
    coverage: np.ndarray
    info: Dict[str, Any]

    def tonemapped(self) -> np.ndarray:
        """uint8 ``(H, W, 3)`` sRGB with the scene's tone mapping: the CLI's PNG."""
        t = self.info.get("tonemap", {})
        return tonemap(self.image, key=t.get("key", 0.18), white=t.get("white"))

    def save(self, png: PathLike, *, force: bool = False) -> Path:
        """Writes ``png`` and the linear ``.exr`` beside it, as ``envlight render --out`` does."""
        png = Path(png)
        if png.suffix.lower() != ".png":
            raise ValueError(f"{png}: must name a .png (the linear .exr is written beside it)")
        exr = png.with_suffix(".exr")
        for p in (png, exr):
            if p.exists() and not force:
                raise FileExistsError(f"{p}: already exists (pass force=True to replace it)")
        _envlight.write_png(os.fspath(png), self.tonemapped(), force)
        _envlight.write_exr(os.fspath(exr), self.image, False, force)
        return png


def render(
    scene: SceneLike,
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
    environment: Optional[PathLike] = None,
    in_layout: Optional[str] = None,
    maps: Union["Maps", PathLike, None] = None,
    base: Optional[PathLike] = None,
    threads: Optional[int] = None,
    tonemapped: bool = False,
    full: bool = False,
):
    """Renders a scene as ``envlight render SCENE --method METHOD`` does (paper §3.3–3.5, Fig. 4)
    and returns its linear image, float32 ``(H, W, 3)``: the pixels of the CLI's EXR, bit for bit.

    ``scene`` is a scene file (JSON, paths relative to it) or the same content as a dict (paths
    relative to ``base``, default the current folder). ``method``: ``"ours"`` (the two lookups
    into exactly convolved maps, Lo = kd·AO·Ed(n) + ks·Es_s(ωr); ``lights=True`` adds the map's
    extracted dominant lights as shadowed direct light), ``"mip"`` (MIP-mapped reflection maps, the
    common approach) or ``"path"`` (the path-traced reference, to ``noise`` relative standard
    error or ``max_spp``). ``width``/``height`` override the camera's (the other side follows the
    aspect), ``aa`` the k×k samples per pixel, ``ao_samples`` the AO directions per point.

    ``environment`` (a map file) replaces the scene's light, read as the CLI reads
    ``environment.map`` (``in_layout`` if its shape does not tell); ``maps`` (a :class:`Maps`, e.g.
    from :func:`convolve` with ``layout="cube", method="exact"``, or a convolve folder) are used
    instead of convolving. ``threads`` caps the CPU threads (the result does not depend on it).

    Returns the image; with ``tonemapped=True`` ``(image, srgb8)`` where ``srgb8`` is the CLI's
    PNG as uint8 ``(H, W, 3)``; with ``full=True`` a :class:`Rendering` (image, coverage, info).
    Scene errors raise ``EnvlightError`` with envlight's message (naming the file), a missing file
    ``FileNotFoundError``, bad arguments ``ValueError``/``TypeError``.
    """
    if method not in ("ours", "mip", "path"):
        raise ValueError(f"method '{method}' is not one of 'ours', 'mip', 'path'")
    path, text, b = _scene_args(scene, base, environment, in_layout)
    img, cov, info = _envlight.render(
        path, text, b, method, width, height, aa, ao_samples, bool(lights), light_samples,
        float(noise), max_spp, _maps_arg(maps), threads,
    )
    r = Rendering(img, cov, json.loads(info))
    if full:
        return r
    if tonemapped:
        return img, r.tonemapped()
    return img


@dataclass
class AoObject:
    """One object's baked ambient occlusion (paper §3.4): ``kind`` ``"lightmap"`` (``ao`` float32
    ``(S, S)``, row 0 at v = 0, addressed by the mesh's lightmap UVs) or ``"vertex"`` (``ao``
    float32 ``(V,)`` in vertex order). Real proxies with lightmaps also get ``ao_real`` (only
    real geometry occluding) and ``shadow`` = A / A_real, the contact-shadow ratio."""

    name: str
    real: bool
    kind: str
    ao: np.ndarray
    ao_real: Optional[np.ndarray] = None
    shadow: Optional[np.ndarray] = None


def bake_ao(
    scene: SceneLike,
    *,
    samples: Optional[int] = None,
    seed: Optional[int] = None,
    lightmap_size: Optional[int] = None,
    max_distance: Optional[float] = None,
    base: Optional[PathLike] = None,
    threads: Optional[int] = None,
) -> Tuple[Dict[str, AoObject], Dict[str, Any]]:
    """Bakes every object's AO as ``envlight bake-ao`` does (the same values its NAME.ao.exr /
    NAME.ao.json / NAME.shadow.exr hold). The keyword arguments override the scene's ``ao``
    settings. Returns ``({name: AoObject}, info)``, info holding ao.json's fields (directions per
    point, max distance, seed, per-object standard errors, seconds)."""
    path, text, b = _scene_args(scene, base)
    objs, info = _envlight.bake_ao(path, text, b, samples, seed, lightmap_size, max_distance, threads)
    out = {name: AoObject(name, real, kind, ao, ao_real, shadow) for name, real, kind, ao, ao_real, shadow in objs}
    return out, json.loads(info)


def tonemap(image: np.ndarray, key: float = 0.18, white: Optional[float] = None) -> np.ndarray:
    """Reinhard (2002) with the image's log-average luminance as the key's reference (``white``:
    L_white, default the image's maximum), then sRGB, as uint8 ``(H, W, 3)``: the CLI's PNG."""
    return _envlight.tonemap(image, key, white)


def read_image(path: PathLike) -> np.ndarray:
    """Any image envlight reads (EXR, .hdr, PNG, JPEG) as linear float32 ``(H, W, 3)`` without a
    map layout: renders, lightmaps (grey RGB), photos."""
    return _envlight.read_image(os.fspath(path))


def write_image(path: PathLike, image: np.ndarray, *, half: bool = False, force: bool = False) -> None:
    """Writes an image atomically: float32 ``(H, W, 3)`` as ``.exr`` (the CLI's render EXR),
    uint8 ``(H, W, 3)`` as ``.png``."""
    p = os.fspath(path)
    if p.lower().endswith(".png"):
        _envlight.write_png(p, image, force)
    elif p.lower().endswith(".exr"):
        _envlight.write_exr(p, image, half, force)
    else:
        raise ValueError(f"{p}: write_image writes .exr (float32) or .png (uint8)")


# --- helpers -----------------------------------------------------------------------------------


def _rgb(v: Sequence[float], name: str) -> Sequence[float]:
    v = list(v) if not isinstance(v, (int, float)) else [v, v, v]
    if len(v) != 3:
        raise ValueError(f"{name}: expected 3 values (RGB), got {len(v)}")
    return v


def _layout_name(layout: str) -> str:
    l = layout.strip().lower()
    return {"probe": "angular", "equirectangular": "equirect", "latlong": "equirect", "cubemap": "cube"}.get(l, l)


def _as_envmap(map: MapLike, in_layout: Optional[str]) -> EnvMap:
    if isinstance(map, EnvMap):
        if in_layout is not None and _layout_name(in_layout) != map.layout:
            return EnvMap(map.array, _layout_name(in_layout))
        return map
    if isinstance(map, (str, os.PathLike)):
        return read_map(map, in_layout)
    if isinstance(map, np.ndarray):
        if map.ndim != 3:
            raise ValueError(f"map: expected shape (H, W, 3), got {map.shape}")
        layout = in_layout or _infer_layout(map.shape[0], map.shape[1])
        return EnvMap(map, _layout_name(layout))
    raise TypeError(f"map: expected a path, an EnvMap or a numpy array, got {type(map).__name__}")


def _infer_layout(h: int, w: int) -> str:
    if w == 2 * h:
        return "equirect"
    if w == h:
        return "angular"
    if h == 6 * w:
        return "cube"
    raise ValueError(
        f"map: cannot tell the layout of a {h}×{w} (H×W) array (W = 2H is equirect, W = H angular, "
        "H = 6W a cube strip); pass in_layout"
    )


def _array_and_layout(map: Union[EnvMap, np.ndarray], layout: Optional[str]):
    if isinstance(map, EnvMap):
        return map.array, layout or map.layout
    return map, layout


def _pick(maps: Union[Maps, EnvMap, np.ndarray], shininess: Optional[float], layout: Optional[str]):
    if isinstance(maps, Maps):
        if shininess is None:
            return maps.irradiance, maps.layout
        try:
            return maps.specular[float(shininess)], maps.layout
        except KeyError:
            raise KeyError(
                f"no specular map for shininess {shininess}; the maps have {maps.shininess}"
            ) from None
    if shininess is not None:
        raise ValueError("shininess= picks a specular map of a Maps object, not of a single map")
    if isinstance(maps, EnvMap):
        return maps.array, layout or maps.layout
    return maps, layout


def _write_json(path: str, value: Any) -> None:
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(value, f, indent=2)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


_OURS = ("maps.json", "demo.json", "truth.json", "ao.json", "compare.json", "render.json")


class atomic_dir:
    """A folder written beside its target and renamed into place on success (the CLI's rule:
    nothing is left behind on error; an existing folder is replaced only with ``force`` and only
    if it is empty or envlight's)."""

    def __init__(self, target: PathLike, force: bool = False):
        self.target = Path(target)
        self.force = force
        if self.target.exists():
            if not force:
                raise FileExistsError(f"{self.target}: already exists (pass force=True to replace it)")
            ours = any((self.target / n).is_file() for n in _OURS)
            empty = self.target.is_dir() and not any(self.target.iterdir())
            if not self.target.is_dir() or not (ours or empty):
                raise FileExistsError(
                    f"{self.target}: exists and is not an envlight output folder; refusing to replace it"
                )
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.target.with_name(f".{self.target.name}.tmp-{os.getpid()}")

    def __enter__(self) -> str:
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.tmp.mkdir()
        return str(self.tmp)

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return
        old = self.target.with_name(f".{self.target.name}.old-{os.getpid()}")
        had_old = self.target.exists()
        if had_old:
            if not self.force:
                shutil.rmtree(self.tmp, ignore_errors=True)
                raise FileExistsError(f"{self.target}: appeared while working (pass force=True)")
            os.replace(self.target, old)
        try:
            os.replace(self.tmp, self.target)
        except OSError:
            if had_old:
                os.replace(old, self.target)
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
        if had_old:
            shutil.rmtree(old, ignore_errors=True)
