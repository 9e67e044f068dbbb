//! Crash injection over the save protocol of [`super::store`]: a save is
//! stopped at each of its points, and at every pair of points (a crash, a
//! resume from what it left, a crash in the resumed run's next save), and
//! each time the next resume must find a whole checkpoint, with every file
//! it lists present and intact, at most one save interval behind.

use std::fs;
use std::path::Path;

use super::store::{CRASH_POINTS, CrashPoint, sibling, stop_saves_at};
use super::*;

/// The steps between two saves of the simulated run.
const INTERVAL: u64 = 100;

/// The files a learner writes, with their sizes.
const FILES: [(&str, usize); 3] = [("model.bpk", 3000), ("optim-actor.bpk", 700), ("replay.bin", 20_000)];

/// A real run's meta: the shipped pendulum checkpoint's.
fn run_meta(_root: &Path) -> CheckpointMeta {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/pendulum/checkpoint");
    read_meta(&shipped).unwrap()
}

/// The bytes of file `name` in the checkpoint of step `steps`: every
/// checkpoint's files differ, so a file from another one is caught.
fn contents(name: &str, len: usize, steps: u64) -> Vec<u8> {
    let salt = name.len() as u64 * 7 + steps;
    (0..len as u64).map(|i| ((i * 31 + salt) % 251) as u8).collect()
}

/// Saves the checkpoint of step `steps` at `dir`, stopped at `stop`.
fn save_at(dir: &Path, meta: &CheckpointMeta, steps: u64, stop: Option<usize>) -> Result<(), CheckpointError> {
    let meta = CheckpointMeta {
        env_steps: steps,
        ..meta.clone()
    };
    stop_saves_at(stop);
    let result = save(dir, &meta, |tmp| {
        for (name, len) in FILES {
            fs::write(tmp.join(name), contents(name, len, steps)).unwrap();
        }
        Ok(true)
    });
    stop_saves_at(None);
    result
}

/// What a resume finds at `dir`: the step of its checkpoint, after
/// checking that every file is there, matches its checksum and is the
/// checkpoint's own.
fn resumable(dir: &Path, context: &str) -> u64 {
    let found = resolve(dir).unwrap_or_else(|e| panic!("{context}: {e}"));
    let meta = read_meta(dir).unwrap_or_else(|e| panic!("{context}: {e}"));
    assert_eq!(meta.files.len(), FILES.len(), "{context}: files listed");
    verify(&found, &meta, None).unwrap_or_else(|e| panic!("{context}: {e}"));
    for (name, len) in FILES {
        let bytes = fs::read(found.join(name)).unwrap_or_else(|e| panic!("{context}: {name}: {e}"));
        assert_eq!(bytes, contents(name, len, meta.env_steps), "{context}: {name}");
    }
    meta.env_steps
}

fn interrupted(result: Result<(), CheckpointError>) -> bool {
    matches!(result, Err(CheckpointError::Interrupted { .. }))
}

#[test]
fn a_crash_at_any_point_of_a_save_keeps_the_previous_checkpoint_or_the_new_one() {
    let root = tempfile::tempdir().unwrap();
    let meta = run_meta(root.path());
    for point in 1..=CRASH_POINTS {
        let dir = root.path().join(format!("p{point}")).join(CHECKPOINT_DIR);
        save_at(&dir, &meta, INTERVAL, None).unwrap();
        assert!(
            interrupted(save_at(&dir, &meta, 2 * INTERVAL, Some(point))),
            "point {point} is reached"
        );
        let steps = resumable(&dir, &format!("crash at {point}"));
        let whole = point >= CrashPoint::TmpComplete as usize;
        assert_eq!(steps, if whole { 2 * INTERVAL } else { INTERVAL }, "crash at {point}");
    }
}

#[test]
fn a_crash_then_a_resume_then_a_second_crash_still_leaves_a_checkpoint() {
    let root = tempfile::tempdir().unwrap();
    let meta = run_meta(root.path());
    for first in 1..=CRASH_POINTS {
        for second in 1..=CRASH_POINTS {
            let context = format!("crashes at {first} then {second}");
            let dir = root.path().join(format!("p{first}-{second}")).join(CHECKPOINT_DIR);
            save_at(&dir, &meta, INTERVAL, None).unwrap();
            assert!(interrupted(save_at(&dir, &meta, 2 * INTERVAL, Some(first))));
            let resumed = resumable(&dir, &context);
            // The resumed run's next save, stopped at `second` if it gets
            // there (recovery may have left nothing for some points to do).
            let next = resumed + INTERVAL;
            let _ = save_at(&dir, &meta, next, Some(second));
            let again = resumable(&dir, &context);
            assert!(again == resumed || again == next, "{context}: {again} after {resumed}");
            // And the run goes on: a whole save leaves one folder.
            save_at(&dir, &meta, again + INTERVAL, None).unwrap();
            assert_eq!(resumable(&dir, &context), again + INTERVAL, "{context}");
            assert!(
                !sibling(&dir, ".tmp").exists() && !sibling(&dir, ".old").exists(),
                "{context}"
            );
        }
    }
}

#[test]
fn a_complete_tmp_is_the_newest_checkpoint_and_an_incomplete_one_is_ignored() {
    let root = tempfile::tempdir().unwrap();
    let meta = run_meta(root.path());
    let dir = root.path().join(CHECKPOINT_DIR);
    // The state of the issue: only a complete checkpoint.tmp is left.
    save_at(&dir, &meta, INTERVAL, None).unwrap();
    fs::rename(&dir, sibling(&dir, ".tmp")).unwrap();
    assert_eq!(resumable(&dir, "tmp alone"), INTERVAL);
    // A tmp missing a file it lists is not a checkpoint.
    fs::remove_file(sibling(&dir, ".tmp").join("replay.bin")).unwrap();
    assert!(matches!(resolve(&dir), Err(CheckpointError::Missing { .. })));
    // A half-deleted .old (its meta.ron gone first) is not one either.
    save_at(&dir, &meta, INTERVAL, None).unwrap();
    assert!(!sibling(&dir, ".tmp").exists(), "the save cleared the incomplete tmp");
    fs::create_dir_all(sibling(&dir, ".old")).unwrap();
    fs::write(sibling(&dir, ".old").join("model.bpk"), b"partial").unwrap();
    assert_eq!(resolve(&dir).unwrap(), dir);
}

#[test]
fn a_damaged_or_swapped_file_is_refused_by_name() {
    let root = tempfile::tempdir().unwrap();
    let meta = run_meta(root.path());
    let dir = root.path().join(CHECKPOINT_DIR);
    save_at(&dir, &meta, INTERVAL, None).unwrap();
    let saved = read_meta(&dir).unwrap();
    // Damaged in place, the size unchanged.
    let model = dir.join("model.bpk");
    let mut bytes = fs::read(&model).unwrap();
    bytes[100] ^= 0xff;
    fs::write(&model, &bytes).unwrap();
    let err = verify(&dir, &saved, None).unwrap_err().to_string();
    assert!(
        err.contains("model.bpk") && err.contains("damaged, or replaced"),
        "{err}"
    );
    // Only the files asked for are read.
    verify(&dir, &saved, Some(&["replay.bin"])).unwrap();
    // A replay from another checkpoint of the same sizes.
    bytes[100] ^= 0xff;
    fs::write(&model, &bytes).unwrap();
    fs::write(dir.join("replay.bin"), contents("replay.bin", 20_000, 3 * INTERVAL)).unwrap();
    let err = verify(&dir, &saved, None).unwrap_err().to_string();
    assert!(err.contains("replay.bin"), "{err}");
    // Two files swapped (other sizes): the folder is named as damaged, not
    // as missing.
    fs::write(dir.join("replay.bin"), contents("replay.bin", 20_000, INTERVAL)).unwrap();
    let (model, optim) = (
        fs::read(dir.join("model.bpk")).unwrap(),
        fs::read(dir.join("optim-actor.bpk")).unwrap(),
    );
    fs::write(dir.join("model.bpk"), optim).unwrap();
    fs::write(dir.join("optim-actor.bpk"), model).unwrap();
    let err = read_meta(&dir).unwrap_err().to_string();
    assert!(
        err.contains("model.bpk is 700 bytes, but meta.ron recorded 3000"),
        "{err}"
    );
}

#[test]
fn keeping_only_the_networks_leaves_a_complete_checkpoint_that_lists_them_alone() {
    let root = tempfile::tempdir().unwrap();
    let meta = run_meta(root.path());
    let dir = root.path().join(CHECKPOINT_DIR);
    save_at(&dir, &meta, INTERVAL, None).unwrap();
    let before = read_meta(&dir).unwrap();
    assert!(before.has_replay);
    let slimmed = keep_only(&dir, &["model.bpk", "not-a-file-of-it.bpk"]).unwrap();
    assert_eq!(slimmed.kept, vec!["model.bpk".to_string()]);
    assert_eq!(
        slimmed.removed,
        vec!["optim-actor.bpk".to_string(), "replay.bin".to_string()]
    );
    assert_eq!(slimmed.freed, 20_700);
    let mut left: Vec<String> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, vec!["meta.ron".to_string(), "model.bpk".to_string()]);
    // Still a whole checkpoint, the networks' checksum as saved, and
    // everything else in meta.ron as it was.
    assert_eq!(resolve(&dir).unwrap(), dir);
    let after = read_meta(&dir).unwrap();
    verify(&dir, &after, None).unwrap();
    assert_eq!(after.files, vec![before.files[0].clone()]);
    assert!(!after.has_replay, "the replay is gone");
    assert_eq!(after.evaluations, before.evaluations);
    assert_eq!(after.env_steps, before.env_steps);
    assert_eq!(
        fs::read(dir.join("model.bpk")).unwrap(),
        contents("model.bpk", 3000, INTERVAL)
    );
    // Interrupted after meta.ron was replaced, a file it no longer lists
    // is left: the next call removes it and changes nothing else.
    fs::write(dir.join("replay.bin"), b"left by an interrupted call").unwrap();
    let again = keep_only(&dir, &["model.bpk"]).unwrap();
    assert_eq!(again.removed, vec!["replay.bin".to_string()]);
    assert_eq!(read_meta(&dir).unwrap().files, after.files);
    // Keeping nothing leaves meta.ron alone, which still reads.
    let bare = keep_only(&dir, &[]).unwrap();
    assert_eq!((bare.kept.len(), bare.removed), (0, vec!["model.bpk".to_string()]));
    assert!(read_meta(&dir).unwrap().files.is_empty());
    assert_eq!(resolve(&dir).unwrap(), dir);
}

#[test]
fn keeping_only_some_files_recovers_first_and_refuses_a_missing_checkpoint() {
    let root = tempfile::tempdir().unwrap();
    let meta = run_meta(root.path());
    let dir = root.path().join(CHECKPOINT_DIR);
    assert!(matches!(keep_only(&dir, &[]), Err(CheckpointError::Missing { .. })));
    // A save that crashed with its new checkpoint complete in .tmp: that
    // newer one is what is slimmed.
    save_at(&dir, &meta, INTERVAL, None).unwrap();
    assert!(interrupted(save_at(
        &dir,
        &meta,
        2 * INTERVAL,
        Some(CrashPoint::OldMoved as usize)
    )));
    keep_only(&dir, &["model.bpk"]).unwrap();
    assert_eq!(read_meta(&dir).unwrap().env_steps, 2 * INTERVAL);
    assert!(!sibling(&dir, ".tmp").exists() && !sibling(&dir, ".old").exists());
}
