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

use manifest::{BEING_REPLACED, Fingerprint, Lock, Manifest, is_plain_name, lock, read_manifest};
pub use paths::{
    check_writable, free_space, refuse_input, resolve, write_atomically, write_file_atomically,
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
/// The lock file.
const LOCK: &str = ".interreflect-lock";
/// How long a held lock is tried again before the directory is called busy: far longer
/// than a spawned process keeps an inherited descriptor, far shorter than any run.
const LOCK_PATIENCE: std::time::Duration = std::time::Duration::from_secs(1);
/// Prefix of the staging folders.
const STAGING: &str = ".interreflect-staging-";
/// The folder in a staging folder that the files a run replaces are moved aside into.
const ASIDE: &str = ".replaced";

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
        };
        output.remove_stale_staging();
        output.refuse_overwrites(inputs)?;
        output.check_stale_files()?;
        output.staging = dir.join(format!("{STAGING}{}", std::process::id()));
        std::fs::create_dir(&output.staging).with_context(|| {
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
        let _ = std::fs::remove_dir_all(&self.staging);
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
        let mut text = format!("{COMMAND_LINE}{}\n{FINGERPRINTS_LINE}\n", self.command);
        for (name, fingerprint) in files {
            match fingerprint {
                Some(Fingerprint { size, crc }) => {
                    text.push_str(&format!("{name}\t{size}\t{crc:08x}\n"));
                }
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
            .is_some_and(|recorded| Fingerprint::of(&self.dir.join(name)) != Some(*recorded))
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
    /// lock), after putting back the earlier run's files such a run had moved aside and
    /// not yet replaced: killed while it moved its files into place, it leaves them there.
    fn remove_stale_staging(&self) {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return;
        };
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(STAGING) {
                let restored = self.restore_aside(&entry.path().join(ASIDE));
                if restored > 0 {
                    eprintln!(
                        "{}: put back {restored} file(s) of an earlier run that an interrupted run had moved aside",
                        self.dir.display()
                    );
                }
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
    }

    /// Moves the files under `aside` (names as in the directory, one folder deep) back
    /// where nothing took their place; returns how many.
    fn restore_aside(&self, aside: &Path) -> usize {
        let mut restored = 0;
        let mut put_back = |from: PathBuf, name: PathBuf| {
            let to = self.dir.join(&name);
            if to.symlink_metadata().is_err()
                && to
                    .parent()
                    .is_some_and(|f| std::fs::create_dir_all(f).is_ok())
                && std::fs::rename(&from, &to).is_ok()
            {
                restored += 1;
            }
        };
        let Ok(entries) = std::fs::read_dir(aside) else {
            return 0;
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
        restored
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if !self.committed {
            if !self.staging.as_os_str().is_empty() {
                let _ = std::fs::remove_dir_all(&self.staging);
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
mod tests {
    use super::*;

    fn write_all(run: &OutputDir, names: &[&str], text: &str) {
        for name in names {
            run.write(name, |p| std::fs::write(p, text).map_err(Into::into))
                .unwrap();
        }
    }

    #[test]
    fn a_move_that_fails_puts_the_earlier_run_back() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        let first = OutputDir::create("test", &dir, &["a.txt", "report.json"], &[]).unwrap();
        write_all(&first, &["a.txt", "report.json"], "1");
        first.commit().unwrap();
        let manifest = std::fs::read(dir.join(MANIFEST)).unwrap();
        let planned = ["a.txt", "frames/0.png", "report.json"];
        let second = OutputDir::create("test", &dir, &planned, &[]).unwrap();
        write_all(&second, &planned, "2");
        // A file where the run's folder of frames goes: the second move fails.
        std::fs::write(dir.join("frames"), "in the way").unwrap();
        let error = format!("{:#}", second.commit().unwrap_err());
        assert!(error.contains("is as it was"), "{error}");
        for name in ["a.txt", "report.json"] {
            assert_eq!(
                std::fs::read_to_string(dir.join(name)).unwrap(),
                "1",
                "{name}"
            );
        }
        assert_eq!(std::fs::read(dir.join(MANIFEST)).unwrap(), manifest);
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, [LOCK, MANIFEST, "a.txt", "frames", "report.json"]);
        // With the obstacle gone, a run replaces the earlier one.
        std::fs::remove_file(dir.join("frames")).unwrap();
        let third = OutputDir::create("test", &dir, &planned, &[]).unwrap();
        write_all(&third, &planned, "3");
        third.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.join("frames/0.png")).unwrap(),
            "3"
        );
    }

    /// Killed after its claim and some of its moves, a run leaves the earlier run's files
    /// and some of its own under the planned names: the next run replaces them all.
    #[test]
    fn a_run_killed_while_moving_its_files_leaves_them_replaceable() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        let names = ["a.txt", "b.txt"];
        let first = OutputDir::create("test", &dir, &names, &[]).unwrap();
        write_all(&first, &names, "1");
        first.commit().unwrap();
        let second = OutputDir::create("test", &dir, &names, &[]).unwrap();
        write_all(&second, &names, "2");
        let claimed = names.iter().map(|n| (n.to_string(), None)).collect();
        std::fs::write(dir.join(MANIFEST), second.claim_text(&claimed)).unwrap();
        std::fs::write(dir.join("a.txt"), "2").unwrap();
        drop(second);
        let third = OutputDir::create("test", &dir, &names, &[]).unwrap();
        write_all(&third, &names, "3");
        third.commit().unwrap();
        for name in names {
            assert_eq!(std::fs::read_to_string(dir.join(name)).unwrap(), "3");
        }
    }

    /// Killed after moving some of the earlier run's files aside, a run leaves them in
    /// its staging folder: the next run puts them back before anything else.
    #[test]
    fn files_an_interrupted_run_moved_aside_are_put_back() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        let names = ["a.txt", "frames/0.png", "report.json"];
        let first = OutputDir::create("test", &dir, &names, &[]).unwrap();
        write_all(&first, &names, "1");
        first.commit().unwrap();
        // As a kill half way through the moves aside leaves the folder.
        let aside = dir.join(format!("{STAGING}999999")).join(ASIDE);
        std::fs::create_dir_all(aside.join("frames")).unwrap();
        for name in ["a.txt", "frames/0.png"] {
            std::fs::rename(dir.join(name), aside.join(name)).unwrap();
        }
        let second = OutputDir::create("test", &dir, &["report.json"], &[]).unwrap();
        for name in names {
            assert_eq!(
                std::fs::read_to_string(dir.join(name)).unwrap(),
                "1",
                "{name}"
            );
        }
        assert!(!dir.join(format!("{STAGING}999999")).exists());
        drop(second);
    }

    #[test]
    fn another_command_may_replace_an_earlier_runs_files_but_not_remove_them() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        let study = OutputDir::create("study", &dir, &["study.csv", "study.json"], &[]).unwrap();
        write_all(&study, &["study.csv", "study.json"], "study");
        study.commit().unwrap();
        let error = OutputDir::create("movie", &dir, &["report.json"], &[])
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("earlier `study` run (study.csv, study.json)"),
            "{error}"
        );
        assert!(error.contains("this `movie` run would remove"), "{error}");
        assert!(dir.join("study.csv").is_file() && dir.join("study.json").is_file());
        // The same command removes its own leftovers; another one that writes every file
        // again leaves nothing behind to lose.
        let again = OutputDir::create("study", &dir, &["study.csv"], &[]).unwrap();
        drop(again);
        let replacing =
            OutputDir::create("merge", &dir, &["study.csv", "study.json"], &[]).unwrap();
        write_all(&replacing, &["study.csv", "study.json"], "merged");
        replacing.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.join("study.csv")).unwrap(),
            "merged"
        );
        let manifest = read_manifest(&dir).unwrap();
        assert_eq!(manifest.command.as_deref(), Some("merge"));
        assert_eq!(manifest.files.len(), 2);
    }

    #[test]
    fn a_committed_run_replaces_the_previous_one_and_removes_its_leftovers() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        let first = OutputDir::create("test", &dir, &["a.txt", "old.txt"], &[]).unwrap();
        write_all(&first, &["a.txt", "old.txt"], "1");
        first.commit().unwrap();
        std::fs::write(dir.join("mine.txt"), "user's").unwrap();
        let second = OutputDir::create("test", &dir, &["a.txt", "b.txt"], &[]).unwrap();
        write_all(&second, &["a.txt", "b.txt"], "2");
        // Nothing moves before the commit.
        assert_eq!(std::fs::read_to_string(dir.join("a.txt")).unwrap(), "1");
        assert!(!dir.join("b.txt").exists());
        second.commit().unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("a.txt")).unwrap(), "2");
        assert_eq!(std::fs::read_to_string(dir.join("b.txt")).unwrap(), "2");
        assert!(!dir.join("old.txt").exists(), "the earlier run's leftover");
        assert_eq!(
            std::fs::read_to_string(dir.join("mine.txt")).unwrap(),
            "user's"
        );
    }

    /// A file the earlier run wrote but someone changed since, or a name added to the
    /// manifest by hand, is not the run's to remove; a copy of the folder still is.
    #[test]
    fn an_earlier_runs_file_that_changed_since_is_kept() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        let first = OutputDir::create("test", &dir, &["a.txt", "b.txt", "c.txt"], &[]).unwrap();
        write_all(&first, &["a.txt", "b.txt", "c.txt"], "run's");
        first.commit().unwrap();
        std::fs::write(dir.join("b.txt"), "edited").unwrap();
        std::fs::write(dir.join("notes.txt"), "user's").unwrap();
        let mut manifest = std::fs::read_to_string(dir.join(MANIFEST)).unwrap();
        manifest.push_str("notes.txt\n");
        std::fs::write(dir.join(MANIFEST), manifest).unwrap();
        // The folder copied: c.txt has new times but the same contents.
        let copy = root.path().join("copy");
        std::fs::create_dir(&copy).unwrap();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let entry = entry.unwrap();
            std::fs::copy(entry.path(), copy.join(entry.file_name())).unwrap();
        }
        for folder in [&dir, &copy] {
            let second = OutputDir::create("test", folder, &["a.txt"], &[]).unwrap();
            write_all(&second, &["a.txt"], "again");
            second.commit().unwrap();
            assert_eq!(
                std::fs::read_to_string(folder.join("b.txt")).unwrap(),
                "edited"
            );
            assert_eq!(
                std::fs::read_to_string(folder.join("notes.txt")).unwrap(),
                "user's"
            );
            assert!(!folder.join("c.txt").exists(), "{}", folder.display());
            let manifest = read_manifest(folder).unwrap();
            assert_eq!(Vec::from_iter(manifest.files), ["a.txt"]);
            // Kept, they are no run's: a run that writes them now is refused.
            let error = OutputDir::create("test", folder, &["b.txt"], &[]).unwrap_err();
            assert!(error.to_string().contains("not written by"), "{error}");
        }
    }

    /// A file the earlier run wrote and someone edited since is theirs: a run that would
    /// write it again is refused before any work, the file as it was.
    #[test]
    fn an_earlier_runs_file_that_changed_since_is_not_replaced() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        let first = OutputDir::create("test", &dir, &["a.txt", "b.txt"], &[]).unwrap();
        write_all(&first, &["a.txt", "b.txt"], "run's");
        first.commit().unwrap();
        std::fs::write(dir.join("b.txt"), "my analysis").unwrap();
        let error = OutputDir::create("test", &dir, &["a.txt", "b.txt"], &[]).unwrap_err();
        let message = error.to_string();
        assert!(
            message.contains("b.txt was written by an earlier run and has changed since"),
            "{message}"
        );
        assert_eq!(
            std::fs::read_to_string(dir.join("b.txt")).unwrap(),
            "my analysis"
        );
        // Unchanged, it is replaced as before.
        std::fs::write(dir.join("b.txt"), "run's").unwrap();
        let again = OutputDir::create("test", &dir, &["a.txt", "b.txt"], &[]).unwrap();
        write_all(&again, &["a.txt", "b.txt"], "again");
        again.commit().unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("b.txt")).unwrap(), "again");
    }

    #[test]
    fn fingerprints_tell_a_files_ends_and_size_apart() {
        let root = tempfile::tempdir().unwrap();
        let path = root.path().join("f");
        let mut bytes = vec![7u8; 20_000];
        std::fs::write(&path, &bytes).unwrap();
        let whole = Fingerprint::of(&path).unwrap();
        assert_eq!(whole.size, 20_000);
        // Past the ends read, a change is not seen; at either end, or in the size, it is.
        bytes[10_000] = 8;
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(Fingerprint::of(&path), Some(whole));
        for at in [0, 19_999] {
            let mut changed = vec![7u8; 20_000];
            changed[at] = 8;
            std::fs::write(&path, &changed).unwrap();
            assert_ne!(Fingerprint::of(&path), Some(whole), "byte {at}");
        }
        std::fs::write(&path, vec![7u8; 20_001]).unwrap();
        assert_ne!(Fingerprint::of(&path), Some(whole));
        assert_eq!(Fingerprint::of(root.path()), None);
    }

    #[test]
    fn files_in_one_folder_level_are_written_and_replaced() {
        let root = tempfile::tempdir().unwrap();
        let first =
            OutputDir::create("test", root.path(), &["frames/0.png", "frames/1.png"], &[]).unwrap();
        write_all(&first, &["frames/0.png", "frames/1.png"], "1");
        first.commit().unwrap();
        assert!(root.path().join("frames/1.png").is_file());
        let second = OutputDir::create("test", root.path(), &["frames/0.png"], &[]).unwrap();
        write_all(&second, &["frames/0.png"], "2");
        second.commit().unwrap();
        assert!(!root.path().join("frames/1.png").exists());
        let left: Vec<_> = std::fs::read_dir(root.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(STAGING))
            .collect();
        assert!(left.is_empty(), "staging left behind: {left:?}");
        assert!(OutputDir::create("test", root.path(), &["../x.png"], &[]).is_err());
        assert!(OutputDir::create("test", root.path(), &["a/b/c.png"], &[]).is_err());
    }

    #[test]
    fn a_failed_run_leaves_the_directory_as_it_was() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("new");
        {
            let run = OutputDir::create("test", &dir, &["a.txt"], &[]).unwrap();
            run.write("a.txt", |p| std::fs::write(p, "x").map_err(Into::into))
                .unwrap();
        }
        assert!(
            !dir.exists(),
            "a directory the failed run created is removed"
        );
        // A folder of the user's, refused because it holds one of the run's inputs under
        // the name of an output: the folder is left with exactly what it had.
        let folder = root.path().join("photos");
        std::fs::create_dir(&folder).unwrap();
        std::fs::write(folder.join("a.txt"), "user's").unwrap();
        assert!(OutputDir::create("test", &folder, &["a.txt"], &[&folder.join("a.txt")]).is_err());
        let left: Vec<_> = std::fs::read_dir(&folder)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(left, ["a.txt"]);
    }

    #[test]
    fn a_second_run_is_refused_while_the_first_writes() {
        let root = tempfile::tempdir().unwrap();
        let _first = OutputDir::create("test", root.path(), &["a.txt"], &[]).unwrap();
        let error = OutputDir::create("test", root.path(), &["a.txt"], &[]).unwrap_err();
        assert!(
            error.to_string().contains("another interreflect run"),
            "{error}"
        );
    }

    #[test]
    fn a_lock_released_while_other_threads_spawn_processes_can_be_taken_again() {
        // Each spawned child holds the lock file's descriptor until its exec; without the
        // retry about a third of these takes failed on the machine this was found on.
        let root = tempfile::tempdir().unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let spawners: Vec<_> = (0..2)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        let _ = std::process::Command::new("true").status();
                    }
                })
            })
            .collect();
        let outcome = (0..300).try_for_each(|_| {
            let run = OutputDir::create("test", root.path(), &["a.txt"], &[])?;
            run.write("a.txt", |p| std::fs::write(p, "x").map_err(Into::into))?;
            run.commit().map(drop)
        });
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for spawner in spawners {
            spawner.join().unwrap();
        }
        outcome.unwrap();
    }

    #[test]
    fn a_file_or_folder_in_the_way_is_refused_before_any_work() {
        let root = tempfile::tempdir().unwrap();
        std::fs::write(root.path().join("perceived"), "a file").unwrap();
        std::fs::create_dir(root.path().join("report.json")).unwrap();
        let error = OutputDir::create("test", root.path(), &["perceived/00000.png"], &[])
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("perceived is a file where this run writes a folder"),
            "{error}"
        );
        let error = OutputDir::create("test", root.path(), &["report.json"], &[])
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("report.json is a folder where this run writes a file"),
            "{error}"
        );
    }

    #[test]
    fn inputs_and_foreign_files_are_never_replaced() {
        let root = tempfile::tempdir().unwrap();
        let input = root.path().join("a.txt");
        std::fs::write(&input, "the user's").unwrap();
        let error = OutputDir::create("test", root.path(), &["a.txt"], &[&input]).unwrap_err();
        assert!(error.to_string().contains("is an input"), "{error}");
        let error = OutputDir::create("test", root.path(), &["a.txt"], &[]).unwrap_err();
        assert!(error.to_string().contains("not written by"), "{error}");
        assert_eq!(std::fs::read_to_string(&input).unwrap(), "the user's");
    }

    /// A movie's state file or frames folder may sit beside the outputs, not on them.
    #[test]
    fn a_folder_the_run_reads_is_not_written_into() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        let frames = dir.join("perceived");
        std::fs::create_dir_all(&frames).unwrap();
        let error =
            OutputDir::create("test", &dir, &["perceived/00000.png"], &[&frames]).unwrap_err();
        assert!(
            format!("{error:#}").contains("a folder this run reads"),
            "{error:#}"
        );
        let error = OutputDir::create("test", &dir, &["report.json"], &[&dir]).unwrap_err();
        assert!(format!("{error:#}").contains("out"), "{error:#}");
        // A folder beside the outputs, or above them, is not written into.
        let elsewhere = root.path().join("frames");
        std::fs::create_dir(&elsewhere).unwrap();
        let out = OutputDir::create("test", &dir, &["report.json"], &[&elsewhere, root.path()]);
        assert!(out.is_ok(), "{:#}", out.unwrap_err());
    }

    #[test]
    fn a_path_on_the_runs_own_outputs_is_refused() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out");
        let output =
            OutputDir::create("test", &dir, &["report.json", "frames/000.png"], &[]).unwrap();
        for (path, problem) in [
            (dir.join("report.json"), "one of the files this run writes"),
            (
                dir.join("frames/000.png"),
                "one of the files this run writes",
            ),
            (dir.clone(), "is the output directory"),
            (dir.join("."), "is the output directory"),
        ] {
            let error = output.refuse_own_path(&path, "--state").unwrap_err();
            assert!(
                error.to_string().contains(problem),
                "{}: {error}",
                path.display()
            );
        }
        for path in [
            dir.join("state.json"),
            root.path().join("report.json"),
            root.path().join("elsewhere/report.json"),
        ] {
            output.refuse_own_path(&path, "--state").unwrap();
        }
    }
}
