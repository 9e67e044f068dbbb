//! `delaylab repl`: the command language at a prompt (rustyline: history
//! kept between sessions, completion of command names, strategies, modes
//! and paths), or read from a pipe for scripts: each
//! line is echoed with its result, and the first failing command ends the
//! script with a non-zero status.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use rustyline::completion::Completer;
use rustyline::highlight::Highlighter;
use rustyline::hint::Hinter;
use rustyline::validate::Validator;
use rustyline::{Context, Editor, Helper};

use crate::command;
use crate::session::{Reply, SessionError, Workspace};

/// Why a script stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplError {
    #[error("line {line}: {message}")]
    Failed { line: usize, message: String },
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("the line editor failed: {0}")]
    Editor(String),
}

/// Runs one line against the workspace; `Ok(true)` to go on.
fn run_line(workspace: &mut Workspace, text: &str, out: &mut impl Write) -> Result<bool, String> {
    let command = command::parse(text).map_err(|e| e.to_string())?;
    let Some(command) = command else {
        return Ok(true);
    };
    match workspace.execute(command).map_err(|e| e.to_string())? {
        Reply::Text(text) => {
            let _ = writeln!(out, "{text}");
            Ok(true)
        }
        Reply::Quit => Ok(false),
    }
}

/// Reads commands from `input` (a script): echoes each, prints its result,
/// and stops at the first failure.
pub fn run_script(workspace: &mut Workspace, input: impl BufRead, out: &mut impl Write) -> Result<(), ReplError> {
    for (i, line) in input.lines().enumerate() {
        let line = line?;
        writeln!(out, "> {}", line.trim())?;
        match run_line(workspace, &line, out) {
            Ok(true) => {}
            Ok(false) => return Ok(()),
            Err(message) => {
                let _ = workspace.execute(command::Command::Quit);
                return Err(ReplError::Failed { line: i + 1, message });
            }
        }
        out.flush()?;
    }
    let _ = workspace.execute(command::Command::Quit);
    Ok(())
}

struct Completion;

impl Completer for Completion {
    type Candidate = String;

    fn complete(&self, line: &str, pos: usize, _: &Context<'_>) -> rustyline::Result<(usize, Vec<String>)> {
        let before = &line[..pos];
        let (start, found) = command::completion(before);
        let candidates = match found {
            command::Completion::Nothing => Vec::new(),
            command::Completion::Words(words) => words.into_iter().map(String::from).collect(),
            command::Completion::Path(kind) => complete_path(&before[start..], kind),
        };
        Ok((start, candidates))
    }
}

/// The entries that continue `word` as a path of the given kind:
/// directories (with a `/`, to go on into them), and for scenarios the
/// `.ron` files. Hidden entries only when the word asks for them.
fn complete_path(word: &str, kind: command::PathKind) -> Vec<String> {
    let (dir, prefix) = match word.rfind('/') {
        Some(i) => (&word[..=i], &word[i + 1..]),
        None => ("", word),
    };
    let Ok(entries) = std::fs::read_dir(if dir.is_empty() { "." } else { dir }) else {
        return Vec::new();
    };
    let mut found: Vec<String> = entries
        .filter_map(Result::ok)
        .filter_map(|entry| {
            let name = entry.file_name().into_string().ok()?;
            if !name.starts_with(prefix) || (name.starts_with('.') && !prefix.starts_with('.')) {
                return None;
            }
            // Follows links, so a linked run folder completes as a folder.
            let is_dir = entry.path().is_dir();
            if is_dir {
                Some(format!("{dir}{name}/"))
            } else if kind == command::PathKind::Scenario && name.ends_with(".ron") {
                Some(format!("{dir}{name}"))
            } else {
                None
            }
        })
        .collect();
    found.sort();
    found
}

impl Hinter for Completion {
    type Hint = String;
}
impl Highlighter for Completion {}
impl Validator for Completion {}
impl Helper for Completion {}

/// The interactive prompt.
pub fn run_interactive(workspace: &mut Workspace, out: &mut impl Write) -> Result<(), ReplError> {
    let mut editor: Editor<Completion, rustyline::history::DefaultHistory> =
        Editor::new().map_err(|e| ReplError::Editor(e.to_string()))?;
    editor.set_helper(Some(Completion));
    // SIGTERM, SIGHUP (a terminal that hangs up: a window closed, ssh
    // dropped) and SIGINT from `kill` would end the process at once,
    // background training and all. The line editor may be blocked in a
    // read, so the handler itself does what `quit` does: each session saves
    // and stops; then the process ends. (Ctrl-C at the prompt is a key, not
    // a signal, and quits through the loop.)
    let stopper = workspace.stopper();
    let _ = ctrlc::set_handler(move || {
        stopper.stop_all_and_wait(std::time::Duration::from_secs(600));
        std::process::exit(0);
    });
    let history = history_file();
    if let Some(path) = &history {
        // A missing file is a first session; an unreadable one is not
        // worth refusing the prompt for.
        let _ = editor.load_history(path);
    }
    writeln!(
        out,
        "delaylab: `help` lists the commands, `quit` leaves (Tab completes)"
    )?;
    // Every answer reaches the terminal before the next prompt: `out` may
    // be a buffered writer, which would otherwise hold them all until the
    // end of the session.
    out.flush()?;
    let result = loop {
        match editor.readline("delaylab> ") {
            Ok(line) => {
                if !line.trim().is_empty() {
                    let _ = editor.add_history_entry(line.as_str());
                }
                let go_on = match run_line(workspace, &line, out) {
                    Ok(go_on) => go_on,
                    Err(message) => {
                        writeln!(out, "error: {message}")?;
                        true
                    }
                };
                out.flush()?;
                if !go_on {
                    break Ok(());
                }
            }
            Err(rustyline::error::ReadlineError::Interrupted | rustyline::error::ReadlineError::Eof) => {
                let _ = workspace.execute(command::Command::Quit);
                break Ok(());
            }
            Err(e) => {
                // The terminal is gone or broken: stop the sessions cleanly.
                let _ = workspace.execute(command::Command::Quit);
                break Err(ReplError::Editor(e.to_string()));
            }
        }
    };
    if let Some(path) = &history {
        save_history(&mut editor, path);
    }
    result
}

/// Where the prompt's history is kept between sessions:
/// `$DELAYLAB_HISTORY` when set (empty: none), else `history` in the user's
/// data folder (`$XDG_DATA_HOME/delaylab`, or `~/.local/share/delaylab`).
pub fn history_file() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("DELAYLAB_HISTORY") {
        return (!path.is_empty()).then(|| PathBuf::from(path));
    }
    let data = std::env::var_os("XDG_DATA_HOME")
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|home| Path::new(&home).join(".local/share")))?;
    Some(data.join("delaylab").join("history"))
}

/// The history is a convenience: failing to write it is said, not fatal.
fn save_history(editor: &mut Editor<Completion, rustyline::history::DefaultHistory>, path: &Path) {
    let saved = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => std::fs::create_dir_all(dir).map_err(|e| e.to_string()),
        _ => Ok(()),
    }
    .and_then(|()| editor.save_history(path).map_err(|e| e.to_string()));
    if let Err(e) = saved {
        eprintln!("delaylab: could not keep the history in {}: {e}", path.display());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_complete_to_folders_and_scenario_files() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path();
        std::fs::create_dir_all(root.join("runs/tiny/0000-a")).unwrap();
        std::fs::create_dir_all(root.join(".hidden")).unwrap();
        std::fs::write(root.join("study.ron"), "").unwrap();
        std::fs::write(root.join("notes.txt"), "").unwrap();
        let at = |word: &str| format!("{}/{word}", root.display());
        let strip = |found: Vec<String>| -> Vec<String> {
            found
                .into_iter()
                .map(|f| f.trim_start_matches(&format!("{}/", root.display())).to_string())
                .collect()
        };
        assert_eq!(
            strip(complete_path(&at(""), command::PathKind::Scenario)),
            ["runs/", "study.ron"]
        );
        assert_eq!(strip(complete_path(&at(""), command::PathKind::Checkpoint)), ["runs/"]);
        assert_eq!(
            strip(complete_path(&at("runs/t"), command::PathKind::Checkpoint)),
            ["runs/tiny/"]
        );
        assert_eq!(
            strip(complete_path(&at(".h"), command::PathKind::Checkpoint)),
            [".hidden/"]
        );
        assert!(complete_path(&at("nothing/"), command::PathKind::Scenario).is_empty());
    }
}
