//! The `delaylab` binary on valid and invalid input.

use std::io::Write;

use assert_cmd::Command;
use serde_json::Value;

fn delaylab() -> Command {
    Command::cargo_bin("delaylab").unwrap()
}

fn stdout_of(args: &[&str]) -> String {
    stdout_of_command(delaylab().args(args))
}

/// Runs `command` (delaylab with its arguments, environment, input) and
/// expects success; returns stdout.
fn stdout_of_command(command: &mut Command) -> String {
    let output = command.output().unwrap();
    assert!(
        output.status.success(),
        "{command:?} failed: {}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).unwrap()
}

/// Runs and expects failure; returns stderr.
fn stderr_of_failure(args: &[&str]) -> String {
    let output = delaylab().args(args).output().unwrap();
    assert!(!output.status.success(), "delaylab {args:?} should have failed");
    let stderr = String::from_utf8(output.stderr).unwrap();
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

fn temp_file(content: &str) -> tempfile::NamedTempFile {
    let mut f = tempfile::NamedTempFile::new().unwrap();
    f.write_all(content.as_bytes()).unwrap();
    f
}

fn jsonl(text: &str) -> Vec<Value> {
    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn help_and_version() {
    let help = stdout_of(&["--help"]);
    assert!(help.contains("env"), "{help}");
    let version = stdout_of(&["--version"]);
    assert_eq!(version.trim(), format!("delaylab {}", env!("CARGO_PKG_VERSION")));
    assert!(stdout_of(&["env", "rollout", "--help"]).contains("--init-state"));
}

#[test]
fn env_list_shows_every_task() {
    let table = stdout_of(&["env", "list"]);
    for task in delaylab::env::task_names() {
        assert!(table.contains(task), "{task} missing:\n{table}");
    }
    assert!(table.contains("[-0.4, 0.4]"), "HumanoidStandup's bounds:\n{table}");
    let rows: Vec<Value> = serde_json::from_str(&stdout_of(&["env", "list", "--format", "json"])).unwrap();
    let cheetah = rows.iter().find(|r| r["task"] == "gym/HalfCheetah-v4").unwrap();
    assert_eq!(cheetah["obs_dim"], 17);
    assert_eq!(cheetah["action_dim"], 6);
    assert_eq!(cheetah["episode_limit"], 1000);
    assert_eq!(cheetah["dt"], 0.05);
}

#[test]
fn rollout_jsonl_has_the_documented_shape() {
    let text = stdout_of(&[
        "env",
        "rollout",
        "--task",
        "gym/HalfCheetah-v4",
        "--random",
        "3",
        "--format",
        "jsonl",
    ]);
    let lines = jsonl(&text);
    assert_eq!(lines.len(), 4);
    assert_eq!(lines[0].as_object().unwrap().len(), 2);
    assert_eq!(lines[0]["obs"].as_array().unwrap().len(), 17);
    // Keys in the documented order.
    let key_order = |line: &str, keys: &[&str]| {
        let at: Vec<usize> = keys.iter().map(|k| line.find(&format!("\"{k}\":")).unwrap()).collect();
        at.windows(2).all(|w| w[0] < w[1])
    };
    let raw: Vec<&str> = text.lines().collect();
    assert!(raw[0].starts_with("{\"t\":0,\"obs\":["), "{}", raw[0]);
    for (k, line) in lines.iter().enumerate().skip(1) {
        assert_eq!(line.as_object().unwrap().len(), 5);
        assert!(
            key_order(raw[k], &["t", "obs", "reward", "terminated", "truncated"]),
            "{}",
            raw[k]
        );
        assert_eq!(line["t"], k);
    }
}

#[test]
fn the_same_seed_gives_the_same_rollout() {
    let args = [
        "env",
        "rollout",
        "--task",
        "toy/pendulum",
        "--random",
        "20",
        "--format",
        "jsonl",
        "--seed",
        "4",
    ];
    assert_eq!(stdout_of(&args), stdout_of(&args));
    let mut other = args;
    other[9] = "5";
    assert_ne!(stdout_of(&args), stdout_of(&other));
}

#[test]
fn init_state_and_actions_files_drive_a_rollout() {
    let state = temp_file(r#"{"qpos": [0.1, 0.2], "qvel": [0.0, 0.5]}"#);
    let actions = temp_file("[0.5]\n[-0.5]\n\n[2.0]\n");
    let lines = jsonl(&stdout_of(&[
        "env",
        "rollout",
        "--task",
        "dmc/cartpole-balance",
        "--init-state",
        state.path().to_str().unwrap(),
        "--actions",
        actions.path().to_str().unwrap(),
        "--format",
        "jsonl",
    ]));
    assert_eq!(lines.len(), 4);
    // cartpole's observation: cart position, cos and sin of the pole angle, velocities.
    let obs0: Vec<f64> = lines[0]["obs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!((obs0[0] - 0.1).abs() < 1e-12, "{obs0:?}");
    assert!((obs0[1] - 0.2f64.cos()).abs() < 1e-12, "{obs0:?}");
    assert!((obs0[4] - 0.5).abs() < 1e-12, "{obs0:?}");
}

#[test]
fn action_repeat_shortens_the_episode() {
    let lines = jsonl(&stdout_of(&[
        "env",
        "rollout",
        "--task",
        "toy/pendulum",
        "--action-repeat",
        "4",
        "--format",
        "jsonl",
    ]));
    assert_eq!(lines.len(), 1 + 50);
    assert_eq!(lines.last().unwrap()["truncated"], true);
}

#[test]
fn an_episode_stops_at_its_end_unless_asked_to_go_on() {
    let run = |extra: &[&str]| {
        let mut args = vec![
            "env",
            "rollout",
            "--task",
            "gym/Reacher-v4",
            "--random",
            "60",
            "--format",
            "jsonl",
        ];
        args.extend_from_slice(extra);
        jsonl(&stdout_of(&args))
    };
    let stopped = run(&[]);
    assert_eq!(stopped.len(), 51);
    assert_eq!(stopped[50]["truncated"], true);
    let past = run(&["--past-end"]);
    assert_eq!(past.len(), 61);
    assert_eq!(past[60]["truncated"], true);
}

#[test]
fn unknown_task_lists_the_known_ones() {
    let err = stderr_of_failure(&["env", "rollout", "--task", "gym/HalfCheetah-v9"]);
    assert!(err.contains("unknown task `gym/HalfCheetah-v9`"), "{err}");
    assert!(
        err.contains("gym/HalfCheetah-v4") && err.contains("toy/pendulum"),
        "{err}"
    );
}

#[test]
fn bad_actions_files_name_the_line() {
    let wrong_length = temp_file("[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]\n[0.1, 0.2]\n");
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "gym/HalfCheetah-v4",
        "--actions",
        wrong_length.path().to_str().unwrap(),
    ]);
    assert!(err.contains(":2: action has 2 components, the task expects 6"), "{err}");

    let nan = temp_file("[NaN, 0]\n");
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "gym/Reacher-v4",
        "--actions",
        nan.path().to_str().unwrap(),
    ]);
    assert!(err.contains(":1:") && err.contains("must be finite"), "{err}");

    let garbage = temp_file("[0.1, 0.2]\n{\"a\": 1}\n");
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "gym/Reacher-v4",
        "--actions",
        garbage.path().to_str().unwrap(),
    ]);
    assert!(
        err.contains(":2:1:") && err.contains("expected a JSON array of 2 numbers"),
        "{err}"
    );

    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "gym/Reacher-v4",
        "--actions",
        "/nonexistent/actions.jsonl",
    ]);
    assert!(err.contains("/nonexistent/actions.jsonl: cannot read"), "{err}");
}

#[test]
fn bad_initial_states_say_what_is_wrong() {
    let short = temp_file(r#"{"qpos": [0.1], "qvel": [0.0, 0.5]}"#);
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "dmc/cartpole-balance",
        "--init-state",
        short.path().to_str().unwrap(),
    ]);
    assert!(
        err.contains("qpos") && err.contains("1 values") && err.contains("expects 2"),
        "{err}"
    );

    let typo = temp_file("{\"qpos\": [0.1, 0],\n \"qvel\": [0.0, 0.5], \"qacc\": []}");
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "dmc/cartpole-balance",
        "--init-state",
        typo.path().to_str().unwrap(),
    ]);
    assert!(err.contains(":2:") && err.contains("unknown field `qacc`"), "{err}");

    let state = temp_file(r#"{"qpos": [0.1], "qvel": [0.0]}"#);
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "toy/pendulum",
        "--init-state",
        state.path().to_str().unwrap(),
    ]);
    assert!(err.contains("no physics state"), "{err}");
}

#[test]
fn bad_flags_are_refused_without_a_panic() {
    let err = stderr_of_failure(&["env", "rollout", "--task", "toy/pendulum", "--action-repeat", "0"]);
    assert!(err.contains("--action-repeat") && err.contains("at least 1"), "{err}");
    let err = stderr_of_failure(&["env", "rollout", "--task", "toy/hardness-mdp", "--param", "delta=0.9"]);
    assert!(err.contains("0 <= delta <= 0.5"), "{err}");
    let err = stderr_of_failure(&["env", "rollout", "--task", "toy/hardness-mdp", "--param", "delta"]);
    assert!(err.contains("NAME=VALUE"), "{err}");
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "toy/pendulum",
        "--random",
        "3",
        "--actions",
        "x",
    ]);
    assert!(err.contains("cannot be used with"), "{err}");
}

#[test]
fn out_of_bound_actions_are_passed_on_as_the_references_do() {
    // HalfCheetah's control cost uses the raw action, while MuJoCo clamps
    // the control it applies: twice the bound costs four times as much.
    let at_bound = temp_file(&format!("{:?}\n", [1.0; 6]));
    let beyond = temp_file(&format!("{:?}\n", [2.0; 6]));
    let reward = |file: &tempfile::NamedTempFile| {
        let lines = jsonl(&stdout_of(&[
            "env",
            "rollout",
            "--task",
            "gym/HalfCheetah-v4",
            "--actions",
            file.path().to_str().unwrap(),
            "--format",
            "jsonl",
        ]));
        (lines[1]["reward"].as_f64().unwrap(), lines[1]["obs"].clone())
    };
    let (r1, obs1) = reward(&at_bound);
    let (r2, obs2) = reward(&beyond);
    assert_eq!(obs1, obs2, "the physics sees the clamped control");
    assert!(((r1 - r2) - (0.1 * 6.0 * (4.0 - 1.0))).abs() < 1e-9, "{r1} {r2}");
}

#[test]
fn demo_runs_every_task() {
    let out = stdout_of(&["env", "demo"]);
    for task in delaylab::env::task_names() {
        assert!(out.contains(task), "{task}:\n{out}");
    }
}

#[test]
fn bench_env_prints_ratios() {
    let out = stdout_of(&["bench", "env", "gym/Swimmer-v4", "--steps", "200", "--rounds", "1"]);
    assert!(out.contains("gym/Swimmer-v4") && out.contains("ratio"), "{out}");
    let err = stderr_of_failure(&["bench", "env", "toy/pendulum", "--steps", "10"]);
    assert!(err.contains("not a MuJoCo task"), "{err}");
}

#[test]
fn delayed_rollouts_show_what_the_agent_sees_beside_the_truth() {
    let lines = jsonl(&stdout_of(&[
        "env",
        "rollout",
        "--task",
        "gym/Reacher-v4",
        "--delay",
        "3",
        "--format",
        "jsonl",
    ]));
    // The end reaches the agent 3 steps late: 50 + 3 steps, plus the reset line.
    assert_eq!(lines.len(), 1 + 53);
    assert_eq!(lines.last().unwrap()["truncated"], true);
    for (t, line) in lines.iter().enumerate() {
        let obs_time = line["obs_time"].as_u64().unwrap() as usize;
        assert_eq!(obs_time, t.saturating_sub(3).min(50));
        assert_eq!(line["is_new"], t == 0 || t > 3);
        assert_eq!(line["pending"].as_array().unwrap().len(), t - obs_time);
        // What the agent sees at t is the truth at obs_time.
        assert_eq!(line["obs"], lines[obs_time.min(50)]["true_obs"], "t = {t}");
    }
    let total: f64 = lines.iter().skip(1).map(|l| l["reward"].as_f64().unwrap()).sum();
    let plain = jsonl(&stdout_of(&[
        "env",
        "rollout",
        "--task",
        "gym/Reacher-v4",
        "--delay",
        "0",
        "--format",
        "jsonl",
    ]));
    assert_eq!(plain.len(), 51);
    assert!(total.is_finite());

    let table = stdout_of(&[
        "env",
        "rollout",
        "--task",
        "gym/Reacher-v4",
        "--delay",
        "2",
        "--random",
        "4",
    ]);
    assert!(
        table.contains("agent sees") && table.contains("truth") && table.contains("rand"),
        "{table}"
    );
}

#[test]
fn random_delays_and_masks_from_the_command_line() {
    let lines = jsonl(&stdout_of(&[
        "env",
        "rollout",
        "--task",
        "gym/HalfCheetah-v4",
        "--delay-dist",
        "uniform:1-4",
        "--mask-velocities",
        "0.5",
        "--random",
        "30",
        "--format",
        "jsonl",
    ]));
    assert_eq!(lines[0]["obs"].as_array().unwrap().len(), 17 - 5);
    let mut last = 0;
    for line in &lines {
        let k = line["obs_time"].as_u64().unwrap();
        assert!(k >= last);
        last = k;
    }
    let hist = temp_file("# delay count\n2 3\n5, 1\n");
    let out = stdout_of(&[
        "env",
        "rollout",
        "--task",
        "toy/pendulum",
        "--delay-dist",
        &format!("hist:{}", hist.path().display()),
        "--random",
        "5",
        "--format",
        "jsonl",
    ]);
    assert_eq!(out.lines().count(), 6);

    let bad = temp_file("2 3\n5 lots\n");
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "toy/pendulum",
        "--delay-dist",
        &format!("hist:{}", bad.path().display()),
    ]);
    assert!(err.contains(":2: `lots` is not a count"), "{err}");
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "toy/pendulum",
        "--delay-dist",
        "uniform:5-2",
    ]);
    assert!(err.contains("empty"), "{err}");
    let err = stderr_of_failure(&["env", "rollout", "--task", "toy/pendulum", "--delay-dist", "sometimes"]);
    assert!(err.contains("uniform:MIN-MAX"), "{err}");
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "toy/hardness-mdp",
        "--mask-velocities",
        "0.5",
    ]);
    assert!(
        err.contains("does not say which of its observation components are velocities"),
        "{err}"
    );
    let err = stderr_of_failure(&["env", "rollout", "--task", "toy/pendulum", "--delay", "5000"]);
    assert!(err.contains("at most 1000"), "{err}");
    let err = stderr_of_failure(&["env", "rollout", "--task", "toy/pendulum", "--delay", "2", "--past-end"]);
    assert!(err.contains("cannot be used with"), "{err}");
}

#[test]
fn bench_delay_prints_the_added_cost() {
    let out = stdout_of(&["bench", "delay", "--steps", "1000", "--rounds", "1", "--delays", "0,5"]);
    assert!(out.contains("added ns") && out.lines().count() == 3, "{out}");
}

#[test]
fn bench_update_times_each_split_of_the_update() {
    let out = stdout_of(&[
        "bench",
        "update",
        "--presets",
        "tiny",
        "--devices",
        "flex",
        "--batch",
        "4",
        "--seq-len",
        "4",
        "--horizon",
        "2",
        "--updates",
        "1",
        "--parts",
        "1,2",
    ]);
    let rows: Vec<Vec<&str>> = out.lines().skip(1).map(|l| l.split_whitespace().collect()).collect();
    assert_eq!(rows.len(), 2, "{out}");
    // model, device, shape, starts, parts, ...
    assert_eq!((rows[0][4], rows[1][4]), ("1", "2"), "{out}");
    let err = stderr_of_failure(&["bench", "update", "--presets", "tiny", "--parts", "0"]);
    assert!(err.contains("--parts"), "{err}");
}

#[test]
fn a_delayed_rollout_starts_from_the_given_state() {
    let state = temp_file(r#"{"qpos": [0.1, 0.2], "qvel": [0.0, 0.5]}"#);
    let lines = jsonl(&stdout_of(&[
        "env",
        "rollout",
        "--task",
        "dmc/cartpole-balance",
        "--delay",
        "2",
        "--random",
        "3",
        "--init-state",
        state.path().to_str().unwrap(),
        "--format",
        "jsonl",
    ]));
    let obs0 = lines[0]["obs"].as_array().unwrap();
    assert!((obs0[0].as_f64().unwrap() - 0.1).abs() < 1e-12);
    // The agent still sees o_0 at t = 2.
    assert_eq!(lines[2]["obs"], lines[0]["obs"]);
    let short = temp_file(r#"{"qpos": [0.1], "qvel": [0.0, 0.5]}"#);
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "dmc/cartpole-balance",
        "--delay",
        "2",
        "--init-state",
        short.path().to_str().unwrap(),
    ]);
    assert!(
        err.contains("cannot use this initial state") && err.contains("expects 2"),
        "{err}"
    );
}

/// A training scenario small enough to run in seconds, writing into `dir`.
fn tiny_train_scenario(dir: &std::path::Path, strategy: &str, delay: usize) -> std::path::PathBuf {
    let path = dir.join("tiny.ron");
    std::fs::write(
        &path,
        format!(
            "Train(name: \"tiny\", task: \"toy/pendulum\", strategy: {strategy}, delay: Constant({delay}), seed: 2,\n\
             model: (preset: \"tiny\", deter: 32, units: 32, layers: 1, stoch: 4, classes: 4, encoder_units: 16,\n\
                     encoder_layers: 1, horizon: 4, imagination_starts: 16),\n\
             train: (env_steps: 300, prefill: 100, envs: 2, batch: 2, seq_len: 8, train_ratio: 16, checkpoint_every: 0),\n\
             eval: (episodes: 2, every: 0), out_dir: {:?})\n",
            dir.join("runs").display().to_string()
        ),
    )
    .unwrap();
    path
}

#[test]
fn train_then_evaluate_a_checkpoint_at_other_delays_and_strategies() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tiny_train_scenario(tmp.path(), "Extended", 2);
    let path = scenario.to_str().unwrap();
    let out = stdout_of(&["train", path, "--quiet"]);
    assert!(out.contains("finished: 300 env steps"), "{out}");
    assert!(out.contains("evaluation return"), "{out}");
    let run_dir = std::fs::read_dir(tmp.path().join("runs/tiny"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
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
fn a_study_runs_skips_what_is_finished_and_reports() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("study.ron");
    std::fs::write(
        &path,
        format!(
            "Study(name: \"s\", tasks: [\"toy/pendulum\"], strategies: [Latent, Memoryless], delays: [Constant(0), Constant(2)],\n\
             seeds: [1],\n\
             model: (preset: \"tiny\", deter: 32, units: 32, layers: 1, stoch: 4, classes: 4, encoder_units: 16,\n\
                     encoder_layers: 1, horizon: 4, imagination_starts: 16),\n\
             train: (env_steps: 200, prefill: 100, envs: 1, batch: 2, seq_len: 8, train_ratio: 16, checkpoint_every: 0),\n\
             eval: (episodes: 2, every: 100), out_dir: {:?})\n",
            tmp.path().join("runs").display().to_string()
        ),
    )
    .unwrap();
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
    let err = stderr_of_failure(&["report", tmp.path().join("nothing").to_str().unwrap()]);
    assert!(err.contains("not a directory"), "{err}");
}

/// A two-run study of tiny Latent agents on the pendulum, in `dir`.
fn two_run_study(dir: &std::path::Path, name: &str, env_steps: u64) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.ron"));
    std::fs::write(
        &path,
        format!(
            "Study(name: {name:?}, tasks: [\"toy/pendulum\"], strategies: [Latent], delays: [Constant(2)], seeds: [1, 2],\n\
             model: (preset: \"tiny\", deter: 32, units: 32, layers: 1, stoch: 4, classes: 4, encoder_units: 16,\n\
                     encoder_layers: 1, horizon: 4, imagination_starts: 16),\n\
             train: (env_steps: {env_steps}, prefill: 100, envs: 1, batch: 2, seq_len: 8, train_ratio: 16, checkpoint_every: 0),\n\
             eval: (episodes: 2, every: 100), out_dir: {:?})\n",
            dir.join(name).display().to_string()
        ),
    )
    .unwrap();
    path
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

/// The one run directory under `dir` (at any depth) whose name starts with
/// `index_prefix`.
fn only_run_dir(dir: &std::path::Path, index_prefix: &str) -> std::path::PathBuf {
    let mut found = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(dir) = todo.pop() {
        for path in std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()) {
            if path.is_dir() {
                if path.file_name().unwrap().to_string_lossy().starts_with(index_prefix) {
                    found.push(path);
                } else {
                    todo.push(path);
                }
            }
        }
    }
    assert_eq!(found.len(), 1, "{found:?}");
    found.pop().unwrap()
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
    let study = two_run_study(tmp.path(), "long", 1_000_000);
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

fn repl_script(script: &str) -> std::process::Output {
    delaylab().arg("repl").write_stdin(script.to_string()).output().unwrap()
}

#[test]
fn repl_scripts_steer_a_live_session_and_stop_at_the_first_failure() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tiny_train_scenario(tmp.path(), "Latent", 2);
    stdout_of(&["train", scenario.to_str().unwrap(), "--quiet"]);
    let run_dir = std::fs::read_dir(tmp.path().join("runs/tiny"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let script = format!(
        "# a comment\nload {}\nstep 3\ndelay 5\nstep 10\nstrategy memoryless\nmode mean\nrun 1\nshow\neval 2\nwait\nsessions\nquit\n",
        run_dir.display()
    );
    let output = repl_script(&script);
    let stdout = String::from_utf8(output.stdout).unwrap();
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(stdout.contains("strategy latent, trained at delay 2"), "{stdout}");
    assert!(stdout.contains("t 3 (sees o_1)"), "{stdout}");
    // The delay changed on the fly: at t = 13 the agent sees o_8.
    assert!(stdout.contains("t 13 (sees o_8)"), "{stdout}");
    assert!(stdout.contains("strategy memoryless (a new episode)"), "{stdout}");
    assert!(stdout.contains("1 episodes:"), "{stdout}");
    assert!(stdout.contains("session 1: done: return"), "{stdout}");

    // A failing command ends the script with its line and a failure status.
    let output = repl_script("help\ndelay 3\nstep\n");
    assert!(!output.status.success());
    let stderr = String::from_utf8(output.stderr).unwrap();
    assert!(stderr.contains("line 3: no checkpoint loaded"), "{stderr}");
    let output = repl_script("stpe 3\n");
    let stderr = String::from_utf8(output.stderr).unwrap();
    assert!(stderr.contains("line 1: unknown command `stpe`"), "{stderr}");
}

#[test]
fn without_a_terminal_the_main_command_prints_a_text_rollout() {
    let repo = env!("CARGO_MANIFEST_DIR");
    let checkpoint = format!("{repo}/checkpoints/cartpole-balance");
    let stdout = stdout_of(&["--checkpoint", &checkpoint]);
    assert!(stdout.contains("no terminal for the interactive screen"), "{stdout}");
    assert!(stdout.contains("checkpoint: dmc/cartpole-balance"), "{stdout}");
    assert!(stdout.contains("imagined from o_"), "{stdout}");
    assert!(stdout.contains("1 episodes: "), "{stdout}");

    let stderr = stderr_of_failure(&["--checkpoint", "no/such/dir"]);
    assert!(stderr.contains("--checkpoint"), "{stderr}");
    let stderr = stderr_of_failure(&["--checkpoint", &checkpoint, "env", "list"]);
    assert!(stderr.contains("is for the TUI"), "{stderr}");
}

#[test]
fn the_repl_imagines_and_evaluates_scenarios_by_name() {
    let repo = env!("CARGO_MANIFEST_DIR");
    let script = format!(
        "load {repo}/checkpoints/cartpole-balance\ndelay 2\nstep 4\nimagine follow\nimagine off\neval {repo}/scenarios/quickstart.ron\n"
    );
    let output = repl_script(&script);
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    // The table: one line per step ahead, the first two with the truth.
    assert!(
        stdout.contains("imagined from o_2 at t 4 (2 executed actions"),
        "{stdout}"
    );
    assert!(stdout.contains("imagination off"), "{stdout}");
    // A training scenario is not evaluated: the script stops there.
    assert!(!output.status.success());
    assert!(stderr.contains("is a train scenario: `train` it"), "{stderr}");
}

#[test]
fn a_pixel_rollout_writes_the_pictures_the_agent_sees() {
    // Refusals need no renderer.
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "toy/pendulum",
        "--obs",
        "pixels",
        "--random",
        "2",
    ]);
    assert!(err.contains("no simulation to draw"), "{err}");
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "dmc/cheetah-run",
        "--save-frames",
        "x",
        "--random",
        "2",
    ]);
    assert!(err.contains("--save-frames needs --obs pixels"), "{err}");
    if let Err(why) = delaylab::env::pixels::availability() {
        eprintln!("skipped: no offscreen rendering here ({why})");
        return;
    }
    let err = stderr_of_failure(&[
        "env",
        "rollout",
        "--task",
        "dmc/cheetah-run",
        "--obs",
        "pixels",
        "--size",
        "4096",
        "--random",
        "2",
    ]);
    assert!(err.contains("larger than the offscreen buffer"), "{err}");
    let tmp = tempfile::tempdir().unwrap();
    let frames = tmp.path().join("frames");
    let out = stdout_of(&[
        "env",
        "rollout",
        "--task",
        "dmc/cheetah-run",
        "--obs",
        "pixels",
        "--size",
        "32",
        "--delay",
        "2",
        "--random",
        "4",
        "--save-frames",
        frames.to_str().unwrap(),
    ]);
    assert!(out.contains("obs 0, action 6"), "{out}");
    let mut names: Vec<String> = std::fs::read_dir(&frames)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["t00000.png", "t00001.png", "t00002.png", "t00003.png", "t00004.png"]
    );
    let png = std::fs::read(frames.join("t00004.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // Width and height in the header chunk.
    assert_eq!(
        (&png[16..20], &png[20..24]),
        (&32u32.to_be_bytes()[..], &32u32.to_be_bytes()[..])
    );
    // With a delay of 2 the agent still sees o_0 at t = 1 and 2: the same picture.
    assert_eq!(
        std::fs::read(frames.join("t00001.png")).unwrap(),
        std::fs::read(frames.join("t00002.png")).unwrap()
    );
}
