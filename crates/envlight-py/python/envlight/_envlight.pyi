"""Type stubs of the extension module (the Rust side of envlight; use the `envlight` package)."""

from typing import Callable, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

class EnvlightError(Exception):
    """An envlight operation failed; the message names the file and the problem."""

F32Map = npt.NDArray[np.float32]  # (H, W, 3)
Vectors = Union[npt.NDArray[np.float32], npt.NDArray[np.float64]]  # (..., 3)

def read_map(path: str, in_layout: Optional[str] = None) -> Tuple[F32Map, str, str]:
    """(array, layout, info JSON) of a map file, repaired and counted as the CLI reads it."""

def write_map(
    path: str, array: F32Map, layout: Optional[str] = None, half: bool = False, force: bool = False
) -> None:
    """Atomic .exr (with the layout attribute) or .hdr."""

def convert(
    array: F32Map,
    layout: str,
    size: int,
    in_layout: Optional[str] = None,
    supersample: Optional[int] = None,
    in_y_up: bool = False,
    in_yaw: float = 0.0,
    out_y_up: bool = False,
    out_yaw: float = 0.0,
) -> F32Map: ...
def map_stats(array: F32Map, layout: Optional[str] = None) -> str:
    """JSON of `envlight info`'s statistics plus the energy per channel."""

def lookup(array: F32Map, directions: Vectors, layout: Optional[str] = None) -> npt.NDArray[np.float32]: ...
def shade(
    irradiance: F32Map,
    specular: F32Map,
    normals: Vectors,
    views: Vectors,
    kd: Sequence[float],
    ks: Sequence[float],
    ao: Union[float, npt.NDArray[np.floating], None] = None,
    layout: Optional[str] = None,
    specular_layout: Optional[str] = None,
) -> npt.NDArray[np.float32]: ...
def constant(layout: str, size: int, value: Sequence[float]) -> F32Map: ...
def pixel_directions(layout: str, width: int, height: int) -> npt.NDArray[np.float64]: ...
def methods() -> List[str]: ...
def convolve(
    array: F32Map,
    shininess: Sequence[float],
    size: int = 256,
    layout: str = "angular",
    in_layout: Optional[str] = None,
    method: str = "exact",
    tolerance: Optional[float] = None,
    backend: str = "auto",
    supersample: Union[int, str, None] = None,
    isa: str = "auto",
    threads: Optional[int] = None,
    half: bool = False,
    progress: Optional[Callable[[int, int], None]] = None,
    spot_check: Optional[int] = None,
    seed: Optional[int] = None,
) -> Tuple[List[F32Map], str]:
    """([irradiance, specular per distinct shininess...], maps.json fields as JSON without `input`)."""
def simulate_scan(
    array: F32Map,
    dir: str,
    layout: Optional[str] = None,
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
) -> str:
    """Writes a simulated capture folder's files into `dir`; summary JSON."""

def calibrate(bracket: str, samples: int = 20000) -> Tuple[str, str]:
    """(response JSON as `envlight calibrate` writes it, summary JSON)."""

def capture(
    folder: str,
    layout: str = "angular",
    size: int = 256,
    drift: bool = True,
    fill: bool = False,
    ignore_exposures: bool = False,
) -> Tuple[F32Map, F32Map, str]:
    """(map, coverage, stats JSON) of a capture folder."""

MapsArg = Tuple[F32Map, List[Tuple[float, F32Map]], Optional[str]]

def render(
    scene: str,
    scene_text: Optional[str] = None,
    base: Optional[str] = None,
    method: str = "ours",
    width: Optional[int] = None,
    height: Optional[int] = None,
    aa: Optional[int] = None,
    ao_samples: Optional[int] = None,
    lights: bool = False,
    light_samples: int = 64,
    noise: float = 0.01,
    max_spp: int = 4096,
    maps: Optional[MapsArg] = None,
    threads: Optional[int] = None,
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], str]:
    """(linear RGB (H, W, 3), coverage (H, W), info JSON) as `envlight render` renders the scene."""

def bake_ao(
    scene: str,
    scene_text: Optional[str] = None,
    base: Optional[str] = None,
    samples: Optional[int] = None,
    seed: Optional[int] = None,
    lightmap_size: Optional[int] = None,
    max_distance: Optional[float] = None,
    threads: Optional[int] = None,
) -> Tuple[
    List[Tuple[str, bool, str, npt.NDArray[np.float32], Optional[npt.NDArray[np.float32]], Optional[npt.NDArray[np.float32]]]],
    str,
]:
    """([(name, real, kind, ao, ao_real, shadow)...], ao.json fields as JSON) as `envlight bake-ao`."""

def scene_info(scene: str, scene_text: Optional[str] = None, base: Optional[str] = None) -> str:
    """JSON: shininess (the maps' order), environment_size, width, height, objects, base, tonemap."""

def tonemap(image: npt.NDArray[np.float32], key: float = 0.18, white: Optional[float] = None) -> npt.NDArray[np.uint8]:
    """Reinhard + sRGB8 (H, W, 3): the PNG `envlight render` writes."""

def write_png(path: str, image: npt.NDArray[np.uint8], force: bool = False) -> None:
    """Atomic PNG of a uint8 (H, W, 3) image."""

def write_exr(path: str, image: npt.NDArray[np.float32], half: bool = False, force: bool = False) -> None:
    """Atomic EXR of a float32 (H, W, 3) image (no layout attribute): the CLI's render EXR."""

def read_image(path: str) -> npt.NDArray[np.float32]:
    """Any image envlight reads, as linear float32 (H, W, 3)."""
