//! `map-tools localize` (not built yet).

use std::process::ExitCode;

/// Arguments of `map-tools localize`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`map-tools localize` is not built yet")
}
