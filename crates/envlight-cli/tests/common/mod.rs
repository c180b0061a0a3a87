//! Helpers shared by the CLI's integration tests (each test binary uses some of them).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_envlight"))
}

pub fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(rel)
}

pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("run envlight")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A small simulated scan on disk (PNG frames, 160×120, 24 frames of venice) in `dir/scan`.
pub fn small_scan(dir: &Path) -> PathBuf {
    let scan = dir.join("scan");
    let o = run(&[
        "simulate-scan",
        fixture("hdri/venice.exr").to_str().unwrap(),
        "--out",
        scan.to_str().unwrap(),
        "--width",
        "160",
        "--height",
        "120",
        "--duration",
        "6",
        "--fps",
        "4",
        "--frames",
        "png",
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    scan
}
