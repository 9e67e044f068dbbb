//! `delaylab repl`, and the main command without a terminal.

use crate::common::*;
use crate::train::tiny_train_scenario;

fn repl_script(script: &str) -> std::process::Output {
    delaylab().arg("repl").write_stdin(script.to_string()).output().unwrap()
}

#[test]
fn repl_scripts_steer_a_live_session_and_stop_at_the_first_failure() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tiny_train_scenario(tmp.path(), "Latent", 2);
    stdout_of(&["train", scenario.to_str().unwrap(), "--quiet"]);
    let run_dir = only_run_dir(&tmp.path().join("runs/tiny"), "0000-");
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

/// The prompt in a real terminal: each answer shows before the next prompt
/// (the answers once waited in a buffer until `quit`), Tab completes
/// arguments, and the history is kept for the next session.
#[cfg(unix)]
#[test]
fn the_interactive_repl_answers_each_line_before_the_next_prompt() {
    use crate::common::pty::Pty;
    use std::time::Duration;
    let wait = Duration::from_secs(60);
    let tmp = tempfile::tempdir().unwrap();
    let history = tmp.path().join("data/history");
    let history_env = history.to_str().unwrap();
    let binary = std::path::Path::new(env!("CARGO_BIN_EXE_delaylab"));
    let mut pty = Pty::spawn(binary, &["repl"], &[("DELAYLAB_HISTORY", history_env)], tmp.path());
    let banner = pty.expect("delaylab> ", wait);
    assert!(banner.contains("`help` lists the commands"), "{banner}");

    pty.send("help\r");
    let answer = pty.expect("delaylab> ", wait);
    assert!(answer.contains("quit: leave"), "{answer}");
    pty.send("stpe 3\r");
    let answer = pty.expect("delaylab> ", wait);
    assert!(answer.contains("did you mean `step`"), "{answer}");
    pty.send("show\r");
    let answer = pty.expect("delaylab> ", wait);
    assert!(answer.contains("no checkpoint"), "{answer}");
    // Tab completes a command's argument: `mode mean` is what ran.
    pty.send("mode me\t");
    // The line editor redraws the completed line in place.
    pty.expect("delaylab> mode mean", wait);
    pty.send("\r");
    let answer = pty.expect("delaylab> ", wait);
    assert!(answer.contains("mode mean"), "{answer}");
    pty.send("quit\r");
    let status = pty.wait(wait);
    assert!(status.success(), "{status}");

    let kept = std::fs::read_to_string(&history).unwrap();
    for line in ["help", "stpe 3", "show", "mode mean", "quit"] {
        assert!(kept.lines().any(|l| l == line), "{line} is not in the history:\n{kept}");
    }
    // The next session starts with it: Up brings back the last line.
    let mut pty = Pty::spawn(binary, &["repl"], &[("DELAYLAB_HISTORY", history_env)], tmp.path());
    pty.expect("delaylab> ", wait);
    pty.send("\x1b[A\x1b[A");
    pty.expect("delaylab> mode mean", wait);
    pty.send("\r");
    let answer = pty.expect("delaylab> ", wait);
    assert!(answer.contains("mode mean"), "{answer}");
    pty.send("quit\r");
    assert!(pty.wait(wait).success());
}

#[test]
fn the_repl_evaluates_at_a_list_of_delays_and_refuses_a_random_live_delay() {
    let repo = env!("CARGO_MANIFEST_DIR");
    let script = format!("load {repo}/checkpoints/pendulum\neval 2 at 0,2-3\nwait\n");
    let output = repl_script(&script);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(stdout.contains("session 1: done: 3 evaluations"), "{stdout}");
    let delays: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("toy/pendulum"))
        .filter_map(|l| l.split_whitespace().nth(1))
        .collect();
    assert_eq!(delays, ["0", "2", "3"], "{stdout}");
    let output = repl_script("delay uniform:0-4\n");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("`eval at uniform:0-4` evaluates"), "{stderr}");
}

/// A closed terminal (a window closed, an ssh connection dropped) ends the
/// TUI and the REPL as a quit does, within seconds; the TUI once spun a
/// core for 37 minutes reading the dead terminal.
#[cfg(unix)]
#[test]
fn the_tui_and_the_repl_end_when_their_terminal_goes() {
    use crate::common::pty::Pty;
    use std::time::Duration;
    let repo = env!("CARGO_MANIFEST_DIR");
    let binary = std::path::Path::new(env!("CARGO_BIN_EXE_delaylab"));
    let tmp = tempfile::tempdir().unwrap();
    let checkpoint = format!("{repo}/checkpoints/cartpole-balance");
    let mut tui = Pty::spawn(binary, &["--checkpoint", &checkpoint], &[], tmp.path());
    tui.expect("Checkpoints", Duration::from_secs(60));
    let status = tui.hang_up(Duration::from_secs(10));
    assert!(status.is_some(), "the TUI still runs 10 s after its terminal closed");
    // The REPL with a training session in the background: the hang-up
    // stops it as `quit` does, with a checkpoint.
    let scenario = crate::common::long_training("long")
        .out_dir(&tmp.path().join("runs"))
        .write(tmp.path(), "long.ron");
    let mut repl = Pty::spawn(binary, &["repl"], &[("DELAYLAB_HISTORY", "")], tmp.path());
    repl.expect("delaylab> ", Duration::from_secs(60));
    repl.send(&format!("train {}\r", scenario.display()));
    repl.expect("training", Duration::from_secs(60));
    std::thread::sleep(Duration::from_secs(3));
    assert!(repl.hang_up(Duration::from_secs(30)).is_some(), "the REPL still runs");
    let kept = delaylab::session::catalog::find_checkpoints(&[tmp.path().join("runs")]);
    assert_eq!(kept.len(), 1, "the session saved a checkpoint when its terminal went");
    let saved = kept[0].meta.as_ref().unwrap().env_steps;

    // SIGTERM at an idle prompt (the line editor blocked in its read) does
    // the same: the session resumed, then saved again further on.
    let mut repl = Pty::spawn(binary, &["repl"], &[("DELAYLAB_HISTORY", "")], tmp.path());
    repl.expect("delaylab> ", Duration::from_secs(60));
    repl.send(&format!("train {}\r", scenario.display()));
    repl.expect("training", Duration::from_secs(60));
    std::thread::sleep(Duration::from_secs(3));
    repl.signal(libc::SIGTERM);
    let status = repl
        .ended_within(Duration::from_secs(30))
        .expect("the REPL ends on SIGTERM");
    assert!(status.success(), "{status}");
    let kept = delaylab::session::catalog::find_checkpoints(&[tmp.path().join("runs")]);
    assert!(
        kept[0].meta.as_ref().unwrap().env_steps > saved,
        "the SIGTERM saved a checkpoint further on"
    );
}
