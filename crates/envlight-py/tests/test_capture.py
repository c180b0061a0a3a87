"""Capture bindings against the CLI on the same inputs: simulate-scan (same files), calibrate (same
response file, byte for byte) and capture (same map)."""

import numpy as np

import envlight
from conftest import run_cli

SIM = ["--width", "64", "--height", "48", "--duration", "4", "--fps", "2", "--frames", "png", "--quiet"]


def test_simulate_calibrate_capture_match_cli(cli, tmp_path, small_map):
    run_cli(cli, "simulate-scan", small_map, "--out", tmp_path / "cli_scan", *SIM)
    s = envlight.simulate_scan(small_map, tmp_path / "py_scan", width=64, height=48, duration=4, fps=2, frames="png")
    assert s["frames"] > 0 and s["bracket_frames"] >= 2
    cli_files = sorted(p.relative_to(tmp_path / "cli_scan") for p in (tmp_path / "cli_scan").rglob("*") if p.is_file())
    py_files = sorted(p.relative_to(tmp_path / "py_scan") for p in (tmp_path / "py_scan").rglob("*") if p.is_file())
    assert cli_files == py_files
    for f in cli_files:
        assert (tmp_path / "cli_scan" / f).read_bytes() == (tmp_path / "py_scan" / f).read_bytes(), f

    # The CLI's next step: the response beside capture.json, where the manifest names it.
    run_cli(cli, "calibrate", tmp_path / "cli_scan" / "bracket", "--out", tmp_path / "cli_scan" / "response.json")
    cal = envlight.calibrate(tmp_path / "py_scan" / "bracket", tmp_path / "py_scan" / "response.json")
    assert (tmp_path / "cli_scan" / "response.json").read_bytes() == (tmp_path / "py_scan" / "response.json").read_bytes()
    assert cal["exposures"] >= 2

    run_cli(cli, "capture", tmp_path / "cli_scan", "--out", tmp_path / "cli_env.exr", "--size", "16", "--no-drift", "--quiet")
    m, cov, stats = envlight.capture(tmp_path / "py_scan", size=16, drift=False)
    theirs = envlight.read_map(tmp_path / "cli_env.exr")
    np.testing.assert_array_equal(m.array, theirs.array)
    np.testing.assert_array_equal(cov.array, envlight.read_map(tmp_path / "cli_env.coverage.exr").array)
    assert stats["frames"] == s["frames"]


def test_capture_errors_name_the_folder(tmp_path):
    import pytest

    with pytest.raises(envlight.EnvlightError, match="nowhere"):
        envlight.capture(tmp_path / "nowhere", size=16)
    with pytest.raises(ValueError, match="size"):
        envlight.capture(tmp_path, size=2)
