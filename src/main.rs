//! The `delaylab` binary: parses the command line and hands over to the
//! library.

mod cli;
mod commands;

use clap::Parser;

/// mimalloc, configured by `keep_freed_memory`: cheaper than glibc's allocator
/// for an update's thousands of short-lived tensors (docs/performance.md).
/// Counted, so that `bench update` can report allocations per update.
#[global_allocator]
static ALLOCATOR: delaylab::bench::counters::CountingAllocator<mimalloc::MiMalloc> =
    delaylab::bench::counters::CountingAllocator(mimalloc::MiMalloc);

fn main() -> std::process::ExitCode {
    delaylab::keep_freed_memory();
    let cli = cli::Cli::parse();
    match commands::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
