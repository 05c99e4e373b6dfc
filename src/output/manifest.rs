//! The output directory's manifest (the command that wrote it and its files, each with a
//! fingerprint) and its lock.

use anyhow::{Context, Result, bail};
use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::path::Path;

use super::{COMMAND_LINE, FINGERPRINTS_LINE, LOCK, LOCK_PATIENCE, MANIFEST, MAX_MANIFEST_BYTES};

/// A held lock on an output directory, and whether this run made its file.
#[derive(Debug)]
pub(super) struct Lock {
    _file: File,
    pub(super) created: bool,
}

/// Takes the directory's lock, or says which run holds it.
pub(super) fn lock(dir: &Path) -> Result<Lock> {
    let path = dir.join(LOCK);
    let open = |create_new: bool| {
        std::fs::OpenOptions::new()
            .create_new(create_new)
            .read(true)
            .write(true)
            .open(&path)
    };
    let (file, created) = match open(true) {
        Ok(file) => (Ok(file), true),
        Err(error) if error.kind() == std::io::ErrorKind::AlreadyExists => (open(false), false),
        Err(error) => (Err(error), false),
    };
    let file = file.with_context(|| format!("cannot write into {} (lock file)", dir.display()))?;
    // A process this one spawns (from any thread) holds a copy of every open descriptor
    // between its fork and its exec, and a `flock` belongs to the open file, not to the
    // process: a lock this process has just released can look held for that moment. So a
    // held lock is tried again for a while before it is taken for another run's.
    let deadline = std::time::Instant::now() + LOCK_PATIENCE;
    loop {
        match file.try_lock() {
            Ok(()) => {
                return Ok(Lock {
                    _file: file,
                    created,
                });
            }
            Err(std::fs::TryLockError::WouldBlock) if std::time::Instant::now() < deadline => {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            Err(std::fs::TryLockError::WouldBlock) => bail!(
                "{} is being written by another interreflect run; wait for it or choose another output directory",
                dir.display()
            ),
            Err(std::fs::TryLockError::Error(error)) => {
                return Err(error).with_context(|| format!("cannot lock {}", path.display()));
            }
        }
    }
}

/// What an output directory's manifest says.
#[derive(Debug, Default)]
pub(super) struct Manifest {
    /// The command of the run that wrote it.
    pub(super) command: Option<String>,
    /// The files that run wrote.
    pub(super) files: BTreeSet<String>,
    /// What each of them held then (none in a manifest written before fingerprints).
    pub(super) fingerprints: BTreeMap<String, Fingerprint>,
}

/// The fingerprint fields of a file a run is replacing while it moves its files into
/// place (the claim it writes first): either the earlier run's file or its own may be
/// there if it is interrupted, and the next run may replace either.
pub(super) const BEING_REPLACED: &str = "*";

/// Reads the manifest of `dir` (empty when there is none).
pub(super) fn read_manifest(dir: &Path) -> Result<Manifest> {
    read_manifest_at(&dir.join(MANIFEST))
}

/// Reads a manifest from `path` (empty when there is none): a directory's, or the journal
/// of a commit, which lists the files it moves in the same form.
pub(super) fn read_manifest_at(path: &Path) -> Result<Manifest> {
    let path = path.to_path_buf();
    let text = match crate::input::read_text(&path, MAX_MANIFEST_BYTES) {
        Ok(text) => text,
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Manifest::default());
        }
        Err(error) => {
            return Err(error).with_context(|| format!("cannot read {}", path.display()));
        }
    };
    let mut manifest = Manifest {
        command: text
            .lines()
            .find_map(|line| line.strip_prefix(COMMAND_LINE))
            .map(|c| c.trim().to_string()),
        ..Manifest::default()
    };
    let fingerprinted = text.lines().any(|line| line.trim() == FINGERPRINTS_LINE);
    for line in text.lines().filter(|line| !line.starts_with('#')) {
        let mut fields = line.split('\t');
        let name = fields.next().unwrap_or_default().trim();
        // Only plain names: a tampered manifest must not reach outside the directory.
        if !is_plain_name(name) {
            continue;
        }
        if fingerprinted {
            // A name without its fingerprint was not written by a run.
            let (Some(size), Some(crc)) = (fields.next(), fields.next()) else {
                continue;
            };
            // Claimed by a run that was moving its files into place: the earlier file or
            // the new one, whichever is there, is a run's.
            if size == BEING_REPLACED && crc.trim() == BEING_REPLACED {
                manifest.files.insert(name.to_string());
                continue;
            }
            let (Ok(size), Ok(crc)) = (size.parse(), u32::from_str_radix(crc.trim(), 16)) else {
                continue;
            };
            // The body's CRC, in manifests written since it was kept.
            let body = fields
                .next()
                .and_then(|body| u32::from_str_radix(body.trim(), 16).ok());
            manifest
                .fingerprints
                .insert(name.to_string(), Fingerprint { size, crc, body });
        }
        manifest.files.insert(name.to_string());
    }
    Ok(manifest)
}

/// What a run's file held, cheaply told apart from anything else put under its name: its
/// size, a CRC-32 of its first and last 4 KiB, and one of its body (a copy of the folder
/// keeps them; an edit, or another file, almost never does).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Fingerprint {
    pub(super) size: u64,
    pub(super) crc: u32,
    /// A CRC-32 of the whole file up to [`WHOLE`](Self::WHOLE) bytes, and of
    /// [`BLOCKS`](Self::BLOCKS) blocks spread over a larger one: a hand edit in the middle
    /// of a `leds.csv` keeps its size and ends. `None` in a manifest written before it was
    /// kept, whose files are told apart by their ends alone.
    pub(super) body: Option<u32>,
}

impl Fingerprint {
    /// How much of each end of a file is read.
    const END: u64 = 4096;
    /// The largest file whose body is read whole: anything a person edits by hand.
    const WHOLE: u64 = 16 << 20;
    /// The blocks of [`END`](Self::END) bytes read from a larger body: arrays and images
    /// the tool writes, read back in a few milliseconds each.
    const BLOCKS: u64 = 64;

    /// The fingerprint of the regular file at `path`; `None` where there is none to read.
    pub(super) fn of(path: &Path) -> Option<Self> {
        use std::io::{Read, Seek, SeekFrom};
        let metadata = path.symlink_metadata().ok()?;
        if !metadata.is_file() {
            return None;
        }
        let size = metadata.len();
        let mut file = File::open(path).ok()?;
        let mut read_at = |at: u64, length: u64, into: &mut Vec<u8>| -> Option<()> {
            file.seek(SeekFrom::Start(at)).ok()?;
            (&mut file).take(length).read_to_end(into).ok()?;
            Some(())
        };
        let mut ends = Vec::with_capacity((2 * Self::END).min(size) as usize);
        read_at(0, Self::END, &mut ends)?;
        if size > Self::END {
            read_at((size - Self::END).max(Self::END), Self::END, &mut ends)?;
        }
        let crc = crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);
        let mut body = Vec::new();
        if size <= Self::WHOLE {
            read_at(0, size, &mut body)?;
        } else {
            for block in 0..Self::BLOCKS {
                read_at(
                    block * (size - Self::END) / (Self::BLOCKS - 1),
                    Self::END,
                    &mut body,
                )?;
            }
        }
        Some(Self {
            size,
            crc: crc.checksum(&ends),
            body: Some(crc.checksum(&body)),
        })
    }

    /// Whether `now`, read from a file, holds what this recorded fingerprint says (its
    /// body where one was recorded).
    pub(super) fn matches(&self, now: &Self) -> bool {
        self.size == now.size
            && self.crc == now.crc
            && self.body.is_none_or(|b| now.body == Some(b))
    }
}

/// A file name, or one folder and a file name (`perceived/00000.png`): no empty, hidden,
/// `..` or absolute parts, so nothing reaches outside the output directory.
pub(super) fn is_plain_name(name: &str) -> bool {
    let parts: Vec<&str> = name.split('/').collect();
    parts.len() <= 2
        && parts
            .iter()
            .all(|p| !p.is_empty() && !p.starts_with('.') && !p.contains('\\'))
}
