//! `map-tools synth` (not built yet).

use std::process::ExitCode;

/// Arguments of `map-tools synth`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs the subcommand.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`map-tools synth` is not built yet")
}
