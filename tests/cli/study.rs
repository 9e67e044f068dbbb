//! `delaylab study`: grids of runs, skipping, resuming, child processes.

use crate::common::*;

#[test]
fn a_study_runs_skips_what_is_finished_and_reports() {
    let tmp = tempfile::tempdir().unwrap();
    let path = ScenarioText::study("s")
        .set("strategies", "[Latent, Memoryless]")
        .set("delays", "[Constant(0), Constant(2)]")
        .set("seeds", "[1]")
        .set("train", &study_train(200))
        .set("eval", "(episodes: 2, every: 100)")
        .out_dir(&tmp.path().join("runs"))
        .write(tmp.path(), "study.ron");
    let study = path.to_str().unwrap();
    let out = stdout_of(&["study", study, "--shard", "1/2", "--dry-run"]);
    assert!(out.contains("2 of 4 runs selected, 0 finished, 2 to train"), "{out}");
    let out = stdout_of(&["study", study, "--jobs", "2"]);
    assert!(out.contains("4 of 4 runs selected, 0 finished, 4 to train"), "{out}");
    assert!(out.contains("2 runs at a time, each in a process of its own"), "{out}");
    assert_eq!(out.matches("200 env steps").count(), 4, "{out}");
    let out = stdout_of(&["study", study]);
    assert!(out.contains("4 finished, 0 to train"), "{out}");
    let err = stderr_of_failure(&["study", study, "--shard", "2/2"]);
    assert!(err.contains("expected I/N"), "{err}");

    let report_dir = tmp.path().join("report");
    let out = stdout_of(&[
        "report",
        tmp.path().join("runs").to_str().unwrap(),
        "--out",
        report_dir.to_str().unwrap(),
        "--random-episodes",
        "2",
    ]);
    assert!(out.contains("| toy/pendulum | 2 | latent | full |"), "{out}");
    assert!(out.contains("4 runs"), "{out}");
    for file in [
        "report.md",
        "runs.csv",
        "curves-toy-pendulum.svg",
        "delay-toy-pendulum.svg",
    ] {
        let text = std::fs::read_to_string(report_dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(!text.is_empty());
    }
    for file in ["curves-toy-pendulum.png", "delay-toy-pendulum.png"] {
        let bytes = std::fs::read(report_dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG"), "{file}");
    }
    let markdown = std::fs::read_to_string(report_dir.join("report.md")).unwrap();
    assert!(
        markdown.contains("![curves-toy-pendulum.png](curves-toy-pendulum.png)"),
        "{markdown}"
    );
    // The paper's shape: a row per strategy, a column per delay; then
    // Extended's tests (here without Extended: against the first row, with
    // one seed each, so no test can be made).
    assert!(markdown.contains("| strategy | d = 0 | d = 2 |"), "{markdown}");
    assert!(markdown.contains("| Memoryless | "), "{markdown}");
    assert!(markdown.contains("Welch's two-sided t-test"), "{markdown}");
    assert!(markdown.contains("| Latent | - | - |"), "{markdown}");
    assert!(
        markdown.contains("Training wall time, summed over the 4 runs' own clocks: "),
        "{markdown}"
    );
    // Which build trained them: this one, all four.
    assert!(
        markdown.contains(&format!(
            "Trained by delaylab {}: 4 runs.",
            delaylab::checkpoint::build_id()
        )),
        "{markdown}"
    );
    // Each strategy in its own colour in the figures.
    let bars = std::fs::read_to_string(report_dir.join("delay-toy-pendulum.svg")).unwrap();
    for strategy in ["Memoryless", "Latent"] {
        assert!(
            bars.contains(&format!("\n{strategy}\n")),
            "{strategy} not in the legend"
        );
    }
    // The two ends of the normalised scale, as named lines in every figure:
    // the random policy (2 episodes measured) and the undelayed run (d = 0).
    for figure in ["delay-toy-pendulum.svg", "curves-toy-pendulum.svg"] {
        let svg = std::fs::read_to_string(report_dir.join(figure)).unwrap();
        for label in ["\nrandom policy (", "\nundelayed agent ("] {
            assert!(svg.contains(label), "{figure}: no {label:?} line");
        }
    }
    let err = stderr_of_failure(&["report", tmp.path().join("nothing").to_str().unwrap()]);
    assert!(err.contains("not a directory"), "{err}");

    // Evaluations at other delays (an Eval grid's eval.json) join the report.
    let memoryless = only_run_dir(&tmp.path().join("runs/s"), "0002-");
    let eval_path = tmp.path().join("other-delays.ron");
    std::fs::write(
        &eval_path,
        format!(
            "Eval(name: \"other-delays\", checkpoints: [{:?}], delays: [Constant(1), Uniform(min: 0, max: 3)], \
             eval: (episodes: 2, mode: Mean), out_dir: {:?})",
            memoryless.display().to_string(),
            tmp.path().join("runs").display().to_string()
        ),
    )
    .unwrap();
    stdout_of(&["eval", eval_path.to_str().unwrap()]);
    let out = stdout_of(&[
        "report",
        tmp.path().join("runs").to_str().unwrap(),
        "--out",
        report_dir.to_str().unwrap(),
        "--random-episodes",
        "0",
    ]);
    assert!(out.contains("4 runs, 2 evaluations"), "{out}");
    assert!(out.contains("## Evaluations at other delays"), "{out}");
    assert!(
        out.contains("| strategy | trained at | evaluated with | at d = 1 | at d = uniform 0-3 |"),
        "{out}"
    );
    // One checkpoint, 2 episodes, mean actions: no standard error.
    assert!(out.contains("| Memoryless | 0 | mean actions, 2 episodes | "), "{out}");
    assert!(out.contains("(1 x 2, no s.e.)"), "{out}");
}

/// A two-run study of tiny Latent agents on the pendulum, in `dir`.
fn two_run_study(dir: &std::path::Path, name: &str, env_steps: u64) -> std::path::PathBuf {
    ScenarioText::study(name)
        .set("strategies", "[Latent]")
        .set("delays", "[Constant(2)]")
        .set("seeds", "[1, 2]")
        .set("train", &study_train(env_steps))
        .set("eval", "(episodes: 2, every: 100)")
        .out_dir(&dir.join(name))
        .write(dir, &format!("{name}.ron"))
}

/// One environment, `env_steps` steps.
fn study_train(env_steps: u64) -> String {
    format!(
        "(env_steps: {env_steps}, prefill: 100, envs: 1, batch: 2, seq_len: 8, train_ratio: 16, checkpoint_every: 0)"
    )
}

/// A run's metrics.csv without the columns that measure time.
fn metrics_without_timing(run_dir: &std::path::Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(run_dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let timing = ["wall_seconds", "env_steps_per_second", "updates_per_second"];
    let keep: Vec<usize> = (0..header.len()).filter(|&i| !timing.contains(&header[i])).collect();
    lines
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            keep.iter().map(|&i| cells[i].to_string()).collect()
        })
        .collect()
}

#[test]
fn a_run_trained_beside_another_is_the_run_trained_alone() {
    // burn's random stream is per process: runs trained at once must each
    // have their own, or they interleave their draws.
    let tmp = tempfile::tempdir().unwrap();
    let together = two_run_study(tmp.path(), "together", 200);
    let out = stdout_of_command(
        delaylab()
            .args(["study", together.to_str().unwrap(), "--jobs", "2", "--no-replay"])
            .env("RAYON_NUM_THREADS", "1"),
    );
    assert!(
        out.contains("2 runs at a time, each in a process of its own with RAYON_NUM_THREADS threads"),
        "{out}"
    );
    assert_eq!(out.matches("200 env steps").count(), 2, "{out}");

    let alone = two_run_study(tmp.path(), "alone", 200);
    stdout_of_command(
        delaylab()
            .args(["study", alone.to_str().unwrap(), "--run-index", "1", "--no-replay"])
            .env("RAYON_NUM_THREADS", "1"),
    );

    let beside = metrics_without_timing(&only_run_dir(&tmp.path().join("together"), "0001-"));
    let single = metrics_without_timing(&only_run_dir(&tmp.path().join("alone"), "0001-"));
    // The last row holds the losses of 100 updates: every draw shows in it.
    assert_eq!(beside.last().map(|row| row[1].as_str()), Some("100"), "{beside:?}");
    assert_eq!(beside, single);
}

#[test]
fn a_study_child_stops_with_a_checkpoint_when_its_input_closes() {
    let tmp = tempfile::tempdir().unwrap();
    // Evaluations far apart: the child's first steps are random and fast,
    // and on a loaded machine it may reach step 100 before it notices that
    // its input has closed.
    let study = ScenarioText::study("long")
        .set("strategies", "[Latent]")
        .set("delays", "[Constant(2)]")
        .set("seeds", "[1, 2]")
        .set("train", &study_train(1_000_000))
        .set("eval", "(episodes: 2, every: 500000)")
        .out_dir(&tmp.path().join("long"))
        .write(tmp.path(), "long.ron");
    let study = study.to_str().unwrap();
    // An empty standard input closes at once, as the parent's does on Ctrl-C.
    let out = stdout_of_command(
        delaylab()
            .args(["study", study, "--run-index", "0", "--child", "--no-replay"])
            .write_stdin(""),
    );
    assert_eq!(out.lines().last(), Some("stopped"), "{out}");
    assert!(
        out.lines().all(|l| l.starts_with("progress ") || l == "stopped"),
        "{out}"
    );
    let listing = stdout_of(&["study", study, "--dry-run"]);
    assert!(listing.contains("resume at step"), "{listing}");
    let err = stderr_of_failure(&["study", study, "--child"]);
    assert!(err.contains("--run-index"), "{err}");
}

#[test]
fn two_studies_on_one_folder_train_each_run_once() {
    let tmp = tempfile::tempdir().unwrap();
    let path = ScenarioText::study("shared")
        .set("strategies", "[Latent]")
        .set("delays", "[Constant(0), Constant(2)]")
        .set("seeds", "[1, 2]")
        .set("train", &study_train(200))
        .set("eval", "(episodes: 2, every: 100)")
        .out_dir(&tmp.path().join("runs"))
        .write(tmp.path(), "shared.ron");
    let start = || {
        std::process::Command::new(assert_cmd::cargo::cargo_bin("delaylab"))
            .args(["study", path.to_str().unwrap(), "--jobs", "2"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (first, second) = (start(), start());
    let outputs: Vec<String> = [first, second]
        .into_iter()
        .map(|child| {
            let out = child.wait_with_output().unwrap();
            let text = String::from_utf8_lossy(&out.stdout).into_owned();
            assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
            text
        })
        .collect();
    let both = outputs.join("\n");
    for index in 0..4 {
        let trained = both
            .lines()
            .filter(|l| l.starts_with(&format!("run {index}: 200 env steps")))
            .count();
        assert_eq!(trained, 1, "run {index} trained once:\n{both}");
    }
    // Each run's log is one session from step 0, with no torn or repeated row.
    for index in 0..4 {
        let run_dir = only_run_dir(&tmp.path().join("runs/shared"), &format!("{index:04}-"));
        let rows = metrics_without_timing(&run_dir);
        let steps: Vec<u64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
        assert!(steps.windows(2).all(|w| w[0] < w[1]), "run {index}: {steps:?}");
        let meta = delaylab::checkpoint::read_meta(&run_dir.join("checkpoint")).unwrap();
        assert_eq!(meta.env_steps, 200);
    }
}

#[test]
fn a_study_edited_after_training_says_what_changed_and_counts_nothing_unless_told() {
    let tmp = tempfile::tempdir().unwrap();
    let path = two_run_study(tmp.path(), "edited", 200);
    let study = path.to_str().unwrap();
    stdout_of(&["study", study]);
    assert!(stdout_of(&["study", study]).contains("2 finished, 0 to train"));
    // A longer budget and a wider model than the checkpoints were trained with.
    let text = std::fs::read_to_string(&path).unwrap();
    let edited = text
        .replace("env_steps: 200", "env_steps: 300")
        .replace("deter: 32", "deter: 64");
    assert_ne!(edited, text);
    std::fs::write(&path, edited).unwrap();
    let out = stdout_of(&["study", study, "--dry-run"]);
    assert!(out.contains("0 finished, 0 to train, 2 changed since trained"), "{out}");
    assert!(
        out.contains("model.deter: 32 -> 64") && out.contains("train.env_steps: 200 -> 300"),
        "{out}"
    );
    let err = stderr_of_failure(&["study", study]);
    assert!(
        err.contains("2 runs were trained with other settings") && err.contains("--accept-changed"),
        "{err}"
    );
    let out = stdout_of(&["study", study, "--accept-changed"]);
    assert!(out.contains("2 finished, 0 to train"), "{out}");
}

/// Two SAC runs too long to finish, under `dir/runs`.
fn endless_study(dir: &std::path::Path) -> std::path::PathBuf {
    ScenarioText::study("endless")
        .set("strategies", "[Sac]")
        .set("delays", "[Constant(0)]")
        .set("seeds", "[1, 2]")
        .set("baseline", SMALL_SAC)
        .set("train", ENDLESS_TRAIN)
        .out_dir(&dir.join("runs"))
        .write(dir, "endless.ron")
}

/// Both runs of [`endless_study`] saved a checkpoint where they stopped.
fn both_runs_saved(dir: &std::path::Path) {
    for index in 0..2 {
        let run_dir = only_run_dir(&dir.join("runs/endless"), &format!("{index:04}-"));
        let meta = delaylab::checkpoint::read_meta(&run_dir.join("checkpoint")).unwrap();
        assert!(meta.env_steps > 0, "run {index} saved where it stopped");
    }
}

#[test]
fn sigterm_to_a_parallel_study_saves_every_running_run() {
    let tmp = tempfile::tempdir().unwrap();
    let path = endless_study(tmp.path());
    let (status, out, err) = signalled(&["study", path.to_str().unwrap(), "--jobs", "2"], 6, libc::SIGTERM);
    assert!(status.success(), "{status}: {out}\n{err}");
    assert!(out.contains("stopped; rerun the same command to continue"), "{out}");
    both_runs_saved(tmp.path());
}

/// Ctrl-C at a terminal reaches the study and its run processes at once
/// (and the study closes the runs' input too): each run must still save
/// where it stopped, and none may count as failed.
#[test]
fn ctrl_c_to_a_parallel_study_saves_every_running_run() {
    let tmp = tempfile::tempdir().unwrap();
    let path = endless_study(tmp.path());
    let (status, out, err) = signalled_group(&["study", path.to_str().unwrap(), "--jobs", "2"], 6, libc::SIGINT);
    assert!(status.success(), "{status}: {out}\n{err}");
    assert!(!err.contains("failed"), "{err}");
    both_runs_saved(tmp.path());
}

/// A rebuild in the middle of a study replaces the binary's file: the runs
/// it starts afterwards must still start (from the running build), not
/// fail one after another.
#[cfg(target_os = "linux")]
#[test]
fn a_study_goes_on_when_its_binary_file_is_replaced() {
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("delaylab-copy");
    std::fs::copy(assert_cmd::cargo::cargo_bin("delaylab"), &copy).unwrap();
    let path = ScenarioText::study("swap")
        .set("strategies", "[Latent]")
        .set("delays", "[Constant(2)]")
        .set("seeds", "[1, 2, 3, 4]")
        .set("train", &study_train(200))
        .set("eval", "(episodes: 2, every: 100)")
        .out_dir(&tmp.path().join("runs"))
        .write(tmp.path(), "swap.ron");
    let child = std::process::Command::new(&copy)
        .args(["study", path.to_str().unwrap(), "--jobs", "2"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The first two runs have started; the next two start after this.
    std::thread::sleep(std::time::Duration::from_millis(500));
    std::fs::remove_file(&copy).unwrap();
    let output = child.wait_with_output().unwrap();
    let (out, err) = (
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr),
    );
    assert!(output.status.success(), "{out}\n{err}");
    assert_eq!(out.matches("200 env steps").count(), 4, "{out}");
}

#[test]
fn a_job_array_task_trains_the_run_its_index_names() {
    let tmp = tempfile::tempdir().unwrap();
    let path = two_run_study(tmp.path(), "array", 200);
    let study = path.to_str().unwrap();
    let with = |name: &str, value: &str, args: &[&str]| {
        let mut command = delaylab();
        command
            .env_remove("SLURM_ARRAY_TASK_ID")
            .env_remove("JOB_COMPLETION_INDEX");
        command.env_remove("AWS_BATCH_JOB_ARRAY_INDEX").env(name, value);
        command.args(["study", study, "--from-array"]).args(args);
        command
    };
    let out = stdout_of_command(&mut with("SLURM_ARRAY_TASK_ID", "1", &["--dry-run"]));
    assert!(out.contains("1 of 2 runs selected") && out.contains("0001-"), "{out}");
    let out = stdout_of_command(&mut with("JOB_COMPLETION_INDEX", "0", &[]));
    assert!(out.contains("run 0: 200 env steps"), "{out}");
    for (name, value, part) in [
        (
            "AWS_BATCH_JOB_ARRAY_INDEX",
            "2",
            "AWS_BATCH_JOB_ARRAY_INDEX=2, but the study has 2 runs (0 to 1)",
        ),
        (
            "SLURM_ARRAY_TASK_ID",
            "one",
            "SLURM_ARRAY_TASK_ID=\"one\" is not a run index",
        ),
    ] {
        let output = with(name, value, &[]).output().unwrap();
        let err = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success() && err.contains(part), "{err}");
    }
    let output = with("UNRELATED", "0", &[]).output().unwrap();
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains("none of SLURM_ARRAY_TASK_ID"), "{err}");

    // --status from the folders alone: one finished, one not started.
    let out = stdout_of(&["study", study, "--status"]);
    assert!(out.contains("finished") && out.contains("not started"), "{out}");
    assert!(out.contains("array: 2 runs: 1 finished, 1 not started"), "{out}");
    let lines = jsonl(&stdout_of(&["study", study, "--status", "--format", "json"]));
    assert_eq!(lines.len(), 2);
    assert_eq!(
        (lines[0]["index"].as_u64(), lines[0]["state"].as_str()),
        (Some(0), Some("finished"))
    );
    assert_eq!(lines[0]["steps"].as_u64(), Some(200));
    assert_eq!(lines[1]["state"].as_str(), Some("not started"));
    // A run that failed says why; one being trained says by whom.
    let run_dir = std::path::PathBuf::from(lines[1]["dir"].as_str().unwrap());
    std::fs::create_dir_all(&run_dir).unwrap();
    std::fs::write(run_dir.join("failed.txt"), "training stopped: the loss is NaN\n").unwrap();
    let out = stdout_of(&["study", study, "--status"]);
    assert!(out.contains("failed") && out.contains("the loss is NaN"), "{out}");
    let held = delaylab::train::lock::RunLock::acquire(&run_dir).unwrap();
    let out = stdout_of(&["study", study, "--status"]);
    assert!(
        out.contains("running") && out.contains(&format!("process {}", std::process::id())),
        "{out}"
    );
    drop(held);
}

#[test]
fn sbatch_prints_a_job_array_script_that_bash_accepts() {
    let tmp = tempfile::tempdir().unwrap();
    let path = two_run_study(tmp.path(), "cluster", 200);
    let study = path.to_str().unwrap();
    let script = stdout_of(&[
        "study",
        study,
        "--sbatch",
        "--cpus",
        "4",
        "--mem",
        "4G",
        "--time",
        "02:00:00",
        "--partition",
        "cpu",
        "--max-parallel",
        "1",
    ]);
    for part in [
        "#SBATCH --array=0-1%1",
        "#SBATCH --cpus-per-task=4",
        "#SBATCH --mem=4G",
        "#SBATCH --time=02:00:00",
        "#SBATCH --partition=cpu",
        "/cluster/slurm/%A_%a.out",
        "--from-array --device flex",
        "RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"",
    ] {
        assert!(script.contains(part), "`{part}` missing from:\n{script}");
    }
    assert!(
        tmp.path().join("cluster/cluster/slurm").is_dir(),
        "the log folder is made"
    );
    let file = tmp.path().join("job.sh");
    std::fs::write(&file, &script).unwrap();
    let syntax = std::process::Command::new("bash")
        .arg("-n")
        .arg(&file)
        .output()
        .unwrap();
    assert!(syntax.status.success(), "{}", String::from_utf8_lossy(&syntax.stderr));
    let err = stderr_of_failure(&["study", study, "--sbatch", "--max-parallel", "0"]);
    assert!(err.contains("--max-parallel must be at least 1"), "{err}");
    // A line break would end the directive and run the rest as a command.
    let err = stderr_of_failure(&["study", study, "--sbatch", "--partition", "gpu\nrm -rf ~"]);
    assert!(err.contains("--partition") && err.contains("line break"), "{err}");
}

#[test]
fn kubernetes_prints_an_indexed_job_one_completion_per_run() {
    let tmp = tempfile::tempdir().unwrap();
    let path = two_run_study(tmp.path(), "pods", 200);
    let manifest = stdout_of(&[
        "study",
        path.to_str().unwrap(),
        "--kubernetes",
        "registry.example/delaylab:0.1",
        "--cpus",
        "3",
        "--mem",
        "6G",
        "--gpus",
        "1",
    ]);
    for part in [
        "kind: Job",
        "completionMode: Indexed",
        "completions: 2",
        "parallelism: 2",
        "image: \"registry.example/delaylab:0.1\"",
        "command: [\"delaylab\", \"study\"",
        "\"--from-array\"",
        "cpu: \"3\"",
        "memory: \"6Gi\"",
        "nvidia.com/gpu: 1",
    ] {
        assert!(manifest.contains(part), "`{part}` missing from:\n{manifest}");
    }
    // Two spaces per level throughout (YAML has no tabs).
    assert!(!manifest.contains('\t'));
}

/// Copies the folder `from` to `to`, recursively.
fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let target = to.join(path.file_name().unwrap());
        if path.is_dir() {
            copy_dir(&path, &target);
        } else {
            std::fs::copy(&path, &target).unwrap();
        }
    }
}

#[test]
fn a_report_over_runs_gathered_from_two_machines_is_the_report_over_one() {
    let tmp = tempfile::tempdir().unwrap();
    let path = two_run_study(tmp.path(), "spread", 200);
    stdout_of(&["study", path.to_str().unwrap()]);
    let study_dir = tmp.path().join("spread/spread");
    for (index, machine) in [(0, "a"), (1, "b")] {
        let run = only_run_dir(&study_dir, &format!("{index:04}-"));
        copy_dir(
            &run,
            &tmp.path().join(machine).join("spread").join(run.file_name().unwrap()),
        );
    }
    let report = |dirs: &[&std::path::Path], out: &str| {
        let out_dir = tmp.path().join(out);
        let mut args: Vec<String> = vec!["report".into()];
        args.extend(dirs.iter().map(|d| d.display().to_string()));
        args.extend([
            "--out".into(),
            out_dir.display().to_string(),
            "--random-episodes".into(),
            "2".into(),
        ]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        stdout_of(&args);
        // Every file the report wrote, byte for byte (runs.csv names the
        // run folders, which differ between the two).
        let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&out_dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.file_name().unwrap() != "runs.csv")
            .map(|p| {
                (
                    p.file_name().unwrap().to_string_lossy().to_string(),
                    std::fs::read(&p).unwrap(),
                )
            })
            .collect();
        files.sort();
        files
    };
    let one = report(&[&study_dir], "one");
    let two = report(&[&tmp.path().join("a"), &tmp.path().join("b")], "two");
    let names: Vec<&str> = one.iter().map(|f| f.0.as_str()).collect();
    assert!(
        names.contains(&"report.md") && names.iter().any(|n| n.ends_with(".png")),
        "{names:?}"
    );
    assert_eq!(one, two);
}
