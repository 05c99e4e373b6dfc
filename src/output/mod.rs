//! Writing a run's files so that an interrupted or failed run never leaves a file that
//! looks complete, two runs never interleave, and nothing the user made is overwritten.
//!
//! A run writes into a hidden staging folder inside its output directory and moves the
//! files into place only when every one of them was written (a rename within one file
//! system, so each file appears whole or not at all); the files it replaces or removes are
//! moved aside first, so that a move that fails part way puts them back. The directory
//! holds a manifest of the command that wrote it and its files, each with a fingerprint of
//! its contents: the next run of the same command into the directory replaces those files
//! and removes the ones it does not write again (a projector renamed since), another
//! command may replace them but not remove them, a file that changed since is the user's
//! (it is neither replaced nor removed), and no run touches a file no run wrote. A lock file (`flock`, released by the kernel when a process
//! dies) keeps a second run out while one is writing. Everything is checked in
//! [`OutputDir::create`], before the run does any work.

use anyhow::{Context, Result, bail};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

mod manifest;
mod paths;

use manifest::{
    BEING_REPLACED, Fingerprint, Lock, Manifest, is_plain_name, lock, read_manifest,
    read_manifest_at,
};
pub use paths::{
    check_writable, free_space, refuse_input, resolve, write_atomically, write_file_atomically,
    write_new_atomically,
};

/// The manifest: the command of the last complete run (a first line `# command NAME`) and
/// the files it wrote, one name per line.
const MANIFEST: &str = ".interreflect-run";
/// The largest manifest read: a movie of a million frames lists about 20 MB of names.
const MAX_MANIFEST_BYTES: u64 = 256 << 20;
/// The manifest's line that names the command.
const COMMAND_LINE: &str = "# command ";
/// The manifest's line that says its files carry fingerprints (`name<TAB>size<TAB>crc`);
/// in a manifest without it (written before fingerprints) every name counts as written.
const FINGERPRINTS_LINE: &str = "# fingerprints: size, CRC-32 of the first and last 4 KiB";
/// What the fingerprints' fourth field is, for a person reading the manifest (a manifest
/// written before it was kept has three).
const BODY_LINE: &str =
    "# and a CRC-32 of the body: the whole file up to 16 MiB, 64 blocks of 4 KiB beyond";
/// The lock file.
const LOCK: &str = ".interreflect-lock";
/// How long a held lock is tried again before the directory is called busy: far longer
/// than a spawned process keeps an inherited descriptor, far shorter than any run.
const LOCK_PATIENCE: std::time::Duration = std::time::Duration::from_secs(1);
/// Prefix of the staging folders.
const STAGING: &str = ".interreflect-staging-";
/// The folder in a staging folder that the files a run replaces are moved aside into.
const ASIDE: &str = ".replaced";
/// The file every staging folder holds from its first moment: a folder named like one
/// without it is someone's, and is left alone.
const STAGING_MARK: &str = ".made-by-interreflect";
/// The journal of a commit, in a staging folder: the files it moves into place with their
/// fingerprints (a manifest's form), written before anything moves. A run killed while it
/// moves its files is undone from it by the next run.
const JOURNAL: &str = ".commit-journal";
/// The directory's manifest as it was before a commit began (absent where there was
/// none), for undoing it.
const EARLIER_MANIFEST: &str = ".earlier-manifest";
/// Written once a commit's last move and its manifest are done, or an undo of it: a
/// staging folder left with it holds only what is to go.
const COMMITTED: &str = ".committed";
/// Prefix a staging folder is renamed to, in one step, before it is removed: a removal cut
/// short leaves a folder that is only ever removed, never taken for a commit to undo.
const DISCARDED: &str = ".interreflect-discarded-";
/// Written once an undo has removed the interrupted run's files, before it puts anything
/// back.
const UNDO_REMOVED: &str = ".undo-removed";
/// Added to a file's name for the earlier run's version of it that an undone commit could
/// not put back (the file at its name changed since the interrupted run placed it).
const EARLIER_SUFFIX: &str = ".earlier";

/// An output directory being written by this run.
#[derive(Debug)]
pub struct OutputDir {
    dir: PathBuf,
    /// The command writing it (`simulate`, `study`, ...).
    command: String,
    /// The command of the run that wrote the directory before, if the manifest says.
    previous_command: Option<String>,
    staging: PathBuf,
    /// In the order they are moved into place: the last one marks a complete run.
    planned: Vec<String>,
    /// The same names, to look one up (a movie plans a file per frame).
    planned_names: BTreeSet<String>,
    previous: BTreeSet<String>,
    /// What the earlier run's files held when it wrote them, where its manifest says.
    previous_fingerprints: BTreeMap<String, Fingerprint>,
    created_dir: bool,
    committed: bool,
    // Held for the lifetime of the run; the kernel releases the lock if the process dies.
    lock: Lock,
    /// A kill the tests stage: the commit stops (panics) after this many moves and the
    /// run leaves the directory as a killed process would.
    #[cfg(test)]
    killed_after_moves: Option<usize>,
}

impl OutputDir {
    /// Prepares `dir` for a run of `command` that will write the files `planned` (names, no
    /// folders) and reads `inputs` (files, or folders it reads whole). Refuses, naming the
    /// problem, when `dir` is not a directory, when another run is writing it, when an
    /// input is one of the files the run would replace or a folder it would write into,
    /// when a planned file exists that no earlier run wrote or that changed since an
    /// earlier run wrote it, or when the run would remove
    /// files another command wrote. The files are moved into place in the order planned,
    /// so the last (a report) appears only with all the others.
    pub fn create<S: AsRef<str>>(
        command: &str,
        dir: &Path,
        planned: &[S],
        inputs: &[&Path],
    ) -> Result<Self> {
        let mut planned_names = BTreeSet::new();
        let planned: Vec<String> = planned
            .iter()
            .map(|s| s.as_ref().to_string())
            .filter(|s| planned_names.insert(s.clone()))
            .collect();
        for name in &planned {
            if !is_plain_name(name) {
                bail!("internal error: `{name}` is not a plain file name");
            }
        }
        if dir.exists() && !dir.is_dir() {
            bail!(
                "{} exists and is not a directory; choose a directory for the outputs",
                dir.display()
            );
        }
        if !dir.exists()
            && let Ok(link) = std::fs::read_link(dir)
        {
            let target = dir.parent().unwrap_or(Path::new("")).join(&link);
            // A link to a link that leads nowhere: a loop, or a chain broken further on.
            if std::fs::symlink_metadata(&target).is_ok() {
                bail!(
                    "{} is a link to {}, itself a link that leads to no directory (a loop of links, or one broken further on); choose another directory for the outputs",
                    dir.display(),
                    link.display()
                );
            }
            bail!(
                "{} is a link to {}, which does not exist; create that directory or choose another for the outputs",
                dir.display(),
                link.display()
            );
        }
        let created_dir = !dir.exists();
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the output directory {}", dir.display()))?;
        let lock = match lock(dir) {
            Ok(lock) => lock,
            Err(error) => {
                if created_dir {
                    let _ = std::fs::remove_dir(dir);
                }
                return Err(error);
            }
        };
        let Manifest {
            command: previous_command,
            files: previous,
            fingerprints: previous_fingerprints,
        } = read_manifest(dir)?;
        let mut output = Self {
            dir: dir.to_path_buf(),
            command: command.to_string(),
            previous_command,
            staging: PathBuf::new(),
            planned,
            planned_names,
            previous,
            previous_fingerprints,
            created_dir,
            committed: false,
            lock,
            #[cfg(test)]
            killed_after_moves: None,
        };
        output.remove_stale_staging();
        output.refuse_overwrites(inputs)?;
        output.check_stale_files()?;
        output.staging = dir.join(format!("{STAGING}{}", std::process::id()));
        std::fs::create_dir(&output.staging)
            .and_then(|()| std::fs::write(output.staging.join(STAGING_MARK), b""))
            .with_context(|| {
                format!(
                    "cannot write into {} (creating {})",
                    dir.display(),
                    output.staging.display()
                )
            })?;
        Ok(output)
    }

    /// Refuses `path` (named by the option `what`) when it is the output directory `out`
    /// itself, before the directory is prepared: the run would read its own outputs.
    pub fn refuse_output_dir(path: &Path, out: &Path, what: &str) -> Result<()> {
        if let (Some(path_resolved), Some(out)) = (resolve(path), resolve(out))
            && path_resolved == out
        {
            bail!(
                "{what} {} is the output directory; choose another path",
                path.display()
            );
        }
        Ok(())
    }

    /// Refuses a path the run writes or reads beside this directory (a movie's state file,
    /// its folder of frames) when it is the directory itself or one of the files the run
    /// writes into it: the run would read its own outputs, or replace one with the other.
    pub fn refuse_own_path(&self, path: &Path, what: &str) -> Result<()> {
        let (Some(resolved), Ok(dir)) = (resolve(path), self.dir.canonicalize()) else {
            return Ok(());
        };
        if resolved == dir {
            bail!(
                "{what} {} is the output directory; choose another path",
                path.display()
            );
        }
        let Ok(relative) = resolved.strip_prefix(&dir) else {
            return Ok(());
        };
        let relative = relative.to_string_lossy();
        let ours = self.planned_names.contains(relative.as_ref())
            || self.previous.contains(relative.as_ref())
            || [MANIFEST, LOCK].contains(&relative.as_ref());
        if ours {
            bail!(
                "{what} {} is one of the files this run writes into {}; choose another path",
                path.display(),
                self.dir.display()
            );
        }
        Ok(())
    }

    /// The output directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Where the run writes the file `name` for now (in the staging folder).
    ///
    /// # Panics
    /// If `name` was not planned in [`create`](Self::create).
    pub fn staged(&self, name: &str) -> PathBuf {
        assert!(
            self.planned_names.contains(name),
            "`{name}` was not planned for {}",
            self.dir.display()
        );
        self.staging.join(name)
    }

    /// Writes the file `name` with `write` (given the path to write to); a failure names the
    /// file as the user will know it.
    pub fn write(&self, name: &str, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
        let staged = self.staged(name);
        if let Some(folder) = staged.parent() {
            std::fs::create_dir_all(folder)
                .with_context(|| format!("cannot create {}", folder.display()))?;
        }
        write(&staged).with_context(|| format!("cannot write {}", self.dir.join(name).display()))
    }

    /// Moves every planned file into place, removes the files of the earlier run that this
    /// one did not write again, and records this run's files. Returns the final paths. When
    /// a move fails, every file is put back where it was and the earlier run's files are
    /// as they were.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        let mut fingerprints = BTreeMap::new();
        for name in &self.planned {
            let staged = self.staging.join(name);
            if !staged.is_file() {
                bail!("internal error: {} was planned but not written", name);
            }
            let fingerprint = Fingerprint::of(&staged)
                .with_context(|| format!("cannot read back {}", staged.display()))?;
            fingerprints.insert(name.clone(), fingerprint);
        }
        let manifest = self.dir.join(MANIFEST);
        let earlier = match std::fs::read(&manifest) {
            Ok(bytes) => Some(bytes),
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => None,
            Err(error) => {
                return Err(error).with_context(|| format!("cannot read {}", manifest.display()));
            }
        };
        // The journal goes last: where it is, the earlier manifest's copy is whole.
        if let Some(bytes) = &earlier {
            write_atomically(&self.staging.join(EARLIER_MANIFEST), bytes)?;
        }
        write_atomically(
            &self.staging.join(JOURNAL),
            self.manifest_text(&fingerprints).as_bytes(),
        )?;
        let mut moves = Vec::new();
        let written = match self.move_into_place(&fingerprints, &mut moves) {
            Ok(written) => written,
            Err(error) => {
                for (from, to) in moves.iter().rev() {
                    let _ = std::fs::rename(to, from);
                }
                let _ = match &earlier {
                    Some(bytes) => write_atomically(&manifest, bytes),
                    None => std::fs::remove_file(&manifest).map_err(Into::into),
                };
                return Err(error.context(format!(
                    "the run's results were not written; {} is as it was",
                    self.dir.display()
                )));
            }
        };
        self.committed = true;
        let _ = std::fs::write(self.staging.join(COMMITTED), b"");
        // A folder of frames the earlier run wrote goes when it is empty.
        for stale in self
            .previous
            .iter()
            .filter(|p| !self.planned_names.contains(*p))
        {
            if stale.contains('/')
                && let Some(folder) = self.dir.join(stale).parent()
            {
                let _ = std::fs::remove_dir(folder);
            }
        }
        // With the earlier run's files moved aside in it.
        discard_staging(&self.staging);
        Ok(written)
    }

    /// [`commit`](Self::commit)'s moves, each recorded in `moves` as it is made so that a
    /// failure can undo them; `written` holds the planned files' fingerprints.
    fn move_into_place(
        &self,
        written: &BTreeMap<String, Fingerprint>,
        moves: &mut Vec<(PathBuf, PathBuf)>,
    ) -> Result<Vec<PathBuf>> {
        let manifest = self.dir.join(MANIFEST);
        // First the manifest claims every file the directory may hold from here on, so
        // that an interruption leaves them replaceable by the next run: a planned file as
        // being replaced (the earlier one or this run's may be there), the earlier run's
        // others as they were.
        let mut claimed: BTreeMap<String, Option<Fingerprint>> =
            written.keys().map(|name| (name.clone(), None)).collect();
        for name in self.previous.iter().filter(|n| !written.contains_key(*n)) {
            let recorded = self.previous_fingerprints.get(name).copied();
            if let Some(fingerprint) = recorded.or_else(|| Fingerprint::of(&self.dir.join(name))) {
                claimed.insert(name.clone(), Some(fingerprint));
            }
        }
        write_atomically(&manifest, self.claim_text(&claimed).as_bytes())?;
        let mut rename = |from: PathBuf, to: PathBuf, what: &str| -> Result<()> {
            #[cfg(test)]
            if self.killed_after_moves == Some(moves.len()) {
                panic!("killed after {} moves", moves.len());
            }
            if let Some(folder) = to.parent() {
                std::fs::create_dir_all(folder)
                    .with_context(|| format!("cannot create {}", folder.display()))?;
            }
            std::fs::rename(&from, &to).with_context(|| format!("cannot move {what}"))?;
            moves.push((from, to));
            Ok(())
        };
        // Aside (in the staging folder, under a hidden name no planned file has) go the
        // files this run replaces and those of the earlier run it does not write again.
        let aside = self.staging.join(ASIDE);
        for name in self.previous.iter().chain(&self.planned) {
            let path = self.dir.join(name);
            let Ok(metadata) = path.symlink_metadata() else {
                continue;
            };
            // An earlier run's file changed since is someone's work now: it stays.
            if !self.planned_names.contains(name) && self.changed_since(name) {
                continue;
            }
            if metadata.is_dir() {
                if self.planned_names.contains(name) {
                    bail!(
                        "cannot move {} into place: a folder is there",
                        path.display()
                    );
                }
                continue;
            }
            if aside.join(name).symlink_metadata().is_err() {
                let what = format!("{} of the earlier run aside", path.display());
                rename(path, aside.join(name), &what)?;
            }
        }
        let mut placed = Vec::new();
        for name in &self.planned {
            let target = self.dir.join(name);
            let what = format!("{} into place", target.display());
            rename(self.staging.join(name), target.clone(), &what)?;
            placed.push(target);
        }
        write_atomically(&manifest, self.manifest_text(written).as_bytes())?;
        Ok(placed)
    }

    /// The manifest of this run's command and `files`.
    fn manifest_text(&self, files: &BTreeMap<String, Fingerprint>) -> String {
        let files = files
            .iter()
            .map(|(name, f)| (name.clone(), Some(*f)))
            .collect();
        self.claim_text(&files)
    }

    /// The manifest of this run's command and `files`, those without a fingerprint marked
    /// as being replaced.
    fn claim_text(&self, files: &BTreeMap<String, Option<Fingerprint>>) -> String {
        let mut text = format!(
            "{COMMAND_LINE}{}\n{FINGERPRINTS_LINE}\n{BODY_LINE}\n",
            self.command
        );
        for (name, fingerprint) in files {
            match fingerprint {
                Some(Fingerprint {
                    size,
                    crc,
                    body: Some(body),
                }) => text.push_str(&format!("{name}\t{size}\t{crc:08x}\t{body:08x}\n")),
                Some(Fingerprint {
                    size,
                    crc,
                    body: None,
                }) => text.push_str(&format!("{name}\t{size}\t{crc:08x}\n")),
                None => text.push_str(&format!("{name}\t{BEING_REPLACED}\t{BEING_REPLACED}\n")),
            }
        }
        text
    }

    /// Whether the earlier run's file `name` no longer holds what that run wrote (edited,
    /// replaced, or named in the manifest by hand). Unknown for a manifest without
    /// fingerprints, whose files count as unchanged.
    fn changed_since(&self, name: &str) -> bool {
        self.previous_fingerprints
            .get(name)
            .is_some_and(|recorded| {
                !Fingerprint::of(&self.dir.join(name)).is_some_and(|now| recorded.matches(&now))
            })
    }

    /// Refuses to replace an input, a file no earlier run wrote, or one an earlier run
    /// wrote that changed since.
    fn refuse_overwrites(&self, inputs: &[&Path]) -> Result<()> {
        let replaced: Vec<PathBuf> = self
            .planned
            .iter()
            .chain(&self.previous)
            .map(|name| self.dir.join(name))
            .collect();
        // The folders it writes into (the directory, its folders of frames), resolved once:
        // a movie plans a file per frame, but writes into a few folders.
        let folders: BTreeSet<&Path> = replaced.iter().filter_map(|p| p.parent()).collect();
        let folders: Vec<(&Path, Option<PathBuf>)> =
            folders.into_iter().map(|f| (f, resolve(f))).collect();
        for input in inputs {
            let Ok(input) = input.canonicalize() else {
                continue;
            };
            // A folder is read whole (a movie's frames, a folder of targets): a file written
            // into it would be read as one of them next time, or replace one now.
            if input.is_dir()
                && let Some((folder, _)) = folders
                    .iter()
                    .find(|(_, resolved)| resolved.as_deref() == Some(input.as_path()))
                && let Some(path) = replaced.iter().find(|p| p.parent() == Some(*folder))
            {
                bail!(
                    "{} is a folder this run reads its inputs from, and it would write {} into it; choose another output directory",
                    input.display(),
                    path.display()
                );
            }
            if let Some(path) = replaced
                .iter()
                .find(|p| p.canonicalize().is_ok_and(|p| p == input))
            {
                bail!(
                    "{} is an input of this run and would be replaced by its output; choose another output directory",
                    path.display()
                );
            }
        }
        // What stands where the run puts a file or a folder of frames would stop it at its
        // end, after all the work.
        let mut folders_checked = BTreeSet::new();
        for name in &self.planned {
            if let Some((folder, _)) = name.split_once('/')
                && folders_checked.insert(folder)
            {
                let folder = self.dir.join(folder);
                if folder.symlink_metadata().is_ok() && !folder.is_dir() {
                    bail!(
                        "{} is a file where this run writes a folder of its outputs; move it away or choose another output directory",
                        folder.display()
                    );
                }
            }
            let path = self.dir.join(name);
            if path.is_dir() {
                bail!(
                    "{} is a folder where this run writes a file; move it away or choose another output directory",
                    path.display()
                );
            }
        }
        let mut changed = Vec::new();
        for name in &self.planned {
            let path = self.dir.join(name);
            if !self.previous.contains(name) && path.exists() {
                bail!(
                    "{} exists and was not written by an interreflect run; move it away or choose another output directory",
                    path.display()
                );
            }
            // Edited, or replaced by a link, since the earlier run wrote it: the user's now.
            if self.previous.contains(name) && path.exists() && self.changed_since(name) {
                changed.push(name.as_str());
            }
        }
        if let Some(first) = changed.first() {
            let path = self.dir.join(first);
            let how = if Fingerprint::of(&path).is_some() {
                "has changed since"
            } else {
                "cannot be read now"
            };
            bail!(
                "{} was written by an earlier run and {how}{}; this run would replace it, so move it away or choose another output directory",
                path.display(),
                match changed.len() {
                    1 => String::new(),
                    n => format!(
                        " (and {} more: {}{})",
                        n - 1,
                        changed[1..changed.len().min(6)].join(", "),
                        if n > 6 { ", ..." } else { "" }
                    ),
                }
            );
        }
        Ok(())
    }

    /// Says, before any work, which files of the earlier run of this command this run will
    /// remove at its end because it does not write them again; refuses to remove another
    /// command's (a movie run into a study's folder would take its `study.csv` away).
    fn check_stale_files(&self) -> Result<()> {
        let (stale, changed): (Vec<&String>, Vec<&String>) = self
            .previous
            .iter()
            .filter(|name| !self.planned_names.contains(*name) && self.dir.join(name).is_file())
            .partition(|name| !self.changed_since(name));
        if !changed.is_empty() {
            let shown: Vec<&str> = changed.iter().take(5).map(|s| s.as_str()).collect();
            eprintln!(
                "{} holds {} file(s) that an earlier run wrote and that changed since ({}{}); they are kept",
                self.dir.display(),
                changed.len(),
                shown.join(", "),
                match changed.len() - shown.len() {
                    0 => String::new(),
                    n => format!(" and {n} more"),
                }
            );
        }
        if stale.is_empty() {
            return Ok(());
        }
        let shown: Vec<&str> = stale.iter().take(5).map(|s| s.as_str()).collect();
        let more = match stale.len() - shown.len() {
            0 => String::new(),
            n => format!(" and {n} more"),
        };
        if let Some(other) = &self.previous_command
            && *other != self.command
        {
            bail!(
                "{} holds the results of an earlier `{other}` run ({}{more}), which this `{}` run would remove; choose another output directory, or remove them first",
                self.dir.display(),
                shown.join(", "),
                self.command
            );
        }
        eprintln!(
            "{} holds {} file(s) of an earlier run that this one does not write ({}{more}); they are removed when this run completes",
            self.dir.display(),
            stale.len(),
            shown.join(", ")
        );
        Ok(())
    }

    /// Removes staging folders left by runs that were killed (none is running: we hold the
    /// lock), after undoing what such a run had done: killed while it moved its files into
    /// place, it leaves some of its files in place and the earlier run's aside, which its
    /// journal tells apart ([`undo_interrupted_commit`](Self::undo_interrupted_commit);
    /// without a journal, from a version that kept none, the earlier files come back
    /// where nothing took their place).
    fn remove_stale_staging(&mut self) {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return;
        };
        let numbered = |name: &str, prefix: &str| {
            name.strip_prefix(prefix)
                .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
        };
        for entry in entries.flatten() {
            // Renamed to a discarded folder and removed earlier in this loop.
            if entry.path().symlink_metadata().is_err() {
                continue;
            }
            let name = entry.file_name().to_string_lossy().into_owned();
            let is_folder = entry.file_type().is_ok_and(|t| t.is_dir());
            // A manifest a killed run was writing: never a person's file.
            if numbered(&name, &format!(".{MANIFEST}.partial-"))
                && entry.file_type().is_ok_and(|t| t.is_file())
            {
                let _ = std::fs::remove_file(entry.path());
                continue;
            }
            let is_discarded = numbered(&name, DISCARDED);
            let is_staging = numbered(&name, STAGING);
            // An empty one loses nothing, marked or not (its mark goes last).
            if (is_staging || is_discarded)
                && is_folder
                && std::fs::remove_dir(entry.path()).is_ok()
            {
                continue;
            }
            // Not through a link, and only a folder a run made.
            let made_by_a_run = is_folder && entry.path().join(STAGING_MARK).is_file();
            if is_discarded && made_by_a_run {
                remove_marked_folder(&entry.path());
                continue;
            }
            if (is_staging || is_discarded) && !made_by_a_run {
                eprintln!(
                    "warning: {}: left alone: named like a staging folder of an interreflect run, but no run made it",
                    entry.path().display()
                );
            }
            if is_staging && made_by_a_run {
                let staging = entry.path();
                if staging.join(COMMITTED).exists() {
                    // A commit (or an undo) that was done: what is aside is to go.
                } else if staging.join(JOURNAL).is_file() {
                    if !self.undo_interrupted_commit(&staging) {
                        continue;
                    }
                } else {
                    let (restored, _) = self.restore_aside(&staging.join(ASIDE));
                    if restored > 0 {
                        eprintln!(
                            "{}: put back {restored} file(s) of an earlier run that an interrupted run had moved aside",
                            self.dir.display()
                        );
                    }
                }
                discard_staging(&staging);
            }
        }
    }

    /// Undoes the commit of a run killed while it moved its files into place, from the
    /// journal in its staging folder: the files it had moved in go (those still holding
    /// what it wrote), the earlier run's files it had moved aside come back, and so does
    /// the earlier manifest, so the directory holds one run's results, not two runs'
    /// mixed. Each step can be repeated: an undo killed in its turn is finished by the
    /// run after. Returns whether the staging folder may go.
    fn undo_interrupted_commit(&mut self, staging: &Path) -> bool {
        let removals_done = staging.join(UNDO_REMOVED);
        let mut removed = 0;
        // Only before anything is put back: an earlier file equal to the killed run's
        // (the same target's image) would otherwise be taken for it once back.
        if !removals_done.exists() {
            let Ok(journal) = read_manifest_at(&staging.join(JOURNAL)) else {
                return false;
            };
            for name in &journal.files {
                // Still staged: never moved in.
                if staging.join(name).symlink_metadata().is_ok() {
                    continue;
                }
                let placed = self.dir.join(name);
                let Some(now) = Fingerprint::of(&placed) else {
                    continue;
                };
                if journal
                    .fingerprints
                    .get(name)
                    .is_some_and(|written| written.matches(&now))
                    && std::fs::remove_file(&placed).is_ok()
                {
                    removed += 1;
                    if name.contains('/')
                        && let Some(folder) = placed.parent()
                    {
                        let _ = std::fs::remove_dir(folder);
                    }
                }
            }
            if std::fs::write(&removals_done, b"").is_err() {
                return false;
            }
        }
        let (restored, taken) = self.restore_aside(&staging.join(ASIDE));
        // A name taken by a file the killed run placed and someone changed since (or one
        // put there since): that file stays, and the earlier run's beside it.
        let mut all_kept = true;
        for name in taken {
            let from = staging.join(ASIDE).join(&name);
            let beside = (1..100)
                .map(|k| match k {
                    1 => self.dir.join(format!("{name}{EARLIER_SUFFIX}")),
                    k => self.dir.join(format!("{name}{EARLIER_SUFFIX}-{k}")),
                })
                .find(|p| p.symlink_metadata().is_err());
            match beside {
                Some(beside) if std::fs::rename(&from, &beside).is_ok() => eprintln!(
                    "warning: {}: kept {name} (changed since an interrupted run placed it); the earlier run's version is {}",
                    self.dir.display(),
                    beside.display()
                ),
                _ => {
                    all_kept = false;
                    eprintln!(
                        "warning: {}: kept {name} (changed since an interrupted run placed it); the earlier run's version is left in {}",
                        self.dir.display(),
                        from.display()
                    );
                }
            }
        }
        let manifest = self.dir.join(MANIFEST);
        let put_back = match std::fs::read(staging.join(EARLIER_MANIFEST)) {
            Ok(bytes) => write_atomically(&manifest, &bytes),
            Err(_) => match std::fs::remove_file(&manifest) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e.into()),
                _ => Ok(()),
            },
        };
        if put_back.is_err() {
            return false;
        }
        // This run checks what it may replace against the manifest as it now is.
        if let Ok(Manifest {
            command,
            files,
            fingerprints,
        }) = read_manifest(&self.dir)
        {
            self.previous_command = command;
            self.previous = files;
            self.previous_fingerprints = fingerprints;
        }
        if removed + restored > 0 {
            eprintln!(
                "{}: undid a run interrupted while it moved its files into place: removed {removed} of its files and put back {restored} of the earlier run's",
                self.dir.display()
            );
        }
        // Undone: a run after this one only removes what is left.
        let _ = std::fs::write(staging.join(COMMITTED), b"");
        all_kept
    }

    /// Moves the files under `aside` (names as in the directory, one folder deep) back
    /// where nothing took their place; returns how many, and the names of those whose
    /// place was taken.
    fn restore_aside(&self, aside: &Path) -> (usize, Vec<String>) {
        let mut restored = 0;
        let mut taken = Vec::new();
        let mut put_back = |from: PathBuf, name: PathBuf| {
            let to = self.dir.join(&name);
            if to.symlink_metadata().is_ok() {
                taken.push(name.to_string_lossy().into_owned());
            } else if to
                .parent()
                .is_some_and(|f| std::fs::create_dir_all(f).is_ok())
                && std::fs::rename(&from, &to).is_ok()
            {
                restored += 1;
            }
        };
        let Ok(entries) = std::fs::read_dir(aside) else {
            return (0, taken);
        };
        for entry in entries.flatten() {
            let name = PathBuf::from(entry.file_name());
            if entry.path().is_dir() {
                for inner in std::fs::read_dir(entry.path())
                    .into_iter()
                    .flatten()
                    .flatten()
                {
                    put_back(inner.path(), name.join(inner.file_name()));
                }
            } else {
                put_back(entry.path(), name);
            }
        }
        (restored, taken)
    }
}

/// Removes a staging folder: renamed first to a discarded one (one step), then emptied,
/// its mark last, so that a removal cut short is finished by the next run and never
/// taken for a commit to undo or for someone's folder.
fn discard_staging(staging: &Path) {
    let discarded = staging
        .file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_prefix(STAGING))
        .map(|pid| staging.with_file_name(format!("{DISCARDED}{pid}")));
    let Some(discarded) = discarded else {
        return;
    };
    if std::fs::rename(staging, &discarded).is_err() {
        // One left by an earlier process of this number: gone first.
        remove_marked_folder(&discarded);
        if std::fs::rename(staging, &discarded).is_err() {
            return;
        }
    }
    remove_marked_folder(&discarded);
}

/// Removes a folder a run made: everything in it, then its mark, then the folder.
fn remove_marked_folder(folder: &Path) {
    if !folder.join(STAGING_MARK).is_file() {
        return;
    }
    for entry in std::fs::read_dir(folder).into_iter().flatten().flatten() {
        if entry.file_name() == STAGING_MARK {
            continue;
        }
        let _ = if entry.file_type().is_ok_and(|t| t.is_dir()) {
            std::fs::remove_dir_all(entry.path())
        } else {
            std::fs::remove_file(entry.path())
        };
    }
    let _ = std::fs::remove_file(folder.join(STAGING_MARK));
    let _ = std::fs::remove_dir(folder);
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        #[cfg(test)]
        if self.killed_after_moves.is_some() {
            return;
        }
        if !self.committed {
            if !self.staging.as_os_str().is_empty() {
                discard_staging(&self.staging);
            }
            // A refused or failed run leaves a folder as it found it.
            if self.created_dir || self.lock.created {
                let _ = std::fs::remove_file(self.dir.join(LOCK));
            }
            if self.created_dir {
                let _ = std::fs::remove_dir(&self.dir);
            }
        }
    }
}

#[cfg(test)]
mod tests;
