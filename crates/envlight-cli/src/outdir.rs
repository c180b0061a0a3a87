//! Atomic output folders: everything is written into a hidden temporary folder beside the target and
//! renamed into place at the end, so an error or Ctrl-C leaves nothing behind (the temporary folder
//! is removed on drop) and an existing folder is replaced only with `--force`.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// A folder being written.
pub struct OutDir {
    target: PathBuf,
    tmp: PathBuf,
    force: bool,
    committed: bool,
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
    pub fn create(target: &Path, force: bool) -> Result<OutDir> {
        if target.exists() {
            if !force {
                bail!(
                    "{}: already exists (pass --force to replace it)",
                    target.display()
                );
            }
            let ours = target.join("maps.json").is_file()
                || target.join("demo.json").is_file()
                || target.join("truth.json").is_file()
                || target.join("ao.json").is_file()
                || target.join("compare.json").is_file();
            let empty = target
                .read_dir()
                .map(|mut d| d.next().is_none())
                .unwrap_or(false);
            if !target.is_dir() || !(ours || empty) {
                bail!(
                    "{}: exists and is not an envlight output folder; refusing to replace it even with --force",
                    target.display()
                );
            }
        }
        if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("{}: cannot create", parent.display()))?;
        }
        let tmp = sibling(target, "tmp");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)
                .with_context(|| format!("{}: cannot remove stale folder", tmp.display()))?;
        }
        std::fs::create_dir(&tmp).with_context(|| format!("{}: cannot create", tmp.display()))?;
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
