//! Shared by the map-tools integration tests: running the `map-tools` binary, and where the
//! real dataset lives.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `map-tools ARGS`, the binary cargo built for these tests: its output, whatever its status
/// (for tests of refusals and exit codes).
pub fn map_tools(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_map-tools")).args(args).output().expect("running map-tools")
}

/// `map-tools ARGS`, which must succeed: otherwise the calling test fails with the arguments,
/// the standard output and the standard error.
#[track_caller]
pub fn map_tools_ok(args: &[&str]) -> Output {
    let out = map_tools(args);
    assert!(out.status.success(), "map-tools {args:?} failed:\n{}\n{}", stdout(&out), stderr(&out));
    out
}

/// A command's standard output, as text.
pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A command's standard error, as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A temporary path as a command-line argument (the test folders are UTF-8).
pub fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// The real lund dataset (`$SEMLOC_SHARED/data/lund`, else `../../shared/data/lund` beside
/// the repository), if every one of `required` (paths inside it) exists.
///
/// When one is missing: with `CI=true` the calling test fails, naming the missing path (CI
/// always has the dataset, so a silent skip there would pass while checking nothing);
/// otherwise it prints which test skips and why, and returns `None` for the test to return.
#[track_caller]
pub fn lund(required: &[&str]) -> Option<PathBuf> {
    let shared = std::env::var_os("SEMLOC_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")));
    let dir = shared.join("data/lund");
    let Some(missing) = required.iter().map(|r| dir.join(r)).find(|p| !p.exists()) else {
        return Some(dir);
    };
    // libtest runs each test on a thread named after it; the caller's location is the fallback.
    let caller = std::panic::Location::caller();
    let test = match std::thread::current().name() {
        Some(name) if name != "main" => format!("{name} ({caller})"),
        _ => caller.to_string(),
    };
    let why = format!("{} is not there (the lund dataset; set SEMLOC_SHARED to the shared folder)", missing.display());
    if std::env::var("CI").as_deref() == Ok("true") {
        panic!("{test}: CI=true but {why}");
    }
    eprintln!("skipping {test}: {why}");
    None
}
