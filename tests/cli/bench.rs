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
