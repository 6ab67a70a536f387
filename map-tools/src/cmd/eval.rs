//! `map-tools eval` (not built yet).

use std::process::ExitCode;

/// Arguments of `map-tools eval`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`map-tools eval` is not built yet")
}
