//! Atomic output folders: everything is written into a hidden temporary folder beside the target and
//! renamed into place at the end, so an error or Ctrl-C leaves nothing behind (the temporary folder
//! is removed on drop) and an existing folder is replaced only with `--force`.
//!
//! `kill -9` skips the drop: the next run for the same target removes such leftovers, but only
//! folders that are provably ours and dead: named `.<target>.tmp-<PID>`, holding [`MARKER`], and
//! whose PID is not a running process (Linux `/proc`; elsewhere none are removed).

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// The kind of folder a command writes. `--force` replaces an existing folder only when it holds
/// one of `index` and no index file of another kind: a mistyped `--out` must not wipe a scan (its
/// frames) or another command's output.
pub struct Kind {
    /// What the folder is, for messages.
    pub name: &'static str,
    /// Files one of which this command's output always has.
    pub index: &'static [&'static str],
    /// Other index files its output also has (they do not make a folder this kind).
    pub also: &'static [&'static str],
}

/// Maps with `maps.json` (convolve, export, export-scene's environment).
pub const MAPS: Kind = Kind {
    name: "maps folder",
    index: &["maps.json"],
    also: &["irradiance.ktx2"],
};
/// `export --format ktx2`.
pub const KTX2: Kind = Kind {
    name: "KTX2 export",
    index: &["specular_phong.ktx2", "irradiance.ktx2"],
    also: &[],
};
/// `demo` (it also writes a maps.json).
pub const DEMO: Kind = Kind {
    name: "demo folder",
    index: &["demo.json"],
    also: &["maps.json", "irradiance.ktx2"],
};
/// `simulate-scan` (a capture.json with its truth).
pub const SIMULATED_SCAN: Kind = Kind {
    name: "simulated scan",
    index: &["truth.json"],
    also: &["capture.json"],
};
/// `bake-ao`.
pub const AO: Kind = Kind {
    name: "AO bake",
    index: &["ao.json"],
    also: &[],
};
/// `compare`.
pub const COMPARE: Kind = Kind {
    name: "comparison",
    index: &["compare.json"],
    also: &[],
};

/// Index files by what they mean: a folder holding one outside a kind's `index` is not that kind.
const INDEX_FILES: [(&str, &str); 7] = [
    ("capture.json", "a capture (camera frames)"),
    ("truth.json", "a simulated scan"),
    ("maps.json", "a maps folder"),
    ("demo.json", "a demo folder"),
    ("ao.json", "an AO bake"),
    ("compare.json", "a comparison"),
    ("irradiance.ktx2", "a KTX2 export"),
];

/// A folder being written.
pub struct OutDir {
    target: PathBuf,
    tmp: PathBuf,
    force: bool,
    committed: bool,
}

/// File created first in every temporary folder: what marks a `.tmp-<PID>` folder as envlight's.
pub const MARKER: &str = ".envlight-partial";

/// Whether a process with this PID is running (unknown off Linux: reported as running, so that
/// nothing is removed there).
fn pid_alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

/// Removes `.<name>.tmp-<PID>` folders beside `target` left by killed runs (see the module docs);
/// returns how many were removed.
pub fn remove_stale(target: &Path) -> usize {
    let Some(name) = target.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return 0;
    };
    let parent = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let prefix = format!(".{name}.tmp-");
    let Ok(entries) = parent.read_dir() else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let file_name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = file_name
            .strip_prefix(&prefix)
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        let path = e.path();
        let ours = path.join(MARKER).is_file() && !path.is_symlink();
        if ours
            && pid != std::process::id()
            && !pid_alive(pid)
            && std::fs::remove_dir_all(&path).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

/// Checks an output file before any work: its folder exists (a mistyped folder is not created) and
/// the file itself is absent unless `force`.
pub fn check_file_target(path: &Path, force: bool) -> Result<()> {
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        bail!(
            "{}: folder {} does not exist (create it first)",
            path.display(),
            parent.display()
        );
    }
    if path.exists() && !force {
        bail!(
            "{}: already exists (pass --force to overwrite)",
            path.display()
        );
    }
    Ok(())
}

fn sibling(target: &Path, tag: &str) -> PathBuf {
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    target.with_file_name(format!(".{name}.{tag}-{}", std::process::id()))
}

impl OutDir {
    /// Checks the target up front (before any expensive work) and creates the temporary folder.
    pub fn create(target: &Path, force: bool, kind: &Kind) -> Result<OutDir> {
        if target.exists() {
            if !force {
                bail!(
                    "{}: already exists (pass --force to replace it)",
                    target.display()
                );
            }
            let empty = target
                .read_dir()
                .map(|mut d| d.next().is_none())
                .unwrap_or(false);
            if !target.is_dir() {
                bail!(
                    "{}: exists and is not a folder; refusing to replace it even with --force",
                    target.display()
                );
            }
            if !empty {
                let foreign = INDEX_FILES.iter().find(|(f, _)| {
                    !kind.index.contains(f) && !kind.also.contains(f) && target.join(f).is_file()
                });
                if let Some((f, what)) = foreign {
                    bail!(
                        "{}: holds {what} ({f}), not a {}; refusing to replace it even with --force (choose another output folder)",
                        target.display(),
                        kind.name
                    );
                }
                if !kind.index.iter().any(|f| target.join(f).is_file()) {
                    bail!(
                        "{}: exists and is not an envlight {}; refusing to replace it even with --force",
                        target.display(),
                        kind.name
                    );
                }
            }
        }
        if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("{}: cannot create", parent.display()))?;
        }
        remove_stale(target);
        let tmp = sibling(target, "tmp");
        if tmp.exists() {
            // Our own PID on a leftover: a killed earlier process had it. Only with the marker.
            if !tmp.join(MARKER).is_file() {
                bail!(
                    "{}: exists and is not an envlight temporary folder; remove it",
                    tmp.display()
                );
            }
            std::fs::remove_dir_all(&tmp)
                .with_context(|| format!("{}: cannot remove stale folder", tmp.display()))?;
        }
        std::fs::create_dir(&tmp).with_context(|| format!("{}: cannot create", tmp.display()))?;
        std::fs::write(tmp.join(MARKER), b"envlight output being written\n")
            .with_context(|| format!("{}: cannot write", tmp.join(MARKER).display()))?;
        Ok(OutDir {
            target: target.to_path_buf(),
            tmp,
            force,
            committed: false,
        })
    }

    /// Where files go until [`OutDir::commit`].
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Writes one file into the folder.
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<()> {
        envlight_core::io::write_atomic(&self.tmp.join(name), bytes, false)?;
        Ok(())
    }

    /// Moves the folder into place (replacing the old one if `force`).
    pub fn commit(mut self) -> Result<PathBuf> {
        let old = sibling(&self.target, "old");
        let had_old = self.target.exists();
        if had_old {
            if !self.force {
                bail!(
                    "{}: appeared while working (pass --force to replace it)",
                    self.target.display()
                );
            }
            std::fs::rename(&self.target, &old)
                .with_context(|| format!("{}: cannot move aside", self.target.display()))?;
        }
        if let Err(e) = std::fs::rename(&self.tmp, &self.target) {
            if had_old {
                let _ = std::fs::rename(&old, &self.target);
            }
            return Err(e).with_context(|| {
                format!("{}: cannot move output into place", self.target.display())
            });
        }
        self.committed = true;
        // Removed only once in place, so that every leftover temporary folder carries it.
        let _ = std::fs::remove_file(self.target.join(MARKER));
        if had_old {
            let _ = std::fs::remove_dir_all(&old);
        }
        Ok(self.target.clone())
    }
}

impl Drop for OutDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

/// Reads and checks `dir/maps.json` (envlight_core::maps_json), bounded before it is read.
pub fn read_index(dir: &Path) -> Result<envlight_core::maps_json::MapsIndex> {
    let mj = dir.join("maps.json");
    let len = std::fs::metadata(&mj)
        .with_context(|| {
            format!(
                "{}: cannot read (not an envlight map folder?)",
                mj.display()
            )
        })?
        .len();
    if len > envlight_core::maps_json::MAX_BYTES as u64 {
        bail!(
            "{}: {len} bytes, more than the {} accepted for a maps.json",
            mj.display(),
            envlight_core::maps_json::MAX_BYTES
        );
    }
    let text =
        std::fs::read_to_string(&mj).with_context(|| format!("{}: cannot read", mj.display()))?;
    envlight_core::maps_json::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", mj.display()))
}
