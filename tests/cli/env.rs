//! `delaylab env`: listing tasks, rollouts (delayed, masked, pixels) and
//! their refusals of bad input, and the top-level flags.

use crate::common::*;
use serde_json::Value;

#[test]
fn help_and_version() {
    let help = stdout_of(&["--help"]);
    assert!(help.contains("env"), "{help}");
    let version = stdout_of(&["--version"]);
    // The version and the commit, as checkpoints record the build.
    assert_eq!(version.trim(), format!("delaylab {}", delaylab::checkpoint::build_id()));
    assert!(rollout(&["--help"]).contains("--init-state"));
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
    let text = rollout(&["--task", "gym/HalfCheetah-v4", "--random", "3", "--format", "jsonl"]);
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
    let lines = jsonl(&rollout(&[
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
    let lines = jsonl(&rollout(&[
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
    let err = rollout_failure(&["--task", "gym/HalfCheetah-v9"]);
    assert!(err.contains("unknown task `gym/HalfCheetah-v9`"), "{err}");
    assert!(
        err.contains("gym/HalfCheetah-v4") && err.contains("toy/pendulum"),
        "{err}"
    );
}

#[test]
fn bad_actions_files_name_the_line() {
    let wrong_length = temp_file("[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]\n[0.1, 0.2]\n");
    let err = rollout_failure(&[
        "--task",
        "gym/HalfCheetah-v4",
        "--actions",
        wrong_length.path().to_str().unwrap(),
    ]);
    assert!(err.contains(":2: action has 2 components, the task expects 6"), "{err}");

    let nan = temp_file("[NaN, 0]\n");
    let err = rollout_failure(&["--task", "gym/Reacher-v4", "--actions", nan.path().to_str().unwrap()]);
    assert!(err.contains(":1:") && err.contains("must be finite"), "{err}");

    let garbage = temp_file("[0.1, 0.2]\n{\"a\": 1}\n");
    let err = rollout_failure(&[
        "--task",
        "gym/Reacher-v4",
        "--actions",
        garbage.path().to_str().unwrap(),
    ]);
    assert!(
        err.contains(":2:1:") && err.contains("expected a JSON array of 2 numbers"),
        "{err}"
    );

    let err = rollout_failure(&["--task", "gym/Reacher-v4", "--actions", "/nonexistent/actions.jsonl"]);
    assert!(err.contains("/nonexistent/actions.jsonl: cannot read"), "{err}");
}

#[test]
fn bad_initial_states_say_what_is_wrong() {
    let short = temp_file(r#"{"qpos": [0.1], "qvel": [0.0, 0.5]}"#);
    let err = rollout_failure(&[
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
    let err = rollout_failure(&[
        "--task",
        "dmc/cartpole-balance",
        "--init-state",
        typo.path().to_str().unwrap(),
    ]);
    assert!(err.contains(":2:") && err.contains("unknown field `qacc`"), "{err}");

    let state = temp_file(r#"{"qpos": [0.1], "qvel": [0.0]}"#);
    let err = rollout_failure(&["--task", "toy/pendulum", "--init-state", state.path().to_str().unwrap()]);
    assert!(err.contains("no physics state"), "{err}");
}

#[test]
fn bad_flags_are_refused_without_a_panic() {
    let err = rollout_failure(&["--task", "toy/pendulum", "--action-repeat", "0"]);
    assert!(err.contains("--action-repeat") && err.contains("at least 1"), "{err}");
    let err = rollout_failure(&["--task", "toy/hardness-mdp", "--param", "delta=0.9"]);
    assert!(err.contains("0 <= delta <= 0.5"), "{err}");
    let err = rollout_failure(&["--task", "toy/hardness-mdp", "--param", "delta"]);
    assert!(err.contains("NAME=VALUE"), "{err}");
    let err = rollout_failure(&["--task", "toy/pendulum", "--random", "3", "--actions", "x"]);
    assert!(err.contains("cannot be used with"), "{err}");
}

#[test]
fn out_of_bound_actions_are_passed_on_as_the_references_do() {
    // HalfCheetah's control cost uses the raw action, while MuJoCo clamps
    // the control it applies: twice the bound costs four times as much.
    let at_bound = temp_file(&format!("{:?}\n", [1.0; 6]));
    let beyond = temp_file(&format!("{:?}\n", [2.0; 6]));
    let reward = |file: &tempfile::NamedTempFile| {
        let lines = jsonl(&rollout(&[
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
fn delayed_rollouts_show_what_the_agent_sees_beside_the_truth() {
    let lines = jsonl(&rollout(&[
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
    let plain = jsonl(&rollout(&[
        "--task",
        "gym/Reacher-v4",
        "--delay",
        "0",
        "--format",
        "jsonl",
    ]));
    assert_eq!(plain.len(), 51);
    assert!(total.is_finite());

    let table = rollout(&["--task", "gym/Reacher-v4", "--delay", "2", "--random", "4"]);
    assert!(
        table.contains("agent sees") && table.contains("truth") && table.contains("rand"),
        "{table}"
    );
}

#[test]
fn random_delays_and_masks_from_the_command_line() {
    let lines = jsonl(&rollout(&[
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
    let out = rollout(&[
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
    let err = rollout_failure(&[
        "--task",
        "toy/pendulum",
        "--delay-dist",
        &format!("hist:{}", bad.path().display()),
    ]);
    assert!(err.contains(":2: `lots` is not a count"), "{err}");
    let err = rollout_failure(&["--task", "toy/pendulum", "--delay-dist", "uniform:5-2"]);
    assert!(err.contains("empty"), "{err}");
    let err = rollout_failure(&["--task", "toy/pendulum", "--delay-dist", "sometimes"]);
    assert!(err.contains("uniform:MIN-MAX"), "{err}");
    let err = rollout_failure(&["--task", "toy/hardness-mdp", "--mask-velocities", "0.5"]);
    assert!(
        err.contains("does not say which of its observation components are velocities"),
        "{err}"
    );
    let err = rollout_failure(&["--task", "toy/pendulum", "--delay", "5000"]);
    assert!(err.contains("at most 1000"), "{err}");
    let err = rollout_failure(&["--task", "toy/pendulum", "--delay", "2", "--past-end"]);
    assert!(err.contains("cannot be used with"), "{err}");
    // --delay takes the random forms too, the scenario's among them; one
    // delay, not a list.
    let out = rollout(&[
        "--task",
        "toy/pendulum",
        "--delay",
        "Uniform(min: 1, max: 3)",
        "--random",
        "5",
        "--format",
        "jsonl",
    ]);
    assert_eq!(out.lines().count(), 6);
    let err = rollout_failure(&["--task", "toy/pendulum", "--delay", "0,4"]);
    assert!(err.contains("--delay") && err.contains("one is wanted here"), "{err}");
    let err = rollout_failure(&["--task", "toy/pendulm"]);
    assert!(err.contains("did you mean `toy/pendulum`?"), "{err}");
}

#[test]
fn a_delayed_rollout_starts_from_the_given_state() {
    let state = temp_file(r#"{"qpos": [0.1, 0.2], "qvel": [0.0, 0.5]}"#);
    let lines = jsonl(&rollout(&[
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
    let err = rollout_failure(&[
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

#[test]
fn a_pixel_rollout_writes_the_pictures_the_agent_sees() {
    // Refusals need no renderer.
    let err = rollout_failure(&["--task", "toy/pendulum", "--obs", "pixels", "--random", "2"]);
    assert!(err.contains("no simulation to draw"), "{err}");
    let err = rollout_failure(&["--task", "dmc/cheetah-run", "--save-frames", "x", "--random", "2"]);
    assert!(err.contains("--save-frames needs --obs pixels"), "{err}");
    if let Err(why) = delaylab::env::pixels::availability() {
        eprintln!("skipped: no offscreen rendering here ({why})");
        return;
    }
    let err = rollout_failure(&[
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
    let out = rollout(&[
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

/// `delaylab env rollout ARGS`, expected to succeed: its stdout.
fn rollout(args: &[&str]) -> String {
    stdout_of(&[&["env", "rollout"], args].concat())
}

/// `delaylab env rollout ARGS`, expected to fail: its stderr.
fn rollout_failure(args: &[&str]) -> String {
    stderr_of_failure(&[&["env", "rollout"], args].concat())
}
