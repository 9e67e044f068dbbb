//! The `delaylab` binary: parses the command line and hands over to the
//! library.

mod cli;
mod commands;

use std::io::Write as _;

use clap::Parser;

/// mimalloc, configured by `keep_freed_memory`: cheaper than glibc's allocator
/// for an update's thousands of short-lived tensors (docs/performance.md).
/// Counted, so that `bench update` can report allocations per update.
#[global_allocator]
static ALLOCATOR: delaylab::bench::counters::CountingAllocator<mimalloc::MiMalloc> =
    delaylab::bench::counters::CountingAllocator(mimalloc::MiMalloc);

fn main() -> std::process::ExitCode {
    delaylab::keep_freed_memory();
    // One exit status for every error, the command line's own included
    // (clap's default for those is 2): 0 on success, 1 on any error
    // (man/delaylab.1, EXIT STATUS). Help and the version are successes.
    let cli = match cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(error) => {
            let _ = error.print();
            return if error.use_stderr() {
                std::process::ExitCode::FAILURE
            } else {
                std::process::ExitCode::SUCCESS
            };
        }
    };
    match commands::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            // Not eprintln!: it panics when standard error is gone.
            let _ = writeln!(std::io::stderr(), "error: {}", message(&error));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes, each once: many of the library's messages
/// already end with their cause's text (`path: cause`), which anyhow's
/// `{:#}` would print again.
fn message(error: &anyhow::Error) -> String {
    let mut text = error.to_string();
    for cause in error.chain().skip(1) {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}

#[cfg(test)]
mod tests {
    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct Wrapped {
        path: String,
        source: std::io::Error,
    }

    #[test]
    fn each_cause_is_printed_once() {
        let inner = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let error = anyhow::Error::new(Wrapped {
            path: "runs/x/meta.ron".into(),
            source: inner,
        })
        .context("cannot resume runs/x");
        assert_eq!(
            format!("{error:#}").matches("no such file").count(),
            2,
            "anyhow repeats it"
        );
        assert_eq!(
            super::message(&error),
            "cannot resume runs/x: runs/x/meta.ron: no such file"
        );
    }

    /// Every subcommand and every flag the command line defines is in the
    /// man page (written as roff writes a hyphen, `\-`), so the two cannot
    /// drift apart; hidden flags (internal, or older names) are left out.
    #[test]
    fn the_man_page_names_every_subcommand_and_flag() {
        let man = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/man/delaylab.1")).unwrap();
        let mut missing = Vec::new();
        fn visit(command: &clap::Command, path: &str, man: &str, missing: &mut Vec<String>) {
            for arg in command.get_arguments().filter(|a| !a.is_hide_set()) {
                if let Some(long) = arg.get_long()
                    && !["help", "version"].contains(&long)
                    && !man.contains(&format!("\\-\\-{}", long.replace('-', "\\-")))
                {
                    missing.push(format!("{path} --{long}"));
                }
            }
            for sub in command
                .get_subcommands()
                .filter(|s| !s.is_hide_set() && s.get_name() != "help")
            {
                let name = format!("{path} {}", sub.get_name()).trim().to_string();
                if !man.contains(sub.get_name()) {
                    missing.push(name.clone());
                }
                visit(sub, &name, man, missing);
            }
        }
        visit(
            &<super::cli::Cli as clap::CommandFactory>::command(),
            "",
            &man,
            &mut missing,
        );
        assert!(missing.is_empty(), "man/delaylab.1 does not name: {missing:?}");
    }
}
