//! One file per subcommand, each an `Args` (clap) and a `run(args)`.

pub mod bench;
pub mod demo;
pub mod eval;
pub mod inspect;
pub mod localize;
pub mod pack;
pub mod synth;
