//! The command line's conventions: one exit status for every error, quiet
//! ends when the reader goes away, completion scripts from the same
//! definitions, the flags' names.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use crate::common::*;

#[test]
fn every_error_exits_1_and_help_exits_0() {
    for args in [
        vec!["--no-such-flag"],
        vec!["eval"],
        vec!["eval", "--checkpoint", "no/such/dir"],
        vec!["env", "rollout", "--task", "toy/pendulm"],
        vec!["bench", "delay", "--delay", "x"],
    ] {
        let output = delaylab().args(&args).output().unwrap();
        assert_eq!(output.status.code(), Some(1), "{args:?}: {output:?}");
        assert!(!output.stderr.is_empty(), "{args:?} says why");
    }
    for args in [vec!["--help"], vec!["study", "--help"], vec!["--version"]] {
        let output = delaylab().args(&args).output().unwrap();
        assert_eq!(output.status.code(), Some(0), "{args:?}: {output:?}");
    }
}

/// `delaylab ... | head`: the reader closes after a line; the command ends
/// quietly, with status 0, as Unix tools do.
#[test]
fn a_reader_that_goes_away_ends_the_command_quietly() {
    for args in [
        vec![
            "env",
            "rollout",
            "--task",
            "toy/pendulum",
            "--format",
            "jsonl",
            "--random",
            "200000",
        ],
        vec!["completions", "bash"],
        // The main command without a terminal: a text rollout.
        vec![
            "--checkpoint",
            concat!(env!("CARGO_MANIFEST_DIR"), "/checkpoints/cartpole-balance"),
        ],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_delaylab"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut first = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut first)
            .unwrap();
        assert!(!first.is_empty(), "{args:?}");
        // The reader is gone: every later write fails with a broken pipe.
        let output = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(output.status.success(), "{args:?}: {:?} {stderr}", output.status);
        assert!(
            !stderr.contains("Broken pipe") && !stderr.contains("error"),
            "{args:?}: {stderr}"
        );
    }
}

#[test]
fn completion_scripts_come_from_the_same_definitions() {
    let bash = stdout_of(&["completions", "bash"]);
    assert!(
        bash.contains("complete -F _delaylab"),
        "{}",
        &bash[..bash.len().min(400)]
    );
    for flag in [
        "--checkpoint",
        "--delay",
        "--episodes",
        "--kubernetes",
        "--accept-changed",
    ] {
        assert!(bash.contains(flag), "bash completes {flag}");
    }
    let zsh = stdout_of(&["completions", "zsh"]);
    assert!(zsh.starts_with("#compdef delaylab"), "{}", &zsh[..zsh.len().min(200)]);
    let fish = stdout_of(&["completions", "fish"]);
    assert!(
        fish.contains("complete -c delaylab"),
        "{}",
        &fish[..fish.len().min(200)]
    );
    let err = stderr_of_failure(&["completions", "tcsh"]);
    assert!(err.contains("bash") && err.contains("zsh"), "{err}");
}

#[test]
fn study_help_groups_its_modes_under_headings() {
    let help = stdout_of(&["study", "--help"]);
    for heading in [
        "Which runs:",
        "Their state (--status):",
        "Cluster scripts (--sbatch, --kubernetes):",
        "Keeping finished runs small (--slim):",
    ] {
        assert!(help.contains(heading), "{heading}\n{help}");
    }
    // One name for a list of delays everywhere: --delay (bench's old
    // --delays still works).
    let bench = stdout_of(&["bench", "act", "--help"]);
    assert!(bench.contains("--delay <DELAYS>"), "{bench}");
}

#[test]
fn the_hardness_example_runs_from_the_binary() {
    let out = stdout_of(&["env", "hardness", "--gamma", "0.9", "--delta", "0.3", "--delay", "1"]);
    assert!(out.contains("Three-state MDP"), "{out}");
    // The paper's ratio at gamma 0.9, delta 0.3.
    let ratio = (1.0 - 0.9) / ((1.0 - 0.9 * 0.3) * (1.0 - 0.9 * 0.7));
    assert!(out.contains(&format!("{ratio:.4}")), "{out}");
    let err = stderr_of_failure(&["env", "hardness", "--gamma", "1.5"]);
    assert!(err.contains("--gamma must lie in [0, 1)"), "{err}");
}

/// A copied binary (or one scripts/install put in PREFIX/bin) takes MuJoCo
/// from beside itself, `../lib/delaylab`, before this checkout's .deps:
/// so it runs on a machine, or in a folder, without the checkout.
#[test]
fn a_copied_binary_finds_the_library_beside_it() {
    let tmp = tempfile::tempdir().unwrap();
    let (bin, lib) = (tmp.path().join("bin"), tmp.path().join("lib/delaylab"));
    std::fs::create_dir_all(&bin).unwrap();
    std::fs::create_dir_all(&lib).unwrap();
    let binary = bin.join("delaylab");
    std::fs::copy(env!("CARGO_BIN_EXE_delaylab"), &binary).unwrap();
    let shipped = repo(".deps/mujoco-3.17.0-from-scripts-setup/lib/libmujoco.so.3.17.0");
    std::fs::copy(&shipped, lib.join("libmujoco.so.3.17.0")).unwrap();
    let Ok(ldd) = Command::new("ldd").arg(&binary).output() else {
        eprintln!("skipped: no ldd on this machine");
        return;
    };
    let text = String::from_utf8_lossy(&ldd.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("libmujoco"))
        .expect("libmujoco is needed");
    // ldd writes the path as the run path makes it: `bin/../lib/delaylab`.
    assert!(
        line.contains(tmp.path().to_str().unwrap()) && line.contains("lib/delaylab/libmujoco.so.3.17.0"),
        "the copy beside the binary comes first: {line}"
    );
    let out = Command::new(&binary)
        .arg("--version")
        .current_dir(tmp.path())
        .output()
        .unwrap();
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).starts_with("delaylab "));
}
