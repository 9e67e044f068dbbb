//! `delaylab bench`: each benchmark prints its figures.

use crate::common::*;

#[test]
fn bench_env_prints_ratios() {
    let out = stdout_of(&["bench", "env", "gym/Swimmer-v4", "--steps", "200", "--rounds", "1"]);
    assert!(out.contains("gym/Swimmer-v4") && out.contains("ratio"), "{out}");
    let err = stderr_of_failure(&["bench", "env", "toy/pendulum", "--steps", "10"]);
    assert!(err.contains("not a MuJoCo task"), "{err}");
}

#[test]
fn bench_delay_prints_the_added_cost() {
    let out = stdout_of(&["bench", "delay", "--steps", "1000", "--rounds", "1", "--delay", "0,5"]);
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
    let rows: Vec<Vec<&str>> = out
        .lines()
        .skip(1)
        .filter(|l| !l.starts_with("memory: "))
        .map(|l| l.split_whitespace().collect())
        .collect();
    assert_eq!(rows.len(), 2, "{out}");
    // The process's peak memory follows the table.
    assert!(out.lines().last().is_some_and(|l| l.starts_with("memory: ")), "{out}");
    // model, device, shape, starts, parts, ...
    assert_eq!((rows[0][4], rows[1][4]), ("1", "2"), "{out}");
    let err = stderr_of_failure(&["bench", "update", "--presets", "tiny", "--parts", "0"]);
    assert!(err.contains("--parts"), "{err}");
}

#[test]
fn bench_update_reports_flops_against_the_gemm_limit_as_json_lines() {
    let args = [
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
        "--strategy",
        "extended",
        "--delay",
        "2",
        "--gemm-size",
        "64",
        "--format",
        "json",
    ];
    let out = stdout_of(&args);
    let lines: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 1, "{out}");
    let line = &lines[0];
    for key in [
        "preset",
        "strategy",
        "delay",
        "batch",
        "seq_len",
        "starts",
        "horizon",
        "seconds_per_update",
        "updates_per_second",
        "gflop_per_update",
        "gflops_per_second",
        "gemm_gflops_per_second",
        "gemm_fraction",
        "seconds_beyond_gemm",
        "autodiff_nodes_per_update",
        "allocations_per_update",
    ] {
        assert!(!line[key].is_null(), "{key} missing: {out}");
    }
    assert_eq!(
        (line["strategy"].as_str(), line["delay"].as_u64()),
        (Some("extended"), Some(2))
    );
    assert_eq!(line["imagined_steps"].as_u64(), Some(4));
    let (gflop, seconds) = (
        line["gflop_per_update"].as_f64().unwrap(),
        line["seconds_per_update"].as_f64().unwrap(),
    );
    let achieved = line["gflops_per_second"].as_f64().unwrap();
    assert!(
        gflop > 0.0 && (achieved - gflop / seconds).abs() <= 1e-9 * achieved.max(1.0),
        "{out}"
    );
    let fraction = line["gemm_fraction"].as_f64().unwrap();
    let gemm = line["gemm_gflops_per_second"].as_f64().unwrap();
    assert!(gemm > 0.0 && (fraction - achieved / gemm).abs() <= 1e-9, "{out}");
    let beyond = line["seconds_beyond_gemm"].as_f64().unwrap();
    assert!((beyond - (seconds - gflop / gemm)).abs() <= 1e-9, "{out}");
    // An update is hundreds of operations, each at least one allocation (the
    // binary counts them; a library user's allocator is not counted).
    let nodes = line["autodiff_nodes_per_update"].as_u64().unwrap();
    let allocations = line["allocations_per_update"].as_u64().unwrap();
    assert!(nodes > 100 && allocations > nodes, "{out}");
    let err = stderr_of_failure(&["bench", "update", "--gemm-size", "3"]);
    assert!(err.contains("--gemm-size"), "{err}");
    // Fewer two-hot bins: the heads' last layers are narrower, so fewer FLOPs.
    assert_eq!(line["bins"].as_u64(), Some(255));
    let narrow: Vec<&str> = args.iter().copied().chain(["--bins", "31"]).collect();
    let narrow: serde_json::Value = serde_json::from_str(stdout_of(&narrow).trim()).unwrap();
    assert_eq!(narrow["bins"].as_u64(), Some(31));
    assert!(narrow["gflop_per_update"].as_f64().unwrap() < gflop, "{narrow}");
    let err = stderr_of_failure(&["bench", "update", "--bins", "1"]);
    assert!(err.contains("--bins 1"), "{err}");
}

#[test]
fn bench_update_times_sacs_update_with_its_flops() {
    let out = stdout_of(&[
        "bench",
        "update",
        "--learner",
        "sac",
        "--devices",
        "flex",
        "--batch",
        "8",
        "--width",
        "16",
        "--updates",
        "2",
        "--gemm-size",
        "64",
        "--format",
        "json",
    ]);
    let lines = jsonl(&out);
    assert_eq!(lines.len(), 1, "{out}");
    let line = &lines[0];
    assert_eq!(line["learner"], "sac");
    assert_eq!(line["task"], "toy/pendulum");
    assert_eq!(
        (line["obs_dim"].as_u64(), line["action_dim"].as_u64()),
        (Some(3), Some(1))
    );
    assert_eq!((line["batch"].as_u64(), line["units"].as_u64()), (Some(8), Some(16)));
    let seconds = line["seconds_per_update"].as_f64().unwrap();
    let rate = line["updates_per_second"].as_f64().unwrap();
    assert!(seconds > 0.0 && (rate * seconds - 1.0).abs() < 1e-9);
    let gflop = line["gflop_per_update"].as_f64().unwrap();
    let achieved = line["gflops_per_second"].as_f64().unwrap();
    assert!((achieved - gflop / seconds).abs() < 1e-9 * achieved.max(1.0));
    let fraction = line["gemm_fraction"].as_f64().unwrap();
    assert!((fraction - achieved / line["gemm_gflops_per_second"].as_f64().unwrap()).abs() < 1e-9);

    let err = stderr_of_failure(&["bench", "update", "--learner", "td3"]);
    assert!(err.contains("--learner td3: expected dreamer or sac"), "{err}");
    let err = stderr_of_failure(&["bench", "update", "--strategy", "sac-augmented", "--presets", "tiny"]);
    assert!(
        err.contains("a model-free baseline; time its update with `--learner sac`"),
        "{err}"
    );
}
