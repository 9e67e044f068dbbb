//! `delaylab train` and `delaylab eval`: a tiny run, then its checkpoint at
//! other delays and strategies.

use crate::common::*;

/// A training scenario small enough to run in seconds, writing into `dir`.
pub(crate) fn tiny_train_scenario(dir: &std::path::Path, strategy: &str, delay: usize) -> std::path::PathBuf {
    ScenarioText::train("tiny")
        .set("strategy", strategy)
        .set("delay", &format!("Constant({delay})"))
        .set("seed", "2")
        .set("train", TINY_TRAIN)
        .out_dir(&dir.join("runs"))
        .write(dir, "tiny.ron")
}

/// Two environments, a few hundred steps.
const TINY_TRAIN: &str =
    "(env_steps: 300, prefill: 100, envs: 2, batch: 2, seq_len: 8, train_ratio: 16, checkpoint_every: 0)";

#[test]
fn train_then_evaluate_a_checkpoint_at_other_delays_and_strategies() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tiny_train_scenario(tmp.path(), "Extended", 2);
    let path = scenario.to_str().unwrap();
    let out = stdout_of(&["train", path, "--quiet"]);
    assert!(out.contains("finished: 300 env steps"), "{out}");
    // The summary says the most memory the process held.
    assert!(
        out.lines()
            .any(|l| l.starts_with("memory: ") && l.contains("at the most")),
        "{out}"
    );
    assert!(out.contains("evaluation return"), "{out}");
    // Where the time went: the four shares, which add up to about 100 %.
    let split = out
        .lines()
        .find_map(|l| l.strip_prefix("time: "))
        .unwrap_or_else(|| panic!("{out}"));
    let shares: Vec<f64> = split
        .split(", ")
        .map(|part| part.rsplit(' ').nth(1).unwrap().parse().unwrap())
        .collect();
    assert_eq!(shares.len(), 4, "{split}");
    assert!((shares.iter().sum::<f64>() - 100.0).abs() <= 2.0, "{split}");
    let run_dir = only_run_dir(&tmp.path().join("runs/tiny"), "0000-");
    let run = run_dir.to_str().unwrap();
    // Starting it again is refused with the way out.
    let err = stderr_of_failure(&["train", path, "--quiet"]);
    assert!(
        err.contains("already holds a checkpoint") && err.contains("--resume"),
        "{err}"
    );
    // Resuming a finished run finishes at once.
    let out = stdout_of(&["train", "--resume", run, "--quiet"]);
    assert!(out.contains("finished: 300 env steps"), "{out}");

    // Evaluate at a longer delay than trained: the table marks it.
    let out = stdout_of(&[
        "eval",
        "--checkpoint",
        run,
        "--delay",
        "4",
        "--episodes",
        "2",
        "--mode",
        "mean",
    ]);
    assert!(out.contains("toy/pendulum") && out.contains("extended"), "{out}");
    assert!(out.contains("outside training"), "{out}");
    assert!(run_dir.join("eval.csv").is_file() && run_dir.join("eval.json").is_file());
    // A list of delays is one evaluation each, appended to the last ones.
    let out = stdout_of(&[
        "eval",
        "--checkpoint",
        run,
        "--delay",
        "0,2-3,uniform:0-2",
        "--episodes",
        "2",
    ]);
    assert!(out.contains("added 4 evaluations"), "{out}");
    for delay in [" 0 ", " 2 ", " 3 ", " uniform 0-2 "] {
        assert!(out.contains(delay), "{delay}: {out}");
    }
    let kept = delaylab::eval::read_results(&run_dir.join("eval.json")).unwrap();
    let delays: Vec<&str> = kept.iter().map(|r| r.delay.as_str()).collect();
    assert_eq!(delays, ["4", "0", "2", "3", "uniform 0-2"]);
    assert_eq!(kept[0].mode, delaylab::acting::ActMode::Mean);
    assert_eq!(kept[1].mode, delaylab::acting::ActMode::Sample);
    let csv = std::fs::read_to_string(run_dir.join("eval.csv")).unwrap();
    assert_eq!(csv.lines().count(), 6, "{csv}");
    // The report keeps the two action modes apart.
    let report_dir = tmp.path().join("report");
    stdout_of(&["report", run, "--out", report_dir.to_str().unwrap()]);
    let report = std::fs::read_to_string(report_dir.join("report.md")).unwrap();
    assert!(report.contains("mean actions, 2 episodes"), "{report}");
    assert!(report.contains("sample actions, 2 episodes"), "{report}");
    let err = stderr_of_failure(&["eval", "--checkpoint", run, "--delay", "0,0"]);
    assert!(err.contains("--delay") && err.contains("0 is named twice"), "{err}");
    // Its actor reads pending actions, so it cannot act as Latent.
    let err = stderr_of_failure(&["eval", "--checkpoint", run, "--strategy", "latent"]);
    assert!(err.contains("cannot act as latent"), "{err}");
    let err = stderr_of_failure(&["eval", "--checkpoint", run, "--strategy", "sideways"]);
    assert!(err.contains("--strategy") && err.contains("sideways"), "{err}");
}

#[test]
fn train_refuses_bad_input_with_a_clear_message() {
    let tmp = tempfile::tempdir().unwrap();
    let err = stderr_of_failure(&["train", "--resume", tmp.path().to_str().unwrap()]);
    assert!(err.contains("no checkpoint here"), "{err}");
    let scenario = tiny_train_scenario(tmp.path(), "Latent", 1);
    let path = scenario.to_str().unwrap();
    let err = stderr_of_failure(&["train", path, "--run-index", "3"]);
    assert!(err.contains("--run-index 3: the scenario has 1 runs"), "{err}");
    let err = stderr_of_failure(&["train", path, "--device", "tpu"]);
    assert!(err.contains("--device"), "{err}");
    let err = stderr_of_failure(&["eval", path]);
    assert!(err.contains("train it with `delaylab train`"), "{err}");
}

#[test]
fn a_checkpoint_of_an_unknown_kind_of_agent_is_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("checkpoint");
    std::fs::create_dir(&dir).unwrap();
    let shipped = repo("checkpoints/pendulum/checkpoint");
    std::fs::copy(shipped.join("model.bpk"), dir.join("model.bpk")).unwrap();
    let meta = std::fs::read_to_string(shipped.join("meta.ron")).unwrap();
    // The shipped checkpoint predates the field: it names no kind.
    assert!(!meta.contains("learner:"));
    let named = |learner: &str| {
        meta.replacen(
            "    format: 1,\n",
            &format!("    format: 1,\n    learner: \"{learner}\",\n"),
            1,
        )
    };
    std::fs::write(dir.join("meta.ron"), named("td3")).unwrap();
    let err = stderr_of_failure(&["eval", "--checkpoint", dir.to_str().unwrap(), "--episodes", "1"]);
    assert!(
        err.contains("unknown learner `td3`; the learners: dreamer, sac, dcac"),
        "{err}"
    );
    // A world-model checkpoint loaded as SAC's.
    std::fs::write(dir.join("meta.ron"), named("sac")).unwrap();
    let err = stderr_of_failure(&["eval", "--checkpoint", dir.to_str().unwrap(), "--episodes", "1"]);
    assert!(
        err.contains("the checkpoint names the learner `sac`, but its strategy Extended is learnt by `dreamer`"),
        "{err}"
    );
}

/// A SAC run too long to finish in a test, small enough to start at once.
fn endless_sac_scenario(dir: &std::path::Path) -> std::path::PathBuf {
    ScenarioText::train("endless")
        .set("strategy", "Sac")
        .set("delay", "Constant(0)")
        .set("seed", "3")
        .set("baseline", SMALL_SAC)
        .set("train", ENDLESS_TRAIN)
        .out_dir(&dir.join("runs"))
        .write(dir, "endless.ron")
}

/// Starts `delaylab ARGS`, lets it train for a moment, sends it `signal`
/// and returns its standard output once it has exited successfully.
fn stopped_by(signal: i32, args: &[&str]) -> String {
    let (status, out, err) = signalled(args, 4, signal);
    assert!(status.success(), "{status}: {out}\n{err}");
    out
}

/// The agent steps in "stopped: N env steps".
fn stopped_steps(out: &str) -> u64 {
    let rest = out.split("stopped: ").nth(1).unwrap_or_else(|| panic!("{out}"));
    rest.split(' ').next().unwrap().parse().unwrap()
}

#[test]
fn sigterm_and_sighup_save_and_stop_like_ctrl_c_and_the_run_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = endless_sac_scenario(tmp.path());
    let out = stopped_by(libc::SIGTERM, &["train", scenario.to_str().unwrap(), "--quiet"]);
    assert!(out.contains("continue with: delaylab train --resume"), "{out}");
    let first = stopped_steps(&out);
    assert!(first > 0, "{out}");
    let run_dir = only_run_dir(&tmp.path().join("runs/endless"), "0000-");
    let meta = delaylab::checkpoint::read_meta(&run_dir.join("checkpoint")).unwrap();
    assert_eq!(meta.env_steps, first, "the checkpoint is where the run stopped");
    let out = stopped_by(
        libc::SIGHUP,
        &["train", "--resume", run_dir.to_str().unwrap(), "--quiet"],
    );
    assert!(stopped_steps(&out) > first, "{out}");
}

#[test]
fn a_resume_checks_the_meta_against_the_environment_and_the_ranges() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tiny_train_scenario(tmp.path(), "Latent", 0);
    stdout_of(&["train", scenario.to_str().unwrap(), "--quiet"]);
    let run_dir = only_run_dir(&tmp.path().join("runs/tiny"), "0000-");
    let meta_path = run_dir.join("checkpoint/meta.ron");
    let original = std::fs::read_to_string(&meta_path).unwrap();
    let run = run_dir.to_str().unwrap();
    let err = stderr_of_failure(&["eval", "--checkpoint", run, "--episodes", "1000000000"]);
    assert!(err.contains("--episodes 1000000000: use 1 to 10000"), "{err}");
    // The meta names a task whose observations and actions are other sizes.
    std::fs::write(&meta_path, original.replace("\"toy/pendulum\"", "\"gym/Reacher-v4\"")).unwrap();
    let err = stderr_of_failure(&["train", "--resume", run, "--quiet"]);
    assert!(
        err.contains("does not fit") && err.contains("observation size") && err.contains("action size"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // A batch of none, which no scenario file allows.
    let edited = original.replacen("batch: 2,", "batch: 0,", 1);
    assert_ne!(edited, original);
    std::fs::write(&meta_path, edited).unwrap();
    let err = stderr_of_failure(&["train", "--resume", run, "--quiet"]);
    assert!(
        err.contains("meta.ron") && err.contains("train.batch is 0: it must be from 1 to 4096"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_run_that_cannot_fit_in_memory_is_refused_with_the_estimate() {
    let tmp = tempfile::tempdir().unwrap();
    // 4096 sequences of 4096 steps: each within its own range, together
    // terabytes of activations.
    let path = ScenarioText::train("huge")
        .set("strategy", "Latent")
        .set("delay", "Constant(0)")
        .set(
            "train",
            "(env_steps: 10_000, prefill: 100, envs: 1, batch: 4096, seq_len: 4096, train_ratio: 16, checkpoint_every: 0)",
        )
        .out_dir(&tmp.path().join("runs"))
        .write(tmp.path(), "huge.ron");
    let err = stderr_of_failure(&["train", path.to_str().unwrap(), "--quiet"]);
    assert!(
        err.contains("the run needs at least") && err.contains("update") && err.contains("available"),
        "{err}"
    );
    assert!(!err.contains("panicked") && !err.contains("memory allocation"), "{err}");
}

/// `delaylab train FILE 2>&1 | head -n 1`: the reader goes away after one
/// line. The training goes on to its end and saves; it once died with
/// "failed printing to stderr" and no checkpoint.
#[test]
fn training_goes_on_when_its_output_goes_away() {
    use std::io::{BufRead, BufReader};
    use std::process::Command;
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tiny_train_scenario(tmp.path(), "Latent", 1);
    let (reader, writer) = std::io::pipe().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_delaylab"))
        .args(["train", scenario.to_str().unwrap()])
        .stdout(writer.try_clone().unwrap())
        .stderr(writer)
        .spawn()
        .unwrap();
    let mut first = String::new();
    let mut reader = BufReader::new(reader);
    reader.read_line(&mut first).unwrap();
    assert!(first.contains("training"), "{first}");
    drop(reader);
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}");
    let run_dir = only_run_dir(&tmp.path().join("runs/tiny"), "0000-");
    let meta = delaylab::checkpoint::read_meta(&run_dir.join("checkpoint")).unwrap();
    assert_eq!(meta.env_steps, meta.train.env_steps, "trained to its end");
}
