//! What each subcommand does. The binary's edge: errors are `anyhow`.

mod bench;
mod env;
mod eval;
mod report;
mod scenario;
mod study;
mod train;

use std::io::{self, Write};

use crate::cli::{Cli, CliCommand};

pub fn run(cli: Cli) -> anyhow::Result<()> {
    let stdout = io::stdout();
    let mut out = io::BufWriter::new(stdout.lock());
    let Some(command) = cli.command else {
        drop(out);
        // Without a terminal this prints a text rollout, which `| head`
        // may cut short as well.
        return quiet_on_broken_pipe(tui(cli.checkpoint, &cli.device));
    };
    anyhow::ensure!(
        cli.checkpoint.is_none(),
        "--checkpoint before a command is for the TUI (`delaylab --checkpoint DIR`); the commands take their own flags"
    );
    let result = match command {
        CliCommand::Env(command) => env::run(command, &mut out),
        CliCommand::Bench(command) => bench::run(command, &mut out),
        CliCommand::Scenario(command) => scenario::run(command, &mut out),
        CliCommand::Train(args) => train::run(args, &mut out),
        CliCommand::Eval(args) => eval::run(args, &mut out),
        CliCommand::Study(args) => study::run(args, &mut out),
        CliCommand::Repl { device } => {
            use std::io::IsTerminal;
            let device = anyhow::Context::context(device.parse(), "--device")?;
            let mut workspace = delaylab::session::Workspace::new(device)?;
            if io::stdin().is_terminal() {
                delaylab::repl::run_interactive(&mut workspace, &mut out).map_err(anyhow::Error::from)
            } else {
                let result = delaylab::repl::run_script(&mut workspace, io::stdin().lock(), &mut out);
                let _ = out.flush();
                result.map_err(anyhow::Error::from)
            }
        }
        CliCommand::Report {
            dirs,
            out: dir,
            random_episodes,
            accept_mixed,
        } => report::run(&dirs, &dir, random_episodes, accept_mixed, &mut out),
        CliCommand::Completions { shell } => {
            let mut command = <Cli as clap::CommandFactory>::command();
            // Into memory first: clap_complete panics on a failed write (a
            // reader that went away), which `out` reports as an error.
            let mut script = Vec::new();
            clap_complete::generate(shell, &mut command, "delaylab", &mut script);
            Ok(out.write_all(&script)?)
        }
    }
    .and_then(|()| Ok(out.flush()?));
    quiet_on_broken_pipe(result)
}

/// A reader that went away (`delaylab env rollout ... | head`) is not a
/// failure of ours.
fn quiet_on_broken_pipe(result: anyhow::Result<()>) -> anyhow::Result<()> {
    match result {
        Err(e) if is_broken_pipe(&e) => Ok(()),
        other => other,
    }
}

/// Whether the error comes from writing to a reader that went away: an
/// `io::Error` of that kind anywhere in the chain, or its text in a message
/// (a library error that wraps it transparently, or that kept only its
/// text, hides it from the chain).
fn is_broken_pipe(error: &anyhow::Error) -> bool {
    let text = io::Error::from(io::ErrorKind::BrokenPipe).to_string();
    let os_text = io::Error::from_raw_os_error(libc::EPIPE).to_string();
    error.chain().any(|cause| {
        cause
            .downcast_ref::<io::Error>()
            .is_some_and(|e| e.kind() == io::ErrorKind::BrokenPipe)
            || {
                let message = cause.to_string();
                message.ends_with(&os_text) || message == text
            }
    })
}

/// The interactive screen: it needs a terminal.
fn tui(checkpoint: Option<std::path::PathBuf>, device: &str) -> anyhow::Result<()> {
    use anyhow::Context as _;
    use std::io::IsTerminal;
    let device = device.parse().context("--device")?;
    if let Some(dir) = &checkpoint {
        let dir = delaylab::session::checkpoint_dir(dir);
        delaylab::checkpoint::read_meta(&dir).context("--checkpoint")?;
    }
    if !(io::stdout().is_terminal() && io::stdin().is_terminal()) {
        return text_rollout(checkpoint.as_deref(), device);
    }
    let farewell = delaylab::tui::run(delaylab::tui::TuiOptions {
        device,
        checkpoint,
        places: delaylab::tui::Places::default(),
    })?;
    let mut stdout = io::stdout().lock();
    for line in farewell {
        let _ = writeln!(stdout, "{line}");
    }
    Ok(())
}

/// Without a terminal there is no screen to draw: the same first steps as
/// text, so the command still shows something useful in a pipe or a log.
fn text_rollout(
    checkpoint: Option<&std::path::Path>,
    device: delaylab::model::device::DeviceKind,
) -> anyhow::Result<()> {
    use delaylab::command::Command as Line;
    let mut out = io::stdout().lock();
    writeln!(
        out,
        "delaylab: no terminal for the interactive screen; a text rollout instead \
         (`delaylab repl` for commands, `delaylab --help` for the rest)"
    )?;
    let Some(dir) = checkpoint else {
        writeln!(
            out,
            "no checkpoint given: `delaylab --checkpoint checkpoints/cartpole-balance`"
        )?;
        return Ok(());
    };
    let mut workspace = delaylab::session::Workspace::new(device)?;
    let mut script = vec![(format!("load {}", dir.display()), Line::Load(dir.to_path_buf()))];
    for text in ["delay 3", "step 10", "imagine follow", "run 1"] {
        script.push((text.to_string(), delaylab::command::parse(text)?.expect("a command")));
    }
    for (text, command) in script {
        writeln!(out, "> {text}")?;
        match workspace.execute(command)? {
            delaylab::session::Reply::Text(text) => writeln!(out, "{text}")?,
            delaylab::session::Reply::Quit => break,
        }
    }
    workspace.execute(Line::Quit)?;
    Ok(())
}
