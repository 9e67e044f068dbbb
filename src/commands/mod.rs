//! What each subcommand does. The binary's edge: errors are `anyhow`.

mod bench;
mod env;
mod eval;
mod report;
mod scenario;
mod study;
mod train;

use std::io::{self, Write};

use crate::cli::{Cli, Command};

pub fn run(cli: Cli) -> anyhow::Result<()> {
    let stdout = io::stdout();
    let mut out = io::BufWriter::new(stdout.lock());
    let result = match cli.command {
        Command::Env(command) => env::run(command, &mut out),
        Command::Bench(command) => bench::run(command, &mut out),
        Command::Scenario(command) => scenario::run(command, &mut out),
        Command::Train(args) => train::run(args, &mut out),
        Command::Eval(args) => eval::run(args, &mut out),
        Command::Study(args) => study::run(args, &mut out),
        Command::Repl { device } => {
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
        Command::Report {
            dirs,
            out: dir,
            random_episodes,
        } => report::run(&dirs, &dir, random_episodes, &mut out),
    }
    .and_then(|()| Ok(out.flush()?));
    match result {
        // A reader that went away (`delaylab env rollout ... | head`) is not
        // a failure of ours.
        Err(e) if is_broken_pipe(&e) => Ok(()),
        other => other,
    }
}

fn is_broken_pipe(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        cause
            .downcast_ref::<io::Error>()
            .is_some_and(|e| e.kind() == io::ErrorKind::BrokenPipe)
    })
}
