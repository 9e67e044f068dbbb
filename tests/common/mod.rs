//! What the integration tests share: the binary runner, the repository's
//! paths, and a builder for the small scenarios the tests write (each test
//! crate takes it with `mod common;` and uses what it needs).
#![allow(dead_code)]

#[cfg(unix)]
pub mod pty;

use std::io::Write;
use std::path::{Path, PathBuf};

use assert_cmd::Command;
use serde_json::Value;

/// The `delaylab` binary of this build.
pub fn delaylab() -> Command {
    Command::cargo_bin("delaylab").unwrap()
}

/// A path inside the repository.
pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// A tiny Latent training run with a budget no test reaches (100,000
/// steps): for sessions that are stopped, cancelled or hung up midway.
pub fn long_training(name: &str) -> ScenarioText {
    ScenarioText::train(name)
        .set("strategy", "Latent")
        .set("delay", "Constant(1)")
        .set("model", "(preset: \"tiny\")")
        .set(
            "train",
            "(env_steps: 100000, prefill: 200, envs: 1, batch: 4, seq_len: 16, train_ratio: 64)",
        )
        .set("eval", "(episodes: 1, every: 50000)")
}

/// Runs delaylab with `args` and expects success; returns stdout.
pub fn stdout_of(args: &[&str]) -> String {
    stdout_of_command(delaylab().args(args))
}

/// Runs `command` (delaylab with its arguments, environment, input) and
/// expects success; returns stdout.
pub fn stdout_of_command(command: &mut Command) -> String {
    let output = command.output().unwrap();
    assert!(
        output.status.success(),
        "{command:?} failed: {}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).unwrap()
}

/// Runs and expects failure without a panic; returns stderr.
pub fn stderr_of_failure(args: &[&str]) -> String {
    let output = delaylab().args(args).output().unwrap();
    assert!(!output.status.success(), "delaylab {args:?} should have failed");
    let stderr = String::from_utf8(output.stderr).unwrap();
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

/// A temporary file holding `content`.
pub fn temp_file(content: &str) -> tempfile::NamedTempFile {
    let mut f = tempfile::NamedTempFile::new().unwrap();
    f.write_all(content.as_bytes()).unwrap();
    f
}

/// JSON Lines, one value per line.
pub fn jsonl(text: &str) -> Vec<Value> {
    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// The one run directory under `dir` (at any depth) whose name starts with
/// `index_prefix`.
pub fn only_run_dir(dir: &Path, index_prefix: &str) -> PathBuf {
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

/// A model small enough to train a few hundred steps in seconds.
pub const TINY_MODEL: &str = "(preset: \"tiny\", deter: 32, units: 32, layers: 1, stoch: 4, classes: 4, \
                              encoder_units: 16, encoder_layers: 1, horizon: 4, imagination_starts: 16)";

/// The text of a small scenario file, field by field: a `Train` or a
/// `Study` of the tiny model on the pendulum, two evaluation episodes at
/// the end, by default; each field can be set (its value as RON text).
#[derive(Clone, Debug)]
pub struct ScenarioText {
    kind: &'static str,
    fields: Vec<(String, String)>,
}

impl ScenarioText {
    /// `Train(name: NAME, task: "toy/pendulum", model: TINY_MODEL, eval: (episodes: 2, every: 0))`.
    pub fn train(name: &str) -> Self {
        Self::new("Train", name).set("task", "\"toy/pendulum\"")
    }

    /// `Study(name: NAME, tasks: ["toy/pendulum"], model: TINY_MODEL, eval: (episodes: 2, every: 0))`.
    pub fn study(name: &str) -> Self {
        Self::new("Study", name).set("tasks", "[\"toy/pendulum\"]")
    }

    fn new(kind: &'static str, name: &str) -> Self {
        Self {
            kind,
            fields: Vec::new(),
        }
        .set("name", &format!("{name:?}"))
        .set("model", TINY_MODEL)
        .set("eval", "(episodes: 2, every: 0)")
    }

    /// Sets `field` to `value` (RON text), replacing what it was.
    pub fn set(mut self, field: &str, value: &str) -> Self {
        match self.fields.iter_mut().find(|(f, _)| f == field) {
            Some((_, v)) => *v = value.to_string(),
            None => self.fields.push((field.to_string(), value.to_string())),
        }
        self
    }

    /// Sets `out_dir` to `dir`.
    pub fn out_dir(self, dir: &Path) -> Self {
        self.set("out_dir", &format!("{:?}", dir.display().to_string()))
    }

    /// The file's text.
    pub fn text(&self) -> String {
        let fields: Vec<String> = self.fields.iter().map(|(f, v)| format!("{f}: {v}")).collect();
        format!("{}({})\n", self.kind, fields.join(", "))
    }

    /// Writes the file as `dir/FILE` and returns its path.
    pub fn write(&self, dir: &Path, file: &str) -> PathBuf {
        let path = dir.join(file);
        std::fs::write(&path, self.text()).unwrap();
        path
    }
}

#[test]
fn scenario_text_sets_and_replaces_fields() {
    let text = ScenarioText::train("t")
        .set("seed", "2")
        .set("seed", "3")
        .set("eval", "(episodes: 1, every: 0)")
        .text();
    assert!(
        text.starts_with("Train(name: \"t\", model: (preset: \"tiny\""),
        "{text}"
    );
    assert!(
        text.ends_with("eval: (episodes: 1, every: 0), task: \"toy/pendulum\", seed: 3)\n"),
        "{text}"
    );
}

/// SAC's networks at their smallest, for runs that must start at once.
pub const SMALL_SAC: &str = "(preset: \"sac\", units: 16, layers: 1)";

/// A training section too long to finish in a test.
pub const ENDLESS_TRAIN: &str =
    "(env_steps: 10_000_000, prefill: 50, envs: 1, batch: 16, seq_len: 2, train_ratio: 16, checkpoint_every: 0)";

/// Starts `delaylab ARGS`, lets it run for `seconds`, sends it `signal`,
/// and returns how it exited (within two minutes) with its standard output
/// and error.
pub fn signalled(args: &[&str], seconds: u64, signal: i32) -> (std::process::ExitStatus, String, String) {
    signal_and_wait(args, seconds, signal, false)
}

/// As [`signalled`], but `delaylab` runs in a process group of its own and
/// the signal goes to the whole group, as a terminal sends Ctrl-C: its
/// child processes receive it too.
pub fn signalled_group(args: &[&str], seconds: u64, signal: i32) -> (std::process::ExitStatus, String, String) {
    signal_and_wait(args, seconds, signal, true)
}

fn signal_and_wait(
    args: &[&str],
    seconds: u64,
    signal: i32,
    group: bool,
) -> (std::process::ExitStatus, String, String) {
    use std::io::Read;
    use std::os::unix::process::CommandExt;
    let mut command = std::process::Command::new(assert_cmd::cargo::cargo_bin("delaylab"));
    command
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    if group {
        command.process_group(0);
    }
    let mut child = command.spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_secs(seconds));
    let target = if group { -(child.id() as i32) } else { child.id() as i32 };
    // SAFETY: kill(2) on the pid (or process group) of a child this test owns.
    assert_eq!(unsafe { libc::kill(target, signal) }, 0);
    let started = std::time::Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(started.elapsed().as_secs() < 120, "{args:?} did not stop");
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let (mut out, mut err) = (String::new(), String::new());
    child.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (status, out, err)
}
