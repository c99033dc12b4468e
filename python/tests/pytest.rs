//! Runs the Python package's tests (`python/tests/test_*.py`, pytest)
//! against the extension module this build produced, so the workspace's
//! test command tests the Python API too.
//!
//! The extension (`lib_fvr.so`, built beside this test) and the package's
//! Python files are put in a temporary directory as an importable `fvr`
//! package; pytest runs with it first on `PYTHONPATH`, and with the `fvr`
//! binary of the same build (for the tests that compare against the CLI)
//! in `FVR_BIN`. Without Python, numpy or pytest the test says what is
//! missing and passes, unless `FVR_REQUIRE_PYTHON=1` (CI) makes it fail.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The interpreter: `$PYTHON`, else `python3`.
fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".to_string())
}

fn required() -> bool {
    std::env::var_os("FVR_REQUIRE_PYTHON").is_some_and(|v| !v.is_empty() && v != "0")
}

/// The extension module this build produced, beside this test's executable.
fn extension() -> PathBuf {
    let exe = std::env::current_exe().expect("the test knows its executable");
    let deps = exe.parent().expect("the test executable is in a directory");
    for dir in [deps, deps.parent().unwrap_or(deps)] {
        let p = dir.join("lib_fvr.so");
        if p.exists() {
            return p;
        }
    }
    panic!("lib_fvr.so is not in {}: the extension was not built", deps.display());
}

/// The `fvr` binary of this build, when it was built (by the workspace's tests).
fn fvr_binary() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let p = exe.parent()?.parent()?.join("fvr");
    p.exists().then_some(p)
}

/// Copies the package's Python files and the extension into `dir/fvr`.
fn stage_package(dir: &Path) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("fvr");
    let pkg = dir.join("fvr");
    std::fs::create_dir_all(&pkg).unwrap();
    for entry in std::fs::read_dir(&src).unwrap() {
        let p = entry.unwrap().path();
        if p.is_file() {
            std::fs::copy(&p, pkg.join(p.file_name().unwrap())).unwrap();
        }
    }
    std::fs::copy(extension(), pkg.join("_fvr.abi3.so")).unwrap();
}

#[test]
fn the_python_package_passes_its_tests() {
    let probe = Command::new(python()).args(["-c", "import numpy, pytest"]).output();
    let missing = match &probe {
        Err(e) => Some(format!("{} cannot be run: {e}", python())),
        Ok(o) if !o.status.success() => Some(format!(
            "{} lacks numpy or pytest: {}",
            python(),
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => None,
    };
    if let Some(why) = missing {
        assert!(!required(), "FVR_REQUIRE_PYTHON is set but {why}");
        eprintln!("skipped: {why} (pip install numpy pytest 'dask[distributed]')");
        return;
    }
    let staged = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("python-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staged);
    stage_package(&staged);
    let tests = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let mut cmd = Command::new(python());
    cmd.args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(&tests)
        // From the staged directory: the source tree's `fvr` (without the
        // extension) must not shadow the staged package.
        .current_dir(&staged)
        .env("PYTHONPATH", &staged)
        .env("FVR_NO_CACHE", "1")
        .env("PYTHONDONTWRITEBYTECODE", "1");
    if let Some(bin) = fvr_binary() {
        cmd.env("FVR_BIN", bin);
    }
    let status = cmd.status().expect("pytest runs");
    let _ = std::fs::remove_dir_all(&staged);
    assert!(status.success(), "pytest failed ({status}): see its output above");
}
