//! `map-tools demo` (not built yet).

use std::process::ExitCode;

/// Arguments of `map-tools demo`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`map-tools demo` is not built yet")
}
