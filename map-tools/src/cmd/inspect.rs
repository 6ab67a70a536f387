//! `map-tools inspect` (not built yet).

use std::process::ExitCode;

/// Arguments of `map-tools inspect`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`map-tools inspect` is not built yet")
}
