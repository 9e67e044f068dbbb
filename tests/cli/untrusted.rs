//! A run folder is untrusted input: it comes from another machine, a copy,
//! a shared disk or an old version. Every command that reads one refuses
//! what it cannot use with a message that names the file and what is
//! wrong, without a panic, a hang or an allocation the size of a field.

use std::time::Duration;

use crate::common::*;

/// `report ROOT --out OUT --random-episodes 0`.
fn report_args<'a>(root: &'a str, out: &'a str) -> Vec<&'a str> {
    vec!["report", root, "--out", out, "--random-episodes", "0"]
}

/// A copy of the shipped pendulum checkpoint, as a run folder, with its
/// meta.ron's text changed by `edit`.
fn edited_run(edit: impl Fn(&str) -> String) -> (tempfile::TempDir, std::path::PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let checkpoint = run.join("checkpoint");
    std::fs::create_dir_all(&checkpoint).unwrap();
    let shipped = repo("checkpoints/pendulum/checkpoint");
    for entry in std::fs::read_dir(&shipped).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), checkpoint.join(entry.file_name())).unwrap();
    }
    let meta = std::fs::read_to_string(checkpoint.join("meta.ron")).unwrap();
    let changed = edit(&meta);
    assert_ne!(changed, meta, "the edit changed nothing");
    std::fs::write(checkpoint.join("meta.ron"), changed).unwrap();
    (tmp, run)
}

/// `eval`, the REPL's `load` and `report` all refuse it, saying `expected`.
fn refused_everywhere(run: &std::path::Path, expected: &str) {
    let run_text = run.to_str().unwrap();
    let output = delaylab()
        .args(["eval", "--checkpoint", run_text, "--episodes", "1"])
        .timeout(Duration::from_secs(60))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "eval: {stderr}");
    assert!(stderr.contains(expected), "eval: `{expected}` not in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let output = delaylab()
        .arg("repl")
        .write_stdin(format!("load {run_text}\n"))
        .timeout(Duration::from_secs(60))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains(expected), "load: {stderr}");
    let out_dir = run.parent().unwrap().join("report");
    let output = delaylab()
        .args(report_args(run_text, out_dir.to_str().unwrap()))
        .timeout(Duration::from_secs(60))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        !text.contains("panicked") && !text.contains("NaN +- NaN"),
        "report: {text}"
    );
    assert!(
        text.contains("left out") && text.contains(expected),
        "report says what it left out: {text}"
    );
}

#[test]
fn sizes_and_values_in_meta_ron_are_checked_before_use() {
    let cases: [(&str, &str, &str); 6] = [
        ("obs_dim: 3,", "obs_dim: 4294967295,", "obs_dim is 4294967295"),
        ("deter: 64,", "deter: 1000000000,", "model.deter is 1000000000"),
        (
            "        -2.0,\n    ],\n    action_high",
            "        NaN,\n    ],\n    action_high",
            "action bound 0 is NaN",
        ),
        (
            "        -2.0,\n    ],\n    action_high",
            "        3.0,\n    ],\n    action_high",
            "the lower below the upper",
        ),
        (
            "\n    env_steps: 8000,",
            "\n    env_steps: 999999,",
            "past the run's budget",
        ),
        ("mean_return: -1373.7312427496486", "mean_return: NaN", "evaluations[0]"),
    ];
    for (from, to, expected) in cases {
        let (_tmp, run) = edited_run(|m| m.replacen(from, to, 1));
        refused_everywhere(&run, expected);
    }
}

#[test]
fn a_meta_ron_that_is_not_a_regular_file_is_refused_at_once() {
    // A link to /dev/zero once read 24 GB; a FIFO hung every reader.
    let (_tmp, run) = edited_run(|m| m.replacen("obs_dim: 3,", "obs_dim: 3, ", 1));
    let meta = run.join("checkpoint/meta.ron");
    std::fs::remove_file(&meta).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &meta).unwrap();
    refused_everywhere(&run, "device");
    std::fs::remove_file(&meta).unwrap();
    let name = std::ffi::CString::new(meta.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo with a valid path.
    assert_eq!(unsafe { libc::mkfifo(name.as_ptr(), 0o600) }, 0);
    refused_everywhere(&run, "FIFO");
}

#[test]
fn a_damaged_network_file_is_named_not_taken_for_a_missing_checkpoint() {
    let (_tmp, run) = edited_run(|m| m.replacen("obs_dim: 3,", "obs_dim: 3, ", 1));
    let model = run.join("checkpoint/model.bpk");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 2]).unwrap();
    let err = stderr_of_failure(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "1"]);
    assert!(err.contains("model.bpk") && !err.contains("no meta.ron"), "{err}");
}

/// `ln -s .. runs/a/loop` once made one run count 41 times in the tables
/// and the tests; each real folder is walked once.
#[test]
fn report_walks_each_folder_once_through_loops_of_links() {
    let (tmp, run) = edited_run(|m| m.replacen("obs_dim: 3,", "obs_dim: 3, ", 1));
    std::os::unix::fs::symlink("..", run.join("loop")).unwrap();
    std::os::unix::fs::symlink(&run, tmp.path().join("again")).unwrap();
    let out_dir = tmp.path().join("report");
    let out = stdout_of(&report_args(tmp.path().to_str().unwrap(), out_dir.to_str().unwrap()));
    assert!(
        out.contains("1 runs, 0 evaluations") || out.contains("1 run, 0 evaluations"),
        "{out}"
    );
}

/// Deleting the file list once switched the integrity check off (10 of 36
/// bit flips then loaded silently): only the builds from before the list,
/// which recorded no builds either, may lack it.
#[test]
fn a_checkpoint_whose_file_list_was_removed_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = crate::train::tiny_train_scenario(tmp.path(), "Latent", 0);
    stdout_of(&["train", scenario.to_str().unwrap(), "--quiet"]);
    let run_dir = only_run_dir(&tmp.path().join("runs/tiny"), "0000-");
    let meta_path = run_dir.join("checkpoint/meta.ron");
    let meta = std::fs::read_to_string(&meta_path).unwrap();
    let start = meta.find("\n    files: [").expect("a file list");
    let end = start + meta[start..].find("\n    ],").unwrap() + "\n    ],".len();
    std::fs::write(&meta_path, format!("{}{}", &meta[..start], &meta[end..])).unwrap();
    let err = stderr_of_failure(&["eval", "--checkpoint", run_dir.to_str().unwrap(), "--episodes", "1"]);
    assert!(
        err.contains("it lists no files") && err.contains("the list was removed"),
        "{err}"
    );
    // The shipped checkpoints, from before the list, still load.
    stdout_of(&[
        "eval",
        "--checkpoint",
        repo("checkpoints/pendulum").to_str().unwrap(),
        "--episodes",
        "1",
        "--out",
        tmp.path().to_str().unwrap(),
    ]);
}

/// A folder with the run's name that is not a run is not delaylab's to
/// overwrite: the user's metrics.csv once was, and their checkpoint.tmp/
/// deleted.
#[test]
fn training_refuses_a_folder_that_holds_someone_elses_files() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = crate::train::tiny_train_scenario(tmp.path(), "Latent", 0);
    // The run's folder name, from a run trained there first and removed.
    stdout_of(&["train", scenario.to_str().unwrap(), "--quiet"]);
    let run_dir = only_run_dir(&tmp.path().join("runs/tiny"), "0000-");
    std::fs::remove_dir_all(&run_dir).unwrap();
    std::fs::create_dir_all(run_dir.join("checkpoint.tmp")).unwrap();
    std::fs::write(run_dir.join("metrics.csv"), "mine\n").unwrap();
    let err = stderr_of_failure(&["train", scenario.to_str().unwrap(), "--quiet"]);
    assert!(err.contains("holds files delaylab did not write"), "{err}");
    assert_eq!(std::fs::read_to_string(run_dir.join("metrics.csv")).unwrap(), "mine\n");
    assert!(run_dir.join("checkpoint.tmp").is_dir());
}

/// A study edited while it runs once trained its later runs with the new
/// settings and reported success: each child now checks that the file is
/// the one its study started with.
#[test]
fn a_study_child_refuses_a_scenario_edited_since_the_study_started() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = crate::train::tiny_train_scenario(tmp.path(), "Latent", 0);
    let path = scenario.to_str().unwrap();
    let text = std::fs::read(&scenario).unwrap();
    let other = crc32fast::hash(b"the file as the study read it");
    assert_ne!(other, crc32fast::hash(&text));
    let err = stderr_of_failure(&[
        "study",
        path,
        "--run-index",
        "0",
        "--child",
        "--scenario-crc",
        &other.to_string(),
    ]);
    assert!(err.contains("was edited since the study started"), "{err}");
}

/// `report --out DIR` once replaced whatever was there: it replaces only a
/// report of its own.
#[test]
fn a_report_replaces_only_a_report() {
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("mine");
    std::fs::create_dir(&out_dir).unwrap();
    std::fs::write(out_dir.join("thesis.tex"), "mine").unwrap();
    let runs = repo("runs/repro-pendulum");
    let err = stderr_of_failure(&report_args(runs.to_str().unwrap(), out_dir.to_str().unwrap()));
    assert!(err.contains("holds files delaylab did not write (thesis.tex)"), "{err}");
    assert_eq!(std::fs::read_to_string(out_dir.join("thesis.tex")).unwrap(), "mine");
    let report = tmp.path().join("report");
    stdout_of(&report_args(runs.to_str().unwrap(), report.to_str().unwrap()));
    let again = stdout_of(&report_args(runs.to_str().unwrap(), report.to_str().unwrap()));
    assert!(again.contains("replacing the earlier report"), "{again}");
    // Written whole: no temporary file is left beside them.
    let names: Vec<String> = std::fs::read_dir(&report)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
}

/// The messages of a few wrong command lines name the real cause.
#[test]
fn wrong_command_lines_are_named_for_what_they_are() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = crate::train::tiny_train_scenario(tmp.path(), "Latent", 0);
    stdout_of(&["train", scenario.to_str().unwrap(), "--quiet"]);
    let run_dir = only_run_dir(&tmp.path().join("runs/tiny"), "0000-");
    let run = run_dir.to_str().unwrap();
    // A delay past 32 bits is a --delay problem (once reported as
    // --delay-dist).
    let err = stderr_of_failure(&["eval", "--checkpoint", run, "--delay", "4294967296"]);
    assert!(
        err.contains("--delay") && !err.contains("--delay-dist") && err.contains("at most 1000"),
        "{err}"
    );
    // --resume RUN/checkpoint means the run: no checkpoint/checkpoint, no
    // lock left inside the checkpoint.
    let checkpoint = run_dir.join("checkpoint");
    let out = stdout_of(&["train", "--resume", checkpoint.to_str().unwrap(), "--quiet"]);
    assert!(out.contains("finished: 300 env steps"), "{out}");
    assert!(!checkpoint.join(".lock").exists() && !checkpoint.join("checkpoint").exists());
    // A .lock that links elsewhere is not written through.
    let target = tmp.path().join("precious");
    std::fs::write(&target, "mine").unwrap();
    let _ = std::fs::remove_file(run_dir.join(".lock"));
    std::os::unix::fs::symlink(&target, run_dir.join(".lock")).unwrap();
    let err = stderr_of_failure(&["train", "--resume", run, "--quiet"]);
    assert!(err.contains(".lock") && err.contains("not a regular file"), "{err}");
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "mine");
}

/// A study edited while it ran once mixed its grid and the report compared
/// the runs without a word: runs of one study trained with other settings
/// are refused, or reported under a warning that names them.
#[test]
fn report_refuses_a_study_whose_runs_were_trained_with_other_settings() {
    let (tmp, first) = edited_run(|m| m.replacen("obs_dim: 3,", "obs_dim: 3, ", 1));
    let second = tmp.path().join("run2/checkpoint");
    std::fs::create_dir_all(&second).unwrap();
    for entry in std::fs::read_dir(first.join("checkpoint")).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), second.join(entry.file_name())).unwrap();
    }
    let meta = std::fs::read_to_string(second.join("meta.ron")).unwrap();
    let edited = meta.replacen("train_ratio: ", "train_ratio: 1", 1);
    assert_ne!(edited, meta);
    std::fs::write(second.join("meta.ron"), edited).unwrap();
    let root = tmp.path().to_str().unwrap();
    let out_dir = tmp.path().join("report");
    let out_arg = out_dir.to_str().unwrap();
    let err = stderr_of_failure(&report_args(root, out_arg));
    assert!(
        err.contains("trained with other settings") && err.contains("train.train_ratio"),
        "{err}"
    );
    let out = stdout_of(&[report_args(root, out_arg).as_slice(), &["--accept-mixed"]].concat());
    assert!(out.contains("warning: 1 run trained with other settings"), "{out}");
    let report = std::fs::read_to_string(out_dir.join("report.md")).unwrap();
    assert!(
        report.contains("## Warning: runs trained with other settings"),
        "{report}"
    );
}
