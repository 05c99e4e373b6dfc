//! Paths a run reads and writes outside its output directory's own files: where a path
//! really is, whether it is one of the run's inputs, whether it can be written, and files
//! written whole or not at all.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// Where `path` is, with its folders' links resolved: its nearest existing ancestor
/// resolved, and the rest of the path (which may name folders not made yet) after it.
pub fn resolve(path: &Path) -> Option<PathBuf> {
    let absolute = std::env::current_dir().ok()?.join(path);
    // The nearest ancestor that exists, resolved, and the rest of the path after it.
    absolute.ancestors().find_map(|ancestor| {
        let mut resolved = ancestor.canonicalize().ok()?;
        for component in absolute.strip_prefix(ancestor).ok()?.components() {
            match component {
                std::path::Component::ParentDir => {
                    resolved.pop();
                }
                std::path::Component::Normal(name) => resolved.push(name),
                _ => {}
            }
        }
        Some(resolved)
    })
}

/// Refuses, before any work, an output file (`what` names the option) that is one of the
/// run's `inputs` or lies in an input folder: writing it would replace what the run reads.
pub fn refuse_input(path: &Path, inputs: &[&Path], what: &str) -> Result<()> {
    let Some(output) = resolve(path) else {
        return Ok(());
    };
    for input in inputs {
        let Some(read) = resolve(input) else {
            continue;
        };
        if output == read {
            bail!(
                "{what} {} would replace {}, an input of this run; choose another file",
                path.display(),
                input.display()
            );
        }
        if input.is_dir() && output.starts_with(&read) {
            bail!(
                "{what} {} lies in {}, a folder this run reads whole (it would be read as part of it); choose a file outside it",
                path.display(),
                input.display()
            );
        }
    }
    Ok(())
}

/// Refuses, before any work, a file path (`what` names the option) that a run can not
/// write at its end: it is a folder, its folder does not exist, or the folder is read-only.
pub fn check_writable(path: &Path, what: &str) -> Result<()> {
    if path.is_dir() {
        bail!("{what} {} is a folder; name a file", path.display());
    }
    let folder = match path.parent() {
        Some(folder) if !folder.as_os_str().is_empty() => folder,
        _ => Path::new("."),
    };
    if !folder.is_dir() {
        bail!(
            "{what} {}: the folder {} does not exist",
            path.display(),
            folder.display()
        );
    }
    // The surest test of writability is to write.
    let probe = folder.join(format!(".interreflect-check-{}", std::process::id()));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .with_context(|| {
            format!(
                "{what} {}: cannot write into {}",
                path.display(),
                folder.display()
            )
        })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// The bytes free for an unprivileged user on the file system that holds `path` (or would
/// hold it: its nearest existing folder is asked); `None` where that cannot be asked.
pub fn free_space(path: &Path) -> Option<u64> {
    #[cfg(unix)]
    {
        let existing = resolve(path)?
            .ancestors()
            .find(|p| p.exists())?
            .to_path_buf();
        let stats = rustix::fs::statvfs(&existing).ok()?;
        Some(stats.f_bavail.saturating_mul(stats.f_frsize))
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        None
    }
}

/// Writes `bytes` to `path` through a temporary file beside it and a rename, so the file
/// is either the old one or the new one, never a part.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    write_file_atomically(path, |temporary| {
        std::fs::write(temporary, bytes).map_err(Into::into)
    })
}

/// Writes `bytes` to `path` as [`write_atomically`] does, but only where `path` does not
/// exist: one that another process made meanwhile is kept and the write refused (the new
/// file is linked into place, which fails where a name exists, rather than renamed over
/// it).
pub fn write_new_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let temporary = temporary_beside(path)?;
    let outcome = std::fs::write(&temporary, bytes)
        .map_err(anyhow::Error::from)
        .and_then(|()| match std::fs::hard_link(&temporary, path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                bail!("{} was made by another process meanwhile", path.display())
            }
            // A file system without hard links: the rename, after a look.
            Err(_) if std::fs::symlink_metadata(path).is_ok() => {
                bail!("{} was made by another process meanwhile", path.display())
            }
            Err(_) => std::fs::rename(&temporary, path)
                .with_context(|| format!("cannot move {} into place", path.display())),
        });
    let _ = std::fs::remove_file(&temporary);
    outcome.with_context(|| format!("cannot write {}", path.display()))
}

/// A hidden name for a file of this process being written in place of `path`, beside it.
fn temporary_beside(path: &Path) -> Result<PathBuf> {
    let name = path
        .file_name()
        .with_context(|| format!("{} names no file", path.display()))?;
    let mut temporary_name = std::ffi::OsString::from(".");
    temporary_name.push(name);
    temporary_name.push(format!(".partial-{}", std::process::id()));
    // Keep the extension last, so writers that pick the format from it still can.
    if let Some(extension) = path.extension() {
        temporary_name.push(".");
        temporary_name.push(extension);
    }
    Ok(path.with_file_name(temporary_name))
}

/// Runs `write` on a temporary path beside `path` and renames the result into place;
/// on failure the temporary file is removed and `path` is untouched.
pub fn write_file_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let temporary = temporary_beside(path)?;
    let outcome = write(&temporary).and_then(|()| {
        std::fs::rename(&temporary, path)
            .with_context(|| format!("cannot move {} into place", path.display()))
    });
    if outcome.is_err() {
        let _ = std::fs::remove_file(&temporary);
    }
    outcome.with_context(|| format!("cannot write {}", path.display()))
}
