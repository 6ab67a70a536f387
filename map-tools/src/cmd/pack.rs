//! `map-tools pack` (not built yet).

use std::process::ExitCode;

/// Arguments of `map-tools pack`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`map-tools pack` is not built yet")
}
