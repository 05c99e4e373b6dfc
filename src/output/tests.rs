//! The output directory's guarantees, each tested on a real folder.

use super::*;

fn write_all(run: &OutputDir, names: &[&str], text: &str) {
    for name in names {
        run.write(name, |p| std::fs::write(p, text).map_err(Into::into))
            .unwrap();
    }
}

/// A folder `out` in a new temporary directory holding a committed run of `earlier`
/// (each file "1"), and a second run of `planned` that has written them all ("2") and
/// not yet committed.
fn earlier_and_next(earlier: &[&str], planned: &[&str]) -> (tempfile::TempDir, PathBuf, OutputDir) {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("out");
    let first = OutputDir::create("test", &dir, earlier, &[]).unwrap();
    write_all(&first, earlier, "1");
    first.commit().unwrap();
    let next = OutputDir::create("test", &dir, planned, &[]).unwrap();
    write_all(&next, planned, "2");
    (root, dir, next)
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
    let names = ["a.txt", "b.txt"];
    let (_root, dir, second) = earlier_and_next(&names, &names);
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

/// Killed at every point of its moves, a run is undone by the next one: the folder holds
/// the earlier run's files, each as it was, and its manifest, so an edit made after is
/// still refused; nothing of the killed run stays, and no staging folder.
#[test]
fn a_run_killed_while_it_moves_its_files_is_undone_whole_by_the_next() {
    let names = ["a.txt", "frames/0.png", "report.json"];
    let planned = [
        "a.txt",
        "frames/0.png",
        "frames/1.png",
        "b.txt",
        "report.json",
    ];
    // Aside: the three earlier files; in: the five new ones.
    for killed_after in 0..8 {
        let (_root, dir, mut second) = earlier_and_next(&names, &planned);
        let manifest = std::fs::read(dir.join(MANIFEST)).unwrap();
        second.killed_after_moves = Some(killed_after);
        let killed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| second.commit()));
        assert!(killed.is_err(), "killed after {killed_after} moves");
        let third = OutputDir::create("test", &dir, &names, &[]).unwrap();
        for name in names {
            assert_eq!(
                std::fs::read_to_string(dir.join(name)).unwrap(),
                "1",
                "{name}, killed after {killed_after} moves"
            );
        }
        for name in ["frames/1.png", "b.txt"] {
            assert!(
                !dir.join(name).exists(),
                "{name}, killed after {killed_after}"
            );
        }
        assert_eq!(
            std::fs::read(dir.join(MANIFEST)).unwrap(),
            manifest,
            "killed after {killed_after}"
        );
        drop(third);
        let left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(STAGING))
            .collect();
        assert!(left.is_empty(), "{left:?}");
        // The earlier run's fingerprints are back: an edit is someone's work again.
        std::fs::write(dir.join("report.json"), "edited").unwrap();
        let refused = OutputDir::create("test", &dir, &names, &[]).unwrap_err();
        assert!(
            format!("{refused:#}").contains("has changed since"),
            "{refused:#}"
        );
    }
}

/// A file the killed run placed and someone changed since is theirs: the undo keeps it,
/// and the earlier run's version of it beside it.
#[test]
fn an_undone_commit_keeps_a_file_changed_since_and_the_earlier_one_beside_it() {
    let (_root, dir, mut second) =
        earlier_and_next(&["a.txt", "report.json"], &["a.txt", "report.json"]);
    // Both aside, then a.txt in.
    second.killed_after_moves = Some(3);
    let killed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| second.commit()));
    assert!(killed.is_err());
    assert_eq!(std::fs::read_to_string(dir.join("a.txt")).unwrap(), "2");
    std::fs::write(dir.join("a.txt"), "mine").unwrap();
    drop(OutputDir::create("test", &dir, &["report.json"], &[]).unwrap());
    assert_eq!(std::fs::read_to_string(dir.join("a.txt")).unwrap(), "mine");
    assert_eq!(
        std::fs::read_to_string(dir.join(format!("a.txt{EARLIER_SUFFIX}"))).unwrap(),
        "1"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("report.json")).unwrap(),
        "1"
    );
}

/// An undo killed after it put the earlier files back is finished by the next run without
/// taking them for the killed run's, even where they hold the same (the same target's
/// image, written again).
#[test]
fn an_undo_killed_in_its_turn_keeps_the_files_it_put_back() {
    let names = ["a.txt", "report.json"];
    let (_root, dir, mut second) = earlier_and_next(&names, &names);
    // The same contents as the earlier run's.
    write_all(&second, &names, "1");
    second.killed_after_moves = Some(3);
    let staging = second.staging.clone();
    let killed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| second.commit()));
    assert!(killed.is_err());
    let journal = std::fs::read(staging.join(JOURNAL)).unwrap();
    let earlier_manifest = std::fs::read(staging.join(EARLIER_MANIFEST)).unwrap();
    drop(OutputDir::create("test", &dir, &names, &[]).unwrap());
    // As an undo killed after its removals and restores leaves its staging folder.
    std::fs::create_dir_all(staging.join(ASIDE)).unwrap();
    std::fs::write(staging.join(STAGING_MARK), "").unwrap();
    std::fs::write(staging.join(JOURNAL), journal).unwrap();
    std::fs::write(staging.join(EARLIER_MANIFEST), earlier_manifest).unwrap();
    std::fs::write(staging.join(UNDO_REMOVED), "").unwrap();
    drop(OutputDir::create("test", &dir, &names, &[]).unwrap());
    for name in names {
        assert_eq!(
            std::fs::read_to_string(dir.join(name)).unwrap(),
            "1",
            "{name}"
        );
    }
    assert!(!staging.exists());
}

/// What a removal or a manifest write cut short leaves is finished by the next run: a
/// discarded staging folder (its mark removed last), an empty staging folder, a manifest
/// half written; a person's folder of such a name stays.
#[test]
fn leftovers_of_a_removal_cut_short_are_removed_by_the_next_run() {
    let names = ["a.txt"];
    let (_root, dir, second) = earlier_and_next(&names, &names);
    second.commit().unwrap();
    let discarded = dir.join(format!("{DISCARDED}77"));
    std::fs::create_dir_all(discarded.join(ASIDE)).unwrap();
    std::fs::write(discarded.join(STAGING_MARK), "").unwrap();
    std::fs::write(discarded.join(JOURNAL), "# command test\n").unwrap();
    std::fs::write(discarded.join(ASIDE).join("a.txt"), "1").unwrap();
    std::fs::create_dir(dir.join(format!("{STAGING}78"))).unwrap();
    std::fs::write(
        dir.join(format!(".{MANIFEST}.partial-79")),
        "# command test",
    )
    .unwrap();
    let theirs = dir.join(format!("{DISCARDED}80"));
    std::fs::create_dir(&theirs).unwrap();
    std::fs::write(theirs.join("mine.txt"), "mine").unwrap();
    drop(OutputDir::create("test", &dir, &names, &[]).unwrap());
    let mut left: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(
        left,
        [format!("{DISCARDED}80").as_str(), LOCK, MANIFEST, "a.txt"]
    );
    assert_eq!(std::fs::read_to_string(dir.join("a.txt")).unwrap(), "2");
}

/// Killed after its moves and its manifest, a run's commit stands: the next run removes
/// only what it had moved aside.
#[test]
fn a_run_killed_after_its_last_move_stands() {
    let names = ["a.txt", "report.json"];
    let (_root, dir, second) = earlier_and_next(&names, &names);
    let staging = second.staging.clone();
    second.commit().unwrap();
    // As if killed before the staging folder went: the commit's mark is there.
    std::fs::create_dir_all(staging.join(ASIDE)).unwrap();
    std::fs::write(staging.join(STAGING_MARK), "").unwrap();
    std::fs::write(staging.join(JOURNAL), "# command test\n").unwrap();
    std::fs::write(staging.join(COMMITTED), "").unwrap();
    std::fs::write(staging.join(ASIDE).join("a.txt"), "1").unwrap();
    drop(OutputDir::create("test", &dir, &names, &[]).unwrap());
    assert_eq!(std::fs::read_to_string(dir.join("a.txt")).unwrap(), "2");
    assert!(!staging.exists());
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
    std::fs::write(dir.join(format!("{STAGING}999999/{STAGING_MARK}")), "").unwrap();
    // A folder named so that no run made holds someone's files: it stays.
    let theirs = dir.join(format!("{STAGING}1"));
    std::fs::create_dir(&theirs).unwrap();
    std::fs::write(theirs.join("mine.txt"), "mine").unwrap();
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
    assert_eq!(
        std::fs::read_to_string(theirs.join("mine.txt")).unwrap(),
        "mine"
    );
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
    let replacing = OutputDir::create("merge", &dir, &["study.csv", "study.json"], &[]).unwrap();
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
fn fingerprints_tell_a_files_body_ends_and_size_apart() {
    let root = tempfile::tempdir().unwrap();
    let path = root.path().join("f");
    let bytes = vec![7u8; 20_000];
    std::fs::write(&path, &bytes).unwrap();
    let whole = Fingerprint::of(&path).unwrap();
    assert_eq!(whole.size, 20_000);
    assert_eq!(Fingerprint::of(&path), Some(whole));
    // An edit in the middle keeps the size and both ends: only the body tells it.
    let mut edited = bytes.clone();
    edited[10_000] = 8;
    std::fs::write(&path, &edited).unwrap();
    let now = Fingerprint::of(&path).unwrap();
    assert!(!whole.matches(&now));
    // A manifest written before bodies were kept sees the ends alone.
    assert!(
        Fingerprint {
            body: None,
            ..whole
        }
        .matches(&now)
    );
    for at in [0, 19_999] {
        let mut changed = bytes.clone();
        changed[at] = 8;
        std::fs::write(&path, &changed).unwrap();
        let now = Fingerprint::of(&path).unwrap();
        assert!(
            !Fingerprint {
                body: None,
                ..whole
            }
            .matches(&now),
            "byte {at}"
        );
    }
    std::fs::write(&path, vec![7u8; 20_001]).unwrap();
    assert!(!whole.matches(&Fingerprint::of(&path).unwrap()));
    assert_eq!(Fingerprint::of(root.path()), None);
    // Beyond 16 MiB the body is read in spread blocks: one of them changed is seen.
    let large = vec![1u8; (16 << 20) + 1];
    std::fs::write(&path, &large).unwrap();
    let before = Fingerprint::of(&path).unwrap();
    let mut changed = large;
    let in_a_block = 32 * (changed.len() - 4096) / 63 + 10;
    changed[in_a_block] = 2;
    std::fs::write(&path, &changed).unwrap();
    assert!(!before.matches(&Fingerprint::of(&path).unwrap()));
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
    let error = OutputDir::create("test", &dir, &["perceived/00000.png"], &[&frames]).unwrap_err();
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
    let output = OutputDir::create("test", &dir, &["report.json", "frames/000.png"], &[]).unwrap();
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

#[test]
fn an_output_directory_that_is_a_loop_of_links_is_named_as_one() {
    let root = tempfile::tempdir().unwrap();
    let (a, b) = (root.path().join("loopA"), root.path().join("loopB"));
    std::os::unix::fs::symlink("loopB", &a).unwrap();
    std::os::unix::fs::symlink("loopA", &b).unwrap();
    let error = format!(
        "{:#}",
        OutputDir::create("test", &a, &["a.txt"], &[]).unwrap_err()
    );
    assert!(
        error.contains("loopA is a link to loopB, itself a link that leads to no directory"),
        "{error}"
    );
}

#[test]
fn an_output_directory_that_is_a_broken_link_is_named_as_one() {
    let root = tempfile::tempdir().unwrap();
    let link = root.path().join("out");
    std::os::unix::fs::symlink(root.path().join("gone"), &link).unwrap();
    let error = format!(
        "{:#}",
        OutputDir::create("test", &link, &["a.txt"], &[]).unwrap_err()
    );
    assert!(
        error.contains("is a link to") && error.contains("gone, which does not exist"),
        "{error}"
    );
}
