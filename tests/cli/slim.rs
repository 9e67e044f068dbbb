//! `delaylab study FILE --slim`: finished runs made small to keep or share.

use crate::common::*;

/// The file names in `dir`, sorted.
fn names_in(dir: &std::path::Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn slimming_a_study_keeps_what_report_status_and_eval_read_of_finished_runs_only() {
    let tmp = tempfile::tempdir().unwrap();
    let path = ScenarioText::study("keep")
        .set("strategies", "[Latent]")
        .set("delays", "[Constant(2)]")
        .set("seeds", "[1, 2]")
        .set(
            "train",
            "(env_steps: 200, prefill: 100, envs: 1, batch: 2, seq_len: 8, train_ratio: 16, checkpoint_every: 0)",
        )
        .out_dir(&tmp.path().join("runs"))
        .write(tmp.path(), "keep.ron");
    let study = path.to_str().unwrap();
    stdout_of(&["study", study, "--run-index", "0"]);
    let run = only_run_dir(&tmp.path().join("runs"), "0000-");
    let checkpoint = run.join("checkpoint");
    assert!(names_in(&checkpoint).contains(&"replay.bin".to_string()));

    let out = stdout_of(&["study", study, "--slim"]);
    assert!(
        out.contains(
            "0  kept meta.ron, model.bpk; removed optim-actor.bpk, optim-critic.bpk, optim-world-model.bpk, replay.bin ("
        ),
        "{out}"
    );
    assert!(out.contains("1  left as it is: not started (0/200)"), "{out}");
    assert!(out.contains("1 finished runs slimmed ("), "{out}");
    assert!(out.contains("1 not finished left as they are"), "{out}");
    assert_eq!(names_in(&checkpoint), vec!["meta.ron", "model.bpk"]);
    // Still finished (the study trains only the other run), and it acts.
    let out = stdout_of(&["study", study, "--dry-run"]);
    assert!(out.contains("2 of 2 runs selected, 1 finished, 1 to train"), "{out}");
    let run_arg = run.to_str().unwrap();
    let out = stdout_of(&["eval", "--checkpoint", run_arg, "--episodes", "1"]);
    assert!(out.contains("toy/pendulum") && out.contains("eval.json"), "{out}");
    // A second time there is nothing left to remove.
    let out = stdout_of(&["study", study, "--slim", "--run-index", "0"]);
    assert!(out.contains("0  kept meta.ron, model.bpk; nothing to remove"), "{out}");

    // Without the networks: still reported and counted finished, not evaluated.
    let out = stdout_of(&["study", study, "--slim", "--drop-weights", "--run-index", "0"]);
    assert!(out.contains("0  kept meta.ron; removed model.bpk ("), "{out}");
    assert_eq!(names_in(&checkpoint), vec!["meta.ron"]);
    let out = stdout_of(&["study", study, "--status", "--format", "json"]);
    assert!(out.lines().next().unwrap().contains("\"state\":\"finished\""), "{out}");
    let report = tmp.path().join("report");
    let out = stdout_of(&[
        "report",
        run_arg,
        "--out",
        report.to_str().unwrap(),
        "--random-episodes",
        "1",
    ]);
    assert!(out.contains("| toy/pendulum | 2 | latent | full |"), "{out}");
    let err = stderr_of_failure(&["eval", "--checkpoint", run_arg, "--episodes", "1"]);
    assert!(
        err.contains("model.bpk is not here: the checkpoint holds no networks") && err.contains("--drop-weights"),
        "{err}"
    );

    // Resuming it says why not (once burn's raw "Record I/O error").
    let err = stderr_of_failure(&["train", "--resume", run_arg, "--quiet"]);
    assert!(err.contains("not trained further"), "{err}");

    let err = stderr_of_failure(&["study", study, "--drop-weights"]);
    assert!(err.contains("--slim"), "{err}");
}
