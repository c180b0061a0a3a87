//! Issue 16's defects through the binary: leftovers of `kill -9` removed on the next run (only
//! envlight's own, of dead processes), `render --out` into a missing folder refused before the work.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_envlight"))
}

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(rel)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The marker `OutDir` puts in each temporary folder (crates/envlight-cli/src/outdir.rs).
const MARKER: &str = ".envlight-partial";

/// A PID that belonged to a process which has exited (so no process has it, barring reuse within
/// these milliseconds).
fn dead_pid() -> u32 {
    let mut c = Command::new("true").spawn().unwrap();
    let pid = c.id();
    c.wait().unwrap();
    pid
}

#[test]
fn kill_9_leftovers_are_removed_by_the_next_run_and_only_ours() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("maps");
    let venice = fixture("hdri/venice.exr");
    // A long convolution (512² cube faces, about a minute), killed with SIGKILL once its
    // temporary folder exists: nothing runs its cleanup.
    let mut child = bin()
        .args(["convolve", venice.to_str().unwrap(), "--size", "512"])
        .args(["--layout", "cube", "--out", out.to_str().unwrap(), "-q"])
        .spawn()
        .unwrap();
    let left = tmp.path().join(format!(".maps.tmp-{}", child.id()));
    let t0 = Instant::now();
    while !left.join(MARKER).is_file() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no temporary folder"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(
        left.is_dir() && !out.exists(),
        "kill -9 leaves the temporary folder"
    );
    // Decoys that must survive: no marker (not ours), and a live PID (ours: this test process).
    let not_ours = tmp.path().join(format!(".maps.tmp-{}", dead_pid()));
    std::fs::create_dir(&not_ours).unwrap();
    let alive = tmp.path().join(format!(".maps.tmp-{}", std::process::id()));
    std::fs::create_dir(&alive).unwrap();
    std::fs::write(alive.join(MARKER), b"").unwrap();
    let other_target = tmp.path().join(format!(".other.tmp-{}", dead_pid()));
    std::fs::create_dir(&other_target).unwrap();
    std::fs::write(other_target.join(MARKER), b"").unwrap();
    let sky = fixture("hdri/sky.exr");
    let o = bin()
        .args([
            "convolve",
            sky.to_str().unwrap(),
            "--size",
            "8",
            "--shininess",
            "1,20",
        ])
        .args(["--out", out.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!left.exists(), "the killed run's folder is removed");
    assert!(not_ours.is_dir() && alive.is_dir() && other_target.is_dir());
    assert!(
        !out.join(MARKER).exists(),
        "the finished folder has no marker"
    );
}

#[test]
fn render_into_a_missing_folder_fails_before_the_work() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("no/such/folder/img.png");
    // The scene does not even exist: had the work come first, that would be the error.
    let scene = tmp.path().join("scene.json");
    let o = bin()
        .args([
            "render",
            scene.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "-q",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("img.png") && e.contains("does not exist"), "{e}");
    assert!(!e.contains("scene.json"), "output checked first: {e}");
    assert!(!tmp.path().join("no").exists(), "no folder is created");
}

#[test]
fn hostile_maps_json_is_refused_by_export_with_its_name() {
    // A map folder from elsewhere whose maps.json points outside the folder, lists no irradiance,
    // or is far too large: `export` refuses each with the file named, writes nothing.
    let tmp = tempfile::tempdir().unwrap();
    let cases: [(&str, String); 3] = [
        (
            "plain name",
            r#"{"lobes":[{"lobe":{"kind":"irradiance"},"file":"../../etc/passwd"}]}"#.into(),
        ),
        (
            "no irradiance",
            r#"{"lobes":[{"lobe":{"kind":"phong","shininess":5},"file":"a.exr"}]}"#.into(),
        ),
        ("accepted for a maps.json", " ".repeat(17 << 20)),
    ];
    for (i, (want, text)) in cases.iter().enumerate() {
        let dir = tmp.path().join(format!("maps{i}"));
        std::fs::create_dir(&dir).unwrap();
        std::fs::write(dir.join("maps.json"), text).unwrap();
        let out = tmp.path().join(format!("out{i}.ktx2"));
        let o = bin()
            .args([
                "export",
                dir.to_str().unwrap(),
                "--format",
                "ktx2",
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{e}");
        assert!(e.contains("maps.json") && e.contains(want), "{want}: {e}");
        assert!(!out.exists());
    }
}

/// Runs `envlight ARGS… --out OUT --force -q` (`small`: a tiny simulated scan's settings).
fn run_force(args: &[&str], out: &Path, small: bool) -> Output {
    let mut c = bin();
    c.args(args)
        .args(["--out", out.to_str().unwrap(), "--force", "-q"]);
    if small {
        c.args([
            "--width",
            "64",
            "--height",
            "48",
            "--duration",
            "4",
            "--fps",
            "2",
        ]);
    }
    c.output().unwrap()
}

fn listing(dir: &Path) -> Vec<std::ffi::OsString> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    v.sort();
    v
}

#[test]
fn force_replaces_only_a_folder_of_the_same_kind() {
    let tmp = tempfile::tempdir().unwrap();
    let scan = tmp.path().join("scan");
    let venice = fixture("hdri/venice.exr");
    let v = venice.to_str().unwrap();
    // --force into a missing folder is a plain write.
    let o = run_force(&["simulate-scan", v], &scan, true);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(scan.join("capture.json").is_file());
    let before = listing(&scan);
    // A mistyped --out with --force: the scan (its frames) must survive, and the message says why.
    let o = run_force(&["convolve", v, "--size", "16"], &scan, false);
    assert!(!o.status.success(), "convolve --force replaced a scan");
    let e = stderr(&o);
    assert!(e.contains("capture") && e.contains("scan"), "{e}");
    assert_eq!(before, listing(&scan), "the scan folder changed");
    // The same command's own output is replaced with --force (twice: KTX2 files beside maps.json).
    let maps = tmp.path().join("maps");
    for _ in 0..2 {
        let o = run_force(
            &["convolve", v, "--size", "16", "--format", "ktx2"],
            &maps,
            false,
        );
        assert!(o.status.success(), "{}", stderr(&o));
    }
    // And a maps folder is not a scan: simulate-scan --force refuses it.
    let o = run_force(&["simulate-scan", v], &maps, true);
    assert!(
        !o.status.success(),
        "simulate-scan --force replaced a maps folder"
    );
    assert!(maps.join("maps.json").is_file());
}
