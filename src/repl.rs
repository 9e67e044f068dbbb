//! `delaylab repl`: the command language at a prompt (rustyline: history,
//! completion of command names), or read from a pipe for scripts: each
//! line is echoed with its result, and the first failing command ends the
//! script with a non-zero status.

use std::io::{BufRead, Write};

use rustyline::completion::Completer;
use rustyline::highlight::Highlighter;
use rustyline::hint::Hinter;
use rustyline::validate::Validator;
use rustyline::{Context, Editor, Helper};

use crate::command::{self, complete};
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
        if before.contains(' ') {
            return Ok((pos, Vec::new()));
        }
        Ok((0, complete(before).into_iter().map(String::from).collect()))
    }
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
    writeln!(
        out,
        "delaylab: `help` lists the commands, `quit` leaves (Tab completes)"
    )?;
    loop {
        match editor.readline("delaylab> ") {
            Ok(line) => {
                let _ = editor.add_history_entry(line.as_str());
                match run_line(workspace, &line, out) {
                    Ok(true) => {}
                    Ok(false) => return Ok(()),
                    Err(message) => writeln!(out, "error: {message}")?,
                }
            }
            Err(rustyline::error::ReadlineError::Interrupted | rustyline::error::ReadlineError::Eof) => {
                let _ = workspace.execute(command::Command::Quit);
                return Ok(());
            }
            Err(e) => return Err(ReplError::Editor(e.to_string())),
        }
    }
}
