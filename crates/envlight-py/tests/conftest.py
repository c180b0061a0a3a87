"""Shared fixtures: the CLI binary (the oracle the bindings must match) and small maps."""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import envlight

ROOT = Path(__file__).resolve().parents[3]
HDRI = ROOT / "fixtures" / "hdri"


@pytest.fixture(scope="session")
def cli() -> str:
    """target/release/envlight (ENVLIGHT_CLI overrides), built if missing: a missing CLI is a
    failure, never a skip."""
    exe = os.environ.get("ENVLIGHT_CLI") or str(ROOT / "target" / "release" / "envlight")
    if not os.path.exists(exe):
        subprocess.run(["cargo", "build", "--release", "-p", "envlight-cli"], cwd=ROOT, check=True)
    return exe


def run_cli(cli: str, *args: str) -> subprocess.CompletedProcess:
    r = subprocess.run([cli, *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, f"envlight {' '.join(map(str, args))} failed:\n{r.stderr}"
    return r


@pytest.fixture(scope="session")
def small_map(tmp_path_factory) -> Path:
    """studio.exr resampled to a 64×32 equirect file (fast to convolve, real content)."""
    p = tmp_path_factory.mktemp("maps") / "studio64.exr"
    m = envlight.convert(envlight.read_map(HDRI / "studio.exr"), "equirect", 32)
    envlight.write_map(p, m)
    return p


def rng_map(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 4.0, (h, w, 3)).astype(np.float32)
