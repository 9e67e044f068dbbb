//! The `delaylab` binary on valid and invalid input, one module per
//! subcommand.

#[path = "../common/mod.rs"]
mod common;

mod bench;
mod conventions;
mod docs;
mod env;
mod repl;
mod slim;
mod study;
mod train;
mod untrusted;
