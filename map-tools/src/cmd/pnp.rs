//! `map-tools pnp` (not built yet).

use std::process::ExitCode;

/// Arguments of `map-tools pnp`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`map-tools pnp` is not built yet")
}
