//! Helpers shared by the CLI's end-to-end tests.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The `fvr` binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_fvr");

/// A fresh, empty directory for one test's outputs, named after the test
/// binary's `prefix` and `name` (kept for inspection when a test fails).
pub fn temp_dir(prefix: &str, name: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "fvr-{prefix}-{}-{name}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create a temporary directory");
    dir
}

/// `fvr` with the spectral cache off (`$FVR_NO_CACHE`), so tests never
/// write to the user's cache directory and every run preprocesses; the
/// cache's own tests pass `--cache DIR`.
pub fn command() -> Command {
    let mut c = Command::new(BIN);
    c.env("FVR_NO_CACHE", "1");
    c
}

/// Runs `fvr args`.
pub fn fvr(args: &[&str]) -> Output {
    command().args(args).output().expect("run the fvr binary")
}

/// Lossy UTF-8 of captured output.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Runs `args`, asserts success, returns stdout.
pub fn ok(args: &[&str]) -> String {
    let out = fvr(args);
    assert!(
        out.status.success(),
        "fvr {args:?} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    );
    text(&out.stdout)
}
