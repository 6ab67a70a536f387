//! `map-tools bench` (not built yet).

use std::process::ExitCode;

/// Arguments of `map-tools bench`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`map-tools bench` is not built yet")
}
